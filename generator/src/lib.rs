//! Makes the dataset: samples scenes (obstacles, particle groups), builds the obstacle-normal
//! grid, and drives the Taichi MLS-MPM solver through an embedded Python. The only crate that
//! touches Python.

pub mod bench;
pub mod dam_break;
pub mod driver;
pub mod error;
pub mod export_gns;
pub mod footprint;
pub mod generate;
pub mod geometry;
pub mod granular;
mod interpreter;
pub mod physics;
pub mod physics_checks;
pub mod pool;
pub mod sampler;
pub mod shapes;
pub mod surface;
pub mod taichi_elements;
pub mod twin;
pub mod worker;
