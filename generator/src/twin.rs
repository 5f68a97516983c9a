//! The MPM against itself: a stored scene simulated again from initial positions displaced by
//! a small distance. How far the twin drifts from the stored trajectory is the scene's
//! predictability floor: no simulator, learned or not, can be expected to track a splash more
//! closely than the solver itself does after an error of that size in its start.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use commands::{ReplayArgs, SolverTiming};

use crate::driver::simulate;
use crate::error::SolverError;
use crate::geometry::{Vec3, add, dot, norm, scale, sub};
use crate::sampler::{SamplingError, sample_scene, scene_rng};
use dataset::Scene;
use dataset::config::{DatasetConfig, SceneId};

/// How far a re-sampled frame 0 may sit from the stored one (m) and still be the same scene:
/// the sampler is deterministic Rust, so anything beyond rounding means another config or
/// generator made the file.
const SAME_START: f32 = 1e-6;

#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    #[error("{scene}: its header's dataset config does not parse: {message}")]
    Config { scene: String, message: String },
    #[error("{scene}: split {split:?} in its header is none of train, valid, test")]
    Split { scene: String, split: String },
    #[error(transparent)]
    Sampling(#[from] SamplingError),
    #[error(
        "{scene}: this generator's scene from the file's config starts {distance:.3e} m away from \
         the stored frame 0 (particle {particle}; {particles} particles against {stored}): the \
         file was made by another generator or config, so its twin would not be its own"
    )]
    NotTheSameScene {
        scene: String,
        particle: usize,
        distance: f32,
        particles: usize,
        stored: usize,
    },
    #[error("{scene}: {source}")]
    Solver { scene: String, source: SolverError },
}

/// The positions (`frames * particles * 3`, as `Scene::positions`) of `scene` simulated again
/// by this generator with every particle's initial position moved `displacement` metres in its
/// own random direction (seeded by `seed` and the scene; velocities unchanged). At 0 it is the
/// solver's reproduction of the file: bit for bit on the CPU that made it, Taichi's rounding
/// apart on another.
pub fn perturbed_twin(scene: &Scene, displacement: f32, seed: u64) -> Result<Vec<f32>, TwinError> {
    twin_with(scene, displacement, seed, None, |_| {})
}

/// `scene` simulated again from its own start, its first `frames` frames (all: `None`), timed
/// frame by frame; `None` below 3 frames.
pub fn timed_replay(scene: &Scene, frames: Option<usize>) -> Result<Option<SolverTiming>, TwinError> {
    let mut marks = Vec::with_capacity(scene.header.frames);
    let positions = twin_with(scene, 0.0, 0, frames, |_| {
        marks.push((dataset::resources::process_cpu_seconds(), std::time::Instant::now()))
    })?;
    let n = marks.len();
    if n < 3 {
        return Ok(None);
    }
    let ((cpu0, wall0), (cpu1, wall1)) = (marks[1], marks[n - 1]);
    let timed = n - 2;
    Ok(Some(SolverTiming {
        cpu_seconds_per_frame: (cpu1 - cpu0) / timed as f64,
        wall_seconds_per_frame: (wall1 - wall0).as_secs_f64() / timed as f64,
        frames_timed: timed,
        reproduced: scene.positions.starts_with(&positions),
    }))
}

fn twin_with(
    scene: &Scene,
    displacement: f32,
    seed: u64,
    frames: Option<usize>,
    on_frame: impl FnMut(usize),
) -> Result<Vec<f32>, TwinError> {
    let h = &scene.header;
    let name = format!("{}/{}", h.split, h.index);
    let mut config = DatasetConfig::parse(&h.config).map_err(|message| TwinError::Config {
        scene: name.clone(),
        message,
    })?;
    config.frames = frames.map_or(h.frames, |f| f.min(h.frames));
    let split = dataset::Split::parse(&h.split).ok_or_else(|| TwinError::Split {
        scene: name.clone(),
        split: h.split.clone(),
    })?;
    let id = SceneId { split, index: h.index };
    let mut spec = sample_scene(&config, id, &mut scene_rng(&config, id))?;
    same_start(&name, &spec.positions, &scene.positions[..h.particles * 3])?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(id.stream());
    for p in &mut spec.positions {
        *p = add(*p, scale(unit_vector(&mut rng), displacement));
    }
    let trajectory = simulate(&config, &spec, on_frame).map_err(|source| TwinError::Solver { scene: name, source })?;
    Ok(trajectory.positions)
}

fn same_start(scene: &str, sampled: &[Vec3], stored: &[f32]) -> Result<(), TwinError> {
    let mismatch = |particle, distance| TwinError::NotTheSameScene {
        scene: scene.to_string(),
        particle,
        distance,
        particles: sampled.len(),
        stored: stored.len() / 3,
    };
    if sampled.len() * 3 != stored.len() {
        return Err(mismatch(0, f32::INFINITY));
    }
    for (i, (p, q)) in sampled.iter().zip(dataset::triples(stored)).enumerate() {
        let distance = norm(sub(*p, q));
        if distance > SAME_START || distance.is_nan() {
            return Err(mismatch(i, distance));
        }
    }
    Ok(())
}

/// A direction uniform on the sphere: a point uniform in the unit ball (by rejection from the
/// cube) scaled to length 1.
fn unit_vector(rng: &mut ChaCha8Rng) -> Vec3 {
    loop {
        let v: Vec3 = std::array::from_fn(|_| rng.random_range(-1.0f32..=1.0));
        let r2 = dot(v, v);
        if (1e-6..=1.0).contains(&r2) {
            let r = r2.sqrt();
            return v.map(|x| x / r);
        }
    }
}

/// `harness mpm-replay`: every scene of `args` replayed and timed in this process, the timings
/// (one per scene, in order) written to its `out` as JSON.
pub fn replay_to_file(args: &ReplayArgs) -> anyhow::Result<()> {
    let mut timings = Vec::with_capacity(args.scenes.len());
    for path in &args.scenes {
        let scene = Scene::read(path)?;
        timings.push(timed_replay(&scene, args.frames)?);
    }
    crate::driver::shutdown()?;
    dataset::atomic::write(&args.out, serde_json::to_string_pretty(&timings)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_have_length_one_and_no_preferred_side() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let mut mean = [0.0f64; 3];
        for _ in 0..n {
            let d = unit_vector(&mut rng);
            let len = norm(d);
            assert!((len - 1.0).abs() < 1e-6, "length {len}");
            for k in 0..3 {
                mean[k] += d[k] as f64 / n as f64;
            }
        }
        // Isotropic: each component's mean is 0 within a few standard errors (1 / sqrt(3n)).
        for m in mean {
            assert!(m.abs() < 4.0 / (3.0 * n as f64).sqrt(), "mean component {m}");
        }
    }

    #[test]
    fn another_scene_is_refused_by_particle_and_distance() {
        let sampled = vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]];
        assert!(same_start("valid/0", &sampled, &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]).is_ok());
        let err = same_start("valid/0", &sampled, &[0.1, 0.2, 0.3, 0.4, 0.5, 0.61])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("valid/0") && err.contains("particle 1") && err.contains("1.000e-2"),
            "{err}"
        );
        let err = same_start("valid/0", &sampled, &[0.1, 0.2, 0.3])
            .unwrap_err()
            .to_string();
        assert!(err.contains("2 particles against 1"), "{err}");
    }
}
