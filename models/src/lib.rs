//! The learned simulators of hgbench: features (paper section 3.1), the sparse hierarchical
//! grid and HGN (3.2), the GNS baseline with a cell-list radius graph, and rollout (Algorithm
//! 1); their training (3.3) is the `train` crate. Graphs and features are built in plain Rust; networks run on tch.

pub mod baselines;
pub mod checkpoint;
pub mod config;
pub mod contact;
pub mod fcn;
pub mod features;
pub mod ghost;
pub mod gns;
pub mod grid;
pub mod hgn;
pub mod memory;
pub mod metrics;
pub mod neighbours;
pub mod profile;
pub mod rollout;
pub mod runtime;
pub mod simulator;
pub mod sleep;
pub mod trajectory;

pub use config::{Architecture, ModelConfig, NetworkConfig, ObstacleInput, Precision, Walls};
pub use features::{History, Normaliser, SceneStatics};
pub use gns::{GnsConfig, GnsObstacles};
pub use hgn::HgnConfig;
pub use simulator::LearnedSimulator;
pub use tch::Device;
