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
pub mod run_dir;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use dataset::{DatasetError, Manifest, Scene, SceneReader};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use crate::baselines::EvalBaselines;
use crate::checkpoint::{self, CheckpointError, CheckpointMeta, FORMAT};
use crate::config::{Architecture, FrameSampling, ModelConfig, TrainConfig, TrainingLoss};
use crate::features::{History, Normaliser, SceneStatics};
use crate::ghost::GhostSelector;
use crate::memory::{self, MemoryEstimate};
use crate::metrics::{EvalScene, one_step_mse, rollout_mse, true_accelerations};
use crate::rollout::{self, BlowUpLimits, rollout};
use crate::simulator::LearnedSimulator;
use adam::Adam;
pub use args::TrainArgs;
use average::WeightAverage;
pub use run_dir::{
    EvaluatedWeights, LogRow, Resumable, RunDir, RunDirError, RunStamp, Snapshot, TrainState, snapshots,
};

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

/// A run between its steps: its folder, the model and optimiser as of `state.step`, and the
/// fixed evaluation scenes with their baselines.
struct Session<'a> {
    budget: &'a TrainConfig,
    config: ModelConfig,
    normaliser: Normaliser,
    run: RunDir,
    /// The trained weights, which Adam updates.
    model: LearnedSimulator,
    /// Their running mean where the budget averages weights.
    average: Option<WeightAverage>,
    adam: Adam,
    state: TrainState,
    train_eval: Vec<EvalScene>,
    valid_eval: Vec<EvalScene>,
    baselines: EvalBaselines,
}

impl<'a> Session<'a> {
    /// Opens (or resumes) the run folder: a new run's initial weights come from its seed, a
    /// resumed one's from `last/`; log lines and snapshots past the resumed step are dropped.
    fn open(
        config: ModelConfig,
        budget: &'a TrainConfig,
        dataset_dir: &Path,
        manifest: &Manifest,
        out: &Path,
        opts: &TrainOptions,
    ) -> Result<Session<'a>, TrainError> {
        let stamp = RunStamp {
            model: config.clone(),
            train: budget.clone(),
            dataset: manifest.name.clone(),
        };
        let run = RunDir::open(out, &stamp)?;
        let normaliser = Normaliser::from_stats(&manifest.stats);
        // Initial weights from the run's seed (libtorch's generator is global to the process).
        tch::manual_seed(budget.seed as i64);
        let mut model = LearnedSimulator::new(config.clone(), normaliser, opts.device);
        let mut adam = Adam::new(&model.vs);
        let mut average = budget.average_weights_from.map(|from| WeightAverage::new(from, &model));
        let state = resume(&run, &mut model, average.as_mut(), &mut adam)?;
        run.trim_log(state.step)?;
        run.drop_snapshots_after(state.step)?;
        let train_eval = eval_scenes(dataset_dir, &manifest.train, budget.eval_scenes)?;
        let valid_eval = eval_scenes(dataset_dir, &manifest.valid, budget.eval_scenes)?;
        let baselines = run_baselines(&run, (&train_eval, &valid_eval), &config, budget, &normaliser)?;
        if opts.progress || state.step == 0 {
            eprintln!("{}", baselines.describe());
        }
        Ok(Session {
            budget,
            config,
            normaliser,
            run,
            model,
            average,
            adam,
            state,
            train_eval,
            valid_eval,
            baselines,
        })
    }

    /// The weights that are evaluated and kept: the average where there is one.
    fn evaluated(&self) -> &LearnedSimulator {
        self.average.as_ref().map_or(&self.model, |a| &a.averaged)
    }

    fn meta(&self, step: u64) -> CheckpointMeta {
        CheckpointMeta {
            format: FORMAT.into(),
            model: self.config.clone(),
            normaliser: self.normaliser,
            step,
        }
    }

    /// Steps until the budget, `stop_after` or Ctrl-C; returns whether Ctrl-C stopped it.
    fn run(&mut self, dataset_dir: &Path, manifest: &Manifest, opts: &TrainOptions) -> Result<bool, TrainError> {
        let budget = self.budget;
        let bar = progress_bar(budget.steps, self.state.step, opts.progress);
        let mut readers = ReaderCache::new(dataset_dir, &manifest.train, 64);
        let sampler = frame_sampler(
            budget.sampling,
            dataset_dir,
            &manifest.train,
            self.config.history,
            &self.normaliser,
        )?;
        let (first, session_start) = (self.state.step, Instant::now());
        let mut interrupted = false;
        let mut trimmer = memory::HeapTrimmer::default();
        for step in first + 1..=budget.steps {
            if INTERRUPTED.load(Ordering::SeqCst) {
                interrupted = true;
                break;
            }
            let t0 = Instant::now();
            let loss = train_step(
                &self.model,
                &mut self.adam,
                &mut readers,
                sampler.as_ref(),
                budget,
                step,
            )?;
            if let Some(a) = &mut self.average {
                a.update(step);
            }
            self.record(step, loss, t0.elapsed().as_secs_f64())?;
            if trimmer.between_steps() {
                tracing::debug!("step {step}: returned the cached freed heap to the kernel");
            }
            bar.set_position(step);
            let rate = (step - first) as f64 / session_start.elapsed().as_secs_f64().max(1e-9);
            show_progress(&bar, step, budget.steps, loss, rate);
            let last_step = step == budget.steps || opts.stop_after.is_some_and(|n| step - first >= n);
            self.checkpoint(step, last_step, &bar)?;
            if last_step {
                break;
            }
        }
        if interrupted {
            self.save_last(self.state.step)?;
        }
        bar.finish_and_clear();
        Ok(interrupted)
    }

    /// Books a finished step: its time, and its loss into the mean the next evaluation logs.
    fn record(&mut self, step: u64, loss: Option<f64>, seconds: f64) -> Result<(), TrainError> {
        self.state.train_seconds += seconds;
        self.state.step = step;
        if let Some(l) = loss {
            if !l.is_finite() {
                return Err(TrainError::NonFinite {
                    step,
                    what: format!("the training loss ({l})"),
                });
            }
            self.state.loss_sum += l;
            self.state.loss_count += 1;
        }
        Ok(())
    }

    /// After step `step`: the evaluation (every `eval_every` and at the end), `last/` (with
    /// each evaluation, every `checkpoint_every` and at the session's last step) and a
    /// snapshot where the budget asks for one.
    fn checkpoint(&mut self, step: u64, last_step: bool, bar: &ProgressBar) -> Result<(), TrainError> {
        let budget = self.budget;
        if step.is_multiple_of(budget.eval_every) || step == budget.steps {
            self.evaluate(step, bar)?;
            self.save_last(step)?;
        } else if step.is_multiple_of(budget.checkpoint_every) || last_step {
            self.save_last(step)?;
        }
        if budget.snapshot_due(step) {
            let name = run_dir::snapshot_name(step);
            self.run
                .save(&name, &self.evaluated().vs, &self.meta(step), Some(&self.state), None)?;
        }
        Ok(())
    }

    /// Evaluates on the fixed scenes, logs it, and keeps `best/` where `keeps_as_best` says so.
    fn evaluate(&mut self, step: u64, bar: &ProgressBar) -> Result<(), TrainError> {
        let e = evaluate(
            self.evaluated(),
            &self.train_eval,
            &self.valid_eval,
            EvalPlan::of(self.budget),
        );
        check_finite(self.evaluated(), step, e.one_step_valid)?;
        let line = log_evaluation(&self.run, &e, &self.state, self.budget, &self.baselines)?;
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
        (self.state.loss_sum, self.state.loss_count) = (0.0, 0);
        if keeps_as_best(&self.state, step, e.one_step_valid, self.budget.average_weights_from) {
            self.state.best_valid = Some(e.one_step_valid);
            self.state.best_step = Some(step);
            // With its state: the step and seconds behind the weights every table reports.
            self.run
                .save("best", &self.evaluated().vs, &self.meta(step), Some(&self.state), None)?;
        }
        Ok(())
    }

    /// `last/`: the evaluated weights as its model, and what resuming needs: the optimiser,
    /// the state, and the trained weights where they differ (averaging).
    fn save_last(&self, step: u64) -> Result<(), TrainError> {
        check_finite(&self.model, step, 0.0)?;
        if let Some(a) = &self.average {
            check_finite(&a.averaged, step, 0.0)?;
        }
        let optimiser = self.adam.state();
        let resume = Resumable {
            optimiser: &optimiser,
            trained: self.average.is_some().then_some(&self.model.vs),
        };
        self.run.save(
            "last",
            &self.evaluated().vs,
            &self.meta(step),
            Some(&self.state),
            Some(resume),
        )?;
        Ok(())
    }
}

/// Whether the evaluation at `step` becomes `best/`: a lower validation error, or, where the
/// run averages weights from `average_from`, every evaluation of an average of more than one
/// step (after `average_from`; at it the average is the trained weights), the newest one. An
/// average of more steps lies nearer the minimum's centre, and the log's 2 scenes (every 10th
/// frame, whose mean impact frames set) are too few to rank averages: on data/medium's
/// HGN-small (seed 2) the lowest of them was step 5625's, whose 5-scene rollouts were 0.60x /
/// 0.64x the ballistic baseline (validation / test) against the step-7500 average's 0.56x /
/// 0.59x, higher on all 10 scenes (stop 36, `harness evaluate --scenes 5 --frame-stride 5`).
fn keeps_as_best(state: &TrainState, step: u64, one_step_valid: f64, average_from: Option<u64>) -> bool {
    let averaged = average_from.is_some_and(|from| step > from);
    averaged || state.best_valid.is_none_or(|b| one_step_valid < b)
}

/// The first `n` scenes of a split, read whole: the fixed scenes every evaluation uses.
fn eval_scenes(dataset_dir: &Path, paths: &[PathBuf], n: usize) -> Result<Vec<EvalScene>, TrainError> {
    paths
        .iter()
        .take(n)
        .map(|p| Ok(EvalScene::of(Scene::read(&dataset_dir.join(p))?)))
        .collect()
}

/// The baselines on the run's evaluation frames, measured once per run folder (its stamp fixes
/// the scenes and frames they depend on) and read back on resumption.
fn run_baselines(
    run: &RunDir,
    (train_eval, valid_eval): (&[EvalScene], &[EvalScene]),
    config: &ModelConfig,
    budget: &TrainConfig,
    normaliser: &Normaliser,
) -> Result<EvalBaselines, TrainError> {
    // A run made before the gravity baseline gets all of them measured again.
    if let Some(b) = RunDir::read_baselines(&run.root).filter(|b| b.gravity.is_some()) {
        return Ok(b);
    }
    let plan = EvalPlan::of(budget);
    let b = EvalBaselines::measure(
        train_eval,
        valid_eval,
        config.history,
        plan.frame_stride,
        plan.rollout_frames,
        normaliser,
    );
    run.write_baselines(&b)?;
    Ok(b)
}

/// The frame sampler a budget asks for: `None` draws uniformly.
fn frame_sampler(
    sampling: FrameSampling,
    dataset_dir: &Path,
    train: &[PathBuf],
    history: usize,
    normaliser: &Normaliser,
) -> Result<Option<ImpactSampler>, TrainError> {
    Ok(match sampling {
        FrameSampling::Uniform => None,
        FrameSampling::Impact => Some(ImpactSampler::of_training_split(
            dataset_dir,
            train,
            history,
            normaliser,
        )?),
    })
}

/// The bar's message every 10 steps; without a terminal (a log file, a batch job) a plain line
/// every 5% of the run instead.
fn show_progress(bar: &ProgressBar, step: u64, steps: u64, loss: Option<f64>, rate: f64) {
    if !step.is_multiple_of(10) && step != steps {
        return;
    }
    let message = format!("loss {:.3e}, {rate:.1} steps/s", loss.unwrap_or(f64::NAN));
    if bar.is_hidden() && step % (steps / 20).max(1) < 10 {
        eprintln!("step {step}/{steps}: {message}");
    }
    bar.set_message(message);
}

/// The dataset can train this model: both splits have scenes, and scenes are longer than the
/// history plus the frame predicted.
fn check_dataset(manifest: &Manifest, config: &ModelConfig, dataset_dir: &Path) -> Result<(), TrainError> {
    let data_err = |message: String| TrainError::Data {
        dataset: dataset_dir.to_path_buf(),
        message,
    };
    if manifest.train.is_empty() || manifest.valid.is_empty() {
        return Err(data_err(
            "training needs at least one training and one validation scene".into(),
        ));
    }
    if manifest.frames < config.history + 2 {
        return Err(data_err(format!(
            "scenes of {} frames are too short for a history of {} (need {})",
            manifest.frames,
            config.history,
            config.history + 2
        )));
    }
    Ok(())
}

/// The state of the run's `last/` checkpoint with its weights and optimiser loaded, or a fresh
/// state where the run has none. The trained weights are `last/trained` where the run averages
/// (`last/model` is the average then) and `last/model` where it does not, or did not before
/// this session added averaging (`TrainConfig::extends`).
fn resume(
    run: &RunDir,
    model: &mut LearnedSimulator,
    average: Option<&mut WeightAverage>,
    adam: &mut Adam,
) -> Result<TrainState, TrainError> {
    let Some(saved) = run.last_state()? else {
        return Ok(TrainState::default());
    };
    let last = run.checkpoint("last");
    let trained = last.join(run_dir::TRAINED);
    let trained_stem = if checkpoint::weights_path(&trained).exists() {
        trained
    } else {
        last.join("model")
    };
    checkpoint::load_weights(&mut model.vs, &trained_stem)?;
    if let Some(a) = average {
        checkpoint::load_weights(&mut a.averaged.vs, &last.join("model"))?;
    }
    let optimiser = checkpoint::read_tensors(&last.join("optimizer.safetensors"))?;
    adam.restore(&optimiser).map_err(|message| TrainError::Resume {
        path: last.clone(),
        message,
    })?;
    Ok(saved)
}

/// Nothing non-finite is saved: every weight and the validation error must be finite.
fn check_finite(model: &LearnedSimulator, step: u64, one_step_valid: f64) -> Result<(), TrainError> {
    for (name, t) in model.vs.variables() {
        if t.isfinite().all().int64_value(&[]) == 0 {
            return Err(TrainError::NonFinite {
                step,
                what: format!("weight {name}"),
            });
        }
    }
    if !one_step_valid.is_finite() {
        return Err(TrainError::NonFinite {
            step,
            what: format!("the validation one-step MSE ({one_step_valid})"),
        });
    }
    Ok(())
}

/// Appends the evaluation at `state.step` to `log.csv`; returns the line to show.
fn log_evaluation(
    run: &RunDir,
    e: &Evaluation,
    state: &TrainState,
    budget: &TrainConfig,
    baselines: &EvalBaselines,
) -> Result<String, TrainError> {
    let step = state.step;
    let train_loss = if state.loss_count > 0 {
        state.loss_sum / state.loss_count as f64
    } else {
        f64::NAN
    };
    run.append_log(&LogRow {
        step,
        learning_rate: budget.learning_rate_at(step),
        train_loss,
        one_step_train: e.one_step_train,
        one_step_valid: e.one_step_valid,
        rollout_train: e.rollout_train,
        rollout_valid: e.rollout_valid,
        rollout_blow_ups: e.blow_ups,
        elapsed_s: state.train_seconds,
        steps_per_s: step as f64 / state.train_seconds.max(1e-9),
    })?;
    Ok(format!(
        "step {step}: loss {train_loss:.3e}, one-step train {:.3e} valid {:.3e} ({:.2}x the better baseline), rollout \
         train {:.3e} valid {:.3e} ({:.2}x)",
        e.one_step_train,
        e.one_step_valid,
        e.one_step_valid / baselines.one_step_valid(),
        e.rollout_train,
        e.rollout_valid,
        e.rollout_valid / baselines.rollout_valid()
    ))
}

fn progress_bar(len: u64, pos: u64, visible: bool) -> ProgressBar {
    if !visible {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len).with_position(pos);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{bar:30}] {pos}/{len} steps, {msg}, ETA {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(step);
    rng
}

/// One update from `frames_per_step` frames, each drawn from the step's own random stream.
/// Returns the mean loss, or `None` when every frame drawn had no particles (no update).
fn train_step(
    model: &LearnedSimulator,
    adam: &mut Adam,
    readers: &mut ReaderCache,
    sampler: Option<&ImpactSampler>,
    budget: &TrainConfig,
    step: u64,
) -> Result<Option<f64>, TrainError> {
    let c = &model.config;
    let m = c.history;
    let mut rng = step_rng(budget.seed, step);
    let k = budget.frames_per_step.max(1);
    adam.zero_grad();
    let (mut total, mut count) = (0.0, 0);
    for _ in 0..k {
        // Predict frame t + 1 from frames t - m ..= t; `weight` undoes the sampler's bias.
        let (index, t, weight) = match sampler {
            Some(s) => s.draw(&mut rng),
            None => {
                let index = rng.random_range(0..readers.len());
                let frames = readers.get(index, model)?.reader.scene.header.frames;
                (index, rng.random_range(m..frames - 1), 1.0)
            }
        };
        // Pushforward: the history starts u frames earlier and the model rolls it on to t (u
        // capped at the frames a scene has before t's history). No draw without it, so the
        // random streams of runs without it are unchanged.
        let u = match budget.pushforward_steps {
            0 => 0,
            most => rng.random_range(0..=most).min(t - m),
        };
        let entry = readers.get(index, model)?;
        let n = entry.reader.scene.header.particles;
        let block = entry.reader.frames(t - m - u, m + u + 2)?;
        if n == 0 {
            continue;
        }
        let (noise, jitter) = (budget.noise_std, jitter_radius(c));
        let ex = match u {
            0 => Example::draw(&block, n, m, noise, jitter, &mut rng),
            _ => {
                let unroll = Unroll {
                    model,
                    statics: &entry.statics,
                    ghosts: entry.ghosts.as_ref(),
                    steps: u,
                };
                Example::pushed_forward(&block, n, m, unroll, noise, jitter, &mut rng)
            }
        };
        // The weighted loss is an unbiased estimate of the uniform mean: reported as such.
        total += weight
            * accumulate(
                model,
                &entry.statics,
                entry.ghosts.as_ref(),
                &ex,
                weight / k as f64,
                budget.checkpoint_activations,
                Objective::of_budget(budget),
            );
        count += 1;
    }
    if count == 0 {
        return Ok(None);
    }
    if budget.clip_grad_norm > 0.0 {
        clip_grad_norm(&model.vs.trainable_variables(), budget.clip_grad_norm);
    }
    adam.step(budget.learning_rate_at(step - 1));
    Ok(Some(total / count as f64))
}

/// `FrameSampling::Impact`: a table of every training (scene, frame) with its probability.
struct ImpactSampler {
    /// (scene index, frame t, cumulative probability up to and including it).
    cumulative: Vec<(usize, usize, f64)>,
    /// 1 / (N p) per entry.
    weights: Vec<f64>,
}

impl ImpactSampler {
    /// Reads each training scene once: p = (1/N + e / sum e) / 2, e the frame's normalised
    /// constant-velocity error.
    fn of_training_split(
        dir: &Path,
        paths: &[PathBuf],
        m: usize,
        normaliser: &Normaliser,
    ) -> Result<ImpactSampler, TrainError> {
        let mut entries = Vec::new();
        for (index, path) in paths.iter().enumerate() {
            let scene = EvalScene::of(Scene::read(&dir.join(path))?);
            for e in crate::metrics::one_step_errors(&scene, m, 1, normaliser, |h, _| {
                crate::baselines::constant_velocity(h.particles())
            }) {
                entries.push((index, e.frame, e.normalised));
            }
        }
        let n = entries.len().max(1) as f64;
        let sum: f64 = entries.iter().map(|e| e.2).sum::<f64>().max(f64::MIN_POSITIVE);
        let p: Vec<f64> = entries.iter().map(|e| 0.5 / n + 0.5 * e.2 / sum).collect();
        let mut acc = 0.0;
        let cumulative = entries
            .iter()
            .zip(&p)
            .map(|(e, p)| {
                acc += p;
                (e.0, e.1, acc)
            })
            .collect();
        Ok(ImpactSampler {
            cumulative,
            weights: p.iter().map(|p| 1.0 / (n * p)).collect(),
        })
    }

    /// (scene index, frame, weight).
    fn draw(&self, rng: &mut impl Rng) -> (usize, usize, f64) {
        let total = self.cumulative.last().map_or(1.0, |c| c.2);
        let u = rng.random::<f64>() * total;
        let i = self
            .cumulative
            .partition_point(|c| c.2 < u)
            .min(self.cumulative.len() - 1);
        (self.cumulative[i].0, self.cumulative[i].1, self.weights[i])
    }
}

/// Scales the gradients so their global norm is at most `max_norm`.
fn clip_grad_norm(variables: &[Tensor], max_norm: f64) {
    let grads: Vec<Tensor> = variables.iter().map(|v| v.grad()).filter(|g| g.defined()).collect();
    // One pass per gradient and no temporary the size of the weights.
    let norm = grads
        .iter()
        .map(|g| g.norm().double_value(&[]).powi(2))
        .sum::<f64>()
        .sqrt();
    if norm > max_norm {
        tch::no_grad(|| {
            for mut g in grads {
                let _ = g.g_mul_scalar_(max_norm / norm);
            }
        });
    }
}

/// Adds `weight` times the gradient of `ex`'s loss to the weights' gradients; returns the loss
/// (unweighted): the mean over particles of the squared normalised error.
fn accumulate(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    ghosts: Option<&GhostSelector>,
    ex: &Example,
    weight: f64,
    checkpoint: bool,
    objective: Objective,
) -> f64 {
    let n = ex.history.particles();
    let target: Vec<f32> = ex
        .target
        .iter()
        .flat_map(|a| model.normaliser.normalise_acceleration(*a))
        .collect();
    let prepared = model.prepare(statics, &ex.history, ex.origin, ghosts);
    let target = Tensor::from_slice(&target).view([n as i64, 3]).to(model.device());
    let loss = model.backward(&prepared, checkpoint, &|pred| objective.of(&(pred - &target)) * weight);
    loss.double_value(&[]) / weight
}

/// The training objective (`TrainConfig::loss`) as a tensor function of the normalised error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    Mse,
    /// Quadratic up to delta, linear beyond, continuous with its slope.
    Huber {
        delta: f64,
    },
}

impl Objective {
    pub fn of_budget(budget: &TrainConfig) -> Objective {
        match (budget.loss, budget.huber_delta) {
            (TrainingLoss::Huber, Some(delta)) => Objective::Huber { delta },
            // validate() refuses huber without a delta.
            _ => Objective::Mse,
        }
    }

    /// The mean over particles of the per-particle loss summed over x, y, z; `error` is [n, 3].
    pub fn of(self, error: &Tensor) -> Tensor {
        let per_component = match self {
            Objective::Mse => error.square(),
            Objective::Huber { delta } => {
                // Selected, not blended: inside delta the value and gradient are the MSE's
                // exactly, with no cancellation of delta-sized terms.
                let a = error.abs();
                let linear = &a * (2.0 * delta) - delta * delta;
                error.square().where_self(&a.le(delta), &linear)
            }
        };
        per_component.sum_dim_intlist(1, false, Kind::Float).mean(Kind::Float)
    }
}

/// HGN's grid jitter radius (its R); GNS has no grid to jitter.
fn jitter_radius(c: &ModelConfig) -> Option<f64> {
    match c.architecture() {
        Architecture::Hgn => Some(c.radius as f64),
        Architecture::Gns => None,
    }
}

/// One training example as the trainer draws it from m + 2 frames: the input history with
/// random-walk noise on its velocities (none for `noise_std` 0), the target accelerations of
/// the last frame adjusted for that noise as GNS does (a - e, e the last velocity's noise),
/// and HGN's grid origin, jittered in [-R, 0]^3 as the paper does (zero without a radius).
pub struct Example {
    pub history: History,
    pub target: Vec<[f32; 3]>,
    pub origin: [f64; 3],
}

/// The model's own steps a pushed-forward example's history ends in (`pushforward_steps`).
pub struct Unroll<'a> {
    pub model: &'a LearnedSimulator,
    pub statics: &'a SceneStatics,
    pub ghosts: Option<&'a GhostSelector>,
    pub steps: usize,
}

impl Example {
    /// From m + 2 true frames: the history of the first m + 1, the accelerations of the last.
    pub fn draw(block: &[f32], n: usize, m: usize, noise_std: f32, jitter: Option<f64>, rng: &mut impl Rng) -> Example {
        let views: Vec<&[f32]> = block.chunks_exact(3 * n).collect();
        let history = History::from_frames(&views[..=m]);
        Example::perturbed(history, true_accelerations(block, n, m), noise_std, jitter, rng)
    }

    /// The pushforward trick, from m + 2 + u true frames: the history of the first m + 1 rolled
    /// on u steps by the model (no gradients), then perturbed as `draw` perturbs a true one. The
    /// target is the true acceleration at the frame the history reaches less the history's
    /// velocity error there, so the predicted next velocity is the true one: the model learns
    /// to undo its own drift as it learns to undo the input noise.
    pub fn pushed_forward(
        block: &[f32],
        n: usize,
        m: usize,
        unroll: Unroll,
        noise_std: f32,
        jitter: Option<f64>,
        rng: &mut impl Rng,
    ) -> Example {
        let u = unroll.steps;
        let views: Vec<&[f32]> = block.chunks_exact(3 * n).collect();
        let mut history = History::from_frames(&views[..=m]);
        for _ in 0..u {
            rollout::step(unroll.model, unroll.statics, &mut history, unroll.ghosts);
        }
        let truth = History::from_frames(&views[u..=u + m]);
        let mut target = true_accelerations(&block[3 * n * u..], n, m);
        for (i, a) in target.iter_mut().enumerate() {
            let (v, w) = (history.velocity(i), truth.velocity(i));
            for k in 0..3 {
                a[k] -= v[k] - w[k];
            }
        }
        Example::perturbed(history, target, noise_std, jitter, rng)
    }

    /// The input noise on `history` (its target adjusted) and HGN's jittered grid origin.
    fn perturbed(
        mut history: History,
        mut target: Vec<[f32; 3]>,
        noise_std: f32,
        jitter: Option<f64>,
        rng: &mut impl Rng,
    ) -> Example {
        if noise_std > 0.0 {
            let noise = history.add_random_walk_noise(noise_std, rng);
            for (a, e) in target.iter_mut().zip(noise) {
                for k in 0..3 {
                    a[k] -= e[k];
                }
            }
        }
        let origin = jitter.map_or([0.0; 3], |r| std::array::from_fn(|_| -rng.random::<f64>() * r));
        Example {
            history,
            target,
            origin,
        }
    }
}

/// The training loss of `ex` without an update: the mean over particles of the squared error
/// of the normalised acceleration, as `update` computes it (and a run under `loss = "mse"`).
pub fn example_loss(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    ghosts: Option<&GhostSelector>,
    ex: &Example,
) -> f64 {
    let n = ex.history.particles();
    let target: Vec<f32> = ex
        .target
        .iter()
        .flat_map(|a| model.normaliser.normalise_acceleration(*a))
        .collect();
    let prepared = model.prepare(statics, &ex.history, ex.origin, ghosts);
    let target = Tensor::from_slice(&target).view([n as i64, 3]).to(model.device());
    tch::no_grad(|| {
        (model.forward(&prepared) - &target)
            .square()
            .sum_dim_intlist(1, false, Kind::Float)
            .mean(Kind::Float)
            .double_value(&[])
    })
}

/// On each of a scene's evaluated frames: the evaluation's one-step error and the training
/// loss of the same frame with grid jitter, with input noise, and with both (one draw each).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct LossGap {
    pub frame: usize,
    pub evaluation: f64,
    pub plain: f64,
    pub jitter: f64,
    pub noise: f64,
    pub both: f64,
}

pub fn loss_gap(model: &LearnedSimulator, scene: &EvalScene, stride: usize, noise_std: f32, seed: u64) -> Vec<LossGap> {
    let m = model.config.history;
    let ghosts = model.ghost_selector(&scene.statics);
    let eval = crate::metrics::model_one_step_errors(model, scene, stride);
    let mut rng = step_rng(seed, 0);
    eval.iter()
        .map(|e| {
            let t = e.frame;
            let block: Vec<f32> = (t - m..=t + 1).flat_map(|f| scene.frame(f).iter().copied()).collect();
            let mut loss = |noise: f32, jitter: bool| {
                let ex = Example::draw(
                    &block,
                    scene.particles,
                    m,
                    noise,
                    jitter.then(|| jitter_radius(&model.config)).flatten(),
                    &mut rng,
                );
                example_loss(model, &scene.statics, ghosts.as_ref(), &ex)
            };
            LossGap {
                frame: t,
                evaluation: e.normalised,
                plain: loss(0.0, false),
                jitter: loss(0.0, true),
                noise: loss(noise_std, false),
                both: loss(noise_std, true),
            }
        })
        .collect()
}

#[derive(Debug, Clone, Copy)]
pub struct UpdateSettings {
    /// Origin of HGN's grid (the training jitter).
    pub origin: [f64; 3],
    pub learning_rate: f64,
    /// GNS's activation checkpointing (`TrainConfig::checkpoint_activations`).
    pub checkpoint: bool,
}

/// One Adam update towards the accelerations `target` (frame units) of the frame `history`
/// ends at; returns the loss, the mean over particles of the squared normalised error.
pub fn update(
    model: &LearnedSimulator,
    adam: &mut Adam,
    statics: &SceneStatics,
    ghosts: Option<&GhostSelector>,
    history: &History,
    target: &[[f32; 3]],
    settings: UpdateSettings,
) -> f64 {
    let ex = Example {
        history: history.clone(),
        target: target.to_vec(),
        origin: settings.origin,
    };
    adam.zero_grad();
    let loss = accumulate(model, statics, ghosts, &ex, 1.0, settings.checkpoint, Objective::Mse);
    crate::profile::section("training: optimiser update", || adam.step(settings.learning_rate));
    loss
}

struct CachedScene {
    reader: SceneReader,
    statics: SceneStatics,
    ghosts: Option<GhostSelector>,
}

/// Open scene files, at most `capacity` at a time (the paper's 800 would exhaust file handles).
struct ReaderCache<'a> {
    dir: &'a Path,
    paths: &'a [PathBuf],
    open: VecDeque<(usize, CachedScene)>,
    capacity: usize,
}

impl<'a> ReaderCache<'a> {
    fn new(dir: &'a Path, paths: &'a [PathBuf], capacity: usize) -> Self {
        ReaderCache {
            dir,
            paths,
            open: VecDeque::new(),
            capacity,
        }
    }

    fn len(&self) -> usize {
        self.paths.len()
    }

    fn get(&mut self, index: usize, model: &LearnedSimulator) -> Result<&CachedScene, DatasetError> {
        if let Some(pos) = self.open.iter().position(|(i, _)| *i == index) {
            return Ok(&self.open[pos].1);
        }
        let reader = SceneReader::open(&self.dir.join(&self.paths[index]))?;
        let statics = SceneStatics::of(&reader.scene);
        let ghosts = model.ghost_selector(&statics);
        if self.open.len() == self.capacity {
            self.open.pop_front();
        }
        self.open.push_back((
            index,
            CachedScene {
                reader,
                statics,
                ghosts,
            },
        ));
        Ok(&self.open.back().expect("just pushed").1)
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Evaluation {
    pub one_step_train: f64,
    pub one_step_valid: f64,
    pub rollout_train: f64,
    pub rollout_valid: f64,
    /// Evaluation rollouts that blew up.
    pub blow_ups: usize,
}

/// Which frames an evaluation reads. The paper's: every frame and the full horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalPlan {
    /// One-step MSE over every `frame_stride`-th frame.
    pub frame_stride: usize,
    /// Frames per rollout; 0 = the full horizon.
    pub rollout_frames: usize,
}

impl EvalPlan {
    pub const FULL: EvalPlan = EvalPlan {
        frame_stride: 1,
        rollout_frames: 0,
    };

    pub fn of(budget: &TrainConfig) -> EvalPlan {
        EvalPlan {
            frame_stride: budget.eval_frame_stride,
            rollout_frames: budget.eval_rollout_frames,
        }
    }
}

/// One-step MSE and rollout MSE of each scene, averaged over the scenes of each set.
pub fn evaluate(model: &LearnedSimulator, train: &[EvalScene], valid: &[EvalScene], plan: EvalPlan) -> Evaluation {
    let rollout_frames = plan.rollout_frames;
    let m = model.config.history;
    let mut blow_ups = 0;
    let mut measure = |scenes: &[EvalScene]| -> (f64, f64) {
        let (mut one, mut roll) = (0.0, 0.0);
        for s in scenes {
            one += one_step_mse(model, s, plan.frame_stride);
            let frames = if rollout_frames == 0 {
                s.frames
            } else {
                rollout_frames.min(s.frames)
            };
            let r = rollout(model, &s.statics, &s.window(m, m), frames, BlowUpLimits::default());
            blow_ups += r.blow_up.is_some() as usize;
            roll += rollout_mse(&r, s, m + 1);
        }
        let k = scenes.len().max(1) as f64;
        (one / k, roll / k)
    };
    let (one_step_train, rollout_train) = measure(train);
    let (one_step_valid, rollout_valid) = measure(valid);
    Evaluation {
        one_step_train,
        one_step_valid,
        rollout_train,
        rollout_valid,
        blow_ups,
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
    let limit = if budget.memory_limit_gib > 0.0 {
        budget.memory_limit_gib
    } else {
        dataset::resources::default_limit_gib()
    };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_is_the_squared_error_on_small_errors_and_pulls_no_harder_than_delta_on_large_ones() {
        let huber = Objective::Huber { delta: 1.0 };
        // Two particles: errors within delta, where it must equal the MSE exactly.
        let small = Tensor::from_slice(&[0.5f32, -0.25, 0.0, 0.1, 0.9, -1.0]).view([2, 3]);
        let (h, m) = (
            huber.of(&small).double_value(&[]),
            Objective::Mse.of(&small).double_value(&[]),
        );
        assert!((h - m).abs() < 1e-6, "huber {h} against mse {m} inside delta");
        // An impact-sized error of 10: 2 delta |e| - delta^2 = 19, against the MSE's 100, and its
        // gradient is 2 delta = 2, not 2 e = 20.
        let e = Tensor::from_slice(&[10.0f32, 0.0, 0.0])
            .view([1, 3])
            .set_requires_grad(true);
        let loss = huber.of(&e);
        assert!((loss.double_value(&[]) - 19.0).abs() < 1e-5);
        loss.backward();
        let g: Vec<f32> = Vec::try_from(e.grad().view([-1])).unwrap();
        assert!((g[0] - 2.0).abs() < 1e-6 && g[1] == 0.0, "gradient {g:?}");
    }

    #[test]
    fn clipping_scales_the_global_gradient_norm_down_to_the_limit_and_keeps_its_direction() {
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let a = vs.root().var_copy("a", &Tensor::from_slice(&[1.0f32, 2.0]));
        let b = vs.root().var_copy("b", &Tensor::from_slice(&[2.0f32]));
        let grads = |scale: f64| {
            for mut v in vs.trainable_variables() {
                v.zero_grad();
            }
            // d/da = 2 scale a, d/db = 2 scale b: a gradient of norm 6 scale along (1, 2, 2).
            ((a.square().sum(Kind::Float) + b.square().sum(Kind::Float)) * scale).backward();
            clip_grad_norm(&vs.trainable_variables(), 1.5);
            let g: Vec<f32> = Vec::try_from(&Tensor::cat(&[a.grad(), b.grad()], 0)).unwrap();
            g
        };
        for (got, want) in grads(1.0).iter().zip([0.5f32, 1.0, 1.0]) {
            assert!((got - want).abs() < 1e-6, "clipped {got} against {want}");
        }
        // Norm 6 x 0.2 = 1.2 is under the limit: untouched.
        for (got, want) in grads(0.2).iter().zip([0.4f32, 0.8, 0.8]) {
            assert!((got - want).abs() < 1e-6, "unclipped {got} against {want}");
        }
    }

    #[test]
    fn with_averaging_best_is_the_newest_average_whatever_its_score() {
        let best_at = |step: u64, valid: f64| TrainState {
            best_step: Some(step),
            best_valid: Some(valid),
            ..Default::default()
        };
        // Plain runs keep the lowest.
        assert!(keeps_as_best(&TrainState::default(), 10, 5.0, None));
        assert!(keeps_as_best(&best_at(10, 0.3), 20, 0.2, None));
        assert!(!keeps_as_best(&best_at(10, 0.3), 20, 0.5, None));
        // Averaging from 20: up to it (where the average is one step's weights), as a plain
        // run; after it every average replaces the one before, a lower-scoring one too.
        assert!(!keeps_as_best(&best_at(10, 0.3), 15, 0.5, Some(20)));
        assert!(!keeps_as_best(&best_at(10, 0.3), 20, 0.5, Some(20)));
        assert!(keeps_as_best(&best_at(20, 0.3), 30, 0.5, Some(20)));
        assert!(keeps_as_best(&best_at(30, 0.5), 40, 0.6, Some(20)));
        assert!(keeps_as_best(&best_at(30, 0.5), 40, 0.4, Some(20)));
    }

    #[test]
    fn impact_sampling_draws_large_error_frames_more_often_and_its_weights_keep_the_mean_unbiased() {
        let tmp = tempfile::tempdir().unwrap();
        let manifest = dataset::synthetic::damped_fall_dataset(tmp.path(), 2, 1, 30, 16).unwrap();
        let normaliser = Normaliser::from_stats(&manifest.stats);
        let s = ImpactSampler::of_training_split(tmp.path(), &manifest.train, 3, &normaliser).unwrap();
        let p: Vec<f64> = s
            .cumulative
            .iter()
            .scan(0.0, |prev, c| {
                let p = c.2 - *prev;
                *prev = c.2;
                Some(p)
            })
            .collect();
        assert_eq!(p.len(), 2 * (16 - 1 - 3), "every (scene, frame) a step can predict");
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        // E_p[w f] = mean f for any per-frame f: sum p w = 1 entry by entry means p w = 1 / N.
        let n = p.len() as f64;
        for (p, w) in p.iter().zip(&s.weights) {
            assert!((p * w - 1.0 / n).abs() < 1e-12);
            assert!(*p >= 0.5 / n, "half the mass stays uniform");
        }
        // Draws follow p: the most likely entry is drawn about p_max of the time.
        let (imax, pmax) = p
            .iter()
            .copied()
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        let mut rng = step_rng(1, 1);
        let draws = 20_000;
        let hits = (0..draws)
            .filter(|_| {
                let (scene, frame, _) = s.draw(&mut rng);
                (scene, frame) == (s.cumulative[imax].0, s.cumulative[imax].1)
            })
            .count();
        let sd = (pmax * (1.0 - pmax) / draws as f64).sqrt();
        assert!(
            (hits as f64 / draws as f64 - pmax).abs() < 5.0 * sd,
            "{hits} of {draws}, p = {pmax}"
        );
    }
}
