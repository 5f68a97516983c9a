//! The hierarchical graph network (paper section 3.2, steps 0-12 of its figure 2).

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::fcn::{Fcn, gathered, rows, scatter_sum};
use crate::grid::HierarchicalGrid;
use crate::profile::section;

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
    fn new(p: nn::Path, latent: i64, iterations: usize, kind: Kind) -> MessagePassing {
        let edge = (0..iterations)
            .map(|k| {
                let edge_in = if k == 0 { 3 } else { latent };
                Fcn::new(
                    &p / format!("edge{k}"),
                    2 * latent + edge_in,
                    latent,
                    latent,
                    true,
                    kind,
                )
            })
            .collect();
        let node = (0..iterations)
            .map(|k| Fcn::new(&p / format!("node{k}"), 2 * latent, latent, latent, true, kind))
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
    /// The profile's section per level ("message passing, level l"), named once.
    level_sections: Vec<String>,
}

impl Hgn {
    /// `kind`: what the layers compute in (`Precision::kind`).
    pub fn new(p: nn::Path, input: i64, latent: i64, config: HgnConfig, kind: Kind) -> Hgn {
        let (levels, iterations) = (config.levels, config.message_passing);
        let fcn = |name: String, i: i64| Fcn::new(&p / name, i, latent, latent, true, kind);
        Hgn {
            encoder: fcn("encoder".into(), input),
            particle_to_grid: fcn("particle_to_grid".into(), latent + 3),
            down: (0..levels)
                .map(|l| MessagePassing::new(&p / format!("down{l}"), latent, iterations, kind))
                .collect(),
            fine_to_coarse: (1..levels)
                .map(|l| fcn(format!("fine_to_coarse{l}"), latent + 3))
                .collect(),
            coarse_to_fine: (1..levels)
                .map(|l| fcn(format!("coarse_to_fine{l}"), 2 * latent + 3))
                .collect(),
            up: (0..levels - 1)
                .map(|l| MessagePassing::new(&p / format!("up{l}"), latent, iterations, kind))
                .collect(),
            grid_to_particle: fcn("grid_to_particle".into(), 2 * latent + 3),
            decoder: Fcn::new(&p / "decoder", latent, latent, 3, false, kind),
            level_sections: (0..levels)
                .map(|l| format!("network: message passing, level {l}"))
                .collect(),
        }
    }

    /// `nodes`: [particles, input] features with the type embedding. Returns [particles, 3].
    pub fn forward(&self, nodes: &Tensor, g: &HgnGraph) -> Tensor {
        // Step 0: particle encoding.
        let fp = section("network: encoder", || self.encoder.forward(nodes));
        // Step 1: particle -> finest cells, weighted by the trilinear weights.
        let mut cells = vec![section("network: particle to grid", || {
            let msg = self
                .particle_to_grid
                .forward_parts(&[gathered(&fp, &g.pair_particle), rows(&g.pair_offset)])
                * &g.pair_weight;
            scatter_sum(&msg, &g.pair_cell, g.levels[0].cells)
        })];
        // Steps 2-6: message passing at each level on the way down, fine -> coarse between.
        cells[0] = self.message_passing(&self.down[0], &cells[0], g, 0);
        for l in 1..g.levels.len() {
            let coarse = section("network: fine to coarse", || {
                let link = &g.links[l - 1];
                let child = self.fine_to_coarse[l - 1].forward_parts(&[rows(&cells[l - 1]), rows(&link.offset)]);
                scatter_sum(&child, &link.parent, g.levels[l].cells)
            });
            cells.push(self.message_passing(&self.down[l], &coarse, g, l));
        }
        // Steps 7-10: coarse -> fine refinements, then message passing on the way back up.
        for l in (0..g.levels.len() - 1).rev() {
            let refined = section("network: coarse to fine", || {
                let link = &g.links[l];
                let flipped = -&link.offset; // coarse centre -> fine centre
                let refine = self.coarse_to_fine[l].forward_parts(&[
                    gathered(&cells[l + 1], &link.parent),
                    rows(&cells[l]),
                    rows(&flipped),
                ]);
                &cells[l] + refine
            });
            cells[l] = self.message_passing(&self.up[l], &refined, g, l);
        }
        // Step 11: finest cells -> particles, weighted; step 12: decode the acceleration.
        let delta = section("network: grid to particle", || {
            let flipped = -&g.pair_offset; // cell centre -> particle
            let back = self.grid_to_particle.forward_parts(&[
                gathered(&cells[0], &g.pair_cell),
                gathered(&fp, &g.pair_particle),
                rows(&flipped),
            ]) * &g.pair_weight;
            scatter_sum(&back, &g.pair_particle, g.particles)
        });
        section("network: decoder", || self.decoder.forward(&(fp + delta)))
    }

    fn message_passing(&self, mp: &MessagePassing, cells: &Tensor, g: &HgnGraph, level: usize) -> Tensor {
        section(&self.level_sections[level], || mp.forward(cells, &g.levels[level]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(levels: usize, message_passing: usize) -> HgnConfig {
        HgnConfig {
            levels,
            message_passing,
            normals: false,
        }
    }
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

    /// `n` deterministic points around (0.3, 0.2, 0.4), reaching `spread` along each axis.
    fn cloud(n: usize, spread: [f32; 3]) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let f = i as f32;
                [
                    0.3 + spread[0] * (f * 0.37).sin(),
                    0.2 + spread[1] * (f * 0.11).cos(),
                    0.4 + spread[2] * (f * 0.23).sin(),
                ]
            })
            .collect()
    }

    /// Relative RMS difference of two tensors, |a - b| / |b|.
    fn relative(a: &Tensor, b: &Tensor) -> f64 {
        let d = (a - b).norm().double_value(&[]);
        d / b.norm().double_value(&[])
    }

    #[test]
    fn bf16_gives_the_f32_prediction_and_gradients_within_its_resolution() {
        // bf16 keeps 8 significant bits (2^-9 = 0.2% relative rounding per operation); over
        // the 4 levels' 2 x 2 x 2 message-passing FCNs, layer norms after each, the rounding
        // stays a few of those: 3% on the prediction. The backward pass rounds its products in
        // bf16 too, and sums more of them (measured: 4% relative, cosine 0.9993): 8% and a
        // cosine of 0.995 on the gradient. A wrong layer, a dropped cast or weights that do
        // not reach the bf16 network give O(1).
        tch::manual_seed(3);
        let positions = cloud(400, [0.2, 0.15, 0.2]);
        let grid = HierarchicalGrid::build(&positions, 0.035, 4, [0.0; 3]);
        let g = HgnGraph::new(&grid, positions.len(), Device::Cpu);
        let nodes = Tensor::randn([400, 20], (Kind::Float, Device::Cpu));
        let target = Tensor::randn([400, 3], (Kind::Float, Device::Cpu));
        let run = |kind: Kind, weights: Option<&VarStore>| {
            let mut vs = VarStore::new(Device::Cpu);
            let net = Hgn::new(vs.root() / "hgn", 20, 32, config(4, 2), kind);
            if let Some(w) = weights {
                vs.copy(w).unwrap();
            }
            let out = net.forward(&nodes, &g);
            assert_eq!(
                out.kind(),
                Kind::Float,
                "the prediction is f32 whatever the network computes in"
            );
            (&out - &target).square().mean(Kind::Float).backward();
            let grads: Vec<Tensor> = {
                let mut named = vs.variables().into_iter().collect::<Vec<_>>();
                named.sort_by(|a, b| a.0.cmp(&b.0));
                named.into_iter().map(|(_, v)| v.grad().flatten(0, -1)).collect()
            };
            (out.detach(), Tensor::cat(&grads, 0), vs)
        };
        let (out32, grad32, vs) = run(Kind::Float, None);
        let (out16, grad16, _) = run(Kind::BFloat16, Some(&vs));
        let (e_out, e_grad) = (relative(&out16, &out32), relative(&grad16, &grad32));
        let cosine = (&grad16 * &grad32).sum(Kind::Double).double_value(&[])
            / (grad16.norm().double_value(&[]) * grad32.norm().double_value(&[]));
        assert!(e_out > 0.0, "the bf16 path computed in f32");
        assert!(e_out < 0.03, "prediction differs by {e_out:.4} (relative)");
        assert!(
            e_grad < 0.08 && cosine > 0.995,
            "gradient differs by {e_grad:.4}, cosine {cosine:.5}"
        );
        eprintln!("bf16 against f32: prediction {e_out:.4}, gradient {e_grad:.4}, cosine {cosine:.6}");
    }

    #[test]
    fn fcn_and_message_passing_gradients_match_finite_differences() {
        tch::manual_seed(5);
        let mut vs = VarStore::new(Device::Cpu);
        let fcn = Fcn::new(vs.root() / "fcn", 5, 8, 4, true, Kind::Double);
        let latent = 4;
        let mp = MessagePassing::new(vs.root() / "mp", latent, 2, Kind::Double);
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

    /// The linear layers' FLOPs a frame, counted by the FCNs (the speed ceiling's numerator),
    /// against the network written out by hand: 2 rows x in x out per product, where a
    /// gathered part is multiplied on its table's rows (N particles, P particle-cell pairs,
    /// C_l cells and E_l edges at level l, D latent, I input, M iterations, L levels).
    #[test]
    fn the_counted_flops_are_the_networks_products_by_hand() {
        let positions = cloud(300, [0.1, 0.1, 0.1]);
        let (input, d, levels, m) = (20i64, 16i64, 3usize, 2usize);
        let grid = HierarchicalGrid::build(&positions, 0.035, levels, [0.0; 3]);
        let g = HgnGraph::new(&grid, positions.len(), Device::Cpu);
        let vs = VarStore::new(Device::Cpu);
        let net = Hgn::new(vs.root() / "hgn", input, d, config(levels, m), Kind::Float);
        let nodes = Tensor::randn([300, input], (Kind::Float, Device::Cpu));
        let _ = crate::fcn::take_flops();
        let _ = tch::no_grad(|| net.forward(&nodes, &g));
        let counted = crate::fcn::take_flops();

        let s = g.sizes();
        let (n, p) = (s.particles as i64, s.pairs as i64);
        let (c, e): (Vec<i64>, Vec<i64>) = (
            s.cells.iter().map(|&x| x as i64).collect(),
            s.edges.iter().map(|&x| x as i64).collect(),
        );
        let mm = |rows: i64, i: i64, o: i64| 2 * rows * i * o;
        let message_passing = |l: usize| {
            (0..m)
                .map(|k| {
                    let edge_in = if k == 0 { 3 } else { d };
                    let edge = 2 * mm(c[l], d, d) + mm(e[l], edge_in, d) + mm(e[l], d, d);
                    let node = 2 * mm(c[l], d, d) + mm(c[l], d, d);
                    edge + node
                })
                .sum::<i64>()
        };
        let mut by_hand = mm(n, input, d) + mm(n, d, d); // encoder
        by_hand += mm(n, d, d) + mm(p, 3, d) + mm(p, d, d); // particle to grid
        by_hand += (0..levels).map(message_passing).sum::<i64>(); // down
        by_hand += (1..levels)
            .map(|l| mm(c[l - 1], d + 3, d) + mm(c[l - 1], d, d))
            .sum::<i64>();
        by_hand += (0..levels - 1)
            .map(|l| mm(c[l + 1], d, d) + mm(c[l], d + 3, d) + mm(c[l], d, d) + message_passing(l))
            .sum::<i64>(); // coarse to fine, then up
        by_hand += mm(c[0], d, d) + mm(n, d, d) + mm(p, 3, d) + mm(p, d, d); // grid to particle
        by_hand += mm(n, d, d) + mm(n, d, 3); // decoder
        assert!(
            c.len() == levels && c.iter().all(|&x| x > 0) && e.iter().all(|&x| x > 0),
            "{s:?}"
        );
        assert_eq!(counted, by_hand as f64);
    }
}
