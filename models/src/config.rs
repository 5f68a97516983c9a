//! Model configs (`configs/model/*.toml`) and training budgets (`configs/train/*.toml`), read
//! as `dataset::config_file` reads every config: unknown keys are errors.

use dataset::config_file::{ConfigFile, in_range, positive_up_to};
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

/// The training objective on each particle's normalised acceleration error e (x, y, z summed,
/// particles averaged). The evaluation's one-step MSE is always the squared error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingLoss {
    /// e^2: the paper's, and the evaluation's measure.
    #[default]
    Mse,
    /// e^2 where |e| <= `huber_delta`, 2 delta |e| - delta^2 beyond (twice Huber's loss, so
    /// equal to the MSE on small errors): an impact frame's error of 10 pulls on the weights
    /// as one of delta does, not ten times harder, so the calm frames a rollout is made of (free
    /// fall, rest) are not traded away for the impacts that dominate the MSE.
    Huber,
}

/// The number format the network computes in. Features, the integration (velocity, position)
/// and the loss stay in f32 whatever it is, and so do the weights the optimiser updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Precision {
    /// IEEE single precision throughout.
    #[default]
    F32,
    /// bfloat16 linear layers, activations and layer norms (f32's range, 8 significant bits),
    /// with the sums between layers (residuals, scatters) kept in f32. On a CPU with AMX or a
    /// GPU with tensor cores its matrix products run several times faster.
    Bf16,
}

impl Precision {
    pub fn kind(self) -> tch::Kind {
        match self {
            Precision::F32 => tch::Kind::Float,
            Precision::Bf16 => tch::Kind::BFloat16,
        }
    }

    /// As in the config files.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }

    fn is_f32(&self) -> bool {
        *self == Precision::F32
    }
}

/// What a rollout does with a predicted position outside the domain's box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Walls {
    /// Moved onto the nearest face, its newest velocity made the step it actually took: the
    /// solver's walls keep every particle inside, and the network's wall distances are
    /// clamped at dmax, so a particle that slips out gets no signal back. Measured on the
    /// medium weights (stop 22): HGN's 100-frame rollouts 1/5 -> 5/5 surviving, 1.82x -> 1.11x
    /// the ballistic baseline's MSE. Obstacles are `ObstacleContact`'s.
    #[default]
    Project,
    /// The network's prediction as it is (the paper's rollout).
    None,
}

impl Walls {
    /// As in the config files.
    pub fn name(self) -> &'static str {
        match self {
            Walls::Project => "project",
            Walls::None => "none",
        }
    }

    fn is_project(&self) -> bool {
        *self == Walls::Project
    }
}

/// What a rollout does with a predicted step into an obstacle (`crate::contact`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObstacleContact {
    /// The network's prediction as it is (the paper's rollout): a particle faster than a cell a
    /// frame can step over the surface cells' band into the obstacle and fall through it.
    #[default]
    None,
    /// A step that enters an obstacle's inside is cut where it enters, its part into the
    /// surface removed, as the solver's own particle projection does.
    Project,
}

impl ObstacleContact {
    fn is_none(&self) -> bool {
        *self == ObstacleContact::None
    }
}

/// How a model sees the obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObstacleInput {
    /// Not at all: the no-obstacle datasets.
    None,
    /// The obstacle normal of each particle's cell as a feature (the paper's way).
    Normals,
    /// Obstacle surface samples near a particle join the graph as static nodes (GNS as
    /// published). GNS only.
    GhostParticles,
}

/// A learned simulator's config: what every architecture shares, and its own settings in
/// `network`. The file is flat (`architecture = "hgn"` beside the other keys); a key of the
/// other architecture is refused with a message that says whose it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ModelFile", into = "ModelFile")]
pub struct ModelConfig {
    pub name: String,
    pub network: NetworkConfig,
    /// Width of every latent vector and hidden layer.
    pub latent: i64,
    pub type_embedding: i64,
    /// Past velocities in the features (m).
    pub history: usize,
    /// HGN: finest cell size; GNS: connectivity radius (R).
    pub radius: f32,
    /// Wall distances are clamped to `wall_clamp_radii * radius` and divided by it (dmax = 8R).
    pub wall_clamp_radii: f32,
    pub precision: Precision,
    /// Rollouts only: one-step predictions and training are the network's alone.
    pub walls: Walls,
    /// Cells beyond the obstacle surface's own within which a particle sees its normal,
    /// shortening with distance (`dataset::NormalGrid::reaching`); 0 is the paper's input, the
    /// normal of the particle's cell only. With `obstacles = "normals"` only.
    pub normal_reach: u32,
    /// Rollouts only, as `walls`: whatever the obstacle input, the scene's surface cells bound
    /// the step.
    pub obstacle_contact: ObstacleContact,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NetworkConfig {
    Hgn(HgnConfig),
    Gns(GnsConfig),
}

/// The paper's hierarchical graph network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HgnConfig {
    /// Levels of the hierarchy (L).
    pub levels: usize,
    /// Message-passing iterations per level visit (M).
    pub message_passing: usize,
    /// HGN sees obstacles through the normal grid or not at all.
    pub normals: bool,
}

/// Graph network simulator (Sanchez-Gonzalez et al. 2020) on a radius graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnsConfig {
    /// Interaction steps.
    pub message_passing: usize,
    pub obstacles: GnsObstacles,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GnsObstacles {
    None,
    Normals,
    /// Obstacle surface samples within `range_radii` radii of a particle join the graph as
    /// static nodes (GNS as published).
    GhostParticles {
        range_radii: f32,
    },
}

/// The file's flat layout, every key of every architecture; `ModelConfig` is what it means.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    name: String,
    architecture: Architecture,
    #[serde(default = "defaults::latent")]
    latent: i64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    levels: Option<usize>,
    message_passing: usize,
    obstacles: ObstacleInput,
    #[serde(default = "defaults::type_embedding")]
    type_embedding: i64,
    #[serde(default = "defaults::history")]
    history: usize,
    #[serde(default = "defaults::radius")]
    radius: f32,
    #[serde(default = "defaults::wall_clamp_radii")]
    wall_clamp_radii: f32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    ghost_range_radii: Option<f32>,
    // Left out when f32, so configs and checkpoints written before it read and write the same.
    #[serde(default, skip_serializing_if = "Precision::is_f32")]
    precision: Precision,
    // Left out when "project"; checkpoints written before it roll out with the projection.
    #[serde(default, skip_serializing_if = "Walls::is_project")]
    walls: Walls,
    // Left out when 0 (the paper's input); checkpoints written before it read as 0.
    #[serde(default, skip_serializing_if = "is_default")]
    normal_reach: u32,
    // Left out when "none" (the paper's rollout); checkpoints written before it read as "none".
    #[serde(default, skip_serializing_if = "ObstacleContact::is_none")]
    obstacle_contact: ObstacleContact,
}

impl TryFrom<ModelFile> for ModelConfig {
    type Error = String;

    fn try_from(f: ModelFile) -> Result<ModelConfig, String> {
        if f.normal_reach > 0 && f.obstacles != ObstacleInput::Normals {
            return Err(
                "normal_reach applies only with obstacles = \"normals\" (it widens where their normals are seen)"
                    .into(),
            );
        }
        let network = match f.architecture {
            Architecture::Hgn => {
                if f.ghost_range_radii.is_some() {
                    return Err("ghost_range_radii is a setting of GNS with ghost particles; HGN has none".into());
                }
                let normals = match f.obstacles {
                    ObstacleInput::None => false,
                    ObstacleInput::Normals => true,
                    ObstacleInput::GhostParticles => {
                        return Err(
                            "obstacles = \"ghost-particles\" is a GNS baseline; HGN takes \"normals\" or \"none\""
                                .into(),
                        );
                    }
                };
                NetworkConfig::Hgn(HgnConfig {
                    levels: f.levels.unwrap_or_else(defaults::levels),
                    message_passing: f.message_passing,
                    normals,
                })
            }
            Architecture::Gns => {
                if f.levels.is_some() {
                    return Err("levels is an HGN setting (the hierarchy's depth); GNS has none".into());
                }
                let obstacles = match (f.obstacles, f.ghost_range_radii) {
                    (ObstacleInput::GhostParticles, range) => GnsObstacles::GhostParticles {
                        range_radii: range.unwrap_or_else(defaults::ghost_range_radii),
                    },
                    (_, Some(_)) => {
                        return Err("ghost_range_radii applies only with obstacles = \"ghost-particles\"".into());
                    }
                    (ObstacleInput::None, None) => GnsObstacles::None,
                    (ObstacleInput::Normals, None) => GnsObstacles::Normals,
                };
                NetworkConfig::Gns(GnsConfig {
                    message_passing: f.message_passing,
                    obstacles,
                })
            }
        };
        Ok(ModelConfig {
            name: f.name,
            network,
            latent: f.latent,
            type_embedding: f.type_embedding,
            history: f.history,
            radius: f.radius,
            wall_clamp_radii: f.wall_clamp_radii,
            precision: f.precision,
            walls: f.walls,
            normal_reach: f.normal_reach,
            obstacle_contact: f.obstacle_contact,
        })
    }
}

impl From<ModelConfig> for ModelFile {
    fn from(c: ModelConfig) -> ModelFile {
        let (levels, ghost_range_radii) = match c.network {
            NetworkConfig::Hgn(h) => (Some(h.levels), None),
            NetworkConfig::Gns(GnsConfig {
                obstacles: GnsObstacles::GhostParticles { range_radii },
                ..
            }) => (None, Some(range_radii)),
            NetworkConfig::Gns(_) => (None, None),
        };
        ModelFile {
            name: c.name.clone(),
            architecture: c.architecture(),
            latent: c.latent,
            levels,
            message_passing: c.message_passing(),
            obstacles: c.obstacles(),
            type_embedding: c.type_embedding,
            history: c.history,
            radius: c.radius,
            wall_clamp_radii: c.wall_clamp_radii,
            ghost_range_radii,
            precision: c.precision,
            walls: c.walls,
            normal_reach: c.normal_reach,
            obstacle_contact: c.obstacle_contact,
        }
    }
}

/// The largest model `validate` lets through (a width of 10^9 asked libtorch for 48 GB).
pub const MAX_PARAMETERS: f64 = 2e8;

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
    /// Every value in a range the networks can be built with on a machine (a width of 10^9 or
    /// a negative embedding would otherwise panic inside libtorch); the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        in_range("latent", self.latent, 1, 4096)?;
        in_range("type_embedding", self.type_embedding, 1, 1024)?;
        in_range("history", self.history, 1, 64)?;
        in_range("message_passing", self.message_passing(), 1, 64)?;
        if let NetworkConfig::Hgn(h) = self.network {
            in_range("levels", h.levels, 1, 12)?;
        }
        if let NetworkConfig::Gns(GnsConfig {
            obstacles: GnsObstacles::GhostParticles { range_radii },
            ..
        }) = self.network
        {
            positive_up_to("ghost_range_radii", range_radii as f64, 100.0)?;
        }
        // Below a thousandth of the domain a graph of the paper's particles has no edges, and
        // HGN's finest grid holds 10^9 cells.
        in_range("radius", self.radius as f64, 1e-3, 1.0)?;
        positive_up_to("wall_clamp_radii", self.wall_clamp_radii as f64, 1000.0)?;
        // Each surface cell reaches (2 r + 1)^3 cells: 4 already makes 729 per cell.
        in_range("normal_reach", self.normal_reach, 0, 4)?;
        let parameters = self.approx_parameters();
        if parameters > MAX_PARAMETERS {
            return Err(format!(
                "latent {}, message_passing {} and levels make about {parameters:.1e} weights, more than the {MAX_PARAMETERS:.0e} \
                 (0.8 GB in f32) a model may have here",
                self.latent,
                self.message_passing()
            ));
        }
        Ok(())
    }

    /// Weights, to within a small factor: an MLP of a few latent x latent layers per message
    /// passing step (per level and direction for HGN) plus the encoders and decoder.
    pub fn approx_parameters(&self) -> f64 {
        let steps = match self.network {
            NetworkConfig::Hgn(h) => 2 * h.levels * h.message_passing,
            NetworkConfig::Gns(g) => g.message_passing,
        };
        3.0 * (self.latent as f64).powi(2) * (steps + 10) as f64
    }

    pub fn architecture(&self) -> Architecture {
        match self.network {
            NetworkConfig::Hgn(_) => Architecture::Hgn,
            NetworkConfig::Gns(_) => Architecture::Gns,
        }
    }

    /// M: HGN's iterations per level visit, GNS's interaction steps.
    pub fn message_passing(&self) -> usize {
        match self.network {
            NetworkConfig::Hgn(h) => h.message_passing,
            NetworkConfig::Gns(g) => g.message_passing,
        }
    }

    pub fn set_message_passing(&mut self, m: usize) {
        match &mut self.network {
            NetworkConfig::Hgn(h) => h.message_passing = m,
            NetworkConfig::Gns(g) => g.message_passing = m,
        }
    }

    /// How the model sees the obstacles.
    pub fn obstacles(&self) -> ObstacleInput {
        match self.network {
            NetworkConfig::Hgn(HgnConfig { normals: true, .. }) => ObstacleInput::Normals,
            NetworkConfig::Hgn(_) => ObstacleInput::None,
            NetworkConfig::Gns(g) => match g.obstacles {
                GnsObstacles::None => ObstacleInput::None,
                GnsObstacles::Normals => ObstacleInput::Normals,
                GnsObstacles::GhostParticles { .. } => ObstacleInput::GhostParticles,
            },
        }
    }

    /// The same network blind to obstacles (for the no-obstacle datasets).
    pub fn without_obstacles(mut self) -> ModelConfig {
        self.normal_reach = 0;
        match &mut self.network {
            NetworkConfig::Hgn(h) => h.normals = false,
            NetworkConfig::Gns(g) => g.obstacles = GnsObstacles::None,
        }
        self
    }

    /// The network's shape in a few words, e.g. "HGN M=4 L=4 width=128".
    pub fn shape(&self) -> String {
        match self.network {
            NetworkConfig::Hgn(h) => format!("HGN M={} L={} width={}", h.message_passing, h.levels, self.latent),
            NetworkConfig::Gns(g) => format!("GNS M={} width={}", g.message_passing, self.latent),
        }
    }

    /// Features per particle before the type embedding.
    pub fn feature_width(&self) -> i64 {
        let normal = if self.obstacles() == ObstacleInput::Normals {
            3
        } else {
            0
        };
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
    /// Decayed exponentially from the first to the second over `decay_steps`.
    pub learning_rate: [f64; 2],
    /// Steps the learning rate decays over, then holds at its second value; absent = `steps`.
    /// A finished run trains on with a larger `steps` and this set to its old `steps`: the
    /// schedule of the steps done is then unchanged (`extends`), and the run resumes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decay_steps: Option<u64>,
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
    /// Keep the weights every N steps in `snapshots/step-NNNNNNN/`, with the steps and the
    /// training seconds behind them (the bench compares models at equal steps and at equal
    /// wall time from these); 0 = none.
    #[serde(default, skip_serializing_if = "is_default")]
    pub snapshot_every: u64,
    /// And at these steps.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub snapshot_at: Vec<u64>,
    /// Stochastic weight averaging: from this step on, the weights evaluated and kept (`best/`,
    /// snapshots, `last/model`) are the mean of the weights after each step since it
    /// (`train::average`); absent = the trained weights themselves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average_weights_from: Option<u64>,
    /// The pushforward trick (Brandstetter, Worrall & Welling 2022): each frame's input history
    /// ends in the model's own rollout of u steps from the true frames before it, u drawn
    /// uniformly from 0..=N, with no gradient through those steps; the target is the step back
    /// to the true next velocity (the target convention of the input noise). A rollout drifts
    /// where the model meets inputs its own errors made; the true frames never show it them.
    /// 0 = the true history (the paper's).
    #[serde(default, skip_serializing_if = "is_default")]
    pub pushforward_steps: usize,
    /// "mse" (the paper's) or "huber" (`TrainingLoss`).
    #[serde(default, skip_serializing_if = "is_default")]
    pub loss: TrainingLoss,
    /// The error (normalised units, per component) where "huber" turns linear; huber only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub huber_delta: Option<f64>,
}

/// Zero, or the default variant: left out of a written config.
fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

impl TrainConfig {
    /// Every value finite and in range: a learning rate of 1e300 or inf would turn every
    /// weight non-finite within two steps.
    pub fn validate(&self) -> Result<(), String> {
        in_range("steps", self.steps, 1, 1_000_000_000)?;
        for (k, rate) in self.learning_rate.into_iter().enumerate() {
            positive_up_to(&format!("learning_rate[{k}]"), rate, 1.0)?;
        }
        in_range("noise_std", self.noise_std as f64, 0.0, 1.0)?;
        in_range("eval_every", self.eval_every, 1, u64::MAX)?;
        in_range("checkpoint_every", self.checkpoint_every, 1, u64::MAX)?;
        in_range("eval_scenes", self.eval_scenes, 1, 10_000)?;
        in_range("eval_frame_stride", self.eval_frame_stride, 1, 100_000)?;
        in_range("frames_per_step", self.frames_per_step, 1, 1024)?;
        // Each pushforward step is a forward pass more: past a few the steps cost more than
        // the frames they unroll from a scene's start.
        in_range("pushforward_steps", self.pushforward_steps, 0, 64)?;
        in_range("clip_grad_norm", self.clip_grad_norm, 0.0, 1e12)?;
        in_range("warmup_steps", self.warmup_steps, 0, self.steps)?;
        if let Some(d) = self.decay_steps {
            in_range("decay_steps", d, 1, self.steps)?;
        }
        for &step in &self.snapshot_at {
            in_range("snapshot_at", step, 1, self.steps)?;
        }
        if let Some(from) = self.average_weights_from {
            in_range("average_weights_from", from, 1, self.steps)?;
        }
        match (self.loss, self.huber_delta) {
            (TrainingLoss::Huber, Some(delta)) => positive_up_to("huber_delta", delta, 1e6)?,
            (TrainingLoss::Huber, None) => return Err("loss = \"huber\" needs huber_delta".into()),
            (TrainingLoss::Mse, Some(_)) => return Err("huber_delta is for loss = \"huber\" only".into()),
            (TrainingLoss::Mse, None) => {}
        }
        // 0 = the machine's available memory.
        in_range("memory_limit_gib", self.memory_limit_gib, 0.0, 1e6)
    }

    /// Whether the weights after `step` are kept as a snapshot.
    pub fn snapshot_due(&self, step: u64) -> bool {
        (self.snapshot_every > 0 && step.is_multiple_of(self.snapshot_every)) || self.snapshot_at.contains(&step)
    }

    /// Learning rate at `step`: lr0 * (lr1 / lr0)^(min(step, decay) / decay), times
    /// (step + 1) / warmup during the warm-up.
    pub fn learning_rate_at(&self, step: u64) -> f64 {
        let [a, b] = self.learning_rate;
        let warm = if step < self.warmup_steps {
            (step + 1) as f64 / self.warmup_steps as f64
        } else {
            1.0
        };
        let decay = self.decay_length();
        warm * a * (b / a).powf(step.min(decay) as f64 / decay as f64)
    }

    /// Steps the learning rate decays over (`decay_steps`, or all of them).
    pub fn decay_length(&self) -> u64 {
        self.decay_steps.unwrap_or(self.steps)
    }

    /// Whether this budget continues a run trained under `earlier`: more (or as many) steps,
    /// every other setting equal, and the same learning rate at every step `earlier` took.
    /// Weight averaging may be added from a step at or past `earlier`'s end, which changes
    /// none of the steps it took.
    pub fn extends(&self, earlier: &TrainConfig) -> bool {
        let averages_only_new_steps =
            earlier.average_weights_from.is_none() && self.average_weights_from.is_some_and(|f| f >= earlier.steps);
        let same_rest = TrainConfig {
            steps: earlier.steps,
            decay_steps: earlier.decay_steps,
            average_weights_from: if averages_only_new_steps {
                None
            } else {
                self.average_weights_from
            },
            ..self.clone()
        } == *earlier;
        self.steps >= earlier.steps && self.decay_length() == earlier.decay_length() && same_rest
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The shortest HGN config: every other key at its default.
    const MINIMAL_HGN: &str = "name = \"x\"\narchitecture = \"hgn\"\nmessage_passing = 2\nobstacles = \"normals\"\n";

    fn parse(text: &str) -> Result<ModelConfig, String> {
        dataset::config_file::parse(text)
    }

    #[test]
    fn every_shipped_model_config_reads_and_writes_back_the_same() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/model");
        let mut seen = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let config = ModelConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            let again = parse(&toml::to_string(&config).unwrap()).unwrap();
            assert_eq!(again, config, "{}", path.display());
            seen += 1;
        }
        assert!(seen >= 4, "hgn, hgn-small, gns, gns-ghost");
    }

    #[test]
    fn a_key_of_the_other_architecture_is_refused_with_whose_it_is() {
        let hgn = MINIMAL_HGN;
        let gns = "name = \"x\"\narchitecture = \"gns\"\nmessage_passing = 2\nobstacles = \"normals\"\n";
        let config = parse(hgn).unwrap();
        assert_eq!(config.shape(), "HGN M=2 L=4 width=128");
        assert_eq!(config.obstacles(), ObstacleInput::Normals);
        let cases = [
            (format!("{gns}levels = 3\n"), "levels is an HGN setting"),
            (format!("{hgn}ghost_range_radii = 5.0\n"), "HGN has none"),
            (
                gns.replace("\"normals\"", "\"none\"") + "ghost_range_radii = 5.0\n",
                "only with obstacles",
            ),
            (hgn.replace("\"normals\"", "\"ghost-particles\""), "GNS baseline"),
            (format!("{hgn}level = 3\n"), "unknown field `level`"),
        ];
        for (text, expected) in cases {
            let e = parse(&text).unwrap_err();
            assert!(e.contains(expected), "{text}: {e}");
        }
        let ghost = parse(&gns.replace("\"normals\"", "\"ghost-particles\"")).unwrap();
        assert_eq!(
            ghost.network,
            NetworkConfig::Gns(GnsConfig {
                message_passing: 2,
                obstacles: GnsObstacles::GhostParticles { range_radii: 10.0 }
            })
        );
        assert_eq!(ghost.without_obstacles().obstacles(), ObstacleInput::None);
    }

    /// `text`, written to a file `name`, is refused by `ModelConfig::load` with an error that
    /// holds every `expected` piece.
    fn refused_on_load(name: &str, text: &str, expected: &[&str]) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let e = ModelConfig::load(&path).unwrap_err().to_string();
        for piece in expected {
            assert!(e.contains(piece), "{piece} not in: {e}");
        }
    }

    /// The shipped laptop budget, `configs/train/quick.toml`.
    fn quick_budget() -> TrainConfig {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/train/quick.toml");
        dataset::config_file::parse(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn walls_project_by_default_none_round_trips_and_an_unknown_value_is_refused() {
        let hgn = MINIMAL_HGN;
        assert_eq!(parse(hgn).unwrap().walls, Walls::Project);
        let free = parse(&format!("{hgn}walls = \"none\"\n")).unwrap();
        assert_eq!(free.walls, Walls::None);
        assert_eq!(parse(&toml::to_string(&free).unwrap()).unwrap(), free);
        assert!(!toml::to_string(&parse(hgn).unwrap()).unwrap().contains("walls"));
        refused_on_load(
            "hgn-bounce.toml",
            &format!("{hgn}walls = \"bounce\"\n"),
            &["hgn-bounce.toml", "walls", "bounce", "`project` or `none`"],
        );
    }

    #[test]
    fn obstacle_contact_is_none_by_default_project_round_trips_and_an_unknown_value_is_refused() {
        let hgn = MINIMAL_HGN;
        assert_eq!(parse(hgn).unwrap().obstacle_contact, ObstacleContact::None);
        let held = parse(&format!("{hgn}obstacle_contact = \"project\"\n")).unwrap();
        assert_eq!(held.obstacle_contact, ObstacleContact::Project);
        assert_eq!(parse(&toml::to_string(&held).unwrap()).unwrap(), held);
        assert!(
            !toml::to_string(&parse(hgn).unwrap())
                .unwrap()
                .contains("obstacle_contact")
        );
        refused_on_load(
            "hgn-stick.toml",
            &format!("{hgn}obstacle_contact = \"stick\"\n"),
            &["hgn-stick.toml", "obstacle_contact", "stick", "`none` or `project`"],
        );
    }

    #[test]
    fn precision_reads_f32_by_default_and_an_unknown_one_is_refused_with_the_file_and_key() {
        let hgn = MINIMAL_HGN;
        assert_eq!(parse(hgn).unwrap().precision, Precision::F32);
        let bf16 = parse(&format!("{hgn}precision = \"bf16\"\n")).unwrap();
        assert_eq!(bf16.precision, Precision::Bf16);
        assert!(toml::to_string(&bf16).unwrap().contains("precision = \"bf16\""));
        assert!(
            !toml::to_string(&parse(hgn).unwrap()).unwrap().contains("precision"),
            "f32 is left out, so configs and checkpoints written before the key read and write the same"
        );
        refused_on_load(
            "hgn-fp8.toml",
            &format!("{hgn}precision = \"fp8\"\n"),
            &["hgn-fp8.toml", "precision", "fp8", "`f32` or `bf16`"],
        );
    }

    #[test]
    fn normal_reach_is_zero_by_default_round_trips_and_needs_the_normals() {
        let hgn = MINIMAL_HGN;
        assert_eq!(parse(hgn).unwrap().normal_reach, 0);
        assert!(!toml::to_string(&parse(hgn).unwrap()).unwrap().contains("normal_reach"));
        let reach = parse(&format!("{hgn}normal_reach = 2\n")).unwrap();
        assert_eq!(reach.normal_reach, 2);
        assert_eq!(parse(&toml::to_string(&reach).unwrap()).unwrap(), reach);
        assert_eq!(
            reach.feature_width(),
            parse(hgn).unwrap().feature_width(),
            "the same three numbers"
        );
        assert_eq!(reach.clone().without_obstacles().normal_reach, 0);
        let blind = hgn.replace("\"normals\"", "\"none\"");
        refused_on_load(
            "hgn-blind.toml",
            &format!("{blind}normal_reach = 2\n"),
            &["hgn-blind.toml", "normal_reach", "obstacles = \"normals\""],
        );
        refused_on_load(
            "hgn-far.toml",
            &format!("{hgn}normal_reach = 9\n"),
            &["hgn-far.toml", "normal_reach"],
        );
    }

    #[test]
    fn the_loss_is_mse_by_default_and_huber_needs_its_delta() {
        let run = quick_budget();
        assert_eq!(run.loss, TrainingLoss::Mse);
        assert!(
            !toml::to_string(&run).unwrap().contains("loss"),
            "mse is left out of written budgets"
        );
        let huber = TrainConfig {
            loss: TrainingLoss::Huber,
            huber_delta: Some(1.0),
            ..run.clone()
        };
        huber.validate().unwrap();
        let text = toml::to_string(&huber).unwrap();
        assert!(text.contains("loss = \"huber\""), "{text}");
        assert_eq!(dataset::config_file::parse::<TrainConfig>(&text).unwrap(), huber);
        for (bad, key) in [
            (
                TrainConfig {
                    huber_delta: None,
                    ..huber.clone()
                },
                "huber_delta",
            ),
            (
                TrainConfig {
                    huber_delta: Some(-1.0),
                    ..huber.clone()
                },
                "huber_delta",
            ),
            (
                TrainConfig {
                    huber_delta: Some(f64::NAN),
                    ..huber.clone()
                },
                "huber_delta",
            ),
            (
                TrainConfig {
                    loss: TrainingLoss::Mse,
                    ..huber.clone()
                },
                "huber_delta",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
        let e = dataset::config_file::parse::<TrainConfig>(&text.replace("\"huber\"", "\"l1\"")).unwrap_err();
        assert!(e.to_string().contains("l1"), "{e}");
    }

    #[test]
    fn the_rate_decays_over_decay_steps_then_holds_and_only_such_a_budget_extends_a_run() {
        let run = quick_budget();
        let [a, b] = run.learning_rate;
        let on = TrainConfig {
            steps: 3 * run.steps,
            decay_steps: Some(run.steps),
            ..run.clone()
        };
        on.validate().unwrap();
        for step in [0, run.steps / 2, run.steps - 1] {
            assert_eq!(on.learning_rate_at(step), run.learning_rate_at(step), "step {step}");
        }
        for step in [run.steps, 2 * run.steps, 3 * run.steps - 1] {
            assert!(
                (on.learning_rate_at(step) - b).abs() <= 1e-12 * b,
                "held at {b} (from {a})"
            );
        }
        assert!(on.extends(&run) && run.extends(&run));
        let refused = [
            TrainConfig {
                steps: 3 * run.steps,
                ..run.clone()
            },
            TrainConfig {
                steps: run.steps / 2,
                decay_steps: Some(run.steps),
                ..run.clone()
            },
            TrainConfig {
                learning_rate: [a, b / 2.0],
                ..on.clone()
            },
            TrainConfig {
                seed: run.seed + 1,
                ..on.clone()
            },
        ];
        for other in refused {
            assert!(!other.extends(&run), "{other:?}");
        }
        // Averaging may start where the earlier run ended, not within its steps.
        let averaged_from = |from: u64| TrainConfig {
            average_weights_from: Some(from),
            ..on.clone()
        };
        assert!(averaged_from(run.steps).extends(&run));
        assert!(!averaged_from(run.steps - 1).extends(&run));
        assert!(averaged_from(run.steps).extends(&averaged_from(run.steps)));
        for bad in [0, 3 * run.steps + 1] {
            let e = averaged_from(bad).validate().unwrap_err();
            assert!(e.contains("average_weights_from"), "{e}");
        }
        let e = TrainConfig {
            decay_steps: Some(4 * run.steps),
            ..on
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("decay_steps"), "{e}");
    }

    #[test]
    fn sizes_no_machine_can_build_and_non_finite_rates_are_refused_naming_the_key() {
        let hgn = MINIMAL_HGN;
        for (text, key) in [
            (format!("{hgn}type_embedding = -1\n"), "type_embedding"),
            (format!("{hgn}latent = 1000000000\n"), "latent"),
            (format!("{hgn}levels = 1000000000\n"), "levels"),
            (
                hgn.replace("message_passing = 2", "message_passing = 1000000000"),
                "message_passing",
            ),
            (format!("{hgn}radius = inf\n"), "radius"),
            (format!("{hgn}radius = 1e-9\n"), "radius"),
        ] {
            let e = parse(&text).and_then(|c| c.validate()).unwrap_err();
            assert!(e.contains(key), "{text}: {e}");
        }
        let train = quick_budget();
        train.validate().unwrap();
        for (edit, key) in [
            (
                TrainConfig {
                    learning_rate: [f64::INFINITY, 1e-4],
                    ..train.clone()
                },
                "learning_rate[0]",
            ),
            (
                TrainConfig {
                    learning_rate: [1e-3, 1e300],
                    ..train.clone()
                },
                "learning_rate[1]",
            ),
            (
                TrainConfig {
                    noise_std: f32::INFINITY,
                    ..train.clone()
                },
                "noise_std",
            ),
            (
                TrainConfig {
                    memory_limit_gib: f64::NAN,
                    ..train.clone()
                },
                "memory_limit_gib",
            ),
            (
                TrainConfig {
                    memory_limit_gib: -5.0,
                    ..train.clone()
                },
                "memory_limit_gib",
            ),
            (
                TrainConfig {
                    pushforward_steps: 1000,
                    ..train.clone()
                },
                "pushforward_steps",
            ),
        ] {
            let e = edit.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
    }
}
