//! `harness mpm-replay`'s flags and the timings it writes: the solver timed on stored scenes in a
//! process of its own, so the study that compares it with the models links no Python.

use std::ffi::OsString;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct ReplayArgs {
    /// Scene files, replayed in order
    #[arg(long = "scene", required = true)]
    pub scenes: Vec<PathBuf>,
    /// Only the first N frames of each [default: all]
    #[arg(long)]
    pub frames: Option<usize>,
    /// The timings, one per scene (JSON)
    #[arg(long)]
    pub out: PathBuf,
}

impl ReplayArgs {
    pub const SUBCOMMAND: &'static str = "mpm-replay";

    /// The subcommand and its flags, as `harness` parses them back.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec![Self::SUBCOMMAND.into()];
        for s in &self.scenes {
            args.extend(["--scene".into(), s.clone().into()]);
        }
        if let Some(f) = self.frames {
            args.extend(["--frames".into(), f.to_string().into()]);
        }
        args.extend(["--out".into(), self.out.clone().into()]);
        args
    }
}

/// The solver's cost on a stored scene, measured in this process (on this host, now), not read
/// from the file's header (written where and when the data was made).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolverTiming {
    /// Per frame, over every frame after the first, whose interval holds the kernels'
    /// compilation (or their load from the cache) in a fresh process. CPU: all of this
    /// process's threads (the solver runs on one).
    pub cpu_seconds_per_frame: f64,
    pub wall_seconds_per_frame: f64,
    pub frames_timed: usize,
    /// Whether the replay reproduced the stored frames bit for bit (it does on the CPU family
    /// and code that made them): the time is that of the scene itself.
    pub reproduced: bool,
}
