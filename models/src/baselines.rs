//! The baselines every accuracy figure sits beside: what a learned simulator must beat before
//! its error means anything.
//!
//! - One step: *constant velocity* (zero acceleration; scenes start and end at rest, so the
//!   training set's mean acceleration is near zero and a baseline of it is this one) and
//!   *gravity* (the acceleration of the ballistic rollout's step below: g, or the stop at a
//!   wall or an obstacle).
//! - Rollout: *stay* (every particle keeps its last given position) and *ballistic* (every
//!   particle keeps its last given velocity, falls under the scene's gravity and stops dead at
//!   the floor, the walls and any obstacle cell it moves into against its normal, or where its
//!   step would cross the one-cell surface band into the obstacle's inside, at the step's last
//!   point outside (`NormalGrid::interior`); materials, contacts between particles and sliding
//!   are ignored).

use std::borrow::Cow;
use std::collections::HashSet;

use dataset::normal_grid::dot;

use crate::contact::entry;
use crate::features::{History, SceneStatics};
use crate::trajectory::{EvalScene, Rollout};

/// Zero acceleration for each particle: the constant-velocity prediction.
pub fn constant_velocity(particles: usize) -> Vec<[f32; 3]> {
    vec![[0.0; 3]; particles]
}

/// Which moving baseline a rollout is compared with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RolloutBaseline {
    Stay,
    Ballistic,
}

/// The baseline's rollout of `scene` to `frames` frames from its first `given` true frames
/// (the model's m + 1), in the layout of a learned rollout.
pub fn baseline_rollout(kind: RolloutBaseline, scene: &EvalScene, given: usize, frames: usize) -> Rollout {
    let frames = frames.min(scene.frames).max(given);
    let initial: Vec<&[f32]> = (0..given).map(|t| scene.frame(t)).collect();
    let mut history = History::from_frames(&initial[given.saturating_sub(2)..]);
    let mut positions: Vec<f32> = initial.iter().flat_map(|f| f.iter().copied()).collect();
    let step = GravityStep::of(scene);
    for _ in given..frames {
        if kind == RolloutBaseline::Ballistic {
            step.advance(&mut history, &scene.statics);
        }
        positions.extend(history.positions.iter().flatten());
    }
    Rollout {
        positions,
        frames,
        particles: scene.particles,
        step_seconds: vec![],
        blow_up: None,
    }
}

/// One particle's position and velocity after a ballistic frame from `x` at velocity `v`:
/// free fall (frame-unit gravity `g` along -y) with a dead stop at the domain's faces, on
/// landing in an obstacle cell against its normal, and at the last point outside where the
/// step enters an obstacle's `inside`: a particle faster than a cell a frame can step over the
/// surface band, and without that stop it would fall through the obstacle.
fn ballistic_next(
    x: [f32; 3],
    v: [f32; 3],
    statics: &SceneStatics,
    inside: &HashSet<[i32; 3]>,
    g: f32,
) -> ([f32; 3], [f32; 3]) {
    let mut v = v;
    v[1] -= g;
    let mut next: [f32; 3] = std::array::from_fn(|k| x[k] + v[k]);
    let n = statics.normal_grid.lookup(next);
    if dot(n, v) < 0.0 {
        (next, v) = (x, [0.0; 3]);
    } else if let Some(e) = entry(x, v, &statics.normal_grid, inside) {
        (next, v) = (e.free, [0.0; 3]);
    }
    for k in 0..3 {
        let clamped = next[k].clamp(statics.domain_min[k], statics.domain_max[k]);
        if clamped != next[k] {
            (next[k], v) = (clamped, [0.0; 3]);
        }
    }
    (next, v)
}

/// The one-step gravity baseline: each particle's acceleration (frame units) were it to take
/// the ballistic rollout's step from `h`: gravity, or what stops it dead at the domain's faces
/// and at obstacles. Beside constant velocity it shows what knowing g is worth; impacts, which
/// dominate the one-step mean, are what neither baseline knows.
pub struct GravityStep<'a> {
    inside: Cow<'a, HashSet<[i32; 3]>>,
    g: f32,
}

impl<'a> GravityStep<'a> {
    /// For the scene's obstacles and gravity (made once a scene: `interior` walks its grid).
    pub fn of(scene: &'a EvalScene) -> GravityStep<'a> {
        let statics = &scene.statics;
        GravityStep {
            inside: statics.normal_grid.interior(statics.domain_min, statics.domain_max),
            g: scene.gravity * scene.frame_dt * scene.frame_dt,
        }
    }

    /// One ballistic frame of every particle of `h`.
    fn advance(&self, h: &mut History, statics: &SceneStatics) {
        let m = h.steps;
        for i in 0..h.particles() {
            let (next, v) = ballistic_next(h.positions[i], h.velocity(i), statics, &self.inside, self.g);
            h.positions[i] = next;
            h.velocities[i * m] = v;
        }
    }

    pub fn predict(&self, h: &History, statics: &SceneStatics) -> Vec<[f32; 3]> {
        (0..h.particles())
            .map(|i| {
                let (x, v) = (h.positions[i], h.velocity(i));
                let (next, _) = ballistic_next(x, v, statics, &self.inside, self.g);
                std::array::from_fn(|k| next[k] - x[k] - v[k])
            })
            .collect()
    }
}

/// A measure on a training run's fixed training and validation scenes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainValid {
    pub train: f64,
    pub valid: f64,
}

/// The baselines on the very scenes and frames a training run evaluates: the lines its
/// learning curves must go below (written beside `log.csv` as `baselines.json`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalBaselines {
    /// Normalised one-step MSE. `gravity` is absent from runs made before it: such a run's
    /// baselines are measured again when it resumes.
    pub constant_velocity: TrainValid,
    #[serde(default)]
    pub gravity: Option<TrainValid>,
    /// Rollout position MSE.
    pub stay: TrainValid,
    pub ballistic: TrainValid,
}

impl EvalBaselines {
    /// The baselines in one line, as training prints them before its first step.
    pub fn describe(&self) -> String {
        let gravity = self
            .gravity
            .map_or("-".into(), |g| format!("train {:.3e} valid {:.3e}", g.train, g.valid));
        format!(
            "baselines on the evaluation frames: one-step constant velocity train {:.3e} valid {:.3e}, gravity \
             {gravity}; rollout stay train {:.3e} valid {:.3e}, ballistic train {:.3e} valid {:.3e}",
            self.constant_velocity.train,
            self.constant_velocity.valid,
            self.stay.train,
            self.stay.valid,
            self.ballistic.train,
            self.ballistic.valid
        )
    }

    /// On `train` and `valid`, every `stride`-th frame and rollouts of `rollout_frames` (0:
    /// the full horizon), for a model of history `m` normalised by `normaliser`.
    pub fn measure(
        train: &[EvalScene],
        valid: &[EvalScene],
        m: usize,
        stride: usize,
        rollout_frames: usize,
        normaliser: &crate::Normaliser,
    ) -> EvalBaselines {
        let over = |scenes: &[EvalScene], f: &dyn Fn(&EvalScene) -> f64| -> f64 {
            crate::metrics::mean(&scenes.iter().map(f).collect::<Vec<_>>())
        };
        let one_step = |s: &EvalScene, kind: OneStepBaseline| -> f64 {
            crate::metrics::mean_normalised(&one_step_baseline(kind, s, m, stride, normaliser))
        };
        let roll = |s: &EvalScene, kind: RolloutBaseline| -> f64 {
            let frames = if rollout_frames == 0 {
                s.frames
            } else {
                rollout_frames.min(s.frames)
            };
            let r = baseline_rollout(kind, s, m + 1, frames);
            crate::metrics::rollout_mse(&r, s, m + 1)
        };
        let both = |f: &dyn Fn(&EvalScene) -> f64| TrainValid {
            train: over(train, f),
            valid: over(valid, f),
        };
        EvalBaselines {
            constant_velocity: both(&|s| one_step(s, OneStepBaseline::ConstantVelocity)),
            gravity: Some(both(&|s| one_step(s, OneStepBaseline::Gravity))),
            stay: both(&|s| roll(s, RolloutBaseline::Stay)),
            ballistic: both(&|s| roll(s, RolloutBaseline::Ballistic)),
        }
    }

    /// The better (lower) one-step baseline on the validation scenes.
    pub fn one_step_valid(&self) -> f64 {
        self.constant_velocity
            .valid
            .min(self.gravity.map_or(f64::INFINITY, |g| g.valid))
    }

    /// The better rollout baseline on the validation scenes.
    pub fn rollout_valid(&self) -> f64 {
        self.stay.valid.min(self.ballistic.valid)
    }
}

/// Which one-step baseline a model's one-step error is compared with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OneStepBaseline {
    ConstantVelocity,
    Gravity,
}

/// The baseline's one-step errors on every `stride`-th frame of `scene` from `m` on, as
/// `metrics::one_step_errors` scores a model's.
pub fn one_step_baseline(
    kind: OneStepBaseline,
    scene: &EvalScene,
    m: usize,
    stride: usize,
    normaliser: &crate::Normaliser,
) -> Vec<crate::metrics::FrameError> {
    let gravity = (kind == OneStepBaseline::Gravity).then(|| GravityStep::of(scene));
    crate::metrics::one_step_errors(scene, m, stride, normaliser, |h, _| match &gravity {
        Some(g) => g.predict(h, &scene.statics),
        None => constant_velocity(h.particles()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dataset::NormalGrid;

    fn scene(frames: Vec<Vec<[f32; 3]>>, types: Vec<i64>, grid: NormalGrid) -> EvalScene {
        let particles = frames[0].len();
        EvalScene {
            name: "t".into(),
            statics: SceneStatics {
                types,
                domain_min: [0.0; 3],
                domain_max: [1.0; 3],
                normal_grid: grid,
                obstacle_surface: vec![],
            },
            frames: frames.len(),
            positions: frames.into_iter().flatten().flatten().collect(),
            particles,
            frame_dt: 0.1,
            gravity: 1.0,
        }
    }

    #[test]
    fn ballistic_falls_with_gravity_and_stops_at_the_floor_and_at_obstacles() {
        // dt = 0.1 s, g = 1 m/s^2: 0.01 per frame^2. Particle 0 falls freely from rest at y = 0.5;
        // particle 1 sits 0.004 above the floor; particle 2 moves in +x into an obstacle cell
        // whose normal points back at it.
        let grid = NormalGrid::from_cells(0.1, vec![[7, 5, 5]], vec![[-1.0, 0.0, 0.0]]);
        let start = vec![[0.5, 0.5, 0.5], [0.3, 0.004, 0.3], [0.65, 0.55, 0.55]];
        let moved = vec![[0.5, 0.5, 0.5], [0.3, 0.004, 0.3], [0.69, 0.55, 0.55]];
        let s = scene(
            vec![start.clone(), moved.clone(), moved.clone(), moved, start],
            vec![0, 1, 2],
            grid,
        );
        let r = baseline_rollout(RolloutBaseline::Ballistic, &s, 2, 5);
        assert_eq!(r.frames, 5);
        let at = |t: usize, i: usize| -> [f32; 3] {
            let f = r.frame(t);
            [f[3 * i], f[3 * i + 1], f[3 * i + 2]]
        };
        // y[t] = 0.5 - 0.01 (1 + 2 + ... + (t - 1)) after the given frames 0 and 1.
        for (t, drop) in [(2, 0.01), (3, 0.03), (4, 0.06)] {
            assert!((at(t, 0)[1] - (0.5 - drop)).abs() < 1e-6, "frame {t}: {:?}", at(t, 0));
        }
        assert_eq!(at(2, 1)[1], 0.0, "clamped to the floor");
        assert_eq!(at(4, 1), [0.3, 0.0, 0.3], "and stopped there");
        // 0.69 + 0.04 = 0.73 is in cell 7, against its normal: stopped at 0.69.
        assert_eq!(at(2, 2)[0], 0.69);
        // Stopped against a vertical face, it then falls along it: 0.55 - 0.01 - 0.02.
        assert_eq!(at(4, 2)[0], 0.69);
        assert!((at(4, 2)[1] - 0.52).abs() < 1e-6, "{:?}", at(4, 2));
        let stay = baseline_rollout(RolloutBaseline::Stay, &s, 2, 5);
        assert_eq!(stay.frame(4), s.frame(1), "stay keeps the last given frame");
    }

    /// Criterion: an obstacle is impenetrable to the ballistic baseline too. A particle falling
    /// onto a closed block's top at 2.2 cells a frame steps over the one-cell surface band (its
    /// landing cell is inside, with no normal to stop it), yet never ends a frame inside and
    /// rests on the top, in the band, instead of falling through to the floor.
    #[test]
    fn ballistic_stops_on_an_obstacle_it_would_step_over() {
        let (grid, inside) = crate::contact::tests::block();
        let mut frames = vec![vec![[0.45, 0.99, 0.45]], vec![[0.45, 0.78, 0.45]]];
        frames.resize(30, vec![[0.45, 0.5, 0.45]]);
        let s = scene(frames, vec![1], grid);
        let r = baseline_rollout(RolloutBaseline::Ballistic, &s, 2, 30);
        let heights: Vec<f32> = (2..30).map(|t| r.frame(t)[1]).collect();
        for (t, f) in (2..30).map(|t| (t, r.frame(t))) {
            let cell = NormalGrid::cell_of(0.1, [f[0], f[1], f[2]]);
            assert!(!inside.contains(&cell), "frame {t} inside the block at {f:?}");
        }
        assert!(
            heights.iter().all(|y| (0.6..0.7).contains(y)),
            "not resting on the top: {heights:?}"
        );
        assert!(heights.windows(2).all(|w| w[0] == w[1]), "still moving: {heights:?}");
    }

    /// Criterion: free fall's law (x'' = -g, exact on the parabola the scene's particles follow)
    /// and the floor's (a particle at rest on it does not accelerate). The gravity baseline
    /// predicts both exactly, so its error is zero; constant velocity misses g on the falling
    /// particle, g^2 per frame summed over x, y, z.
    #[test]
    fn the_gravity_one_step_baseline_is_exact_in_free_fall_and_at_rest_on_the_floor() {
        // dt = 0.1 s, g = 1 m/s^2: 0.01 a frame^2. Particle 0 falls from y = 0.9, particle 1 rests
        // on the floor.
        let frames: Vec<Vec<[f32; 3]>> = (0..8)
            .map(|t| vec![[0.5, 0.9 - 0.005 * (t * t) as f32, 0.5], [0.3, 0.0, 0.3]])
            .collect();
        let s = scene(frames, vec![0, 1], NormalGrid::empty(0.1));
        let n = crate::Normaliser::identity();
        let gravity = one_step_baseline(OneStepBaseline::Gravity, &s, 2, 1, &n);
        let still = one_step_baseline(OneStepBaseline::ConstantVelocity, &s, 2, 1, &n);
        assert_eq!(gravity.len(), 5, "frames 2..=6 have a next frame");
        for (g, c) in gravity.iter().zip(&still) {
            assert!(g.normalised < 1e-10, "frame {}: {}", g.frame, g.normalised);
            // Mean over the two particles of 0.01^2 on the falling one.
            assert!(
                (c.normalised - 0.5e-4).abs() < 1e-8,
                "frame {}: {}",
                c.frame,
                c.normalised
            );
        }
    }
}
