//! Export to LagrangeBench's layout, so other tools can train on our data:
//! `{train,valid,test}.h5` with one group per trajectory (`00000`, ...) holding `position`
//! `[frames, particles, 3]` and `particle_type` `[particles]`, plus `metadata.json`.

use std::path::Path;

use serde_json::json;

use crate::error::{Hdf5Context, Result, io_at};
use crate::scene::write_trajectory;
use crate::{Manifest, Scene, Split};

pub fn export_lagrangebench(dataset_dir: &Path, out_dir: &Path) -> Result<()> {
    let manifest = Manifest::read(dataset_dir)?;
    std::fs::create_dir_all(out_dir).map_err(io_at(out_dir))?;
    let mut max_particles = 0usize;
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for split in Split::ALL {
        let path = out_dir.join(format!("{}.h5", split.name()));
        let write = |tmp: &Path| -> Result<()> {
            let file = hdf5::File::create(tmp).at(tmp, "create")?;
            for (i, rel) in manifest.split(split).iter().enumerate() {
                let scene = Scene::read(&dataset_dir.join(rel))?;
                let h = &scene.header;
                max_particles = max_particles.max(h.particles);
                for k in 0..3 {
                    lo[k] = lo[k].min(h.domain_min[k]);
                    hi[k] = hi[k].max(h.domain_max[k]);
                }
                let g = file
                    .create_group(&format!("{i:05}"))
                    .at(tmp, "create trajectory group")?;
                write_trajectory(&g, tmp, "position", &scene.positions, h.frames, h.particles)?;
                let types: Vec<i32> = scene.particle_type.iter().map(|m| m.code() as i32).collect();
                g.new_dataset::<i32>()
                    .shape([h.particles])
                    .create("particle_type")
                    .and_then(|d| d.write_raw(&types))
                    .at(tmp, "write particle_type")?;
            }
            file.close().at(tmp, "close")
        };
        crate::atomic::replace_with(&path, write, |p, e| io_at(p)(e))?;
    }
    let s = &manifest.stats;
    let metadata = json!({
        "case": "MPM",
        "solver": "hgbench MLS-MPM (Taichi)",
        "dim": 3,
        "dx": manifest.dx,
        "dt": manifest.frame_dt,
        "t_end": manifest.frame_dt as f64 * manifest.frames.saturating_sub(1) as f64,
        "write_every": 1,
        "bounds": (0..3).map(|k| [lo[k], hi[k]]).collect::<Vec<_>>(),
        "periodic_boundary_conditions": [false, false, false],
        "default_connectivity_radius": 0.035,
        "num_particles_max": max_particles,
        "sequence_length_train": manifest.frames,
        "num_trajs_train": manifest.train.len(),
        "sequence_length_test": manifest.frames,
        "num_trajs_test": manifest.test.len(),
        "vel_mean": s.velocity.mean,
        "vel_std": s.velocity.std,
        "acc_mean": s.acceleration.mean,
        "acc_std": s.acceleration.std,
        "particle_types": {"water": 0, "sand": 1, "snow": 2},
    });
    crate::atomic::write(
        &out_dir.join("metadata.json"),
        serde_json::to_string_pretty(&metadata).expect("json"),
    )
}
