//! `harness rollout`: a model rolled out from a scene file's first frames, written as a scene
//! file beside the truth, with every input checked before the rollout, which may take hours.

use std::path::{Path, PathBuf};

use dataset::{DatasetError, Scene};
use models::rollout::{rollout, rollout_scene};
use models::{History, LearnedSimulator, SceneStatics};

#[derive(Debug, thiserror::Error)]
pub enum RolloutFileError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{path}: {frames} frames, a rollout starts from {needed}")]
    TooShort {
        path: PathBuf,
        frames: usize,
        needed: usize,
    },
    #[error("a rollout of {frames} frames predicts none: the first {given} are given (m + 1)")]
    NothingToPredict { frames: usize, given: usize },
    #[error("--frames {frames}: {path} has {scene} frames, and a rollout is scored against them; at most {scene}")]
    PastTheScene { path: PathBuf, frames: usize, scene: usize },
    #[error("{0}")]
    Memory(String),
    #[error("--out {path}: {what}")]
    Output { path: PathBuf, what: String },
    #[error("rollout stopped: {reason}; the {frames} good frames before it are in {out}")]
    BlewUp {
        reason: String,
        frames: usize,
        out: PathBuf,
    },
}

/// `out` can be written as a file: not a folder, its folder made and taking a file. Checked
/// before the rollout, which may take hours, not after it.
fn writable_file(out: &Path) -> Result<(), RolloutFileError> {
    let refuse = |what: String| RolloutFileError::Output { path: out.into(), what };
    if out.is_dir() {
        return Err(refuse("is a folder; a rollout is written as one scene file".into()));
    }
    let folder = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    dataset::atomic::check_writable_folder(folder)
        .map_err(|e| refuse(format!("cannot write in {}: {e}", folder.display())))
}

/// `harness rollout`: `model` rolled out from the first m + 1 frames of the scene file `truth`
/// for `frames` frames in all (the scene's by default), written to `out` as a scene file.
/// A blow-up is an error, after the good frames before it are written. Returns the frames
/// written and the mean milliseconds a frame.
pub fn rollout_to_file(
    model: &LearnedSimulator,
    truth: &Path,
    out: &Path,
    frames: Option<usize>,
) -> Result<(usize, f64), RolloutFileError> {
    writable_file(out)?;
    let scene = Scene::read(truth)?;
    let m = model.config.history;
    if scene.header.frames <= m {
        return Err(RolloutFileError::TooShort {
            path: truth.into(),
            frames: scene.header.frames,
            needed: m + 1,
        });
    }
    let statics = SceneStatics::of(&scene);
    let initial: Vec<&[f32]> = (0..=m).map(|t| scene.frame(t)).collect();
    let start = History::from_frames(&initial);
    models::memory::check_inference(model, &statics, &start, None).map_err(RolloutFileError::Memory)?;
    let frames = frames.unwrap_or(scene.header.frames);
    if frames > scene.header.frames {
        return Err(RolloutFileError::PastTheScene {
            path: truth.into(),
            frames,
            scene: scene.header.frames,
        });
    }
    if frames <= m + 1 {
        return Err(RolloutFileError::NothingToPredict { frames, given: m + 1 });
    }
    let r = rollout(model, &statics, &initial, frames, Default::default());
    rollout_scene(&scene, &r, &model.config.name).write(out)?;
    let ms = 1e3 * r.step_seconds.iter().sum::<f64>() / r.step_seconds.len().max(1) as f64;
    match &r.blow_up {
        None => Ok((r.frames, ms)),
        Some(b) => Err(RolloutFileError::BlewUp {
            reason: b.to_string(),
            frames: r.frames,
            out: out.into(),
        }),
    }
}
