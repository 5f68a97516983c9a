//! One scene per HDF5 file, after a 512-byte user block with a CRC32 of the rest (`seal`).
//! Layout (as h5py sees it):
//!
//! ```text
//! /positions            f32 [frames, particles, 3]   chunked per frame, shuffle + deflate
//! /particle_type        u8  [particles]              Material code: 0 water, 1 sand, 2 snow
//! /substeps             u32 [frames]                 MPM substeps that led to each frame (0 for frame 0)
//! /materials/<name>     attributes: density, youngs_modulus, poisson_ratio, ...
//! /obstacles/kind       u8  [K]                      ObstacleKind code
//! /obstacles/centre     f32 [K, 3]
//! /obstacles/size       f32 [K, 3]
//! /obstacles/rotation   f32 [K, 3, 3]                row-major, local -> world
//! /obstacle_normals/cells    i32 [C, 3]              sparse normal grid (attribute cell_size)
//! /obstacle_normals/normals  f32 [C, 3]
//! /obstacle_surface/points   f32 [S, 3]              surface samples dx/4 apart (GNS's ghost particles)
//! attributes on /: schema_version, split, index, seed, dx, frame_dt, gravity, frames,
//!                  particles, domain_min, domain_max, generator_version, config
//! ```

use std::path::Path;

use hdf5::types::VarLenUnicode;

use crate::error::{DatasetError, Hdf5Context, Result, io_at};
use crate::{Material, MaterialParams, NormalGrid, ObstacleKind, ObstacleRecord, SCHEMA_VERSION};

mod h5;
pub(crate) use h5::write_trajectory;
use h5::*;
mod read;
use read::*;
mod seal;
use seal::*;

/// Scalar facts about a scene: everything but the arrays.
/// The obstacle surface samples (`/obstacle_surface/points`) are area-uniform at about one per
/// (this x dx)^2 of surface.
pub const SURFACE_SAMPLE_SPACING_IN_DX: f32 = 0.25;

#[derive(Debug, Clone, PartialEq)]
pub struct SceneHeader {
    pub split: String,
    pub index: u32,
    /// The dataset seed; the scene's random stream is (seed, split, index).
    pub seed: u64,
    pub dx: f32,
    pub frame_dt: f32,
    pub gravity: f32,
    pub frames: usize,
    pub particles: usize,
    pub domain_min: [f32; 3],
    pub domain_max: [f32; 3],
    pub generator_version: String,
    /// The dataset config (TOML) that produced the scene, verbatim.
    pub config: String,
    /// CPU seconds the solver spent per frame (one worker), over the frames after the first
    /// (whose time includes compiling the kernels); None where no solver ran (rollouts,
    /// synthetic scenes, files written before it was recorded).
    pub solver_cpu_seconds_per_frame: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub header: SceneHeader,
    pub particle_type: Vec<Material>,
    /// `frames * particles * 3`, frame-major.
    pub positions: Vec<f32>,
    pub substeps: Vec<u32>,
    /// Parameters of the materials this scene's particles use.
    pub materials: Vec<(Material, MaterialParams)>,
    pub obstacles: Vec<ObstacleRecord>,
    pub normal_grid: NormalGrid,
    /// The obstacle surface samples the normal grid was built from, no two closer than dx / 4:
    /// the static particles of the ghost-particle GNS baseline.
    pub obstacle_surface: Vec<[f32; 3]>,
}

impl Scene {
    /// Positions of frame `t`, `particles * 3` values.
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.header.particles * 3;
        &self.positions[t * n..(t + 1) * n]
    }

    /// A few lines on what the scene holds, for `harness inspect`.
    pub fn summary(&self) -> String {
        let h = &self.header;
        let mut s = format!(
            "{} {} (seed {}), {} frames x {} particles\n",
            h.split, h.index, h.seed, h.frames, h.particles
        );
        for m in Material::ALL {
            let count = self.particle_type.iter().filter(|&&t| t == m).count();
            if count > 0 {
                s += &format!("  {:<6} {count} particles\n", m.name());
            }
        }
        for o in &self.obstacles {
            s += &format!(
                "  obstacle {:<15} centre {:.3?} size {:.3?}\n",
                o.kind.name(),
                o.centre,
                o.size
            );
        }
        s += &format!(
            "  normal grid: {} cells of {}\n",
            self.normal_grid.len(),
            self.normal_grid.cell_size
        );
        let total: u32 = self.substeps.iter().sum();
        s += &format!(
            "  substeps: {total} in all, {:.1} per frame\n",
            total as f64 / (h.frames - 1).max(1) as f64
        );
        s
    }

    /// Writes to `<path>.tmp` and renames it into place, so a file at `path` is always complete.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.check_shapes(path)?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io_at(dir))?;
        }
        // Sealed once every handle of the file is dropped: HDF5 closes a file, and writes its
        // last bytes, only when its groups and datasets are gone too.
        crate::atomic::replace_with(
            path,
            |tmp| {
                self.write_to(tmp)?;
                seal(tmp)
            },
            |p, e| io_at(p)(e),
        )
    }

    fn check_shapes(&self, path: &Path) -> Result<()> {
        let h = &self.header;
        let bad = |what: String| {
            Err(DatasetError::Invalid {
                path: path.to_path_buf(),
                what,
            })
        };
        if self.positions.len() != h.frames * h.particles * 3 {
            return bad(format!(
                "positions hold {} values, header says {} frames x {} particles x 3",
                self.positions.len(),
                h.frames,
                h.particles
            ));
        }
        if self.particle_type.len() != h.particles {
            return bad(format!(
                "{} particle types for {} particles",
                self.particle_type.len(),
                h.particles
            ));
        }
        if self.substeps.len() != h.frames {
            return bad(format!(
                "{} substep counts for {} frames",
                self.substeps.len(),
                h.frames
            ));
        }
        Ok(())
    }

    fn write_to(&self, path: &Path) -> Result<()> {
        let h = &self.header;
        let file = hdf5::File::with_options()
            .with_fcpl(|p| p.userblock(USER_BLOCK as u64))
            .create(path)
            .at(path, "create")?;
        write_trajectory(&file, path, "positions", &self.positions, h.frames, h.particles)?;
        let types: Vec<u8> = self.particle_type.iter().map(|m| m.code()).collect();
        write_array(&file, path, "particle_type", &types, &[h.particles])?;
        write_array(&file, path, "substeps", &self.substeps, &[h.frames])?;

        let materials = file.create_group("materials").at(path, "create /materials")?;
        for (m, p) in &self.materials {
            let g = materials.create_group(m.name()).at(path, "create /materials/<name>")?;
            for (name, value) in p.named() {
                write_scalar_attr(&g, path, &name, value)?;
            }
        }

        let obstacles = file.create_group("obstacles").at(path, "create /obstacles")?;
        let k = self.obstacles.len();
        let kinds: Vec<u8> = self.obstacles.iter().map(|o| o.kind.code()).collect();
        let centres: Vec<f32> = self.obstacles.iter().flat_map(|o| o.centre).collect();
        let sizes: Vec<f32> = self.obstacles.iter().flat_map(|o| o.size).collect();
        let rotations: Vec<f32> = self
            .obstacles
            .iter()
            .flat_map(|o| o.rotation.into_iter().flatten())
            .collect();
        write_array(&obstacles, path, "kind", &kinds, &[k])?;
        write_array(&obstacles, path, "centre", &centres, &[k, 3])?;
        write_array(&obstacles, path, "size", &sizes, &[k, 3])?;
        write_array(&obstacles, path, "rotation", &rotations, &[k, 3, 3])?;
        let names: Vec<&str> = ObstacleKind::ALL.iter().map(|k| k.name()).collect();
        write_string_attr(&obstacles, path, "kind_names", &names.join(","))?;

        let grid = file
            .create_group("obstacle_normals")
            .at(path, "create /obstacle_normals")?;
        let c = self.normal_grid.len();
        let cells: Vec<i32> = self.normal_grid.cells.iter().flatten().copied().collect();
        let normals: Vec<f32> = self.normal_grid.normals.iter().flatten().copied().collect();
        write_array(&grid, path, "cells", &cells, &[c, 3])?;
        write_array(&grid, path, "normals", &normals, &[c, 3])?;
        write_scalar_attr(&grid, path, "cell_size", self.normal_grid.cell_size)?;

        let surface = file
            .create_group("obstacle_surface")
            .at(path, "create /obstacle_surface")?;
        let points: Vec<f32> = self.obstacle_surface.iter().flatten().copied().collect();
        write_array(&surface, path, "points", &points, &[self.obstacle_surface.len(), 3])?;

        write_scalar_attr(&file, path, "schema_version", SCHEMA_VERSION)?;
        write_string_attr(&file, path, "split", &h.split)?;
        write_scalar_attr(&file, path, "index", h.index)?;
        write_scalar_attr(&file, path, "seed", h.seed)?;
        write_scalar_attr(&file, path, "dx", h.dx)?;
        write_scalar_attr(&file, path, "frame_dt", h.frame_dt)?;
        write_scalar_attr(&file, path, "gravity", h.gravity)?;
        write_scalar_attr(&file, path, "frames", h.frames as u64)?;
        write_scalar_attr(&file, path, "particles", h.particles as u64)?;
        write_vec_attr(&file, path, "domain_min", &h.domain_min)?;
        write_vec_attr(&file, path, "domain_max", &h.domain_max)?;
        write_string_attr(&file, path, "generator_version", &h.generator_version)?;
        write_string_attr(&file, path, "config", &h.config)?;
        if let Some(cpu) = h.solver_cpu_seconds_per_frame {
            write_scalar_attr(&file, path, "solver_cpu_seconds_per_frame", cpu)?;
        }
        file.close().at(path, "close")
    }

    /// Reads the header only (no positions): cheap, for listings and resumption checks.
    pub fn read_header(path: &Path) -> Result<SceneHeader> {
        let file = open(path)?;
        read_header_of(&file, path)
    }

    pub fn read(path: &Path) -> Result<Scene> {
        let file = open(path)?;
        let header = read_header_of(&file, path)?;
        let (f, n) = (header.frames, header.particles);
        let positions: Vec<f32> = read_array(&file, path, "positions", &[f, n, 3])?;
        check_positions(path, &positions, &header, 0)?;
        read_rest(&file, path, header, positions)
    }
}

/// A scene file opened for reading frames on demand: training reads a few frames a step, not
/// whole trajectories. `scene` holds everything but the positions (`scene.positions` is empty).
pub struct SceneReader {
    pub path: std::path::PathBuf,
    pub scene: Scene,
    positions: hdf5::Dataset,
}

impl SceneReader {
    pub fn open(path: &Path) -> Result<SceneReader> {
        let file = open(path)?;
        let header = read_header_of(&file, path)?;
        let (f, n) = (header.frames, header.particles);
        let positions = file
            .dataset("positions")
            .map_err(|_| invalid(path, "missing dataset /positions".into()))?;
        check_dtype::<f32>(&positions, path, "/positions")?;
        if positions.shape() != [f, n, 3] {
            return Err(invalid(
                path,
                format!("/positions has shape {:?}, expected {:?}", positions.shape(), [f, n, 3]),
            ));
        }
        let scene = read_rest(&file, path, header, Vec::new())?;
        Ok(SceneReader {
            path: path.to_path_buf(),
            scene,
            positions,
        })
    }

    /// Positions of frames `start .. start + count`, frame-major, `count * particles * 3` values.
    pub fn frames(&self, start: usize, count: usize) -> Result<Vec<f32>> {
        let frames = self.scene.header.frames;
        if start + count > frames {
            return Err(invalid(
                &self.path,
                format!("frames {start}..{} asked of a {frames}-frame scene", start + count),
            ));
        }
        let block: ndarray::Array3<f32> = self
            .positions
            .read_slice((start..start + count, .., ..))
            .at(&self.path, "read /positions (is the file truncated?)")?;
        let values: Vec<f32> = block.iter().copied().collect();
        check_positions(&self.path, &values, &self.scene.header, start)?;
        Ok(values)
    }
}

/// Opens a scene file read-only without HDF5's file lock. A scene file is complete once it has
/// been renamed into place, so readers need no lock; and the lock (flock) fails on some cluster
/// filesystems, and here with EAGAIN when a child process inherited the descriptor of a file
/// another thread was writing (HDF5 opens without O_CLOEXEC) and so still held its lock.
fn open(path: &Path) -> Result<hdf5::File> {
    if !path.exists() {
        return Err(invalid(path, "no such scene file".into()));
    }
    verify_seal(path)?;
    let mut options = hdf5::File::with_options();
    options.fapl().file_locking(false);
    options.open(path).map_err(|source| DatasetError::Open {
        path: path.to_path_buf(),
        source,
    })
}

fn read_header_of(file: &hdf5::File, path: &Path) -> Result<SceneHeader> {
    let version: u32 = read_scalar_attr(file, path, "schema_version")?;
    if version != SCHEMA_VERSION {
        return Err(invalid(
            path,
            format!("schema version {version}, this build reads {SCHEMA_VERSION}"),
        ));
    }
    let header = SceneHeader {
        split: read_string_attr(file, path, "split")?,
        index: read_scalar_attr(file, path, "index")?,
        seed: read_scalar_attr(file, path, "seed")?,
        dx: read_scalar_attr(file, path, "dx")?,
        frame_dt: read_scalar_attr(file, path, "frame_dt")?,
        gravity: read_scalar_attr(file, path, "gravity")?,
        frames: read_scalar_attr::<u64>(file, path, "frames")? as usize,
        particles: read_scalar_attr::<u64>(file, path, "particles")? as usize,
        domain_min: read_vec_attr(file, path, "domain_min")?,
        domain_max: read_vec_attr(file, path, "domain_max")?,
        generator_version: read_string_attr(file, path, "generator_version")?,
        config: read_string_attr(file, path, "config")?,
        solver_cpu_seconds_per_frame: file
            .attr("solver_cpu_seconds_per_frame")
            .is_ok()
            .then(|| read_scalar_attr(file, path, "solver_cpu_seconds_per_frame"))
            .transpose()?,
    };
    check_header(&header, path)?;
    Ok(header)
}

/// The header's numbers as the rest of the file and every reader rely on them.
fn check_header(h: &SceneHeader, path: &Path) -> Result<()> {
    let positive = |name: &str, v: f32| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(invalid(
                path,
                format!("attribute {name} must be finite and positive, got {v}"),
            ))
        }
    };
    positive("dx", h.dx)?;
    positive("frame_dt", h.frame_dt)?;
    if !h.gravity.is_finite() {
        return Err(invalid(
            path,
            format!("attribute gravity must be finite, got {}", h.gravity),
        ));
    }
    if h.frames == 0 || h.particles == 0 {
        return Err(invalid(
            path,
            format!(
                "{} frames of {} particles: a scene has at least one of each",
                h.frames, h.particles
            ),
        ));
    }
    let (lo, hi) = (h.domain_min, h.domain_max);
    if (0..3).any(|k| !(lo[k].is_finite() && hi[k].is_finite() && lo[k] < hi[k])) {
        return Err(invalid(
            path,
            format!("domain_min {lo:?} and domain_max {hi:?} are not a box"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::damped_fall_scene;

    #[test]
    fn a_damaged_scene_file_is_refused_before_hdf5_reads_it_and_an_unsealed_one_still_reads() {
        let dir = tempfile::tempdir().unwrap();
        let good = damped_fall_scene(0, 10, 6, "train");
        let path = dir.path().join("s.h5");
        good.write(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(SEAL_MAGIC) && bytes[USER_BLOCK..].starts_with(HDF5_SIGNATURE));
        assert_eq!(Scene::read(&path).unwrap().positions, good.positions);
        // One flipped bit anywhere after the user block, early (superblock), middle, last byte.
        for at in [USER_BLOCK + 3, bytes.len() / 2, bytes.len() - 1] {
            let mut bad = bytes.clone();
            bad[at] ^= 1;
            std::fs::write(&path, &bad).unwrap();
            let err = Scene::read(&path).unwrap_err().to_string();
            assert!(err.contains("s.h5") && err.contains("damaged"), "byte {at}: {err}");
            assert!(SceneReader::open(&path).is_err() && Scene::read_header(&path).is_err());
        }
        // A file without the user block (written before the seal, or by another tool) reads.
        let plain = dir.path().join("plain.h5");
        std::fs::write(&plain, &bytes[USER_BLOCK..]).unwrap();
        assert_eq!(Scene::read(&plain).unwrap().positions, good.positions);
        let mut junk = bytes.clone();
        junk[..4].copy_from_slice(b"junk");
        std::fs::write(&path, &junk).unwrap();
        let err = Scene::read(&path).unwrap_err().to_string();
        assert!(err.contains("not a scene file"), "{err}");
    }

    #[test]
    fn non_finite_or_mistyped_values_are_refused_naming_the_file_the_dataset_and_the_first_bad_entry() {
        let dir = tempfile::tempdir().unwrap();
        let good = damped_fall_scene(0, 10, 6, "train");
        let path = dir.path().join("nan.h5");
        let mut nan = good.clone();
        // Frame 4, particle 7, its y.
        nan.positions[(4 * 10 + 7) * 3 + 1] = f32::NAN;
        nan.write(&path).unwrap();
        let err = Scene::read(&path).unwrap_err().to_string();
        assert!(err.contains("nan.h5") && err.contains("frame 4, particle 7"), "{err}");
        let reader = SceneReader::open(&path).unwrap();
        assert!(reader.frames(0, 4).is_ok(), "the frames before it read");
        assert!(
            reader
                .frames(3, 2)
                .unwrap_err()
                .to_string()
                .contains("frame 4, particle 7")
        );

        // Finite but far outside the domain (issue 43): 1e30 passed `inspect` and the VTK export.
        let mut far = good.clone();
        far.positions[(2 * 10 + 3) * 3] = 1e30;
        let path = dir.path().join("far.h5");
        far.write(&path).unwrap();
        let err = Scene::read(&path).unwrap_err().to_string();
        assert!(
            err.contains("far.h5") && err.contains("frame 2, particle 3") && err.contains("outside"),
            "{err}"
        );
        let reader = SceneReader::open(&path).unwrap();
        assert!(reader.frames(0, 2).is_ok() && reader.frames(1, 3).is_err());

        let mut bad_dx = good.clone();
        bad_dx.header.dx = f32::NAN;
        let path = dir.path().join("dx.h5");
        bad_dx.write(&path).unwrap();
        let err = Scene::read_header(&path).unwrap_err().to_string();
        assert!(err.contains("dx.h5") && err.contains("attribute dx"), "{err}");

        // Positions written as int32 by another tool: HDF5 would convert them on reading.
        let path = dir.path().join("int.h5");
        good.write(&path).unwrap();
        let file = hdf5::File::open_rw(&path).unwrap();
        file.unlink("positions").unwrap();
        let ints = vec![0i32; 6 * 10 * 3];
        file.new_dataset::<i32>()
            .shape([6, 10, 3])
            .create("positions")
            .unwrap()
            .write_raw(&ints)
            .unwrap();
        drop(file);
        seal(&path).unwrap();
        let err = Scene::read(&path).unwrap_err().to_string();
        assert!(err.contains("int.h5") && err.contains("/positions holds"), "{err}");
        let err = SceneReader::open(&path).err().expect("refused").to_string();
        assert!(err.contains("/positions holds"), "{err}");
    }
}
