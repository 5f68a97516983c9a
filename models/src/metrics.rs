//! The error measures, defined once (LagrangeBench's and the paper's): one-step MSE of the
//! normalised acceleration, and the position MSE of a rollout, both as the mean over particles
//! of the squared vector error.

use dataset::{triples, Scene};

use crate::features::{History, SceneStatics};
use crate::rollout::Rollout;
use crate::simulator::LearnedSimulator;

/// Mean over particles of |a - b|^2, for `[x, y, z]` rows.
pub fn mean_squared_error(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    assert_eq!(a.len(), b.len(), "same particles");
    if a.is_empty() {
        return 0.0;
    }
    let sum: f64 = a.iter().zip(b).map(|(p, q)| (0..3).map(|k| ((p[k] - q[k]) as f64).powi(2)).sum::<f64>()).sum();
    sum / a.len() as f64
}

/// True accelerations a[t] = x[t+1] - 2 x[t] + x[t-1] of frame `t` (frame-major positions).
pub fn true_accelerations(positions: &[f32], particles: usize, t: usize) -> Vec<[f32; 3]> {
    let x = |f: usize, i: usize, k: usize| positions[(f * particles + i) * 3 + k];
    (0..particles).map(|i| std::array::from_fn(|k| x(t + 1, i, k) - 2.0 * x(t, i, k) + x(t - 1, i, k))).collect()
}

/// A scene as evaluation reads it: all frames in memory.
pub struct EvalScene {
    pub name: String,
    pub statics: SceneStatics,
    pub positions: Vec<f32>,
    pub frames: usize,
    pub particles: usize,
}

impl EvalScene {
    /// Takes the scene's positions over (no copy of the trajectory).
    pub fn of(scene: Scene) -> EvalScene {
        EvalScene {
            name: format!("{}/{}", scene.header.split, scene.header.index),
            statics: SceneStatics::of(&scene),
            frames: scene.header.frames,
            particles: scene.header.particles,
            positions: scene.positions,
        }
    }

    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.particles * 3;
        &self.positions[t * n..(t + 1) * n]
    }

    /// The m + 1 frames a prediction of frame `t + 1` starts from.
    pub fn window(&self, t: usize, m: usize) -> Vec<&[f32]> {
        (t - m..=t).map(|f| self.frame(f)).collect()
    }
}

/// One-step MSE of the normalised acceleration over every `stride`-th frame the model can
/// predict (the paper's: every frame, stride 1).
pub fn one_step_mse(model: &LearnedSimulator, scene: &EvalScene, stride: usize) -> f64 {
    let m = model.config.history;
    let ghosts = model.ghost_selector(&scene.statics);
    let per_frame: Vec<f64> = (m..scene.frames.saturating_sub(1))
        .step_by(stride.max(1))
        .map(|t| {
            let history = History::from_frames(&scene.window(t, m));
            let predicted = model.accelerations(&scene.statics, &history, ghosts.as_ref());
            let n = &model.normaliser;
            let pred: Vec<[f32; 3]> = predicted.iter().map(|a| n.normalise_acceleration(*a)).collect();
            let truth: Vec<[f32; 3]> =
                true_accelerations(&scene.positions, scene.particles, t).iter().map(|a| n.normalise_acceleration(*a)).collect();
            mean_squared_error(&pred, &truth)
        })
        .collect();
    mean(&per_frame)
}

/// Position MSE of each predicted frame of a rollout (those after the `given` ones) that it
/// reached.
pub fn position_errors(rollout: &Rollout, scene: &EvalScene, given: usize) -> Vec<f64> {
    (given..rollout.frames).map(|t| mean_squared_error(&triples(rollout.frame(t)), &triples(scene.frame(t)))).collect()
}

/// Position MSE of a rollout over its predicted frames (after the m + 1 given ones), averaged
/// over frames. A rollout that blew up is measured over the frames it reached.
pub fn rollout_mse(rollout: &Rollout, scene: &EvalScene, given: usize) -> f64 {
    mean(&position_errors(rollout, scene, given))
}

/// The mean, 0 for no values.
pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() { 0.0 } else { values.iter().sum::<f64>() / values.len() as f64 }
}
