//! `harness export --format gns`: the layout geoelements/gns trains on. One `{train,valid,test}.npz`
//! per split whose entries are trajectories, each an object array (positions `[frames,
//! particles, 3]`, particle_type `[particles]`), beside a `metadata.json` with its keys (bounds,
//! sequence_length, default_connectivity_radius, dim, dt, vel/acc mean and std). Object arrays
//! are pickles, so the embedded NumPy writes them (`python/hgbench_export.py`).
//!
//! Codes, from its train.py (NUM_PARTICLE_TYPES 9, KINEMATIC_PARTICLE_ID 3): the obstacles'
//! surface is exported as kinematic particles of type 3, the same in every frame; water, sand and
//! snow take DeepMind's water, sand and goop codes 5, 6 and 7. GNS takes a particle count per
//! trajectory, so scenes of different counts are fine here.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset::export::{obstacle_particles, particle_spacing};
use dataset::{Manifest, Material, Scene, Split};
use pyo3::prelude::*;
use serde_json::json;

use crate::driver::{import_ours, numpy_array};
use crate::error::py_err;

pub fn gns_type(m: Material) -> i64 {
    match m {
        Material::Water => 5,
        Material::Sand => 6,
        Material::Snow => 7,
    }
}

/// Its KINEMATIC_PARTICLE_ID: held to the ground truth, out of the loss.
pub const GNS_OBSTACLE: i64 = 3;

/// One trajectory: positions (obstacles appended to every frame) and per-particle codes.
struct Trajectory {
    positions: Vec<f32>,
    frames: usize,
    types: Vec<i64>,
}

fn trajectory(scene: &Scene, spacing: f32) -> Trajectory {
    let fixed = obstacle_particles(scene, spacing);
    let h = &scene.header;
    let mut positions = Vec::with_capacity(h.frames * (h.particles + fixed.len()) * 3);
    for t in 0..h.frames {
        positions.extend_from_slice(scene.frame(t));
        positions.extend(fixed.iter().flatten());
    }
    let mut types: Vec<i64> = scene.particle_type.iter().map(|&m| gns_type(m)).collect();
    types.resize(h.particles + fixed.len(), GNS_OBSTACLE);
    Trajectory {
        positions,
        frames: h.frames,
        types,
    }
}

/// Writes the export; returns the number of trajectories.
pub fn export_gns(dataset_dir: &Path, out_dir: &Path, radius: f64) -> Result<usize> {
    anyhow::ensure!(
        radius.is_finite() && radius > 0.0 && radius <= 1.0,
        "--radius must be in (0, 1], got {radius}"
    );
    let manifest = Manifest::read(dataset_dir)?;
    std::fs::create_dir_all(out_dir).with_context(|| format!("{}: cannot create", out_dir.display()))?;
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    let mut count = 0;
    for split in Split::ALL {
        let path = out_dir.join(format!("{}.npz", split.name()));
        let write = |tmp: &Path| {
            save(tmp, &path, manifest.split(split), |rel| {
                let scene = Scene::read(&dataset_dir.join(rel))?;
                let spacing = particle_spacing(&scene.header, &dataset_dir.join(rel))?;
                for k in 0..3 {
                    lo[k] = lo[k].min(scene.header.domain_min[k]);
                    hi[k] = hi[k].max(scene.header.domain_max[k]);
                }
                Ok(trajectory(&scene, spacing))
            })
        };
        dataset::atomic::replace_with(&path, write, |p, e| {
            anyhow::Error::new(e).context(format!("{}: cannot rename into place", p.display()))
        })?;
        count += manifest.split(split).len();
    }
    let s = &manifest.stats;
    let metadata = json!({
        "bounds": (0..3).map(|k| [lo[k], hi[k]]).collect::<Vec<_>>(),
        // Its convention (docs/gns_data.md: "number of timesteps in your trajectory"), not
        // DeepMind's frames - 1: its rollout predicts sequence_length - 6 frames against the
        // frames after the first 6, and failed on a size mismatch with frames - 1.
        "sequence_length": manifest.frames,
        "default_connectivity_radius": radius,
        "dim": 3,
        "dt": manifest.frame_dt,
        "vel_mean": s.velocity.mean,
        "vel_std": s.velocity.std,
        "acc_mean": s.acceleration.mean,
        "acc_std": s.acceleration.std,
        "particle_types": {
            "water": gns_type(Material::Water),
            "sand": gns_type(Material::Sand),
            "snow": gns_type(Material::Snow),
            "obstacle": GNS_OBSTACLE,
        },
    });
    dataset::atomic::write(&out_dir.join("metadata.json"), serde_json::to_string_pretty(&metadata)?)?;
    Ok(count)
}

/// Streams `scenes` into the npz at `path`, one trajectory in memory at a time: a split of the
/// paper's 800 scenes would otherwise be held whole, twice (here and as NumPy arrays).
/// `named` is the file the temporary `path` becomes, for the errors.
fn save(
    path: &Path,
    named: &Path,
    scenes: &[PathBuf],
    mut load: impl FnMut(&Path) -> Result<Trajectory>,
) -> Result<()> {
    crate::interpreter::ensure_started()?;
    Python::attach(|py| -> Result<()> {
        let e = |err| anyhow::Error::new(py_err(py, err)).context(format!("{}: cannot write", named.display()));
        let np = py.import("numpy").map_err(e)?;
        let module = import_ours(py, "hgbench_export").map_err(e)?;
        let writer = module
            .call_method1("GnsNpzWriter", (path.to_string_lossy().to_string(),))
            .map_err(e)?;
        for rel in scenes {
            let t = load(rel)?;
            let n = t.types.len();
            let positions = numpy_array(py, &np, &t.positions, "float32", &[t.frames, n, 3]).map_err(e)?;
            let types = numpy_array(py, &np, &t.types, "int64", &[n]).map_err(e)?;
            drop(t);
            writer.call_method1("add", (positions, types)).map_err(e)?;
        }
        writer.call_method0("close").map_err(e)?;
        Ok(())
    })
}
