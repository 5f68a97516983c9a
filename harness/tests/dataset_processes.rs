//! `harness dataset`'s processes: Ctrl-C or a killed parent stops every worker, the kernel
//! cache is left in its folder, and the binary runs in a clean environment.

mod common;

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};

use common::*;

/// Processes whose command line holds `needle` (the workers of one run: its unique out folder).
fn processes_with(needle: &str) -> Vec<i32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<i32>().ok())
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| String::from_utf8_lossy(&c).contains(needle))
        })
        .collect()
}

/// `harness dataset --jobs 2` started as a terminal's shell would start it (its own process
/// group, SIGINT at its default: a test run in the background inherits it ignored), once both
/// workers are up; returns the run and its workers' command-line marker.
fn start_two_workers(config: &Path, out: &Path) -> (std::process::Child, String) {
    let mut command = dataset_command(config, out, 2);
    command.stderr(Stdio::null()).process_group(0);
    // SAFETY: signal() is async-signal-safe, as pre_exec requires.
    unsafe {
        command.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    let child = command.spawn().unwrap();
    let needle = format!("dataset-worker\0--config\0{}", config.display());
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while processes_with(&needle).len() < 2 && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_eq!(processes_with(&needle).len(), 2, "two workers started");
    std::thread::sleep(std::time::Duration::from_millis(500));
    (child, needle)
}

/// Waits up to 5 s for every process with `needle` in its command line to be gone.
fn assert_gone(needle: &str, after: &str) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while !processes_with(needle).is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_eq!(
        processes_with(needle),
        Vec::<i32>::new(),
        "workers left running after {after}"
    );
}

#[test]
fn ctrl_c_or_a_killed_parent_stops_every_worker_and_the_run_resumes() {
    use std::os::unix::process::ExitStatusExt;
    let tmp = tempfile::tempdir().unwrap();
    // Two scenes, one a worker, long enough that the signal finds both at work.
    let long = TINY
        .replace("frames = 5", "frames = 300")
        .replace("train = 3\nvalid = 1\ntest = 1", "train = 1\nvalid = 1\ntest = 0");
    let config = write_config(tmp.path(), "tiny.toml", &long);
    let out = tmp.path().join("interrupted");

    let (mut child, needle) = start_two_workers(&config, &out);
    // SAFETY: signalling the process group we created, as Ctrl-C does.
    unsafe { libc::kill(-(child.id() as i32), libc::SIGINT) };
    let status = child.wait().unwrap();
    assert!(
        status.signal() == Some(libc::SIGINT) || status.code() == Some(130),
        "an interrupted run does not exit as a success: {status}"
    );
    // The embedded Python in each worker catches SIGINT; the workers must still go.
    assert_gone(&needle, "Ctrl-C");

    // The parent alone killed (no signal reaches the workers): they must not outlive it.
    let (mut child, needle) = start_two_workers(&config, &out);
    // SAFETY: signalling the child we started.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let _ = child.wait();
    assert_gone(&needle, "the parent was killed");
    assert!(
        !out.join("manifest.json").exists(),
        "the runs were stopped before they finished"
    );

    let o = dataset(&config, &out, 2);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_dataset_run_leaves_its_compiled_kernels_in_the_cache_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(tmp.path(), "tiny.toml", TINY);
    let cache = tmp.path().join("cache");
    let o = Command::new(HARNESS)
        .args(["dataset", "--config", config.to_str().unwrap()])
        .args(["--out", tmp.path().join("data").to_str().unwrap(), "--jobs", "1"])
        .env("HGBENCH_CACHE_DIR", &cache)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let mut files = 0;
    let mut stack = vec![cache.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().map(Result::unwrap) {
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            } else if e.metadata().unwrap().len() > 0 {
                files += 1;
            }
        }
    }
    // Taichi writes its offline cache only when finalised (a plain Python does so at exit):
    // the worker must finalise it, or every run and every worker compiles again.
    assert!(files >= 2, "{} holds {files} cache files", cache.display());
}

/// As cron, systemd or a minimal batch job would run it: no venv on the PATH, no PYTHONHOME.
/// The embedded interpreter must start from the Python the binary was built against, not from
/// the system's `python3` that such a PATH finds (issue 43, item 4).
fn clean_env(args: &[&str]) -> std::process::Output {
    let mut c = Command::new(HARNESS);
    c.args(args)
        .env_clear()
        .env("HOME", std::env::var_os("HOME").unwrap_or_default())
        .env("PATH", "/usr/bin:/bin");
    if let Some(cache) = std::env::var_os("HGBENCH_CACHE_DIR") {
        c.env("HGBENCH_CACHE_DIR", cache);
    }
    c.output().unwrap()
}

#[test]
fn dataset_and_exports_run_in_a_clean_environment() {
    let tmp = tempfile::tempdir().unwrap();
    let config = write_config(tmp.path(), "tiny.toml", TINY);
    let data = tmp.path().join("data");
    let (config, data_s) = (config.to_str().unwrap(), data.to_str().unwrap());
    let o = clean_env(&["dataset", "--config", config, "--out", data_s, "--jobs", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for format in ["gns", "lagrangebench"] {
        let out = tmp.path().join(format);
        let o = clean_env(&[
            "export",
            "--format",
            format,
            "--dataset",
            data_s,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "export {format}: {}", stderr(&o));
    }
    assert!(tmp.path().join("gns/train.npz").is_file());

    // An --out that cannot be a folder is refused before the export reads a scene.
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "").unwrap();
    let blocked = file.join("out");
    for format in ["gns", "lagrangebench"] {
        let o = export(format, &data, &blocked);
        assert!(
            !o.status.success() && stderr(&o).contains(blocked.to_str().unwrap()),
            "{}",
            stderr(&o)
        );
    }

    // A Python home without a standard library is named, not a ModuleNotFoundError.
    let o = Command::new(HARNESS)
        .args(["export", "--format", "gns", "--dataset", data_s])
        .args(["--out", tmp.path().join("gns2").to_str().unwrap()])
        .env("PYTHONHOME", tmp.path().join("nowhere"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("PYTHONHOME=") && err.contains("standard library"), "{err}");
}
