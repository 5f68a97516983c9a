//! The hierarchical graph network (paper section 3.2, steps 0-12 of its figure 2).

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::fcn::{Fcn, gathered, rows, scatter_sum};
use crate::grid::HierarchicalGrid;

/// A hierarchical grid as tensors on the model's device.
pub struct HgnGraph {
    pub particles: i64,
    pair_particle: Tensor,
    pair_cell: Tensor,
    pair_weight: Tensor,
    pair_offset: Tensor,
    levels: Vec<LevelTensors>,
    links: Vec<LinkTensors>,
    sizes: GraphSizes,
}

struct LevelTensors {
    cells: i64,
    src: Tensor,
    dst: Tensor,
    dir: Tensor,
}

struct LinkTensors {
    parent: Tensor,
    offset: Tensor,
}

/// Row counts of every stage: the sizes that drive time and memory.
#[derive(Debug, Clone, Default)]
pub struct GraphSizes {
    pub particles: usize,
    pub pairs: usize,
    pub cells: Vec<usize>,
    pub edges: Vec<usize>,
}

fn i64s(v: &[i64], device: Device) -> Tensor {
    Tensor::from_slice(v).to(device)
}

fn f32s(v: &[f32], cols: i64, device: Device) -> Tensor {
    Tensor::from_slice(v).view([-1, cols]).to(device)
}

impl HgnGraph {
    pub fn new(grid: &HierarchicalGrid, particles: usize, device: Device) -> HgnGraph {
        let p = &grid.pairs;
        HgnGraph {
            particles: particles as i64,
            pair_particle: i64s(&p.particle, device),
            pair_cell: i64s(&p.cell, device),
            pair_weight: f32s(&p.weight, 1, device),
            pair_offset: f32s(&p.offset, 3, device),
            levels: grid
                .levels
                .iter()
                .map(|l| LevelTensors {
                    cells: l.cells.len() as i64,
                    src: i64s(&l.edge_src, device),
                    dst: i64s(&l.edge_dst, device),
                    dir: f32s(&l.edge_dir, 3, device),
                })
                .collect(),
            links: grid
                .links
                .iter()
                .map(|l| LinkTensors {
                    parent: i64s(&l.parent, device),
                    offset: f32s(&l.offset, 3, device),
                })
                .collect(),
            sizes: GraphSizes {
                particles,
                pairs: p.particle.len(),
                cells: grid.levels.iter().map(|l| l.cells.len()).collect(),
                edges: grid.levels.iter().map(|l| l.edge_src.len()).collect(),
            },
        }
    }

    pub fn sizes(&self) -> &GraphSizes {
        &self.sizes
    }
}

/// M iterations of cell <-> cell message passing on one level (the paper's figure 5). The
/// first iteration replaces the edge features, the others update them with a residual.
pub struct MessagePassing {
    edge: Vec<Fcn>,
    node: Vec<Fcn>,
}

impl MessagePassing {
    fn new(p: nn::Path, latent: i64, iterations: usize) -> MessagePassing {
        let edge = (0..iterations)
            .map(|k| {
                let edge_in = if k == 0 { 3 } else { latent };
                Fcn::new(&p / format!("edge{k}"), 2 * latent + edge_in, latent, latent, true)
            })
            .collect();
        let node = (0..iterations)
            .map(|k| Fcn::new(&p / format!("node{k}"), 2 * latent, latent, latent, true))
            .collect();
        MessagePassing { edge, node }
    }

    fn forward(&self, cells: &Tensor, level: &LevelTensors) -> Tensor {
        let mut c = cells.shallow_clone();
        let mut e = level.dir.shallow_clone();
        for (k, (fe, fc)) in self.edge.iter().zip(&self.node).enumerate() {
            let msg = fe.forward_parts(&[gathered(&c, &level.src), gathered(&c, &level.dst), rows(&e)]);
            e = if k == 0 { msg.shallow_clone() } else { e + &msg };
            let incoming = scatter_sum(&msg, &level.dst, level.cells);
            c = &c + fc.forward_parts(&[rows(&c), rows(&incoming)]);
        }
        c
    }
}

pub struct Hgn {
    encoder: Fcn,
    particle_to_grid: Fcn,
    down: Vec<MessagePassing>,
    fine_to_coarse: Vec<Fcn>,
    coarse_to_fine: Vec<Fcn>,
    up: Vec<MessagePassing>,
    grid_to_particle: Fcn,
    decoder: Fcn,
}

impl Hgn {
    pub fn new(p: nn::Path, input: i64, latent: i64, levels: usize, iterations: usize) -> Hgn {
        let fcn = |name: String, i: i64| Fcn::new(&p / name, i, latent, latent, true);
        Hgn {
            encoder: fcn("encoder".into(), input),
            particle_to_grid: fcn("particle_to_grid".into(), latent + 3),
            down: (0..levels)
                .map(|l| MessagePassing::new(&p / format!("down{l}"), latent, iterations))
                .collect(),
            fine_to_coarse: (1..levels)
                .map(|l| fcn(format!("fine_to_coarse{l}"), latent + 3))
                .collect(),
            coarse_to_fine: (1..levels)
                .map(|l| fcn(format!("coarse_to_fine{l}"), 2 * latent + 3))
                .collect(),
            up: (0..levels - 1)
                .map(|l| MessagePassing::new(&p / format!("up{l}"), latent, iterations))
                .collect(),
            grid_to_particle: fcn("grid_to_particle".into(), 2 * latent + 3),
            decoder: Fcn::new(&p / "decoder", latent, latent, 3, false),
        }
    }

    /// `nodes`: [particles, input] features with the type embedding. Returns [particles, 3].
    pub fn forward(&self, nodes: &Tensor, g: &HgnGraph) -> Tensor {
        // Step 0: particle encoding.
        let fp = self.encoder.forward(nodes);
        // Step 1: particle -> finest cells, weighted by the trilinear weights.
        let msg = self
            .particle_to_grid
            .forward_parts(&[gathered(&fp, &g.pair_particle), rows(&g.pair_offset)])
            * &g.pair_weight;
        let mut cells = vec![scatter_sum(&msg, &g.pair_cell, g.levels[0].cells)];
        // Steps 2-6: message passing at each level on the way down, fine -> coarse between.
        cells[0] = self.down[0].forward(&cells[0], &g.levels[0]);
        for l in 1..g.levels.len() {
            let link = &g.links[l - 1];
            let child = self.fine_to_coarse[l - 1].forward_parts(&[rows(&cells[l - 1]), rows(&link.offset)]);
            let coarse = scatter_sum(&child, &link.parent, g.levels[l].cells);
            cells.push(self.down[l].forward(&coarse, &g.levels[l]));
        }
        // Steps 7-10: coarse -> fine refinements, then message passing on the way back up.
        for l in (0..g.levels.len() - 1).rev() {
            let link = &g.links[l];
            let flipped = -&link.offset; // coarse centre -> fine centre
            let refine = self.coarse_to_fine[l].forward_parts(&[
                gathered(&cells[l + 1], &link.parent),
                rows(&cells[l]),
                rows(&flipped),
            ]);
            let refined = &cells[l] + refine;
            cells[l] = self.up[l].forward(&refined, &g.levels[l]);
        }
        // Step 11: finest cells -> particles, weighted; step 12: decode the acceleration.
        let flipped = -&g.pair_offset; // cell centre -> particle
        let back = self.grid_to_particle.forward_parts(&[
            gathered(&cells[0], &g.pair_cell),
            gathered(&fp, &g.pair_particle),
            rows(&flipped),
        ]) * &g.pair_weight;
        let delta = Tensor::zeros([g.particles, fp.size()[1]], (Kind::Float, fp.device())).index_add(
            0,
            &g.pair_particle,
            &back,
        );
        self.decoder.forward(&(fp + delta))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::VarStore;

    /// Central differences against autograd, in f64, for d(sum(w * f(x)))/dx.
    fn check_gradient(f: impl Fn(&Tensor) -> Tensor, x: &Tensor) {
        let x = x.detach().set_requires_grad(true);
        let out = f(&x);
        let w = Tensor::randn(out.size(), (Kind::Double, Device::Cpu));
        (&out * &w).sum(Kind::Double).backward();
        let analytic = x.grad();
        let eps = 1e-6;
        let flat = x.detach().flatten(0, -1);
        for i in 0..flat.numel() as i64 {
            let probe = |d: f64| {
                let y = flat.copy();
                let _ = y.get(i).g_add_scalar_(d);
                tch::no_grad(|| {
                    (f(&y.view(x.size().as_slice())) * &w)
                        .sum(Kind::Double)
                        .double_value(&[])
                })
            };
            let numeric = (probe(eps) - probe(-eps)) / (2.0 * eps);
            let a = analytic.flatten(0, -1).double_value(&[i]);
            assert!(
                (a - numeric).abs() <= 1e-6 * (1.0 + numeric.abs()),
                "entry {i}: autograd {a}, differences {numeric}"
            );
        }
    }

    #[test]
    fn fcn_and_message_passing_gradients_match_finite_differences() {
        tch::manual_seed(5);
        let mut vs = VarStore::new(Device::Cpu);
        let fcn = Fcn::new(vs.root() / "fcn", 5, 8, 4, true);
        let latent = 4;
        let mp = MessagePassing::new(vs.root() / "mp", latent, 2);
        vs.double();
        check_gradient(|x| fcn.forward(x), &Tensor::randn([3, 5], (Kind::Double, Device::Cpu)));

        // A 4-cell chain 0 - 1 - 2 - 3 along x, edges both ways.
        let (src, dst): (Vec<i64>, Vec<i64>) = [(0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 2)].into_iter().unzip();
        let dir: Vec<f64> = src
            .iter()
            .zip(&dst)
            .flat_map(|(s, d)| [(*d - *s) as f64, 0.0, 0.0])
            .collect();
        let level = LevelTensors {
            cells: 4,
            src: Tensor::from_slice(&src),
            dst: Tensor::from_slice(&dst),
            dir: Tensor::from_slice(&dir).view([-1, 3]),
        };
        check_gradient(
            |c| mp.forward(c, &level),
            &Tensor::randn([4, latent], (Kind::Double, Device::Cpu)),
        );
        // And with respect to the weights: the first edge FCN's hidden layer.
        let weight = vs
            .variables()
            .into_iter()
            .find(|(k, _)| k == "mp.edge0.hidden.weight")
            .expect("weight exists")
            .1;
        for mut v in vs.trainable_variables() {
            v.zero_grad(); // the checks above accumulated into the weights' gradients
        }
        let cells = Tensor::randn([4, latent], (Kind::Double, Device::Cpu));
        let out = mp.forward(&cells, &level);
        let w = Tensor::randn(out.size(), (Kind::Double, Device::Cpu));
        (&out * &w).sum(Kind::Double).backward();
        let analytic = weight.grad().double_value(&[0, 0]);
        let probe = |d: f64| {
            tch::no_grad(|| {
                let _ = weight.get(0).get(0).g_add_scalar_(d);
                let v = (mp.forward(&cells, &level) * &w).sum(Kind::Double).double_value(&[]);
                let _ = weight.get(0).get(0).g_add_scalar_(-d);
                v
            })
        };
        let numeric = (probe(1e-6) - probe(-1e-6)) / 2e-6;
        assert!(
            (analytic - numeric).abs() <= 1e-6 * (1.0 + numeric.abs()),
            "weight: autograd {analytic}, differences {numeric}"
        );
    }
}
