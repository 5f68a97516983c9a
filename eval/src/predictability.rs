//! The predictability floor of a split: the MPM's own twin of each scene, started from
//! positions displaced by a few micrometres to a millimetre (`generator::twin`), scored as a
//! learned simulator's rollout is (`models::metrics`, from the same given frames) beside the
//! same ballistic baseline. A model's rollout starts exactly and then errs every frame; a twin
//! errs once, at its start, and the solver carries that error as the scene amplifies it. Where
//! a twin displaced by less than a model's one-step error already drifts as far as the model,
//! the rollout error is the scene's chaos, not the model's fault: the rollout targets must be
//! read against this floor, per material.

use std::path::Path;

use anyhow::Context;
use models::baselines::{RolloutBaseline, baseline_rollout};
use models::metrics::{mean, position_errors};
use models::trajectory::{EvalScene, Rollout};
use serde::{Deserialize, Serialize};
use tables::{Cell, TableBuilder};

use crate::accuracy::{Estimate, MaterialRollout, MaterialSummary, material_rollouts, material_summaries, sig};

/// One scene's twin at one displacement.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Twin {
    pub scene: String,
    /// Each particle's initial displacement (m), and the seed of its directions.
    pub displacement: f64,
    pub seed: u64,
    pub particles: usize,
    pub frames: usize,
    /// Frames before the first scored one (a model's history plus its first frame).
    pub given: usize,
    /// Position MSE (m^2, summed over x, y, z) of the twin and of the ballistic baseline,
    /// averaged over the frames after `given`; the twin's per frame.
    pub mse: f64,
    pub ballistic_mse: f64,
    pub errors: Vec<f64>,
    pub by_material: Vec<MaterialRollout>,
}

/// Scores the twin's positions (`frames * particles * 3`) against `truth` from frame `given`.
pub fn score_twin(truth: &EvalScene, twin: Vec<f32>, given: usize, displacement: f64, seed: u64) -> Twin {
    assert_eq!(
        twin.len(),
        truth.positions.len(),
        "{}: the twin has the truth's frames",
        truth.name
    );
    let frames = truth.frames;
    let twin = Rollout {
        positions: twin,
        frames,
        particles: truth.particles,
        step_seconds: Vec::new(),
        blow_up: None,
    };
    let ballistic = baseline_rollout(RolloutBaseline::Ballistic, truth, given, frames);
    let errors = position_errors(&twin, truth, given);
    Twin {
        scene: truth.name.clone(),
        displacement,
        seed,
        particles: truth.particles,
        frames,
        given,
        mse: mean(&errors),
        ballistic_mse: mean(&position_errors(&ballistic, truth, given)),
        by_material: material_rollouts(&twin, &ballistic, truth, given, frames),
        errors,
    }
}

/// The twins of a split's scenes, saved after each so an interrupted run resumes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Predictability {
    pub dataset: String,
    pub split: String,
    pub twins: Vec<Twin>,
}

/// What the floor's table says, in words (the report's section and the markdown record).
pub const INTRO: &str = "The MPM against itself: each scene simulated again with every particle's initial \
     position displaced by the given distance in a random direction, and scored as a model's rollout: the \
     position MSE (m^2, summed over x, y, z) from the same given frames to the scene's last, beside the \
     ballistic baseline's on the same particles and frames. Means over scenes with 95% bootstrap intervals. \
     `share`: the material's part of its scenes' twin error. A learned simulator errs every frame where a twin \
     errs once, so a model's rollout error is not expected below the twin's at a displacement the size of its \
     one-step position error; above it, the error is the model's, not the scene's chaos.";

/// A model's rollout position MSE over the ballistic baseline's on the same scenes, for all
/// particles and per material (from its `Accuracy`): the figure a twin's ratio is read against.
#[derive(Debug, Clone)]
pub struct Beside {
    pub model: String,
    pub all: f64,
    pub by_material: Vec<(dataset::Material, f64)>,
}

impl Beside {
    pub fn of(a: &crate::accuracy::Accuracy) -> Beside {
        let sum = a.summary();
        Beside {
            model: a.model.clone(),
            all: sum.rollout.mean / sum.ballistic.mean,
            by_material: a.by_material().iter().map(|m| (m.material, m.ratio)).collect(),
        }
    }
}

/// The twins at one displacement, over their scenes.
#[derive(Debug, Clone)]
pub struct DisplacementSummary {
    pub displacement: f64,
    pub scenes: usize,
    pub mse: Estimate,
    pub ballistic: Estimate,
    /// Twin / ballistic.
    pub ratio: f64,
    pub by_material: Vec<MaterialSummary>,
}

impl Predictability {
    /// The record at `path`, or an empty one; a record of another dataset or split is refused.
    pub fn load_or_new(path: &Path, dataset: &str, split: &str) -> anyhow::Result<Predictability> {
        if !path.exists() {
            return Ok(Predictability {
                dataset: dataset.into(),
                split: split.into(),
                twins: Vec::new(),
            });
        }
        let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
        let record: Predictability =
            serde_json::from_str(&text).with_context(|| format!("{}: not a predictability record", path.display()))?;
        anyhow::ensure!(
            record.dataset == dataset && record.split == split,
            "{}: holds {} / {}, not {dataset} / {split}: pass another --out",
            path.display(),
            record.dataset,
            record.split
        );
        Ok(record)
    }

    pub fn has(&self, scene: &str, displacement: f64, seed: u64, given: usize) -> bool {
        self.twins
            .iter()
            .any(|t| t.scene == scene && t.displacement == displacement && t.seed == seed && t.given == given)
    }

    /// One summary per displacement, smallest first.
    pub fn summaries(&self) -> Vec<DisplacementSummary> {
        let mut displacements: Vec<f64> = self.twins.iter().map(|t| t.displacement).collect();
        displacements.sort_by(f64::total_cmp);
        displacements.dedup();
        displacements
            .into_iter()
            .map(|d| {
                let twins: Vec<&Twin> = self.twins.iter().filter(|t| t.displacement == d).collect();
                let of = |f: fn(&Twin) -> f64| twins.iter().map(|t| f(t)).collect::<Vec<f64>>();
                let (mse, ballistic) = (Estimate::of(&of(|t| t.mse)), Estimate::of(&of(|t| t.ballistic_mse)));
                let rows: Vec<MaterialRollout> = twins.iter().flat_map(|t| t.by_material.iter().copied()).collect();
                DisplacementSummary {
                    displacement: d,
                    scenes: twins.len(),
                    ratio: mse.mean / ballistic.mean,
                    mse,
                    ballistic,
                    by_material: material_summaries(&rows),
                }
            })
            .collect()
    }

    pub fn markdown(&self) -> String {
        format!(
            "# Predictability floor of {} ({})\n\n{}\n\n{}",
            self.dataset,
            self.split,
            INTRO,
            self.table(&[]).markdown()
        )
    }

    /// One row per displacement (all particles) and per material under it; with `beside`, a
    /// last column holding each model's rollout error over the ballistic baseline's on the same
    /// split and particles.
    pub fn table(&self, beside: &[Beside]) -> TableBuilder {
        let mut names = vec![
            "displacement (m)",
            "particles",
            "scenes",
            "twin MSE (m^2)",
            "ballistic",
            "twin / ballistic",
            "share",
        ];
        if !beside.is_empty() {
            names.push("models / ballistic");
        }
        let models = |pick: &dyn Fn(&Beside) -> Option<f64>| -> Vec<Cell> {
            if beside.is_empty() {
                return Vec::new();
            }
            let parts: Vec<String> = beside
                .iter()
                .filter_map(|b| pick(b).map(|r| format!("{} {}", b.model, sig(r))))
                .collect();
            vec![parts.join(", ").into()]
        };
        let mut t = TableBuilder::new(&names);
        for d in self.summaries() {
            let displacement = metres(d.displacement);
            let mut row: Vec<Cell> = vec![
                displacement.clone().into(),
                "all".into(),
                d.scenes.into(),
                d.mse.text().into(),
                d.ballistic.text().into(),
                sig(d.ratio).into(),
                "-".into(),
            ];
            row.extend(models(&|b| Some(b.all)));
            t.row(row);
            for m in &d.by_material {
                let mut row: Vec<Cell> = vec![
                    displacement.clone().into(),
                    m.material.name().into(),
                    m.scenes.into(),
                    m.mse.text().into(),
                    m.ballistic.text().into(),
                    sig(m.ratio).into(),
                    format!("{:.2}", m.share).into(),
                ];
                row.extend(models(&|b| {
                    b.by_material.iter().find(|(k, _)| *k == m.material).map(|(_, r)| *r)
                }));
                t.row(row);
            }
        }
        t
    }

    /// Writes the record to `json` (after every twin: what resumption reads) and, with `md`,
    /// its markdown beside it (`.md`).
    pub fn save(&self, json: &Path, md: bool) -> anyhow::Result<()> {
        if let Some(dir) = json.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
        }
        dataset::atomic::write(json, serde_json::to_string_pretty(self)?)?;
        if md {
            dataset::atomic::write(&json.with_extension("md"), self.markdown())?;
        }
        Ok(())
    }
}

/// "0", "1e-5": the displacements as a user types them.
pub fn metres(d: f64) -> String {
    if d == 0.0 { "0".into() } else { format!("{d:e}") }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dataset::Material;

    /// A scene of `frames` frames: particle i at (0.1 + 0.1 i, 0.5 - 0.001 t, 0.2), types given.
    fn truth(types: &[Material], frames: usize) -> EvalScene {
        let n = types.len();
        let positions: Vec<f32> = (0..frames)
            .flat_map(|t| (0..n).flat_map(move |i| [0.1 + 0.1 * i as f32, 0.5 - 0.001 * t as f32, 0.2]))
            .collect();
        EvalScene {
            name: "valid/0".into(),
            statics: models::features::SceneStatics {
                types: types.iter().map(|m| m.code() as i64).collect(),
                domain_min: [0.0; 3],
                domain_max: [1.0; 3],
                normal_grid: dataset::NormalGrid::empty(1.0 / 64.0),
                obstacle_surface: vec![],
            },
            positions,
            frames,
            particles: n,
            frame_dt: 1.0 / 60.0,
            gravity: 9.8,
        }
    }

    #[test]
    fn a_twin_offset_by_d_after_its_start_scores_d_squared_and_its_own_start_is_not_scored() {
        // The twin is the truth moved 0.01 m along x from frame 3 on, and moved 1 m in the
        // given frames 0-2, which a rollout's score never reads: MSE = 0.01^2 = 1e-4 on every
        // scored frame, for the water and the sand particle alike (shares = their counts).
        let types = [Material::Water, Material::Water, Material::Sand];
        let s = truth(&types, 8);
        let mut twin = s.positions.clone();
        for t in 0..8 {
            for i in 0..3 {
                twin[(t * 3 + i) * 3] += if t < 3 { 1.0 } else { 0.01 };
            }
        }
        let r = score_twin(&s, twin, 3, 1e-3, 7);
        assert_eq!(r.errors.len(), 5);
        for e in &r.errors {
            assert!((e - 1e-4).abs() < 1e-8, "{e}");
        }
        assert!((r.mse - 1e-4).abs() < 1e-8);
        let water = r
            .by_material
            .iter()
            .find(|m| m.model.material == Material::Water)
            .unwrap();
        let sand = r
            .by_material
            .iter()
            .find(|m| m.model.material == Material::Sand)
            .unwrap();
        assert!((water.model.mse - 1e-4).abs() < 1e-8 && (sand.model.mse - 1e-4).abs() < 1e-8);
        assert!((water.model.share - 2.0 / 3.0).abs() < 1e-4 && (sand.model.share - 1.0 / 3.0).abs() < 1e-4);
        // The ballistic baseline on this falling-at-constant-speed scene: the same as models'.
        assert_eq!(
            r.ballistic_mse,
            mean(&position_errors(
                &baseline_rollout(RolloutBaseline::Ballistic, &s, 3, 8),
                &s,
                3
            ))
        );
    }

    #[test]
    fn a_twin_equal_to_the_truth_scores_zero_and_summaries_group_by_displacement() {
        let s = truth(&[Material::Snow, Material::Water], 6);
        let mut p = Predictability {
            dataset: "d".into(),
            split: "valid".into(),
            twins: vec![score_twin(&s, s.positions.clone(), 2, 0.0, 1)],
        };
        let mut off = s.positions.clone();
        for x in off.iter_mut().skip(2 * 2 * 3) {
            *x += 0.002; // from frame 2 on: |d|^2 = 3 * 0.002^2 per particle
        }
        p.twins.push(score_twin(&s, off, 2, 1e-4, 1));
        let sums = p.summaries();
        assert_eq!(sums.len(), 2);
        assert_eq!((sums[0].displacement, sums[0].mse.mean), (0.0, 0.0));
        assert!((sums[1].mse.mean - 1.2e-5).abs() < 1e-8, "{}", sums[1].mse.mean);
        assert_eq!(sums[1].by_material.len(), 2);
        assert!(p.has("valid/0", 1e-4, 1, 2) && !p.has("valid/0", 1e-4, 2, 2) && !p.has("valid/0", 1e-5, 1, 2));
        let md = p.markdown();
        assert!(
            md.contains("| 1e-4") && md.contains("snow") && md.contains("water"),
            "{md}"
        );
    }

    #[test]
    fn a_record_of_another_split_is_refused_and_one_of_its_own_resumes() {
        let dir = tempfile::tempdir().unwrap();
        let s = truth(&[Material::Sand], 5);
        let p = Predictability {
            dataset: "medium".into(),
            split: "valid".into(),
            twins: vec![score_twin(&s, s.positions.clone(), 2, 0.0, 1)],
        };
        let path = dir.path().join("rec.json");
        p.save(&path, true).unwrap();
        let back = Predictability::load_or_new(&path, "medium", "valid").unwrap();
        assert_eq!(back.twins.len(), 1);
        let err = Predictability::load_or_new(&path, "medium", "test")
            .unwrap_err()
            .to_string();
        assert!(err.contains("rec.json") && err.contains("medium / valid"), "{err}");
        assert!(dir.path().join("rec.md").exists());
        let fresh = Predictability::load_or_new(&dir.path().join("none.json"), "medium", "test").unwrap();
        assert!(fresh.twins.is_empty());
    }
}
