//! `harness bench-probe`'s flags.

use std::ffi::OsString;
use std::path::PathBuf;

use crate::Compute;

/// `harness bench-probe`'s flags: one model timed on one dataset in a process of its own (so
/// its peak memory is its own), parsed by the binary and written by the model benchmark.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct ProbeArgs {
    #[arg(long)]
    pub model: PathBuf,
    #[arg(long)]
    pub dataset: PathBuf,
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub scenes: usize,
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub stride: usize,
    #[arg(long)]
    pub seconds_per_phase: f64,
    /// The probe's result (JSON)
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub compute: Compute,
}

impl ProbeArgs {
    pub const SUBCOMMAND: &'static str = "bench-probe";

    /// The subcommand and its flags, as `harness` parses them back.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec![Self::SUBCOMMAND.into()];
        args.extend(["--model".into(), self.model.clone().into()]);
        args.extend(["--dataset".into(), self.dataset.clone().into()]);
        args.extend(["--scenes".into(), self.scenes.to_string().into()]);
        args.extend(["--stride".into(), self.stride.to_string().into()]);
        args.extend(["--seconds-per-phase".into(), self.seconds_per_phase.to_string().into()]);
        args.extend(["--out".into(), self.out.clone().into()]);
        args.extend(self.compute.to_args());
        args
    }
}
