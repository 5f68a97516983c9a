//! Accuracy of a trained model on the scenes of a split: the paper's one-step and rollout MSE
//! (`models::metrics`) and LagrangeBench's (`crate::metrics`), per scene and averaged, with
//! each rollout's survival: a blow-up is a result, reported with its frame, never a crash.

use std::path::Path;

use dataset::{triples, Manifest, Scene, Split};
use models::metrics::{mean, one_step_mse, position_errors, EvalScene};
use models::rollout::{rollout, BlowUpLimits};
use models::LearnedSimulator;
use serde::{Deserialize, Serialize};

use crate::metrics::{horizon_mse, kinetic_energy_error, sinkhorn_divergence};

/// LagrangeBench's horizons.
pub const HORIZONS: [usize; 6] = [1, 5, 10, 20, 50, 100];

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneAccuracy {
    pub scene: String,
    pub particles: usize,
    pub one_step_mse: f64,
    /// Position MSE over the predicted frames reached.
    pub rollout_mse: f64,
    /// (horizon, MSE over the first that many predicted frames); None past a blow-up or the end.
    pub horizon_mse: Vec<(usize, Option<f64>)>,
    /// Debiased Sinkhorn divergence between the predicted and true clouds at the last frame reached.
    pub sinkhorn_last: f64,
    pub kinetic_energy_error: f64,
    pub frames: usize,
    pub frames_reached: usize,
    pub blow_up: Option<String>,
    pub ms_per_frame: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Accuracy {
    pub model: String,
    pub dataset: String,
    pub split: String,
    pub scenes: Vec<SceneAccuracy>,
    /// The rollouts of the first `keep_rollouts` scenes, with their scene names (not saved).
    #[serde(skip)]
    pub rollouts: Vec<(String, models::rollout::Rollout)>,
}

pub struct AccuracyOptions {
    pub split: Split,
    /// At most this many scenes of the split.
    pub scenes: usize,
    /// One-step MSE over every N-th frame.
    pub frame_stride: usize,
    /// Sinkhorn entropic regularisation (squared length units) and point budget.
    pub sinkhorn_epsilon: f64,
    pub sinkhorn_points: usize,
    /// Frames of each rollout, the given ones included (None: the scene's full horizon).
    pub rollout_frames: Option<usize>,
    /// Keep the rollouts of this many scenes in the result (for renders).
    pub keep_rollouts: usize,
}

impl Default for AccuracyOptions {
    fn default() -> Self {
        // epsilon = (dx / 2)^2: finer than a particle spacing, so the divergence sees shapes.
        AccuracyOptions {
            split: Split::Valid,
            scenes: 5,
            frame_stride: 1,
            sinkhorn_epsilon: (1.0 / 128.0f64).powi(2),
            sinkhorn_points: 1000,
            rollout_frames: None,
            keep_rollouts: 0,
        }
    }
}

pub fn accuracy(model: &LearnedSimulator, dataset_dir: &Path, opts: &AccuracyOptions) -> Result<Accuracy, dataset::DatasetError> {
    let manifest = Manifest::read(dataset_dir)?;
    let m = model.config.history;
    let (mut scenes, mut rollouts) = (Vec::new(), Vec::new());
    for rel in manifest.split(opts.split).iter().take(opts.scenes) {
        let s = EvalScene::of(Scene::read(&dataset_dir.join(rel))?);
        if s.frames < m + 2 {
            continue;
        }
        let frames = opts.rollout_frames.map_or(s.frames, |f| f.clamp(m + 2, s.frames));
        let r = rollout(model, &s.statics, &s.window(m, m), frames, BlowUpLimits::default());
        let last = r.frames - 1;
        let errors = position_errors(&r, &s, m + 1);
        scenes.push(SceneAccuracy {
            scene: s.name.clone(),
            particles: s.particles,
            one_step_mse: one_step_mse(model, &s, opts.frame_stride),
            rollout_mse: mean(&errors),
            horizon_mse: HORIZONS.iter().copied().zip(horizon_mse(&errors, &HORIZONS)).collect(),
            sinkhorn_last: sinkhorn_divergence(&triples(r.frame(last)), &triples(s.frame(last)), opts.sinkhorn_epsilon, opts.sinkhorn_points),
            kinetic_energy_error: kinetic_energy_error(&r, &s, m + 1),
            frames,
            frames_reached: r.frames,
            blow_up: r.blow_up.as_ref().map(|b| b.to_string()),
            ms_per_frame: 1e3 * r.step_seconds.iter().sum::<f64>() / r.step_seconds.len().max(1) as f64,
        });
        if rollouts.len() < opts.keep_rollouts {
            rollouts.push((s.name.clone(), r));
        }
    }
    Ok(Accuracy { model: model.config.name.clone(), dataset: manifest.name, split: opts.split.name().into(), scenes, rollouts })
}

impl Accuracy {
    pub fn markdown(&self) -> String {
        let mut s = format!("# {} on {} ({})\n\n", self.model, self.dataset, self.split);
        s += "| scene | particles | one-step MSE | rollout MSE |";
        for h in HORIZONS {
            s += &format!(" MSE@{h} |");
        }
        s += " Sinkhorn (last) | kinetic energy error | frames reached | ms/frame |\n|---|---|---|---|";
        s += &"---|".repeat(HORIZONS.len());
        s += "---|---|---|---|\n";
        for a in &self.scenes {
            s += &format!("| {} | {} | {:.3e} | {:.3e} |", a.scene, a.particles, a.one_step_mse, a.rollout_mse);
            for (_, v) in &a.horizon_mse {
                s += &v.map_or(" - |".to_string(), |x| format!(" {x:.3e} |"));
            }
            s += &format!(
                " {:.3e} | {:.3e} | {}/{}{} | {:.1} |\n",
                a.sinkhorn_last,
                a.kinetic_energy_error,
                a.frames_reached,
                a.frames,
                if a.blow_up.is_some() { " (blew up)" } else { "" },
                a.ms_per_frame
            );
        }
        for a in self.scenes.iter().filter(|a| a.blow_up.is_some()) {
            s += &format!("\n- {}: {}", a.scene, a.blow_up.as_deref().unwrap_or_default());
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scene_of_the_split_gets_every_metric_and_a_survival_record() {
        let tmp = tempfile::tempdir().unwrap();
        let manifest = dataset::synthetic::damped_fall_dataset(tmp.path(), 1, 2, 50, 14).unwrap();
        let model = crate::test_models::tiny_hgn(&manifest.stats);
        let a = accuracy(&model, tmp.path(), &AccuracyOptions { scenes: 5, ..Default::default() }).unwrap();
        assert_eq!(a.scenes.len(), 2, "both validation scenes");
        for s in &a.scenes {
            assert_eq!(s.frames, 14);
            assert!(s.one_step_mse.is_finite() && s.rollout_mse.is_finite() && s.sinkhorn_last.is_finite());
            // 10 predicted frames at most: horizons past them are absent.
            let (h5, h20) = (s.horizon_mse[1], s.horizon_mse[3]);
            assert_eq!((h5.0, h20.0), (5, 20));
            assert!(h20.1.is_none());
            assert_eq!(h5.1.is_some(), s.frames_reached >= 4 + 5);
            assert_eq!(s.blow_up.is_some(), s.frames_reached < 14);
        }
        assert!(a.markdown().contains("| valid/1000 |"));
    }
}
