//! Every config the repository ships loads and passes its checks, so a typo or an out-of-range
//! value in one fails `make test` instead of the run of the user who picks it (a budget key
//! misspelt in configs/train/ would otherwise surface only when `make bench` reaches it).

use std::path::{Path, PathBuf};

use dataset::config::DatasetConfig;
use dataset::config_file::ConfigFile;
use models::ModelConfig;
use study::BenchConfig;
use train::TrainConfig;

/// The `*.toml` files of `configs/<kind>/`, sorted.
fn shipped(kind: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs").join(kind);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

/// Loads every config of `kind` as a `T`; returns how many there were.
fn all_load<T: ConfigFile>(kind: &str) -> usize {
    let files = shipped(kind);
    for path in &files {
        if let Err(e) = T::load(path) {
            panic!("a shipped config does not load: {e}");
        }
    }
    files.len()
}

#[test]
fn every_shipped_config_loads_and_passes_its_checks() {
    let counts = [
        ("train", all_load::<TrainConfig>("train")),
        ("model", all_load::<ModelConfig>("model")),
        ("dataset", all_load::<DatasetConfig>("dataset")),
        ("bench", all_load::<BenchConfig>("bench")),
    ];
    assert!(
        counts.iter().all(|&(_, n)| n > 0),
        "a folder of configs is empty: {counts:?}"
    );
}
