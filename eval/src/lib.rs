//! Measurements of the learned simulators: timing and memory probes, the machine's matmul
//! ceiling, and the model benchmark built on them.

pub mod bench_models;
pub mod matmul;
pub mod probe;
