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
    EvalScene, FrameError, FreeFall, MaterialError, mean, mean_normalised, model_one_step_errors, position_errors,
    position_errors_by_material,
};
use models::rollout::{BlowUpLimits, rollout};
use serde::{Deserialize, Serialize};
use tables::{Cell, TableBuilder};

use crate::paired::PairedRatio;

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
        rollout: &models::rollout::Rollout,
        ballistic: &models::rollout::Rollout,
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
    pub rollouts: Vec<(String, models::rollout::Rollout)>,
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
) -> (SceneAccuracy, models::rollout::Rollout) {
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

/// A mean over scenes with its 95% bootstrap interval (None from fewer than two scenes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub mean: f64,
    pub interval: Option<(f64, f64)>,
}

impl Estimate {
    pub fn of(per_scene: &[f64]) -> Estimate {
        Estimate {
            mean: mean(per_scene),
            interval: bootstrap_interval(per_scene, 2000),
        }
    }

    /// "4.21 [3.10, 5.02]".
    pub fn text(&self) -> String {
        match self.interval {
            Some((lo, hi)) => format!("{} [{}, {}]", sig(self.mean), sig(lo), sig(hi)),
            None => sig(self.mean),
        }
    }
}

/// What a record's `walls` setting means for its survival count.
pub fn walls_text(walls: Option<Walls>) -> &'static str {
    match walls {
        Some(Walls::Project) => {
            "walls = project: every predicted particle is moved back into the box, so none can escape and survival means \
             only finite positions; the paper's rollouts have no projection"
        }
        Some(Walls::None) => "walls = none, the paper's rollout: the network's positions as predicted",
        None => "walls not recorded",
    }
}

/// Three significant digits.
pub fn sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    if x.abs() >= 1e-3 && x.abs() < 1e5 {
        format!("{x:.digits$}")
    } else {
        format!("{x:.2e}")
    }
}

/// An accuracy record read against its baselines: means over scenes with intervals, the
/// per-frame distribution of the one-step error, and the model's error as a fraction of the
/// better baseline's, paired by scene (`PairedRatio`). The better baseline is the one with
/// the lower mean over the split's scenes; the fields absent from older records read as
/// unmeasured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub scenes: usize,
    pub survived: usize,
    /// Normalised one-step MSE of the model and the baselines.
    pub one_step: Estimate,
    pub constant_velocity: Estimate,
    #[serde(default)]
    pub gravity: Option<Estimate>,
    /// The model's one-step MSE in (m/s^2)^2.
    pub one_step_physical: Estimate,
    /// The model's per-frame normalised one-step errors over all scenes: median, 90th
    /// percentile, max.
    pub frame_median: Option<f64>,
    pub frame_p90: Option<f64>,
    pub frame_max: Option<f64>,
    /// Model / better one-step baseline, per scene, and that baseline's name. Stored under
    /// another key than the ratio of means older records hold, which they read as unmeasured.
    #[serde(default, rename = "one_step_paired")]
    pub one_step_ratio: PairedRatio,
    #[serde(default)]
    pub one_step_baseline: String,
    /// The model's free-fall ratio (`metrics::FreeFall`) over the scenes with free-falling
    /// particles on the evaluated frames: 1 falls at g; both one-step baselines give ~0.
    #[serde(default)]
    pub free_fall: Option<Estimate>,
    /// Entered obstacles (`ObstacleEntries`) over the scenes whose records have the measure.
    #[serde(default)]
    pub obstacle_entries: Option<EntriesSummary>,
    /// Rollout position MSE (m^2) of the model and the baselines.
    pub rollout: Estimate,
    pub stay: Estimate,
    pub ballistic: Estimate,
    /// Model / better rollout baseline, per scene, and that baseline's name.
    #[serde(default, rename = "rollout_paired")]
    pub rollout_ratio: PairedRatio,
    #[serde(default)]
    pub rollout_baseline: String,
}

/// The better of two baselines over a split (the lower mean over its scenes), by name, and
/// the model's per-scene ratio to it. `a` and `b` are (name, per-scene values); `b` may be
/// unmeasured (empty).
fn against_better(model: &[f64], a: (&str, &[f64]), b: (&str, &[f64])) -> (PairedRatio, String) {
    let better = if b.1.len() == model.len() && mean(b.1) < mean(a.1) {
        b
    } else {
        a
    };
    (PairedRatio::of(model, better.1), better.0.to_string())
}

/// Means over scenes of `ObstacleEntries`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct EntriesSummary {
    pub model: Estimate,
    pub ballistic: Estimate,
    pub truth: Estimate,
}

/// One material's rollout error over the scenes that hold it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MaterialSummary {
    pub material: dataset::Material,
    pub scenes: usize,
    /// Means over those scenes of the model's and the ballistic baseline's MSE on the
    /// material's particles (m^2), and of its share of each scene's rollout error.
    pub mse: Estimate,
    pub ballistic: Estimate,
    pub share: f64,
    /// Model / ballistic.
    pub ratio: f64,
}

/// Each material's rollout error over the scenes that hold it, in the order of
/// `Material::ALL`: `rows` holds at most one row per material and scene.
pub fn material_summaries(rows: &[MaterialRollout]) -> Vec<MaterialSummary> {
    dataset::Material::ALL
        .iter()
        .filter_map(|&material| {
            let rows: Vec<&MaterialRollout> = rows.iter().filter(|m| m.model.material == material).collect();
            let of = |f: fn(&MaterialRollout) -> f64| rows.iter().map(|m| f(m)).collect::<Vec<f64>>();
            let (mse, ballistic) = (
                Estimate::of(&of(|m| m.model.mse)),
                Estimate::of(&of(|m| m.ballistic_mse)),
            );
            (!rows.is_empty()).then(|| MaterialSummary {
                material,
                scenes: rows.len(),
                share: mean(&of(|m| m.model.share)),
                ratio: mse.mean / ballistic.mean,
                mse,
                ballistic,
            })
        })
        .collect()
}

/// `rollout`'s error split by material (`metrics::position_errors_by_material`) beside the
/// ballistic baseline's on the same particles, over the predicted frames up to `frames`.
pub fn material_rollouts(
    rollout: &models::rollout::Rollout,
    ballistic: &models::rollout::Rollout,
    scene: &EvalScene,
    given: usize,
    frames: usize,
) -> Vec<MaterialRollout> {
    position_errors_by_material(rollout, scene, given, frames)
        .into_iter()
        .zip(position_errors_by_material(ballistic, scene, given, frames))
        .map(|(model, b)| MaterialRollout {
            model,
            ballistic_mse: b.mse,
        })
        .collect()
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

    pub fn markdown(&self) -> String {
        let sum = self.summary();
        let mut s = format!("# {} on {} ({})\n\n", self.model, self.dataset, self.split_label());
        s += &format!(
            "Means over {} scenes with 95% bootstrap intervals over scenes; ratios are the geometric mean of the per-scene \
             ratios with a paired 95% Student-t interval on their log. One-step MSE (normalised acceleration): model {}, \
             constant velocity {}, gravity {} (model / {}: {}); per frame median {}, 90th percentile {}, max {}. Rollout \
             position MSE (m^2): model {}, stay {}, ballistic {} (model / {}: {}); {} of {} rollouts survived ({}).\n\n",
            sum.scenes,
            sum.one_step.text(),
            sum.constant_velocity.text(),
            sum.gravity.map_or("-".into(), |g| g.text()),
            sum.one_step_baseline,
            sum.one_step_ratio.text(),
            sum.frame_median.map_or("-".into(), sig),
            sum.frame_p90.map_or("-".into(), sig),
            sum.frame_max.map_or("-".into(), sig),
            sum.rollout.text(),
            sum.stay.text(),
            sum.ballistic.text(),
            sum.rollout_baseline,
            sum.rollout_ratio.text(),
            sum.survived,
            sum.scenes,
            walls_text(self.walls),
        );
        if let Some(f) = sum.free_fall {
            s += &format!(
                "Free-fall ratio (the predicted acceleration along gravity over g, on the particles the MPM has in free \
                 fall on the evaluated frames; 1 falls at g, both one-step baselines ~0): {}.\n\n",
                f.text()
            );
        }
        if let Some(e) = sum.obstacle_entries {
            s += &format!(
                "Entered obstacles (ours): the share of particles inside an obstacle at some predicted frame, model {} \
                 against the ballistic baseline's {} and the truth's {} on the same frames (the MPM stops its particles at \
                 the surface).\n\n",
                e.model.text(),
                e.ballistic.text(),
                e.truth.text()
            );
        }
        let horizons: Vec<String> = HORIZONS.iter().map(|h| format!("MSE@{h} (LB)")).collect();
        let mut names = vec![
            "scene",
            "particles",
            "one-step MSE",
            "constant velocity",
            "gravity",
            "free fall (g)",
            "rollout MSE (m^2)",
            "stay",
            "ballistic",
        ];
        names.extend(horizons.iter().map(String::as_str));
        names.extend([
            "Sinkhorn (eps fixed)",
            "KE error (LB)",
            "entered obstacles (truth)",
            "frames reached",
            "ms/frame",
        ]);
        let mut t = TableBuilder::new(&names);
        for a in &self.scenes {
            let mut row: Vec<Cell> = vec![
                a.scene.clone().into(),
                a.particles.into(),
                sig(a.one_step_mse).into(),
                sig(mean_normalised(&a.constant_velocity)).into(),
                if a.gravity.is_empty() {
                    "-".into()
                } else {
                    sig(mean_normalised(&a.gravity)).into()
                },
                Self::scene_free_fall(a)
                    .map_or("-".into(), |r| format!("{r:.3}"))
                    .into(),
                sig(a.rollout_mse).into(),
                sig(mean(&a.stay_errors)).into(),
                sig(mean(&a.ballistic_errors)).into(),
            ];
            row.extend(a.horizon_mse.iter().map(|(_, v)| v.map_or("-".into(), sig).into()));
            let blew_up = if a.blow_up.is_some() { " (blew up)" } else { "" };
            // The measures over the frames reached are not numbers for a rollout that died.
            let reached = |text: String| -> Cell {
                match a.blow_up {
                    Some(_) => format!("diverged at {}", a.frames_reached).into(),
                    None => text.into(),
                }
            };
            row.extend([
                reached(sig(a.sinkhorn)),
                reached(sig(a.kinetic_energy_error)),
                reached(
                    a.obstacle_entries
                        .map_or("-".into(), |o| format!("{:.3} ({:.3})", o.model, o.truth)),
                ),
                format!("{}/{}{blew_up}", a.frames_reached, a.frames).into(),
                format!("{:.1}", a.ms_per_frame).into(),
            ]);
            t.row(row);
        }
        s += &t.markdown();
        for a in self.scenes.iter().filter(|a| a.blow_up.is_some()) {
            s += &format!("\n- {}: {}", a.scene, a.blow_up.as_deref().unwrap_or_default());
        }
        s + &self.material_markdown()
    }

    fn material_markdown(&self) -> String {
        let materials = self.by_material();
        if materials.is_empty() {
            return String::new();
        }
        let s = "\n\nRollout position MSE (m^2) by material, over the frames each rollout reached; `share`: the \
                     material's part of its scenes' rollout error (mean over the scenes that hold it).\n\n"
            .to_string();
        let mut t = TableBuilder::new(&["material", "scenes", "rollout MSE (m^2)", "ballistic", "ratio", "share"]);
        for m in &materials {
            t.row(vec![
                m.material.name().into(),
                m.scenes.into(),
                m.mse.text().into(),
                m.ballistic.text().into(),
                format!("{:.2}", m.ratio).into(),
                format!("{:.2}", m.share).into(),
            ]);
        }
        s + &t.markdown()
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
