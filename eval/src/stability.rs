//! Stability at the extremes: a trained model rolled out on scenes it never saw the like of
//! (10x its horizon, 10x its particles, packed against walls and obstacles, fast, a single
//! particle, none at all, far from the origin). Each case ends as survived or diverged at frame
//! N, with the drift of kinetic energy and of the cloud's extent; none may crash the harness.

use std::panic::{AssertUnwindSafe, catch_unwind};

use dataset::triples;
use models::LearnedSimulator;
use models::features::SceneStatics;
use models::rollout::rollout;
use models::trajectory::{BlowUpLimits, EvalScene};
use serde::{Deserialize, Serialize};

use models::metrics::specific_kinetic_energy;

/// A start state: the scene's statics and its m + 1 first frames, frame-major.
pub struct Case {
    pub name: String,
    pub statics: SceneStatics,
    pub initial: Vec<Vec<f32>>,
    pub frames: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Outcome {
    pub case: String,
    pub model: String,
    pub particles: usize,
    pub frames: usize,
    pub frames_reached: usize,
    /// None: survived every frame.
    pub diverged_at: Option<usize>,
    pub reason: Option<String>,
    /// (last - first) / first kinetic energy per particle over the predicted frames.
    pub kinetic_energy_drift: Option<f64>,
    /// Last / first diagonal of the cloud's bounding box, minus 1.
    pub extent_drift: Option<f64>,
    pub ms_per_frame: f64,
}

impl Outcome {
    pub fn verdict(&self) -> String {
        match (self.diverged_at, &self.reason) {
            (None, None) => "survived".into(),
            (Some(f), _) => format!("diverged at frame {f}"),
            (None, Some(r)) => format!("failed: {r}"),
        }
    }
}

fn diagonal(frame: &[f32]) -> Option<f64> {
    let p = triples(frame);
    if p.is_empty() {
        return None;
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for q in &p {
        for k in 0..3 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    Some((0..3).map(|k| ((hi[k] - lo[k]) as f64).powi(2)).sum::<f64>().sqrt())
}

fn relative(last: Option<f64>, first: Option<f64>) -> Option<f64> {
    let (a, b) = (last?, first?);
    (b > 1e-12).then(|| a / b - 1.0)
}

/// Rolls `model` out on `case`. A panic inside (a bug, not physics) is reported as the case's
/// failure instead of taking the harness down.
pub fn run_case(model: &LearnedSimulator, case: &Case) -> Outcome {
    let particles = case.initial.first().map_or(0, |f| f.len() / 3);
    let base = Outcome {
        case: case.name.clone(),
        model: model.config.name.clone(),
        particles,
        frames: case.frames,
        frames_reached: 0,
        diverged_at: None,
        reason: None,
        kinetic_energy_drift: None,
        extent_drift: None,
        ms_per_frame: 0.0,
    };
    let initial: Vec<&[f32]> = case.initial.iter().map(|f| f.as_slice()).collect();
    let r = match catch_unwind(AssertUnwindSafe(|| {
        rollout(model, &case.statics, &initial, case.frames, BlowUpLimits::default())
    })) {
        Ok(r) => r,
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()));
            return Outcome {
                reason: Some(format!("panicked: {}", message.unwrap_or_default())),
                ..base
            };
        }
    };
    let given = initial.len();
    let (first, last) = (given.min(r.frames - 1), r.frames - 1);
    let ke = |t: usize| (particles > 0 && t >= 1).then(|| specific_kinetic_energy(r.frame(t), r.frame(t - 1)));
    // No drift without a predicted frame after the first one (a blow-up at once).
    let (kinetic_energy_drift, extent_drift) = if last > first {
        (
            relative(ke(last), ke(first)),
            relative(diagonal(r.frame(last)), diagonal(r.frame(first))),
        )
    } else {
        (None, None)
    };
    Outcome {
        frames_reached: r.frames,
        diverged_at: r.blow_up.as_ref().map(|b| b.frame()),
        reason: r.blow_up.as_ref().map(|b| b.to_string()),
        kinetic_energy_drift,
        extent_drift,
        ms_per_frame: 1e3 * r.step_seconds.iter().sum::<f64>() / r.step_seconds.len().max(1) as f64,
        ..base
    }
}

fn window(scene: &EvalScene, m: usize) -> Vec<Vec<f32>> {
    (0..=m).map(|t| scene.frame(t).to_vec()).collect()
}

fn map_points(frames: &mut [Vec<f32>], f: impl Fn(usize, usize, &mut [f32])) {
    for (t, frame) in frames.iter_mut().enumerate() {
        for (i, p) in frame.chunks_exact_mut(3).enumerate() {
            f(t, i, p);
        }
    }
}

fn bounds(frame: &[f32]) -> ([f32; 3], [f32; 3]) {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in frame.chunks_exact(3) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// The suite's cases built from one validation scene (and optionally a 10x-particle one):
/// `frames` frames each, the long rollout `long_frames`.
pub fn cases(scene: &EvalScene, large: Option<&EvalScene>, m: usize, frames: usize, long_frames: usize) -> Vec<Case> {
    let start = window(scene, m);
    let case = |name: String, statics: SceneStatics, initial: Vec<Vec<f32>>| Case {
        name,
        statics,
        initial,
        frames,
    };
    let mut out = vec![Case {
        name: format!("long rollout ({long_frames} frames)"),
        statics: scene.statics.clone(),
        initial: start.clone(),
        frames: long_frames,
    }];
    if let Some(large) = large {
        out.push(case(
            format!("10x particles ({})", large.particles),
            large.statics.clone(),
            window(large, m),
        ));
    }
    out.push(case(
        "packed against walls".into(),
        scene.statics.clone(),
        against_walls(scene, &start, m),
    ));
    if let Some(on) = on_an_obstacle(scene, &start, m) {
        out.push(case("packed on an obstacle".into(), scene.statics.clone(), on));
    }
    out.push(case(
        "high initial speed".into(),
        scene.statics.clone(),
        fast(&start, m),
    ));
    let mut single_statics = scene.statics.clone();
    single_statics.types.truncate(1);
    out.push(case(
        "single particle".into(),
        single_statics,
        start.iter().map(|f| f[..3].to_vec()).collect(),
    ));
    let mut empty_statics = scene.statics.clone();
    empty_statics.types.clear();
    out.push(case("empty scene".into(), empty_statics, vec![Vec::new(); m + 1]));
    let (shift, far_statics, far) = far_from_the_origin(scene, &start);
    out.push(case(format!("far from the origin (+{shift:?})"), far_statics, far));
    out
}

/// How close a moved cloud comes to the wall or obstacle it is set against.
const TOUCH: f32 = 1e-4;

/// The cloud moved to touch the floor and the x = min wall.
fn against_walls(scene: &EvalScene, start: &[Vec<f32>], m: usize) -> Vec<Vec<f32>> {
    let (lo, _) = bounds(&start[m]);
    let dmin = scene.statics.domain_min;
    let mut walls = start.to_vec();
    map_points(&mut walls, |_, _, p| {
        p[0] += dmin[0] + TOUCH - lo[0];
        p[1] += dmin[1] + TOUCH - lo[1];
    });
    walls
}

/// The cloud's lowest point set on the highest upward-facing obstacle cell; `None` without one.
fn on_an_obstacle(scene: &EvalScene, start: &[Vec<f32>], m: usize) -> Option<Vec<Vec<f32>>> {
    let grid = &scene.statics.normal_grid;
    let top = grid
        .cells
        .iter()
        .zip(&grid.normals)
        .filter(|(_, n)| n[1] > 0.7)
        .max_by_key(|(c, _)| c[1])
        .map(|(c, _)| c.map(|v| (v as f32 + 0.5) * grid.cell_size))?;
    let (lo, hi) = bounds(&start[m]);
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[2] + hi[2]) / 2.0];
    let mut on = start.to_vec();
    map_points(&mut on, |_, _, p| {
        p[0] += top[0] - centre[0];
        p[1] += top[1] + TOUCH - lo[1];
        p[2] += top[2] - centre[1];
    });
    Some(on)
}

/// 0.03 of the domain per frame sideways (~1.8 m/s) on top of the motion, 5x the quick set's
/// typical speed.
fn fast(start: &[Vec<f32>], m: usize) -> Vec<Vec<f32>> {
    let mut fast = start.to_vec();
    map_points(&mut fast, |t, _, p| {
        let dt = t as f32 - m as f32;
        p[0] += 0.03 * dt;
        p[2] -= 0.02 * dt;
    });
    fast
}

/// Everything moved by a whole number of MPM cells (the normal grid's too): the shift, the
/// moved statics and the moved history.
fn far_from_the_origin(scene: &EvalScene, start: &[Vec<f32>]) -> ([f32; 3], SceneStatics, Vec<Vec<f32>>) {
    let shift_cells = [6400i32, -3200, 12800];
    let grid = &scene.statics.normal_grid;
    let shift = shift_cells.map(|c| c as f32 * grid.cell_size);
    let moved = |p: &[f32; 3]| -> [f32; 3] { std::array::from_fn(|k| p[k] + shift[k]) };
    let mut far_statics = scene.statics.clone();
    far_statics.domain_min = moved(&far_statics.domain_min);
    far_statics.domain_max = moved(&far_statics.domain_max);
    far_statics.normal_grid = dataset::NormalGrid::from_cells(
        grid.cell_size,
        grid.cells
            .iter()
            .map(|c| std::array::from_fn(|k| c[k] + shift_cells[k]))
            .collect(),
        grid.normals.clone(),
    );
    far_statics.obstacle_surface = scene.statics.obstacle_surface.iter().map(moved).collect();
    let mut far = start.to_vec();
    map_points(&mut far, |_, _, p| (0..3).for_each(|k| p[k] += shift[k]));
    (shift, far_statics, far)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_extreme_case_ends_with_a_verdict_and_none_crashes() {
        let tmp = tempfile::tempdir().unwrap();
        let manifest = dataset::synthetic::damped_fall_dataset(tmp.path(), 1, 1, 300, 12).unwrap();
        let scene = dataset::Scene::read(&tmp.path().join(&manifest.valid[0])).unwrap();
        let model = crate::fixtures::tiny_hgn(&manifest.stats);
        let s = EvalScene::of(scene);
        let cases = cases(&s, None, 3, 8, 20);
        let names: Vec<&str> = cases.iter().map(|c| c.name.as_str()).collect();
        assert!(
            names.contains(&"empty scene") && names.contains(&"single particle"),
            "{names:?}"
        );
        for c in &cases {
            let o = run_case(&model, c);
            assert!(
                o.reason.is_none() || o.diverged_at.is_some(),
                "{}: {}",
                c.name,
                o.verdict()
            );
            assert!(o.frames_reached >= 4, "{}: the given frames are kept", c.name);
            if c.name == "empty scene" {
                assert_eq!((o.particles, o.verdict().as_str()), (0, "survived"));
            }
        }
    }
}
