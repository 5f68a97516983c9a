//! The records each stage of the study leaves in `results/<name>/stages/` (as JSON), read back
//! by the report; kept apart from the stages that make them so the report depends on the
//! records alone.

use std::path::PathBuf;

use eval::accuracy::{Accuracy, Summary};
use eval::scaling;
use eval::stability::Outcome;
use serde::{Deserialize, Serialize};

use crate::DatasetKind;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AccuracyRecord {
    pub dataset_kind: DatasetKind,
    pub accuracy: Accuracy,
    /// The weights evaluated (None in records made before it was kept, or where the folder
    /// kept no state).
    #[serde(default)]
    pub weights: Option<train::EvaluatedWeights>,
    /// The first scene's rollout, written as a scene file (for renders and VTK export).
    pub rollout_file: Option<PathBuf>,
    pub truth_file: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SolverScene {
    pub scene: String,
    pub particles: usize,
    pub frames: usize,
    /// The MPM (one Taichi thread) re-simulating the scene in the study's run; in records made
    /// before that, its CPU seconds from the scene file's header.
    pub mpm_cpu_seconds_per_frame: Option<f64>,
    #[serde(default)]
    pub mpm_wall_seconds_per_frame: Option<f64>,
    /// Whether that replay reproduced the stored frames bit for bit.
    #[serde(default)]
    pub mpm_reproduced: Option<bool>,
    pub mpm_substeps_per_frame: f64,
    /// The model's process CPU seconds a frame (all its threads), and its wall ms a frame.
    #[serde(default)]
    pub model_cpu_seconds_per_frame: Option<f64>,
    pub model_ms_per_frame: f64,
    pub model_frames_reached: usize,
    pub model_rollout_mse: f64,
    pub blow_up: Option<String>,
    /// The same rollout with particles at rest put to sleep (`models::sleep`); absent from
    /// records made before it.
    #[serde(default)]
    pub sleeping: Option<SleepingRollout>,
}

/// A rollout with sleeping particles, timed and scored as the full one beside it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SleepingRollout {
    pub rule: models::sleep::SleepRule,
    pub cpu_seconds_per_frame: Option<f64>,
    pub ms_per_frame: f64,
    pub rollout_mse: f64,
    pub frames_reached: usize,
    /// Mean share of the particles awake over the predicted frames.
    pub awake_fraction: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SolverRecord {
    pub groups_factor: usize,
    pub model: String,
    pub model_threads: usize,
    pub dataset_dir: PathBuf,
    pub scenes: Vec<SolverScene>,
    /// Where both sides were timed, and its plain 2048^3 f32 matmul rate (GFLOP/s).
    #[serde(default)]
    pub host: Option<eval::host::Host>,
    #[serde(default)]
    pub matmul_gflops: Option<f64>,
    /// The main model trained at other frames a step (`sweep.strides`), on the same scenes at
    /// its stride, beside the same MPM timings; absent from older records.
    #[serde(default)]
    pub strides: Vec<SolverStride>,
}

/// One stride's rollouts of the solver stage's scenes: each scene's MPM fields are the main
/// model's scene's (one replay for all), its model fields per simulated frame (a step's over k).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SolverStride {
    pub frames_per_step: usize,
    pub model: String,
    pub scenes: Vec<SolverScene>,
}

/// Which kind of simulator a sweep point is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    Learned,
    Mpm,
}

impl Family {
    pub fn name(self) -> &'static str {
        match self {
            Family::Learned => "learned",
            Family::Mpm => "mpm",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepPoint {
    pub name: String,
    pub family: Family,
    pub settings: String,
    pub ms_per_frame: Option<f64>,
    /// Position MSE against the reference MPM over the same frames.
    pub rollout_mse: Option<f64>,
    pub one_step_mse: Option<f64>,
    /// Rollouts that blew up (scored past it by `metrics::scored_errors`): a point with any is
    /// never on the Pareto front.
    #[serde(default)]
    pub diverged: usize,
    pub note: Option<String>,
    /// A learned point's frames a step (`sweep.strides`); None for the MPM and in older records.
    #[serde(default)]
    pub frames_per_step: Option<usize>,
    /// The ballistic baseline's position MSE on the same frames at the same stride (learned
    /// points; absent from older records).
    #[serde(default)]
    pub ballistic_mse: Option<f64>,
    /// The first and last frame scored (`sweep::SweepWindow`); absent from older records.
    #[serde(default)]
    pub scored_frames: Option<(usize, usize)>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepRecord {
    pub scenes: usize,
    pub rollout_frames: usize,
    pub points: Vec<SweepPoint>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ScalingRecord {
    pub points: Vec<scaling::Point>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StabilityRecord {
    pub outcomes: Vec<Outcome>,
}

/// The two budgets the models are compared at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Budget {
    /// The smallest budget's training steps.
    EqualSteps,
    /// The quickest run's training seconds (evaluations excluded).
    EqualSeconds,
}

impl Budget {
    pub fn name(self) -> &'static str {
        match self {
            Budget::EqualSteps => "equal steps",
            Budget::EqualSeconds => "equal training seconds",
        }
    }
}

/// One model at one budget: the weights its run had then, on the comparison's frames.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BudgetRow {
    pub model: String,
    pub budget: Budget,
    /// The snapshot's steps and training seconds; `None` where the run kept no weights within
    /// the budget (its first snapshot came later).
    pub step: Option<u64>,
    pub train_seconds: Option<f64>,
    pub summary: Option<Summary>,
    /// Each scene's one-step and rollout MSE, so two models pair by scene (empty in records
    /// made before it was kept).
    #[serde(default)]
    pub scenes: Vec<SceneErrors>,
}

/// One scene's normalised one-step MSE and rollout position MSE (m^2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneErrors {
    pub scene: String,
    pub one_step: f64,
    pub rollout: f64,
}

impl SceneErrors {
    pub fn of(a: &Accuracy) -> Vec<SceneErrors> {
        a.scenes
            .iter()
            .map(|s| SceneErrors {
                scene: s.scene.clone(),
                one_step: s.one_step_mse,
                rollout: s.rollout_mse,
            })
            .collect()
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BudgetsRecord {
    pub dataset_kind: DatasetKind,
    pub split: dataset::Split,
    pub scenes: usize,
    pub frame_stride: usize,
    pub rollout_frames: usize,
    /// The frame the rollouts start at (records before it: 0).
    #[serde(default)]
    pub rollout_start: usize,
    /// The budgets: the fewest steps any run trained, and the fewest training seconds.
    pub steps: u64,
    pub seconds: f64,
    pub rows: Vec<BudgetRow>,
}
