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

    /// One update with learning rate `lr` from the gradients of the last backward pass.
    pub fn step(&mut self, lr: f64) {
        self.steps += 1;
        let t = self.steps as f64;
        let (c1, c2) = (1.0 - BETA1.powf(t), 1.0 - BETA2.powf(t));
        tch::no_grad(|| {
            for (_, v, m, s) in &mut self.slots {
                let g = v.grad();
                if !g.defined() {
                    continue;
                }
                let _ = m.g_mul_scalar_(BETA1).g_add_(&(&g * (1.0 - BETA1)));
                let _ = s.g_mul_scalar_(BETA2).g_add_(&(&g * &g * (1.0 - BETA2)));
                let update = (&*m / c1) / ((&*s / c2).sqrt() + EPS) * lr;
                let _ = v.g_sub_(&update);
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
