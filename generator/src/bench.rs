//! `harness bench generator`: CPU seconds per frame of the MPM on one core, for a paper-size
//! scene (4 groups, ~3.6k particles) and one with 10x the groups (~31k; the paper's comparison
//! against Taichi Elements is at ~40k: `--large-factor 13`), the CPU time per particle and
//! substep that carries over to other sizes, and the wall time implied for the paper datasets.

use anyhow::Result;
use serde::Serialize;
use tables::TableBuilder;

use crate::driver::simulate;
use crate::sampler::{sample_scene, scene_rng};
use dataset::config::{DatasetConfig, SceneId};
use dataset::resources::process_cpu_seconds;

#[derive(Debug, Clone, Serialize)]
pub struct BenchCase {
    pub name: String,
    pub groups: usize,
    pub scenes: usize,
    pub mean_particles: f64,
    pub frames_per_scene: usize,
    pub cpu_seconds_per_frame: f64,
    pub wall_seconds_per_frame: f64,
    pub mean_substeps: f64,
    /// CPU time over particles x substeps: what carries over to other scene sizes.
    pub microseconds_per_particle_substep: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct GeneratorBench {
    pub cases: Vec<BenchCase>,
    /// Scenes x frames of the paper's obstacle dataset and of its no-obstacle twin.
    pub paper_scenes: u32,
    pub paper_frames: usize,
    pub workers: usize,
    pub estimated_paper_hours_per_dataset: f64,
}

pub struct BenchOptions {
    pub scenes: usize,
    pub frames_small: usize,
    pub frames_large: usize,
    /// The large case's groups, as a multiple of the paper's.
    pub large_factor: usize,
    pub workers: usize,
}

pub fn bench_generator(
    paper: &DatasetConfig,
    opts: &BenchOptions,
    mut log: impl FnMut(&str),
) -> Result<GeneratorBench> {
    // Compile (or load from the offline cache) before timing anything.
    warm_up(paper)?;
    let mut cases = Vec::new();
    let large = format!("{}x groups", opts.large_factor);
    for (name, factor, frames) in [
        ("paper-size", 1, opts.frames_small),
        (large.as_str(), opts.large_factor, opts.frames_large),
    ] {
        let mut config = paper.clone();
        config.scene.groups *= factor;
        config.frames = frames;
        let (mut cpu, mut wall, mut particles, mut substeps) = (0.0, 0.0, 0usize, 0u64);
        let mut particle_substeps = 0.0;
        for index in 0..opts.scenes as u32 {
            let id = SceneId {
                split: dataset::Split::Test,
                index: 1000 + index,
            };
            let spec = sample_scene(&config, id, &mut scene_rng(&config, id))?;
            let (c0, t0) = (process_cpu_seconds(), std::time::Instant::now());
            let traj = simulate(&config, &spec, |_| {})?;
            let scene_cpu = process_cpu_seconds() - c0;
            cpu += scene_cpu;
            wall += t0.elapsed().as_secs_f64();
            particles += spec.positions.len();
            let scene_substeps = traj.substeps.iter().map(|&s| s as u64).sum::<u64>();
            substeps += scene_substeps;
            particle_substeps += scene_substeps as f64 * spec.positions.len() as f64;
            let scene_steps = (frames - 1) as f64;
            log(&format!(
                "{name}: scene {} of {} done ({} particles, {:.3} CPU-s and {:.1} substeps a frame)",
                index + 1,
                opts.scenes,
                spec.positions.len(),
                scene_cpu / scene_steps,
                scene_substeps as f64 / scene_steps
            ));
        }
        let steps = (opts.scenes * (frames - 1)) as f64;
        cases.push(BenchCase {
            name: name.to_string(),
            groups: config.scene.groups,
            scenes: opts.scenes,
            mean_particles: particles as f64 / opts.scenes as f64,
            frames_per_scene: frames,
            cpu_seconds_per_frame: cpu / steps,
            wall_seconds_per_frame: wall / steps,
            mean_substeps: substeps as f64 / steps,
            microseconds_per_particle_substep: 1e6 * cpu / particle_substeps,
        });
    }
    let paper_scenes = paper.total_scenes();
    let per_frame = cases[0].cpu_seconds_per_frame;
    let hours = per_frame * (paper_scenes as usize * (paper.frames - 1)) as f64 / opts.workers as f64 / 3600.0;
    Ok(GeneratorBench {
        cases,
        paper_scenes,
        paper_frames: paper.frames,
        workers: opts.workers,
        estimated_paper_hours_per_dataset: hours,
    })
}

fn warm_up(config: &DatasetConfig) -> Result<()> {
    let mut c = config.clone();
    c.frames = 2;
    let id = SceneId {
        split: dataset::Split::Test,
        index: 999,
    };
    let spec = sample_scene(&c, id, &mut scene_rng(&c, id))?;
    simulate(&c, &spec, |_| {})?;
    Ok(())
}

impl GeneratorBench {
    pub fn markdown(&self) -> String {
        let mut t = TableBuilder::new(&[
            "case",
            "groups",
            "particles",
            "frames",
            "CPU-s / frame",
            "wall-s / frame",
            "substeps / frame",
            "CPU-us / particle-substep",
        ]);
        for c in &self.cases {
            t.row(vec![
                c.name.clone().into(),
                c.groups.into(),
                format!("{:.0}", c.mean_particles).into(),
                format!("{} x {}", c.scenes, c.frames_per_scene).into(),
                format!("{:.3}", c.cpu_seconds_per_frame).into(),
                format!("{:.3}", c.wall_seconds_per_frame).into(),
                format!("{:.1}", c.mean_substeps).into(),
                format!("{:.3}", c.microseconds_per_particle_substep).into(),
            ]);
        }
        let mut s = t.markdown();
        s += &format!(
            "\nPaper-size dataset ({} scenes x {} frames) with {} worker processes: about {:.1} h (the same again without obstacles).\n",
            self.paper_scenes, self.paper_frames, self.workers, self.estimated_paper_hours_per_dataset
        );
        s
    }
}
