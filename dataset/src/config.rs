//! The dataset config (`configs/dataset/*.toml`). Unknown keys are errors: a typo must never
//! silently fall back to a default.

use std::path::{Path, PathBuf};

use crate::config_file::{self, ConfigError, ConfigFile, in_range, positive_up_to};
use crate::{Material, MaterialParams, Split};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Names the output folder (`data/<name>` by default).
    pub name: String,
    pub seed: u64,
    /// Stored frames per scene, the initial state included.
    pub frames: usize,
    pub splits: Splits,
    #[serde(default)]
    pub scene: SceneConfig,
    #[serde(default)]
    pub solver: SolverConfig,
    #[serde(default)]
    pub materials: Materials,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Splits {
    pub train: u32,
    pub valid: u32,
    pub test: u32,
    /// The test split's own seed: a held-out set drawn after the recipes were chosen on the
    /// others, whose scenes no earlier choice can have seen. Absent: the dataset's `seed`
    /// (left out of a written config then, so the folders made before the key stay theirs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_seed: Option<u64>,
}

impl Splits {
    pub fn count(&self, split: Split) -> u32 {
        match split {
            Split::Train => self.train,
            Split::Valid => self.valid,
            Split::Test => self.test,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Obstacles per scene (0 for the no-obstacle datasets).
    pub obstacles: usize,
    /// Smallest and largest extent of an obstacle along each of its axes.
    pub obstacle_size: [f32; 2],
    pub groups: usize,
    /// Side of a cube group, diameter of a sphere group.
    pub group_size: f32,
    /// "random" (the paper's: each group a cube or a sphere at random), "cube" or "sphere":
    /// with one shape every scene has the same particle count, as LagrangeBench's batching
    /// needs (the random draw is made either way, so the rest of a scene does not change).
    /// Left out of a written config when random, so a derived config (the study writes its
    /// datasets' configs) reads as it did before the key, and the folders made from it stay its.
    #[serde(skip_serializing_if = "GroupShapes::is_random")]
    pub group_shape: GroupShapes,
    /// Particles per MPM cell (8 = a lattice of spacing dx / 2).
    pub particles_per_cell: u32,
    /// Jitter of each particle off its lattice site, as a fraction of the lattice spacing.
    pub jitter: f32,
    /// Largest initial speed of a group along each axis (m/s); 0 starts every group at rest.
    pub initial_speed: f32,
    /// Clearance between obstacles, groups and walls, in MPM cells.
    pub clearance_cells: f32,
    /// Placement tries per obstacle or group before a scene is called impossible.
    pub max_tries: u32,
}

/// Which shapes a scene's particle groups take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GroupShapes {
    #[default]
    Random,
    Cube,
    Sphere,
}

impl GroupShapes {
    fn is_random(&self) -> bool {
        *self == GroupShapes::Random
    }
}

impl SceneConfig {
    fn validate(&self) -> Result<(), String> {
        in_range("scene.obstacles", self.obstacles, 0, 100)?;
        let [lo, hi] = self.obstacle_size;
        if !(lo > 0.0 && lo <= hi && hi < 1.0) {
            return Err(format!(
                "scene.obstacle_size must be [min, max] with 0 < min <= max < 1, got {:?}",
                self.obstacle_size
            ));
        }
        in_range("scene.groups", self.groups, 1, 1000)?;
        if !(self.group_size > 0.0 && self.group_size < 1.0) {
            return Err(format!("scene.group_size must be in (0, 1), got {}", self.group_size));
        }
        if ![1, 8, 27, 64].contains(&self.particles_per_cell) {
            return Err(format!(
                "scene.particles_per_cell must be a cube (1, 8, 27, 64), got {}",
                self.particles_per_cell
            ));
        }
        if !(self.jitter >= 0.0 && self.jitter < 0.5) {
            return Err(format!("scene.jitter must be in [0, 0.5), got {}", self.jitter));
        }
        in_range("scene.initial_speed", self.initial_speed, 0.0, 100.0)?;
        in_range("scene.clearance_cells", self.clearance_cells, 0.0, 64.0)?;
        in_range("scene.max_tries", self.max_tries, 1, 1_000_000)
    }
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            obstacles: 5,
            obstacle_size: [0.1, 0.5],
            groups: 4,
            group_size: 0.08,
            group_shape: GroupShapes::Random,
            particles_per_cell: 8,
            jitter: 0.25,
            initial_speed: 0.0,
            clearance_cells: 1.0,
            max_tries: 2000,
        }
    }
}

/// The largest CFL number a config may ask for: explicit MPM is unstable past 1 (a wave crosses
/// more than a cell a substep); values up to 4 are for finding where, not for data.
pub const MAX_CFL: f64 = 4.0;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    /// MPM cells per unit length: dx = 1 / grid_resolution.
    pub grid_resolution: u32,
    pub frame_dt: f32,
    /// Substep size as a fraction of dx / (max particle speed + max material wave speed).
    /// Default 0.5: an isolated particle's pressure mode is stable only below 1/sqrt(3) =
    /// 0.577 (generator/tests/stability.rs derives it); 0.6 turned one water particle resting
    /// near the floor into NaN within 2 frames. Accepted up to `MAX_CFL`, past every stable
    /// value, so that the study's speed/accuracy sweep can find where scenes fail.
    pub cfl: f32,
    /// A frame that would need more substeps than this has blown up.
    pub max_substeps: u32,
    pub gravity: f32,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            grid_resolution: 64,
            frame_dt: 1.0 / 60.0,
            cfl: 0.5,
            max_substeps: 4000,
            gravity: 9.8,
        }
    }
}

impl SolverConfig {
    pub fn dx(&self) -> f32 {
        1.0 / self.grid_resolution as f32
    }

    fn validate(&self) -> Result<(), String> {
        // 512^3 nodes of 16 bytes: 2 GiB of grid per worker.
        in_range("solver.grid_resolution", self.grid_resolution, 8, 512)?;
        positive_up_to("solver.frame_dt", self.frame_dt as f64, 1.0)?;
        positive_up_to("solver.cfl", self.cfl as f64, MAX_CFL)?;
        in_range("solver.max_substeps", self.max_substeps, 1, 1_000_000)?;
        in_range("solver.gravity", self.gravity, -100.0, 100.0)
    }
}

/// Material parameters; `docs/solver.md` (its materials table) gives their sources.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Materials {
    pub water: MaterialParams,
    pub sand: MaterialParams,
    pub snow: MaterialParams,
}

impl Default for Materials {
    fn default() -> Self {
        let base = MaterialParams::default();
        Materials {
            // Bulk modulus K = E / (3 (1 - 2 nu)) = 1e5 Pa: sound speed 10 m/s, weakly compressible.
            water: MaterialParams {
                density: 1000.0,
                youngs_modulus: 1.8e5,
                poisson_ratio: 0.2,
                ..base
            },
            // Klar et al. 2016.
            sand: MaterialParams {
                density: 2200.0,
                youngs_modulus: 3.537e5,
                poisson_ratio: 0.3,
                friction_angle_deg: 30.0,
                ..base
            },
            // Stomakhin et al. 2013, the reference snow. Its boundary friction is our choice (the
            // paper's colliders are sticky or frictional per scene): 0.3, between snow on
            // snow and snow on a rough surface; water's and sand's follow their friction angle.
            snow: MaterialParams {
                density: 400.0,
                youngs_modulus: 1.4e5,
                poisson_ratio: 0.2,
                critical_compression: 2.5e-2,
                critical_stretch: 7.5e-3,
                hardening: 10.0,
                boundary_friction: Some(0.3),
                ..base
            },
        }
    }
}

impl Materials {
    /// One material's parameters.
    pub fn of(&self, material: Material) -> &MaterialParams {
        match material {
            Material::Water => &self.water,
            Material::Sand => &self.sand,
            Material::Snow => &self.snow,
        }
    }

    /// Each material with its parameters, in `Material::ALL`'s order.
    pub fn each(&self) -> [(Material, &MaterialParams); 3] {
        Material::ALL.map(|m| (m, self.of(m)))
    }

    /// Each material's parameters where the solver's formulas are defined: the Lame parameters
    /// mu = E / (2 (1 + nu)) and lambda = E nu / ((1 + nu) (1 - 2 nu)) need -1 < nu < 0.5, the
    /// wave speed sqrt((lambda + 2 mu) / rho) a positive density and modulus.
    fn validate(&self) -> Result<(), String> {
        for (m, p) in self.each() {
            let key = |field: &str| format!("materials.{}.{field}", m.name());
            positive_up_to(&key("density"), p.density, 1e5)?;
            positive_up_to(&key("youngs_modulus"), p.youngs_modulus, 1e12)?;
            if !(p.poisson_ratio > -1.0 && p.poisson_ratio < 0.5) {
                return Err(format!(
                    "{} must be in (-1, 0.5), got {}",
                    key("poisson_ratio"),
                    p.poisson_ratio
                ));
            }
            if !(p.friction_angle_deg >= 0.0 && p.friction_angle_deg < 90.0) {
                let v = p.friction_angle_deg;
                return Err(format!("{} must be in [0, 90), got {v}", key("friction_angle_deg")));
            }
            in_range(&key("critical_compression"), p.critical_compression, 0.0, 1.0)?;
            in_range(&key("critical_stretch"), p.critical_stretch, 0.0, 1.0)?;
            in_range(&key("hardening"), p.hardening, 0.0, 100.0)?;
        }
        self.check_friction()
    }

    /// A boundary friction coefficient must be a finite number >= 0 (the solver's Coulomb law
    /// scales the tangential velocity by 1 - mu |v_n| / |v_t|: a negative mu would accelerate it).
    fn check_friction(&self) -> Result<(), String> {
        for (m, p) in self.each() {
            let mu = p.boundary_friction();
            if !(mu.is_finite() && mu >= 0.0) {
                return Err(format!(
                    "materials.{}.boundary_friction must be finite and >= 0, got {mu}",
                    m.name()
                ));
            }
        }
        Ok(())
    }
}

impl ConfigFile for DatasetConfig {
    fn check(&self) -> Result<(), String> {
        self.validate()
    }
}

impl DatasetConfig {
    /// The config and its text (stored verbatim in every scene file).
    pub fn load(path: &Path) -> Result<(DatasetConfig, String), ConfigError> {
        Self::load_with_text(path)
    }

    pub fn parse(text: &str) -> Result<DatasetConfig, String> {
        config_file::parse(text)
    }

    /// Every value range-checked before any work starts: finite, positive where it must be,
    /// below bounds a machine can hold, and material parameters for which the solver's
    /// formulas are defined. Each message names the key, the allowed range and the value.
    pub fn validate(&self) -> Result<(), String> {
        // A scene is frames x particles x 12 bytes in the worker: 10k frames of the paper's
        // ~3.6k particles is 0.4 GB.
        in_range("frames", self.frames, 2, 10_000)?;
        for split in Split::ALL {
            in_range(
                &format!("splits.{}", split.name()),
                self.splits.count(split),
                0,
                100_000,
            )?;
        }
        if self.total_scenes() == 0 {
            return Err("splits: at least one scene in train, valid or test".into());
        }
        self.scene.validate()?;
        self.solver.validate()?;
        self.materials.validate()
    }

    /// The seed a split's scenes are drawn from (`Splits::test_seed`).
    pub fn scene_seed(&self, split: Split) -> u64 {
        match (split, self.splits.test_seed) {
            (Split::Test, Some(seed)) => seed,
            _ => self.seed,
        }
    }

    pub fn total_scenes(&self) -> u32 {
        self.splits.train + self.splits.valid + self.splits.test
    }

    /// Every scene of the dataset in a fixed order: train, valid, test.
    pub fn scene_ids(&self) -> Vec<SceneId> {
        Split::ALL
            .into_iter()
            .flat_map(|split| (0..self.splits.count(split)).map(move |index| SceneId { split, index }))
            .collect()
    }
}

/// Which scene: its split and its index in that split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SceneId {
    pub split: Split,
    pub index: u32,
}

impl SceneId {
    /// The scene's own random stream number: scenes of different splits never share one.
    pub fn stream(&self) -> u64 {
        ((self.split as u64) << 32) | self.index as u64
    }

    pub fn relative_path(&self) -> PathBuf {
        self.split.scene_path(self.index)
    }
}

impl std::fmt::Display for SceneId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.split.name(), self.index)
    }
}

impl std::str::FromStr for SceneId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (split, index) = s
            .split_once('/')
            .ok_or_else(|| format!("scene id {s:?} is not <split>/<index>"))?;
        let split = Split::parse(split).ok_or_else(|| format!("unknown split {split:?} in {s:?}"))?;
        let index = index.parse().map_err(|_| format!("bad scene index in {s:?}"))?;
        Ok(SceneId { split, index })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "name = \"t\"\nseed = 1\nframes = 10\n[splits]\ntrain = 2\nvalid = 1\ntest = 1\n";

    #[test]
    fn minimal_config_takes_the_paper_defaults() {
        let c = DatasetConfig::parse(MINIMAL).unwrap();
        assert_eq!(c.scene.obstacles, 5);
        assert_eq!(c.solver.grid_resolution, 64);
        assert_eq!(c.scene_ids().len(), 4);
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let text = format!("{MINIMAL}[scene]\nobstacels = 3\n");
        let err = DatasetConfig::parse(&text).unwrap_err();
        assert!(err.contains("obstacels"), "{err}");
        assert!(err.contains("line 9"), "{err}");
    }

    #[test]
    fn boundary_friction_follows_the_friction_angle_unless_set_and_must_not_be_negative() {
        let c = DatasetConfig::parse(MINIMAL).unwrap();
        assert_eq!(c.materials.water.boundary_friction(), 0.0);
        assert!((c.materials.sand.boundary_friction() - 30f64.to_radians().tan()).abs() < 1e-12);
        let sand = "[materials.sand]\ndensity = 2200.0\nyoungs_modulus = 3.5e5\npoisson_ratio = 0.3\nfriction_angle_deg = 30.0\n";
        let set = DatasetConfig::parse(&format!("{MINIMAL}{sand}boundary_friction = 0.1\n")).unwrap();
        assert_eq!(set.materials.sand.boundary_friction(), 0.1);
        let bad = DatasetConfig::parse(&format!("{MINIMAL}{sand}boundary_friction = -0.1\n")).unwrap();
        let err = bad.validate().unwrap_err();
        assert!(err.contains("materials.sand.boundary_friction"), "{err}");
    }

    #[test]
    fn values_the_solver_cannot_take_are_refused_naming_the_key() {
        // (text appended or replaced, key the message must name)
        let water = "[materials.water]\ndensity = 1000.0\nyoungs_modulus = 1.8e5\n";
        let cases = [
            (
                MINIMAL.replace("frames = 10", "frames = 1000000000"),
                "frames must be in [2, 10000]",
            ),
            (
                MINIMAL.replace("train = 2\nvalid = 1\ntest = 1", "train = 0\nvalid = 0\ntest = 0"),
                "splits",
            ),
            (
                format!("{MINIMAL}[scene]\nclearance_cells = nan\n"),
                "scene.clearance_cells",
            ),
            (
                format!("{MINIMAL}[scene]\ninitial_speed = nan\n"),
                "scene.initial_speed",
            ),
            (format!("{MINIMAL}[scene]\nobstacles = 1000000000\n"), "scene.obstacles"),
            (
                format!("{MINIMAL}[solver]\ngrid_resolution = 10000\n"),
                "solver.grid_resolution",
            ),
            (format!("{MINIMAL}[solver]\nframe_dt = inf\n"), "solver.frame_dt"),
            (format!("{MINIMAL}[solver]\ncfl = 4.5\n"), "solver.cfl"),
            (
                format!("{MINIMAL}{water}poisson_ratio = 0.5\n"),
                "materials.water.poisson_ratio",
            ),
            (
                format!("{MINIMAL}{water}poisson_ratio = 0.2\n").replace("1000.0", "0.0"),
                "materials.water.density",
            ),
            (
                format!("{MINIMAL}{water}poisson_ratio = 0.2\n").replace("1.8e5", "-1.0"),
                "materials.water.youngs_modulus",
            ),
        ];
        for (text, expected) in cases {
            let err = DatasetConfig::parse(&text).and_then(|c| c.validate()).unwrap_err();
            assert!(err.contains(expected), "{text}\n{err}");
        }
        for name in ["quick", "quick-no-obstacles", "paper", "paper-no-obstacles"] {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../configs/dataset/{name}.toml"));
            DatasetConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn wrong_type_is_an_error() {
        let err = DatasetConfig::parse(&MINIMAL.replace("frames = 10", "frames = \"ten\"")).unwrap_err();
        assert!(err.contains("frames") || err.contains("line 3"), "{err}");
    }

    #[test]
    fn scene_ids_round_trip_through_text() {
        let id: SceneId = "valid/7".parse().unwrap();
        assert_eq!(
            id,
            SceneId {
                split: Split::Valid,
                index: 7
            }
        );
        assert_eq!(id.to_string(), "valid/7");
        assert!("nope/1".parse::<SceneId>().is_err());
    }
}
