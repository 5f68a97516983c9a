//! Means over scenes with their intervals, the paired ratios to the baselines, and the
//! per-material and obstacle-entry summaries.

use super::*;

/// A mean over scenes with its 95% bootstrap interval (None from fewer than two scenes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub mean: f64,
    pub interval: Option<(f64, f64)>,
}

impl Estimate {
    pub fn of(per_scene: &[f64]) -> Estimate {
        Estimate {
            mean: mean(per_scene),
            interval: bootstrap_interval(per_scene, 2000),
        }
    }

    /// "4.21 [3.10, 5.02]".
    pub fn text(&self) -> String {
        match self.interval {
            Some((lo, hi)) => format!("{} [{}, {}]", sig(self.mean), sig(lo), sig(hi)),
            None => sig(self.mean),
        }
    }
}

/// What a record's `walls` setting means for its survival count.
pub fn walls_text(walls: Option<Walls>) -> &'static str {
    match walls {
        Some(Walls::Project) => {
            "walls = project: every predicted particle is moved back into the box, so none can escape and survival means \
             only finite positions; the paper's rollouts have no projection"
        }
        Some(Walls::None) => "walls = none, the paper's rollout: the network's positions as predicted",
        None => "walls not recorded",
    }
}

/// Three significant digits.
pub fn sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    if x.abs() >= 1e-3 && x.abs() < 1e5 {
        format!("{x:.digits$}")
    } else {
        format!("{x:.2e}")
    }
}

/// An accuracy record read against its baselines: means over scenes with intervals, the
/// per-frame distribution of the one-step error, and the model's error as a fraction of the
/// better baseline's, paired by scene (`PairedRatio`). The better baseline is the one with
/// the lower mean over the split's scenes; the fields absent from older records read as
/// unmeasured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub scenes: usize,
    pub survived: usize,
    /// Normalised one-step MSE of the model and the baselines.
    pub one_step: Estimate,
    pub constant_velocity: Estimate,
    #[serde(default)]
    pub gravity: Option<Estimate>,
    /// The model's one-step MSE in (m/s^2)^2.
    pub one_step_physical: Estimate,
    /// The model's per-frame normalised one-step errors over all scenes: median, 90th
    /// percentile, max.
    pub frame_median: Option<f64>,
    pub frame_p90: Option<f64>,
    pub frame_max: Option<f64>,
    /// Model / better one-step baseline, per scene, and that baseline's name. Stored under
    /// another key than the ratio of means older records hold, which they read as unmeasured.
    #[serde(default, rename = "one_step_paired")]
    pub one_step_ratio: PairedRatio,
    #[serde(default)]
    pub one_step_baseline: String,
    /// The model's free-fall ratio (`metrics::FreeFall`) over the scenes with free-falling
    /// particles on the evaluated frames: 1 falls at g; both one-step baselines give ~0.
    #[serde(default)]
    pub free_fall: Option<Estimate>,
    /// Entered obstacles (`ObstacleEntries`) over the scenes whose records have the measure.
    #[serde(default)]
    pub obstacle_entries: Option<EntriesSummary>,
    /// Rollout position MSE (m^2) of the model and the baselines.
    pub rollout: Estimate,
    pub stay: Estimate,
    pub ballistic: Estimate,
    /// Model / better rollout baseline, per scene, and that baseline's name.
    #[serde(default, rename = "rollout_paired")]
    pub rollout_ratio: PairedRatio,
    #[serde(default)]
    pub rollout_baseline: String,
}

/// The better of two baselines over a split (the lower mean over its scenes), by name, and
/// the model's per-scene ratio to it. `a` and `b` are (name, per-scene values); `b` may be
/// unmeasured (empty).
pub(super) fn against_better(model: &[f64], a: (&str, &[f64]), b: (&str, &[f64])) -> (PairedRatio, String) {
    let better = if b.1.len() == model.len() && mean(b.1) < mean(a.1) {
        b
    } else {
        a
    };
    (PairedRatio::of(model, better.1), better.0.to_string())
}

/// Means over scenes of `ObstacleEntries`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct EntriesSummary {
    pub model: Estimate,
    pub ballistic: Estimate,
    pub truth: Estimate,
}

/// One material's rollout error over the scenes that hold it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MaterialSummary {
    pub material: dataset::Material,
    pub scenes: usize,
    /// Means over those scenes of the model's and the ballistic baseline's MSE on the
    /// material's particles (m^2), and of its share of each scene's rollout error.
    pub mse: Estimate,
    pub ballistic: Estimate,
    pub share: f64,
    /// Model / ballistic.
    pub ratio: f64,
}

/// Each material's rollout error over the scenes that hold it, in the order of
/// `Material::ALL`: `rows` holds at most one row per material and scene.
pub fn material_summaries(rows: &[MaterialRollout]) -> Vec<MaterialSummary> {
    dataset::Material::ALL
        .iter()
        .filter_map(|&material| {
            let rows: Vec<&MaterialRollout> = rows.iter().filter(|m| m.model.material == material).collect();
            let of = |f: fn(&MaterialRollout) -> f64| rows.iter().map(|m| f(m)).collect::<Vec<f64>>();
            let (mse, ballistic) = (
                Estimate::of(&of(|m| m.model.mse)),
                Estimate::of(&of(|m| m.ballistic_mse)),
            );
            (!rows.is_empty()).then(|| MaterialSummary {
                material,
                scenes: rows.len(),
                share: mean(&of(|m| m.model.share)),
                ratio: mse.mean / ballistic.mean,
                mse,
                ballistic,
            })
        })
        .collect()
}

/// `rollout`'s error split by material (`metrics::position_errors_by_material`) beside the
/// ballistic baseline's on the same particles, over the predicted frames up to `frames`.
pub fn material_rollouts(
    rollout: &models::trajectory::Rollout,
    ballistic: &models::trajectory::Rollout,
    scene: &EvalScene,
    given: usize,
    frames: usize,
) -> Vec<MaterialRollout> {
    position_errors_by_material(rollout, scene, given, frames)
        .into_iter()
        .zip(position_errors_by_material(ballistic, scene, given, frames))
        .map(|(model, b)| MaterialRollout {
            model,
            ballistic_mse: b.mse,
        })
        .collect()
}
