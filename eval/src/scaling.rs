//! Scaling: a model's inference time and memory against particle count (the same density in
//! the unit domain), against domain extent at a fixed count (which must stay flat: the cost
//! follows particles and occupied cells, never the box), and against obstacle count. The
//! clouds are synthetic (cubes of particles at the dataset's spacing, falling from rest): time
//! and memory depend on the graph, not on the physics.

use std::collections::HashSet;
use std::time::Instant;

use models::LearnedSimulator;
use models::features::{History, SceneStatics};
use models::memory::{PeakMeter, check_inference};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// The datasets' particle spacing (dx / 2 with dx = 1/64) and group side.
const SPACING: f32 = 1.0 / 128.0;
const GROUP: f32 = 0.08;
/// Groups sit in slots of this side, so none overlap.
const SLOT: f32 = 0.1;
/// Gravity in domain units per frame^2 (9.8 m/s^2 at 60 frames/s).
const GRAVITY: f32 = 9.8 / 3600.0;

/// `particles` particles in cubes of side 0.08 at random slots of the domain [0, extent]^3, in
/// free fall from rest: the statics and the m + 1 first frames.
pub fn cloud(particles: usize, extent: f32, m: usize, seed: u64) -> (SceneStatics, Vec<Vec<f32>>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let per_side = (GROUP / SPACING) as usize;
    let per_group = per_side.pow(3);
    let groups = particles.div_ceil(per_group);
    let slots = ((extent / SLOT).floor() as u64).max(1);
    assert!(
        groups as u64 <= slots.pow(3),
        "{particles} particles do not fit in a domain of side {extent}"
    );
    let mut taken = HashSet::new();
    let mut start: Vec<[f32; 3]> = Vec::with_capacity(particles);
    let mut types = Vec::with_capacity(particles);
    while start.len() < particles {
        let slot = [
            rng.random_range(0..slots),
            rng.random_range(0..slots),
            rng.random_range(0..slots),
        ];
        if !taken.insert(slot) {
            continue;
        }
        let material = rng.random_range(0..3i64);
        let corner = slot.map(|s| s as f32 * SLOT + (SLOT - GROUP) / 2.0);
        for (i, j, k) in
            (0..per_side).flat_map(|i| (0..per_side).flat_map(move |j| (0..per_side).map(move |k| (i, j, k))))
        {
            if start.len() == particles {
                break;
            }
            start.push([
                corner[0] + (i as f32 + 0.5) * SPACING,
                corner[1] + (j as f32 + 0.5) * SPACING,
                corner[2] + (k as f32 + 0.5) * SPACING,
            ]);
            types.push(material);
        }
    }
    let frames = (0..=m)
        .map(|t| {
            let drop = 0.5 * GRAVITY * (t as f32).powi(2);
            start.iter().flat_map(|p| [p[0], p[1] - drop, p[2]]).collect()
        })
        .collect();
    let statics = SceneStatics {
        types,
        domain_min: [0.0; 3],
        domain_max: [extent; 3],
        normal_grid: dataset::NormalGrid::empty(1.0 / 64.0),
        obstacle_surface: Vec::new(),
    };
    (statics, frames)
}

/// What varies along a scaling series.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// The particle count, in a domain that grows with it.
    Particles,
    /// The domain's side, the particles fixed.
    Extent,
    /// Obstacles in the scene.
    Obstacles,
}

impl Axis {
    pub const ALL: [Axis; 3] = [Axis::Particles, Axis::Extent, Axis::Obstacles];

    pub fn name(self) -> &'static str {
        match self {
            Axis::Particles => "particles",
            Axis::Extent => "extent",
            Axis::Obstacles => "obstacles",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Point {
    pub model: String,
    pub axis: Axis,
    pub x: f64,
    pub particles: usize,
    pub nodes: usize,
    pub edges: usize,
    pub ms_per_frame: Option<f64>,
    pub peak_mib: Option<f64>,
    /// Why a point was not timed.
    pub note: Option<String>,
}

/// Times `frames` inference passes (features, graph and network) on one state; `None` time with
/// a note where the memory guard or the time budget refuses it.
pub fn time_point(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    initial: &[Vec<f32>],
    frames: usize,
    (axis, x): (Axis, f64),
    predicted_seconds: Option<f64>,
    max_seconds: f64,
) -> Point {
    let refs: Vec<&[f32]> = initial.iter().map(|f| f.as_slice()).collect();
    let history = History::from_frames(&refs);
    let mut point = Point {
        model: model.config.name.clone(),
        axis,
        x,
        particles: history.particles(),
        nodes: 0,
        edges: 0,
        ms_per_frame: None,
        peak_mib: None,
        note: None,
    };
    // Before building the graph: a skipped size may not even fit in memory.
    if let Some(s) = predicted_seconds.filter(|&s| s > max_seconds) {
        point.note = Some(format!(
            "skipped: the last size predicts {s:.0} s a frame, over the {max_seconds:.0} s budget"
        ));
        return point;
    }
    let ghosts = model.ghost_selector(statics);
    let prepared = model.prepare(statics, &history, [0.0; 3], ghosts.as_ref());
    (point.nodes, point.edges) = (prepared.nodes(), prepared.edges());
    drop(prepared);
    if let Err(e) = check_inference(model, statics, &history, None) {
        point.note = Some(e);
        return point;
    }
    let meter = PeakMeter::start();
    let mut seconds = Vec::with_capacity(frames);
    for _ in 0..frames {
        let t0 = Instant::now();
        let a = model.accelerations(statics, &history, ghosts.as_ref());
        seconds.push(t0.elapsed().as_secs_f64());
        drop(a);
    }
    point.peak_mib = meter.bytes().map(|b| b as f64 / (1 << 20) as f64);
    // The median: the first pass also warms the allocator.
    seconds.sort_by(f64::total_cmp);
    point.ms_per_frame = Some(1e3 * seconds[seconds.len() / 2]);
    point
}

/// Least-squares slope of log y against log x: the exponent of y ~ x^k.
pub fn log_log_slope(points: &[(f64, f64)]) -> Option<f64> {
    let logged: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    dataset::stats::slope(&logged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cloud_has_the_asked_count_inside_its_domain_and_its_grid_ignores_the_extent() {
        let (statics, frames) = cloud(2500, 4.0, 5, 7);
        assert_eq!((frames.len(), frames[0].len(), statics.types.len()), (6, 7500, 2500));
        assert!(frames[0].iter().all(|&v| (0.0..4.0).contains(&v)));
        // Falling: every particle lower in the last frame, by g t^2 / 2.
        let drop = frames[0][1] - frames[5][1];
        assert!((drop - 0.5 * GRAVITY * 25.0).abs() < 1e-6);
        assert_eq!(
            log_log_slope(&[(1.0, 3.0), (10.0, 30.0), (100.0, 300.0)]).map(|s| (s * 1e6).round() / 1e6),
            Some(1.0)
        );
    }
}
