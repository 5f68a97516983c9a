//! The GNS baseline (Sanchez-Gonzalez et al. 2020) as the paper ran it (section 4): a radius
//! graph of R, an encoder, interaction-network steps with residuals, a decoder; one hidden
//! layer per MLP.

use tch::nn::{self, Module};
use tch::{Device, Tensor};

use crate::fcn::{gathered, rows, scatter_sum, Fcn};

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
    pub fn new(positions: &[[f32; 3]], simulated: usize, senders: &[i64], receivers: &[i64], radius: f32, device: Device) -> GnsGraph {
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
    pub fn new(p: nn::Path, input: i64, latent: i64, steps: usize) -> Gns {
        let fcn = |name: String, i: i64| Fcn::new(&p / name, i, latent, latent, true);
        Gns {
            node_encoder: fcn("node_encoder".into(), input),
            edge_encoder: fcn("edge_encoder".into(), 4),
            edge_updates: (0..steps).map(|k| fcn(format!("edge{k}"), 3 * latent)).collect(),
            node_updates: (0..steps).map(|k| fcn(format!("node{k}"), 2 * latent)).collect(),
            decoder: Fcn::new(&p / "decoder", latent, latent, 3, false),
        }
    }

    /// `nodes`: [nodes, input]. Returns the accelerations of the simulated nodes, [simulated, 3].
    pub fn forward(&self, nodes: &Tensor, g: &GnsGraph) -> Tensor {
        let mut v = self.node_encoder.forward(nodes);
        let mut e = self.edge_encoder.forward(&g.edge_features);
        for (fe, fv) in self.edge_updates.iter().zip(&self.node_updates) {
            let e_new = fe.forward_parts(&[rows(&e), gathered(&v, &g.senders), gathered(&v, &g.receivers)]);
            let incoming = scatter_sum(&e_new, &g.receivers, g.nodes);
            let v_new = fv.forward_parts(&[rows(&v), rows(&incoming)]);
            e = e + e_new;
            v = v + v_new;
        }
        self.decoder.forward(&v.narrow(0, 0, g.simulated))
    }
}
