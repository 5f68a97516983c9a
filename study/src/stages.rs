//! Every stage of the study by name: one enum whose variants name each stage (and, in their
//! comments, the record it leaves), shared by the code that writes a record (`Study::stage`) and
//! the code that reads it back (the report), so each key is spelt once. The keys are the file
//! names under `results/<name>/stages/`, as before this enum. A record type read back by
//! family (all accuracy records, all sweep points) says which family it is (`Record`).

use eval::scaling::Point;
use eval::stability::Outcome;
use models::Walls;
use serde::de::DeserializeOwned;

use crate::records::{AccuracyRecord, BudgetsRecord, SweepPoint};
use crate::{DatasetKind, TrainedRun};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stage<'a> {
    /// A dataset generated (its folder).
    Dataset(DatasetKind),
    /// A model trained on a dataset (`TrainedRun`).
    Train(DatasetKind, &'a str),
    /// The main model trained at this many frames a step (`TrainedRun`; not of the Train
    /// family: its losses are in its stride's units).
    TrainStride(usize),
    /// A model's accuracy on a split (`AccuracyRecord`); `walls` when not the model's own.
    Accuracy {
        kind: DatasetKind,
        model: &'a str,
        split: &'a str,
        walls: Option<Walls>,
    },
    /// The models against each other at equal steps and seconds (`BudgetsRecord`).
    Budgets(DatasetKind),
    /// Timing and memory of every model (`eval::bench_models::ModelsBench`).
    Timing,
    /// The models against the solver at 10x the groups (`SolverRecord`).
    Solver,
    /// A trained model's point of the speed/accuracy sweep (`SweepPoint`).
    SweepTrained(&'a str),
    /// An untrained variant's point (`SweepPoint`).
    SweepVariant(&'a str),
    /// The main model trained and scored at this many frames a step (`SweepPoint`).
    SweepStride(usize),
    /// The MPM reference and its variants at other CFL numbers (`SweepPoint`).
    SweepMpmReference,
    SweepMpm(&'a str),
    /// The MPM's own twin of the validation scenes (`eval::predictability::Predictability`).
    Predictability,
    /// The solver's physics checks (`Vec<commands::PhysicsCheck>`).
    Physics,
    /// A model at the extremes (`Vec<Outcome>`).
    Stability(&'a str),
    /// A model's cost against particles and extent, and against obstacles (`Vec<Point>`).
    Scaling(&'a str),
    ScalingObstacles(usize),
}

/// The stages the report reads back as a group, each by its keys' common prefix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    Train,
    Accuracy,
    Budgets,
    Sweep,
    Stability,
    Scaling,
}

impl Family {
    pub fn prefix(self) -> &'static str {
        match self {
            Family::Train => "train-",
            Family::Accuracy => "accuracy-",
            Family::Budgets => "budgets-",
            Family::Sweep => "sweep-",
            Family::Stability => "stability-",
            Family::Scaling => "scaling-",
        }
    }
}

impl Stage<'_> {
    /// The stage's record file's name, without `.json`.
    pub fn key(&self) -> String {
        let p = |f: Family| f.prefix();
        match *self {
            Stage::Dataset(kind) => format!("dataset-{}", kind.label()),
            Stage::Train(kind, model) => format!("{}{}-{model}", p(Family::Train), kind.label()),
            Stage::TrainStride(k) => format!("trained-stride-{k}"),
            Stage::Accuracy {
                kind,
                model,
                split,
                walls,
            } => {
                format!(
                    "{}{}-{model}-{split}{}",
                    p(Family::Accuracy),
                    kind.label(),
                    walls_suffix(walls)
                )
            }
            Stage::Budgets(kind) => format!("{}{}", p(Family::Budgets), kind.label()),
            Stage::Timing => "timing".into(),
            Stage::Solver => "solver".into(),
            Stage::SweepTrained(name) => format!("{}trained-{name}", p(Family::Sweep)),
            Stage::SweepVariant(name) => format!("{}{name}", p(Family::Sweep)),
            Stage::SweepStride(k) => format!("{}stride-{k}", p(Family::Sweep)),
            Stage::SweepMpmReference => format!("{}mpm-reference", p(Family::Sweep)),
            Stage::SweepMpm(name) => format!("{}mpm-{name}", p(Family::Sweep)),
            Stage::Predictability => "predictability".into(),
            Stage::Physics => "physics".into(),
            Stage::Stability(model) => format!("{}{model}", p(Family::Stability)),
            Stage::Scaling(model) => format!("{}{model}", p(Family::Scaling)),
            Stage::ScalingObstacles(k) => format!("{}obstacles-{k}", p(Family::Scaling)),
        }
    }
}

/// How an accuracy stage's key (and its rollout's file) names walls other than the model's own.
pub fn walls_suffix(walls: Option<Walls>) -> String {
    walls.map_or(String::new(), |w| format!("-walls-{}", w.name()))
}

/// A record the report reads as one of a family's.
pub trait Record: DeserializeOwned {
    const FAMILY: Family;
}

impl Record for TrainedRun {
    const FAMILY: Family = Family::Train;
}
impl Record for AccuracyRecord {
    const FAMILY: Family = Family::Accuracy;
}
impl Record for BudgetsRecord {
    const FAMILY: Family = Family::Budgets;
}
impl Record for SweepPoint {
    const FAMILY: Family = Family::Sweep;
}
impl Record for Vec<Outcome> {
    const FAMILY: Family = Family::Stability;
}
impl Record for Vec<Point> {
    const FAMILY: Family = Family::Scaling;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_file_names_the_records_had_and_families_share_their_prefix() {
        let kind = DatasetKind::Obstacles;
        let cases = [
            (Stage::Dataset(kind), "dataset-obstacles", None),
            (
                Stage::Train(DatasetKind::NoObstacles, "hgn"),
                "train-no-obstacles-hgn",
                Some(Family::Train),
            ),
            (
                Stage::Accuracy {
                    kind,
                    model: "gns",
                    split: "test",
                    walls: Some(Walls::None),
                },
                "accuracy-obstacles-gns-test-walls-none",
                Some(Family::Accuracy),
            ),
            (Stage::Budgets(kind), "budgets-obstacles", Some(Family::Budgets)),
            (
                Stage::SweepTrained("hgn-bf16"),
                "sweep-trained-hgn-bf16",
                Some(Family::Sweep),
            ),
            (Stage::SweepStride(4), "sweep-stride-4", Some(Family::Sweep)),
            (Stage::SweepMpmReference, "sweep-mpm-reference", Some(Family::Sweep)),
            (Stage::SweepMpm("cfl-0.8"), "sweep-mpm-cfl-0.8", Some(Family::Sweep)),
            (Stage::Stability("hgn"), "stability-hgn", Some(Family::Stability)),
            (Stage::ScalingObstacles(5), "scaling-obstacles-5", Some(Family::Scaling)),
            (Stage::Timing, "timing", None),
        ];
        for (stage, key, family) in cases {
            assert_eq!(stage.key(), key);
            if let Some(f) = family {
                assert!(key.starts_with(f.prefix()), "{key}");
            }
        }
        // No single stage's key starts like a family the report gathers.
        for single in [
            Stage::Timing,
            Stage::Solver,
            Stage::Predictability,
            Stage::Physics,
            Stage::TrainStride(2),
        ] {
            let key = single.key();
            let families = [
                Family::Train,
                Family::Accuracy,
                Family::Budgets,
                Family::Sweep,
                Family::Stability,
                Family::Scaling,
            ];
            assert!(families.iter().all(|f| !key.starts_with(f.prefix())), "{key}");
        }
    }
}
