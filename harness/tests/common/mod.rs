//! What the `harness` CLI tests share: the binary, a tiny dataset config, and runners.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use dataset::{Manifest, Scene};

pub const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

/// Two obstacles, one group, a handful of frames: seconds per scene.
pub const TINY: &str = r#"
name = "tiny"
seed = 11
frames = 5

[splits]
train = 3
valid = 1
test = 1

[scene]
obstacles = 2
groups = 1
"#;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn python() -> PathBuf {
    std::env::var_os("HGBENCH_VENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv"))
        .join("bin/python")
}

pub fn write_config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

pub fn harness(args: &[&str]) -> std::process::Output {
    Command::new(HARNESS).args(args).output().expect("harness runs")
}

pub fn dataset(config: &Path, out: &Path, jobs: u32) -> std::process::Output {
    dataset_command(config, out, jobs).output().expect("harness runs")
}

/// `harness dataset --config <config> --out <out> --jobs <jobs>`, not started.
pub fn dataset_command(config: &Path, out: &Path, jobs: u32) -> Command {
    let mut command = Command::new(HARNESS);
    command.args([
        "dataset",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    command.args(["--jobs", &jobs.to_string()]);
    command
}

/// `harness export --format <format> --dataset <dataset> --out <out>`.
pub fn export(format: &str, dataset: &Path, out: &Path) -> std::process::Output {
    harness(&[
        "export",
        "--format",
        format,
        "--dataset",
        dataset.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

/// Runs `script` with the venv's Python on `arg` (a file or folder it reads as the consumer
/// would) and parses the JSON it prints.
pub fn python_json(script: &str, arg: &Path) -> serde_json::Value {
    let o = Command::new(python())
        .args(["-c", script, arg.to_str().unwrap()])
        .output()
        .expect("venv python");
    assert!(o.status.success(), "the Python check failed: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// The scenes of a dataset, less the solver's CPU time (a measurement of the machine, which
/// no two runs share).
pub fn scenes_of(dir: &Path) -> Vec<Scene> {
    let m = Manifest::read(dir).unwrap();
    let read = |rel: &PathBuf| {
        let mut s = Scene::read(&dir.join(rel)).unwrap();
        assert!(
            s.header.solver_cpu_seconds_per_frame.is_some_and(|c| c > 0.0),
            "{}: solver time recorded",
            rel.display()
        );
        s.header.solver_cpu_seconds_per_frame = None;
        s
    };
    [m.train, m.valid, m.test].concat().iter().map(read).collect()
}
