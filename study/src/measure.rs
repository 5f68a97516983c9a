//! The study's measurement stages: accuracy, timing, the sweep, predictability, physics and
//! stability (the solver comparison and scaling have files of their own). Each returns the
//! record its stage stores.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset::config_file::ConfigFile;
use dataset::{Manifest, Scene, Split, triples};
use models::metrics::{mean, mean_squared_error};
use models::rollout::rollout_scene;
use models::trajectory::EvalScene;
use models::{Architecture, LearnedSimulator, ModelConfig, NetworkConfig};
use train::EvaluatedWeights;

use crate::config::{MpmVariant, SweepVariant};
use crate::derive::{self, validation_only};
use crate::records::{AccuracyRecord, Family, StabilityRecord, SweepPoint, SweepRecord};
use crate::stages::Stage;
use crate::{DatasetKind, Study, TrainedRun};
use dataset::config::DatasetConfig;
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

    fn reference_dir(&self) -> Result<PathBuf> {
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

    pub(super) fn sweep(&self, runs: &[TrainedRun]) -> Result<SweepRecord> {
        let plan = &self.cfg.sweep;
        let main = self.main_run(runs);
        let reference = self.reference_dir()?;
        let eval_opts = AccuracyOptions {
            split: Split::Valid,
            scenes: plan.scenes,
            frame_stride: self.cfg.accuracy.frame_stride,
            rollout_frames: Some(plan.rollout_frames),
            ..Default::default()
        };
        let learned = |name: &str, settings: String, model: &LearnedSimulator| -> Result<SweepPoint> {
            Ok(learned_point(name, settings, &accuracy(model, &reference, &eval_opts)?))
        };
        let describe = ModelConfig::shape;
        let mut points = Vec::new();
        // The trained HGNs first, on the same frames. (GNS is left out: at seconds a frame its
        // rollouts over the sweep's frames would cost more than the rest of the study; its time
        // and memory are in the timing stage.)
        let is_hgn = |r: &TrainedRun| ModelConfig::load(&r.config).is_ok_and(|c| c.architecture() == Architecture::Hgn);
        for run in runs.iter().filter(|r| r.dataset_kind == main.dataset_kind && is_hgn(r)) {
            points.push(self.stage(Stage::SweepTrained(&run.model), || {
                let model = load_run(run, self.opts.device)?;
                learned(
                    &run.model,
                    format!("{} (trained budget)", describe(&model.config)),
                    &model,
                )
            })?);
            for &precision in &plan.precisions {
                let name = format!("{}-{}", run.model, precision.name());
                if precision == models::Precision::Bf16 && !models::runtime::native_bf16(self.opts.device) {
                    points.push(self.stage(Stage::SweepTrained(&name), || Ok(emulated_bf16_point(&name)))?);
                    continue;
                }
                points.push(self.stage(Stage::SweepTrained(&name), || {
                    let model = load_run(run, self.opts.device)?.with_precision(precision);
                    let settings = format!(
                        "{} (trained budget, its weights in {})",
                        describe(&model.config),
                        precision.name()
                    );
                    learned(&name, settings, &model)
                })?);
            }
            for &walls in &plan.walls {
                let name = format!("{}-walls-{}", run.model, walls.name());
                points.push(self.stage(Stage::SweepTrained(&name), || {
                    let model = load_run(run, self.opts.device)?.with_walls(walls);
                    let settings = format!("{} (trained budget, walls {})", describe(&model.config), walls.name());
                    learned(&name, settings, &model)
                })?);
            }
        }
        for v in &plan.variants {
            points.push(self.stage(Stage::SweepVariant(&v.name), || {
                let model = self.train_variant(main, v)?;
                learned(&v.name, format!("{} (sweep budget)", describe(&model.config)), &model)
            })?);
        }
        points.extend(self.sweep_mpm(runs, &reference)?);
        Ok(SweepRecord {
            scenes: plan.scenes,
            rollout_frames: plan.rollout_frames,
            points,
        })
    }

    /// The main model's config changed by a sweep variant, trained on the sweep's budget.
    fn train_variant(&self, main: &TrainedRun, v: &SweepVariant) -> Result<LearnedSimulator> {
        let config = derive::model(&main.config, &self.dir.join("configs"), &v.name, |c| {
            apply_variant(c, v)
        })?;
        let run_dir = self.dir.join("runs").join("sweep").join(&v.name);
        self.train(&config, &self.cfg.sweep.budget, &main.dataset_dir, &run_dir)?;
        let run = TrainedRun {
            run_dir,
            config,
            model: v.name.clone(),
            ..main.clone()
        };
        load_run(&run, self.opts.device)
    }

    /// The sweep's MPM points: the reference itself, then the solver at other settings, each
    /// scored against the reference scenes.
    fn sweep_mpm(&self, runs: &[TrainedRun], reference: &Path) -> Result<Vec<SweepPoint>> {
        let plan = &self.cfg.sweep;
        let mut points = Vec::new();
        let (base_config, _) = DatasetConfig::load(&self.cfg.datasets.obstacles)?;
        let ref_manifest = Manifest::read(reference)?;
        points.push(self.stage(Stage::SweepMpmReference, || {
            // The reference scenes simulated again here, over the frames the other points cover.
            let scenes = ref_manifest.split(Split::Valid).iter().take(plan.scenes);
            let timings = self.mpm_replay(
                scenes.map(|rel| reference.join(rel)).collect(),
                Some(plan.rollout_frames),
            )?;
            let ms: Vec<f64> = timings
                .iter()
                .flatten()
                .map(|t| 1e3 * t.wall_seconds_per_frame)
                .collect();
            Ok(SweepPoint {
                name: "mpm (reference)".into(),
                family: Family::Mpm,
                settings: format!("cfl {} (the dataset's)", base_config.solver.cfl),
                ms_per_frame: (!ms.is_empty()).then(|| mean(&ms)),
                rollout_mse: Some(0.0),
                one_step_mse: None,
                diverged: 0,
                note: Some("the ground truth: zero error by definition".into()),
            })
        })?);
        for v in &plan.mpm {
            points.push(self.stage(Stage::SweepMpm(&v.name), || {
                self.mpm_point(v, &base_config.name, main_history(runs), reference, &ref_manifest)
            })?);
        }
        Ok(points)
    }

    /// The solver at a variant's CFL on the reference's validation scenes: its wall time a frame
    /// (simulated again in this process, one thread) and its position error against the reference past the models' history (a variant that
    /// fails or starts from other particles is a point with a note and no values).
    fn mpm_point(
        &self,
        v: &MpmVariant,
        base_name: &str,
        history: usize,
        reference: &Path,
        ref_manifest: &Manifest,
    ) -> Result<SweepPoint> {
        let plan = &self.cfg.sweep;
        let name = format!("{base_name}-mpm-{}", v.name);
        let config = derive::dataset(&self.cfg.datasets.obstacles, &self.dir.join("configs"), &name, |c| {
            validation_only(c, plan.scenes as u32, plan.rollout_frames);
            c.solver.cfl = v.cfl;
        })?;
        let point = |ms, mse, note| SweepPoint {
            name: v.name.clone(),
            family: Family::Mpm,
            settings: format!("cfl {}", v.cfl),
            ms_per_frame: ms,
            rollout_mse: mse,
            one_step_mse: None,
            diverged: 0,
            note,
        };
        let data = match self.generate(&config) {
            Ok(d) => d,
            Err(e) => return Ok(point(None, None, Some(format!("diverged or failed: {e:#}")))),
        };
        let manifest = Manifest::read(&data)?;
        let (mut errors, mut replayed) = (Vec::new(), Vec::new());
        for (rel, ref_rel) in manifest
            .split(Split::Valid)
            .iter()
            .zip(ref_manifest.split(Split::Valid))
        {
            let (a, b) = (Scene::read(&data.join(rel))?, Scene::read(&reference.join(ref_rel))?);
            if a.header.particles != b.header.particles
                || a.frame(0).iter().zip(b.frame(0)).any(|(x, y)| (x - y).abs() > 1e-6)
            {
                let note = format!(
                    "{}: other initial particles than the reference; not comparable",
                    rel.display()
                );
                return Ok(point(None, None, Some(note)));
            }
            for t in history + 1..a.header.frames.min(b.header.frames) {
                errors.push(mean_squared_error(&triples(a.frame(t)), &triples(b.frame(t))));
            }
            replayed.push(data.join(rel));
        }
        let timings = self.mpm_replay(replayed, None)?;
        let ms: Vec<f64> = timings
            .iter()
            .flatten()
            .map(|t| 1e3 * t.wall_seconds_per_frame)
            .collect();
        Ok(point((!ms.is_empty()).then(|| mean(&ms)), Some(mean(&errors)), None))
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

/// A bf16 point on a device that would only emulate bf16: not run (its rollouts would cost
/// 25-60x f32's and measure the emulation), named in the table with the reason.
fn emulated_bf16_point(name: &str) -> SweepPoint {
    SweepPoint {
        name: name.into(),
        family: Family::Learned,
        settings: "its weights in bf16".into(),
        ms_per_frame: None,
        rollout_mse: None,
        one_step_mse: None,
        diverged: 0,
        note: Some(
            "not run: this CPU has no native bf16 (AVX512-BF16 or AMX), and libtorch's emulation of it is 25-60x \
             slower than f32 (models::runtime::native_bf16)"
                .into(),
        ),
    }
}

/// A learned model's sweep point from its accuracy on the sweep's frames; a blown-up rollout
/// is scored past it (by `accuracy`) and keeps the point off the front.
fn learned_point(name: &str, settings: String, a: &eval::accuracy::Accuracy) -> SweepPoint {
    let blown = a.scenes.iter().filter(|s| s.blow_up.is_some()).count();
    let avg = |f: fn(&eval::accuracy::SceneAccuracy) -> f64| Some(mean(&a.scenes.iter().map(f).collect::<Vec<_>>()));
    SweepPoint {
        name: name.into(),
        family: Family::Learned,
        settings,
        ms_per_frame: avg(|s| s.ms_per_frame),
        rollout_mse: avg(|s| s.rollout_mse),
        one_step_mse: avg(|s| s.one_step_mse),
        diverged: blown,
        note: (blown > 0).then(|| {
            format!(
                "{blown} of {} rollouts blew up (scored past it; off the front)",
                a.scenes.len()
            )
        }),
    }
}

/// A sweep variant's changes to the main model's config.
fn apply_variant(c: &mut ModelConfig, v: &SweepVariant) -> Result<()> {
    if let Some(x) = v.message_passing {
        c.set_message_passing(x);
    }
    if let Some(x) = v.levels {
        match &mut c.network {
            NetworkConfig::Hgn(h) => h.levels = x,
            NetworkConfig::Gns(_) => anyhow::bail!(
                "sweep variant {}: levels is an HGN setting, and the main model is a GNS",
                v.name
            ),
        }
    }
    if let Some(x) = v.latent {
        c.latent = x;
    }
    Ok(())
}

/// The history length every configured model shares (the paper's m = 5).
pub(super) fn main_history(runs: &[TrainedRun]) -> usize {
    runs.first()
        .and_then(|r| ModelConfig::load(&r.config).ok())
        .map_or(5, |c| c.history)
}
