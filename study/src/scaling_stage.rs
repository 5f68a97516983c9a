//! The study's scaling stage: inference time and memory against the particle count (clouds of
//! the main model's scenes) and against the obstacles.

use std::path::Path;

use anyhow::Result;
use dataset::config_file::ConfigFile;
use dataset::{Manifest, Scene};
use models::trajectory::EvalScene;
use models::{Architecture, LearnedSimulator, ModelConfig, Normaliser, ObstacleInput};

use crate::derive::{self, validation_only};
use crate::measure::{load_run, main_history};
use crate::records::ScalingRecord;
use crate::stages::Stage;
use crate::{Study, TrainedRun};
use dataset::config::DatasetConfig;
use eval::scaling::{Axis, Point, cloud, time_point};

impl Study {
    pub(super) fn scaling(&self, runs: &[TrainedRun]) -> Result<ScalingRecord> {
        let main = self.main_run(runs);
        let mut points = Vec::new();
        let mut learned: Vec<&TrainedRun> = vec![main];
        learned.extend(
            runs.iter()
                .filter(|r| {
                    r.dataset_kind == main.dataset_kind
                        && r.model != main.model
                        && ModelConfig::load(&r.config).is_ok_and(|c| c.architecture() == Architecture::Gns)
                })
                .take(1),
        );
        for run in learned {
            points.extend(self.stage(Stage::Scaling(&run.model), || self.scaling_clouds(run))?);
        }
        // Obstacle count: a one-scene dataset each; HGN against the ghost-particle GNS.
        let ghost = self
            .cfg
            .timing
            .models
            .iter()
            .find(|p| ModelConfig::load(p).is_ok_and(|c| c.obstacles() == ObstacleInput::GhostParticles))
            .cloned();
        let base_name = DatasetConfig::load(&self.cfg.datasets.obstacles)?.0.name;
        for &k in &self.cfg.scaling.obstacles {
            points.extend(self.stage(Stage::ScalingObstacles(k), || {
                self.scaling_obstacles(runs, k, &base_name, ghost.as_deref())
            })?);
        }
        Ok(ScalingRecord { points })
    }

    /// A trained model on synthetic clouds: more particles in the unit domain (each count's
    /// time predicted from the last, so a count that would pass the time limit is skipped),
    /// then the same particles over larger domains.
    fn scaling_clouds(&self, run: &TrainedRun) -> Result<Vec<Point>> {
        let plan = &self.cfg.scaling;
        let model = load_run(run, self.opts.device)?;
        let m = model.config.history;
        let mut out = Vec::new();
        let mut last: Option<(usize, f64)> = None;
        for &n in &plan.particles {
            let (statics, frames) = cloud(n, 1.0, m, 11);
            let predicted = last.map(|(n0, ms)| ms / 1e3 * n as f64 / n0 as f64);
            let p = time_point(
                &model,
                &statics,
                &frames,
                plan.frames,
                (Axis::Particles, n as f64),
                predicted,
                plan.max_seconds_per_frame,
            );
            self.log(&format!(
                "  {} at {n} particles: {}",
                run.model,
                p.ms_per_frame
                    .map_or_else(|| p.note.clone().unwrap_or_default(), |ms| format!("{ms:.0} ms/frame"))
            ));
            if let Some(ms) = p.ms_per_frame {
                last = Some((n, ms));
            }
            out.push(p);
        }
        let n = plan.extent_particles;
        for &e in &plan.extents {
            let (statics, frames) = cloud(n, e, m, 12);
            let p = time_point(
                &model,
                &statics,
                &frames,
                plan.frames,
                (Axis::Extent, e as f64),
                None,
                plan.max_seconds_per_frame,
            );
            self.log(&format!(
                "  {} at extent {e}: {:?} ms/frame",
                run.model,
                p.ms_per_frame.map(|v| v.round())
            ));
            out.push(p);
        }
        Ok(out)
    }

    /// The main model, and the ghost-particle GNS untrained (time only), on a one-scene dataset
    /// with `k` obstacles.
    fn scaling_obstacles(
        &self,
        runs: &[TrainedRun],
        k: usize,
        base_name: &str,
        ghost: Option<&Path>,
    ) -> Result<Vec<Point>> {
        let plan = &self.cfg.scaling;
        let m = main_history(runs);
        let name = format!("{base_name}-{k}-obstacles");
        let config = derive::dataset(&self.cfg.datasets.obstacles, &self.dir.join("configs"), &name, |c| {
            validation_only(c, 1, m + 2);
            c.scene.obstacles = k;
        })?;
        let data = self.generate(&config)?;
        let manifest = Manifest::read(&data)?;
        let s = EvalScene::of(Scene::read(&data.join(&manifest.valid[0]))?);
        let frames: Vec<Vec<f32>> = s.window(m, m).into_iter().map(|f| f.to_vec()).collect();
        let mut out = Vec::new();
        let mut models = vec![load_run(self.main_run(runs), self.opts.device)?];
        if let Some(path) = ghost {
            let config = ModelConfig::load(path)?;
            tch::manual_seed(0);
            models.push(LearnedSimulator::new(
                config,
                Normaliser::from_stats(&manifest.stats),
                self.opts.device,
            ));
        }
        for model in &models {
            let frames_timed = if model.config.obstacles() == ObstacleInput::GhostParticles {
                1
            } else {
                plan.frames
            };
            let p = time_point(
                model,
                &s.statics,
                &frames,
                frames_timed,
                (Axis::Obstacles, k as f64),
                None,
                plan.max_seconds_per_frame,
            );
            self.log(&format!(
                "  {} with {k} obstacles: {:?} ms/frame, {} nodes",
                model.config.name,
                p.ms_per_frame.map(|v| v.round()),
                p.nodes
            ));
            out.push(p);
        }
        Ok(out)
    }
}
