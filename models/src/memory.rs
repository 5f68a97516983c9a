//! Will a training step or an inference fit? Peak memory is measured on random subsets of a
//! real frame, a line is fitted to it in the graph's nodes and edges, and the full frame is
//! predicted from it, so a run that cannot fit is refused before it starts instead of being
//! killed by the kernel. Measured from the process's peak resident size (Linux, CPU).

use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::features::{History, SceneStatics};
use crate::simulator::LearnedSimulator;
use crate::trajectory::EvalScene;

use dataset::resources::default_limit_gib;

/// Refuses an inference on `history`'s frame that would not fit `limit_gib` (default: 70% of
/// the available memory), with the figure; `Ok(None)` where it cannot be measured.
pub fn check_inference(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    history: &History,
    limit_gib: Option<f64>,
) -> Result<Option<MemoryEstimate>, String> {
    if model.device() != tch::Device::Cpu || history.particles() == 0 {
        return Ok(None);
    }
    let limit = limit_gib.unwrap_or_else(default_limit_gib);
    let Some(e) = estimate(model, statics, history, probe_bytes(limit), Pass::Inference) else {
        return Ok(None);
    };
    if e.predicted_gib() > limit {
        return Err(format!(
            "{} would need about {:.1} GiB per frame ({} graph nodes, {} edges; fitted to {} measured smaller sizes), \
             more than the {limit:.1} GiB allowed: not started",
            model.config.name,
            e.predicted_gib(),
            e.nodes,
            e.edges,
            e.measured.len()
        ));
    }
    Ok(Some(e))
}

/// The estimate for the frame with the most graph edges among the first, middle and last
/// frames of `scene` (packed frames at the start have the most neighbours).
pub fn estimate_densest_frame(model: &LearnedSimulator, scene: &EvalScene, pass: Pass) -> Option<MemoryEstimate> {
    let m = model.config.history;
    if scene.particles == 0 || scene.frames < m + 2 {
        return None;
    }
    let densest = [m, (m + scene.frames - 2) / 2, scene.frames - 2]
        .iter()
        .map(|&t| {
            let h = History::from_frames(&scene.window(t, m));
            (model.prepare(&scene.statics, &h, [0.0; 3], None).edges(), h)
        })
        .max_by_key(|(e, _)| *e)
        .map(|(_, h)| h)?;
    estimate(model, &scene.statics, &densest, probe_bytes(default_limit_gib()), pass)
}

/// How large the measured subsets grow: up to 1/16 of the limit (fitted from 256 MiB probes
/// alone, the ghost-particle GNS at 2 obstacles was predicted 18 GiB, while the larger
/// 5-obstacle frame measured 14), between 256 MiB and 4 GiB.
fn probe_bytes(limit_gib: f64) -> f64 {
    (limit_gib * GIB / 16.0).clamp(256.0 * MIB, 4.0 * GIB)
}

const MIB: f64 = (1u64 << 20) as f64;
const GIB: f64 = (1u64 << 30) as f64;

/// Peak resident memory of this process since the last `reset_peak`, bytes (Linux).
pub fn peak_rss() -> Option<u64> {
    status_kib("VmHWM:").map(|k| k * 1024)
}

pub fn current_rss() -> Option<u64> {
    status_kib("VmRSS:").map(|k| k * 1024)
}

/// Resets the peak to the current resident size (Linux's clear_refs 5).
pub fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Hands freed heap back to the kernel, so the next allocations show in the resident size
/// instead of reusing pages it already counts.
pub fn trim_heap() {
    // SAFETY: malloc_trim only releases free memory of glibc's allocator.
    unsafe { libc::malloc_trim(0) };
}

/// Freed heap the allocator keeps for reuse, GiB (glibc's arenas, all of them).
pub fn cached_free_gib() -> f64 {
    // SAFETY: mallinfo2 only reads glibc's allocator statistics.
    unsafe { libc::mallinfo2() }.fordblks as f64 / GIB
}

/// Bounds the freed heap the allocator caches between training steps.
///
/// With `runtime::ALLOCATOR_TUNABLES` glibc keeps every freed block, so a step reuses the last
/// step's pages instead of faulting fresh ones; but frames of other sizes can leave fragments
/// that pile up. Trimming every step kept the heap small at the price of re-faulting it: on
/// HGN, data/quick, 2 threads, 9.5M page faults and 17 of 82 CPU-seconds in the kernel over 120
/// steps, 3.1 steps/s, against 0.27M faults, 0.8 s and 3.9 steps/s without the trim, at the same
/// peak RSS (400 steps: 824 MB). So this trims only once the cache holds twice what the first
/// step left free. Where blocks land does not change the results (they stay 64-byte aligned):
/// without any trim, a run resumed at step 23 of 60 ended with the uninterrupted run's weights
/// bit for bit, as the resumption tests check.
#[derive(Debug, Default)]
pub struct HeapTrimmer {
    limit: Option<usize>,
}

impl HeapTrimmer {
    /// Call between steps; returns whether it trimmed.
    pub fn between_steps(&mut self) -> bool {
        // SAFETY: mallinfo2 only reads glibc's allocator statistics.
        let free = unsafe { libc::mallinfo2() }.fordblks;
        match self.limit {
            None => {
                // At least 128 MiB: a first step that left little free would trim every step.
                self.limit = Some(2 * free.max(64 << 20));
                false
            }
            Some(limit) if free > limit => {
                trim_heap();
                true
            }
            Some(_) => false,
        }
    }
}

fn status_kib(key: &str) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    text.lines()
        .find(|l| l.starts_with(key))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MemoryEstimate {
    /// (graph nodes, graph edges, measured step bytes) at each measured size.
    pub measured: Vec<(usize, usize, f64)>,
    pub nodes: usize,
    pub edges: usize,
    /// Predicted extra bytes of one training step on the full frame.
    pub predicted_bytes: f64,
    /// bytes = fit[0] + fit[1] * nodes + fit[2] * edges.
    pub fit: [f64; 3],
}

impl MemoryEstimate {
    pub fn predicted_gib(&self) -> f64 {
        self.predicted_bytes / GIB
    }

    /// Predicted GiB of a training step on a graph of this size.
    pub fn gib_at(&self, nodes: usize, edges: usize) -> f64 {
        predict(&self.fit, nodes, edges).max(0.0) / GIB
    }
}

/// What is measured: a training step (forward and backward, GNS optionally checkpointed) or
/// an inference (forward only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pass {
    Training { checkpoint: bool },
    Inference,
}

/// Peak resident memory above a baseline, from `start` on (Linux; `None` elsewhere).
pub struct PeakMeter {
    baseline: Option<u64>,
}

impl PeakMeter {
    /// Returns freed heap to the kernel, takes the resident size as the baseline and resets
    /// the peak to it.
    pub fn start() -> PeakMeter {
        trim_heap();
        let baseline = current_rss().filter(|_| reset_peak());
        PeakMeter { baseline }
    }

    pub fn bytes(&self) -> Option<u64> {
        Some(peak_rss()?.saturating_sub(self.baseline?))
    }
}

/// Bytes one pass adds to the process at its peak.
pub fn measure_step(model: &LearnedSimulator, statics: &SceneStatics, history: &History, pass: Pass) -> Option<f64> {
    let prepared = model.prepare(statics, history, [0.0; 3], None);
    let meter = PeakMeter::start();
    match pass {
        Pass::Training { checkpoint } => {
            drop(model.backward(&prepared, checkpoint, &|a| a.square().sum(tch::Kind::Float)))
        }
        Pass::Inference => drop(tch::no_grad(|| model.forward(&prepared))),
    }
    let bytes = meter.bytes()?;
    for v in model.vs.trainable_variables() {
        let mut v = v;
        v.zero_grad();
    }
    Some(bytes as f64)
}

/// The particles `keep`, and the same fraction of the obstacle surface (the ghost-particle
/// graph would otherwise stay near full size around any subset of particles).
fn subset(statics: &SceneStatics, history: &History, keep: &[usize], rng: &mut ChaCha8Rng) -> (SceneStatics, History) {
    let surface = &statics.obstacle_surface;
    let fraction = keep.len() as f64 / history.particles().max(1) as f64;
    let k = (surface.len() as f64 * fraction).round() as usize;
    let mut chosen = sample(rng, surface.len(), k.min(surface.len())).into_vec();
    chosen.sort_unstable();
    let statics = SceneStatics {
        types: keep.iter().map(|&i| statics.types[i]).collect(),
        obstacle_surface: chosen.iter().map(|&i| surface[i]).collect(),
        ..statics.clone()
    };
    (statics, history.subset(keep))
}

/// Measures the memory of a pass on growing random subsets of the frame (until one takes
/// `probe_bytes` or the whole frame is measured) and predicts the full frame's by least squares
/// on bytes = a + b * nodes + c * edges. `None` where the platform gives no peak RSS.
pub fn estimate(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    history: &History,
    probe_bytes: f64,
    pass: Pass,
) -> Option<MemoryEstimate> {
    let full = model.prepare(statics, history, [0.0; 3], None);
    let (nodes, edges) = (full.nodes(), full.edges());
    drop(full);
    let n = history.particles();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut measured = Vec::new();
    let mut fraction = 1.0 / 16.0;
    loop {
        let k = ((n as f64 * fraction).ceil() as usize).clamp(1.min(n), n);
        let mut keep = sample(&mut rng, n, k).into_vec();
        keep.sort_unstable();
        let (s, h) = subset(statics, history, &keep, &mut rng);
        let p = model.prepare(&s, &h, [0.0; 3], None);
        let (pn, pe) = (p.nodes(), p.edges());
        drop(p);
        // Edges grow with the square of the fraction: a subset four times the last can be the
        // one that takes the machine, so one predicted past 4x the probe size is not measured.
        if measured.len() >= 2 && predict(&fit(&measured), pn, pe) > 4.0 * probe_bytes {
            break;
        }
        let bytes = measure_step(model, &s, &h, pass)?;
        tracing::info!(
            ?pass,
            nodes = pn,
            edges = pe,
            gib = dataset::resources::gib(bytes),
            "memory measured on a subset"
        );
        measured.push((pn, pe, bytes));
        if k == n {
            let fit = fit(&measured);
            return Some(MemoryEstimate {
                measured,
                nodes,
                edges,
                predicted_bytes: bytes,
                fit,
            });
        }
        if measured.len() >= 3 && bytes > probe_bytes {
            break;
        }
        fraction *= 2.0;
    }
    let fit = fit(&measured);
    let at_full = predict(&fit, nodes, edges);
    // A fit must not predict less than the largest measurement.
    let predicted_bytes = at_full.max(measured.last().map_or(0.0, |p| p.2));
    tracing::info!(
        ?pass,
        nodes,
        edges,
        gib = dataset::resources::gib(predicted_bytes),
        ?fit,
        "memory predicted"
    );
    Some(MemoryEstimate {
        predicted_bytes,
        measured,
        nodes,
        edges,
        fit,
    })
}

fn predict(fit: &[f64; 3], nodes: usize, edges: usize) -> f64 {
    fit[0] + fit[1] * nodes as f64 + fit[2] * edges as f64
}

/// Least squares of bytes on (1, nodes, edges) with no coefficient negative: a negative one
/// (the ghost-particle GNS's exact fit through three points gave -130 kB a node) predicts next
/// to nothing for a frame of many nodes and few edges. Small enough to try every subset of the
/// terms and keep the best feasible one (non-negative least squares by enumeration); the
/// largest per-edge cost seen where none is feasible.
fn fit(points: &[(usize, usize, f64)]) -> [f64; 3] {
    let x = |p: &(usize, usize, f64)| [1.0, p.0 as f64, p.1 as f64];
    let mut best: Option<(f64, [f64; 3])> = None;
    for mask in 1u8..8 {
        let terms: Vec<usize> = (0..3).filter(|k| mask & (1 << k) != 0).collect();
        if terms.len() > points.len() {
            continue;
        }
        let Some(c) = least_squares(points.iter().map(|p| (x(p), p.2)), &terms) else {
            continue;
        };
        if c.iter().any(|&v| v < 0.0) {
            continue;
        }
        let sse: f64 = points
            .iter()
            .map(|p| (x(p).iter().zip(&c).map(|(a, b)| a * b).sum::<f64>() - p.2).powi(2))
            .sum();
        // Fewer terms win a tie within rounding: the masks run from one term up.
        if best.is_none_or(|(b, _)| sse < b * (1.0 - 1e-9) - 1e-9) {
            best = Some((sse, c));
        }
    }
    best.map_or_else(
        || {
            let per_edge = points.iter().map(|p| p.2 / (p.1.max(1) as f64)).fold(0.0, f64::max);
            [0.0, 0.0, per_edge]
        },
        |(_, c)| c,
    )
}

/// Least squares on the `terms` of x only (the others held at zero), by the normal equations
/// and Gaussian elimination with partial pivoting; `None` where they are singular.
fn least_squares(rows: impl Iterator<Item = ([f64; 3], f64)>, terms: &[usize]) -> Option<[f64; 3]> {
    let k = terms.len();
    let mut a = vec![vec![0.0f64; k + 1]; k];
    for (x, y) in rows {
        for i in 0..k {
            for j in 0..k {
                a[i][j] += x[terms[i]] * x[terms[j]];
            }
            a[i][k] += x[terms[i]] * y;
        }
    }
    for col in 0..k {
        let pivot = (col..k).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        a.swap(col, pivot);
        let scale = (0..k).map(|i| a[i][col].abs()).fold(0.0, f64::max);
        if a[col][col].abs() <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
            return None;
        }
        for row in 0..k {
            if row != col {
                let f = a[row][col] / a[col][col];
                for c in col..=k {
                    a[row][c] -= f * a[col][c];
                }
            }
        }
    }
    let mut out = [0.0; 3];
    for (i, &t) in terms.iter().enumerate() {
        out[t] = a[i][k] / a[i][i];
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_a_linear_cost() {
        let cost = |n: usize, e: usize| 1e6 + 300.0 * n as f64 + 2000.0 * e as f64;
        let pts: Vec<_> = [(100, 3000), (200, 11000), (400, 45000)]
            .iter()
            .map(|&(n, e)| (n, e, cost(n, e)))
            .collect();
        let f = fit(&pts);
        let p = f[0] + f[1] * 3200.0 + f[2] * 2_900_000.0;
        assert!((p / cost(3200, 2_900_000) - 1.0).abs() < 1e-6, "{p}");
    }

    #[test]
    fn no_fitted_cost_is_negative_and_the_fit_bounds_what_it_saw() {
        // The ghost-particle GNS's three measurements (nodes, edges, bytes), whose exact fit
        // had a negative cost a node: a frame of many nodes and few edges came out near zero.
        let pts = [
            (1435, 13624, 0.0703 * GIB),
            (3038, 59160, 0.1867 * GIB),
            (6209, 243_984, 1.0711 * GIB),
        ];
        let f = fit(&pts);
        assert!(f.iter().all(|&c| c >= 0.0), "{f:?}");
        let at = |n: f64, e: f64| f[0] + f[1] * n + f[2] * e;
        // Never below the measurement at a frame at least as large in both.
        assert!(at(40_000.0, 244_000.0) >= 0.9 * 1.0711 * GIB, "{f:?}");
    }
}
