//! Configs the study makes from the ones it was given: datasets with other group or obstacle
//! counts or solver settings, sweep models with other M, L or width. Each is the base file's
//! TOML with a few keys set, written into `results/<name>/configs/` so a reader sees exactly
//! what ran.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use toml::{Table, Value};

pub fn read_table(path: &Path) -> Result<Table> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    text.parse::<Table>()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

pub fn dataset_name(config: &Path) -> Result<String> {
    match read_table(config)?.get("name") {
        Some(Value::String(s)) => Ok(s.clone()),
        _ => anyhow::bail!("{}: no name = \"...\"", config.display()),
    }
}

/// Sets `dotted.key` to `value`, making the tables on the way.
pub fn set(table: &mut Table, key: &str, value: impl Into<Value>) {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("a key");
    let mut t = table;
    for p in parts {
        t = t
            .entry(p)
            .or_insert_with(|| Value::Table(Table::new()))
            .as_table_mut()
            .expect("a table on the way");
    }
    t.insert(last.to_string(), value.into());
}

/// The value at `dotted.key`, if every table on the way is there.
pub fn lookup<'a>(table: &'a Table, key: &str) -> Option<&'a Value> {
    let mut v: &Value = table.get(key.split('.').next()?)?;
    for p in key.split('.').skip(1) {
        v = v.as_table()?.get(p)?;
    }
    Some(v)
}

pub fn get_int(table: &Table, key: &str) -> Option<i64> {
    lookup(table, key)?.as_integer()
}

/// Writes `base` with `edit` applied, named `name`, to `dir/<name>.toml`.
pub fn derived(base: &Path, dir: &Path, name: &str, edit: impl FnOnce(&mut Table)) -> Result<PathBuf> {
    let mut t = read_table(base)?;
    set(&mut t, "name", name);
    edit(&mut t);
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let path = dir.join(format!("{name}.toml"));
    let text = format!(
        "# Made by the bench from {} ({}).\n{}",
        base.display(),
        name,
        toml::to_string(&t)?
    );
    // Unchanged files keep their time stamp (and the dataset folder its config match).
    if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
        std::fs::write(&path, text).with_context(|| format!("{}", path.display()))?;
    }
    Ok(path)
}

/// Only the validation split, `scenes` of them (scene streams depend on the seed and the
/// scene's split and index, so these are the base dataset's validation scenes).
pub fn validation_only(t: &mut Table, scenes: u32, frames: usize) {
    set(t, "splits.train", 0);
    set(t, "splits.valid", scenes as i64);
    set(t, "splits.test", 0);
    set(t, "frames", frames as i64);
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
            "name = \"quick\"\nseed = 5\nframes = 100\n[splits]\ntrain = 8\nvalid = 5\ntest = 2\n",
        )
        .unwrap();
        let path = derived(&base, dir.path(), "quick-10x", |t| {
            validation_only(t, 1, 20);
            set(t, "scene.groups", 40);
        })
        .unwrap();
        let t = read_table(&path).unwrap();
        assert_eq!(dataset_name(&path).unwrap(), "quick-10x");
        assert_eq!(
            (get_int(&t, "seed"), get_int(&t, "frames"), get_int(&t, "splits.valid")),
            (Some(5), Some(20), Some(1))
        );
        assert_eq!(
            (get_int(&t, "splits.train"), get_int(&t, "scene.groups")),
            (Some(0), Some(40))
        );
    }
}
