//! Ratios of two measures taken on the same scenes (a model against a baseline, or against
//! another model), with an interval that uses the pairing.
//!
//! The per-scene errors of these scenes spread over an order of magnitude (impacts dominate
//! them), while a model and a baseline on the same scene move together: the ratio's spread is
//! far narrower than either mean's, and two marginal intervals say little about it. So the
//! ratio is taken per scene, and its logarithm averaged: the estimate is the geometric mean of
//! the per-scene ratios, with a Student-t interval on the mean log-ratio. At small n the t
//! quantile widens the interval as it should (4.30 sd/sqrt(n) at n = 3, 2.78 at 5, 2.09 at
//! 20), where a percentile bootstrap over 5 scenes covers about 85% (Efron & Tibshirani 1993,
//! "An Introduction to the Bootstrap", section 13.3: its intervals are too narrow in small
//! samples); the t interval is exact when the log-ratios are normal, and the log makes the
//! heavy right tail of a ratio near-symmetric.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

/// The geometric mean over scenes of `numerator / denominator` with its paired 95% interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairedRatio {
    pub ratio: f64,
    /// exp(mean +- t(0.975, n - 1) sd / sqrt(n)) of the log-ratios; None from fewer than two
    /// scenes.
    pub interval: Option<(f64, f64)>,
    /// The scenes paired (both measures positive and finite), and those where the numerator
    /// was the lower.
    pub scenes: usize,
    pub lower: usize,
}

impl Default for PairedRatio {
    /// No scene paired: what an older record without the measure reads as.
    fn default() -> Self {
        PairedRatio {
            ratio: f64::NAN,
            interval: None,
            scenes: 0,
            lower: 0,
        }
    }
}

impl PairedRatio {
    /// Over the scenes where both values are positive and finite (a zero error has no log);
    /// `numerator[i]` and `denominator[i]` are scene i's.
    pub fn of(numerator: &[f64], denominator: &[f64]) -> PairedRatio {
        assert_eq!(numerator.len(), denominator.len(), "paired by scene");
        let logs: Vec<f64> = numerator
            .iter()
            .zip(denominator)
            .filter(|(a, b)| a.is_finite() && b.is_finite() && **a > 0.0 && **b > 0.0)
            .map(|(a, b)| (a / b).ln())
            .collect();
        let n = logs.len();
        if n == 0 {
            return PairedRatio::default();
        }
        let mean = logs.iter().sum::<f64>() / n as f64;
        let interval = (n >= 2).then(|| {
            let var = logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let t = StudentsT::new(0.0, 1.0, (n - 1) as f64)
                .expect("n - 1 >= 1 degrees of freedom")
                .inverse_cdf(0.975);
            let half = t * (var / n as f64).sqrt();
            ((mean - half).exp(), (mean + half).exp())
        });
        PairedRatio {
            ratio: mean.exp(),
            interval,
            scenes: n,
            lower: logs.iter().filter(|&&l| l < 0.0).count(),
        }
    }

    /// Whether the interval lies wholly on one side of 1: the only case in which one side may
    /// be called better.
    pub fn excludes_one(&self) -> bool {
        self.interval.is_some_and(|(lo, hi)| hi < 1.0 || lo > 1.0)
    }

    /// "0.62x [0.48, 0.80], lower on 4/5"; "-" without a paired scene.
    pub fn text(&self) -> String {
        if self.scenes == 0 {
            return "-".into();
        }
        let head = match self.interval {
            Some((lo, hi)) => format!("{:.2}x [{lo:.2}, {hi:.2}]", self.ratio),
            None => format!("{:.2}x", self.ratio),
        };
        format!("{head}, lower on {}/{}", self.lower, self.scenes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Criterion: the Student t interval of a textbook case. The log-ratios ln 2 +- d with
    /// d = (-0.1, 0, 0.1) have mean ln 2 and sd 0.1; with t(0.975, 2) = 4.303 (any t table,
    /// e.g. NIST/SEMATECH e-Handbook of Statistical Methods, table 1.3.6.7.2) the interval is
    /// 2 exp(+-4.303 x 0.1 / sqrt(3)).
    #[test]
    fn the_interval_is_students_on_the_mean_log_ratio() {
        let den = [1.0, 2.0, 4.0];
        let num: Vec<f64> = den
            .iter()
            .zip([-0.1f64, 0.0, 0.1])
            .map(|(b, d)| b * 2.0 * d.exp())
            .collect();
        let r = PairedRatio::of(&num, &den);
        assert!((r.ratio - 2.0).abs() < 1e-12, "{r:?}");
        let half = 4.302_653 * 0.1 / 3f64.sqrt();
        let (lo, hi) = r.interval.unwrap();
        assert!(
            (lo - 2.0 * (-half).exp()).abs() < 1e-5 && (hi - 2.0 * half.exp()).abs() < 1e-5,
            "{r:?}"
        );
        assert_eq!((r.scenes, r.lower), (3, 0));
        assert!(r.excludes_one());
        assert_eq!(r.text(), format!("2.00x [{:.2}, {:.2}], lower on 0/3", lo, hi));
    }

    /// The pairing is the point: a model at 0.8x a baseline on every scene has a ratio interval
    /// of zero width however far the scenes' errors spread, where the two means' marginal
    /// intervals would overlap.
    #[test]
    fn a_constant_ratio_over_spread_scenes_is_exact_and_unpaired_scenes_are_left_out() {
        let den = [0.1, 1.0, 30.0, 0.0, f64::NAN];
        let num = [0.08, 0.8, 24.0, 1.0, 1.0];
        let r = PairedRatio::of(&num, &den);
        assert_eq!((r.scenes, r.lower), (3, 3), "a zero and a NaN baseline pair nothing");
        let (lo, hi) = r.interval.unwrap();
        assert!((r.ratio - 0.8).abs() < 1e-12 && (hi - lo).abs() < 1e-9, "{r:?}");
        // One scene: a ratio but no interval, and nothing may be called better on it.
        let one = PairedRatio::of(&[1.0], &[2.0]);
        assert_eq!((one.ratio, one.interval), (0.5, None));
        assert!(!one.excludes_one());
        assert_eq!(PairedRatio::of(&[], &[]).text(), "-");
        // A ratio whose interval straddles 1 is no change.
        assert!(!PairedRatio::of(&[0.5, 2.2], &[1.0, 1.0]).excludes_one());
    }
}
