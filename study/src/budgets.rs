//! HGN, HGN-small and GNS at equal budgets (issue 12): each trained model at the smallest
//! budget's steps and at the quickest run's training seconds, from the weights its run kept on
//! the way, all evaluated on one set of scenes and frames. A model's own training curve is
//! taken on its own evaluation frames; this is the one table where the models meet on the same.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::Result;
use eval::accuracy::{AccuracyOptions, Summary, accuracy};
use eval::paired::PairedRatio;
use models::LearnedSimulator;
use train::{Snapshot, snapshots};

use crate::config::BudgetsPlan;
use crate::records::{Budget, BudgetRow, BudgetsRecord, SceneErrors};
use crate::stages::Stage;
use crate::{DatasetKind, Study, TrainedRun};

/// The weights a run had after `steps` steps: its last snapshot at or before them.
pub fn at_steps(kept: &[Snapshot], steps: u64) -> Option<&Snapshot> {
    kept.iter().rfind(|s| s.step <= steps)
}

/// The weights a run had after `seconds` of training: its last snapshot within them. (The
/// tolerance lets the quickest run's own last checkpoint, whose seconds define the budget,
/// round-trip through JSON.)
pub fn within_seconds(kept: &[Snapshot], seconds: f64) -> Option<&Snapshot> {
    kept.iter().rfind(|s| s.train_seconds <= seconds * (1.0 + 1e-9))
}

/// The budgets of a set of runs: the fewest steps and the fewest training seconds any of them
/// finished with (each run's last snapshot is its `last/` checkpoint).
pub fn common_budget(runs: &[Vec<Snapshot>]) -> Option<(u64, f64)> {
    let ends: Vec<&Snapshot> = runs.iter().filter_map(|k| k.last()).collect();
    let steps = ends.iter().map(|s| s.step).min()?;
    let seconds = ends.iter().map(|s| s.train_seconds).fold(f64::INFINITY, f64::min);
    Some((steps, seconds))
}

/// One model against another at the same budget, paired over the scenes both were scored on.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelPair {
    pub budget: Budget,
    pub model: String,
    pub against: String,
    pub one_step: PairedRatio,
    pub rollout: PairedRatio,
}

/// Every pair of a record's models at each budget (in the config's order: the earlier model
/// over the later), where both have weights within the budget.
pub fn model_pairs(record: &BudgetsRecord) -> Vec<ModelPair> {
    let mut out = Vec::new();
    for budget in [Budget::EqualSteps, Budget::EqualSeconds] {
        let rows: Vec<&BudgetRow> = record
            .rows
            .iter()
            .filter(|r| r.budget == budget && !r.scenes.is_empty())
            .collect();
        for (i, a) in rows.iter().enumerate() {
            for b in &rows[i + 1..] {
                let common: Vec<(&SceneErrors, &SceneErrors)> = a
                    .scenes
                    .iter()
                    .filter_map(|x| b.scenes.iter().find(|y| y.scene == x.scene).map(|y| (x, y)))
                    .collect();
                let ratio = |f: fn(&SceneErrors) -> f64| {
                    let (num, den): (Vec<f64>, Vec<f64>) = common.iter().map(|(x, y)| (f(x), f(y))).unzip();
                    PairedRatio::of(&num, &den)
                };
                out.push(ModelPair {
                    budget,
                    model: a.model.clone(),
                    against: b.model.clone(),
                    one_step: ratio(|e| e.one_step),
                    rollout: ratio(|e| e.rollout),
                });
            }
        }
    }
    out
}

impl Study {
    pub(super) fn budgets_stage(&self, runs: &[TrainedRun]) -> Result<Vec<BudgetsRecord>> {
        let Some(plan) = &self.cfg.budgets else {
            return Ok(Vec::new());
        };
        let mut out = Vec::new();
        for &kind in &self.cfg.train_on {
            let runs: Vec<&TrainedRun> = runs.iter().filter(|r| r.dataset_kind == kind).collect();
            if runs.len() < 2 {
                continue;
            }
            out.push(self.stage(Stage::Budgets(kind), || self.compare(kind, &runs, plan))?);
        }
        Ok(out)
    }

    fn compare(&self, kind: DatasetKind, runs: &[&TrainedRun], plan: &BudgetsPlan) -> Result<BudgetsRecord> {
        let kept: Vec<Vec<Snapshot>> = runs.iter().map(|r| snapshots(&r.run_dir)).collect::<Result<_, _>>()?;
        let (steps, seconds) = common_budget(&kept).ok_or_else(|| anyhow::anyhow!("no run has a checkpoint"))?;
        self.log(&format!("  budgets: {steps} steps, {seconds:.0} training seconds"));
        let opts = AccuracyOptions {
            split: plan.split,
            scenes: plan.scenes,
            frame_stride: plan.frame_stride,
            rollout_frames: Some(plan.rollout_frames),
            rollout_start: plan.rollout_start,
            ..Default::default()
        };
        // One evaluation per set of weights: the quickest run's last is in both budgets.
        let mut seen: HashMap<PathBuf, (Summary, Vec<SceneErrors>)> = HashMap::new();
        let mut rows = Vec::new();
        for (run, kept) in runs.iter().zip(&kept) {
            for budget in [Budget::EqualSteps, Budget::EqualSeconds] {
                let pick = match budget {
                    Budget::EqualSteps => at_steps(kept, steps),
                    Budget::EqualSeconds => within_seconds(kept, seconds),
                };
                let summary = match pick {
                    Some(s) if !seen.contains_key(&s.dir) => {
                        let model = LearnedSimulator::load(&s.dir, self.opts.device)?;
                        let a = accuracy(&model, &run.dataset_dir, &opts)?;
                        let sum = a.summary();
                        self.log(&format!(
                            "  {} at {} (step {}, {:.0} s): one-step {} the {}, rollout {} the {}",
                            run.model,
                            budget.name(),
                            s.step,
                            s.train_seconds,
                            sum.one_step_ratio.text(),
                            sum.one_step_baseline,
                            sum.rollout_ratio.text(),
                            sum.rollout_baseline
                        ));
                        seen.insert(s.dir.clone(), (sum, SceneErrors::of(&a)));
                        seen.get(&s.dir).cloned()
                    }
                    Some(s) => seen.get(&s.dir).cloned(),
                    None => None,
                };
                let (summary, scenes) = summary.map_or((None, vec![]), |(sum, scenes)| (Some(sum), scenes));
                rows.push(BudgetRow {
                    model: run.model.clone(),
                    budget,
                    step: pick.map(|s| s.step),
                    train_seconds: pick.map(|s| s.train_seconds),
                    summary,
                    scenes,
                });
            }
        }
        Ok(BudgetsRecord {
            dataset_kind: kind,
            split: plan.split,
            scenes: plan.scenes,
            frame_stride: plan.frame_stride,
            rollout_frames: plan.rollout_frames,
            rollout_start: plan.rollout_start,
            steps,
            seconds,
            rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(points: &[(u64, f64)]) -> Vec<Snapshot> {
        points
            .iter()
            .map(|&(step, train_seconds)| Snapshot {
                dir: PathBuf::from(format!("s{step}")),
                step,
                train_seconds,
            })
            .collect()
    }

    #[test]
    fn no_model_is_scored_with_more_steps_or_seconds_than_the_budget_gives() {
        // HGN: cheap steps, many of them; GNS: 12 expensive ones (its last is its only snapshot).
        let hgn = kept(&[
            (12, 6.0),
            (50, 25.0),
            (100, 50.0),
            (250, 125.0),
            (300, 150.0),
            (500, 250.0),
        ]);
        let gns = kept(&[(12, 132.0)]);
        let (steps, seconds) = common_budget(&[hgn.clone(), gns.clone()]).unwrap();
        assert_eq!((steps, seconds), (12, 132.0));
        // Equal steps: both at 12. Equal seconds: HGN's last snapshot within 132 s (250 steps,
        // 125 s), never the next one (150 s, over the budget); GNS its own end.
        assert_eq!(at_steps(&hgn, steps).unwrap().step, 12);
        assert_eq!(at_steps(&gns, steps).unwrap().step, 12);
        assert_eq!(within_seconds(&hgn, seconds).unwrap().step, 250);
        assert_eq!(within_seconds(&gns, seconds).unwrap().step, 12);
        // A run whose first weights came after the budget has no row to show, rather than a
        // row with more training than the others had.
        let late = kept(&[(100, 400.0)]);
        assert!(within_seconds(&late, seconds).is_none());
        assert!(at_steps(&late, steps).is_none());
    }
}
