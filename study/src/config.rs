//! The bench config (`configs/bench/*.toml`): which datasets, which models with which training
//! budgets, and how much of each measurement the study makes. `quick` is `make bench`; `paper`
//! is the same study at the paper's size.

use std::path::PathBuf;

use dataset::config_file::ConfigFile;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchConfig {
    /// Names the results folder (`results/<name>`).
    pub name: String,
    pub datasets: Datasets,
    /// The datasets the models train on: "obstacles", "no-obstacles" or both.
    pub train_on: Vec<DatasetKind>,
    pub models: Vec<ModelEntry>,
    pub accuracy: AccuracyPlan,
    pub timing: TimingPlan,
    pub solver: SolverPlan,
    pub sweep: SweepPlan,
    pub scaling: ScalingPlan,
    pub stability: StabilityPlan,
    /// The solver's physics checks (`harness bench physics`); none without the table.
    #[serde(default)]
    pub physics: Option<PhysicsPlan>,
    /// The models again at equal training steps and at equal training seconds, on one set of
    /// frames for all; none without the table.
    #[serde(default)]
    pub budgets: Option<BudgetsPlan>,
    /// The MPM against itself from displaced starts (`harness predictability`): the floor
    /// under the rollout figures; none without the table.
    #[serde(default)]
    pub predictability: Option<PredictabilityPlan>,
}

/// Twins of the main model's dataset's scenes, each started with every particle displaced by
/// each of `displacements` (m), scored from the main model's given frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictabilityPlan {
    pub split: dataset::Split,
    pub scenes: usize,
    pub displacements: Vec<f64>,
}

/// Every trained model at the smallest budget's steps and at the quickest run's training
/// seconds, from the weights its run kept on the way (`snapshot_every`, `snapshot_at`, which
/// the bench sets), each evaluated on the same scenes and frames: few enough for GNS's cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BudgetsPlan {
    pub split: dataset::Split,
    pub scenes: usize,
    /// One-step MSE over every N-th frame.
    pub frame_stride: usize,
    /// Frames of each rollout, the given ones included.
    pub rollout_frames: usize,
    /// The frame the rollouts' given frames start at: the scenes open in free fall, where the
    /// ballistic baseline is exact (1e-11 m^2 over quick's first 12 frames) and a ratio to it
    /// says nothing.
    #[serde(default)]
    pub rollout_start: usize,
    /// Weights each run keeps, evenly spaced over its steps (and at the smallest budget's
    /// steps): how finely a wall time can be matched, the same for a run of 12 steps as for
    /// one of 500.
    pub snapshots: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsPlan {
    /// Simulated seconds per scene (the tests use 1).
    pub seconds: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    Obstacles,
    NoObstacles,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Datasets {
    pub obstacles: PathBuf,
    pub no_obstacles: PathBuf,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    /// Model config (configs/model/*.toml).
    pub config: PathBuf,
    /// Training budget (configs/train/*.toml).
    pub budget: PathBuf,
    /// Accuracy: at most this many scenes per split (default: `accuracy.scenes`).
    #[serde(default)]
    pub eval_scenes: Option<usize>,
    /// Accuracy: frames of each rollout, the given ones included (default: the full horizon).
    #[serde(default)]
    pub eval_frames: Option<usize>,
    /// Accuracy: one-step MSE over every N-th frame (default: `accuracy.frame_stride`).
    #[serde(default)]
    pub eval_frame_stride: Option<usize>,
    /// Whether the stability suite runs this model (a model seconds a frame would take hours).
    #[serde(default = "yes")]
    pub stability: bool,
    /// Further training seeds: each trains as a run of its own, `<model>-seed<N>` (the budget
    /// with `seed = N`), and is evaluated beside the first, for the seed spread the report gives
    /// beside the intervals over scenes. The other stages use the first seed's run only.
    #[serde(default)]
    pub seeds: Vec<u64>,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccuracyPlan {
    pub splits: Vec<dataset::Split>,
    pub scenes: usize,
    /// Scenes of the test split, where it is held out (the dataset's `test_seed`): 20 or more
    /// for a paired interval worth citing. Absent: `scenes`. A model's `eval_scenes` wins.
    #[serde(default)]
    pub test_scenes: Option<usize>,
    /// Each model evaluated again with each of these walls (`models::Walls`), on its own
    /// weights, beside its own config's: `none` is the paper's rollout, which the default
    /// projection into the box is not.
    #[serde(default)]
    pub walls: Vec<models::Walls>,
    /// One-step MSE over every N-th frame.
    pub frame_stride: usize,
}

impl AccuracyPlan {
    /// How many scenes of `split` are evaluated.
    pub fn scenes_of(&self, split: dataset::Split) -> usize {
        match split {
            dataset::Split::Test => self.test_scenes.unwrap_or(self.scenes),
            _ => self.scenes,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingPlan {
    pub scenes: usize,
    /// Every N-th frame of those scenes.
    pub stride: usize,
    pub seconds_per_phase: f64,
    /// Model configs timed on each dataset; the ghost-particle GNS only where obstacles are.
    pub models: Vec<PathBuf>,
}

/// The MPM against HGN on scenes with `groups_factor` times the particle groups.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverPlan {
    pub groups_factor: usize,
    pub scenes: u32,
    pub frames: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepPlan {
    /// Training budget of every sweep point (the trained models are on the plot too).
    pub budget: PathBuf,
    /// Variants of the first model: a name and the settings that differ.
    pub variants: Vec<SweepVariant>,
    /// The MPM at coarser settings, against the dataset's own.
    pub mpm: Vec<MpmVariant>,
    /// Each trained HGN again in these precisions, on its own weights (no training).
    #[serde(default)]
    pub precisions: Vec<models::Precision>,
    /// Each trained HGN again with these walls, on its own weights (`walls = "none"`: the
    /// network's rollout without the projection into the domain).
    #[serde(default)]
    pub walls: Vec<models::Walls>,
    /// The main model trained again at each of these frames a step (on its own budget, its
    /// training data strided by `dataset::stride`); each divides the largest. Every point of the
    /// sweep is then given the truth to frame m times the largest (`sweep::SweepWindow`).
    #[serde(default)]
    pub strides: Vec<usize>,
    /// Validation scenes the sweep's errors are taken on, and the frames of the scenes the
    /// points are scored in (the given ones included).
    pub scenes: usize,
    pub rollout_frames: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepVariant {
    pub name: String,
    #[serde(default)]
    pub message_passing: Option<usize>,
    #[serde(default)]
    pub levels: Option<usize>,
    #[serde(default)]
    pub latent: Option<i64>,
}

/// The solver with a larger CFL number (fewer, longer substeps) on the same scenes. (A coarser
/// grid would move the particles: the sampler's clearances follow the cell size.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpmVariant {
    pub name: String,
    pub cfl: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScalingPlan {
    /// Particle counts (in the unit domain).
    pub particles: Vec<usize>,
    /// Domain sides at `extent_particles` particles.
    pub extents: Vec<f32>,
    pub extent_particles: usize,
    /// Obstacles per scene (each a small dataset generated for it).
    pub obstacles: Vec<usize>,
    /// Timed frames per point.
    pub frames: usize,
    /// A point whose previous size predicts more than this many seconds a frame is skipped.
    pub max_seconds_per_frame: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StabilityPlan {
    /// The long rollout is this many times the dataset's horizon.
    pub long_factor: usize,
    /// Frames of every other case.
    pub frames: usize,
}

/// The largest time stride a sweep trains at: 16 frames a step is 0.27 s at 60 frames a second,
/// most of a scene's motion in one step.
pub const MAX_STRIDE: usize = 16;

impl ConfigFile for BenchConfig {
    fn check(&self) -> Result<(), String> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            return Err(format!("name {:?} must be a plain folder name", self.name));
        }
        if self.models.is_empty() {
            return Err("models: at least one model".into());
        }
        if self.train_on.is_empty() {
            return Err("train_on: at least one dataset".into());
        }
        for (what, v) in [
            ("accuracy.scenes", self.accuracy.scenes),
            ("accuracy.test_scenes", self.accuracy.test_scenes.unwrap_or(1)),
            ("accuracy.frame_stride", self.accuracy.frame_stride),
            ("timing.scenes", self.timing.scenes),
            ("timing.stride", self.timing.stride),
            ("solver.groups_factor", self.solver.groups_factor),
            ("solver.frames", self.solver.frames),
            ("sweep.scenes", self.sweep.scenes),
            ("scaling.frames", self.scaling.frames),
            ("stability.long_factor", self.stability.long_factor),
            ("stability.frames", self.stability.frames),
        ] {
            if v == 0 {
                return Err(format!("{what} must be at least 1"));
            }
        }
        if let Some(b) = &self.budgets {
            for (what, v) in [
                ("budgets.scenes", b.scenes as u64),
                ("budgets.frame_stride", b.frame_stride as u64),
                ("budgets.rollout_frames", b.rollout_frames as u64),
                ("budgets.snapshots", b.snapshots),
            ] {
                if v == 0 {
                    return Err(format!("{what} must be at least 1"));
                }
            }
        }
        if let Some(p) = &self.physics {
            dataset::config_file::in_range("physics.seconds", p.seconds as f64, 0.1, 60.0)?;
        }
        if let Some(p) = &self.predictability {
            if p.scenes == 0 || p.displacements.is_empty() {
                return Err("predictability: scenes and displacements must each be at least 1".into());
            }
            // The stage refuses what exceeds the dataset's dx; no domain here has a 10 cm cell.
            for &d in &p.displacements {
                dataset::config_file::in_range("predictability.displacements", d, 0.0, 0.1)?;
            }
        }
        if self.solver.scenes == 0 {
            return Err("solver.scenes must be at least 1".into());
        }
        if self.scaling.particles.is_empty() || self.scaling.particles.contains(&0) {
            return Err("scaling.particles: one or more counts above 0".into());
        }
        if self.scaling.extents.iter().any(|&e| e.is_nan() || e < 1.0) {
            return Err("scaling.extents: sides of at least 1 (the unit domain)".into());
        }
        for v in &self.sweep.mpm {
            dataset::config_file::positive_up_to(
                &format!("sweep.mpm {:?}: cfl", v.name),
                f64::from(v.cfl),
                dataset::config::MAX_CFL,
            )?;
        }
        let largest = self.sweep.strides.iter().copied().max().unwrap_or(1);
        if self
            .sweep
            .strides
            .iter()
            .any(|&k| !(2..=MAX_STRIDE).contains(&k) || largest % k != 0)
        {
            return Err(format!(
                "sweep.strides {:?}: each from 2 to {MAX_STRIDE} frames a step, and a divisor of the largest (every \
                 point is given the truth to a frame all strides land on)",
                self.sweep.strides
            ));
        }
        let mut names: Vec<&str> = self
            .sweep
            .variants
            .iter()
            .map(|v| v.name.as_str())
            .chain(self.sweep.mpm.iter().map(|v| v.name.as_str()))
            .collect();
        names.sort();
        if names.windows(2).any(|w| w[0] == w[1]) {
            return Err("sweep: variant names must differ".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs/bench")
            .join(name)
    }

    #[test]
    fn every_shipped_bench_config_reads_and_the_medium_study_plans_its_predictability_floor() {
        for name in ["quick.toml", "medium.toml", "paper.toml"] {
            BenchConfig::load(&shipped(name)).unwrap_or_else(|e| panic!("{e}"));
        }
        let medium = BenchConfig::load(&shipped("medium.toml")).unwrap();
        let plan = medium.predictability.expect("medium plans twins");
        assert_eq!(plan.displacements, vec![0.0, 1e-5, 1e-4, 1e-3]);
    }

    #[test]
    fn sweep_strides_must_each_divide_the_largest_and_stay_in_range() {
        let text = std::fs::read_to_string(shipped("quick.toml")).unwrap();
        let text: String = text
            .lines()
            .filter(|l| !l.starts_with("strides"))
            .map(|l| format!("{l}\n"))
            .collect();
        let with = |strides: &str| -> BenchConfig {
            dataset::config_file::parse(&text.replace("[sweep]\n", &format!("[sweep]\nstrides = {strides}\n"))).unwrap()
        };
        for ok in ["[]", "[2]", "[2, 4]", "[4, 2, 8]", "[3, 6]"] {
            assert_eq!(with(ok).check(), Ok(()), "{ok}");
        }
        for bad in ["[1]", "[2, 3]", "[0]", "[32]", "[4, 6]"] {
            let e = with(bad).check().unwrap_err();
            assert!(
                e.contains("sweep.strides") && e.contains("divisor of the largest"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn a_predictability_plan_without_displacements_or_with_a_negative_one_is_refused_by_key() {
        let text = std::fs::read_to_string(shipped("quick.toml")).unwrap();
        let base = text.split("[predictability]").next().unwrap().to_string();
        for (plan, key) in [
            (
                "split = \"valid\"\nscenes = 2\ndisplacements = [-1e-4]\n",
                "predictability.displacements",
            ),
            ("split = \"valid\"\nscenes = 2\ndisplacements = []\n", "predictability"),
            (
                "split = \"valid\"\nscenes = 0\ndisplacements = [1e-4]\n",
                "predictability",
            ),
        ] {
            let cfg: BenchConfig = dataset::config_file::parse(&format!("{base}[predictability]\n{plan}")).unwrap();
            let err = cfg.check().unwrap_err();
            assert!(err.contains(key), "{plan}: {err}");
        }
    }
}
