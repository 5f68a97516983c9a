//! The models' test fixtures (small models, synthetic datasets, the torch RNG lock) and a small
//! training budget.

#![allow(dead_code)]

#[path = "../../../models/tests/common/mod.rs"]
mod models_common;

pub use models_common::*;
use train::TrainConfig;

pub fn budget(steps: u64) -> TrainConfig {
    TrainConfig {
        steps,
        learning_rate: [1e-3, 1e-4],
        decay_steps: None,
        noise_std: 0.0,
        eval_every: steps,
        eval_scenes: 1,
        eval_rollout_frames: 0,
        eval_frame_stride: 1,
        checkpoint_activations: false,
        checkpoint_every: 10,
        seed: 3,
        memory_limit_gib: 0.0,
        frames_per_step: 1,
        clip_grad_norm: 0.0,
        warmup_steps: 0,
        sampling: Default::default(),
        snapshot_every: 0,
        snapshot_at: Vec::new(),
        average_weights_from: None,
        pushforward_steps: 0,
        loss: Default::default(),
        huber_delta: None,
    }
}
