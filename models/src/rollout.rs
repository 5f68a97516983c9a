//! Rollout (paper Algorithm 1): from the first m + 1 true frames, predict accelerations and
//! integrate v[n+1] = v[n] + a, x[n+1] = x[n] + v[n+1], rebuilding the graph each frame; with
//! `walls = "project"` (the default) a position outside the domain's box is then moved onto
//! it (`History::project_into_box`), and with `obstacle_contact = "project"` a step into an
//! obstacle is cut at its surface (`contact`). A NaN,
//! particles far outside the domain or speeds beyond a bound stop the rollout with a report;
//! the frames before the failure are kept.

use std::time::Instant;

use dataset::{Scene, SceneHeader};

use crate::features::{History, SceneStatics};
use crate::ghost::GhostSelector;
use crate::simulator::LearnedSimulator;
use crate::trajectory::{BlowUp, BlowUpLimits, Rollout};

/// One frame of Algorithm 1, no gradients: predict the accelerations, integrate, with
/// `obstacle_contact = "project"` cut the steps into obstacles (`contact`), and with
/// `walls = "project"` move the escaped particles back onto the domain's box.
pub fn step(model: &LearnedSimulator, statics: &SceneStatics, history: &mut History, ghosts: Option<&GhostSelector>) {
    let a = model.accelerations(statics, history, ghosts);
    history.advance(&a);
    model.project(statics, history);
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
