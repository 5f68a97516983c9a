//! The paper's building block (its figure 4): Linear, LeakyReLU, Linear, then LayerNorm except
//! on an output. Used by HGN and, with the same shape, by GNS's one-hidden-layer MLPs.
//!
//! Most inputs are concatenations of rows gathered from a smaller table (cell features gathered
//! to edges, particle features to particle-cell pairs). The first layer is linear, so
//! `W [a[i], b[j], c] = (W_a a)[i] + (W_b b)[j] + W_c c`: each table is multiplied once and the
//! products gathered, which is the same function with 2-10x fewer multiply-adds.

use std::sync::atomic::{AtomicU64, Ordering};

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// Multiply-add FLOPs done by every FCN of the process since the last `take_flops`.
static FLOPS: AtomicU64 = AtomicU64::new(0);

/// Returns and resets the FLOP count of the linear layers (forward passes only).
pub fn take_flops() -> f64 {
    FLOPS.swap(0, Ordering::Relaxed) as f64
}

fn count(rows: i64, input: i64, output: i64) {
    FLOPS.fetch_add((2 * rows * input * output).max(0) as u64, Ordering::Relaxed);
}

/// One block of a concatenated input: a table of rows, optionally gathered by an index.
pub struct Part<'a> {
    pub rows: &'a Tensor,
    pub gather: Option<&'a Tensor>,
}

pub fn rows(t: &Tensor) -> Part<'_> {
    Part { rows: t, gather: None }
}

pub fn gathered<'a>(t: &'a Tensor, index: &'a Tensor) -> Part<'a> {
    Part {
        rows: t,
        gather: Some(index),
    }
}

#[derive(Debug)]
pub struct Fcn {
    hidden: nn::Linear,
    output: nn::Linear,
    norm: Option<nn::LayerNorm>,
    dims: [i64; 3],
    /// What the layers compute in (`Precision::kind`); inputs and outputs are of the weights'.
    kind: Kind,
}

impl Fcn {
    pub fn new(p: nn::Path, input: i64, hidden: i64, output: i64, layer_norm: bool, kind: Kind) -> Fcn {
        Fcn {
            hidden: nn::linear(&p / "hidden", input, hidden, Default::default()),
            output: nn::linear(&p / "output", hidden, output, Default::default()),
            norm: layer_norm.then(|| nn::layer_norm(&p / "norm", vec![output], Default::default())),
            dims: [input, hidden, output],
            kind,
        }
    }

    /// The FCN of the concatenation of `parts` (widths summing to the input width).
    pub fn forward_parts(&self, parts: &[Part]) -> Tensor {
        let [input, hidden, _] = self.dims;
        let k = self.kind;
        // The bias joins the product of the first part that is not gathered (one fused
        // multiply-add instead of a pass of its own over the rows).
        let mut bias = self.hidden.bs.as_ref().map(|b| b.to_kind(k));
        let mut offset = 0;
        let mut sum: Option<Tensor> = None;
        for part in parts {
            let width = part.rows.size()[1];
            let w = self.hidden.ws.narrow(1, offset, width).to_kind(k);
            count(part.rows.size()[0], width, hidden);
            let x = part.rows.to_kind(k);
            // Gathered after the product: the index copies rows of the narrower table.
            let y = match part.gather {
                Some(index) => x.matmul(&w.tr()).index_select(0, index),
                None => x.linear(&w, bias.take().as_ref()),
            };
            sum = Some(match sum {
                None => y,
                Some(mut s) => {
                    s += y;
                    s
                }
            });
            offset += width;
        }
        assert_eq!(offset, input, "parts must cover the FCN's input width");
        let mut h = sum.expect("at least one part");
        if let Some(b) = bias {
            h += b;
        }
        self.finish(h)
    }

    fn finish(&self, mut hidden: Tensor) -> Tensor {
        let [_, h, o] = self.dims;
        count(hidden.size()[0], h, o);
        let k = self.kind;
        let cast = |t: &Option<Tensor>| t.as_ref().map(|t| t.to_kind(k));
        // In place: autograd keeps one hidden-sized tensor per FCN instead of two.
        let y = hidden
            .leaky_relu_()
            .linear(&self.output.ws.to_kind(k), cast(&self.output.bs).as_ref());
        let y = match &self.norm {
            // eps and cuDNN as `nn::layer_norm` made them (its defaults).
            Some(n) => y.layer_norm(
                &n.normalized_shape,
                cast(&n.ws).as_ref(),
                cast(&n.bs).as_ref(),
                1e-5,
                true,
            ),
            None => y,
        };
        // Back to the weights' kind (f32, or f64 in the gradient tests) for the sums between.
        y.to_kind(self.output.ws.kind())
    }
}

impl Module for Fcn {
    fn forward(&self, x: &Tensor) -> Tensor {
        self.forward_parts(&[rows(x)])
    }
}

/// `zeros(rows, width).index_add(0, index, values)`: sums `values` rows into `rows` slots.
pub fn scatter_sum(values: &Tensor, index: &Tensor, rows: i64) -> Tensor {
    let width = values.size()[1];
    Tensor::zeros([rows, width], (values.kind(), values.device())).index_add(0, index, values)
}
