//! Adam (Kingma & Ba 2015) over a VarStore's trainable variables. Written out rather than
//! taken from tch's optimiser because its moments must be saved and restored for a resumed run
//! to continue exactly where it stopped, and tch does not expose them.
//!
//! The variables, and the two moments, live in one flat buffer each (every variable a view of
//! its part), so an update is a few operations over all the weights instead of a few per
//! variable. The arithmetic is the same element by element, so results are bit for bit those of
//! an update variable by variable (tested).

use std::collections::BTreeMap;

use tch::nn::VarStore;
use tch::{Kind, Tensor};

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

pub struct Adam {
    /// (name, variable, first moment, second moment), sorted by name; each a view of `flat`'s.
    slots: Vec<(String, Tensor, Tensor, Tensor)>,
    /// The buffers the slots are views of: weights, first and second moments.
    flat: [Tensor; 3],
    /// Updates done so far.
    pub steps: u64,
}

impl Adam {
    pub fn new(vs: &VarStore) -> Adam {
        let vars: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
        let vars: Vec<(String, Tensor)> = vars.into_iter().filter(|(_, v)| v.requires_grad()).collect();
        let total: i64 = vars.iter().map(|(_, v)| v.numel() as i64).sum();
        let kind = vars.first().map_or(Kind::Float, |(_, v)| v.kind());
        let flat = [0; 3].map(|_| Tensor::zeros([total], (kind, vs.device())));
        let mut slots = Vec::with_capacity(vars.len());
        let mut offset = 0;
        tch::no_grad(|| {
            for (name, mut v) in vars {
                let n = v.numel() as i64;
                let [mut w, m, s] = [0, 1, 2].map(|k| flat[k].narrow(0, offset, n).view(v.size().as_slice()));
                w.copy_(&v);
                v.set_data(&w);
                slots.push((name, v, m, s));
                offset += n;
            }
        });
        Adam { slots, flat, steps: 0 }
    }

    pub fn zero_grad(&mut self) {
        for (_, v, _, _) in &mut self.slots {
            v.zero_grad();
        }
    }

    /// One update with learning rate `lr` from the gradients of the last backward pass.
    pub fn step(&mut self, lr: f64) {
        let grads: Vec<Tensor> = self.slots.iter().map(|(_, v, _, _)| v.grad()).collect();
        if grads.iter().any(|g| !g.defined()) {
            // A variable the last pass did not reach keeps its moments: one at a time.
            return self.step_each(lr);
        }
        self.steps += 1;
        let flat_grad = Tensor::cat(&grads.iter().map(|g| g.view([-1])).collect::<Vec<_>>(), 0);
        let (c1, c2) = self.corrections();
        let [w, m, s] = &mut self.flat;
        tch::no_grad(|| adam_update(w, m, s, &flat_grad, lr, c1, c2));
    }

    /// The same update variable by variable, skipping those without a gradient.
    fn step_each(&mut self, lr: f64) {
        self.steps += 1;
        let (c1, c2) = self.corrections();
        tch::no_grad(|| {
            for (_, v, m, s) in &mut self.slots {
                let g = v.grad();
                if g.defined() {
                    adam_update(v, m, s, &g, lr, c1, c2);
                }
            }
        });
    }

    /// Adam's bias corrections at the current step count.
    fn corrections(&self) -> (f64, f64) {
        let t = self.steps as f64;
        (1.0 - BETA1.powf(t), 1.0 - BETA2.powf(t))
    }

    /// The moments as named tensors, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.slots.len() + 1);
        for (name, _, m, s) in &self.slots {
            out.push((format!("m/{name}"), m.shallow_clone()));
            out.push((format!("v/{name}"), s.shallow_clone()));
        }
        out.push(("steps".into(), Tensor::from_slice(&[self.steps as i64])));
        out
    }

    /// Restores moments saved by `state`; names and shapes must match.
    pub fn restore(&mut self, state: &BTreeMap<String, Tensor>) -> Result<(), String> {
        for (name, _, m, s) in &mut self.slots {
            for (prefix, slot) in [("m", &mut *m), ("v", &mut *s)] {
                let key = format!("{prefix}/{name}");
                let t = state.get(&key).ok_or_else(|| format!("optimiser state lacks {key}"))?;
                if t.size() != slot.size() {
                    return Err(format!(
                        "optimiser state {key} is {:?}, the model's {:?}",
                        t.size(),
                        slot.size()
                    ));
                }
                tch::no_grad(|| slot.copy_(&t.to_device(slot.device())));
            }
        }
        let steps = state.get("steps").ok_or("optimiser state lacks its step count")?;
        self.steps = steps.int64_value(&[0]) as u64;
        Ok(())
    }
}

/// Adam's update of `w` in place from gradient `g`, moments `m` and `s` updated in place. Written
/// as in-place passes (lerp for the moving averages, one addcdiv for the step): over millions of
/// weights the update is memory-bound, and this takes 8 passes over them where the textbook
/// expressions take 14.
fn adam_update(w: &mut Tensor, m: &mut Tensor, s: &mut Tensor, g: &Tensor, lr: f64, c1: f64, c2: f64) {
    let _ = m.lerp_(g, 1.0 - BETA1); // BETA1 m + (1 - BETA1) g
    let _ = s.lerp_(&(g * g), 1.0 - BETA2);
    // w -= lr (m / c1) / (sqrt(s / c2) + EPS), as w += m / denominator.
    let mut denominator = &*s / c2;
    let _ = denominator.sqrt_().g_add_scalar_(EPS).g_mul_scalar_(-c1 / lr);
    let _ = w.addcdiv_(m, &denominator);
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;
    use tch::nn::{self, Module};

    /// Two layers and a loss; `skip_second` leaves the second layer out of the pass.
    fn pass(layers: &[nn::Linear; 2], x: &Tensor, skip_second: bool) {
        let h = layers[0].forward(x).tanh();
        let y = if skip_second { h } else { layers[1].forward(&h) };
        y.square().sum(Kind::Float).backward();
    }

    fn model() -> (VarStore, [nn::Linear; 2]) {
        tch::manual_seed(4);
        let vs = VarStore::new(Device::Cpu);
        let layers = [
            nn::linear(vs.root() / "a", 5, 5, Default::default()),
            nn::linear(vs.root() / "b", 5, 5, Default::default()),
        ];
        (vs, layers)
    }

    #[test]
    fn the_flat_update_is_the_update_variable_by_variable_bit_for_bit() {
        let x = Tensor::randn([7, 5], (Kind::Float, Device::Cpu));
        let (vs_flat, flat_layers) = model();
        let (vs_each, each_layers) = model();
        let (mut flat, mut each) = (Adam::new(&vs_flat), Adam::new(&vs_each));
        for step in 0..6 {
            // Step 3 leaves layer b without a gradient: both keep its moments as they were.
            let skip = step == 3;
            for (layers, adam) in [(&flat_layers, &mut flat), (&each_layers, &mut each)] {
                adam.zero_grad();
                pass(layers, &x, skip);
            }
            flat.step(1e-2);
            each.step_each(1e-2);
        }
        let values = |vs: &VarStore| {
            let mut v: Vec<(String, Vec<f32>)> = vs
                .variables()
                .into_iter()
                .map(|(k, t)| (k, Vec::<f32>::try_from(t.flatten(0, -1)).unwrap()))
                .collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        };
        assert_eq!(values(&vs_flat), values(&vs_each));
        let moments = |a: &Adam| {
            a.state()
                .into_iter()
                .filter(|(k, _)| k != "steps")
                .map(|(k, t)| (k, Vec::<f32>::try_from(t.flatten(0, -1)).unwrap()))
                .collect::<Vec<_>>()
        };
        assert_eq!(moments(&flat), moments(&each));
        assert_eq!(flat.steps, 6);
        let before = values(&vs_flat);
        flat.zero_grad();
        pass(&flat_layers, &x, false);
        flat.step(1e-2);
        assert_ne!(
            values(&vs_flat),
            before,
            "the weights the model reads are the ones updated"
        );
    }
}
