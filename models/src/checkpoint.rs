//! Checkpoints: weights in `<stem>.safetensors`, and beside them `<stem>.json` with the model
//! config and normalisation that make the weights meaningful. Both are written through a
//! temporary file and a rename, so a checkpoint on disk is always whole.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::Tensor;
use tch::nn::VarStore;

use crate::config::ModelConfig;
use crate::features::Normaliser;

pub const FORMAT: &str = "hgbench-checkpoint-1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    pub format: String,
    pub model: ModelConfig,
    pub normaliser: Normaliser,
    /// Training steps behind these weights.
    pub step: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: no such checkpoint file")]
    Missing { path: PathBuf },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a checkpoint description: {message}")]
    Meta { path: PathBuf, message: String },
    #[error("{path}: cannot read the weights: {message}")]
    Weights { path: PathBuf, message: String },
    #[error("{path}: the weights do not match the model config beside them: {message}")]
    Mismatch { path: PathBuf, message: String },
}

pub fn weights_path(stem: &Path) -> PathBuf {
    with_suffix(stem, ".safetensors")
}

pub fn meta_path(stem: &Path) -> PathBuf {
    with_suffix(stem, ".json")
}

fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

pub fn read_meta(stem: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let path = meta_path(stem);
    if !path.exists() {
        return Err(CheckpointError::Missing { path });
    }
    let text = std::fs::read_to_string(&path).map_err(|source| CheckpointError::Io {
        path: path.clone(),
        source,
    })?;
    let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| CheckpointError::Meta {
        path: path.clone(),
        message: e.to_string(),
    })?;
    if meta.format != FORMAT {
        return Err(CheckpointError::Meta {
            path,
            message: format!("format {:?}, this build reads {FORMAT:?}", meta.format),
        });
    }
    meta.model
        .validate()
        .map_err(|message| CheckpointError::Meta { path, message })?;
    Ok(meta)
}

pub fn save(vs: &VarStore, meta: &CheckpointMeta, stem: &Path) -> Result<(), CheckpointError> {
    let named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    write_tensors(&named, &weights_path(stem))?;
    let text = serde_json::to_string_pretty(meta).expect("checkpoint meta serialises");
    dataset::atomic::replace_with(
        &meta_path(stem),
        |tmp| std::fs::write(tmp, text).map_err(io(tmp)),
        |p, e| io(p)(e),
    )
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.into(),
        source,
    }
}

/// Named tensors to a safetensors file, atomically.
pub fn write_tensors(named: &[(String, Tensor)], path: &Path) -> Result<(), CheckpointError> {
    dataset::atomic::replace_with(
        path,
        |tmp| {
            Tensor::write_safetensors(named, tmp).map_err(|e| CheckpointError::Weights {
                path: tmp.into(),
                message: e.to_string(),
            })
        },
        |p, e| io(p)(e),
    )
}

pub fn read_tensors(path: &Path) -> Result<BTreeMap<String, Tensor>, CheckpointError> {
    if !path.exists() {
        return Err(CheckpointError::Missing { path: path.into() });
    }
    let named = Tensor::read_safetensors(path).map_err(|e| CheckpointError::Weights {
        path: path.into(),
        message: e.to_string(),
    })?;
    Ok(named.into_iter().collect())
}

/// Copies the weights of `<stem>.safetensors` into `vs`, which must hold exactly the same
/// names and shapes.
pub fn load_weights(vs: &mut VarStore, stem: &Path) -> Result<(), CheckpointError> {
    let path = weights_path(stem);
    let file = read_tensors(&path)?;
    // Sorted, so the first mismatch named is the same every time.
    let vars: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
    let mismatch = |message: String| CheckpointError::Mismatch {
        path: path.clone(),
        message,
    };
    let missing: Vec<&String> = vars.keys().filter(|k| !file.contains_key(*k)).collect();
    if !missing.is_empty() {
        return Err(mismatch(format!(
            "{} tensors missing, e.g. {}",
            missing.len(),
            missing[0]
        )));
    }
    let extra: Vec<&String> = file.keys().filter(|k| !vars.contains_key(*k)).collect();
    if !extra.is_empty() {
        return Err(mismatch(format!(
            "{} tensors the config does not make, e.g. {}",
            extra.len(),
            extra[0]
        )));
    }
    for (name, var) in &vars {
        let t = &file[name];
        if t.size() != var.size() {
            return Err(mismatch(format!(
                "{name} is {:?} in the file, {:?} in the model",
                t.size(),
                var.size()
            )));
        }
    }
    tch::no_grad(|| {
        for (name, var) in vars {
            let mut var = var;
            var.copy_(&file[&name].to_kind(var.kind()).to(var.device()));
        }
    });
    Ok(())
}
