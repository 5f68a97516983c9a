//! The paper's error measures, defined once (training and evaluation use these): the one-step
//! MSE of the acceleration, normalised and in physical units, and the position MSE of a
//! rollout, both the mean over particles of the squared vector error (summed over x, y, z).
//! The rollout measures beyond the paper's (LagrangeBench's, which average over the dimensions
//! too, Sinkhorn, the diverged-rollout rule, bootstrap intervals) are in `rollout.rs`, exported
//! here: this module is the home of every error measure.

mod rollout;

pub use rollout::*;

use dataset::{Material, triples};

use crate::features::{History, Normaliser};
use crate::simulator::LearnedSimulator;
use crate::trajectory::{EvalScene, Rollout};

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
    /// The prediction on the particles the MPM has in free fall at this frame. Absent from
    /// older records.
    #[serde(default)]
    pub free_fall: FreeFall,
}

/// Free fall is the one motion of these scenes whose law is known exactly: a particle the
/// MPM has in free fall accelerates at g, straight down. `FreeFall` sums, over the particles
/// whose true acceleration is within `FREE_FALL_TOLERANCE` g of gravity's, the predicted
/// acceleration along gravity in units of g; its `ratio` is 1 for a model that falls at g and
/// 0 for constant velocity. A model that falls at 0.8 g lags the truth by 0.1 g t^2, 10 cm
/// after half a second: a bias the one-step MSE barely sees (free-falling particles hold under
/// 1% of it, impacts the rest) and a rollout pays for at every frame. Not a published measure.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FreeFall {
    pub particles: usize,
    pub along_gravity: f64,
}

/// |a_true - g| below this fraction of g counts as free fall. Not a knife-edge: on data/medium's
/// validation scene 4, 99% of the particles within 2% of g are within 1% (the MPM's grid
/// transfer), and those 2-10% off are 0.3% of all.
pub const FREE_FALL_TOLERANCE: f64 = 0.02;

impl FreeFall {
    /// `predicted` and `truth` in frame units, gravity `g` (frame units, along -y).
    pub fn of(predicted: &[[f32; 3]], truth: &[[f32; 3]], g: f64) -> FreeFall {
        let (mut out, gravity) = (FreeFall::default(), [0.0, -g as f32, 0.0]);
        for (p, t) in predicted.iter().zip(truth) {
            if squared_distance(t, &gravity) < (FREE_FALL_TOLERANCE * g).powi(2) {
                out.particles += 1;
                out.along_gravity += -(p[1] as f64) / g;
            }
        }
        out
    }

    /// Over frames: the sums added.
    pub fn total(frames: &[FrameError]) -> FreeFall {
        frames.iter().fold(FreeFall::default(), |a, e| FreeFall {
            particles: a.particles + e.free_fall.particles,
            along_gravity: a.along_gravity + e.free_fall.along_gravity,
        })
    }

    /// Mean predicted acceleration along gravity over g; None without free-falling particles.
    pub fn ratio(&self) -> Option<f64> {
        (self.particles > 0).then(|| self.along_gravity / self.particles as f64)
    }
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
    let g = scene.gravity as f64 * (scene.frame_dt as f64).powi(2);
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
                free_fall: FreeFall::of(&predicted, &truth, g),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// `damped_fall_scene`'s particles moved onto exact parabolas under the header's gravity,
    /// the first half of them stopped dead (a floor) from frame 6 on.
    fn free_fall_scene(frames: usize) -> (EvalScene, f64) {
        let mut scene = dataset::synthetic::damped_fall_scene(0, 40, frames, "valid");
        let g = scene.header.gravity as f64 * (scene.header.frame_dt as f64).powi(2);
        let n = scene.header.particles;
        let x0: Vec<[f32; 3]> = triples(&scene.positions[..3 * n]).to_vec();
        scene.positions = (0..frames)
            .flat_map(|t| {
                let x0 = &x0;
                (0..n).flat_map(move |i| {
                    let tt = if i < n / 2 { t.min(6) } else { t } as f64;
                    let y = x0[i][1] as f64 + 1e-3 * tt - 0.5 * g * tt * tt;
                    [x0[i][0], y as f32, x0[i][2]]
                })
            })
            .collect();
        (EvalScene::of(scene), g)
    }

    #[test]
    fn the_free_fall_ratio_is_one_for_gravity_zero_for_constant_velocity_and_skips_stopped_particles() {
        let (scene, g) = free_fall_scene(12);
        let n = scene.particles;
        let normaliser = Normaliser::identity();
        let ratio = |a: f32| {
            let errors = one_step_errors(&scene, 4, 1, &normaliser, |_, _| vec![[0.0, -a, 0.0]; n]);
            let total = FreeFall::total(&errors);
            (total.ratio().unwrap(), total.particles)
        };
        let g32 = g as f32;
        // Frames 4..=10 predicted; frame 6 is where the first half stop (their acceleration
        // there is the floor's, not gravity's), and after it they rest: only the other half
        // fall throughout, with the first half falling on frames 4 and 5 too.
        let (one, counted) = ratio(g32);
        assert!((one - 1.0).abs() < 1e-3, "gravity itself gives {one}");
        assert_eq!(counted, n / 2 * 7 + n / 2 * 2, "free-falling particle-frames");
        assert!(ratio(0.0).0.abs() < 1e-9, "constant velocity falls at 0 g");
        assert!((ratio(0.8 * g32).0 - 0.8).abs() < 1e-3);
        // Sideways error does not count toward the ratio, but a particle whose truth is
        // not free fall never counts, whatever is predicted for it.
        let truth = vec![[0.0, -g32, 0.0], [0.0, 0.0, 0.0], [0.0, -0.9 * g32, 0.0]];
        let f = FreeFall::of(&[[0.3, -g32, 0.0], [0.0, -g32, 0.0], [0.0, -g32, 0.0]], &truth, g);
        assert_eq!(f.particles, 1, "only the first is in free fall (the third is 10% off)");
        assert!((f.ratio().unwrap() - 1.0).abs() < 1e-6);
    }
}
