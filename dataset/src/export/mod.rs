//! Export to LagrangeBench's layout, so its models train on our data unmodified:
//! `{train,valid,test}.h5` with one group per trajectory (`00000`, ...) holding `position`
//! `[frames, particles, 3]` and `particle_type` `[particles]`, plus `metadata.json`.
//!
//! What LagrangeBench 0.2.0 needs, from its loader and `get_kinematic_mask`:
//! - particle types 1 and 2 are walls it holds kinematic (no noise, no loss, ground truth in
//!   rollouts) and -1 is padding; any other code below 9 is a free particle with an embedding of
//!   its own. Water is 0 (its FLUID), sand 4, snow 5, and the obstacles' surface is exported as
//!   fixed particles of type 1 (SOLID_WALL), the same in every frame;
//! - every trajectory of the dataset has one particle count (it batches and `vmap`s them):
//!   a dataset of groups of random shapes is refused, and obstacle particles are padded to one
//!   count by repeating a scene's own points;
//! - `dx` is the particle spacing (its kinetic energy uses dx^dim); the MPM cell is `mpm_grid_dx`.
//!
//! The memory its neighbour list will take is estimated from the trajectories (`cell_list`) and
//! written beside its keys as `neighbour_list`.

mod cell_list;

use std::path::Path;

use serde_json::json;

use crate::config::DatasetConfig;
use crate::error::{DatasetError, Hdf5Context, Result, io_at};
use crate::scene::{SURFACE_SAMPLE_SPACING_IN_DX, write_trajectory};
use crate::{Manifest, Material, Scene, SceneHeader, SceneReader, Split};
pub use cell_list::{CellOccupancy, NeighbourListMemory, list_bytes};

/// LagrangeBench's code for a material's particles.
pub fn lagrangebench_type(m: Material) -> i32 {
    match m {
        Material::Water => 0,
        Material::Sand => 4,
        Material::Snow => 5,
    }
}

/// LagrangeBench's SOLID_WALL: the obstacles' fixed particles.
pub const LAGRANGEBENCH_OBSTACLE: i32 = 1;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagrangeBenchOptions {
    /// `default_connectivity_radius`, at least the particle spacing (or a particle has no
    /// neighbour but itself).
    pub radius: f64,
}

impl Default for LagrangeBenchOptions {
    fn default() -> Self {
        LagrangeBenchOptions { radius: 0.015 }
    }
}

/// What the export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    pub trajectories: usize,
    /// Per trajectory: simulated particles, then fixed obstacle particles.
    pub particles: usize,
    pub obstacle_particles: usize,
    pub particle_spacing: f32,
    pub neighbour_list: NeighbourListMemory,
}

pub fn export_lagrangebench(dataset_dir: &Path, out_dir: &Path, opts: &LagrangeBenchOptions) -> Result<ExportSummary> {
    let manifest = Manifest::read(dataset_dir)?;
    if !(opts.radius.is_finite() && opts.radius > 0.0 && opts.radius <= 1.0) {
        return Err(invalid(
            out_dir,
            format!("--radius must be in (0, 1], got {}", opts.radius),
        ));
    }
    let scenes: Vec<(Split, &Path)> = Split::ALL
        .into_iter()
        .flat_map(|s| manifest.split(s).iter().map(move |p| (s, p.as_path())))
        .collect();
    let headers = scenes
        .iter()
        .map(|(_, rel)| Scene::read_header(&dataset_dir.join(rel)))
        .collect::<Result<Vec<_>>>()?;
    let particles = equal_particle_count(dataset_dir, &scenes, &headers)?;
    let spacing = particle_spacing(&headers[0], &dataset_dir.join(scenes[0].1))?;
    if opts.radius < f64::from(spacing) {
        return Err(invalid(
            out_dir,
            format!(
                "--radius {} is under the particle spacing {spacing}: no particle would have a neighbour",
                opts.radius
            ),
        ));
    }
    let mut obstacles = Vec::with_capacity(scenes.len());
    for (_, rel) in &scenes {
        // Everything but the positions, which the write below reads once.
        let statics = SceneReader::open(&dataset_dir.join(rel))?.scene;
        obstacles.push(obstacle_particles(&statics, spacing));
    }
    let obstacle_particles = obstacles.iter().map(Vec::len).max().unwrap_or(0);

    std::fs::create_dir_all(out_dir).map_err(io_at(out_dir))?;
    let (lo, hi) = bounds(&headers);
    let mut occupancy = CellOccupancy::new(opts.radius, lo, hi);
    for split in Split::ALL {
        let path = out_dir.join(format!("{}.h5", split.name()));
        let write = |tmp: &Path| -> Result<()> {
            let file = hdf5::File::create(tmp).at(tmp, "create")?;
            let mine = scenes.iter().zip(&obstacles).filter(|((s, _), _)| *s == split);
            for (i, ((_, rel), fixed)) in mine.enumerate() {
                let scene = Scene::read(&dataset_dir.join(rel))?;
                let fixed = padded(fixed, obstacle_particles);
                if fixed.len() != obstacle_particles {
                    return Err(invalid(
                        &dataset_dir.join(rel),
                        format!("no obstacle surface, where other scenes have {obstacle_particles} points"),
                    ));
                }
                let g = file
                    .create_group(&format!("{i:05}"))
                    .at(tmp, "create trajectory group")?;
                write_lagrangebench_trajectory(&g, tmp, &scene, &fixed, &mut occupancy)?;
            }
            file.close().at(tmp, "close")
        };
        crate::atomic::replace_with(&path, write, |p, e| io_at(p)(e))?;
    }
    let total = particles + obstacle_particles;
    let neighbour_list = occupancy.estimate();
    let mut metadata = lagrangebench_metadata(&manifest, spacing, (lo, hi), opts, total, obstacle_particles);
    metadata["neighbour_list"] = serde_json::to_value(&neighbour_list).expect("json");
    crate::atomic::write(
        &out_dir.join("metadata.json"),
        serde_json::to_string_pretty(&metadata).expect("json"),
    )?;
    Ok(ExportSummary {
        trajectories: scenes.len(),
        particles: total,
        obstacle_particles,
        particle_spacing: spacing,
        neighbour_list,
    })
}

/// The box every scene's domain fits in.
fn bounds(headers: &[SceneHeader]) -> ([f32; 3], [f32; 3]) {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for h in headers {
        for k in 0..3 {
            lo[k] = lo[k].min(h.domain_min[k]);
            hi[k] = hi[k].max(h.domain_max[k]);
        }
    }
    (lo, hi)
}

/// One trajectory's group: every frame's positions with the fixed obstacle points after the
/// simulated ones, and each particle's LagrangeBench type; its cells counted into `occupancy`.
fn write_lagrangebench_trajectory(
    g: &hdf5::Group,
    file: &Path,
    scene: &Scene,
    fixed: &[[f32; 3]],
    occupancy: &mut CellOccupancy,
) -> Result<()> {
    let h = &scene.header;
    let n = h.particles + fixed.len();
    let mut positions = Vec::with_capacity(h.frames * n * 3);
    for t in 0..h.frames {
        positions.extend_from_slice(scene.frame(t));
        positions.extend(fixed.iter().flatten());
    }
    let mut types: Vec<i32> = scene.particle_type.iter().map(|&m| lagrangebench_type(m)).collect();
    types.resize(n, LAGRANGEBENCH_OBSTACLE);
    occupancy.add_trajectory(&positions, h.frames, n);
    write_trajectory(g, file, "position", &positions, h.frames, n)?;
    g.new_dataset::<i32>()
        .shape([n])
        .create("particle_type")
        .and_then(|d| d.write_raw(&types))
        .at(file, "write particle_type")
}

/// LagrangeBench's `metadata.json`: its keys, with our particle spacing as `dx` and the MPM
/// cell beside it.
fn lagrangebench_metadata(
    manifest: &Manifest,
    spacing: f32,
    (lo, hi): ([f32; 3], [f32; 3]),
    opts: &LagrangeBenchOptions,
    total: usize,
    obstacle_particles: usize,
) -> serde_json::Value {
    let s = &manifest.stats;
    json!({
        "case": "MPM",
        "solver": "hgbench MLS-MPM (Taichi)",
        "dim": 3,
        "dx": spacing,
        "mpm_grid_dx": manifest.dx,
        "dt": manifest.frame_dt,
        "t_end": manifest.frame_dt as f64 * manifest.frames.saturating_sub(1) as f64,
        "write_every": 1,
        "bounds": (0..3).map(|k| [lo[k], hi[k]]).collect::<Vec<_>>(),
        "periodic_boundary_conditions": [false, false, false],
        "default_connectivity_radius": opts.radius,
        "num_particles_max": total,
        "obstacle_particles": obstacle_particles,
        "sequence_length_train": manifest.frames,
        "num_trajs_train": manifest.train.len(),
        "sequence_length_test": manifest.frames,
        "num_trajs_test": manifest.test.len(),
        "num_trajs_valid": manifest.valid.len(),
        "vel_mean": s.velocity.mean,
        "vel_std": s.velocity.std,
        "acc_mean": s.acceleration.mean,
        "acc_std": s.acceleration.std,
        "particle_types": {
            "water": lagrangebench_type(Material::Water),
            "sand": lagrangebench_type(Material::Sand),
            "snow": lagrangebench_type(Material::Snow),
            "obstacle": LAGRANGEBENCH_OBSTACLE,
        },
    })
}

/// The one simulated-particle count of every scene, or why LagrangeBench cannot batch them.
fn equal_particle_count(dir: &Path, scenes: &[(Split, &Path)], headers: &[SceneHeader]) -> Result<usize> {
    let first = headers
        .first()
        .ok_or_else(|| invalid(dir, "the dataset has no scenes".into()))?;
    match headers.iter().zip(scenes).find(|(h, _)| h.particles != first.particles) {
        None => Ok(first.particles),
        Some((h, (_, rel))) => Err(invalid(
            dir,
            format!(
                "LagrangeBench batches trajectories of one particle count, and {} has {} particles where {} has {}: \
                 generate the dataset with groups of one shape (scene.group_shape = \"cube\", as \
                 configs/dataset/lagrangebench.toml does)",
                rel.display(),
                h.particles,
                scenes[0].1.display(),
                first.particles
            ),
        )),
    }
}

/// The obstacles' surface as fixed particles about `spacing` apart: the scene's surface samples
/// (area-uniform, SURFACE_SAMPLE_SPACING_IN_DX * dx apart) thinned to one in (spacing /
/// sample spacing)^2, counts going with area. The same for every export format.
pub fn obstacle_particles(scene: &Scene, spacing: f32) -> Vec<[f32; 3]> {
    let sample_spacing = SURFACE_SAMPLE_SPACING_IN_DX * scene.header.dx;
    let thin = ((spacing / sample_spacing).powi(2).round() as usize).max(1);
    scene.obstacle_surface.iter().step_by(thin).copied().collect()
}

/// The lattice spacing of the particles: dx / cbrt(particles per cell), from the scene's config.
pub fn particle_spacing(h: &SceneHeader, path: &Path) -> Result<f32> {
    let config = DatasetConfig::parse(&h.config).map_err(|e| invalid(path, format!("its stored config: {e}")))?;
    Ok(h.dx / (config.scene.particles_per_cell as f32).cbrt().round())
}

/// `points` repeated in order until there are `count` (a scene with less obstacle surface than
/// the largest: a repeated fixed particle sits exactly on its twin).
fn padded(points: &[[f32; 3]], count: usize) -> Vec<[f32; 3]> {
    if points.is_empty() {
        return Vec::new();
    }
    points.iter().cycle().take(count).copied().collect()
}

fn invalid(path: &Path, what: String) -> DatasetError {
    DatasetError::Invalid {
        path: path.to_path_buf(),
        what,
    }
}
