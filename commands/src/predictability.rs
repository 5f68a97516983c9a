//! `harness predictability`'s flags.

use std::ffi::OsString;
use std::path::PathBuf;

use clap::builder::RangedU64ValueParser;
use dataset::Split;

/// `harness predictability`'s flags, parsed by the binary and written by the study's stage
/// (which runs it as a child process: the solver's Python stays out of the study).
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct PredictabilityArgs {
    /// Dataset folder (with manifest.json) whose scenes this generator made
    #[arg(long, default_value = "data/quick")]
    pub dataset: PathBuf,
    /// train, valid or test
    #[arg(long, default_value = "valid", value_parser = crate::parse_split)]
    pub split: Split,
    /// The first N scenes of the split
    #[arg(long, default_value_t = 5, value_parser = RangedU64ValueParser::<usize>::new().range(1..))]
    pub scenes: usize,
    /// Initial displacements of every particle (m), comma-separated, each in [0, dx]: 0 is the
    /// solver's reproduction of the file
    #[arg(long, value_delimiter = ',', default_value = "0,1e-5,1e-4,1e-3")]
    pub displacements: Vec<f64>,
    /// Seed of the displacements' directions
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Frames before the first scored one: a model's history plus one (the shipped models': 6)
    #[arg(long, default_value_t = 6, value_parser = RangedU64ValueParser::<usize>::new().range(1..))]
    pub given: usize,
    /// Where predictability-<dataset>-<split>.{json,md} go (and are resumed from)
    #[arg(long, default_value = "results/predictability")]
    pub out: PathBuf,
}

impl PredictabilityArgs {
    pub const SUBCOMMAND: &'static str = "predictability";

    /// The subcommand and its flags, as `harness` parses them back.
    pub fn to_args(&self) -> Vec<OsString> {
        let displacements: Vec<String> = self.displacements.iter().map(|d| d.to_string()).collect();
        vec![
            Self::SUBCOMMAND.into(),
            "--dataset".into(),
            self.dataset.clone().into(),
            "--split".into(),
            self.split.name().into(),
            "--scenes".into(),
            self.scenes.to_string().into(),
            "--displacements".into(),
            displacements.join(",").into(),
            "--seed".into(),
            self.seed.to_string().into(),
            "--given".into(),
            self.given.to_string().into(),
            "--out".into(),
            self.out.clone().into(),
        ]
    }

    /// The record this command writes for the dataset named `dataset` (its manifest's name).
    pub fn results(&self, dataset: &str) -> PathBuf {
        self.out
            .join(format!("predictability-{dataset}-{}.json", self.split.name()))
    }

    /// Refuses a displacement that is negative, not finite or beyond a cell (`dx`): a start
    /// moved by more than a cell is another scene, not an error in this one.
    pub fn check(&self, dx: f64) -> anyhow::Result<()> {
        for &d in &self.displacements {
            anyhow::ensure!(
                d.is_finite() && (0.0..=dx).contains(&d),
                "--displacements: {d} m is outside [0, dx = {dx} m]: a start moved by more than a cell is another scene"
            );
        }
        Ok(())
    }
}
