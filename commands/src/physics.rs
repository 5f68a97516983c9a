//! `harness bench physics`'s flags and the rows it writes.

use serde::{Deserialize, Serialize};
use tables::TableBuilder;

/// `harness bench physics`'s flags, parsed by the binary and written by the study's physics
/// stage (which runs it as a child process: the solver's Python stays out of the study).
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct PhysicsArgs {
    /// Simulated seconds per scene (the tests use 1)
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f32,
    /// Where the JSON and markdown results go
    #[arg(long, default_value = "results/bench")]
    pub out: std::path::PathBuf,
}

impl PhysicsArgs {
    /// The command and its flags, as `harness` parses them back.
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        vec![
            "bench".into(),
            "physics".into(),
            "--seconds".into(),
            self.seconds.to_string().into(),
            "--out".into(),
            self.out.clone().into(),
        ]
    }

    /// The checks this command writes (`<out>/physics.json`).
    pub fn results(&self) -> std::path::PathBuf {
        self.out.join("physics.json")
    }
}

/// One row of `harness bench physics`: what was simulated, the law's criterion, the measured
/// value and whether it holds (None for a row that only reports).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PhysicsCheck {
    pub scene: String,
    pub criterion: String,
    pub measured: String,
    pub holds: Option<bool>,
}

impl PhysicsCheck {
    /// The checks as a table: what was simulated, the criterion, the value, whether it holds.
    pub fn table(checks: &[PhysicsCheck]) -> TableBuilder {
        let mut t = TableBuilder::new(&["scene", "criterion", "measured", "holds"]);
        for c in checks {
            let holds = match c.holds {
                Some(true) => "yes",
                Some(false) => "**no**",
                None => "-",
            };
            t.row(vec![
                c.scene.clone().into(),
                c.criterion.clone().into(),
                c.measured.clone().into(),
                holds.into(),
            ]);
        }
        t
    }
}
