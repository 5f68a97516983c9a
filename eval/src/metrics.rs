//! Rollout metrics beyond the paper's, as LagrangeBench reports them: position MSE over the
//! first h predicted frames, the debiased Sinkhorn divergence between predicted and true particle
//! clouds, and the error of the kinetic energy. The one-step and full-rollout MSE are
//! `models::metrics` (defined once, used in training too).

use models::metrics::EvalScene;
use models::rollout::Rollout;
use rayon::prelude::*;

/// Position MSE averaged over the first `h` predicted frames, for each `h`, from the per-frame
/// errors (`models::metrics::position_errors`); `None` where the rollout stopped before `h`.
pub fn horizon_mse(errors: &[f64], horizons: &[usize]) -> Vec<Option<f64>> {
    horizons.iter().map(|&h| (h >= 1 && h <= errors.len()).then(|| models::metrics::mean(&errors[..h]))).collect()
}

/// Kinetic energy per particle, 0.5 |x[t] - x[t-1]|^2 averaged over particles (unit masses,
/// frame units).
pub fn kinetic_energy(now: &[f32], before: &[f32]) -> f64 {
    let n = (now.len() / 3).max(1) as f64;
    0.5 * now.iter().zip(before).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>() / n
}

/// Mean over the predicted frames of the squared difference between predicted and true
/// kinetic energy.
pub fn kinetic_energy_error(rollout: &Rollout, truth: &EvalScene, given: usize) -> f64 {
    let squared: Vec<f64> = (given.max(1)..rollout.frames)
        .map(|t| {
            let p = kinetic_energy(rollout.frame(t), rollout.frame(t - 1));
            let q = kinetic_energy(truth.frame(t), truth.frame(t - 1));
            (p - q).powi(2)
        })
        .collect();
    models::metrics::mean(&squared)
}

/// Entropic optimal-transport cost between uniform point clouds with squared-distance cost,
/// by log-domain Sinkhorn iterations (stable for small `epsilon`).
fn entropic_cost(x: &[[f32; 3]], y: &[[f32; 3]], epsilon: f64, iterations: usize) -> f64 {
    let (n, m) = (x.len(), y.len());
    let cost = |i: usize, j: usize| (0..3).map(|k| ((x[i][k] - y[j][k]) as f64).powi(2)).sum::<f64>();
    let (log_a, log_b) = (-(n as f64).ln(), -(m as f64).ln());
    let (mut f, mut g) = (vec![0.0f64; n], vec![0.0f64; m]);
    let softmin = |values: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = values.collect();
        let top = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        top + v.iter().map(|z| (z - top).exp()).sum::<f64>().ln()
    };
    for _ in 0..iterations {
        f = (0..n).into_par_iter().map(|i| -epsilon * softmin(&mut (0..m).map(|j| (g[j] - cost(i, j)) / epsilon + log_b))).collect();
        g = (0..m).into_par_iter().map(|j| -epsilon * softmin(&mut (0..n).map(|i| (f[i] - cost(i, j)) / epsilon + log_a))).collect();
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

#[cfg(test)]
mod tests {
    use super::*;
    use models::SceneStatics;

    fn cloud(n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let h = |b: f32| ((i as f32 + 1.0) * b).fract();
                [0.4 + 0.1 * h(0.754877), 0.4 + 0.1 * h(0.569840), 0.4 + 0.1 * h(0.438202)]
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
        assert!((sinkhorn_divergence(&y, &x, 1e-5, 500) - s).abs() < 1e-3 * s, "symmetric");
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
        }
    }

    #[test]
    fn horizon_mse_and_kinetic_energy_error_follow_their_definitions() {
        // Truth at rest; the prediction drifts by 0.01 per frame along x after 2 given frames.
        let truth = scene((0..6).map(|_| vec![[0.5, 0.5, 0.5], [0.2, 0.2, 0.2]]).collect());
        let pred: Vec<Vec<[f32; 3]>> = (0..6)
            .map(|t| {
                let dx = 0.01 * (t as f32 - 1.0).max(0.0);
                vec![[0.5 + dx, 0.5, 0.5], [0.2 + dx, 0.2, 0.2]]
            })
            .collect();
        let p = scene(pred);
        let r = Rollout { positions: p.positions.clone(), frames: 6, particles: 2, step_seconds: vec![], blow_up: None };
        let h = horizon_mse(&models::metrics::position_errors(&r, &truth, 2), &[1, 2, 4, 5]);
        let e = |k: f64| (0.01 * k).powi(2);
        assert!((h[0].unwrap() - e(1.0)).abs() < 1e-9);
        assert!((h[1].unwrap() - (e(1.0) + e(2.0)) / 2.0).abs() < 1e-9);
        assert!((h[2].unwrap() - (e(1.0) + e(2.0) + e(3.0) + e(4.0)) / 4.0).abs() < 1e-9);
        assert_eq!(h[3], None, "only 4 frames were predicted");
        // Predicted kinetic energy 0.5 * 0.01^2 per particle from frame 2 on, the truth's 0.
        let ke = kinetic_energy_error(&r, &truth, 2);
        assert!((ke - (0.5f64 * 1e-4).powi(2)).abs() < 1e-12, "{ke}");
    }
}
