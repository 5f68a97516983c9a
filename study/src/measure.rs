//! The study's measurement stages: accuracy, timing, the sweep, predictability, physics and
//! stability (the solver comparison and scaling have files of their own). Each returns the
//! record its stage stores.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset::config_file::ConfigFile;
use dataset::{Manifest, Scene};
use models::rollout::rollout_scene;
use models::trajectory::EvalScene;
use models::{LearnedSimulator, ModelConfig};
use train::EvaluatedWeights;

use crate::records::{AccuracyRecord, StabilityRecord};
use crate::stages::Stage;
use crate::{DatasetKind, Study, TrainedRun};
use eval::accuracy::{AccuracyOptions, accuracy};
use eval::bench_models::{self, ModelsBench};
use eval::stability;

pub(super) fn load_run(run: &TrainedRun, device: tch::Device) -> Result<LearnedSimulator> {
    Ok(LearnedSimulator::load(
        &run.run_dir.join(evaluated_folder(run)),
        device,
    )?)
}

/// The checkpoint the single-model stages evaluate: `best/`, else `last/`.
fn evaluated_folder(run: &TrainedRun) -> &'static str {
    if run.run_dir.join("best").is_dir() {
        "best"
    } else {
        "last"
    }
}

impl Study {
    /// The model the single-model stages use: the first trained on obstacles (else the first).
    pub(super) fn main_run<'a>(&self, runs: &'a [TrainedRun]) -> &'a TrainedRun {
        runs.iter()
            .find(|r| r.dataset_kind == DatasetKind::Obstacles)
            .unwrap_or(&runs[0])
    }

    pub(super) fn reference_dir(&self) -> Result<PathBuf> {
        self.dataset_dir(DatasetKind::Obstacles)
    }

    pub(super) fn accuracy(&self, runs: &[TrainedRun]) -> Result<Vec<AccuracyRecord>> {
        let mut out = Vec::new();
        for run in runs {
            let entry = run.entry(&self.cfg.models);
            let own = ModelConfig::load(&run.config)?.walls;
            let settings = std::iter::once(own).chain(self.cfg.accuracy.walls.iter().copied().filter(|&w| w != own));
            for (walls, split) in settings.flat_map(|w| self.cfg.accuracy.splits.iter().map(move |s| (w, s))) {
                // The model's own walls keep the stage name records had before the setting.
                let other_walls = (walls != own).then_some(walls);
                let suffix = crate::stages::walls_suffix(other_walls);
                let key = Stage::Accuracy {
                    kind: run.dataset_kind,
                    model: &run.model,
                    split: split.name(),
                    walls: other_walls,
                };
                out.push(self.stage(key, || {
                    let model = load_run(run, self.opts.device)?.with_walls(walls);
                    let split = *split;
                    let opts = AccuracyOptions {
                        split,
                        scenes: entry.eval_scenes.unwrap_or(self.cfg.accuracy.scenes_of(split)),
                        frame_stride: entry.eval_frame_stride.unwrap_or(self.cfg.accuracy.frame_stride),
                        rollout_frames: entry.eval_frames,
                        keep_rollouts: 1,
                        ..Default::default()
                    };
                    let mut a = accuracy(&model, &run.dataset_dir, &opts)?;
                    let (mut rollout_file, mut truth_file) = (None, None);
                    if let Some((name, r)) = a.rollouts.pop() {
                        let manifest = Manifest::read(&run.dataset_dir)?;
                        let index: usize = name.rsplit('/').next().and_then(|i| i.parse().ok()).unwrap_or(0);
                        let truth_path = run.dataset_dir.join(&manifest.split(split)[index]);
                        let truth = Scene::read(&truth_path)?;
                        let file = self.dir.join("rollouts").join(format!(
                            "{}-{}-{}{suffix}.h5",
                            run.dataset_kind.label(),
                            run.model,
                            name.replace('/', "-")
                        ));
                        std::fs::create_dir_all(file.parent().expect("a folder"))?;
                        rollout_scene(&truth, &r, &run.model).write(&file)?;
                        (rollout_file, truth_file) = (Some(file), Some(truth_path));
                    }
                    for s in &a.scenes {
                        self.log(&format!(
                            "  {} {}: one-step {:.3e}, rollout {:.3e} ({}/{} frames)",
                            run.model, s.scene, s.one_step_mse, s.rollout_mse, s.frames_reached, s.frames
                        ));
                    }
                    let sum = a.summary();
                    self.log(&format!(
                        "  {} on {split:?}: one-step {} ({} the {}), rollout {} ({} the {}), {}/{} survived",
                        run.model,
                        sum.one_step.text(),
                        sum.one_step_ratio.text(),
                        sum.one_step_baseline,
                        sum.rollout.text(),
                        sum.rollout_ratio.text(),
                        sum.rollout_baseline,
                        sum.survived,
                        sum.scenes
                    ));
                    let weights = EvaluatedWeights::of(&run.run_dir, evaluated_folder(run))?;
                    Ok(AccuracyRecord {
                        dataset_kind: run.dataset_kind,
                        accuracy: a,
                        weights,
                        rollout_file,
                        truth_file,
                    })
                })?);
            }
        }
        Ok(out)
    }

    pub(super) fn timing(&self) -> Result<ModelsBench> {
        self.stage(Stage::Timing, || {
            let (no_obstacles, obstacles) = (
                self.dataset_dir(DatasetKind::NoObstacles)?,
                self.dataset_dir(DatasetKind::Obstacles)?,
            );
            let cases = bench_models::cases(&no_obstacles, &obstacles, &self.cfg.timing.models)?;
            let gflops = eval::matmul::matmul_gflops(2048, 5, self.opts.device);
            self.log(&format!(
                "matmul 2048^3 on {} threads: {gflops:.0} GFLOP/s",
                self.opts.threads
            ));
            let opts = bench_models::BenchOptions {
                cases,
                scenes: self.cfg.timing.scenes,
                stride: self.cfg.timing.stride,
                seconds_per_phase: self.cfg.timing.seconds_per_phase,
                threads: self.opts.threads,
                device: self.opts.device_arg.clone(),
                exe: self.opts.exe.clone(),
                out_dir: self.dir.join("timing"),
            };
            Ok(bench_models::run(&opts, gflops, |l| self.log(l)))
        })
    }

    /// The twins of the main model's scenes (`harness predictability`), in a child process (the
    /// solver's Python stays out of the study), scored from that model's given frames; `None`
    /// where the config plans none.
    pub(super) fn predictability(&self, runs: &[TrainedRun]) -> Result<Option<eval::predictability::Predictability>> {
        let Some(plan) = &self.cfg.predictability else {
            return Ok(None);
        };
        let main = self.main_run(runs);
        self.stage(Stage::Predictability, || {
            let args = commands::PredictabilityArgs {
                dataset: main.dataset_dir.clone(),
                split: plan.split,
                scenes: plan.scenes,
                displacements: plan.displacements.clone(),
                seed: 1,
                given: ModelConfig::load(&main.config)?.history + 1,
                out: self.dir.join("predictability"),
            };
            self.harness(args.to_args())?;
            let path = args.results(&Manifest::read(&main.dataset_dir)?.name);
            let text = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{}: not a predictability record", path.display()))
        })
        .map(Some)
    }

    /// The solver's physics checks, in a child process (the solver's Python stays out of the
    /// study); `None` where the config plans none.
    pub(super) fn physics(&self) -> Result<Option<Vec<commands::PhysicsCheck>>> {
        let Some(plan) = &self.cfg.physics else {
            return Ok(None);
        };
        self.stage(Stage::Physics, || {
            let args = commands::PhysicsArgs {
                seconds: plan.seconds,
                out: self.dir.join("physics"),
            };
            self.harness(args.to_args())?;
            let path = args.results();
            let text = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{}: not the physics checks", path.display()))
        })
        .map(Some)
    }

    pub(super) fn stability(&self, runs: &[TrainedRun], large: Option<&Path>) -> Result<StabilityRecord> {
        let plan = &self.cfg.stability;
        let main = self.main_run(runs);
        let mut outcomes = Vec::new();
        for run in runs.iter().filter(|r| r.dataset_kind == main.dataset_kind) {
            if !run.entry(&self.cfg.models).stability {
                continue;
            }
            outcomes.extend(self.stage(Stage::Stability(&run.model), || {
                let model = load_run(run, self.opts.device)?;
                let m = model.config.history;
                let manifest = Manifest::read(&run.dataset_dir)?;
                let scene = EvalScene::of(
                    Scene::read(&run.dataset_dir.join(&manifest.valid[0]))
                        .context("the stability suite starts from valid/0")?,
                );
                let large_scene = match large {
                    Some(dir) => {
                        let lm = Manifest::read(dir)?;
                        Some(EvalScene::of(Scene::read(&dir.join(&lm.valid[0]))?))
                    }
                    None => None,
                };
                let cases = stability::cases(
                    &scene,
                    large_scene.as_ref(),
                    m,
                    plan.frames,
                    plan.long_factor * scene.frames,
                );
                let mut out = Vec::new();
                for c in &cases {
                    let o = stability::run_case(&model, c);
                    self.log(&format!("  {} / {}: {}", run.model, c.name, o.verdict()));
                    out.push(o);
                }
                Ok(out)
            })?);
        }
        Ok(StabilityRecord { outcomes })
    }
}

/// The history length every configured model shares (the paper's m = 5).
pub(super) fn main_history(runs: &[TrainedRun]) -> usize {
    runs.first()
        .and_then(|r| ModelConfig::load(&r.config).ok())
        .map_or(5, |c| c.history)
}
