//! Model configs (`configs/model/*.toml`) and training budgets (`configs/train/*.toml`), read
//! as `dataset::config_file` reads every config: unknown keys are errors.

use dataset::config_file::ConfigFile;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Architecture {
    /// The paper's hierarchical graph network.
    Hgn,
    /// Graph network simulator (Sanchez-Gonzalez et al. 2020) on a radius graph.
    Gns,
}

/// How training draws its frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrameSampling {
    /// Every (scene, frame) equally likely: the paper's.
    #[default]
    Uniform,
    /// Importance sampling against the heavy tail: half the frames drawn uniformly, half in
    /// proportion to the constant-velocity baseline's error (impacts), each loss weighted by
    /// 1 / (N p) so the expected gradient is the uniform one's. The same objective, with the
    /// rare impact frames that dominate it seen often instead of once in hundreds of steps.
    Impact,
}

/// How a model sees the obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObstacleInput {
    /// Not at all: the no-obstacle datasets.
    None,
    /// The obstacle normal of each particle's cell as a feature (the paper's way).
    Normals,
    /// Obstacle surface samples within `ghost_range` radii of a particle join the graph as
    /// static nodes (GNS as published). GNS only.
    GhostParticles,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub name: String,
    pub architecture: Architecture,
    /// Width of every latent vector and hidden layer.
    #[serde(default = "defaults::latent")]
    pub latent: i64,
    /// HGN: levels of the hierarchy (L). Ignored by GNS.
    #[serde(default = "defaults::levels")]
    pub levels: usize,
    /// HGN: message-passing iterations per level visit (M). GNS: interaction steps.
    pub message_passing: usize,
    pub obstacles: ObstacleInput,
    #[serde(default = "defaults::type_embedding")]
    pub type_embedding: i64,
    /// Past velocities in the features (m).
    #[serde(default = "defaults::history")]
    pub history: usize,
    /// HGN: finest cell size; GNS: connectivity radius (R).
    #[serde(default = "defaults::radius")]
    pub radius: f32,
    /// Wall distances are clamped to `wall_clamp_radii * radius` and divided by it (dmax = 8R).
    #[serde(default = "defaults::wall_clamp_radii")]
    pub wall_clamp_radii: f32,
    /// Ghost particles within this many radii of a simulated one join the graph (10 steps of R).
    #[serde(default = "defaults::ghost_range_radii")]
    pub ghost_range_radii: f32,
}

/// Particle types the embedding knows: the three materials and, for the ghost-particle GNS,
/// static obstacle particles.
pub const TYPES: i64 = 4;
pub const OBSTACLE_TYPE: i64 = 3;

mod defaults {
    pub fn frames_per_step() -> usize {
        1
    }
    pub fn latent() -> i64 {
        128
    }
    pub fn levels() -> usize {
        4
    }
    pub fn type_embedding() -> i64 {
        16
    }
    pub fn history() -> usize {
        5
    }
    pub fn radius() -> f32 {
        0.035
    }
    pub fn wall_clamp_radii() -> f32 {
        8.0
    }
    pub fn ghost_range_radii() -> f32 {
        10.0
    }
    pub fn eval_frame_stride() -> usize {
        1
    }
}

impl ModelConfig {
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            (self.latent >= 1, "latent must be at least 1".to_string()),
            (self.levels >= 1, "levels must be at least 1".into()),
            (self.message_passing >= 1, "message_passing must be at least 1".into()),
            (self.history >= 1, "history must be at least 1".into()),
            (self.radius > 0.0, "radius must be positive".into()),
            (self.wall_clamp_radii > 0.0, "wall_clamp_radii must be positive".into()),
            (
                !(self.architecture == Architecture::Hgn && self.obstacles == ObstacleInput::GhostParticles),
                "obstacles = \"ghost-particles\" is a GNS baseline; HGN takes \"normals\" or \"none\"".into(),
            ),
        ];
        checks.into_iter().find(|(ok, _)| !ok).map_or(Ok(()), |(_, m)| Err(m))
    }

    /// Features per particle before the type embedding.
    pub fn feature_width(&self) -> i64 {
        let normal = if self.obstacles == ObstacleInput::Normals { 3 } else { 0 };
        (3 * self.history + normal + 6) as i64
    }

    pub fn wall_clamp(&self) -> f32 {
        self.wall_clamp_radii * self.radius
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub steps: u64,
    /// Decayed exponentially from the first to the second over `steps`.
    pub learning_rate: [f64; 2],
    /// Std of the random-walk noise on input velocities, frame units (GNS's scheme).
    pub noise_std: f32,
    /// Steps between evaluations (one-step and rollout MSE on fixed scenes).
    pub eval_every: u64,
    /// Fixed training and validation scenes in each evaluation.
    pub eval_scenes: usize,
    /// Frames per evaluation rollout; 0 = the full horizon (the paper's).
    #[serde(default)]
    pub eval_rollout_frames: usize,
    /// One-step evaluation over every N-th frame; 1 = all frames (the paper's).
    #[serde(default = "defaults::eval_frame_stride")]
    pub eval_frame_stride: usize,
    /// Steps between checkpoints (and at every evaluation and on Ctrl-C).
    pub checkpoint_every: u64,
    pub seed: u64,
    /// GNS: keep only each interaction step's inputs and recompute in the backward pass
    /// (~one more forward of time, a fraction of the memory). HGN ignores it.
    #[serde(default)]
    pub checkpoint_activations: bool,
    /// Largest training memory allowed, GiB; 0 = the machine's available memory.
    #[serde(default)]
    pub memory_limit_gib: f64,
    /// Frames per update, their losses averaged (gradients accumulated one frame at a time,
    /// so memory stays that of one frame); 1 = the paper's one frame per step.
    #[serde(default = "defaults::frames_per_step")]
    pub frames_per_step: usize,
    /// Clip the gradient's global norm to this before each update (impact frames' heavy tail
    /// makes rare huge gradients); 0 = no clipping.
    #[serde(default)]
    pub clip_grad_norm: f64,
    /// Linear warm-up of the learning rate over the first N steps; 0 = none.
    #[serde(default)]
    pub warmup_steps: u64,
    /// How frames are drawn: "uniform" (the paper's) or "impact" (importance sampling).
    #[serde(default)]
    pub sampling: FrameSampling,
}

impl TrainConfig {
    pub fn validate(&self) -> Result<(), String> {
        let [a, b] = self.learning_rate;
        let checks = [
            (self.steps >= 1, "steps must be at least 1".to_string()),
            (
                a > 0.0 && b > 0.0,
                format!("learning_rate must be two positive rates, got {:?}", self.learning_rate),
            ),
            (self.noise_std >= 0.0, "noise_std must not be negative".into()),
            (self.eval_every >= 1, "eval_every must be at least 1".into()),
            (self.checkpoint_every >= 1, "checkpoint_every must be at least 1".into()),
            (self.eval_scenes >= 1, "eval_scenes must be at least 1".into()),
            (
                self.eval_frame_stride >= 1,
                "eval_frame_stride must be at least 1".into(),
            ),
            (self.frames_per_step >= 1, "frames_per_step must be at least 1".into()),
            (
                self.clip_grad_norm.is_finite() && self.clip_grad_norm >= 0.0,
                "clip_grad_norm must be finite and >= 0".into(),
            ),
        ];
        checks.into_iter().find(|(ok, _)| !ok).map_or(Ok(()), |(_, m)| Err(m))
    }

    /// Learning rate at `step`: lr0 * (lr1 / lr0)^(step / steps), times (step + 1) / warmup
    /// during the warm-up.
    pub fn learning_rate_at(&self, step: u64) -> f64 {
        let [a, b] = self.learning_rate;
        let warm = if step < self.warmup_steps {
            (step + 1) as f64 / self.warmup_steps as f64
        } else {
            1.0
        };
        warm * a * (b / a).powf(step as f64 / self.steps as f64)
    }
}

impl ConfigFile for ModelConfig {
    fn check(&self) -> Result<(), String> {
        self.validate()
    }
}

impl ConfigFile for TrainConfig {
    fn check(&self) -> Result<(), String> {
        self.validate()
    }
}
