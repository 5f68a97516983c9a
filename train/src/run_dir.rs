//! A training run's folder:
//!
//! ```text
//! run.json     the model config, training budget and dataset this run was started with
//! log.csv      one row per evaluation
//! last/        the latest checkpoint: model.safetensors, model.json, optimizer.safetensors, state.json,
//!              and trained.safetensors + .json where the run averages weights (model is the average then)
//! best/        the checkpoint with the best validation one-step MSE (averaging: the newest average): model.safetensors,
//!              model.json
//! snapshots/   step-NNNNNNN/ for each step the budget keeps (`snapshot_every`, `snapshot_at`):
//!              model.safetensors, model.json, state.json
//! ```
//!
//! Checkpoint folders are written as `<name>.tmp/` and renamed into place (the one they replace
//! moves to `<name>.old/` first), so every checkpoint on disk is whole.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use dataset::lock::FolderLock;

use crate::config::TrainConfig;
use models::checkpoint::{self, CheckpointError, CheckpointMeta};
use models::config::ModelConfig;

/// One row of `log.csv`, an evaluation during training: written, parsed and trimmed only
/// through this type, so the file's columns are named once (`HEADER`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    pub step: u64,
    pub learning_rate: f64,
    /// Mean training loss since the last row.
    pub train_loss: f64,
    pub one_step_train: f64,
    pub one_step_valid: f64,
    pub rollout_train: f64,
    pub rollout_valid: f64,
    pub rollout_blow_ups: usize,
    /// Training seconds so far (all sessions).
    pub elapsed_s: f64,
    pub steps_per_s: f64,
}

impl LogRow {
    pub const HEADER: &str = "step,learning_rate,train_loss,one_step_train,one_step_valid,rollout_train,rollout_valid,rollout_blow_ups,elapsed_s,steps_per_s";

    pub fn to_line(&self) -> String {
        format!(
            "{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{},{:.1},{:.3}",
            self.step,
            self.learning_rate,
            self.train_loss,
            self.one_step_train,
            self.one_step_valid,
            self.rollout_train,
            self.rollout_valid,
            self.rollout_blow_ups,
            self.elapsed_s,
            self.steps_per_s
        )
    }

    /// A line of `HEADER`'s columns; `None` for anything else (a torn last line after a kill).
    pub fn parse(line: &str) -> Option<LogRow> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != Self::HEADER.split(',').count() {
            return None;
        }
        let x = |k: usize| f[k].parse::<f64>().ok();
        Some(LogRow {
            step: f[0].parse().ok()?,
            learning_rate: x(1)?,
            train_loss: x(2)?,
            one_step_train: x(3)?,
            one_step_valid: x(4)?,
            rollout_train: x(5)?,
            rollout_valid: x(6)?,
            rollout_blow_ups: f[7].parse().ok()?,
            elapsed_s: x(8)?,
            steps_per_s: x(9)?,
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunStamp {
    pub model: ModelConfig,
    pub train: TrainConfig,
    pub dataset: String,
}

impl RunStamp {
    /// Whether `next` trains this run on: the same model and dataset, a budget that extends it.
    fn is_continued_by(&self, next: &RunStamp) -> bool {
        self.model == next.model && self.dataset == next.dataset && next.train.extends(&self.train)
    }

    /// What differs in `other`, for the refusal.
    fn difference(&self, other: &RunStamp) -> String {
        if self.model != other.model {
            format!("model {:?} with other settings", self.model.name)
        } else if self.train != other.train {
            format!(
                "another training budget; to train it on, change only steps and set decay_steps = {}",
                self.train.decay_length()
            )
        } else {
            format!("dataset {}", self.dataset)
        }
    }
}

/// The stem in `last/` of the trained weights where `model` holds their average.
pub const TRAINED: &str = "trained";

/// What `last/` holds beside the model so that a run resumes where it stopped.
pub struct Resumable<'a> {
    pub optimiser: &'a [(String, tch::Tensor)],
    /// The weights Adam updates, where the model saved is their average.
    pub trained: Option<&'a tch::nn::VarStore>,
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
        Self::read_in(&run_dir.join("last"))
    }

    /// The state saved in a checkpoint folder, `None` where it has none.
    fn read_in(checkpoint: &Path) -> Result<Option<TrainState>, RunDirError> {
        let path = checkpoint.join("state.json");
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

/// Weights a run kept on the way, with the steps and training seconds behind them.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub dir: PathBuf,
    pub step: u64,
    pub train_seconds: f64,
}

/// What the weights an evaluation used are: their checkpoint folder in the run, the steps and
/// training seconds behind them, and with weight averaging the step the mean starts at. A
/// table beside a figure gives these, not the run's last state: `best/` may be older.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvaluatedWeights {
    pub folder: String,
    pub step: u64,
    pub train_seconds: f64,
    pub averaged_from: Option<u64>,
}

impl EvaluatedWeights {
    /// Of the checkpoint `folder` of the run in `run_dir`; None where it has no state (a
    /// `best/` written before best kept one).
    pub fn of(run_dir: &Path, folder: &str) -> Result<Option<EvaluatedWeights>, RunDirError> {
        let Some(state) = TrainState::read_in(&run_dir.join(folder))? else {
            return Ok(None);
        };
        let averaged_from = RunDir::read_stamp(run_dir)?
            .and_then(|s| s.train.average_weights_from)
            .filter(|&from| from < state.step);
        Ok(Some(EvaluatedWeights {
            folder: folder.into(),
            step: state.step,
            train_seconds: state.train_seconds,
            averaged_from,
        }))
    }
}

/// The folder, relative to the run's, of the snapshot after `step`.
pub fn snapshot_name(step: u64) -> String {
    format!("snapshots/step-{step:07}")
}

/// A run's snapshots and its `last/` checkpoint, by step (one per step: `last/` where both).
pub fn snapshots(run_dir: &Path) -> Result<Vec<Snapshot>, RunDirError> {
    let mut dirs = vec![run_dir.join("last")];
    let folder = run_dir.join("snapshots");
    if folder.is_dir() {
        for entry in std::fs::read_dir(&folder).map_err(io(&folder))? {
            let dir = entry.map_err(io(&folder))?.path();
            // A snapshot being written (or torn by a kill) is `<name>.tmp/` or `<name>.old/`.
            if dir.extension().is_none() {
                dirs.push(dir);
            }
        }
    }
    let mut out: Vec<Snapshot> = Vec::new();
    for dir in dirs {
        if let Some(state) = TrainState::read_in(&dir)?
            && !out.iter().any(|s| s.step == state.step)
        {
            out.push(Snapshot {
                dir,
                step: state.step,
                train_seconds: state.train_seconds,
            });
        }
    }
    out.sort_by_key(|s| s.step);
    Ok(out)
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
    #[error(transparent)]
    Folder(#[from] dataset::DatasetError),
}

/// A file's text, None where it does not exist (a run that has not written it yet).
fn read_if_present(path: &Path) -> Result<Option<String>, RunDirError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io(path)(e)),
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
    move |source| RunDirError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub struct RunDir {
    pub root: PathBuf,
    /// One training per folder at a time.
    _lock: FolderLock,
}

impl RunDir {
    /// Opens (or starts) a run folder for `stamp`; a folder of another run is refused.
    pub fn open(root: &Path, stamp: &RunStamp) -> Result<RunDir, RunDirError> {
        let lock = FolderLock::acquire(root)?;
        let path = root.join("run.json");
        // A start that failed before its first checkpoint trained nothing: its stamp does not
        // hold the folder against a corrected config.
        // A stamp that does not parse is refused either way: overwritten, it could be a file
        // that was never this tool's.
        let trained = root.join("last").exists() || root.join("last.old").exists();
        let old = Self::read_stamp(root)?.filter(|_| trained);
        match &old {
            Some(old) if old == stamp => {}
            Some(old) if !old.is_continued_by(stamp) => {
                let what = old.difference(stamp);
                return Err(RunDirError::OtherRun { path, what });
            }
            _ => {
                if let Some(old) = &old {
                    tracing::info!(
                        "{}: training on from {} to {} steps",
                        root.display(),
                        old.train.steps,
                        stamp.train.steps
                    );
                }
                write_atomic(&path, &serde_json::to_string_pretty(stamp).expect("stamp serialises"))?;
            }
        }
        let dir = RunDir {
            root: root.to_path_buf(),
            _lock: lock,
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

    /// Writes a checkpoint folder `name` holding the model, the state where given, and for
    /// `last` what resuming needs.
    pub fn save(
        &self,
        name: &str,
        vs: &tch::nn::VarStore,
        meta: &CheckpointMeta,
        state: Option<&TrainState>,
        resume: Option<Resumable>,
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
        if let Some(r) = resume {
            checkpoint::write_tensors(r.optimiser, &tmp.join("optimizer.safetensors"))?;
            if let Some(trained) = r.trained {
                checkpoint::save(trained, meta, &tmp.join(TRAINED))?;
            }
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

    /// Removes the snapshots past `step`: a resumed run writes them again, and a fresh start
    /// in a folder whose first start failed keeps none of that start's.
    pub fn drop_snapshots_after(&self, step: u64) -> Result<(), RunDirError> {
        for s in snapshots(&self.root)?
            .into_iter()
            .filter(|s| s.step > step && !s.dir.ends_with("last"))
        {
            std::fs::remove_dir_all(&s.dir).map_err(io(&s.dir))?;
        }
        Ok(())
    }

    /// Keeps the log rows up to `step` (those a resumed run will not write again).
    pub fn trim_log(&self, step: u64) -> Result<(), RunDirError> {
        let path = self.log_path();
        if !path.exists() {
            return write_atomic(&path, &format!("{}\n", LogRow::HEADER));
        }
        let mut kept = format!("{}\n", LogRow::HEADER);
        for row in Self::read_log(&self.root)?.into_iter().filter(|r| r.step <= step) {
            kept += &row.to_line();
            kept.push('\n');
        }
        write_atomic(&path, &kept)
    }

    /// The baselines on the run's evaluation scenes, beside its log (`baselines.json`).
    pub fn write_baselines(&self, b: &models::baselines::EvalBaselines) -> Result<(), RunDirError> {
        write_atomic(
            &self.root.join("baselines.json"),
            &serde_json::to_string_pretty(b).expect("baselines serialise"),
        )
    }

    /// A run folder's baselines, if its training wrote them.
    pub fn read_baselines(run_dir: &Path) -> Option<models::baselines::EvalBaselines> {
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("baselines.json")).ok()?).ok()
    }

    /// The configs a run folder was started with (`run.json`; None if it has none).
    pub fn read_stamp(run_dir: &Path) -> Result<Option<RunStamp>, RunDirError> {
        let path = run_dir.join("run.json");
        read_if_present(&path)?
            .map(|text| {
                serde_json::from_str(&text).map_err(|e| RunDirError::Corrupt {
                    path: path.clone(),
                    message: e.to_string(),
                })
            })
            .transpose()
    }

    /// The rows of a run folder's `log.csv` (none if it has no log yet).
    pub fn read_log(run_dir: &Path) -> Result<Vec<LogRow>, RunDirError> {
        let text = read_if_present(&run_dir.join("log.csv"))?.unwrap_or_default();
        Ok(text.lines().skip(1).filter_map(LogRow::parse).collect())
    }

    pub fn append_log(&self, row: &LogRow) -> Result<(), RunDirError> {
        use std::io::Write;
        let path = self.log_path();
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&path)
            .map_err(io(&path))?;
        writeln!(f, "{}", row.to_line()).map_err(io(&path))?;
        f.sync_data().map_err(io(&path))
    }
}

fn write_atomic(path: &Path, text: &str) -> Result<(), RunDirError> {
    dataset::atomic::replace_with(path, |tmp| std::fs::write(tmp, text).map_err(io(tmp)), |p, e| io(p)(e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_row_reads_back_and_a_torn_line_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir {
            root: dir.path().to_path_buf(),
            _lock: FolderLock::acquire(dir.path()).unwrap(),
        };
        run.trim_log(0).unwrap();
        let row = |step| LogRow {
            step,
            learning_rate: 1e-4,
            train_loss: 0.5,
            one_step_train: 2.25,
            one_step_valid: 3.5,
            rollout_train: 0.125,
            rollout_valid: 0.25,
            rollout_blow_ups: 1,
            elapsed_s: 12.5,
            steps_per_s: 2.0,
        };
        run.append_log(&row(10)).unwrap();
        run.append_log(&row(20)).unwrap();
        // A kill in the middle of a write leaves half a line.
        let path = run.log_path();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, format!("{text}30,1.0e-4,0.5")).unwrap();
        assert_eq!(RunDir::read_log(dir.path()).unwrap(), [row(10), row(20)]);
        run.trim_log(10).unwrap();
        assert_eq!(RunDir::read_log(dir.path()).unwrap(), [row(10)]);
        assert!(std::fs::read_to_string(&path).unwrap().starts_with(LogRow::HEADER));
    }
}
