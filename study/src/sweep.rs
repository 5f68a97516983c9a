//! The speed/accuracy sweep: the trained HGNs (again in other precisions and walls), variants
//! trained on the sweep's budget, the main model at larger time strides, and the MPM at larger
//! CFL numbers, every point scored on the same validation scenes and seconds (`SweepWindow`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset::config_file::ConfigFile;
use dataset::{Manifest, Scene, Split, triples};
use models::metrics::{mean, mean_squared_error};
use models::{Architecture, LearnedSimulator, ModelConfig, NetworkConfig};

use crate::config::{MpmVariant, SweepVariant};
use crate::derive::{self, validation_only};
use crate::measure::load_run;
use crate::records::{Family, SweepPoint, SweepRecord};
use crate::stages::Stage;
use crate::{Study, TrainedRun};
use dataset::config::DatasetConfig;
use eval::accuracy::{Accuracy, AccuracyOptions, accuracy};

/// The reference frames every sweep point is scored on. A model at k frames a step needs its
/// m + 1 given frames on every k-th frame, so every point is given the truth to frame m times
/// the largest stride and scored on the frames after it: as many as fit in the plan's
/// `rollout_frames`, rounded down to a multiple of the largest stride so each stride ends on
/// the same frame (a point at stride k is scored on every k-th of them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepWindow {
    /// The last frame given from the truth.
    pub given: usize,
    /// The frames scored after it.
    pub scored: usize,
}

impl SweepWindow {
    pub fn new(history: usize, strides: &[usize], rollout_frames: usize) -> Result<SweepWindow, String> {
        let k = strides.iter().copied().max().unwrap_or(1).max(1);
        let given = history * k;
        let scored = rollout_frames.saturating_sub(given + 1) / k * k;
        if scored == 0 {
            return Err(format!(
                "sweep.rollout_frames {rollout_frames}: with a history of {history} frames and strides up to {k}, every \
                 point is given the truth to frame {given}, and one step after it needs {} frames",
                given + k + 1
            ));
        }
        Ok(SweepWindow { given, scored })
    }

    /// The accuracy options' rollout start and length (given frames included) at k frames a
    /// step, counted in that stride's frames.
    pub fn at_stride(&self, history: usize, k: usize) -> (usize, usize) {
        (self.given / k - history, history + 1 + self.scored / k)
    }

    /// The first and last scored frame.
    pub fn frames(&self) -> (usize, usize) {
        (self.given + 1, self.given + self.scored)
    }
}

impl Study {
    /// The main model trained again, on its own budget, on its training data at each of the
    /// sweep's strides (`dataset::stride`: the same trajectories, every k-th frame); each with
    /// its frames a step.
    pub(super) fn train_strides(&self, runs: &[TrainedRun]) -> Result<Vec<(usize, TrainedRun)>> {
        let main = self.main_run(runs);
        let budget = &main.entry(&self.cfg.models).budget;
        let mut out = Vec::new();
        for &k in &self.cfg.sweep.strides {
            let run = self.stage(Stage::TrainStride(k), || {
                let model = format!("{}-stride{k}", main.model);
                let data = self.strided(&main.dataset_dir, k)?;
                let run_dir = self.dir.join("runs").join("strides").join(&model);
                self.train(&main.config, budget, &data, &run_dir)?;
                Ok(TrainedRun {
                    dataset_dir: data,
                    model,
                    run_dir,
                    ..main.clone()
                })
            })?;
            out.push((k, run));
        }
        Ok(out)
    }

    pub(super) fn sweep(&self, runs: &[TrainedRun], strided: &[(usize, TrainedRun)]) -> Result<SweepRecord> {
        let plan = &self.cfg.sweep;
        let main = self.main_run(runs);
        let reference = self.reference_dir()?;
        let history = ModelConfig::load(&main.config)?.history;
        let window = SweepWindow::new(history, &plan.strides, plan.rollout_frames).map_err(anyhow::Error::msg)?;
        let frames = Manifest::read(&reference)?.frames;
        anyhow::ensure!(
            frames > window.frames().1,
            "{}: {frames} frames a scene, and the sweep scores to frame {}",
            reference.display(),
            window.frames().1
        );
        let learned = |name: &str, settings: String, model: &LearnedSimulator| -> Result<SweepPoint> {
            let a = self.sweep_accuracy(model, &reference, window, 1)?;
            Ok(learned_point(name, settings, &a, 1, window))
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
        for (k, run) in strided {
            points.push(self.stage(Stage::SweepStride(*k), || {
                self.stride_point(main, run, *k, &reference, window)
            })?);
        }
        points.extend(self.sweep_mpm(&reference, window)?);
        Ok(SweepRecord {
            scenes: plan.scenes,
            rollout_frames: plan.rollout_frames,
            points,
        })
    }

    /// `model`'s accuracy on the sweep's scenes of `data` (the reference, or its copy at `k`
    /// frames a step) over the window's frames.
    fn sweep_accuracy(&self, model: &LearnedSimulator, data: &Path, window: SweepWindow, k: usize) -> Result<Accuracy> {
        let (rollout_start, rollout_frames) = window.at_stride(model.config.history, k);
        let opts = AccuracyOptions {
            split: Split::Valid,
            scenes: self.cfg.sweep.scenes,
            frame_stride: self.cfg.accuracy.frame_stride,
            rollout_start,
            rollout_frames: Some(rollout_frames),
            ..Default::default()
        };
        Ok(accuracy(model, data, &opts)?)
    }

    /// A strided run's point: scored on the reference's validation scenes at its stride.
    fn stride_point(
        &self,
        main: &TrainedRun,
        run: &TrainedRun,
        k: usize,
        reference: &Path,
        window: SweepWindow,
    ) -> Result<SweepPoint> {
        // Its training data is the reference's copy where the main model trained on the reference.
        let data = if main.dataset_dir == reference {
            run.dataset_dir.clone()
        } else {
            self.strided(reference, k)?
        };
        let model = load_run(run, self.opts.device)?;
        let a = self.sweep_accuracy(&model, &data, window, k)?;
        let settings = format!(
            "{} at {k} frames a step (trained on {}, its own budget)",
            ModelConfig::shape(&model.config),
            run.dataset_dir.file_name().unwrap_or_default().to_string_lossy()
        );
        Ok(learned_point(&run.model, settings, &a, k, window))
    }

    /// The dataset at `source` strided by `k`, beside it under the data root (made again each
    /// time: seconds, and a copy of the source as it is now).
    pub(super) fn strided(&self, source: &Path, k: usize) -> Result<PathBuf> {
        let name = Manifest::read(source)?.name;
        let out = self.opts.data_root.join(format!("{name}-stride{k}"));
        let s = dataset::stride::stride_dataset(source, k, &out).with_context(|| format!("striding {name} by {k}"))?;
        self.log(&format!(
            "  {}: {} scenes of {} frames at {} s",
            out.display(),
            s.scenes,
            s.frames,
            s.frame_dt
        ));
        Ok(out)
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
    fn sweep_mpm(&self, reference: &Path, window: SweepWindow) -> Result<Vec<SweepPoint>> {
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
                frames_per_step: None,
                ballistic_mse: None,
                scored_frames: Some(window.frames()),
            })
        })?);
        for v in &plan.mpm {
            points.push(self.stage(Stage::SweepMpm(&v.name), || {
                self.mpm_point(v, &base_config.name, window, reference, &ref_manifest)
            })?);
        }
        Ok(points)
    }

    /// The solver at a variant's CFL on the reference's validation scenes: its wall time a frame
    /// (simulated again in this process's child, one thread) and its position error against the
    /// reference over the window's frames (a variant that fails or starts from other particles
    /// is a point with a note and no values).
    fn mpm_point(
        &self,
        v: &MpmVariant,
        base_name: &str,
        window: SweepWindow,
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
            frames_per_step: None,
            ballistic_mse: None,
            scored_frames: Some(window.frames()),
        };
        let data = match self.generate(&config) {
            Ok(d) => d,
            Err(e) => return Ok(point(None, None, Some(format!("diverged or failed: {e:#}")))),
        };
        let manifest = Manifest::read(&data)?;
        let (first, last) = window.frames();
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
            for t in first..=last.min(a.header.frames.min(b.header.frames) - 1) {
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
        frames_per_step: Some(1),
        ballistic_mse: None,
        scored_frames: None,
    }
}

/// A learned model's sweep point at `k` frames a step from its accuracy on the window's frames:
/// its time a simulated frame (a step's over k), its rollout error beside the ballistic
/// baseline's on the same frames and stride. A blown-up rollout is scored past it (by
/// `accuracy`) and keeps the point off the front. The one-step error is kept at k = 1 only:
/// at another stride it is the error of a k-frame step in that dataset's units.
fn learned_point(name: &str, settings: String, a: &Accuracy, k: usize, window: SweepWindow) -> SweepPoint {
    let blown = a.scenes.iter().filter(|s| s.blow_up.is_some()).count();
    let avg =
        |f: &dyn Fn(&eval::accuracy::SceneAccuracy) -> f64| Some(mean(&a.scenes.iter().map(f).collect::<Vec<_>>()));
    SweepPoint {
        name: name.into(),
        family: Family::Learned,
        settings,
        ms_per_frame: avg(&|s| s.ms_per_frame / k as f64),
        rollout_mse: avg(&|s| s.rollout_mse),
        one_step_mse: if k == 1 { avg(&|s| s.one_step_mse) } else { None },
        diverged: blown,
        note: (blown > 0).then(|| {
            format!(
                "{blown} of {} rollouts blew up (scored past it; off the front)",
                a.scenes.len()
            )
        }),
        frames_per_step: Some(k),
        ballistic_mse: avg(&|s| mean(&s.ballistic_errors)),
        scored_frames: Some(window.frames()),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stride_is_given_the_same_truth_and_scored_to_the_same_frame() {
        // No strides: given the first m + 1 frames, scored on the rest, as before strides.
        let w = SweepWindow::new(5, &[], 40).unwrap();
        assert_eq!((w, w.at_stride(5, 1)), (SweepWindow { given: 5, scored: 34 }, (0, 40)));
        // Strides 2 and 4: the truth to frame 20 for all, 76 frames after it (79 rounded down).
        let w = SweepWindow::new(5, &[2, 4], 100).unwrap();
        assert_eq!(w, SweepWindow { given: 20, scored: 76 });
        assert_eq!(w.frames(), (21, 96));
        for k in [1, 2, 4] {
            let (start, frames) = w.at_stride(5, k);
            // Its given frames end on frame 20, its last predicted one is frame 96.
            assert_eq!((start + 5) * k, 20, "k = {k}");
            assert_eq!((start + frames - 1) * k, 96, "k = {k}");
        }
        let e = SweepWindow::new(5, &[4], 24).unwrap_err();
        assert!(e.contains("sweep.rollout_frames 24") && e.contains("needs 25"), "{e}");
        assert!(SweepWindow::new(5, &[4], 25).is_ok());
    }
}
