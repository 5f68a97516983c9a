//! What one dataset worker will hold, from the config alone, so a config whose keys are each in
//! range but whose product is not is refused before any allocation (issue 43): the solver's
//! fixed-capacity fields (`python/hgbench_mpm.py`, `MPMSolver.__init__`), its grid, and the
//! scene's frames.

use dataset::config::DatasetConfig;
use dataset::resources::gib;

use crate::driver::MIN_CAPACITY;

/// Per particle slot of the solver's capacity: x, v (3 f32 each), C, F, stress (9 f32 each),
/// Jp, material, sep_next (4 bytes each), sep_shift (3 f32).
const PARTICLE_SLOT_BYTES: f64 = (3 + 3 + 9 + 9 + 9 + 1 + 1 + 1 + 3) as f64 * 4.0;
/// Per grid node: `grid` (5 f32) and `touched` (3 i32).
const NODE_BYTES: f64 = (5 + 3) as f64 * 4.0;
/// The solver's grid padding on each side (`PAD` in hgbench_mpm.py).
const PAD: u64 = 3;
/// Python, Taichi and its LLVM compiling the kernels: a 1k-particle scene peaked at 0.96 GB
/// resident with a cold kernel cache; 1.25 GiB leaves a margin (docs/resources.md).
const BASE_BYTES: f64 = 1.25 * (1u64 << 30) as f64;

/// The largest scene a config can make and what a worker holds to simulate it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Upper bound on one scene's particles: every group a full cube, at most the whole domain.
    pub particles: u64,
    /// The solver's field capacity for them (a power of two, at least `MIN_CAPACITY`).
    pub capacity: u64,
    pub particle_fields: f64,
    pub grid: f64,
    /// The stored frames, plus the two copies of one frame on its way out.
    pub frames: f64,
    pub base: f64,
}

impl Footprint {
    pub fn of(config: &DatasetConfig) -> Footprint {
        let s = &config.scene;
        let res = config.solver.grid_resolution as u64;
        let per_axis = (s.particles_per_cell as f64).cbrt().round();
        let spacing = config.solver.dx() as f64 / per_axis;
        let side = (s.group_size as f64 / spacing).round() as u64;
        let domain = (res * per_axis as u64).pow(3);
        let particles = (s.groups as u64).saturating_mul(side.pow(3)).min(domain);
        let capacity = particles.next_power_of_two().max(MIN_CAPACITY as u64);
        let nodes = (res + 2 * PAD + 1).pow(3) as f64;
        let separation_cells = (2 * res + 3).pow(3) as f64;
        Footprint {
            particles,
            capacity,
            particle_fields: capacity as f64 * PARTICLE_SLOT_BYTES,
            grid: nodes * NODE_BYTES + separation_cells * 4.0,
            frames: (config.frames as f64 + 2.0) * particles as f64 * 12.0,
            base: BASE_BYTES,
        }
    }

    /// Bytes one worker holds at its peak.
    pub fn bytes(&self) -> f64 {
        self.particle_fields + self.grid + self.frames + self.base
    }

    /// Refuses `jobs` workers of this footprint above `limit_gib`, naming the keys whose
    /// product makes the size and each part of the estimate.
    pub fn check(&self, config: &DatasetConfig, jobs: usize, limit_gib: f64) -> Result<(), String> {
        let need = gib(self.bytes()) * jobs as f64;
        if need <= limit_gib {
            return Ok(());
        }
        let s = &config.scene;
        Err(format!(
            "a scene may hold up to {:.3e} particles (scene.groups = {} x a cube of scene.group_size = {} \
             at solver.grid_resolution = {} and scene.particles_per_cell = {}) over frames = {}: \
             a worker needs about {:.1} GiB (particle fields {:.1}, grid {:.1}, frames {:.1}, Python and Taichi {:.1}), \
             x {jobs} jobs = {need:.1} GiB, more than the {limit_gib:.1} GiB allowed; \
             lower those keys, --jobs, or raise --max-memory-gib",
            self.particles as f64,
            s.groups,
            s.group_size,
            config.solver.grid_resolution,
            s.particles_per_cell,
            config.frames,
            gib(self.bytes()),
            gib(self.particle_fields),
            gib(self.grid),
            gib(self.frames),
            gib(self.base),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(extra: &str) -> DatasetConfig {
        DatasetConfig::parse(&format!(
            "name = \"t\"\nseed = 1\nframes = 100\n[splits]\ntrain = 1\nvalid = 0\ntest = 0\n{extra}"
        ))
        .unwrap()
    }

    /// The case: one group of side 0.9 at 512 cells and 64 particles a cell is
    /// (0.9 * 512 * 4)^3 = 6.3e9 particles.
    #[test]
    fn the_reported_config_is_counted_and_refused_by_its_keys() {
        let c =
            config("[scene]\ngroups = 1\ngroup_size = 0.9\nparticles_per_cell = 64\n[solver]\ngrid_resolution = 512\n");
        let f = Footprint::of(&c);
        let expected = (0.9f64 * 512.0 * 4.0).round().powi(3);
        assert_eq!(f.particles as f64, expected);
        let err = f.check(&c, 1, 1000.0).unwrap_err();
        for key in [
            "scene.groups",
            "scene.group_size",
            "solver.grid_resolution",
            "scene.particles_per_cell",
            "frames",
        ] {
            assert!(err.contains(key), "{err}");
        }
    }

    /// Groups cannot overlap, so no config holds more particles than the filled domain.
    #[test]
    fn many_large_groups_are_bounded_by_the_domain() {
        let c = config("[scene]\ngroups = 1000\ngroup_size = 0.9\n[solver]\ngrid_resolution = 64\n");
        assert_eq!(Footprint::of(&c).particles, 128u64.pow(3));
    }

    /// The quick config's scenes (4 groups of 0.08 at 64 cells, 8 a cell) fit any laptop.
    #[test]
    fn the_default_scene_is_small() {
        let f = Footprint::of(&config(""));
        assert_eq!(f.particles, 4 * 10u64.pow(3));
        assert_eq!(f.capacity, MIN_CAPACITY as u64);
        assert!(f.check(&config(""), 2, 4.0).is_ok(), "{f:?}");
    }
}
