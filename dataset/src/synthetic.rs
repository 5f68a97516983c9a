//! Small analytic datasets in the real file layout: tests and smoke runs of the learned
//! simulators without the solver. Particles in a damped fall, a[t] = g - 0.05 v[t] per frame
//! (frame units), from a jittered block with random initial velocities: learnable from the
//! velocity features alone.

use std::path::{Path, PathBuf};

use crate::manifest::compute_stats;
use crate::{Manifest, Material, MaterialParams, NormalGrid, Result, SCHEMA_VERSION, Scene, SceneHeader};

/// Frame-unit gravity of the damped fall.
pub const GRAVITY: [f32; 3] = [0.0, -2.0e-4, 0.0];
pub const DAMPING: f32 = 0.05;

pub fn damped_fall_scene(index: u32, particles: usize, frames: usize, split: &str) -> Scene {
    // xorshift: deterministic per scene, no dependency.
    let mut s = 0x9E37_79B9_7F4A_7C15u64 ^ (index as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03);
    let mut uniform = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f32 / (1u64 << 53) as f32
    };
    let mut x: Vec<[f32; 3]> = (0..particles)
        .map(|_| [0.3 + 0.4 * uniform(), 0.5 + 0.3 * uniform(), 0.3 + 0.4 * uniform()])
        .collect();
    let mut v: Vec<[f32; 3]> = (0..particles)
        .map(|_| {
            [
                4e-3 * (uniform() - 0.5),
                4e-3 * (uniform() - 0.5),
                4e-3 * (uniform() - 0.5),
            ]
        })
        .collect();
    let mut positions = Vec::with_capacity(frames * particles * 3);
    for _ in 0..frames {
        positions.extend(x.iter().flatten());
        for i in 0..particles {
            for k in 0..3 {
                v[i][k] += GRAVITY[k] - DAMPING * v[i][k];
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
            generator_version: "synthetic damped fall".into(),
            config: String::new(),
            solver_cpu_seconds_per_frame: None,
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

/// A dataset folder of `train` + `valid` damped-fall scenes with its manifest.
pub fn damped_fall_dataset(dir: &Path, train: u32, valid: u32, particles: usize, frames: usize) -> Result<Manifest> {
    let mut splits: [Vec<PathBuf>; 2] = [Vec::new(), Vec::new()];
    for (k, (split, count)) in [("train", train), ("valid", valid)].into_iter().enumerate() {
        for i in 0..count {
            let rel = PathBuf::from(split).join(format!("{i:05}.h5"));
            // Validation scenes draw other streams than training ones.
            damped_fall_scene(i + 1000 * k as u32, particles, frames, split).write(&dir.join(&rel))?;
            splits[k].push(rel);
        }
    }
    let [train, valid] = splits;
    let manifest = Manifest {
        schema_version: SCHEMA_VERSION,
        name: "damped-fall".into(),
        with_obstacles: false,
        dx: 1.0 / 64.0,
        frame_dt: 1.0 / 60.0,
        frames,
        frame_stride: 1,
        stats: compute_stats(dir, &train)?,
        train,
        valid,
        test: vec![],
        config: String::new(),
    };
    manifest.write(dir)?;
    Ok(manifest)
}
