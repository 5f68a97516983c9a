//! Small synthetic datasets in the real file layout, so the models are tested without the solver.

#![allow(dead_code)]

use std::path::Path;

use dataset::manifest::compute_stats;
use dataset::{Manifest, Material, MaterialParams, NormalGrid, Scene, SceneHeader, SCHEMA_VERSION};
use models::{Architecture, ModelConfig, ObstacleInput, TrainConfig};

/// Particles in a damped fall: a[t] = g - 0.05 v[t] per frame (frame units), from a jittered
/// block with random initial velocities. Learnable from the velocity features alone.
pub fn damped_fall_scene(index: u32, particles: usize, frames: usize, split: &str) -> Scene {
    let mut s = 0x9E37_79B9_7F4A_7C15u64 ^ (index as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03);
    let mut uniform = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f32 / (1u64 << 53) as f32
    };
    let g = [0.0, -2.0e-4, 0.0];
    let mut x: Vec<[f32; 3]> = (0..particles).map(|_| [0.3 + 0.4 * uniform(), 0.5 + 0.3 * uniform(), 0.3 + 0.4 * uniform()]).collect();
    let mut v: Vec<[f32; 3]> = (0..particles).map(|_| [4e-3 * (uniform() - 0.5), 4e-3 * (uniform() - 0.5), 4e-3 * (uniform() - 0.5)]).collect();
    let mut positions = Vec::with_capacity(frames * particles * 3);
    for _ in 0..frames {
        positions.extend(x.iter().flatten());
        for i in 0..particles {
            for k in 0..3 {
                v[i][k] += g[k] - 0.05 * v[i][k];
                x[i][k] += v[i][k];
            }
        }
    }
    Scene {
        header: SceneHeader {
            split: split.into(),
            index,
            seed: 7,
            dx: 1.0 / 64.0,
            frame_dt: 1.0 / 60.0,
            gravity: 9.8,
            frames,
            particles,
            domain_min: [0.0; 3],
            domain_max: [1.0; 3],
            generator_version: "synthetic".into(),
            config: String::new(),
        },
        particle_type: (0..particles).map(|i| Material::ALL[i % 3]).collect(),
        positions,
        substeps: vec![0; frames],
        materials: vec![(Material::Water, MaterialParams::default())],
        obstacles: vec![],
        normal_grid: NormalGrid::empty(1.0 / 64.0),
        obstacle_surface: vec![],
    }
}

/// A dataset folder with `train` + `valid` damped-fall scenes and its manifest.
pub fn damped_fall_dataset(dir: &Path, train: u32, valid: u32, particles: usize, frames: usize) {
    let mut paths = (Vec::new(), Vec::new());
    for (split, count, list) in [("train", train, &mut paths.0), ("valid", valid, &mut paths.1)] {
        for i in 0..count {
            let rel = std::path::PathBuf::from(split).join(format!("{i:05}.h5"));
            damped_fall_scene(i + if split == "valid" { 100 } else { 0 }, particles, frames, split).write(&dir.join(&rel)).unwrap();
            list.push(rel);
        }
    }
    let stats = compute_stats(dir, &paths.0).unwrap();
    Manifest {
        schema_version: SCHEMA_VERSION,
        name: "damped-fall".into(),
        with_obstacles: false,
        dx: 1.0 / 64.0,
        frame_dt: 1.0 / 60.0,
        frames,
        train: paths.0,
        valid: paths.1,
        test: vec![],
        stats,
        config: String::new(),
    }
    .write(dir)
    .unwrap();
}

pub fn small_model(architecture: Architecture) -> ModelConfig {
    ModelConfig {
        name: format!("small-{architecture:?}").to_lowercase(),
        architecture,
        latent: 32,
        levels: 3,
        message_passing: 2,
        obstacles: ObstacleInput::None,
        type_embedding: 4,
        history: 3,
        radius: 0.05,
        wall_clamp_radii: 8.0,
        ghost_range_radii: 10.0,
    }
}

pub fn budget(steps: u64) -> TrainConfig {
    TrainConfig {
        steps,
        learning_rate: [1e-3, 1e-4],
        noise_std: 0.0,
        eval_every: steps,
        eval_scenes: 1,
        eval_rollout_frames: 0,
        checkpoint_every: 10,
        seed: 3,
        memory_limit_gib: 0.0,
    }
}
