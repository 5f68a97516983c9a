//! The paper's building block (its figure 4): Linear, LeakyReLU, Linear, then LayerNorm except
//! on an output. Used by HGN and, with the same shape, by GNS's one-hidden-layer MLPs.

use tch::nn::{self, Module};
use tch::Tensor;

#[derive(Debug)]
pub struct Fcn {
    hidden: nn::Linear,
    output: nn::Linear,
    norm: Option<nn::LayerNorm>,
    dims: [i64; 3],
}

impl Fcn {
    pub fn new(p: nn::Path, input: i64, hidden: i64, output: i64, layer_norm: bool) -> Fcn {
        Fcn {
            hidden: nn::linear(&p / "hidden", input, hidden, Default::default()),
            output: nn::linear(&p / "output", hidden, output, Default::default()),
            norm: layer_norm.then(|| nn::layer_norm(&p / "norm", vec![output], Default::default())),
            dims: [input, hidden, output],
        }
    }

    /// Multiply-add FLOPs of the two linear layers on `rows` rows (the LayerNorm and
    /// activation are a few per value and left out).
    pub fn flops(&self, rows: usize) -> f64 {
        let [i, h, o] = self.dims;
        2.0 * rows as f64 * (i * h + h * o) as f64
    }
}

impl Module for Fcn {
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.output.forward(&self.hidden.forward(x).leaky_relu());
        match &self.norm {
            Some(n) => n.forward(&y),
            None => y,
        }
    }
}

/// `zeros(rows, width).index_add(0, index, values)`: sums `values` rows into `rows` slots.
pub fn scatter_sum(values: &Tensor, index: &Tensor, rows: i64) -> Tensor {
    let width = values.size()[1];
    Tensor::zeros([rows, width], (values.kind(), values.device())).index_add(0, index, values)
}
