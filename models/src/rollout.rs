//! Rollout (paper Algorithm 1): from the first m + 1 true frames, predict accelerations and
//! integrate v[n+1] = v[n] + a, x[n+1] = x[n] + v[n+1], rebuilding the graph each frame; with
//! `walls = "project"` (the default) a position outside the domain's box is then moved onto
//! it (`History::project_into_box`), and with `obstacle_contact = "project"` a step into an
//! obstacle is cut at its surface (`contact`). A NaN,
//! particles far outside the domain or speeds beyond a bound stop the rollout with a report;
//! the frames before the failure are kept.

use std::path::{Path, PathBuf};
use std::time::Instant;

use dataset::{DatasetError, Scene, SceneHeader};

use crate::config::{ObstacleContact, Walls};
use crate::features::{History, SceneStatics};
use crate::ghost::GhostSelector;
use crate::simulator::LearnedSimulator;

/// When a rollout counts as blown up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlowUpLimits {
    /// Distance outside the domain box, as a fraction of its largest side.
    pub escape_fraction: f32,
    /// Speed per frame, as a fraction of the domain's largest side.
    pub speed_fraction: f32,
}

impl Default for BlowUpLimits {
    fn default() -> Self {
        // The solver keeps particles inside the box and moves them < 0.1 of it per frame; a
        // particle half a domain out, or crossing half of it in one frame, is no physics.
        BlowUpLimits {
            escape_fraction: 0.5,
            speed_fraction: 0.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BlowUp {
    #[error("frame {frame}: {count} particles have non-finite positions (first: {first:?})")]
    NonFinite {
        frame: usize,
        count: usize,
        first: Vec<usize>,
    },
    #[error("frame {frame}: {count} particles are more than {limit:.3} outside the domain (first: {first:?})")]
    Escaped {
        frame: usize,
        count: usize,
        first: Vec<usize>,
        limit: f32,
    },
    #[error(
        "frame {frame}: {count} particles move faster than {limit:.3} per frame (first: {first:?}, fastest {fastest:.3})"
    )]
    TooFast {
        frame: usize,
        count: usize,
        first: Vec<usize>,
        limit: f32,
        fastest: f32,
    },
}

impl BlowUp {
    pub fn frame(&self) -> usize {
        match self {
            BlowUp::NonFinite { frame, .. } | BlowUp::Escaped { frame, .. } | BlowUp::TooFast { frame, .. } => *frame,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Rollout {
    /// `frames * particles * 3`, the m + 1 given frames first.
    pub positions: Vec<f32>,
    pub frames: usize,
    pub particles: usize,
    /// Wall seconds of each predicted frame: features, graph, network and update.
    pub step_seconds: Vec<f64>,
    /// Set when the rollout stopped early; `frames` counts the good frames before it.
    pub blow_up: Option<BlowUp>,
}

impl Rollout {
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.particles * 3;
        &self.positions[t * n..(t + 1) * n]
    }
}

/// One frame of Algorithm 1, no gradients: predict the accelerations, integrate, with
/// `obstacle_contact = "project"` cut the steps into obstacles (`contact`), and with
/// `walls = "project"` move the escaped particles back onto the domain's box.
pub fn step(model: &LearnedSimulator, statics: &SceneStatics, history: &mut History, ghosts: Option<&GhostSelector>) {
    let a = model.accelerations(statics, history, ghosts);
    history.advance(&a);
    project(model, statics, history);
}

/// The model's contact and wall projections after an update.
pub(crate) fn project(model: &LearnedSimulator, statics: &SceneStatics, history: &mut History) {
    if model.config.obstacle_contact == ObstacleContact::Project {
        let grid = &statics.normal_grid;
        let inside = grid.interior(statics.domain_min, statics.domain_max);
        crate::contact::project_out_of_obstacles(history, grid, &inside);
    }
    if model.config.walls == Walls::Project {
        history.project_into_box(statics.domain_min, statics.domain_max);
    }
}

/// Rolls out to `frames` frames in all, starting from `initial` (m + 1 frames, oldest first).
pub fn rollout(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    initial: &[&[f32]],
    frames: usize,
    limits: BlowUpLimits,
) -> Rollout {
    rollout_with(model, statics, initial, frames, limits, None).0
}

/// `rollout`, with particles at rest put to sleep by `sleep` (`crate::sleep`) where given;
/// also returns the particles awake after each predicted frame (all of them without a rule).
pub fn rollout_with(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    initial: &[&[f32]],
    frames: usize,
    limits: BlowUpLimits,
    sleep: Option<crate::sleep::SleepRule>,
) -> (Rollout, Vec<usize>) {
    let m = model.config.history;
    assert_eq!(initial.len(), m + 1, "a rollout starts from m + 1 frames");
    let particles = initial[0].len() / 3;
    let mut positions: Vec<f32> = initial.iter().flat_map(|f| f.iter().copied()).collect();
    let mut history = History::from_frames(initial);
    let ghosts = model.ghost_selector(statics);
    let extent = (0..3)
        .map(|k| statics.domain_max[k] - statics.domain_min[k])
        .fold(0.0f32, f32::max)
        .max(f32::EPSILON);
    let mut step_seconds = Vec::new();
    let mut blow_up = None;
    let mut good = m + 1;
    let mut sleeping = sleep.map(|rule| crate::sleep::Sleep::new(particles, rule));
    let mut awake = Vec::new();
    for frame in m + 1..frames {
        let start = Instant::now();
        match sleeping.as_mut() {
            Some(s) => crate::sleep::step(model, statics, &mut history, ghosts.as_ref(), s),
            None => step(model, statics, &mut history, ghosts.as_ref()),
        }
        step_seconds.push(start.elapsed().as_secs_f64());
        awake.push(sleeping.as_ref().map_or(particles, |s| s.awake()));
        if let Some(b) = check(&history, statics, frame, extent, limits) {
            blow_up = Some(b);
            break;
        }
        positions.extend(history.positions.iter().flatten());
        good += 1;
    }
    let r = Rollout {
        positions,
        frames: good,
        particles,
        step_seconds,
        blow_up,
    };
    (r, awake)
}

fn check(h: &History, statics: &SceneStatics, frame: usize, extent: f32, limits: BlowUpLimits) -> Option<BlowUp> {
    let first = |bad: &[usize]| bad.iter().take(5).copied().collect::<Vec<_>>();
    let bad: Vec<usize> = (0..h.particles())
        .filter(|&i| h.positions[i].iter().any(|x| !x.is_finite()))
        .collect();
    if !bad.is_empty() {
        return Some(BlowUp::NonFinite {
            frame,
            count: bad.len(),
            first: first(&bad),
        });
    }
    let limit = limits.escape_fraction * extent;
    let outside =
        |p: [f32; 3]| (0..3).any(|k| p[k] < statics.domain_min[k] - limit || p[k] > statics.domain_max[k] + limit);
    let bad: Vec<usize> = (0..h.particles()).filter(|&i| outside(h.positions[i])).collect();
    if !bad.is_empty() {
        return Some(BlowUp::Escaped {
            frame,
            count: bad.len(),
            first: first(&bad),
            limit,
        });
    }
    let limit = limits.speed_fraction * extent;
    let speed = |i: usize| h.velocity(i).iter().map(|v| v * v).sum::<f32>().sqrt();
    let bad: Vec<usize> = (0..h.particles()).filter(|&i| speed(i) > limit).collect();
    if !bad.is_empty() {
        let fastest = bad.iter().map(|&i| speed(i)).fold(0.0, f32::max);
        return Some(BlowUp::TooFast {
            frame,
            count: bad.len(),
            first: first(&bad),
            limit,
            fastest,
        });
    }
    None
}

/// The rollout as a scene file in the dataset's layout, beside the ground truth it started
/// from: the same tools read both.
pub fn rollout_scene(truth: &Scene, rollout: &Rollout, model_name: &str) -> Scene {
    let header = SceneHeader {
        frames: rollout.frames,
        generator_version: format!("hgbench-models {} rollout of {model_name}", env!("CARGO_PKG_VERSION")),
        solver_cpu_seconds_per_frame: None,
        ..truth.header.clone()
    };
    // Field by field: `..truth.clone()` would copy the true trajectory only to drop it.
    Scene {
        header,
        particle_type: truth.particle_type.clone(),
        positions: rollout.positions.clone(),
        substeps: vec![0; rollout.frames],
        materials: truth.materials.clone(),
        obstacles: truth.obstacles.clone(),
        normal_grid: truth.normal_grid.clone(),
        obstacle_surface: truth.obstacle_surface.clone(),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RolloutFileError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{path}: {frames} frames, a rollout starts from {needed}")]
    TooShort {
        path: PathBuf,
        frames: usize,
        needed: usize,
    },
    #[error("a rollout of {frames} frames predicts none: the first {given} are given (m + 1)")]
    NothingToPredict { frames: usize, given: usize },
    #[error("--frames {frames}: {path} has {scene} frames, and a rollout is scored against them; at most {scene}")]
    PastTheScene { path: PathBuf, frames: usize, scene: usize },
    #[error("{0}")]
    Memory(String),
    #[error("--out {path}: {what}")]
    Output { path: PathBuf, what: String },
    #[error("rollout stopped: {reason}; the {frames} good frames before it are in {out}")]
    BlewUp {
        reason: String,
        frames: usize,
        out: PathBuf,
    },
}

/// `out` can be written as a file: not a folder, its folder made and taking a file. Checked
/// before the rollout, which may take hours, not after it.
fn writable_file(out: &Path) -> Result<(), RolloutFileError> {
    let refuse = |what: String| RolloutFileError::Output { path: out.into(), what };
    if out.is_dir() {
        return Err(refuse("is a folder; a rollout is written as one scene file".into()));
    }
    let folder = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    dataset::atomic::check_writable_folder(folder)
        .map_err(|e| refuse(format!("cannot write in {}: {e}", folder.display())))
}

/// `harness rollout`: `model` rolled out from the first m + 1 frames of the scene file `truth`
/// for `frames` frames in all (the scene's by default), written to `out` as a scene file.
/// A blow-up is an error, after the good frames before it are written. Returns the frames
/// written and the mean milliseconds a frame.
pub fn rollout_to_file(
    model: &LearnedSimulator,
    truth: &Path,
    out: &Path,
    frames: Option<usize>,
) -> Result<(usize, f64), RolloutFileError> {
    writable_file(out)?;
    let scene = Scene::read(truth)?;
    let m = model.config.history;
    if scene.header.frames <= m {
        return Err(RolloutFileError::TooShort {
            path: truth.into(),
            frames: scene.header.frames,
            needed: m + 1,
        });
    }
    let statics = SceneStatics::of(&scene);
    let initial: Vec<&[f32]> = (0..=m).map(|t| scene.frame(t)).collect();
    let start = History::from_frames(&initial);
    crate::memory::check_inference(model, &statics, &start, None).map_err(RolloutFileError::Memory)?;
    let frames = frames.unwrap_or(scene.header.frames);
    if frames > scene.header.frames {
        return Err(RolloutFileError::PastTheScene {
            path: truth.into(),
            frames,
            scene: scene.header.frames,
        });
    }
    if frames <= m + 1 {
        return Err(RolloutFileError::NothingToPredict { frames, given: m + 1 });
    }
    let r = rollout(model, &statics, &initial, frames, Default::default());
    rollout_scene(&scene, &r, &model.config.name).write(out)?;
    let ms = 1e3 * r.step_seconds.iter().sum::<f64>() / r.step_seconds.len().max(1) as f64;
    match &r.blow_up {
        None => Ok((r.frames, ms)),
        Some(b) => Err(RolloutFileError::BlewUp {
            reason: b.to_string(),
            frames: r.frames,
            out: out.into(),
        }),
    }
}
