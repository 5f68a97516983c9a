//! The paper's error measures, defined once (training and evaluation use these): the one-step
//! MSE of the acceleration, normalised and in physical units, and the position MSE of a
//! rollout, both the mean over particles of the squared vector error (summed over x, y, z).
//! The rollout measures beyond the paper's (LagrangeBench's, which average over the dimensions
//! too, Sinkhorn, the diverged-rollout rule, bootstrap intervals) are in `rollout.rs`, exported
//! here: this module is the home of every error measure.

mod rollout;

pub use rollout::*;

use dataset::{Material, Scene, triples};

use crate::features::{History, Normaliser, SceneStatics};
use crate::rollout::Rollout;
use crate::simulator::LearnedSimulator;

/// |p - q|^2 in f64: the squared error every position measure here sums.
pub fn squared_distance(p: &[f32; 3], q: &[f32; 3]) -> f64 {
    (0..3).map(|k| ((p[k] - q[k]) as f64).powi(2)).sum()
}

/// Mean over particles of |a - b|^2, for `[x, y, z]` rows.
pub fn mean_squared_error(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    assert_eq!(a.len(), b.len(), "same particles");
    if a.is_empty() {
        return 0.0;
    }
    let sum: f64 = a.iter().zip(b).map(|(p, q)| squared_distance(p, q)).sum();
    sum / a.len() as f64
}

/// True accelerations a[t] = x[t+1] - 2 x[t] + x[t-1] of frame `t` (frame-major positions).
pub fn true_accelerations(positions: &[f32], particles: usize, t: usize) -> Vec<[f32; 3]> {
    let x = |f: usize, i: usize, k: usize| positions[(f * particles + i) * 3 + k];
    (0..particles)
        .map(|i| std::array::from_fn(|k| x(t + 1, i, k) - 2.0 * x(t, i, k) + x(t - 1, i, k)))
        .collect()
}

/// A scene as evaluation reads it: all frames in memory.
pub struct EvalScene {
    pub name: String,
    pub statics: SceneStatics,
    pub positions: Vec<f32>,
    pub frames: usize,
    pub particles: usize,
    /// Seconds between frames, and gravity's magnitude (m/s^2, along -y): the physical units.
    pub frame_dt: f32,
    pub gravity: f32,
}

impl EvalScene {
    /// Takes the scene's positions over (no copy of the trajectory).
    pub fn of(scene: Scene) -> EvalScene {
        EvalScene {
            name: format!("{}/{}", scene.header.split, scene.header.index),
            statics: SceneStatics::of(&scene),
            frames: scene.header.frames,
            particles: scene.header.particles,
            frame_dt: scene.header.frame_dt,
            gravity: scene.header.gravity,
            positions: scene.positions,
        }
    }

    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.particles * 3;
        &self.positions[t * n..(t + 1) * n]
    }

    /// The scene from frame `t0` on, a copy: the rollouts that start after the scenes' free fall
    /// (where the ballistic baseline is exact and every ratio to it meaningless).
    pub fn from_frame(&self, t0: usize) -> EvalScene {
        assert!(t0 < self.frames, "frame {t0} of {}", self.frames);
        EvalScene {
            name: self.name.clone(),
            statics: self.statics.clone(),
            positions: self.positions[t0 * self.particles * 3..].to_vec(),
            frames: self.frames - t0,
            ..*self
        }
    }

    /// The m + 1 frames a prediction of frame `t + 1` starts from.
    pub fn window(&self, t: usize, m: usize) -> Vec<&[f32]> {
        (t - m..=t).map(|f| self.frame(f)).collect()
    }
}

/// The one-step error of one frame's predicted accelerations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameError {
    /// The frame `t` whose acceleration x[t+1] - 2 x[t] + x[t-1] was predicted.
    pub frame: usize,
    /// Mean over particles of the squared error of the normalised acceleration, summed over
    /// x, y, z (dimensionless: the training loss's measure).
    pub normalised: f64,
    /// The same in physical units, (m/s^2)^2: the acceleration is (frame units) / dt^2.
    pub physical: f64,
}

/// The one-step errors of `predict` on every `stride`-th frame from `m` on (the paper's: every
/// frame, stride 1). `predict` gets the history ending at frame t and returns frame units.
pub fn one_step_errors(
    scene: &EvalScene,
    m: usize,
    stride: usize,
    normaliser: &Normaliser,
    mut predict: impl FnMut(&History, usize) -> Vec<[f32; 3]>,
) -> Vec<FrameError> {
    let to_physical = 1.0 / (scene.frame_dt as f64).powi(4);
    (m..scene.frames.saturating_sub(1))
        .step_by(stride.max(1))
        .map(|t| {
            let history = History::from_frames(&scene.window(t, m));
            let predicted = predict(&history, t);
            let truth = true_accelerations(&scene.positions, scene.particles, t);
            let n = normaliser;
            let norm = |v: &[[f32; 3]]| -> Vec<[f32; 3]> { v.iter().map(|a| n.normalise_acceleration(*a)).collect() };
            FrameError {
                frame: t,
                normalised: mean_squared_error(&norm(&predicted), &norm(&truth)),
                physical: mean_squared_error(&predicted, &truth) * to_physical,
            }
        })
        .collect()
}

/// The model's one-step errors on every `stride`-th frame.
pub fn model_one_step_errors(model: &LearnedSimulator, scene: &EvalScene, stride: usize) -> Vec<FrameError> {
    let ghosts = model.ghost_selector(&scene.statics);
    one_step_errors(scene, model.config.history, stride, &model.normaliser, |h, _| {
        model.accelerations(&scene.statics, h, ghosts.as_ref())
    })
}

/// The mean over frames of the normalised one-step error.
pub fn mean_normalised(errors: &[FrameError]) -> f64 {
    mean(&errors.iter().map(|e| e.normalised).collect::<Vec<_>>())
}

/// One-step MSE of the normalised acceleration over every `stride`-th frame the model can
/// predict: the mean of `model_one_step_errors`.
pub fn one_step_mse(model: &LearnedSimulator, scene: &EvalScene, stride: usize) -> f64 {
    mean_normalised(&model_one_step_errors(model, scene, stride))
}

/// Position MSE of each predicted frame of a rollout (those after the `given` ones) that it
/// reached.
pub fn position_errors(rollout: &Rollout, scene: &EvalScene, given: usize) -> Vec<f64> {
    (given..rollout.frames)
        .map(|t| mean_squared_error(&triples(rollout.frame(t)), &triples(scene.frame(t))))
        .collect()
}

/// One material's share of a rollout's position error: the mean over predicted frames (after
/// the `given` ones, up to `frames`) of the squared position error summed over x, y, z and
/// averaged over that material's particles. `share` is its part of the whole rollout's error
/// over the same frames (its particle count times its MSE over the sum of those): the shares of
/// a scene's materials add up to 1, and the particle-weighted mean of their MSEs is the
/// rollout's MSE over those frames.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MaterialError {
    pub material: Material,
    pub particles: usize,
    pub mse: f64,
    pub share: f64,
}

/// The position error of `rollout` split by material, over its predicted frames up to `frames`
/// (a blown-up rollout: the frames it reached), in the order of `Material::ALL`, absent
/// materials left out. Where a rollout's error comes from: a fluid's splash and a granular
/// heap's settling are different problems.
pub fn position_errors_by_material(
    rollout: &Rollout,
    scene: &EvalScene,
    given: usize,
    frames: usize,
) -> Vec<MaterialError> {
    let frames = frames.min(rollout.frames);
    let types = &scene.statics.types;
    let mut sums = [0.0f64; 3];
    for t in given..frames {
        let (a, b) = (triples(rollout.frame(t)), triples(scene.frame(t)));
        for ((p, q), &ty) in a.iter().zip(&b).zip(types) {
            sums[ty as usize] += squared_distance(p, q);
        }
    }
    let total: f64 = sums.iter().sum();
    let n_frames = frames.saturating_sub(given).max(1) as f64;
    Material::ALL
        .iter()
        .filter_map(|&material| {
            let particles = types.iter().filter(|&&t| t == material.code() as i64).count();
            let sum = sums[material.code() as usize];
            (particles > 0).then(|| MaterialError {
                material,
                particles,
                mse: sum / (n_frames * particles as f64),
                share: if total > 0.0 { sum / total } else { 0.0 },
            })
        })
        .collect()
}

/// Position MSE of a rollout over its predicted frames (after the m + 1 given ones), averaged
/// over frames. A rollout that blew up is measured over the frames it reached.
pub fn rollout_mse(rollout: &Rollout, scene: &EvalScene, given: usize) -> f64 {
    mean(&position_errors(rollout, scene, given))
}

/// The mean, 0 for no values.
pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        0.0
    } else {
        values.iter().sum::<f64>() / values.len() as f64
    }
}
