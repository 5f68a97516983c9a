//! Configs the study makes from the ones it was given: datasets with other group or obstacle
//! counts or solver settings, sweep models with other M, L or width. Each is the base config
//! read as its type, changed field by field (a renamed field fails to compile, not at
//! generation time), checked as a file of its own would be, and written into
//! `results/<name>/configs/` so a reader sees exactly what ran.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dataset::config::DatasetConfig;
use dataset::config_file::ConfigFile;
use models::ModelConfig;
use serde::Serialize;
use train::TrainConfig;

/// `base` with `edit` applied, named `name`, written to `dir/<name>.toml`.
pub fn dataset(base: &Path, dir: &Path, name: &str, edit: impl FnOnce(&mut DatasetConfig)) -> Result<PathBuf> {
    let (mut config, _) = DatasetConfig::load(base)?;
    config.name = name.to_string();
    edit(&mut config);
    write(base, dir, name, &config)
}

/// The model config `base` with `edit` applied, named `name`, written to `dir/<name>.toml`.
pub fn model(
    base: &Path,
    dir: &Path,
    name: &str,
    edit: impl FnOnce(&mut ModelConfig) -> Result<()>,
) -> Result<PathBuf> {
    let mut config = ModelConfig::load(base)?;
    config.name = name.to_string();
    edit(&mut config)?;
    write(base, dir, name, &config)
}

/// The training budget `base` with `edit` applied, written to `dir/<name>.toml`.
pub fn budget(base: &Path, dir: &Path, name: &str, edit: impl FnOnce(&mut TrainConfig)) -> Result<PathBuf> {
    let mut config = TrainConfig::load(base)?;
    edit(&mut config);
    write(base, dir, name, &config)
}

fn write<T: ConfigFile + Serialize>(base: &Path, dir: &Path, name: &str, config: &T) -> Result<PathBuf> {
    let path = dir.join(format!("{name}.toml"));
    config
        .check()
        .map_err(|e| anyhow::anyhow!("{} (made from {}): {e}", path.display(), base.display()))?;
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let text = format!(
        "# Made by the bench from {} ({name}).\n{}",
        base.display(),
        toml::to_string(config)?
    );
    // Unchanged files keep their time stamp (and the dataset folder its config match).
    if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
        dataset::atomic::write(&path, text)?;
    }
    Ok(path)
}

/// Only the validation split, `scenes` of them (scene streams depend on the seed and the
/// scene's split and index, so these are the base dataset's validation scenes).
pub fn validation_only(c: &mut DatasetConfig, scenes: u32, frames: usize) {
    c.splits.train = 0;
    c.splits.valid = scenes;
    c.splits.test = 0;
    c.frames = frames;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_derived_config_keeps_the_base_and_changes_only_what_it_sets() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path().join("quick.toml");
        std::fs::write(
            &base,
            "name = \"quick\"\nseed = 5\nframes = 100\n[splits]\ntrain = 8\nvalid = 5\ntest = 2\n[scene]\ngroups = 4\n",
        )
        .unwrap();
        let path = dataset(&base, dir.path(), "quick-10x", |c| {
            validation_only(c, 1, 20);
            c.scene.groups = 40;
        })
        .unwrap();
        let (base, derived) = (
            DatasetConfig::load(&base).unwrap().0,
            DatasetConfig::load(&path).unwrap().0,
        );
        assert_eq!(derived.name, "quick-10x");
        assert_eq!((derived.seed, derived.frames, derived.splits.valid), (5, 20, 1));
        assert_eq!((derived.splits.train, derived.scene.groups), (0, 40));
        // Everything not set is the base's.
        assert_eq!((derived.solver, derived.materials), (base.solver, base.materials));
    }

    #[test]
    fn a_derived_config_the_checks_refuse_is_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path().join("quick.toml");
        std::fs::write(
            &base,
            "name = \"quick\"\nseed = 5\nframes = 100\n[splits]\ntrain = 8\nvalid = 5\ntest = 2\n",
        )
        .unwrap();
        let err = dataset(&base, dir.path(), "broken", |c| validation_only(c, 1, 0)).unwrap_err();
        assert!(err.to_string().contains("broken.toml (made from"), "{err}");
        assert!(!dir.path().join("broken.toml").exists());
    }
}
