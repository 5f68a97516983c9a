//! Accuracy of a trained model on the scenes of a split, beside the baselines it must beat
//! (`models::baselines`): the paper's one-step MSE (normalised and in (m/s^2)^2) per frame and
//! its rollout position MSE, LagrangeBench's MSE@h, Sinkhorn and kinetic-energy error
//! (`models::metrics`), each rollout's survival, and means over scenes with bootstrap intervals.
//! A blow-up is a result, reported with its frame and scored by `metrics::scored_errors`.

use std::path::Path;

use dataset::{Manifest, Scene, Split};
use models::LearnedSimulator;
use models::baselines::{OneStepBaseline, RolloutBaseline, baseline_rollout, one_step_baseline};
use models::config::Walls;
use models::metrics::{
    FrameError, FreeFall, MaterialError, mean, mean_normalised, model_one_step_errors, position_errors,
    position_errors_by_material,
};
use models::rollout::rollout;
use models::trajectory::{BlowUpLimits, EvalScene};
use serde::{Deserialize, Serialize};
use tables::{Cell, TableBuilder};

use crate::paired::PairedRatio;

mod markdown;
mod summary;
pub use summary::*;

use models::metrics::{
    bootstrap_interval, horizon_mse, kinetic_energy_error, lagrangebench_mse, obstacle_entries, quantile,
    scored_errors, strided_sinkhorn,
};

/// LagrangeBench's horizons.
pub const HORIZONS: [usize; 6] = [1, 5, 10, 20, 50, 100];

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SceneAccuracy {
    pub scene: String,
    pub particles: usize,
    /// Mean of the model's per-frame normalised one-step errors (`one_step`).
    pub one_step_mse: f64,
    /// The one-step errors of the model and of the two baselines, frame by frame (`gravity`
    /// is empty in records made before it).
    pub one_step: Vec<FrameError>,
    pub constant_velocity: Vec<FrameError>,
    #[serde(default)]
    pub gravity: Vec<FrameError>,
    /// The paper's rollout position MSE (m^2, summed over x, y, z): the mean of `rollout_errors`.
    pub rollout_mse: f64,
    /// Per predicted frame, those past a blow-up scored by `metrics::scored_errors`.
    pub rollout_errors: Vec<f64>,
    pub stay_errors: Vec<f64>,
    pub ballistic_errors: Vec<f64>,
    /// (horizon, LagrangeBench's MSE@h from `rollout_errors`); None unless more than h frames
    /// were predicted.
    pub horizon_mse: Vec<(usize, Option<f64>)>,
    /// Sinkhorn divergence (eps fixed) over every 10th frame reached.
    pub sinkhorn: f64,
    /// LagrangeBench's kinetic-energy error over every 10th frame reached.
    pub kinetic_energy_error: f64,
    pub frames: usize,
    pub frames_reached: usize,
    pub blow_up: Option<String>,
    pub ms_per_frame: f64,
    /// The rollout's error split by material, beside the ballistic baseline's on the same
    /// particles, over the frames the model's rollout reached. Absent from older records.
    #[serde(default)]
    pub by_material: Vec<MaterialRollout>,
    /// The share of particles inside an obstacle at some predicted frame the rollout reached
    /// (`metrics::obstacle_entries`), the ballistic baseline's and the truth's over the same
    /// frames (0 from the MPM). Absent from older records.
    #[serde(default)]
    pub obstacle_entries: Option<ObstacleEntries>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObstacleEntries {
    pub model: f64,
    /// The ballistic baseline stops a particle at the last point of its step outside an
    /// obstacle's inside, so it enters none: a check that its stop holds.
    pub ballistic: f64,
    pub truth: f64,
}

impl ObstacleEntries {
    /// On the frames `given..rollout.frames` of both.
    fn of(
        rollout: &models::trajectory::Rollout,
        ballistic: &models::trajectory::Rollout,
        truth: &EvalScene,
        given: usize,
    ) -> ObstacleEntries {
        let statics = &truth.statics;
        let inside = statics.normal_grid.interior(statics.domain_min, statics.domain_max);
        let cell = statics.normal_grid.cell_size;
        let frames = given..rollout.frames;
        ObstacleEntries {
            model: obstacle_entries(frames.clone().map(|t| rollout.frame(t)), &inside, cell),
            ballistic: obstacle_entries(frames.clone().map(|t| ballistic.frame(t)), &inside, cell),
            truth: obstacle_entries(frames.map(|t| truth.frame(t)), &inside, cell),
        }
    }
}

/// One material's part of a scene's rollout error (`metrics::MaterialError`) and the ballistic
/// baseline's MSE on the same particles and frames.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct MaterialRollout {
    pub model: MaterialError,
    pub ballistic_mse: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Accuracy {
    pub model: String,
    pub dataset: String,
    pub split: String,
    /// What the rollouts did with a particle predicted outside the box (the model's config;
    /// None in records made before it was recorded). With `project` no particle can leave the
    /// box, so survival means only that the positions stayed finite.
    #[serde(default)]
    pub walls: Option<Walls>,
    /// Whether the split is held out: the test split of a dataset that draws it from a seed of
    /// its own (`Splits::test_seed`). Every other split is development data.
    #[serde(default)]
    pub held_out: bool,
    pub scenes: Vec<SceneAccuracy>,
    /// The rollouts of the first `keep_rollouts` scenes, with their scene names (not saved).
    #[serde(skip)]
    pub rollouts: Vec<(String, models::trajectory::Rollout)>,
}

pub struct AccuracyOptions {
    pub split: Split,
    /// At most this many scenes of the split.
    pub scenes: usize,
    /// One-step MSE over every N-th frame.
    pub frame_stride: usize,
    /// Sinkhorn entropic regularisation (squared length units) and point budget. The budget is
    /// 400 since the divergence is taken on every 10th frame: 10x the frames at 1/6 the cost
    /// of each (O(points^2)) keeps the accuracy stage near its old time.
    pub sinkhorn_epsilon: f64,
    pub sinkhorn_points: usize,
    /// Particle spacing as a fraction of the scene's dx, for LagrangeBench's kinetic energy
    /// (0.5: 8 particles per cell, the generator's default and every shipped config's).
    pub spacing_in_dx: f64,
    /// Frames of each rollout, the given ones included (None: the scene's full horizon).
    pub rollout_frames: Option<usize>,
    /// The frame each rollout's given frames start at (0: the scene's first). Later, a short
    /// rollout sees impacts instead of free fall. The one-step frames do not depend on it.
    pub rollout_start: usize,
    /// Keep the rollouts of this many scenes in the result (for renders). Only rollouts from
    /// frame 0 are kept: the rollout files and renders set them against the truth's frames
    /// from its first, and a later start would show every frame beside the wrong one.
    pub keep_rollouts: usize,
}

impl AccuracyOptions {
    /// Whether the rollout window fits scenes of `frames` frames for a model of history `m`
    /// (`m + 1` given frames and at least one predicted): `accuracy` would cut a window that does
    /// not to fit, which a study may want and a user who typed the flags would not. The error
    /// names the CLI's flags.
    pub fn check_window(&self, m: usize, frames: usize) -> Result<(), String> {
        let least = m + 2;
        if self.rollout_start + least > frames {
            return Err(format!(
                "--rollout-start {}: the scenes have {frames} frames, and a rollout needs {least} from its start \
                 ({} given, one predicted), so it may start at most at frame {}",
                self.rollout_start,
                m + 1,
                frames.saturating_sub(least)
            ));
        }
        match self.rollout_frames {
            Some(f) if f < least || self.rollout_start + f > frames => Err(format!(
                "--rollout-frames {f}: between {least} (the model's {} given frames and one predicted) and {} \
                 (the scenes' {frames} frames from --rollout-start {})",
                m + 1,
                frames - self.rollout_start,
                self.rollout_start
            )),
            _ => Ok(()),
        }
    }
}

impl Default for AccuracyOptions {
    fn default() -> Self {
        // epsilon = (dx / 2)^2: finer than a particle spacing, so the divergence sees shapes.
        AccuracyOptions {
            split: Split::Valid,
            scenes: 5,
            frame_stride: 1,
            sinkhorn_epsilon: (1.0 / 128.0f64).powi(2),
            sinkhorn_points: 400,
            spacing_in_dx: 0.5,
            rollout_frames: None,
            rollout_start: 0,
            keep_rollouts: 0,
        }
    }
}

pub fn accuracy(
    model: &LearnedSimulator,
    dataset_dir: &Path,
    opts: &AccuracyOptions,
) -> Result<Accuracy, dataset::DatasetError> {
    let manifest = Manifest::read(dataset_dir)?;
    let (mut scenes, mut rollouts) = (Vec::new(), Vec::new());
    for rel in manifest.split(opts.split).iter().take(opts.scenes) {
        let s = EvalScene::of(Scene::read(&dataset_dir.join(rel))?);
        if s.frames < model.config.history + 2 {
            continue;
        }
        let (a, r) = scene_accuracy(model, &s, manifest.dx as f64 * opts.spacing_in_dx, opts);
        scenes.push(a);
        if opts.rollout_start == 0 && rollouts.len() < opts.keep_rollouts {
            rollouts.push((s.name.clone(), r));
        }
    }
    Ok(Accuracy {
        model: model.config.name.clone(),
        dataset: manifest.name,
        split: opts.split.name().into(),
        walls: Some(model.config.walls),
        held_out: opts.split == Split::Test
            && dataset::config::DatasetConfig::parse(&manifest.config).is_ok_and(|c| c.splits.test_seed.is_some()),
        scenes,
        rollouts,
    })
}

fn scene_accuracy(
    model: &LearnedSimulator,
    s: &EvalScene,
    spacing: f64,
    opts: &AccuracyOptions,
) -> (SceneAccuracy, models::trajectory::Rollout) {
    let m = model.config.history;
    let given = m + 1;
    // The rollouts' scene: from `rollout_start` on (at most where m + 2 frames are left).
    let later;
    let rs = match opts.rollout_start.min(s.frames - (m + 2)) {
        0 => s,
        t0 => {
            later = s.from_frame(t0);
            &later
        }
    };
    let frames = opts.rollout_frames.map_or(rs.frames, |f| f.clamp(m + 2, rs.frames));
    let r = rollout(model, &rs.statics, &rs.window(m, m), frames, BlowUpLimits::default());
    let ballistic = baseline_rollout(RolloutBaseline::Ballistic, rs, given, frames);
    let stay_errors = position_errors(&baseline_rollout(RolloutBaseline::Stay, rs, given, frames), rs, given);
    let ballistic_errors = position_errors(&ballistic, rs, given);
    let by_material = material_rollouts(&r, &ballistic, rs, given, r.frames);
    let rollout_errors = scored_errors(&position_errors(&r, rs, given), &stay_errors, frames - given);
    let lb: Vec<f64> = rollout_errors.iter().map(|&e| lagrangebench_mse(e)).collect();
    let n = &model.normaliser;
    let one_step = model_one_step_errors(model, s, opts.frame_stride);
    let accuracy = SceneAccuracy {
        scene: s.name.clone(),
        particles: s.particles,
        one_step_mse: mean_normalised(&one_step),
        one_step,
        constant_velocity: one_step_baseline(OneStepBaseline::ConstantVelocity, s, m, opts.frame_stride, n),
        gravity: one_step_baseline(OneStepBaseline::Gravity, s, m, opts.frame_stride, n),
        rollout_mse: mean(&rollout_errors),
        horizon_mse: HORIZONS.iter().copied().zip(horizon_mse(&lb, &HORIZONS)).collect(),
        rollout_errors,
        stay_errors,
        ballistic_errors,
        sinkhorn: strided_sinkhorn(&r, rs, given, opts.sinkhorn_epsilon, opts.sinkhorn_points),
        kinetic_energy_error: kinetic_energy_error(&r, rs, given, spacing),
        frames,
        frames_reached: r.frames,
        blow_up: r.blow_up.as_ref().map(|b| b.to_string()),
        ms_per_frame: 1e3 * mean(&r.step_seconds),
        by_material,
        obstacle_entries: Some(ObstacleEntries::of(&r, &ballistic, rs, given)),
    };
    (accuracy, r)
}

fn normalised(errors: &[FrameError]) -> Vec<f64> {
    errors.iter().map(|e| e.normalised).collect()
}

impl Accuracy {
    /// "test (held out)" or "valid (development)".
    pub fn split_label(&self) -> String {
        let role = if self.held_out { "held out" } else { "development" };
        format!("{} ({role})", self.split)
    }

    /// The scenes whose rollouts survived: the measures taken over the frames a rollout reached
    /// (Sinkhorn, KE error, by material, entered obstacles) are averaged over these alone,
    /// since a rollout that died early would be scored on fewer, easier frames than the rest.
    pub fn survivors(&self) -> impl Iterator<Item = &SceneAccuracy> {
        self.scenes.iter().filter(|s| s.blow_up.is_none())
    }

    /// The rollout error by material over the surviving rollouts, in the order of
    /// `Material::ALL`.
    pub fn by_material(&self) -> Vec<MaterialSummary> {
        let rows: Vec<MaterialRollout> = self.survivors().flat_map(|s| s.by_material.iter().copied()).collect();
        material_summaries(&rows)
    }

    pub fn summary(&self) -> Summary {
        let per_scene = |f: &dyn Fn(&SceneAccuracy) -> f64| -> Vec<f64> { self.scenes.iter().map(f).collect() };
        let one_step_of = |pick: fn(&SceneAccuracy) -> &Vec<FrameError>| per_scene(&|s| mean_normalised(pick(s)));
        let (one_step, constant_velocity) = (one_step_of(|s| &s.one_step), one_step_of(|s| &s.constant_velocity));
        let with_gravity = self.scenes.iter().all(|s| !s.gravity.is_empty());
        let gravity = if with_gravity {
            one_step_of(|s| &s.gravity)
        } else {
            vec![]
        };
        let frames: Vec<f64> = self.scenes.iter().flat_map(|s| normalised(&s.one_step)).collect();
        let rollout_of = |pick: fn(&SceneAccuracy) -> &Vec<f64>| per_scene(&|s| mean(pick(s)));
        let (rollout, stay, ballistic) = (
            rollout_of(|s| &s.rollout_errors),
            rollout_of(|s| &s.stay_errors),
            rollout_of(|s| &s.ballistic_errors),
        );
        let (one_step_ratio, one_step_baseline) = against_better(
            &one_step,
            ("constant velocity", &constant_velocity),
            ("gravity", &gravity),
        );
        let (rollout_ratio, rollout_baseline) = against_better(&rollout, ("stay", &stay), ("ballistic", &ballistic));
        Summary {
            scenes: self.scenes.len(),
            survived: self.scenes.iter().filter(|s| s.blow_up.is_none()).count(),
            one_step_physical: Estimate::of(&per_scene(&|s| {
                mean(&s.one_step.iter().map(|e| e.physical).collect::<Vec<_>>())
            })),
            frame_median: quantile(&frames, 0.5),
            frame_p90: quantile(&frames, 0.9),
            frame_max: quantile(&frames, 1.0),
            one_step_ratio,
            one_step_baseline,
            free_fall: self.free_fall(),
            obstacle_entries: self.obstacle_entries(),
            rollout_ratio,
            rollout_baseline,
            one_step: Estimate::of(&one_step),
            constant_velocity: Estimate::of(&constant_velocity),
            gravity: with_gravity.then(|| Estimate::of(&gravity)),
            rollout: Estimate::of(&rollout),
            stay: Estimate::of(&stay),
            ballistic: Estimate::of(&ballistic),
        }
    }

    /// Each scene's free-fall ratio, None without free-falling particles.
    fn scene_free_fall(a: &SceneAccuracy) -> Option<f64> {
        FreeFall::total(&a.one_step).ratio()
    }

    fn free_fall(&self) -> Option<Estimate> {
        let ratios: Vec<f64> = self.scenes.iter().filter_map(Self::scene_free_fall).collect();
        (!ratios.is_empty()).then(|| Estimate::of(&ratios))
    }

    fn obstacle_entries(&self) -> Option<EntriesSummary> {
        let entries: Vec<ObstacleEntries> = self.survivors().filter_map(|a| a.obstacle_entries).collect();
        let of = |f: fn(&ObstacleEntries) -> f64| Estimate::of(&entries.iter().map(f).collect::<Vec<f64>>());
        (!entries.is_empty()).then(|| EntriesSummary {
            model: of(|e| e.model),
            ballistic: of(|e| e.ballistic),
            truth: of(|e| e.truth),
        })
    }
}

/// `harness evaluate`: the accuracy of the checkpoint `checkpoint` on `dataset_dir`, written as
/// `accuracy-<dataset>-<split>.{json,md}` to `out` (beside the checkpoint by default); returns
/// the markdown.
pub fn evaluate_to_files(
    checkpoint: &Path,
    device: models::Device,
    dataset_dir: &Path,
    opts: &AccuracyOptions,
    out: Option<&Path>,
) -> anyhow::Result<String> {
    let beside = if checkpoint.is_dir() {
        checkpoint
    } else {
        checkpoint.parent().unwrap_or(Path::new("."))
    };
    let out = out.unwrap_or(beside);
    writable_folder(out)?;
    let model = LearnedSimulator::load(checkpoint, device)?;
    let manifest = Manifest::read(dataset_dir)?;
    opts.check_window(model.config.history, manifest.frames)
        .map_err(|e| anyhow::anyhow!("{}: {e}", dataset_dir.display()))?;
    let result = accuracy(&model, dataset_dir, opts)?;
    let name = format!("accuracy-{}-{}", result.dataset, result.split);
    dataset::atomic::write(
        &out.join(format!("{name}.json")),
        serde_json::to_string_pretty(&result)?,
    )?;
    let md = result.markdown();
    dataset::atomic::write(&out.join(format!("{name}.md")), &md)?;
    Ok(md)
}

/// `out` exists as a folder (made if need be) that takes a file: checked before an evaluation
/// that may take hours, not after it.
fn writable_folder(out: &Path) -> anyhow::Result<()> {
    dataset::atomic::check_writable_folder(out)
        .map_err(|e| anyhow::anyhow!("--out {}: cannot write there: {e}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_that_is_a_file_is_refused_before_any_work() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("taken");
        std::fs::write(&file, "x").unwrap();
        // No checkpoint, no dataset: the refusal comes first, naming the flag and the path.
        let e = evaluate_to_files(
            &tmp.path().join("none"),
            models::Device::Cpu,
            &tmp.path().join("nowhere"),
            &AccuracyOptions::default(),
            Some(&file),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("--out") && e.contains("taken"), "{e}");
        assert!(writable_folder(&tmp.path().join("new")).is_ok());
    }

    #[test]
    fn every_scene_of_the_split_gets_every_metric_and_a_survival_record() {
        let tmp = tempfile::tempdir().unwrap();
        let manifest = dataset::synthetic::damped_fall_dataset(tmp.path(), 1, 2, 50, 14).unwrap();
        let model = crate::fixtures::tiny_hgn(&manifest.stats);
        let a = accuracy(
            &model,
            tmp.path(),
            &AccuracyOptions {
                scenes: 5,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(a.scenes.len(), 2, "both validation scenes");
        for s in &a.scenes {
            assert_eq!(s.frames, 14);
            assert!(s.one_step_mse.is_finite() && s.rollout_mse.is_finite() && s.sinkhorn.is_finite());
            // Every predicted frame is scored, a blown-up rollout's too, and so are the baselines.
            assert_eq!(s.rollout_errors.len(), 14 - 4);
            assert_eq!((s.stay_errors.len(), s.ballistic_errors.len()), (10, 10));
            assert_eq!(s.one_step.len(), s.constant_velocity.len());
            // 10 predicted frames: MSE@5 is there, MSE@10 and beyond need more.
            let (h5, h10) = (s.horizon_mse[1], s.horizon_mse[2]);
            assert_eq!((h5.0, h10.0), (5, 10));
            assert!(h5.1.is_some() && h10.1.is_none());
            assert_eq!(s.blow_up.is_some(), s.frames_reached < 14);
            // Every particle is in one material's row: the shares of the error add up to 1.
            let particles: usize = s.by_material.iter().map(|m| m.model.particles).sum();
            let share: f64 = s.by_material.iter().map(|m| m.model.share).sum();
            assert_eq!(particles, s.particles);
            assert!((share - 1.0).abs() < 1e-9, "{:?}", s.by_material);
        }
        assert!(a.markdown().contains("| valid/1000 |"));
        assert!(a.markdown().contains("by material"));
        let sum = a.summary();
        assert_eq!(sum.scenes, 2);
        assert!(sum.one_step_ratio.ratio.is_finite() && sum.rollout_ratio.ratio.is_finite());
        assert_eq!(
            (sum.one_step_ratio.scenes, sum.rollout_ratio.scenes),
            (2, 2),
            "paired over both scenes"
        );
        // The damped fall's frame-unit gravity (2e-4) is a tenth of its header's g dt^2: the
        // gravity step overshoots, and the better baseline is the one with the lower mean.
        let gravity = sum.gravity.unwrap();
        let (better, values): (&str, Vec<f64>) = if gravity.mean < sum.constant_velocity.mean {
            (
                "gravity",
                a.scenes.iter().map(|s| mean_normalised(&s.gravity)).collect(),
            )
        } else {
            (
                "constant velocity",
                a.scenes.iter().map(|s| mean_normalised(&s.constant_velocity)).collect(),
            )
        };
        assert_eq!(sum.one_step_baseline, better);
        let geometric = (a
            .scenes
            .iter()
            .zip(&values)
            .map(|(s, b)| (s.one_step_mse / b).ln())
            .sum::<f64>()
            / 2.0)
            .exp();
        assert!(
            (sum.one_step_ratio.ratio - geometric).abs() < 1e-12 * geometric,
            "{sum:?}"
        );
        assert_eq!(a.walls, Some(Walls::Project));
        assert!(!a.held_out, "a validation split is development data");
        assert!(a.markdown().starts_with("# tiny on") && a.markdown().contains("(valid (development))"));
        assert!(a.markdown().contains("walls = project"));
    }

    /// A summary stored before the paired ratios (equal-budget records keep summaries) held the
    /// ratio of means as a number: it reads back, its ratios unmeasured.
    #[test]
    fn an_older_summary_with_ratios_of_means_reads_back_unmeasured() {
        let tmp = tempfile::tempdir().unwrap();
        let manifest = dataset::synthetic::damped_fall_dataset(tmp.path(), 1, 2, 30, 10).unwrap();
        let a = accuracy(
            &crate::fixtures::tiny_hgn(&manifest.stats),
            tmp.path(),
            &Default::default(),
        )
        .unwrap();
        let mut json = serde_json::to_value(a.summary()).unwrap();
        let old = json.as_object_mut().unwrap();
        for key in [
            "one_step_paired",
            "rollout_paired",
            "one_step_baseline",
            "rollout_baseline",
            "gravity",
        ] {
            old.remove(key);
        }
        old.insert("one_step_ratio".into(), 0.22.into());
        old.insert("rollout_ratio".into(), 0.6.into());
        let back: Summary = serde_json::from_value(json).unwrap();
        assert_eq!(
            (back.one_step_ratio.scenes, back.rollout_ratio.text()),
            (0, "-".to_string())
        );
        assert!(back.gravity.is_none());
    }

    #[test]
    fn a_rollout_window_past_the_scenes_is_refused_naming_the_flag() {
        let window = |start, frames| AccuracyOptions {
            rollout_start: start,
            rollout_frames: frames,
            ..Default::default()
        };
        // History 3: 4 given frames and one predicted, in scenes of 20 frames.
        for (start, frames) in [(0, None), (15, None), (0, Some(5)), (0, Some(20)), (10, Some(10))] {
            assert_eq!(window(start, frames).check_window(3, 20), Ok(()), "{start} {frames:?}");
        }
        let e = window(16, None).check_window(3, 20).unwrap_err();
        assert!(
            e.contains("--rollout-start 16") && e.contains("at most at frame 15"),
            "{e}"
        );
        for (start, frames) in [(0, Some(4)), (0, Some(21)), (10, Some(11))] {
            let e = window(start, frames).check_window(3, 20).unwrap_err();
            assert!(e.contains(&format!("--rollout-frames {}", frames.unwrap())), "{e}");
            assert!(e.contains(&format!("and {}", 20 - start)), "{e}");
        }
    }

    #[test]
    fn a_later_rollout_start_rolls_out_from_there_and_leaves_the_one_step_frames_alone() {
        let tmp = tempfile::tempdir().unwrap();
        let manifest = dataset::synthetic::damped_fall_dataset(tmp.path(), 1, 1, 50, 14).unwrap();
        let model = crate::fixtures::tiny_hgn(&manifest.stats);
        let opts = |rollout_start| AccuracyOptions {
            scenes: 1,
            rollout_start,
            keep_rollouts: 1,
            ..Default::default()
        };
        let (from0, from5) = (
            accuracy(&model, tmp.path(), &opts(0)).unwrap(),
            accuracy(&model, tmp.path(), &opts(5)).unwrap(),
        );
        let (a, b) = (&from0.scenes[0], &from5.scenes[0]);
        let m = model.config.history;
        assert_eq!(b.frames, 14 - 5, "the scene's frames from 5 on");
        assert_eq!(b.rollout_errors.len(), 14 - 5 - (m + 1));
        assert_eq!(a.one_step, b.one_step, "one-step frames do not depend on the start");
        // Hand-computed: "stay" keeps frame 5 + m, so its first error is the mean over
        // particles of |x[6 + m] - x[5 + m]|^2 in the truth.
        let scene = Scene::read(&tmp.path().join(&manifest.valid[0])).unwrap();
        let n = scene.header.particles;
        let x = |t: usize| &scene.positions[t * n * 3..(t + 1) * n * 3];
        let expected: f64 = x(6 + m)
            .chunks(3)
            .zip(x(5 + m).chunks(3))
            .map(|(p, q)| (0..3).map(|k| ((p[k] - q[k]) as f64).powi(2)).sum::<f64>())
            .sum::<f64>()
            / n as f64;
        assert!(
            (b.stay_errors[0] - expected).abs() <= 1e-9 * expected.max(1e-12),
            "{} against {expected}",
            b.stay_errors[0]
        );
        assert_ne!(a.stay_errors[0], b.stay_errors[0]);
        // Renders set a kept rollout's frames against the truth's from frame 0.
        assert_eq!(from0.rollouts.len(), 1);
        assert!(from5.rollouts.is_empty(), "a rollout from frame 5 was kept for renders");
    }
}
