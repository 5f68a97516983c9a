//! Where and on how many threads a command that runs a network computes: the `--device` and
//! `--threads` flags, parsed and written back (for child commands) here; `models::runtime`
//! resolves them.

use std::ffi::OsString;

use crate::cores;

/// Where and on how many threads a command computes: the `--device` and `--threads` flags of
/// every command that runs a network, parsed and written back (for child commands) here.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct Compute {
    /// cpu, cuda, cuda:N or auto
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Threads for libtorch and graph building [default: one per core]
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=4096))]
    pub threads: Option<usize>,
}

impl Default for Compute {
    fn default() -> Compute {
        Compute {
            device: "cpu".into(),
            threads: None,
        }
    }
}

impl Compute {
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(cores)
    }

    /// The flags that give a child command the same settings.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = vec!["--device".into(), self.device.clone().into()];
        if let Some(t) = self.threads {
            args.extend(["--threads".into(), t.to_string().into()]);
        }
        args
    }
}
