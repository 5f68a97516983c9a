//! A learned simulator: a model config, its normalisation, its weights, and the two steps of a
//! prediction: `prepare` (features and graph, plain Rust) and `forward` (the network, tch).

use std::path::Path;

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::checkpoint::{self, CheckpointError};
use crate::config::{
    ModelConfig, NetworkConfig, OBSTACLE_TYPE, ObstacleContact, ObstacleInput, Precision, TYPES, Walls,
};
use crate::features::{History, Normaliser, SceneStatics, particle_features, wall_distances};
use crate::ghost::GhostSelector;
use crate::gns::{Gns, GnsGraph, GnsObstacles};
use crate::grid::HierarchicalGrid;
use crate::hgn::{Hgn, HgnGraph};
use crate::neighbours::radius_graph;
use crate::profile::section;

// One network per simulator, never moved: its size does not matter.
#[allow(clippy::large_enum_variant)]
enum Network {
    Hgn(Hgn),
    Gns(Gns),
}

pub enum Graph {
    Hgn(HgnGraph),
    Gns(GnsGraph),
}

/// Everything the network reads for one frame, on the model's device.
pub struct Prepared {
    pub features: Tensor,
    pub types: Tensor,
    pub graph: Graph,
    /// Particles that move (rows of the prediction).
    pub simulated: usize,
}

impl Prepared {
    /// Edges of the graph (all levels for HGN): the size that drives time and memory.
    pub fn edges(&self) -> usize {
        match &self.graph {
            Graph::Hgn(g) => g.sizes().edges.iter().sum::<usize>() + g.sizes().pairs,
            Graph::Gns(g) => g.edges,
        }
    }

    /// Graph nodes (particles + cells for HGN, particles + ghosts for GNS).
    pub fn nodes(&self) -> usize {
        match &self.graph {
            Graph::Hgn(g) => g.sizes().particles + g.sizes().cells.iter().sum::<usize>(),
            Graph::Gns(g) => g.nodes as usize,
        }
    }
}

pub struct LearnedSimulator {
    pub config: ModelConfig,
    pub normaliser: Normaliser,
    pub vs: nn::VarStore,
    embedding: nn::Embedding,
    network: Network,
}

impl LearnedSimulator {
    /// The unlearned projections its config asks for after an update: steps into obstacles cut
    /// at their surface (`obstacle_contact = "project"`), escaped particles moved back onto
    /// the domain's box (`walls = "project"`).
    pub fn project(&self, statics: &SceneStatics, history: &mut History) {
        if self.config.obstacle_contact == ObstacleContact::Project {
            let grid = &statics.normal_grid;
            let inside = grid.interior(statics.domain_min, statics.domain_max);
            crate::contact::project_out_of_obstacles(history, grid, &inside);
        }
        if self.config.walls == Walls::Project {
            history.project_into_box(statics.domain_min, statics.domain_max);
        }
    }

    pub fn new(config: ModelConfig, normaliser: Normaliser, device: Device) -> LearnedSimulator {
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let embedding = nn::embedding(
            &root / "type_embedding",
            TYPES,
            config.type_embedding,
            Default::default(),
        );
        let input = config.feature_width() + config.type_embedding;
        if config.precision == Precision::Bf16 && !crate::runtime::native_bf16(device) {
            tracing::warn!(
                "{}: bf16 on a CPU without native bf16 (AVX512-BF16 or AMX): libtorch emulates it, 25-60x slower than f32",
                config.name
            );
        }
        let kind = config.precision.kind();
        let network = match config.network {
            NetworkConfig::Hgn(h) => Network::Hgn(Hgn::new(&root / "hgn", input, config.latent, h, kind)),
            NetworkConfig::Gns(g) => Network::Gns(Gns::new(&root / "gns", input, config.latent, g, kind)),
        };
        LearnedSimulator {
            config,
            normaliser,
            vs,
            embedding,
            network,
        }
    }

    /// Loads `<stem>.safetensors` with its config and statistics from `<stem>.json`; a
    /// checkpoint folder (`best/`, `last/`) stands for its `model` stem.
    pub fn load(path: &Path, device: Device) -> Result<LearnedSimulator, CheckpointError> {
        let folder_stem;
        let stem = if path.is_dir() {
            folder_stem = path.join("model");
            &folder_stem
        } else {
            path
        };
        let meta = checkpoint::read_meta(stem)?;
        let mut model = LearnedSimulator::new(meta.model, meta.normaliser, device);
        checkpoint::load_weights(&mut model.vs, stem)?;
        Ok(model)
    }

    /// The same weights computing in another precision (the study's precision points).
    pub fn with_precision(&self, precision: Precision) -> LearnedSimulator {
        self.with_config(ModelConfig {
            precision,
            ..self.config.clone()
        })
    }

    /// The same weights rolling out with other walls (the study's `walls` points).
    pub fn with_walls(&self, walls: Walls) -> LearnedSimulator {
        self.with_config(ModelConfig {
            walls,
            ..self.config.clone()
        })
    }

    /// A second model with these weights (training's averaged copy).
    pub fn duplicate(&self) -> LearnedSimulator {
        self.with_config(self.config.clone())
    }

    /// These weights under `config`, which must build the same network's variables.
    fn with_config(&self, config: ModelConfig) -> LearnedSimulator {
        let mut other = LearnedSimulator::new(config, self.normaliser, self.device());
        other.vs.copy(&self.vs).expect("the same network's variables");
        other
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    pub fn parameters(&self) -> i64 {
        self.vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
    }

    /// Features and graph for the frame `history` ends at. `origin` places HGN's grid (the
    /// training jitter); GNS ignores it.
    pub fn prepare(
        &self,
        statics: &SceneStatics,
        history: &History,
        origin: [f64; 3],
        ghosts: Option<&GhostSelector>,
    ) -> Prepared {
        let c = &self.config;
        let device = self.device();
        let n = history.particles();
        let mut features = section("features", || particle_features(c, &self.normaliser, statics, history));
        let mut types = statics.types.clone();
        let graph = match c.network {
            NetworkConfig::Hgn(h) => {
                let grid = section("graph: hierarchical grid", || {
                    HierarchicalGrid::build(&history.positions, c.radius as f64, h.levels, origin)
                });
                Graph::Hgn(section("graph: to tensors", || HgnGraph::new(&grid, n, device)))
            }
            NetworkConfig::Gns(g) => {
                let mut nodes = history.positions.clone();
                if let GnsObstacles::GhostParticles { range_radii } = g.obstacles {
                    let selector;
                    let ghosts = match ghosts {
                        Some(g) => g,
                        None => {
                            selector = self.ghost_selector(statics).expect("a ghost-particle model");
                            &selector
                        }
                    };
                    let range = range_radii * c.radius;
                    for i in ghosts.select(&statics.obstacle_surface, &history.positions, range) {
                        let p = statics.obstacle_surface[i as usize];
                        nodes.push(p);
                        types.push(OBSTACLE_TYPE);
                        // A static particle: zero velocities, normalised like the others.
                        for _ in 0..c.history {
                            features.extend(
                                (0..3).map(|k| -self.normaliser.velocity_mean[k] / self.normaliser.velocity_std[k]),
                            );
                        }
                        features.extend(wall_distances(p, statics, c.wall_clamp()));
                    }
                }
                let (senders, receivers) = section("graph: radius graph", || radius_graph(&nodes, c.radius));
                Graph::Gns(section("graph: to tensors", || {
                    GnsGraph::new(&nodes, n, &senders, &receivers, c.radius, device)
                }))
            }
        };
        Prepared {
            features: Tensor::from_slice(&features)
                .view([types.len() as i64, c.feature_width()])
                .to(device),
            types: Tensor::from_slice(&types).to(device),
            graph,
            simulated: n,
        }
    }

    /// The ghost-particle bucketing of a scene, for models that use it: built once per scene
    /// and passed to `prepare` for every frame.
    pub fn ghost_selector(&self, statics: &SceneStatics) -> Option<GhostSelector> {
        (self.config.obstacles() == ObstacleInput::GhostParticles)
            .then(|| GhostSelector::new(&statics.obstacle_surface, self.config.radius as f64))
    }

    fn node_inputs(&self, p: &Prepared) -> Tensor {
        Tensor::cat(&[p.features.shallow_clone(), self.embedding.forward(&p.types)], 1)
    }

    /// Forward and backward of `loss_of(normalised accelerations)`: gradients accumulate into
    /// the weights. With `checkpoint`, GNS keeps only each interaction step's inputs and
    /// recomputes the rest in the backward pass (HGN has no use for it). Returns the loss.
    pub fn backward(&self, p: &Prepared, checkpoint: bool, loss_of: &dyn Fn(&Tensor) -> Tensor) -> Tensor {
        match (&self.network, &p.graph) {
            (Network::Gns(net), Graph::Gns(g)) if checkpoint && p.simulated > 0 => {
                net.backward_checkpointed(&self.node_inputs(p), g, loss_of)
            }
            _ => {
                let loss = loss_of(&self.forward(p));
                section("training: backward", || loss.backward());
                loss
            }
        }
    }

    /// Normalised accelerations of the simulated particles, [simulated, 3].
    pub fn forward(&self, p: &Prepared) -> Tensor {
        if p.simulated == 0 {
            return Tensor::zeros([0, 3], (Kind::Float, self.device()));
        }
        let nodes = self.node_inputs(p);
        match (&self.network, &p.graph) {
            (Network::Hgn(net), Graph::Hgn(g)) => net.forward(&nodes, g),
            (Network::Gns(net), Graph::Gns(g)) => net.forward(&nodes, g),
            _ => unreachable!("a graph is prepared by the same model"),
        }
    }

    /// Denormalised accelerations (frame units) for the frame `history` ends at, no gradients.
    pub fn accelerations(
        &self,
        statics: &SceneStatics,
        history: &History,
        ghosts: Option<&GhostSelector>,
    ) -> Vec<[f32; 3]> {
        let prepared = self.prepare(statics, history, [0.0; 3], ghosts);
        let out = tch::no_grad(|| self.forward(&prepared));
        section("output to frame units", || {
            let flat: Vec<f32> =
                Vec::<f32>::try_from(out.to_kind(Kind::Float).to(Device::Cpu).flatten(0, -1)).expect("f32 output");
            flat.chunks_exact(3)
                .map(|a| self.normaliser.denormalise_acceleration([a[0], a[1], a[2]]))
                .collect()
        })
    }
}
