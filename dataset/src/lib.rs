//! The on-disk schema of hgbench, shared by the generator (which writes it) and the models and
//! evaluation (which read it): one HDF5 file per scene, a JSON manifest per dataset, and the
//! dataset config each was made from (`config`), with the atomic writes every crate uses.
//! See `docs/dataset.md`, "Dataset files", for the layout as h5py sees it.

pub mod atomic;
pub mod config;
pub mod config_file;
pub mod error;
pub mod export;
pub mod lock;
pub mod manifest;
pub mod material;
pub mod normal_grid;
pub mod obstacle;
pub mod resources;
pub mod scene;
pub mod stats;
pub mod stride;
pub mod synthetic;
pub mod vtk;

pub use error::{DatasetError, Result};
pub use manifest::{Manifest, Split};
pub use material::{Material, MaterialParams};
pub use normal_grid::NormalGrid;
pub use obstacle::{ObstacleKind, ObstacleRecord};
pub use scene::{Scene, SceneHeader, SceneReader};
pub use stats::{ComponentStats, NormalisationStats};

/// Bumped whenever the layout of a scene file or the manifest changes.
pub const SCHEMA_VERSION: u32 = 3;

/// Flat `[x0, y0, z0, x1, ...]` values (how HDF5 and tensors hold them) as rows of three.
pub fn triples<T: Copy>(flat: &[T]) -> Vec<[T; 3]> {
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}
