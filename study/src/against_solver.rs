//! The study's solver stage: the MPM and the main model on the same scenes with `groups_factor`
//! times the groups, both timed in this run on this host, over every frame of each scene (the
//! first frame of each side left out: it holds the MPM kernels' compilation and the network's
//! first allocations), in CPU seconds and in wall seconds.

use std::path::Path;

use anyhow::Result;
use dataset::config::DatasetConfig;
use dataset::{Manifest, Scene, Split};
use models::LearnedSimulator;
use models::metrics::mean;
use models::rollout::{rollout, rollout_with};
use models::sleep::SleepRule;
use models::trajectory::{BlowUpLimits, EvalScene};

use crate::derive::{self, validation_only};
use crate::measure::load_run;
use crate::records::{SleepingRollout, SolverRecord, SolverScene, SolverStride};
use crate::stages::Stage;
use crate::{Study, TrainedRun};
use commands::SolverTiming;
use dataset::resources::process_cpu_seconds;

impl Study {
    /// Returns that dataset's folder for the stability suite.
    pub(super) fn solver(
        &self,
        runs: &[TrainedRun],
        strided: &[(usize, TrainedRun)],
    ) -> Result<Option<std::path::PathBuf>> {
        let plan = &self.cfg.solver;
        let record = self.stage(Stage::Solver, || {
            let base = &self.cfg.datasets.obstacles;
            let (base_config, _) = DatasetConfig::load(base)?;
            let name = format!("{}-{}x-groups", base_config.name, plan.groups_factor);
            let config = derive::dataset(base, &self.dir.join("configs"), &name, |c| {
                validation_only(c, plan.scenes, plan.frames);
                c.scene.groups *= plan.groups_factor;
            })?;
            let data = self.generate(&config)?;
            let run = self.main_run(runs);
            let model = load_run(run, self.opts.device)?;
            let manifest = Manifest::read(&data)?;
            let paths: Vec<_> = manifest.split(Split::Valid).iter().map(|rel| data.join(rel)).collect();
            // The MPM first, every scene in one process of its own; then the model, here.
            let timings = self.mpm_replay(paths.clone(), None)?;
            let mut scenes = Vec::new();
            for (path, &mpm) in paths.iter().zip(&timings) {
                let scene = self.solver_scene(&model, Scene::read(path)?, mpm, 1)?;
                self.log(&format!(
                    "  {}: {} particles, MPM {:.3} CPU-s / {:.3} s a frame, {} {:.3} CPU-s / {:.0} ms a frame",
                    scene.scene,
                    scene.particles,
                    scene.mpm_cpu_seconds_per_frame.unwrap_or(f64::NAN),
                    scene.mpm_wall_seconds_per_frame.unwrap_or(f64::NAN),
                    run.model,
                    scene.model_cpu_seconds_per_frame.unwrap_or(f64::NAN),
                    scene.model_ms_per_frame
                ));
                if let Some(z) = &scene.sleeping {
                    self.log(&format!(
                        "    sleeping: {:.3} CPU-s / {:.0} ms a frame, {:.0}% awake, rollout MSE {:.3e} against {:.3e}",
                        z.cpu_seconds_per_frame.unwrap_or(f64::NAN),
                        z.ms_per_frame,
                        100.0 * z.awake_fraction,
                        z.rollout_mse,
                        scene.model_rollout_mse
                    ));
                }
                scenes.push(scene);
            }
            let mut strides = Vec::new();
            for (k, run) in strided {
                strides.push(self.solver_stride(&data, &manifest, &timings, *k, run)?);
            }
            Ok(SolverRecord {
                groups_factor: plan.groups_factor,
                model: run.model.clone(),
                model_threads: self.opts.threads,
                dataset_dir: data,
                scenes,
                host: Some(eval::host::Host::this()),
                matmul_gflops: Some(eval::matmul::matmul_gflops(2048, 5, self.opts.device)),
                strides,
            })
        })?;
        Ok(Some(record.dataset_dir))
    }

    /// A strided run on the stage's scenes at its stride, beside the same MPM replays.
    fn solver_stride(
        &self,
        data: &Path,
        manifest: &Manifest,
        timings: &[Option<SolverTiming>],
        k: usize,
        run: &TrainedRun,
    ) -> Result<SolverStride> {
        let model = load_run(run, self.opts.device)?;
        let strided = self.strided(data, k)?;
        let mut scenes = Vec::new();
        for (rel, &mpm) in manifest.split(Split::Valid).iter().zip(timings) {
            let scene = self.solver_scene(&model, Scene::read(&strided.join(rel))?, mpm, k)?;
            self.log(&format!(
                "  {} at {k} frames a step: {:.3} CPU-s / {:.0} ms a simulated frame, sleeping {:.3} CPU-s",
                scene.scene,
                scene.model_cpu_seconds_per_frame.unwrap_or(f64::NAN),
                scene.model_ms_per_frame,
                scene
                    .sleeping
                    .as_ref()
                    .and_then(|z| z.cpu_seconds_per_frame)
                    .unwrap_or(f64::NAN),
            ));
            scenes.push(scene);
        }
        Ok(SolverStride {
            frames_per_step: k,
            model: run.model.clone(),
            scenes,
        })
    }

    /// One scene: the model rolls it out from its first frames after a two-frame warm-up,
    /// beside the MPM's replay of it (`mpm`). A scene at `k` frames a step (a strided copy)
    /// has its times and substeps divided by k: per simulated frame, as the MPM's.
    fn solver_scene(
        &self,
        model: &LearnedSimulator,
        scene: Scene,
        mpm: Option<SolverTiming>,
        k: usize,
    ) -> Result<SolverScene> {
        let m = model.config.history;
        let per_frame = 1.0 / k as f64;
        let substeps = per_frame * scene.substeps.iter().skip(1).map(|&s| s as f64).sum::<f64>()
            / (scene.header.frames - 1) as f64;
        let s = EvalScene::of(scene);
        rollout(model, &s.statics, &s.window(m, m), m + 3, BlowUpLimits::default());
        let cpu = process_cpu_seconds();
        let r = rollout(model, &s.statics, &s.window(m, m), s.frames, BlowUpLimits::default());
        let cpu = per_frame * (process_cpu_seconds() - cpu) / r.step_seconds.len().max(1) as f64;
        let errors = models::metrics::position_errors(&r, &s, m + 1);
        let sleeping = sleeping_rollout(model, &s, k);
        Ok(SolverScene {
            scene: s.name.clone(),
            particles: s.particles,
            frames: s.frames,
            mpm_cpu_seconds_per_frame: mpm.map(|t| t.cpu_seconds_per_frame),
            mpm_wall_seconds_per_frame: mpm.map(|t| t.wall_seconds_per_frame),
            mpm_reproduced: mpm.map(|t| t.reproduced),
            mpm_substeps_per_frame: substeps,
            model_cpu_seconds_per_frame: (!r.step_seconds.is_empty()).then_some(cpu),
            model_ms_per_frame: per_frame * 1e3 * mean(&r.step_seconds),
            model_frames_reached: r.frames,
            model_rollout_mse: mean(&errors),
            blow_up: r.blow_up.map(|b| b.to_string()),
            sleeping: Some(sleeping),
        })
    }
}

/// The scene rolled out again with the default sleep rule (at `k` frames a step), timed the
/// same way.
fn sleeping_rollout(model: &LearnedSimulator, s: &EvalScene, k: usize) -> SleepingRollout {
    let m = model.config.history;
    let rule = SleepRule::default().at_stride(k);
    let per_frame = 1.0 / k as f64;
    let cpu = process_cpu_seconds();
    let (r, awake) = rollout_with(
        model,
        &s.statics,
        &s.window(m, m),
        s.frames,
        BlowUpLimits::default(),
        Some(rule),
    );
    let cpu = per_frame * (process_cpu_seconds() - cpu) / r.step_seconds.len().max(1) as f64;
    let awake_fraction =
        awake.iter().map(|&a| a as f64).sum::<f64>() / (awake.len().max(1) * s.particles.max(1)) as f64;
    SleepingRollout {
        rule,
        cpu_seconds_per_frame: (!r.step_seconds.is_empty()).then_some(cpu),
        ms_per_frame: per_frame * 1e3 * mean(&r.step_seconds),
        rollout_mse: mean(&models::metrics::position_errors(&r, s, m + 1)),
        frames_reached: r.frames,
        awake_fraction,
    }
}
