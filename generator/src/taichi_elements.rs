//! Taichi Elements (taichi-dev/taichi_elements), the paper's data source, on this solver's
//! reference scenes (issue 41, item 3): the same particles, grid and frames run by both
//! solvers, each run measured by the same code (`dam_break`, `granular`, `physics`).
//!
//! Taichi Elements runs from a checkout the user names (fetched, never vendored), unmodified,
//! one scene a process through `scripts/taichi_elements_run.py` in the project venv. It keeps
//! its own materials (E = 1e6 Pa, nu = 0.2 for every material, its water and snow) but for its
//! sand's friction angle, set to the scene's; its walls are planes particles may leave, with
//! the scene's Coulomb friction, where this solver has boxes. Its domain boundary is a band of
//! 3 cells, so every scene is lifted onto a floor plane above it.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail, ensure};
use dataset::Material;
use dataset::config::DatasetConfig;
use serde::Serialize;
use tables::TableBuilder;

use crate::dam_break::{self, DamBreak, Deviation, EXPERIMENTS};
use crate::geometry::Vec3;
use crate::granular::{self, Collapse, Deposit};
use crate::physics::{self, Bounce, Run};
use crate::sampler::SceneSpec;

/// The height the scenes are lifted by in Taichi Elements: its floor plane, clear of its
/// 3-cell boundary band at 64 cells.
const LIFT: f32 = 0.125;

/// A wall as Taichi Elements takes it: grid nodes behind `point` along `normal` are walls.
#[derive(Debug, Clone, Serialize)]
struct Plane {
    point: Vec3,
    normal: Vec3,
    friction: f64,
}

/// One scene as `scripts/taichi_elements_run.py` reads it.
#[derive(Debug, Clone, Serialize)]
struct TeScene {
    grid_resolution: u32,
    frame_dt: f32,
    frames: usize,
    gravity: f32,
    material: &'static str,
    friction_angle_deg: Option<f64>,
    particles: Vec<Vec3>,
    planes: Vec<Plane>,
}

/// Where Taichi Elements and the Python that runs it are.
pub struct TaichiElements {
    /// Its source tree (holds `engine/mpm_solver.py`).
    pub dir: PathBuf,
    /// The project venv's Python (Taichi 1.7.4).
    pub python: PathBuf,
    /// `scripts/taichi_elements_run.py`.
    pub script: PathBuf,
    /// Where the scenes and their runs go.
    pub work: PathBuf,
}

/// A run of one scene: its frames and the wall seconds it took.
pub struct Timed {
    pub run: Run,
    pub seconds: f64,
}

impl TaichiElements {
    /// Runs `spec` (one material) as `config` says, lifted onto a floor plane, with `walls`.
    fn run(&self, name: &str, config: &DatasetConfig, spec: &SceneSpec, walls: Vec<Plane>) -> Result<Timed> {
        let material = one_material(spec)?;
        let params = config.materials.of(material);
        let friction = params.boundary_friction();
        let mut planes = vec![Plane {
            point: [0.0, LIFT, 0.0],
            normal: [0.0, 1.0, 0.0],
            friction,
        }];
        planes.extend(walls.into_iter().map(|p| Plane { friction, ..p }));
        let scene = TeScene {
            grid_resolution: config.solver.grid_resolution,
            frame_dt: config.solver.frame_dt,
            frames: config.frames,
            gravity: config.solver.gravity,
            material: material.name(),
            friction_angle_deg: (material == Material::Sand).then_some(params.friction_angle_deg),
            particles: spec.positions.iter().map(|p| [p[0], p[1] + LIFT, p[2]]).collect(),
            planes,
        };
        std::fs::create_dir_all(&self.work).with_context(|| format!("{}: cannot create", self.work.display()))?;
        let scene_path = self.work.join(format!("{name}.scene.json"));
        dataset::atomic::write(&scene_path, serde_json::to_string(&scene)?)?;
        let out = self.work.join(name);
        let status = Command::new(&self.python)
            .arg(&self.script)
            .arg(&self.dir)
            .arg(&scene_path)
            .arg("--out")
            .arg(&out)
            .status()
            .with_context(|| format!("cannot start {}", self.python.display()))?;
        if !status.success() {
            bail!(
                "Taichi Elements on {name}: {} exited with {status}",
                self.script.display()
            );
        }
        read_run(&out, config.solver.frame_dt)
    }
}

fn one_material(spec: &SceneSpec) -> Result<Material> {
    let first = *spec.materials.first().context("a scene without particles")?;
    ensure!(
        spec.materials.iter().all(|&m| m == first),
        "Taichi Elements' runs here take one material a scene"
    );
    Ok(first)
}

/// OUT.bin (frames x particles x 3 float32) and OUT.json, lowered back onto y = 0.
fn read_run(out: &Path, frame_dt: f32) -> Result<Timed> {
    let meta_path = out.with_extension("json");
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&meta_path).with_context(|| format!("{}: cannot read", meta_path.display()))?,
    )?;
    let (frames, particles) = (
        meta["frames"].as_u64().context("frames")? as usize,
        meta["particles"].as_u64().context("particles")? as usize,
    );
    let bin = out.with_extension("bin");
    let bytes = std::fs::read(&bin).with_context(|| format!("{}: cannot read", bin.display()))?;
    ensure!(
        bytes.len() == frames * particles * 12,
        "{}: {} bytes for {frames} frames of {particles} particles",
        bin.display(),
        bytes.len()
    );
    let values: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let frames = values
        .chunks_exact(particles * 3)
        .map(|f| f.chunks_exact(3).map(|p| [p[0], p[1] - LIFT, p[2]]).collect())
        .collect();
    Ok(Timed {
        run: Run {
            frames,
            frame_dt,
            volume_ratios: Vec::new(),
        },
        seconds: meta["seconds"].as_f64().context("seconds")?,
    })
}

fn timed(config: &DatasetConfig, spec: &SceneSpec) -> Result<Timed> {
    let start = std::time::Instant::now();
    let run = physics::run(config, spec)?;
    Ok(Timed {
        run,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The channel's walls as planes facing into it.
fn channel_planes(d: &DamBreak) -> Vec<Plane> {
    let ([x0, x1], [z0, z1]) = (d.channel_x, d.channel_z);
    [
        ([x0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        ([x1, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        ([0.0, 0.0, z0], [0.0, 0.0, 1.0]),
        ([0.0, 0.0, z1], [0.0, 0.0, -1.0]),
    ]
    .into_iter()
    .map(|(point, normal)| Plane {
        point,
        normal,
        friction: 0.0,
    })
    .collect()
}

/// Both solvers on one scene.
#[derive(Debug, Clone, Serialize)]
pub struct Pair<T> {
    pub ours: T,
    pub taichi_elements: T,
    /// Wall seconds of each run, ours and its: start-up and kernel compilation included (its
    /// process compiles every kernel, ours reads them from Taichi's cache), so not a timing
    /// comparison.
    pub wall_seconds_with_startup: [f64; 2],
}

#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub dam_break: Pair<Vec<Deviation>>,
    pub collapse: Pair<Deposit>,
    pub snow: Pair<Bounce>,
}

/// The dam break (against the experiments), the sand collapse at aspect ratio 1 and the snow
/// drop, in both solvers at the dataset's 64 cells; `log` hears of each scene as it starts.
pub fn compare(te: &TaichiElements, mut log: impl FnMut(&str)) -> Result<Comparison> {
    let d = dam_break::dam_break(0.1, 64, 5.5);
    log("dam break");
    let (ours, theirs) = (
        timed(&d.config, &d.spec)?,
        te.run("dam-break", &d.config, &d.spec, channel_planes(&d))?,
    );
    let against = |t: &Timed| EXPERIMENTS.iter().map(|e| d.front(&t.run).against(e)).collect();
    let dam_break = Pair {
        ours: against(&ours),
        taichi_elements: against(&theirs),
        wall_seconds_with_startup: [ours.seconds, theirs.seconds],
    };

    let c: Collapse = granular::collapse_scene(1.0, granular::radius_for(1.0, 0.16, 0.05), 64, 1.0);
    log("sand collapse");
    let (ours, theirs) = (
        timed(&c.config, &c.spec)?,
        te.run("sand-collapse", &c.config, &c.spec, vec![])?,
    );
    let collapse = Pair {
        ours: c.deposit(&ours.run),
        taichi_elements: c.deposit(&theirs.run),
        wall_seconds_with_startup: [ours.seconds, theirs.seconds],
    };

    let (config, spec) = physics::snow_bounce_scene(1.0);
    log("snow drop");
    let (ours, theirs) = (timed(&config, &spec)?, te.run("snow-drop", &config, &spec, vec![])?);
    let snow = Pair {
        ours: physics::bounce_of(&ours.run),
        taichi_elements: physics::bounce_of(&theirs.run),
        wall_seconds_with_startup: [ours.seconds, theirs.seconds],
    };
    Ok(Comparison {
        dam_break,
        collapse,
        snow,
    })
}

/// One row a measure: ours, Taichi Elements', and the reference where there is one.
pub fn table(c: &Comparison) -> TableBuilder {
    let mut t = TableBuilder::new(&["scene", "measure", "this solver", "Taichi Elements", "reference"]);
    let pct = |d: &Deviation| format!("{:+.1}% (max {:.1}%)", 100.0 * d.mean, 100.0 * d.max_abs);
    for (ours, theirs) in c.dam_break.ours.iter().zip(&c.dam_break.taichi_elements) {
        t.row(text([
            "dam break n^2 = 2, a = 0.1 m, 64 cells".to_string(),
            format!("front against {}", ours.experiment),
            pct(ours),
            pct(theirs),
            format!("within {:.1}%", 100.0 * dam_break::experiments_spread()),
        ]));
    }
    let (a, b) = (&c.collapse.ours, &c.collapse.taichi_elements);
    let (lo, hi) = granular::envelope(&granular::published_runout(a.aspect_ratio));
    let scene = format!("sand column a = {:.2}, r0 {:.1} cells", a.aspect_ratio, a.r0 * 64.0);
    t.row(text([
        scene.clone(),
        "run-out (r - r0) / r0".to_string(),
        format!("{:.3}", a.runout),
        format!("{:.3}", b.runout),
        format!("[{lo:.2}, {hi:.2}] (Lube 2004 and others)"),
    ]));
    let height = granular::published_height(a.aspect_ratio)
        .map(|f| granular::envelope(&f))
        .map_or("-".to_string(), |(lo, hi)| format!("[{lo:.2}, {hi:.2}]"));
    t.row(text([
        scene,
        "summit h / r0".to_string(),
        format!("{:.3}", a.height),
        format!("{:.3}", b.height),
        height,
    ]));
    let (a, b) = (&c.snow.ours, &c.snow.taichi_elements);
    let bounce = |x: &Bounce| format!("{:.2} of {:.2} m/s, spread {:.3} m", x.rebound, x.impact, x.spread);
    t.row(text([
        "snow cube 8 cm dropped 0.4 m".to_string(),
        "rebound of impact speed, spread".to_string(),
        bounce(a),
        bounce(b),
        "-".to_string(),
    ]));
    t
}

fn text(cells: [String; 5]) -> Vec<tables::Cell> {
    cells.into_iter().map(tables::Cell::Text).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_run(dir: &Path, frames: usize, particles: usize, values: &[f32]) -> PathBuf {
        let out = dir.join("scene");
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(out.with_extension("bin"), bytes).unwrap();
        let meta = serde_json::json!({"frames": frames, "particles": particles, "seconds": 1.5});
        std::fs::write(out.with_extension("json"), meta.to_string()).unwrap();
        out
    }

    #[test]
    fn a_run_is_read_back_frame_by_frame_and_lowered_onto_the_floor() {
        let dir = tempfile::tempdir().unwrap();
        let values = [0.1, LIFT + 0.25, 0.3, 0.4, LIFT, 0.6];
        let t = read_run(&write_run(dir.path(), 2, 1, &values), 0.5).unwrap();
        assert_eq!(t.run.frames.len(), 2);
        assert_eq!(t.run.frames[0], vec![[0.1, 0.25, 0.3]]);
        assert_eq!(t.run.frames[1], vec![[0.4, 0.0, 0.6]]);
        assert_eq!((t.run.frame_dt, t.seconds), (0.5, 1.5));
        assert!(
            t.run.volume_ratios.is_empty(),
            "Taichi Elements reports no volume ratio"
        );
    }

    #[test]
    fn a_run_of_the_wrong_size_is_refused_naming_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let out = write_run(dir.path(), 2, 2, &[0.0; 9]);
        let e = read_run(&out, 0.5).err().expect("9 values for 2 frames of 2 particles");
        assert!(
            e.to_string().contains("scene.bin") && e.to_string().contains("36 bytes"),
            "{e}"
        );
    }

    #[test]
    fn the_channel_walls_face_into_the_channel() {
        let d = dam_break::dam_break(0.1, 64, 5.5);
        let inside = [
            (d.channel_x[0] + d.channel_x[1]) / 2.0,
            0.1,
            (d.channel_z[0] + d.channel_z[1]) / 2.0,
        ];
        for p in channel_planes(&d) {
            let offset: f32 = (0..3).map(|k| (inside[k] - p.point[k]) * p.normal[k]).sum();
            assert!(offset > 0.0, "{p:?} faces away from the channel");
        }
    }
}
