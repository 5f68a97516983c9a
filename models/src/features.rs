//! Per-particle inputs (paper section 3.1): the last m velocities (normalised), the obstacle
//! normal of the particle's cell, the 6 wall distances clamped to dmax and divided by it. The
//! learned type embedding is part of the network. Everything here is plain Rust on slices.

use dataset::{NormalGrid, NormalisationStats, Scene};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::config::{ModelConfig, ObstacleInput};

/// What a model needs of a scene besides its positions; fixed over a rollout.
#[derive(Debug, Clone)]
pub struct SceneStatics {
    /// Material codes, one per simulated particle.
    pub types: Vec<i64>,
    pub domain_min: [f32; 3],
    pub domain_max: [f32; 3],
    pub normal_grid: NormalGrid,
    /// Obstacle surface samples: the ghost-particle GNS's static nodes.
    pub obstacle_surface: Vec<[f32; 3]>,
}

impl SceneStatics {
    pub fn of(scene: &Scene) -> SceneStatics {
        SceneStatics {
            types: scene.particle_type.iter().map(|m| m.code() as i64).collect(),
            domain_min: scene.header.domain_min,
            domain_max: scene.header.domain_max,
            normal_grid: scene.normal_grid.clone(),
            obstacle_surface: scene.obstacle_surface.clone(),
        }
    }
}

/// Mean and std of velocities and of accelerations (frame units), f32, per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    pub velocity_mean: [f32; 3],
    pub velocity_std: [f32; 3],
    pub acceleration_mean: [f32; 3],
    pub acceleration_std: [f32; 3],
}

impl Normaliser {
    pub fn from_stats(s: &NormalisationStats) -> Normaliser {
        let f = |a: [f64; 3]| a.map(|x| x as f32);
        Normaliser {
            velocity_mean: f(s.velocity.mean),
            velocity_std: f(s.velocity.std),
            acceleration_mean: f(s.acceleration.mean),
            acceleration_std: f(s.acceleration.std),
        }
    }

    /// Identity statistics, for synthetic tests.
    pub fn identity() -> Normaliser {
        Normaliser {
            velocity_mean: [0.0; 3],
            velocity_std: [1.0; 3],
            acceleration_mean: [0.0; 3],
            acceleration_std: [1.0; 3],
        }
    }

    pub fn normalise_acceleration(&self, a: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|k| (a[k] - self.acceleration_mean[k]) / self.acceleration_std[k])
    }

    pub fn denormalise_acceleration(&self, a: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|k| a[k] * self.acceleration_std[k] + self.acceleration_mean[k])
    }
}

/// The kinematic state a prediction starts from: the current positions and the last m
/// velocities, `velocities[i * m + j]` = v[n - j] of particle i (j = 0 the most recent).
#[derive(Debug, Clone, PartialEq)]
pub struct History {
    pub positions: Vec<[f32; 3]>,
    pub velocities: Vec<[f32; 3]>,
    pub steps: usize,
}

impl History {
    /// From m + 1 consecutive frames of positions (oldest first), each `particles * 3` values.
    pub fn from_frames(frames: &[&[f32]]) -> History {
        let steps = frames.len() - 1;
        let n = frames[0].len() / 3;
        let at = |f: &[f32], i: usize| -> [f32; 3] { [f[3 * i], f[3 * i + 1], f[3 * i + 2]] };
        let last = frames[steps];
        let positions = (0..n).map(|i| at(last, i)).collect();
        let mut velocities = Vec::with_capacity(n * steps);
        for i in 0..n {
            for j in 0..steps {
                let (a, b) = (at(frames[steps - j], i), at(frames[steps - j - 1], i));
                velocities.push(std::array::from_fn(|k| a[k] - b[k]));
            }
        }
        History {
            positions,
            velocities,
            steps,
        }
    }

    pub fn particles(&self) -> usize {
        self.positions.len()
    }

    /// The particles `keep` (indices into this history), in that order.
    pub fn subset(&self, keep: &[usize]) -> History {
        let m = self.steps;
        History {
            positions: keep.iter().map(|&i| self.positions[i]).collect(),
            velocities: keep
                .iter()
                .flat_map(|&i| self.velocities[i * m..(i + 1) * m].iter().copied())
                .collect(),
            steps: m,
        }
    }

    pub fn velocity(&self, i: usize) -> [f32; 3] {
        self.velocities[i * self.steps]
    }

    /// Algorithm 1's update with the predicted acceleration: v' = v + a, x' = x + v'.
    pub fn advance(&mut self, acceleration: &[[f32; 3]]) {
        crate::profile::section("integration", || {
            let m = self.steps;
            for (i, a) in acceleration.iter().enumerate() {
                let v = self.velocities[i * m];
                let next: [f32; 3] = std::array::from_fn(|k| v[k] + a[k]);
                self.velocities[i * m..(i + 1) * m].rotate_right(1);
                self.velocities[i * m] = next;
                for k in 0..3 {
                    self.positions[i][k] += next[k];
                }
            }
        })
    }

    /// Moves every position outside the box `[lo, hi]` onto it, and makes the newest velocity
    /// the step the particle then took (x - x_prev), so the next frame starts from a velocity
    /// the walls allowed. Returns how many particles it moved.
    pub fn project_into_box(&mut self, lo: [f32; 3], hi: [f32; 3]) -> usize {
        let m = self.steps;
        let mut moved = 0;
        for (i, x) in self.positions.iter_mut().enumerate() {
            let clamped: [f32; 3] = std::array::from_fn(|k| x[k].clamp(lo[k], hi[k]));
            if clamped != *x {
                let v = &mut self.velocities[i * m];
                for k in 0..3 {
                    v[k] += clamped[k] - x[k];
                }
                *x = clamped;
                moved += 1;
            }
        }
        moved
    }

    /// GNS's random-walk noise: velocity noise accumulates over the history (each step
    /// N(0, std / sqrt(m))) and positions by its running sum, so noisy velocities stay the
    /// differences of noisy positions. Returns the noise on each particle's most recent
    /// velocity: the training target subtracts it, so the predicted next velocity is the true
    /// one (the model learns to undo velocity noise, GNS's choice).
    pub fn add_random_walk_noise(&mut self, std: f32, rng: &mut impl Rng) -> Vec<[f32; 3]> {
        let m = self.steps;
        let step = Normal::new(0.0, std / (m as f32).sqrt()).expect("finite noise std");
        let mut last = Vec::with_capacity(self.particles());
        for i in 0..self.particles() {
            let (mut walk, mut position) = ([0.0f32; 3], [0.0f32; 3]);
            for j in (0..m).rev() {
                for k in 0..3 {
                    walk[k] += step.sample(rng);
                    position[k] += walk[k];
                    self.velocities[i * m + j][k] += walk[k];
                }
            }
            for k in 0..3 {
                self.positions[i][k] += position[k];
            }
            last.push(walk);
        }
        last
    }
}

/// One feature row per particle, `config.feature_width()` values each.
pub fn particle_features(
    config: &ModelConfig,
    norm: &Normaliser,
    statics: &SceneStatics,
    history: &History,
) -> Vec<f32> {
    assert_eq!(history.steps, config.history, "history length of the model");
    let width = config.feature_width() as usize;
    let dmax = config.wall_clamp();
    let mut out = Vec::with_capacity(history.particles() * width);
    let normals = statics.normal_grid.reaching(config.normal_reach);
    for (i, p) in history.positions.iter().enumerate() {
        for j in 0..history.steps {
            let v = history.velocities[i * history.steps + j];
            out.extend((0..3).map(|k| (v[k] - norm.velocity_mean[k]) / norm.velocity_std[k]));
        }
        if config.obstacles() == ObstacleInput::Normals {
            out.extend(normals.lookup(*p));
        }
        out.extend(wall_distances(*p, statics, dmax));
    }
    out
}

/// Signed distances to the 6 faces of the domain box (positive inside), clamped to
/// [-dmax, dmax] and divided by dmax.
pub fn wall_distances(p: [f32; 3], statics: &SceneStatics, dmax: f32) -> [f32; 6] {
    let c = |d: f32| d.clamp(-dmax, dmax) / dmax;
    let (lo, hi) = (statics.domain_min, statics.domain_max);
    [
        c(p[0] - lo[0]),
        c(hi[0] - p[0]),
        c(p[1] - lo[1]),
        c(hi[1] - p[1]),
        c(p[2] - lo[2]),
        c(hi[2] - p[2]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_velocities_are_frame_differences_most_recent_first_and_advance_follows_algorithm_1() {
        let f0 = [0.0, 0.0, 0.0];
        let f1 = [0.1, 0.0, 0.0];
        let f2 = [0.3, 0.0, 0.0];
        let mut h = History::from_frames(&[&f0, &f1, &f2]);
        assert_eq!(h.positions, vec![[0.3, 0.0, 0.0]]);
        assert!((h.velocities[0][0] - 0.2).abs() < 1e-6 && (h.velocities[1][0] - 0.1).abs() < 1e-6);
        h.advance(&[[0.05, -0.01, 0.0]]);
        assert!((h.velocities[0][0] - 0.25).abs() < 1e-6, "v' = v + a");
        assert!((h.velocities[1][0] - 0.2).abs() < 1e-6, "history shifts");
        assert!(
            (h.positions[0][0] - 0.55).abs() < 1e-6 && (h.positions[0][1] + 0.01).abs() < 1e-6,
            "x' = x + v'"
        );
    }

    #[test]
    fn projection_into_the_box_moves_only_the_escaped_and_makes_their_velocity_the_step_taken() {
        // x_prev = 0.9, v = 0.3 -> x = 1.2 beyond the face at 1: projected to 1.0 with
        // v = 1.0 - 0.9 = 0.1, so the next frame's velocity is x - x_prev as Algorithm 1 has it.
        let inside = [0.5, 0.5, 0.5, 0.5, 0.5, 0.5];
        let mut h = History::from_frames(&[&[0.6, 0.5, 0.5, 0.5, 0.5, 0.5], &[0.9, 0.5, 0.5, 0.5, 0.5, 0.5]]);
        h.advance(&[[0.0; 3], [0.0; 3]]);
        assert!((h.positions[0][0] - 1.2).abs() < 1e-6);
        let before = h.positions[1];
        assert_eq!(h.project_into_box([0.0; 3], [1.0; 3]), 1);
        assert_eq!(h.positions[0], [1.0, 0.5, 0.5]);
        assert!((h.velocities[0][0] - 0.1).abs() < 1e-6, "{:?}", h.velocities[0]);
        assert_eq!(h.positions[1], before, "a particle inside is not moved");
        assert_eq!(&h.positions[1][..], &inside[3..]);
    }

    #[test]
    fn walls_are_clamped_and_scaled() {
        let statics = SceneStatics {
            types: vec![0],
            domain_min: [0.0; 3],
            domain_max: [1.0; 3],
            normal_grid: NormalGrid::empty(1.0 / 64.0),
            obstacle_surface: vec![],
        };
        let d = wall_distances([0.1, 0.5, 1.2], &statics, 0.28);
        let expected = [0.1 / 0.28, 1.0, 1.0, 1.0, 1.0, -0.2 / 0.28];
        for (a, b) in d.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{d:?}");
        }
    }

    /// The obstacle part of a particle's features: the paper's model sees a floor-like surface
    /// only from its own cell; with `normal_reach = 2` a particle two cells above it sees its
    /// normal at a third of its length (`NormalGrid::reaching`).
    #[test]
    fn a_particle_near_a_surface_sees_its_normal_only_with_a_reach() {
        let h = 1.0 / 64.0;
        let cells: Vec<[i32; 3]> = (0..64).flat_map(|i| (0..64).map(move |l| [i, 10, l])).collect();
        let statics = SceneStatics {
            types: vec![0],
            domain_min: [0.0; 3],
            domain_max: [1.0; 3],
            normal_grid: NormalGrid::from_cells(h, cells.clone(), vec![[0.0, 1.0, 0.0]; cells.len()]),
            obstacle_surface: vec![],
        };
        let y = 12.5 * h;
        let history = History::from_frames(&[&[0.5, y, 0.5][..], &[0.5, y, 0.5][..]]);
        let config = |reach: u32| {
            let mut c: ModelConfig = dataset::config_file::parse(
                "name = \"x\"\narchitecture = \"hgn\"\nmessage_passing = 1\nobstacles = \"normals\"\nhistory = 1\n",
            )
            .unwrap();
            c.normal_reach = reach;
            c
        };
        let normal = |reach: u32| {
            let f = particle_features(&config(reach), &Normaliser::identity(), &statics, &history);
            [f[3], f[4], f[5]]
        };
        assert_eq!(
            normal(0),
            [0.0; 3],
            "the paper's input: nothing two cells above the surface"
        );
        assert!(
            (normal(2)[1] - 1.0 / 3.0).abs() < 1e-6 && normal(2)[0] == 0.0,
            "{:?}",
            normal(2)
        );
    }
}
