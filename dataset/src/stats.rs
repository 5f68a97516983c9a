//! Normalisation statistics of velocities and accelerations in frame units (dt = 1), the way
//! the paper (section 3.1) and GNS normalise inputs and targets.

use serde::{Deserialize, Serialize};

use crate::Scene;

/// Mean and standard deviation per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ComponentStats {
    pub mean: [f64; 3],
    pub std: [f64; 3],
    pub count: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NormalisationStats {
    /// v[t] = x[t] - x[t-1]
    pub velocity: ComponentStats,
    /// a[t] = v[t+1] - v[t]
    pub acceleration: ComponentStats,
}

/// Per-axis running mean and M2 (Welford), mergeable across scenes (Chan et al.).
#[derive(Debug, Clone, Copy, Default)]
pub struct RunningStats {
    count: u64,
    mean: [f64; 3],
    m2: [f64; 3],
}

impl RunningStats {
    pub fn push(&mut self, v: [f64; 3]) {
        self.count += 1;
        let n = self.count as f64;
        for k in 0..3 {
            let d = v[k] - self.mean[k];
            self.mean[k] += d / n;
            self.m2[k] += d * (v[k] - self.mean[k]);
        }
    }

    pub fn merge(self, other: RunningStats) -> RunningStats {
        if self.count == 0 {
            return other;
        }
        if other.count == 0 {
            return self;
        }
        let (na, nb) = (self.count as f64, other.count as f64);
        let n = na + nb;
        let mut out = RunningStats {
            count: self.count + other.count,
            ..Default::default()
        };
        for k in 0..3 {
            let d = other.mean[k] - self.mean[k];
            out.mean[k] = self.mean[k] + d * nb / n;
            out.m2[k] = self.m2[k] + other.m2[k] + d * d * na * nb / n;
        }
        out
    }

    /// Population standard deviation; a zero spread becomes 1 so normalising never divides by 0.
    pub fn finish(&self) -> ComponentStats {
        let std = std::array::from_fn(|k| {
            let s = if self.count > 0 {
                (self.m2[k] / self.count as f64).sqrt()
            } else {
                0.0
            };
            if s > 0.0 { s } else { 1.0 }
        });
        ComponentStats {
            mean: self.mean,
            std,
            count: self.count,
        }
    }
}

/// The least-squares slope of y against x; None without two points spread in x.
pub fn slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    (sxx > 0.0).then(|| points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx)
}

/// Velocity and acceleration accumulators of one scene.
pub fn scene_stats(scene: &Scene) -> (RunningStats, RunningStats) {
    let (mut vel, mut acc) = (RunningStats::default(), RunningStats::default());
    let n = scene.header.particles;
    let x = |t: usize, i: usize, k: usize| scene.positions[(t * n + i) * 3 + k] as f64;
    for t in 1..scene.header.frames {
        for i in 0..n {
            let v: [f64; 3] = std::array::from_fn(|k| x(t, i, k) - x(t - 1, i, k));
            vel.push(v);
            if t + 1 < scene.header.frames {
                acc.push(std::array::from_fn(|k| {
                    x(t + 1, i, k) - 2.0 * x(t, i, k) + x(t - 1, i, k)
                }));
            }
        }
    }
    (vel, acc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_slope_of_a_line_is_its_gradient_and_needs_spread_in_x() {
        let line: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 3.0 - 2.5 * i as f64)).collect();
        assert!((slope(&line).unwrap() + 2.5).abs() < 1e-12);
        assert_eq!(slope(&[(1.0, 2.0), (1.0, 5.0)]), None);
        assert_eq!(slope(&[(1.0, 2.0)]), None);
    }

    #[test]
    fn merged_stats_equal_stats_of_all_values() {
        let values: Vec<[f64; 3]> = (0..100)
            .map(|i| [i as f64, (i * i % 7) as f64, -(i as f64) / 3.0])
            .collect();
        let mut all = RunningStats::default();
        values.iter().for_each(|v| all.push(*v));
        let (mut a, mut b) = (RunningStats::default(), RunningStats::default());
        values[..37].iter().for_each(|v| a.push(*v));
        values[37..].iter().for_each(|v| b.push(*v));
        let (x, y) = (all.finish(), a.merge(b).finish());
        for k in 0..3 {
            assert!((x.mean[k] - y.mean[k]).abs() < 1e-12);
            assert!((x.std[k] - y.std[k]).abs() < 1e-12);
        }
        assert_eq!(x.count, 100);
        // Population std of 0..99 is sqrt((100^2 - 1) / 12).
        assert!((x.std[0] - ((100.0f64 * 100.0 - 1.0) / 12.0).sqrt()).abs() < 1e-9);
    }
}
