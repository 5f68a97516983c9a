//! `harness train`'s flags: parsed by the binary, written back by the study, which runs it as
//! a child process (one definition, so the two cannot drift apart), and the line it ends with.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use crate::config::ModelConfig;
use crate::runtime::Compute;
use crate::train::TrainOutcome;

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
    pub fn run_dir(&self, dataset_name: &str, model: &ModelConfig) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results/runs").join(dataset_name).join(&model.name))
    }
}

impl TrainOutcome {
    /// How the run ended, in one line: step, speed, best validation error, folder.
    pub fn summary(&self, run_dir: &Path) -> String {
        let s = &self.state;
        let what = if self.finished {
            "finished"
        } else if self.interrupted {
            "interrupted"
        } else {
            "stopped"
        };
        let mut line = String::new();
        if let Some(m) = &self.memory {
            line += &format!(
                "training memory: about {:.2} GiB per step (measured at {} sizes)\n",
                m.predicted_gib(),
                m.measured.len()
            );
        }
        line += &format!(
            "{what} at step {} ({:.1} steps/s); best validation one-step MSE {} at step {}; {}",
            s.step,
            s.step as f64 / s.train_seconds.max(1e-9),
            s.best_valid.map_or("-".into(), |v| format!("{v:.4e}")),
            s.best_step.map_or("-".into(), |v| v.to_string()),
            run_dir.display()
        );
        line
    }
}
