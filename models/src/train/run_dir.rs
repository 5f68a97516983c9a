//! A training run's folder:
//!
//! ```text
//! run.json     the model config, training budget and dataset this run was started with
//! log.csv      one row per evaluation
//! last/        the latest checkpoint: model.safetensors, model.json, optimizer.safetensors, state.json
//! best/        the checkpoint with the best validation one-step MSE: model.safetensors, model.json
//! ```
//!
//! Checkpoint folders are written as `<name>.tmp/` and renamed into place (the one they replace
//! moves to `<name>.old/` first), so every checkpoint on disk is whole.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointError, CheckpointMeta};
use crate::config::{ModelConfig, TrainConfig};

pub const LOG_HEADER: &str = "step,learning_rate,train_loss,one_step_train,one_step_valid,rollout_train,rollout_valid,rollout_blow_ups,elapsed_s,steps_per_s";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunStamp {
    pub model: ModelConfig,
    pub train: TrainConfig,
    pub dataset: String,
}

/// Where a run stands, saved with `last/`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub step: u64,
    pub best_valid: Option<f64>,
    pub best_step: Option<u64>,
    /// Seconds spent training (evaluations excluded), over all sessions of the run.
    pub train_seconds: f64,
    /// Loss sum and count since the last evaluation, so a resumed log row is the same.
    pub loss_sum: f64,
    pub loss_count: u64,
}

impl TrainState {
    /// The state of a run folder's `last/` checkpoint (for readers of a finished run: its
    /// steps and training seconds), `None` before the first checkpoint.
    pub fn read(run_dir: &Path) -> Result<Option<TrainState>, RunDirError> {
        let path = run_dir.join("last").join("state.json");
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(io(&path))?;
        serde_json::from_str(&text).map(Some).map_err(|e| RunDirError::Corrupt {
            path,
            message: e.to_string(),
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: this folder holds a run of another config ({what}); use another --out or remove it")]
    OtherRun { path: PathBuf, what: String },
    #[error("{path}: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
    move |source| RunDirError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    /// Opens (or starts) a run folder for `stamp`; a folder of another run is refused.
    pub fn open(root: &Path, stamp: &RunStamp) -> Result<RunDir, RunDirError> {
        std::fs::create_dir_all(root).map_err(io(root))?;
        let path = root.join("run.json");
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(io(&path))?;
            let old: RunStamp = serde_json::from_str(&text).map_err(|e| RunDirError::Corrupt {
                path: path.clone(),
                message: e.to_string(),
            })?;
            if old != *stamp {
                let what = if old.model != stamp.model {
                    format!("model {:?} with other settings", old.model.name)
                } else if old.train != stamp.train {
                    "another training budget".to_string()
                } else {
                    format!("dataset {}", old.dataset)
                };
                return Err(RunDirError::OtherRun { path, what });
            }
        } else {
            write_atomic(&path, &serde_json::to_string_pretty(stamp).expect("stamp serialises"))?;
        }
        let dir = RunDir {
            root: root.to_path_buf(),
        };
        for name in ["last", "best"] {
            // A crash between the two renames of a checkpoint leaves only `<name>.old/`.
            let (cur, old) = (dir.root.join(name), dir.root.join(format!("{name}.old")));
            if !cur.exists() && old.exists() {
                std::fs::rename(&old, &cur).map_err(io(&cur))?;
            }
        }
        Ok(dir)
    }

    pub fn checkpoint(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    pub fn log_path(&self) -> PathBuf {
        self.root.join("log.csv")
    }

    /// The state of `last/`, if a checkpoint was saved.
    pub fn last_state(&self) -> Result<Option<TrainState>, RunDirError> {
        TrainState::read(&self.root)
    }

    /// Writes a checkpoint folder `name` holding the model and, for `last`, the optimiser and state.
    pub fn save(
        &self,
        name: &str,
        vs: &tch::nn::VarStore,
        meta: &CheckpointMeta,
        optimiser: Option<&[(String, tch::Tensor)]>,
        state: Option<&TrainState>,
    ) -> Result<(), RunDirError> {
        let (cur, tmp, old) = (
            self.root.join(name),
            self.root.join(format!("{name}.tmp")),
            self.root.join(format!("{name}.old")),
        );
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        checkpoint::save(vs, meta, &tmp.join("model"))?;
        if let Some(o) = optimiser {
            checkpoint::write_tensors(o, &tmp.join("optimizer.safetensors"))?;
        }
        if let Some(s) = state {
            write_atomic(
                &tmp.join("state.json"),
                &serde_json::to_string_pretty(s).expect("state serialises"),
            )?;
        }
        if cur.exists() {
            if old.exists() {
                std::fs::remove_dir_all(&old).map_err(io(&old))?;
            }
            std::fs::rename(&cur, &old).map_err(io(&cur))?;
        }
        std::fs::rename(&tmp, &cur).map_err(io(&cur))?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        Ok(())
    }

    /// Keeps the log rows up to `step` (those a resumed run will not write again).
    pub fn trim_log(&self, step: u64) -> Result<(), RunDirError> {
        let path = self.log_path();
        if !path.exists() {
            return write_atomic(&path, &format!("{LOG_HEADER}\n"));
        }
        let text = std::fs::read_to_string(&path).map_err(io(&path))?;
        let mut kept = format!("{LOG_HEADER}\n");
        for line in text.lines().skip(1) {
            let row_step: Option<u64> = line.split(',').next().and_then(|s| s.parse().ok());
            if row_step.is_some_and(|s| s <= step) {
                kept += line;
                kept.push('\n');
            }
        }
        write_atomic(&path, &kept)
    }

    /// The baselines on the run's evaluation scenes, beside its log (`baselines.json`).
    pub fn write_baselines(&self, b: &crate::baselines::EvalBaselines) -> Result<(), RunDirError> {
        write_atomic(
            &self.root.join("baselines.json"),
            &serde_json::to_string_pretty(b).expect("baselines serialise"),
        )
    }

    /// A run folder's baselines, if its training wrote them.
    pub fn read_baselines(run_dir: &Path) -> Option<crate::baselines::EvalBaselines> {
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("baselines.json")).ok()?).ok()
    }

    pub fn append_log(&self, row: &str) -> Result<(), RunDirError> {
        use std::io::Write;
        let path = self.log_path();
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&path)
            .map_err(io(&path))?;
        writeln!(f, "{row}").map_err(io(&path))?;
        f.sync_data().map_err(io(&path))
    }
}

fn write_atomic(path: &Path, text: &str) -> Result<(), RunDirError> {
    dataset::atomic::replace_with(path, |tmp| std::fs::write(tmp, text).map_err(io(tmp)), |p, e| io(p)(e))
}
