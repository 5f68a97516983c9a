//! The GNS baseline (Sanchez-Gonzalez et al. 2020) as the paper ran it (section 4): a radius
//! graph of R, an encoder, interaction-network steps with residuals, a decoder; one hidden
//! layer per MLP.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::fcn::{Fcn, gathered, rows, scatter_sum};
use crate::profile::section;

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

/// A radius graph as tensors; the first `simulated` nodes are the particles that move, any
/// after them are static obstacle (ghost) particles.
pub struct GnsGraph {
    pub nodes: i64,
    pub simulated: i64,
    senders: Tensor,
    receivers: Tensor,
    /// (x_sender - x_receiver) / R and its norm: [edges, 4].
    edge_features: Tensor,
    pub edges: usize,
}

impl GnsGraph {
    pub fn new(
        positions: &[[f32; 3]],
        simulated: usize,
        senders: &[i64],
        receivers: &[i64],
        radius: f32,
        device: Device,
    ) -> GnsGraph {
        let mut feats = Vec::with_capacity(senders.len() * 4);
        for (&s, &r) in senders.iter().zip(receivers) {
            let (a, b) = (positions[s as usize], positions[r as usize]);
            let d: [f32; 3] = std::array::from_fn(|k| (a[k] - b[k]) / radius);
            feats.extend(d);
            feats.push((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
        }
        GnsGraph {
            nodes: positions.len() as i64,
            simulated: simulated as i64,
            senders: Tensor::from_slice(senders).to(device),
            receivers: Tensor::from_slice(receivers).to(device),
            edge_features: Tensor::from_slice(&feats).view([-1, 4]).to(device),
            edges: senders.len(),
        }
    }
}

pub struct Gns {
    node_encoder: Fcn,
    edge_encoder: Fcn,
    edge_updates: Vec<Fcn>,
    node_updates: Vec<Fcn>,
    decoder: Fcn,
}

impl Gns {
    /// `kind`: what the layers compute in (`Precision::kind`).
    pub fn new(p: nn::Path, input: i64, latent: i64, config: GnsConfig, kind: Kind) -> Gns {
        let steps = config.message_passing;
        let fcn = |name: String, i: i64| Fcn::new(&p / name, i, latent, latent, true, kind);
        Gns {
            node_encoder: fcn("node_encoder".into(), input),
            edge_encoder: fcn("edge_encoder".into(), 4),
            edge_updates: (0..steps).map(|k| fcn(format!("edge{k}"), 3 * latent)).collect(),
            node_updates: (0..steps).map(|k| fcn(format!("node{k}"), 2 * latent)).collect(),
            decoder: Fcn::new(&p / "decoder", latent, latent, 3, false, kind),
        }
    }

    /// `nodes`: [nodes, input]. Returns the accelerations of the simulated nodes, [simulated, 3].
    pub fn forward(&self, nodes: &Tensor, g: &GnsGraph) -> Tensor {
        let (mut v, mut e) = section("network: encoder", || self.encode(nodes, g));
        for k in 0..self.edge_updates.len() {
            (v, e) = section("network: message passing", || self.interact(k, &v, &e, g));
        }
        section("network: decoder", || {
            self.decoder.forward(&v.narrow(0, 0, g.simulated))
        })
    }

    fn encode(&self, nodes: &Tensor, g: &GnsGraph) -> (Tensor, Tensor) {
        (
            self.node_encoder.forward(nodes),
            self.edge_encoder.forward(&g.edge_features),
        )
    }

    /// Interaction step `k`, with residuals on nodes and edges.
    fn interact(&self, k: usize, v: &Tensor, e: &Tensor, g: &GnsGraph) -> (Tensor, Tensor) {
        let e_new = self.edge_updates[k].forward_parts(&[rows(e), gathered(v, &g.senders), gathered(v, &g.receivers)]);
        let incoming = scatter_sum(&e_new, &g.receivers, g.nodes);
        let v_new = self.node_updates[k].forward_parts(&[rows(v), rows(&incoming)]);
        (v + v_new, e + e_new)
    }

    /// A training pass with activation checkpointing: the forward keeps only each interaction
    /// step's inputs, and the backward recomputes one step at a time from them. The same
    /// gradients as `loss(forward).backward()` (tested) for about one more forward of time and
    /// a fraction of the memory (GNS on packed frames needs ~20 GiB without it). Returns the loss.
    pub fn backward_checkpointed(&self, nodes: &Tensor, g: &GnsGraph, loss_of: &dyn Fn(&Tensor) -> Tensor) -> Tensor {
        let steps = self.edge_updates.len();
        let mut states = Vec::with_capacity(steps + 1);
        tch::no_grad(|| {
            states.push(self.encode(nodes, g));
            for k in 0..steps {
                let (v, e) = &states[k];
                let next = self.interact(k, v, e, g);
                states.push(next);
            }
        });
        let (v_last, e_last) = states.pop().expect("the last state");
        let v_leaf = v_last.set_requires_grad(true);
        let loss = loss_of(&self.decoder.forward(&v_leaf.narrow(0, 0, g.simulated)));
        loss.backward();
        // The decoder reads nodes only: the last edge state gets no gradient.
        let (mut grad_v, mut grad_e) = (v_leaf.grad(), e_last.zeros_like());
        for k in (0..steps).rev() {
            let (v, e) = states.pop().expect("one state per step");
            let (v_in, e_in) = (v.set_requires_grad(true), e.set_requires_grad(true));
            let (v_out, e_out) = self.interact(k, &v_in, &e_in, g);
            ((v_out * &grad_v).sum(Kind::Float) + (e_out * &grad_e).sum(Kind::Float)).backward();
            (grad_v, grad_e) = (v_in.grad(), e_in.grad());
        }
        let (v0, e0) = self.encode(nodes, g);
        ((v0 * &grad_v).sum(Kind::Float) + (e0 * &grad_e).sum(Kind::Float)).backward();
        loss
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::VarStore;

    #[test]
    fn checkpointed_training_gives_the_gradients_of_the_plain_backward_pass() {
        tch::manual_seed(8);
        let vs = VarStore::new(Device::Cpu);
        let config = GnsConfig {
            message_passing: 3,
            obstacles: GnsObstacles::None,
        };
        let gns = Gns::new(vs.root() / "gns", 5, 16, config, Kind::Float);
        let positions: Vec<[f32; 3]> = (0..30)
            .map(|i| [0.01 * i as f32, 0.005 * (i % 7) as f32, 0.0])
            .collect();
        let (senders, receivers) = crate::neighbours::radius_graph(&positions, 0.035);
        let g = GnsGraph::new(&positions, 24, &senders, &receivers, 0.035, Device::Cpu);
        let nodes = Tensor::randn([30, 5], (Kind::Float, Device::Cpu));
        let target = Tensor::randn([24, 3], (Kind::Float, Device::Cpu));
        let loss_of = |a: &Tensor| (a - &target).square().mean(Kind::Float);
        let grads = || -> Vec<Tensor> {
            let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
            vars.sort_by(|a, b| a.0.cmp(&b.0));
            vars.iter().map(|(_, v)| v.grad().copy()).collect()
        };
        let zero = || vs.trainable_variables().into_iter().for_each(|mut v| v.zero_grad());

        let plain = loss_of(&gns.forward(&nodes, &g));
        plain.backward();
        let a = grads();
        zero();
        let checkpointed = gns.backward_checkpointed(&nodes, &g, &loss_of);
        let b = grads();
        assert!((plain.double_value(&[]) - checkpointed.double_value(&[])).abs() < 1e-6);
        for (x, y) in a.iter().zip(&b) {
            let scale = x.abs().max().double_value(&[]).max(1e-6);
            let diff = (x - y).abs().max().double_value(&[]);
            assert!(diff <= 1e-4 * scale, "gradient differs by {diff} (scale {scale})");
        }
    }
}
