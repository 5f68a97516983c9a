//! Every rollout measure beyond the paper's (the parent module holds those), each as its source
//! defines it or under a name of its own:
//!
//! - LagrangeBench's (`lagrangebench/evaluate/metrics.py`): the position MSE of a frame, the
//!   mean over particles *and dimensions* (a third of the paper's, which sums over x, y, z);
//!   MSE@h, the mean of it over the first h predicted frames, reported only where more than h
//!   frames were predicted; the kinetic-energy error, the mean over every 10th predicted frame
//!   of the squared difference of E = dx^3 sum_i |v_i|^2 (v = frame difference / dt, no 1/2,
//!   dx the particle spacing) between prediction and truth.
//! - The debiased Sinkhorn divergence averaged over every 10th predicted frame as LagrangeBench
//!   does, but with a fixed regularisation (dx / 2)^2 instead of ott's default: named
//!   "Sinkhorn divergence (eps fixed)".
//! - The diverged-rollout rule (ours): a rollout that blew up keeps a score for the frames it
//!   never reached, each at the larger of its last reached frame's error and the stay
//!   baseline's error there; and any ranking puts every rollout that survived ahead of every
//!   one that did not (`RolloutScore`).
//! - The bootstrap interval of a mean over scenes.

use std::cmp::Ordering;

use super::EvalScene;
use crate::trajectory::Rollout;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// LagrangeBench's frame stride for the Sinkhorn divergence and the kinetic energy.
pub const LAGRANGEBENCH_STRIDE: usize = 10;

/// LagrangeBench's MSE of one frame from the paper's (which sums over the three dimensions).
pub fn lagrangebench_mse(paper_mse: f64) -> f64 {
    paper_mse / 3.0
}

/// MSE@h for each `h`: the mean of the per-frame `errors` (predicted frames, in order) over the
/// first h; `None` unless more than h frames were predicted (LagrangeBench's `i < len`).
pub fn horizon_mse(errors: &[f64], horizons: &[usize]) -> Vec<Option<f64>> {
    horizons
        .iter()
        .map(|&h| (h >= 1 && h < errors.len()).then(|| super::mean(&errors[..h])))
        .collect()
}

/// The per-frame position errors of a rollout over `predicted` frames: those it reached, then
/// for each frame it never reached the larger of its last reached frame's error and the stay
/// baseline's error at that frame (`stay[k]`, frame k after the given ones). A rollout that
/// blew up on its first predicted frame scores the stay baseline's errors.
pub fn scored_errors(reached: &[f64], stay: &[f64], predicted: usize) -> Vec<f64> {
    let last = reached.last().copied().unwrap_or(0.0);
    (0..predicted)
        .map(|k| {
            reached
                .get(k)
                .copied()
                .unwrap_or_else(|| last.max(stay.get(k).copied().unwrap_or(last)))
        })
        .collect()
}

/// How rollouts rank: every survivor ahead of every diverged rollout, then by error. A model
/// that diverges early cannot rank ahead of a stable one by having fewer frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutScore {
    /// Rollouts that blew up, of those scored.
    pub diverged: usize,
    pub mse: f64,
}

impl RolloutScore {
    pub fn rank(&self, other: &RolloutScore) -> Ordering {
        self.diverged.cmp(&other.diverged).then(self.mse.total_cmp(&other.mse))
    }
}

/// The share of particles inside an obstacle at some frame of `frames` (ours): in a cell of
/// `inside` (the cells its surface closes off, `dataset::NormalGrid::enclosed`, the surface's own
/// cells not among them) of size `cell_size`. The solver's particles never enter one (its
/// boundary condition stops them at the surface); a learned model's that miss the surface fall
/// through it and out of its underside.
pub fn obstacle_entries<'a>(
    frames: impl IntoIterator<Item = &'a [f32]>,
    inside: &std::collections::HashSet<[i32; 3]>,
    cell_size: f32,
) -> f64 {
    let mut entered: Vec<bool> = Vec::new();
    for frame in frames {
        entered.resize(frame.len() / 3, false);
        for (i, p) in frame.chunks_exact(3).enumerate() {
            let cell = dataset::NormalGrid::cell_of(cell_size, [p[0], p[1], p[2]]);
            entered[i] |= inside.contains(&cell);
        }
    }
    entered.iter().filter(|&&e| e).count() as f64 / entered.len().max(1) as f64
}

/// LagrangeBench's kinetic energy of a frame: dx^3 sum_i |(x[t+1] - x[t]) / dt|^2.
pub fn kinetic_energy(next: &[f32], now: &[f32], dt: f64, spacing: f64) -> f64 {
    let sum: f64 = next.iter().zip(now).map(|(a, b)| ((a - b) as f64 / dt).powi(2)).sum();
    spacing.powi(3) * sum
}

/// The predicted frames LagrangeBench's strided measures read: every `stride`-th, from the
/// first predicted (`given`) up to, not including, the last predicted frame of both rollouts.
fn strided_frames(given: usize, frames: usize, stride: usize) -> impl Iterator<Item = usize> {
    (given..frames.saturating_sub(1)).step_by(stride.max(1))
}

/// LagrangeBench's kinetic-energy error over the frames the rollout reached.
pub fn kinetic_energy_error(rollout: &Rollout, truth: &EvalScene, given: usize, spacing: f64) -> f64 {
    let dt = truth.frame_dt as f64;
    let squared: Vec<f64> = strided_frames(given, rollout.frames, LAGRANGEBENCH_STRIDE)
        .map(|t| {
            let p = kinetic_energy(rollout.frame(t + 1), rollout.frame(t), dt, spacing);
            let q = kinetic_energy(truth.frame(t + 1), truth.frame(t), dt, spacing);
            (p - q).powi(2)
        })
        .collect();
    super::mean(&squared)
}

/// Half the mean squared displacement per frame: the stability suite's energy proxy (unit
/// masses, frame units; not LagrangeBench's kinetic energy).
pub fn specific_kinetic_energy(now: &[f32], before: &[f32]) -> f64 {
    let n = (now.len() / 3).max(1) as f64;
    0.5 * now
        .iter()
        .zip(before)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum::<f64>()
        / n
}

/// The 95% percentile-bootstrap interval of the mean of `values` (one per scene), from
/// `resamples` resamples drawn from a fixed seed: equal inputs give equal intervals.
pub fn bootstrap_interval(values: &[f64], resamples: usize) -> Option<(f64, f64)> {
    if values.len() < 2 {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let mut means: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            (0..values.len())
                .map(|_| values[rng.random_range(0..values.len())])
                .sum::<f64>()
                / values.len() as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    Some((at(0.025), at(0.975)))
}

/// The q-quantile (0..=1) of `values` by the nearest rank; `None` for no values.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((q.clamp(0.0, 1.0) * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)])
}

/// Entropic optimal-transport cost between uniform point clouds with squared-distance cost,
/// by log-domain Sinkhorn iterations (stable for small `epsilon`).
fn entropic_cost(x: &[[f32; 3]], y: &[[f32; 3]], epsilon: f64, iterations: usize) -> f64 {
    let (n, m) = (x.len(), y.len());
    let cost = |i: usize, j: usize| super::squared_distance(&x[i], &y[j]);
    let (log_a, log_b) = (-(n as f64).ln(), -(m as f64).ln());
    let (mut f, mut g) = (vec![0.0f64; n], vec![0.0f64; m]);
    let softmin = |values: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = values.collect();
        let top = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        top + v.iter().map(|z| (z - top).exp()).sum::<f64>().ln()
    };
    for _ in 0..iterations {
        f = (0..n)
            .into_par_iter()
            .map(|i| -epsilon * softmin(&mut (0..m).map(|j| (g[j] - cost(i, j)) / epsilon + log_b)))
            .collect();
        g = (0..m)
            .into_par_iter()
            .map(|j| -epsilon * softmin(&mut (0..n).map(|i| (f[i] - cost(i, j)) / epsilon + log_a)))
            .collect();
    }
    // At convergence the dual objective <f, a> + <g, b> is the entropic cost.
    f.iter().sum::<f64>() / n as f64 + g.iter().sum::<f64>() / m as f64
}

/// Every k-th point so that at most `max_points` remain: the O(n^2) transport stays bounded.
fn thin(points: &[[f32; 3]], max_points: usize) -> Vec<[f32; 3]> {
    let step = points.len().div_ceil(max_points.max(1)).max(1);
    points.iter().step_by(step).copied().collect()
}

/// Debiased Sinkhorn divergence S = W(x, y) - W(x, x) / 2 - W(y, y) / 2 (zero for equal clouds,
/// close to the squared shift for a translated one when `epsilon` is small).
pub fn sinkhorn_divergence(x: &[[f32; 3]], y: &[[f32; 3]], epsilon: f64, max_points: usize) -> f64 {
    if x.is_empty() || y.is_empty() {
        return 0.0;
    }
    let (x, y) = (thin(x, max_points), thin(y, max_points));
    let iterations = 100;
    entropic_cost(&x, &y, epsilon, iterations)
        - 0.5 * entropic_cost(&x, &x, epsilon, iterations)
        - 0.5 * entropic_cost(&y, &y, epsilon, iterations)
}

/// The Sinkhorn divergence between prediction and truth averaged over every 10th predicted
/// frame the rollout reached (LagrangeBench's frames; our fixed `epsilon`).
pub fn strided_sinkhorn(rollout: &Rollout, truth: &EvalScene, given: usize, epsilon: f64, max_points: usize) -> f64 {
    let values: Vec<f64> = strided_frames(given, rollout.frames, LAGRANGEBENCH_STRIDE)
        .map(|t| {
            sinkhorn_divergence(
                &dataset::triples(rollout.frame(t)),
                &dataset::triples(truth.frame(t)),
                epsilon,
                max_points,
            )
        })
        .collect();
    super::mean(&values)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SceneStatics;
    use crate::metrics::{mean, position_errors, position_errors_by_material};

    fn cloud(n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let h = |b: f32| ((i as f32 + 1.0) * b).fract();
                [
                    0.4 + 0.1 * h(0.754877),
                    0.4 + 0.1 * h(0.569840),
                    0.4 + 0.1 * h(0.438202),
                ]
            })
            .collect()
    }

    #[test]
    fn sinkhorn_divergence_is_zero_for_equal_clouds_and_the_squared_shift_for_a_translation() {
        let x = cloud(300);
        assert!(sinkhorn_divergence(&x, &x, 1e-4, 500).abs() < 1e-9);
        let d = [0.02f32, -0.01, 0.0];
        let y: Vec<[f32; 3]> = x.iter().map(|p| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]).collect();
        let s = sinkhorn_divergence(&x, &y, 1e-5, 500);
        let shift2 = (d[0] * d[0] + d[1] * d[1]) as f64;
        assert!((s - shift2).abs() < 0.1 * shift2, "{s} vs {shift2}");
        assert!(
            (sinkhorn_divergence(&y, &x, 1e-5, 500) - s).abs() < 1e-3 * s,
            "symmetric"
        );
        // A permutation of the same points is the same cloud.
        let mut z = x.clone();
        z.reverse();
        assert!(sinkhorn_divergence(&x, &z, 1e-4, 500).abs() < 1e-9);
    }

    fn scene(frames: Vec<Vec<[f32; 3]>>) -> EvalScene {
        let particles = frames[0].len();
        EvalScene {
            name: "t".into(),
            statics: SceneStatics {
                types: vec![0; particles],
                domain_min: [0.0; 3],
                domain_max: [1.0; 3],
                normal_grid: dataset::NormalGrid::empty(1.0),
                obstacle_surface: vec![],
            },
            frames: frames.len(),
            positions: frames.into_iter().flatten().flatten().collect(),
            particles,
            frame_dt: 0.5,
            gravity: 0.0,
        }
    }

    #[test]
    fn the_rollout_error_splits_by_material_into_shares_that_add_up_to_the_whole() {
        // Truth at rest; two water particles and one sand particle. From the first predicted
        // frame on, water particle 0 is off by 0.1 along x and the sand particle by 0.2 along y:
        // water's MSE (0.01 + 0) / 2, sand's 0.04, and of each frame's summed error 0.05 water
        // holds 0.01 (a share of 0.2) and sand 0.04 (0.8).
        let at_rest = vec![[0.5, 0.5, 0.5], [0.2, 0.2, 0.2], [0.7, 0.1, 0.3]];
        let mut truth = scene(vec![at_rest.clone(); 5]);
        truth.statics.types = vec![0, 0, 1];
        let off = vec![[0.6, 0.5, 0.5], [0.2, 0.2, 0.2], [0.7, 0.3, 0.3]];
        let frames = [vec![at_rest.clone(), at_rest], vec![off; 3]].concat();
        let r = Rollout {
            positions: frames.into_iter().flatten().flatten().collect(),
            frames: 5,
            particles: 3,
            step_seconds: vec![],
            blow_up: None,
        };
        let split = position_errors_by_material(&r, &truth, 2, 5);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-5 * b.max(1e-3);
        assert_eq!(split.len(), 2, "no snow in the scene: no snow row");
        let (water, sand) = (split[0], split[1]);
        assert_eq!((water.material, water.particles), (dataset::Material::Water, 2));
        assert_eq!((sand.material, sand.particles), (dataset::Material::Sand, 1));
        assert!(close(water.mse, 0.005) && close(sand.mse, 0.04), "{split:?}");
        assert!(close(water.share, 0.2) && close(sand.share, 0.8), "{split:?}");
        // The particle-weighted mean of the materials' MSEs is the rollout's position MSE.
        let weighted = (2.0 * water.mse + sand.mse) / 3.0;
        assert!(close(weighted, mean(&position_errors(&r, &truth, 2))));
        // Only the frames up to `frames` count: a rollout that blew up after frame 2 has one.
        let short = position_errors_by_material(&r, &truth, 2, 3);
        assert!(close(short[1].mse, 0.04));
    }

    #[test]
    fn lagrangebench_measures_follow_their_definitions_on_a_hand_computed_drift() {
        // Truth at rest over 24 frames; after 2 given frames the prediction drifts by 0.01 per
        // frame along x: predicted frame k (k = 1, 2, ...) is off by 0.01 k.
        let truth = scene((0..24).map(|_| vec![[0.5, 0.5, 0.5], [0.2, 0.2, 0.2]]).collect());
        let pred: Vec<Vec<[f32; 3]>> = (0..24)
            .map(|t| {
                let dx = 0.01 * (t as f32 - 1.0).max(0.0);
                vec![[0.5 + dx, 0.5, 0.5], [0.2 + dx, 0.2, 0.2]]
            })
            .collect();
        let p = scene(pred);
        let r = Rollout {
            positions: p.positions.clone(),
            frames: 24,
            particles: 2,
            step_seconds: vec![],
            blow_up: None,
        };
        // The paper's per-frame MSE sums over x, y, z: (0.01 k)^2; LagrangeBench's is a third.
        let paper = position_errors(&r, &truth, 2);
        assert_eq!(paper.len(), 22);
        let lb: Vec<f64> = paper.iter().map(|&e| lagrangebench_mse(e)).collect();
        let e = |k: f64| (0.01 * k).powi(2) / 3.0;
        // Positions are f32: relative agreement to 1e-4.
        let close = |a: f64, b: f64| (a - b).abs() < 1e-4 * b;
        assert!(close(lb[0], e(1.0)) && close(lb[4], e(5.0)), "{lb:?}");
        let h = horizon_mse(&lb, &[1, 5, 22]);
        assert!(close(h[0].unwrap(), e(1.0)));
        let five = (1..=5).map(|k| e(k as f64)).sum::<f64>() / 5.0;
        assert!(close(h[1].unwrap(), five));
        assert_eq!(h[2], None, "22 predicted frames: MSE@22 needs more than 22");
        // Kinetic energy: predicted velocity 0.01 / 0.5 = 0.02 m/s per particle from the first
        // predicted frame on, the truth's 0: E = s^3 * 2 * 0.02^2 with spacing s = 0.1, at the
        // predicted frames 2, 12, 22 (every 10th of the 22, the last excluded as LagrangeBench's
        // [0:-1:10] does).
        let ke = kinetic_energy_error(&r, &truth, 2, 0.1);
        let expected = (1e-3 * 2.0 * 0.02f64.powi(2)).powi(2);
        assert!((ke - expected).abs() < 1e-3 * expected, "{ke} vs {expected}");
        assert_eq!(strided_frames(2, 24, 10).collect::<Vec<_>>(), vec![2, 12, 22]);
    }

    #[test]
    fn a_rollout_that_blew_up_is_scored_on_every_frame_and_never_ranks_ahead_of_a_survivor() {
        // It reached 3 of 6 predicted frames with small errors; the stay baseline's errors grow.
        let reached = [0.1, 0.2, 0.3];
        let stay = [0.05, 0.1, 0.2, 0.4, 0.8, 1.6];
        let scored = scored_errors(&reached, &stay, 6);
        assert_eq!(
            scored,
            vec![0.1, 0.2, 0.3, 0.4, 0.8, 1.6],
            "the larger of its last error and the stay baseline's"
        );
        assert_eq!(scored_errors(&[0.5], &[0.1, 0.2, 0.9], 3), vec![0.5, 0.5, 0.9]);
        assert_eq!(
            scored_errors(&[], &[0.1, 0.2], 2),
            vec![0.1, 0.2],
            "blew up at once: the stay baseline's"
        );
        // A stable model with a higher error on every frame still ranks ahead.
        let diverged = RolloutScore {
            diverged: 1,
            mse: mean(&scored),
        };
        let stable = RolloutScore { diverged: 0, mse: 10.0 };
        assert_eq!(stable.rank(&diverged), Ordering::Less);
        assert_eq!(
            RolloutScore { diverged: 0, mse: 1.0 }.rank(&stable),
            Ordering::Less,
            "then by error"
        );
    }

    #[test]
    fn bootstrap_interval_and_quantiles_of_hand_made_values() {
        let v = [1.0, 2.0, 3.0, 4.0, 10.0];
        let (lo, hi) = bootstrap_interval(&v, 2000).unwrap();
        assert!(lo < 4.0 && 4.0 < hi, "the mean 4 lies inside ({lo}, {hi})");
        assert!(
            lo >= 1.0 && hi <= 10.0,
            "a mean of resampled values stays within their range"
        );
        assert_eq!(bootstrap_interval(&[3.0, 3.0, 3.0], 100), Some((3.0, 3.0)));
        assert_eq!(bootstrap_interval(&[3.0], 100), None, "no interval from one scene");
        assert_eq!(quantile(&v, 0.5), Some(3.0));
        assert_eq!(quantile(&v, 1.0), Some(10.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    /// A particle that passes through a box's inside counts once, whatever the frames it spends
    /// there; one that stops on its top, in the surface's own cells, never does.
    #[test]
    fn obstacle_entries_count_the_particles_that_reach_an_obstacles_inside() {
        let inside: std::collections::HashSet<[i32; 3]> = [[3, 3, 3], [3, 2, 3]].into_iter().collect();
        let h = 0.1f32;
        let at = |j: f32| [0.35, j * h + 0.05, 0.35];
        // Particle 0 falls through (cells y 5, 3, 2, 0), particle 1 stops at y = 4 (the top's
        // surface cell), particle 2 is elsewhere.
        let frames: Vec<Vec<f32>> = [[5.0, 5.0], [3.0, 4.0], [2.0, 4.0], [0.0, 4.0]]
            .iter()
            .map(|[a, b]| [at(*a), at(*b), [0.95, 0.05, 0.95]].concat())
            .collect();
        let share = obstacle_entries(frames.iter().map(Vec::as_slice), &inside, h);
        assert!((share - 1.0 / 3.0).abs() < 1e-12, "{share}");
        assert_eq!(obstacle_entries(frames[..1].iter().map(Vec::as_slice), &inside, h), 0.0);
    }
}
