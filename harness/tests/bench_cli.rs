//! `harness bench run` and `harness bench figures` refuse bad input with the file and the
//! problem named, before any work starts.

use std::process::Command;

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

fn fails_with(args: &[&str], needles: &[&str]) {
    let out = Command::new(HARNESS).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} should fail");
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: {n:?} not in {stderr}");
    }
}

#[test]
fn a_missing_or_malformed_bench_config_and_a_folder_without_results_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let r = results.to_str().unwrap();
    fails_with(
        &["bench", "run", "--config", "configs/bench/nope.toml", "--results", r],
        &["nope.toml", "cannot read"],
    );
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\ntrain_on = [\"obstacles\"]\nsurprise = 1\n").unwrap();
    fails_with(
        &["bench", "run", "--config", bad.to_str().unwrap(), "--results", r],
        &["bad.toml", "surprise"],
    );
    fails_with(
        &["bench", "figures", "--results", dir.path().to_str().unwrap()],
        &["no stage results"],
    );
}

#[test]
fn the_taichi_elements_comparison_names_a_folder_that_is_not_its_checkout() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    fails_with(
        &["bench", "taichi-elements", "--te-dir", d, "--out", d],
        &["engine/mpm_solver.py", "taichi-dev/taichi_elements"],
    );
}
