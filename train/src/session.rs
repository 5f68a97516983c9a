//! A run between its steps: opening or resuming its folder, the step loop, evaluations,
//! the best checkpoint and the progress shown.

use super::*;

/// A run between its steps: its folder, the model and optimiser as of `state.step`, and the
/// fixed evaluation scenes with their baselines.
pub(super) struct Session<'a> {
    budget: &'a TrainConfig,
    pub(super) config: ModelConfig,
    normaliser: Normaliser,
    run: RunDir,
    /// The trained weights, which Adam updates.
    pub(super) model: LearnedSimulator,
    /// Their running mean where the budget averages weights.
    average: Option<WeightAverage>,
    adam: Adam,
    pub(super) state: TrainState,
    pub(super) train_eval: Vec<EvalScene>,
    valid_eval: Vec<EvalScene>,
    baselines: EvalBaselines,
}

impl<'a> Session<'a> {
    /// Opens (or resumes) the run folder: a new run's initial weights come from its seed, a
    /// resumed one's from `last/`; log lines and snapshots past the resumed step are dropped.
    pub(super) fn open(
        config: ModelConfig,
        budget: &'a TrainConfig,
        dataset_dir: &Path,
        manifest: &Manifest,
        out: &Path,
        opts: &TrainOptions,
    ) -> Result<Session<'a>, TrainError> {
        check_eval_scenes_fit(dataset_dir, manifest, budget)?;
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
    pub(super) fn evaluated(&self) -> &LearnedSimulator {
        self.average.as_ref().map_or(&self.model, |a| &a.averaged)
    }

    pub(super) fn meta(&self, step: u64) -> CheckpointMeta {
        CheckpointMeta {
            format: FORMAT.into(),
            model: self.config.clone(),
            normaliser: self.normaliser,
            step,
        }
    }

    /// Steps until the budget, `stop_after` or Ctrl-C; returns whether Ctrl-C stopped it.
    pub(super) fn run(
        &mut self,
        dataset_dir: &Path,
        manifest: &Manifest,
        opts: &TrainOptions,
    ) -> Result<bool, TrainError> {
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
    pub(super) fn record(&mut self, step: u64, loss: Option<f64>, seconds: f64) -> Result<(), TrainError> {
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
    pub(super) fn checkpoint(&mut self, step: u64, last_step: bool, bar: &ProgressBar) -> Result<(), TrainError> {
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
    pub(super) fn evaluate(&mut self, step: u64, bar: &ProgressBar) -> Result<(), TrainError> {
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
    pub(super) fn save_last(&self, step: u64) -> Result<(), TrainError> {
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
pub(super) fn keeps_as_best(state: &TrainState, step: u64, one_step_valid: f64, average_from: Option<u64>) -> bool {
    let averaged = average_from.is_some_and(|from| step > from);
    averaged || state.best_valid.is_none_or(|b| one_step_valid < b)
}

/// The first `n` scenes of a split, read whole: the fixed scenes every evaluation uses.
pub(super) fn eval_scenes(dataset_dir: &Path, paths: &[PathBuf], n: usize) -> Result<Vec<EvalScene>, TrainError> {
    paths
        .iter()
        .take(n)
        .map(|p| Ok(EvalScene::of(Scene::read(&dataset_dir.join(p))?)))
        .collect()
}

/// The baselines on the run's evaluation frames, measured once per run folder (its stamp fixes
/// the scenes and frames they depend on) and read back on resumption.
pub(super) fn run_baselines(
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
pub(super) fn frame_sampler(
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
pub(super) fn show_progress(bar: &ProgressBar, step: u64, steps: u64, loss: Option<f64>, rate: f64) {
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
pub(super) fn check_dataset(manifest: &Manifest, config: &ModelConfig, dataset_dir: &Path) -> Result<(), TrainError> {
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
pub(super) fn resume(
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
pub(super) fn check_finite(model: &LearnedSimulator, step: u64, one_step_valid: f64) -> Result<(), TrainError> {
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
pub(super) fn log_evaluation(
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

pub(super) fn progress_bar(len: u64, pos: u64, visible: bool) -> ProgressBar {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
