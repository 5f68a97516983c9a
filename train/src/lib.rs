//! Training (paper section 3.3): one scene-frame per step, random-walk noise on the input
//! velocities, one-step MSE of the normalised acceleration, Adam with an exponentially decayed
//! learning rate; evaluations on fixed scenes every K steps into `log.csv`; the best validation
//! checkpoint kept; resumable after a kill from `last/` with nothing lost.
//!
//! The initial weights come from the run's seed, and every step draws from its own random
//! stream (seed, step), so a resumed run takes the same scenes, frames, noise and grid jitter as
//! one that never stopped, and ends with the same weights.

pub mod adam;
mod args;
pub mod average;
pub mod config;
mod evaluation;
pub mod run_dir;
mod session;
mod step;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use dataset::{DatasetError, Manifest, Scene, SceneReader};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use adam::Adam;
use average::WeightAverage;
pub use config::{FrameSampling, TrainConfig, TrainingLoss};
pub use evaluation::{EvalPlan, Evaluation, evaluate};
use models::baselines::EvalBaselines;
use models::checkpoint::{self, CheckpointError, CheckpointMeta, FORMAT};
use models::config::{Architecture, ModelConfig};
use models::features::{History, Normaliser, SceneStatics};
use models::ghost::GhostSelector;
use models::memory::{self, MemoryEstimate};
use models::metrics::{one_step_mse, rollout_mse, true_accelerations};
use models::rollout::{self, rollout};
use models::simulator::LearnedSimulator;
use models::trajectory::{BlowUpLimits, EvalScene};
pub use run_dir::{
    EvaluatedWeights, LogRow, Resumable, RunDir, RunDirError, RunStamp, Snapshot, TrainState, snapshots,
};
use session::*;
use step::*;
pub use step::{Example, LossGap, Objective, Unroll, UpdateSettings, example_loss, loss_gap, update};

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("{path}: {message}")]
    Resume { path: PathBuf, message: String },
    #[error("{dataset}: {message}")]
    Data { dataset: PathBuf, message: String },
    #[error(
        "step {step}: {what} is not finite: training stopped without saving it (the last good checkpoint is kept; a \
         lower learning rate or clip_grad_norm may help)"
    )]
    NonFinite { step: u64, what: String },
    #[error(
        "training {model} would need about {needed_gib:.1} GiB per step ({nodes} graph nodes, {edges} edges; fitted to \
         {measured} measured smaller sizes), more than the {limit_gib:.1} GiB allowed: not started{hint}"
    )]
    WouldNotFit {
        model: String,
        needed_gib: f64,
        limit_gib: f64,
        nodes: usize,
        edges: usize,
        measured: usize,
        hint: String,
    },
}

pub struct TrainOptions {
    pub device: Device,
    pub progress: bool,
    /// Stop (checkpointed) after this many steps in this session: for tests and time slots.
    pub stop_after: Option<u64>,
    /// Measure and check training memory before the first step.
    pub check_memory: bool,
}

#[derive(Debug)]
pub struct TrainOutcome {
    pub state: TrainState,
    pub finished: bool,
    pub interrupted: bool,
    pub memory: Option<MemoryEstimate>,
    /// The model config as trained: obstacle inputs are dropped on a dataset without obstacles.
    pub model: ModelConfig,
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);
static HANDLER: std::sync::Once = std::sync::Once::new();

/// The config a dataset calls for: a set without obstacles gets no obstacle inputs ("model only
/// what a scene requires").
pub fn fit_to_dataset(model: ModelConfig, manifest: &Manifest) -> ModelConfig {
    if manifest.with_obstacles {
        model
    } else {
        model.without_obstacles()
    }
}

pub fn train(
    model_config: ModelConfig,
    budget: TrainConfig,
    dataset_dir: &Path,
    out: &Path,
    opts: &TrainOptions,
) -> Result<TrainOutcome, TrainError> {
    let manifest = Manifest::read(dataset_dir)?;
    let model_config = fit_to_dataset(model_config, &manifest);
    check_dataset(&manifest, &model_config, dataset_dir)?;
    let mut session = Session::open(model_config, &budget, dataset_dir, &manifest, out, opts)?;
    let memory = if opts.check_memory && session.state.step == 0 && opts.device == Device::Cpu {
        check_memory(&session.model, &session.train_eval, &budget)?
    } else {
        None
    };
    watch_for_interrupts();
    let interrupted = session.run(dataset_dir, &manifest, opts)?;
    Ok(TrainOutcome {
        finished: session.state.step == budget.steps,
        state: session.state,
        interrupted,
        memory,
        model: session.config,
    })
}

/// Ctrl-C sets INTERRUPTED (the handler is installed once per process), which the step loop
/// reads between steps: the run stops with a checkpoint instead of losing the steps since the
/// last one.
fn watch_for_interrupts() {
    HANDLER.call_once(|| {
        let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst));
    });
    INTERRUPTED.store(false, Ordering::SeqCst);
}

/// Refuses, from the files' headers, evaluation scenes that would not fit in memory read
/// whole (the paper's scenes hold ~150 MB of positions each: `eval_scenes` of them per split).
fn check_eval_scenes_fit(dataset_dir: &Path, manifest: &Manifest, budget: &TrainConfig) -> Result<(), TrainError> {
    let mut bytes = 0.0;
    for p in manifest
        .train
        .iter()
        .take(budget.eval_scenes)
        .chain(manifest.valid.iter().take(budget.eval_scenes))
    {
        let h = Scene::read_header(&dataset_dir.join(p))?;
        bytes += (h.frames * h.particles * 3 * std::mem::size_of::<f32>()) as f64;
    }
    let limit = memory_limit(budget);
    let needed = dataset::resources::gib(bytes);
    if needed > limit {
        return Err(TrainError::Data {
            dataset: dataset_dir.to_path_buf(),
            message: format!(
                "eval_scenes = {} (the budget) reads {} scenes whole, {needed:.1} GiB of positions, more than the \
                 {limit:.1} GiB allowed: not started (a smaller eval_scenes fits)",
                budget.eval_scenes,
                2 * budget.eval_scenes
            ),
        });
    }
    Ok(())
}

/// What a run may use: the budget's `memory_limit_gib`, or by default 70% of the available memory.
fn memory_limit(budget: &TrainConfig) -> f64 {
    if budget.memory_limit_gib > 0.0 {
        budget.memory_limit_gib
    } else {
        dataset::resources::default_limit_gib()
    }
}

/// Refuses a run whose training step would not fit (measured on the densest of a few frames
/// of the first evaluation scene, at smaller sizes).
fn check_memory(
    model: &LearnedSimulator,
    scenes: &[EvalScene],
    budget: &TrainConfig,
) -> Result<Option<MemoryEstimate>, TrainError> {
    let Some(estimate) = scenes.first().and_then(|s| {
        memory::estimate_densest_frame(
            model,
            s,
            memory::Pass::Training {
                checkpoint: budget.checkpoint_activations,
            },
        )
    }) else {
        return Ok(None);
    };
    let limit = memory_limit(budget);
    if estimate.predicted_gib() > limit {
        return Err(TrainError::WouldNotFit {
            model: model.config.name.clone(),
            needed_gib: estimate.predicted_gib(),
            limit_gib: limit,
            nodes: estimate.nodes,
            edges: estimate.edges,
            measured: estimate.measured.len(),
            hint: if model.config.architecture() == Architecture::Gns && !budget.checkpoint_activations {
                " (checkpoint_activations = true in the budget keeps only each interaction step's inputs)".into()
            } else {
                String::new()
            },
        });
    }
    Ok(Some(estimate))
}
