//! Measurements of the learned simulators: accuracy against baselines (its error measures are
//! `models::metrics`), timing and memory probes, scaling, stability, the machine's matmul
//! ceiling and the model benchmark built on them. The study that runs them lives in `study`.

pub mod accuracy;
pub mod bench_models;
pub mod host;
pub mod loss_gap;
pub mod matmul;
pub mod paired;
pub mod predictability;
pub mod probe;
pub mod rollout_file;
pub mod scaling;
pub mod stability;

/// Small fixtures for tests, here and in the crates above (feature `fixtures`).
#[cfg(any(test, feature = "fixtures"))]
pub mod fixtures {
    pub use crate::bench_models::fixtures::{bench_of, result};
    use models::{Device, HgnConfig, LearnedSimulator, ModelConfig, NetworkConfig, Normaliser};

    /// The tests' small model: an HGN seconds train on, from a fixed seed.
    pub fn tiny_hgn(stats: &dataset::NormalisationStats) -> LearnedSimulator {
        let config = ModelConfig {
            name: "tiny".into(),
            network: NetworkConfig::Hgn(HgnConfig {
                levels: 2,
                message_passing: 1,
                normals: false,
            }),
            latent: 8,
            type_embedding: 2,
            history: 3,
            radius: 0.05,
            wall_clamp_radii: 8.0,
            precision: Default::default(),
            walls: Default::default(),
            normal_reach: 0,
            obstacle_contact: Default::default(),
        };
        tch::manual_seed(0);
        LearnedSimulator::new(config, Normaliser::from_stats(stats), Device::Cpu)
    }
}
