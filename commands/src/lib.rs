//! The flags of every command the study runs as a child process, and their write-back: one
//! definition that `harness` parses and the parent (the study, the dataset pool, the model
//! benchmark) writes, so the two cannot drift apart. Flags only: what each command does lives in
//! the crate that does it.

mod compute;
mod generation;
mod physics;
mod predictability;
mod probe;
mod replay;
mod train;

pub use compute::Compute;
pub use generation::{DatasetArgs, Shard, WorkerArgs};
pub use physics::{PhysicsArgs, PhysicsCheck};
pub use predictability::PredictabilityArgs;
pub use probe::ProbeArgs;
pub use replay::{ReplayArgs, SolverTiming};
pub use train::TrainArgs;

/// The machine's cores: the default for threads and worker processes.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A split's name as a flag takes it.
pub fn parse_split(s: &str) -> Result<dataset::Split, String> {
    dataset::Split::parse(s).ok_or_else(|| format!("{s:?} is none of train, valid, test"))
}
