//! Will a training step fit? Peak memory is measured on random subsets of a real frame, a line
//! is fitted to it in the graph's nodes and edges, and the full frame is predicted from it, so a
//! run that cannot fit is refused before it starts instead of being killed by the kernel.

use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::features::{History, SceneStatics};
use crate::simulator::LearnedSimulator;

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

/// MemAvailable of the machine, bytes.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    text.lines().find(|l| l.starts_with("MemAvailable:"))?.split_whitespace().nth(1)?.parse::<u64>().ok().map(|k| k * 1024)
}

fn status_kib(key: &str) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    text.lines().find(|l| l.starts_with(key))?.split_whitespace().nth(1)?.parse().ok()
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MemoryEstimate {
    /// (graph nodes, graph edges, measured step bytes) at each measured size.
    pub measured: Vec<(usize, usize, f64)>,
    pub nodes: usize,
    pub edges: usize,
    /// Predicted extra bytes of one training step on the full frame.
    pub predicted_bytes: f64,
}

impl MemoryEstimate {
    pub fn predicted_gib(&self) -> f64 {
        self.predicted_bytes / (1u64 << 30) as f64
    }
}

/// Bytes one forward + backward pass adds to the process at its peak.
pub fn measure_step(model: &LearnedSimulator, statics: &SceneStatics, history: &History) -> Option<f64> {
    let prepared = model.prepare(statics, history, [0.0; 3], None);
    // Hand freed heap back to the kernel first, or the step reuses it and the RSS hides it.
    // SAFETY: malloc_trim only releases free memory of glibc's allocator.
    unsafe { libc::malloc_trim(0) };
    let before = current_rss()?;
    if !reset_peak() {
        return None;
    }
    let out = model.forward(&prepared);
    out.square().sum(tch::Kind::Float).backward();
    let peak = peak_rss()?;
    for v in model.vs.trainable_variables() {
        let mut v = v;
        v.zero_grad();
    }
    Some(peak.saturating_sub(before) as f64)
}

fn subset(statics: &SceneStatics, history: &History, keep: &[usize]) -> (SceneStatics, History) {
    let m = history.steps;
    let statics = SceneStatics { types: keep.iter().map(|&i| statics.types[i]).collect(), ..statics.clone() };
    let history = History {
        positions: keep.iter().map(|&i| history.positions[i]).collect(),
        velocities: keep.iter().flat_map(|&i| history.velocities[i * m..(i + 1) * m].iter().copied()).collect(),
        steps: m,
    };
    (statics, history)
}

/// Measures training-step memory on growing random subsets of the frame (until one takes
/// `probe_bytes` or the whole frame is measured) and predicts the full frame's by least squares
/// on bytes = a + b * nodes + c * edges. `None` where the platform gives no peak RSS.
pub fn estimate(model: &LearnedSimulator, statics: &SceneStatics, history: &History, probe_bytes: f64) -> Option<MemoryEstimate> {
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
        let (s, h) = subset(statics, history, &keep);
        let p = model.prepare(&s, &h, [0.0; 3], None);
        let (pn, pe) = (p.nodes(), p.edges());
        drop(p);
        let bytes = measure_step(model, &s, &h)?;
        measured.push((pn, pe, bytes));
        if k == n {
            return Some(MemoryEstimate { measured, nodes, edges, predicted_bytes: bytes });
        }
        if measured.len() >= 3 && bytes > probe_bytes {
            break;
        }
        fraction *= 2.0;
    }
    Some(MemoryEstimate { predicted_bytes: fit_and_predict(&measured, nodes, edges), measured, nodes, edges })
}

/// Least squares of bytes on (1, nodes, edges), evaluated at the full size; falls back to a
/// line through the origin in edges when the system is degenerate.
fn fit_and_predict(points: &[(usize, usize, f64)], nodes: usize, edges: usize) -> f64 {
    // Normal equations, 3x3, solved by Cramer's rule.
    let mut a = [[0.0f64; 3]; 3];
    let mut b = [0.0f64; 3];
    for &(n, e, y) in points {
        let x = [1.0, n as f64, e as f64];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += x[i] * x[j];
            }
            b[i] += x[i] * y;
        }
    }
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    let largest = points.iter().map(|p| p.2 / (p.1.max(1) as f64)).fold(0.0, f64::max);
    if d.abs() < 1e-9 * a[1][1].max(1.0) * a[2][2].max(1.0) {
        return largest * edges as f64;
    }
    let coef: Vec<f64> = (0..3)
        .map(|k| {
            let mut m = a;
            for i in 0..3 {
                m[i][k] = b[i];
            }
            det(m) / d
        })
        .collect();
    let predicted = coef[0] + coef[1] * nodes as f64 + coef[2] * edges as f64;
    // A fit must not predict less than the per-edge cost of the largest measurement says.
    predicted.max(points.last().map_or(0.0, |p| p.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_a_linear_cost() {
        let cost = |n: usize, e: usize| 1e6 + 300.0 * n as f64 + 2000.0 * e as f64;
        let pts: Vec<_> = [(100, 3000), (200, 11000), (400, 45000)].iter().map(|&(n, e)| (n, e, cost(n, e))).collect();
        let p = fit_and_predict(&pts, 3200, 2_900_000);
        assert!((p / cost(3200, 2_900_000) - 1.0).abs() < 1e-6, "{p}");
    }
}
