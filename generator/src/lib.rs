//! Makes the dataset: samples scenes (obstacles, particle groups), builds the obstacle-normal
//! grid, and drives the Taichi MLS-MPM solver through an embedded Python. The only crate that
//! touches Python.

pub mod config;
pub mod geometry;
pub mod sampler;
pub mod shapes;
pub mod surface;

pub use config::{DatasetConfig, SceneId};
pub mod bench;
pub mod driver;
pub mod generate;
pub mod physics;
pub mod pool;
pub mod worker;
