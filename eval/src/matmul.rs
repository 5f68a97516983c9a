//! The machine's dense ceiling: GFLOP/s of a plain square f32 matrix multiply, the yardstick
//! for how well the scatter-heavy networks use the hardware.

use std::time::Instant;

use models::Device;
use tch::{Kind, Tensor};

/// Best of `reps` timed `n x n` multiplies, after one warm-up.
pub fn matmul_gflops(n: i64, reps: usize, device: Device) -> f64 {
    let a = Tensor::randn([n, n], (Kind::Float, device));
    let b = Tensor::randn([n, n], (Kind::Float, device));
    let _ = a.matmul(&b);
    sync(device);
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let c = a.matmul(&b);
        sync(device);
        best = best.min(t.elapsed().as_secs_f64());
        drop(c);
    }
    2.0 * (n as f64).powi(3) / best / 1e9
}

pub use models::runtime::sync;
