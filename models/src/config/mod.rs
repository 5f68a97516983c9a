//! Model configs (`configs/model/*.toml`) and training budgets (`configs/train/*.toml`, in `train`), read
//! as `dataset::config_file` reads every config: unknown keys are errors.

use dataset::config_file::{ConfigFile, in_range, positive_up_to};
use serde::{Deserialize, Serialize};

use crate::gns::{GnsConfig, GnsObstacles};
use crate::hgn::HgnConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Architecture {
    /// The paper's hierarchical graph network.
    Hgn,
    /// Graph network simulator (Sanchez-Gonzalez et al. 2020) on a radius graph.
    Gns,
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

/// Zero, or the default variant: left out of a written config.
/// Whether a value is its default: a serde helper that leaves such keys out of a written config.
pub fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// The largest model `validate` lets through (a width of 10^9 asked libtorch for 48 GB).
pub const MAX_PARAMETERS: f64 = 2e8;

/// Particle types the embedding knows: the three materials and, for the ghost-particle GNS,
/// static obstacle particles.
pub const TYPES: i64 = 4;
pub const OBSTACLE_TYPE: i64 = 3;

mod defaults {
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

impl ConfigFile for ModelConfig {
    fn check(&self) -> Result<(), String> {
        self.validate()
    }
}

#[cfg(test)]
mod tests;
