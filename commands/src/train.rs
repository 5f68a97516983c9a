//! `harness train`'s flags.

use std::ffi::OsString;
use std::path::PathBuf;

use crate::Compute;

#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct TrainArgs {
    /// Model config
    #[arg(long, default_value = "configs/model/hgn.toml")]
    pub config: PathBuf,
    /// Training budget: steps, learning rates, evaluation cadence
    #[arg(long, default_value = "configs/train/quick.toml")]
    pub budget: PathBuf,
    /// Dataset folder (with manifest.json)
    #[arg(long, default_value = "data/quick")]
    pub dataset: PathBuf,
    /// Run folder [default: results/runs/<dataset name>/<model name>]
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub compute: Compute,
    /// Stop (with a checkpoint) after this many steps in this session (at least 1)
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub stop_after: Option<u64>,
}

impl TrainArgs {
    pub const SUBCOMMAND: &'static str = "train";

    /// The subcommand and its flags, as `harness` parses them back.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec![Self::SUBCOMMAND.into()];
        for (flag, path) in [
            ("--config", &self.config),
            ("--budget", &self.budget),
            ("--dataset", &self.dataset),
        ] {
            args.extend([flag.into(), path.clone().into()]);
        }
        if let Some(out) = &self.out {
            args.extend(["--out".into(), out.clone().into()]);
        }
        args.extend(self.compute.to_args());
        if let Some(n) = self.stop_after {
            args.extend(["--stop-after".into(), n.to_string().into()]);
        }
        args
    }

    /// The run folder: `--out`, or `results/runs/<dataset name>/<model name>`.
    pub fn run_dir(&self, dataset_name: &str, model_name: &str) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results/runs").join(dataset_name).join(model_name))
    }
}
