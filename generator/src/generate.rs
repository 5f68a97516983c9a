//! One scene end to end: sample it, build its normal grid, simulate it, and assemble the file.

use dataset::{Material, Scene, SceneHeader};

use crate::driver::simulate;
use crate::error::SolverError;
use crate::sampler::{SamplingError, SceneSpec, sample_scene, scene_rng};
use crate::surface::obstacle_normal_grid;
use dataset::config::{DatasetConfig, SceneId};

/// Names the solver as well as the crate: a scene made by another revision is made again
/// (`pool::is_complete`). Revision 2: the default CFL number 0.5 (issue 41).
pub const GENERATOR_VERSION: &str = concat!("hgbench-generator ", env!("CARGO_PKG_VERSION"), " solver 2");

#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    #[error("scene {id}: {source}")]
    Solver { id: SceneId, source: SolverError },
}

pub fn generate_scene(
    config: &DatasetConfig,
    config_text: &str,
    id: SceneId,
    on_frame: impl FnMut(usize),
) -> Result<Scene, GenerateError> {
    let mut rng = scene_rng(config, id);
    let spec = sample_scene(config, id, &mut rng)?;
    let (normal_grid, obstacle_surface) = obstacle_normal_grid(&spec.obstacles, config.solver.dx(), &mut rng);
    // CPU time at each reported frame: the steady cost per frame leaves out the first interval,
    // which holds the kernels' compilation in a fresh process.
    let (mut on_frame, mut marks) = (on_frame, Vec::new());
    let trajectory = simulate(config, &spec, |f| {
        marks.push(dataset::resources::process_cpu_seconds());
        on_frame(f)
    })
    .map_err(|source| GenerateError::Solver { id, source })?;
    let mut scene = assemble(
        config,
        config_text,
        &spec,
        (normal_grid, obstacle_surface),
        trajectory.positions,
        trajectory.substeps,
    );
    let n = marks.len();
    scene.header.solver_cpu_seconds_per_frame = (n >= 3).then(|| (marks[n - 1] - marks[1]) / (n - 2) as f64);
    Ok(scene)
}

pub fn assemble(
    config: &DatasetConfig,
    config_text: &str,
    spec: &SceneSpec,
    (normal_grid, obstacle_surface): (dataset::NormalGrid, Vec<[f32; 3]>),
    positions: Vec<f32>,
    substeps: Vec<u32>,
) -> Scene {
    let m = &config.materials;
    let mut used: Vec<Material> = spec.materials.clone();
    used.sort_by_key(|m| m.code());
    used.dedup();
    let materials = used
        .into_iter()
        .map(|mat| {
            let p = match mat {
                Material::Water => m.water,
                Material::Sand => m.sand,
                Material::Snow => m.snow,
            };
            (mat, p)
        })
        .collect();
    Scene {
        header: SceneHeader {
            split: spec.id.split.name().to_string(),
            index: spec.id.index,
            seed: config.scene_seed(spec.id.split),
            dx: config.solver.dx(),
            frame_dt: config.solver.frame_dt,
            gravity: config.solver.gravity,
            frames: substeps.len(),
            particles: spec.positions.len(),
            domain_min: [0.0; 3],
            domain_max: [1.0; 3],
            generator_version: GENERATOR_VERSION.to_string(),
            config: config_text.to_string(),
            solver_cpu_seconds_per_frame: None,
        },
        particle_type: spec.materials.clone(),
        positions,
        substeps,
        materials,
        obstacles: spec.obstacles.iter().map(|s| s.record).collect(),
        normal_grid,
        obstacle_surface,
    }
}
