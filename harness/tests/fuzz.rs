//! Configs whose every key is in range but whose product is not (issue 43, item 5): each must be
//! refused by the binary before it allocates, naming the file and the keys. The child runs
//! under an address-space cap, so a refusal that came only after allocating would fail here
//! with another error. `make fuzz` multiplies the cases by HGBENCH_FUZZ_FACTOR.

use std::os::unix::process::CommandExt;
use std::process::Command;

use dataset::config::DatasetConfig;
use dataset::config_file::ConfigFile;
use dataset::resources::gib;
use generator::footprint::Footprint;
use proptest::prelude::*;

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");
/// What the refused runs are told they may use.
const LIMIT_GIB: f64 = 8.0;
/// The child's address space: the binary with libtorch and libpython mapped starts in it, a
/// Taichi worker with a scene of `LIMIT_GIB` does not.
const CAP_BYTES: u64 = 3 << 30;

fn cases(default: u32) -> u32 {
    let factor: u32 = std::env::var("HGBENCH_FUZZ_FACTOR")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    default * factor
}

fn config_text(groups: usize, size: f32, per_cell: u32, resolution: u32, frames: usize) -> String {
    format!(
        "name = \"big\"\nseed = 1\nframes = {frames}\n[splits]\ntrain = 2\nvalid = 0\ntest = 0\n\
         [scene]\nobstacles = 0\ngroups = {groups}\ngroup_size = {size}\nparticles_per_cell = {per_cell}\n\
         [solver]\ngrid_resolution = {resolution}\n"
    )
}

fn capped_dataset(config: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    let mut c = Command::new(HARNESS);
    c.args([
        "dataset",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .args(["--jobs", "2", "--max-memory-gib", &LIMIT_GIB.to_string()]);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(|| {
            let cap = libc::rlimit {
                rlim_cur: CAP_BYTES,
                rlim_max: CAP_BYTES,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &cap) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.output().expect("harness runs")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(8)))]

    #[test]
    fn a_scene_too_large_for_memory_is_refused_before_any_allocation(
        groups in 1usize..=1000,
        size in 0.3f32..0.95,
        per_cell in prop::sample::select(vec![8u32, 27, 64]),
        resolution in 192u32..=512,
        frames in 2usize..=10_000,
    ) {
        let text = config_text(groups, size, per_cell, resolution, frames);
        let config = DatasetConfig::parse(&text).unwrap();
        prop_assert!(config.check().is_ok(), "every key in range: {:?}", config.check());
        prop_assume!(gib(Footprint::of(&config).bytes()) > LIMIT_GIB);

        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("big.toml");
        std::fs::write(&path, &text).unwrap();
        let out = tmp.path().join("data");
        let o = capped_dataset(&path, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        prop_assert!(!o.status.success());
        prop_assert!(err.contains(path.to_str().unwrap()), "{err}");
        for key in ["scene.groups", "scene.group_size", "solver.grid_resolution", "scene.particles_per_cell", "GiB allowed"] {
            prop_assert!(err.contains(key), "{key} not in: {err}");
        }
        prop_assert!(!out.exists(), "the refused run made {}", out.display());
    }
}
