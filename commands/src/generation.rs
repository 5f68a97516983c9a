//! `harness dataset` and its workers' flags.

use std::ffi::OsString;
use std::path::PathBuf;

/// One of `count` disjoint slices of the scenes, for cluster array jobs: `K/N`, K from 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Shard, String> {
        let bad = || format!("shard {s:?} is not K/N with 0 <= K < N");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (k.parse().map_err(|_| bad())?, n.parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// `harness dataset`'s flags: parsed by the binary, written back by the study, which runs it
/// as a child process (one definition, so the two cannot drift apart).
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct DatasetArgs {
    #[arg(long, default_value = "configs/dataset/quick.toml")]
    pub config: PathBuf,
    /// Output folder [default: data/<config name>]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker processes [default: one per core]
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1024))]
    pub jobs: Option<usize>,
    /// Only this slice of the scenes, K/N with K from 0 (cluster array jobs)
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Memory all workers together may plan on [default: 70% of the available memory]
    #[arg(long, value_parser = positive_gib)]
    pub max_memory_gib: Option<f64>,
}

fn positive_gib(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("expected a positive number of GiB, got {text}")),
    }
}

impl DatasetArgs {
    pub const SUBCOMMAND: &'static str = "dataset";

    /// The subcommand and its flags, as `harness` parses them back.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec![Self::SUBCOMMAND.into(), "--config".into(), self.config.clone().into()];
        if let Some(out) = &self.out {
            args.extend(["--out".into(), out.clone().into()]);
        }
        if let Some(jobs) = self.jobs {
            args.extend(["--jobs".into(), jobs.to_string().into()]);
        }
        if let Some(shard) = self.shard {
            args.extend(["--shard".into(), shard.to_string().into()]);
        }
        if let Some(limit) = self.max_memory_gib {
            args.extend(["--max-memory-gib".into(), limit.to_string().into()]);
        }
        args
    }
}

/// `harness dataset-worker`'s flags: one worker process, driven over stdin/stdout by the pool.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct WorkerArgs {
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
}

impl WorkerArgs {
    pub const SUBCOMMAND: &'static str = "dataset-worker";

    pub fn to_args(&self) -> Vec<OsString> {
        vec![
            Self::SUBCOMMAND.into(),
            "--config".into(),
            self.config.clone().into(),
            "--out".into(),
            self.out.clone().into(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_reject_nonsense() {
        assert_eq!("1/4".parse::<Shard>(), Ok(Shard { index: 1, count: 4 }));
        for bad in ["4/4", "1", "a/b", "0/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
