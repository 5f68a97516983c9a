//! Measurements of the learned simulators: timing and memory probes, the machine's matmul
//! ceiling, and the model benchmark built on them.

pub mod accuracy;
pub mod bench_models;
pub mod figures;
pub mod matmul;
pub mod metrics;
pub mod probe;
pub mod scaling;
pub mod stability;
pub mod study;
pub mod tables;

/// The tests' small model: an HGN seconds train on, from a fixed seed.
#[cfg(test)]
pub(crate) mod test_models {
    use models::{Architecture, Device, LearnedSimulator, ModelConfig, Normaliser, ObstacleInput};

    pub fn tiny_hgn(stats: &dataset::NormalisationStats) -> LearnedSimulator {
        let config = ModelConfig {
            name: "tiny".into(),
            architecture: Architecture::Hgn,
            latent: 8,
            levels: 2,
            message_passing: 1,
            obstacles: ObstacleInput::None,
            type_embedding: 2,
            history: 3,
            radius: 0.05,
            wall_clamp_radii: 8.0,
            ghost_range_radii: 10.0,
        };
        tch::manual_seed(0);
        LearnedSimulator::new(config, Normaliser::from_stats(stats), Device::Cpu)
    }
}
