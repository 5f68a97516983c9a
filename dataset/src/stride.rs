//! A dataset at a longer time step: every k-th frame of each scene of another dataset, for
//! models that step k frames at a time (issue 40: "step further in time"). The same
//! trajectories, not new simulations: the MPM splits each frame into its own substeps, so a
//! dataset simulated at k / 60 s frames would be another trajectory of a chaotic flow, and a
//! model at stride k would be scored against other truth than the one at stride 1.

use std::path::{Path, PathBuf};

use crate::error::{DatasetError, Result, io_at};
use crate::lock::FolderLock;
use crate::manifest::{MANIFEST_FILE, Manifest, compute_stats, stats_scenes};
use crate::scene::Scene;

/// Frames left of `frames` at every `k`-th: 0, k, 2k, ..., a tail shorter than k dropped.
fn strided_frames(frames: usize, k: usize) -> usize {
    (frames - 1) / k + 1
}

impl Scene {
    /// Frames 0, k, 2k, ... (a tail shorter than k dropped), `k` times the frame's seconds;
    /// each kept frame's substep count is the sum of the k frames that led to it.
    pub fn strided(&self, k: usize) -> Scene {
        assert!(k >= 1, "a stride of 0 frames");
        let h = &self.header;
        let frames = strided_frames(h.frames, k);
        let positions = (0..frames).flat_map(|t| self.frame(t * k).iter().copied()).collect();
        let substeps = (0..frames)
            .map(|t| {
                if t == 0 {
                    0
                } else {
                    self.substeps[(t - 1) * k + 1..=t * k].iter().sum()
                }
            })
            .collect();
        let mut header = h.clone();
        header.frames = frames;
        header.frame_dt = h.frame_dt * k as f32;
        header.solver_cpu_seconds_per_frame = h.solver_cpu_seconds_per_frame.map(|s| s * k as f64);
        Scene {
            header,
            positions,
            substeps,
            ..self.clone()
        }
    }
}

/// What `stride_dataset` wrote.
#[derive(Debug)]
pub struct Strided {
    pub scenes: usize,
    pub frames: usize,
    pub frame_dt: f32,
}

/// Writes every scene of the dataset at `from` strided by `k` to `out` (the same relative paths),
/// then its manifest: the normalisation statistics recomputed on the strided scenes the source
/// took them from (velocities and accelerations per step grow as k and k^2), `frame_stride` the product of
/// the source's and `k`. One writer at a time (`FolderLock`); a manifest already in `out` is
/// removed before any scene is written and the new one written after them all, so a folder with
/// a manifest is complete even after a killed rerun; rerunning rewrites every scene.
pub fn stride_dataset(from: &Path, k: usize, out: &Path) -> Result<Strided> {
    if k == 0 {
        return Err(DatasetError::Invalid {
            path: from.to_path_buf(),
            what: "a stride of 0 frames".into(),
        });
    }
    if out == from {
        return Err(DatasetError::Invalid {
            path: out.to_path_buf(),
            what: "the strided dataset would overwrite its source".into(),
        });
    }
    let source = Manifest::read(from)?;
    if source.frames < 2 * k {
        return Err(DatasetError::Invalid {
            path: from.join(MANIFEST_FILE),
            what: format!("{} frames a scene, fewer than two steps of {k}", source.frames),
        });
    }
    let _lock = FolderLock::acquire(out)?;
    let old = out.join(MANIFEST_FILE);
    match std::fs::remove_file(&old) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io_at(&old)(e)),
        _ => {}
    }
    let all: Vec<&PathBuf> = source.train.iter().chain(&source.valid).chain(&source.test).collect();
    for rel in &all {
        Scene::read(&from.join(rel))?.strided(k).write(&out.join(rel))?;
    }
    let stats = compute_stats(out, &stats_scenes(&source.train, &source.valid, &source.test))?;
    let scenes = all.len();
    let manifest = Manifest {
        name: format!("{}-stride{k}", source.name),
        frame_dt: source.frame_dt * k as f32,
        frames: strided_frames(source.frames, k),
        frame_stride: source.frame_stride * k,
        stats,
        ..source
    };
    manifest.write(out)?;
    Ok(Strided {
        scenes,
        frames: manifest.frames,
        frame_dt: manifest.frame_dt,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{damped_fall_dataset, damped_fall_scene};

    #[test]
    fn a_strided_scene_keeps_every_kth_frame_and_sums_the_substeps_between() {
        let mut scene = damped_fall_scene(0, 10, 8, "train");
        scene.substeps = (0..8).collect();
        scene.header.solver_cpu_seconds_per_frame = Some(0.5);
        let s = scene.strided(3);
        // Frames 0, 3, 6 (the tail frame 7 is shorter than a step).
        assert_eq!(s.header.frames, 3);
        for t in 0..3 {
            assert_eq!(s.frame(t), scene.frame(3 * t));
        }
        assert_eq!(s.substeps, vec![0, 1 + 2 + 3, 4 + 5 + 6]);
        assert_eq!(s.header.frame_dt, 3.0 * scene.header.frame_dt);
        assert_eq!(s.header.solver_cpu_seconds_per_frame, Some(1.5));
        assert_eq!(scene.strided(1), scene);
    }

    #[test]
    fn a_strided_dataset_recomputes_its_statistics_and_states_its_stride() {
        let tmp = tempfile::tempdir().unwrap();
        let (from, out) = (tmp.path().join("k1"), tmp.path().join("k2"));
        let source = damped_fall_dataset(&from, 2, 1, 20, 9).unwrap();
        let s = stride_dataset(&from, 2, &out).unwrap();
        assert_eq!((s.scenes, s.frames), (3, 5));
        let m = Manifest::read(&out).unwrap();
        assert_eq!((m.frame_stride, m.frames, m.valid.len()), (2, 5, 1));
        assert_eq!(m.frame_dt, 2.0 * source.frame_dt);
        // Recomputed on the strided scenes (to JSON's round trip: serde_json may move a last digit).
        let again = compute_stats(&out, &m.train).unwrap();
        let near = |a: [f64; 3], b: [f64; 3]| (0..3).all(|k| (a[k] - b[k]).abs() <= 1e-12 * b[k].abs().max(1e-9));
        assert!(near(m.stats.velocity.mean, again.velocity.mean) && near(m.stats.velocity.std, again.velocity.std));
        assert!(near(m.stats.acceleration.std, again.acceleration.std));
        assert_eq!(m.stats.velocity.count, again.velocity.count);
        // A step of two frames moves about twice as far: the velocity statistics follow.
        let ratio = m.stats.velocity.std[1] / source.stats.velocity.std[1];
        assert!((1.6..2.4).contains(&ratio), "velocity std grew {ratio}x");
        let scene = Scene::read(&out.join(&m.valid[0])).unwrap();
        assert_eq!(scene, Scene::read(&from.join(&source.valid[0])).unwrap().strided(2));
        // Strides compose.
        stride_dataset(&out, 2, &tmp.path().join("k4")).unwrap();
        assert_eq!(Manifest::read(&tmp.path().join("k4")).unwrap().frame_stride, 4);
    }

    #[test]
    fn a_stride_that_cannot_be_taken_is_refused_naming_the_folder() {
        let tmp = tempfile::tempdir().unwrap();
        let from = tmp.path().join("k1");
        damped_fall_dataset(&from, 1, 0, 5, 6).unwrap();
        let err = |k, out: &Path| stride_dataset(&from, k, out).unwrap_err().to_string();
        assert!(err(0, &tmp.path().join("a")).contains("stride of 0"));
        assert!(err(2, &from).contains("overwrite its source"));
        let short = err(4, &tmp.path().join("b"));
        assert!(short.contains("6 frames") && short.contains("manifest.json"), "{short}");
        let missing = stride_dataset(&tmp.path().join("none"), 2, &tmp.path().join("c"))
            .unwrap_err()
            .to_string();
        assert!(missing.contains("none"), "{missing}");
        // A folder another command is writing is refused, and left as it was.
        let busy = tmp.path().join("busy");
        let _held = FolderLock::acquire(&busy).unwrap();
        let e = err(2, &busy);
        assert!(e.contains("busy") && e.contains(crate::lock::LOCK_FILE), "{e}");
        assert!(!busy.join(MANIFEST_FILE).exists());
    }

    #[test]
    fn a_rerun_at_another_stride_replaces_the_manifest_it_finds() {
        let tmp = tempfile::tempdir().unwrap();
        let (from, out) = (tmp.path().join("k1"), tmp.path().join("out"));
        damped_fall_dataset(&from, 1, 1, 5, 9).unwrap();
        stride_dataset(&from, 2, &out).unwrap();
        stride_dataset(&from, 4, &out).unwrap();
        let m = Manifest::read(&out).unwrap();
        assert_eq!((m.frame_stride, m.frames), (4, 3));
        assert_eq!(Scene::read(&out.join(&m.valid[0])).unwrap().header.frames, 3);
    }
}
