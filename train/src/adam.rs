//! Adam (Kingma & Ba 2015) over a VarStore's trainable variables. Written out rather than
//! taken from tch's optimiser because its moments must be saved and restored for a resumed run
//! to continue exactly where it stopped, and tch does not expose them.

use std::collections::BTreeMap;

use tch::Tensor;
use tch::nn::VarStore;

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

pub struct Adam {
    /// (name, variable, first moment, second moment), sorted by name.
    slots: Vec<(String, Tensor, Tensor, Tensor)>,
    /// Updates done so far.
    pub steps: u64,
}

impl Adam {
    pub fn new(vs: &VarStore) -> Adam {
        let vars: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
        let slots = vars
            .into_iter()
            .filter(|(_, v)| v.requires_grad())
            .map(|(name, v)| {
                let (m, s) = (v.zeros_like(), v.zeros_like());
                (name, v, m, s)
            })
            .collect();
        Adam { slots, steps: 0 }
    }

    pub fn zero_grad(&mut self) {
        for (_, v, _, _) in &mut self.slots {
            v.zero_grad();
        }
    }

    /// One update with learning rate `lr` from the gradients of the last backward pass:
    /// m = b1 m + (1 - b1) g, s = b2 s + (1 - b2) g^2, w -= lr (m / c1) / (sqrt(s / c2) + eps).
    /// In place, with libtorch's fused ops (lerp, addcdiv): over HGN's 3.2M weights the update
    /// is bound by memory traffic, and the textbook form's temporaries made ~14 passes over
    /// each weight's tensors where this makes 8.
    pub fn step(&mut self, lr: f64) {
        self.steps += 1;
        let t = self.steps as f64;
        let (c1, c2) = (1.0 - BETA1.powf(t), 1.0 - BETA2.powf(t));
        // w += m / d with d = -(sqrt(s) / sqrt(c2) + eps) c1 / lr.
        let (root_c2, scale) = (c2.sqrt(), -c1 / lr);
        tch::no_grad(|| {
            for (_, v, m, s) in &mut self.slots {
                let g = v.grad();
                if !g.defined() {
                    continue;
                }
                let _ = m.lerp_(&g, 1.0 - BETA1);
                let _ = s.lerp_(&g.square(), 1.0 - BETA2);
                if lr == 0.0 {
                    continue; // the moments still advance, as in the textbook form
                }
                let mut d = s.sqrt();
                let _ = d.g_div_scalar_(root_c2);
                let _ = d.g_add_scalar_(EPS);
                let _ = d.g_mul_scalar_(scale);
                let _ = v.addcdiv_(m, &d);
            }
        });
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

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// Kingma & Ba's algorithm 1 written out in f64 for one weight: the weight after the
    /// updates by `grads` in turn with learning rate `lr`.
    fn textbook(mut w: f64, grads: &[f64], lr: f64) -> f64 {
        let (mut m, mut s) = (0.0, 0.0);
        for (i, g) in grads.iter().enumerate() {
            let t = (i + 1) as f64;
            m = BETA1 * m + (1.0 - BETA1) * g;
            s = BETA2 * s + (1.0 - BETA2) * g * g;
            let (mh, sh) = (m / (1.0 - BETA1.powf(t)), s / (1.0 - BETA2.powf(t)));
            w -= lr * mh / (sh.sqrt() + EPS);
        }
        w
    }

    #[test]
    fn three_updates_follow_the_published_algorithm() {
        // Loss sum(c * w^2 / 2): the gradient is c * w at the current weights, so each step's
        // gradient depends on the last update, and a wrong bias correction, moment or sign
        // moves the third weight by ~lr.
        let mut vs = VarStore::new(Device::Cpu);
        let start = [0.5, -2.0, 3.0e-4, 0.0];
        let c = [1.0, 0.25, 4.0, 1.0];
        let w = vs.root().var_copy("w", &Tensor::from_slice(&start));
        vs.double();
        // The weights as stored (var_copy rounds them through f32 before `double`).
        let start: Vec<f64> = Vec::try_from(&w.detach()).unwrap();
        let coeff = Tensor::from_slice(&c).to_kind(Kind::Double);
        let mut adam = Adam::new(&vs);
        let lr = 0.01;
        let mut expected_grads = vec![Vec::new(); 4];
        for _ in 0..3 {
            adam.zero_grad();
            let now: Vec<f64> = Vec::try_from(&w.detach()).unwrap();
            for i in 0..4 {
                expected_grads[i].push(c[i] * now[i]);
            }
            (&w * &w * &coeff * 0.5).sum(Kind::Double).backward();
            adam.step(lr);
        }
        let got: Vec<f64> = Vec::try_from(&w.detach()).unwrap();
        for i in 0..4 {
            let want = textbook(start[i], &expected_grads[i], lr);
            assert!((got[i] - want).abs() < 1e-12, "weight {i}: {} against {want}", got[i]);
        }
        assert_eq!(got[3], 0.0, "a zero gradient leaves a weight where it is");
        assert_eq!(adam.steps, 3);
    }
}
