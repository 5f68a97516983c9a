//! Measurements of the learned simulators: timing and memory probes, the machine's matmul
//! ceiling, and the model benchmark built on them.

pub mod accuracy;
pub mod bench_models;
pub mod matmul;
pub mod metrics;
pub mod probe;
pub mod figures;
pub mod study;
pub mod tables;
pub mod stability;
pub mod scaling;
