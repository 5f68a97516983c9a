//! Small synthetic datasets in the real file layout, so the models are tested without the solver.

#![allow(dead_code)]

use models::{Architecture, GnsConfig, GnsObstacles, HgnConfig, ModelConfig, NetworkConfig};

pub use dataset::synthetic::damped_fall_scene;

pub fn damped_fall_dataset(dir: &std::path::Path, train: u32, valid: u32, particles: usize, frames: usize) {
    dataset::synthetic::damped_fall_dataset(dir, train, valid, particles, frames).unwrap();
}

pub fn small_model(architecture: Architecture) -> ModelConfig {
    ModelConfig {
        name: format!("small-{architecture:?}").to_lowercase(),
        network: match architecture {
            Architecture::Hgn => NetworkConfig::Hgn(HgnConfig {
                levels: 3,
                message_passing: 2,
                normals: false,
            }),
            Architecture::Gns => NetworkConfig::Gns(GnsConfig {
                message_passing: 2,
                obstacles: GnsObstacles::None,
            }),
        },
        latent: 32,
        type_embedding: 4,
        history: 3,
        radius: 0.05,
        precision: Default::default(),
        walls: Default::default(),
        wall_clamp_radii: 8.0,
        normal_reach: 0,
        obstacle_contact: Default::default(),
    }
}

/// libtorch's random generator is global and tests run on parallel threads: tests that create
/// models take this lock so their initial weights do not depend on the others' timing.
static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn torch_rng() -> std::sync::MutexGuard<'static, ()> {
    TORCH_RNG.lock().unwrap_or_else(|e| e.into_inner())
}
