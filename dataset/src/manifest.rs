//! `manifest.json`: the splits of a dataset and its normalisation statistics. Written last, when
//! every scene exists, so a manifest means a complete dataset.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result, io_at};
use crate::stats::{NormalisationStats, RunningStats, scene_stats};
use crate::{SCHEMA_VERSION, Scene};

pub const MANIFEST_FILE: &str = "manifest.json";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Valid,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Valid, Split::Test];

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Valid => "valid",
            Split::Test => "test",
        }
    }

    pub fn parse(s: &str) -> Option<Split> {
        Split::ALL.into_iter().find(|x| x.name() == s)
    }

    /// Where scene `index` of this split lives, relative to the dataset folder.
    pub fn scene_path(self, index: u32) -> PathBuf {
        PathBuf::from(self.name()).join(format!("{index:05}.h5"))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub schema_version: u32,
    pub name: String,
    pub with_obstacles: bool,
    pub dx: f32,
    pub frame_dt: f32,
    pub frames: usize,
    /// Simulated frames one of this dataset's frames spans: 1 as simulated, k after `harness
    /// stride` (`dataset::stride`); absent from manifests written before it.
    #[serde(default = "one")]
    pub frame_stride: usize,
    /// Scene files per split, relative to the manifest's folder.
    pub train: Vec<PathBuf>,
    pub valid: Vec<PathBuf>,
    pub test: Vec<PathBuf>,
    /// Computed from the training split only.
    pub stats: NormalisationStats,
    /// The dataset config (TOML), verbatim.
    pub config: String,
}

fn one() -> usize {
    1
}

impl Manifest {
    pub fn split(&self, split: Split) -> &[PathBuf] {
        match split {
            Split::Train => &self.train,
            Split::Valid => &self.valid,
            Split::Test => &self.test,
        }
    }

    pub fn read(dir: &Path) -> Result<Manifest> {
        let path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(io_at(&path))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|source| DatasetError::Json {
            path: path.clone(),
            source,
        })?;
        if m.schema_version != SCHEMA_VERSION {
            return Err(DatasetError::Invalid {
                path,
                what: format!("schema version {}, this build reads {SCHEMA_VERSION}", m.schema_version),
            });
        }
        Ok(m)
    }

    /// Written through a temporary file and a rename: a manifest on disk is always whole.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("manifest serialises");
        crate::atomic::write(&dir.join(MANIFEST_FILE), text)
    }
}

/// The scenes a dataset's normalisation statistics come from: its training split, or every
/// other scene where it has none (an evaluation-only dataset).
pub fn stats_scenes(train: &[PathBuf], valid: &[PathBuf], test: &[PathBuf]) -> Vec<PathBuf> {
    if train.is_empty() {
        [valid, test].concat()
    } else {
        train.to_vec()
    }
}

/// Normalisation statistics over the given scene files (the training split).
pub fn compute_stats(dir: &Path, scenes: &[PathBuf]) -> Result<NormalisationStats> {
    let (mut vel, mut acc) = (RunningStats::default(), RunningStats::default());
    for rel in scenes {
        let scene = Scene::read(&dir.join(rel))?;
        let (v, a) = scene_stats(&scene);
        vel = vel.merge(v);
        acc = acc.merge(a);
    }
    Ok(NormalisationStats {
        velocity: vel.finish(),
        acceleration: acc.finish(),
    })
}
