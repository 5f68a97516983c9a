//! Stochastic weight averaging (Izmailov et al. 2018, "Averaging weights leads to wider optima
//! and better generalization"): from `average_weights_from` on, the weights a run evaluates,
//! keeps as `best/` and snapshots, and hands to the study are the running mean of the weights
//! after each update since that step; Adam goes on updating the trained ones. With one frame
//! per update the iterates wander around the minimum at the held learning rate (the medium
//! study's log swings 0.29-1.37 in validation one-step MSE between evaluations), and their mean
//! lies nearer its centre than any one of them.

use std::collections::BTreeMap;

use tch::Tensor;

use crate::simulator::LearnedSimulator;

/// The averaged copy of a model and how to fold the trained weights into it.
pub struct WeightAverage {
    /// The first step whose weights enter the mean; before it the copy follows the trained
    /// weights exactly.
    from: u64,
    pub averaged: LearnedSimulator,
    /// (averaged, trained) handles of each variable, paired by name.
    pairs: Vec<(Tensor, Tensor)>,
}

impl WeightAverage {
    /// An averaged copy of `trained`'s current weights.
    pub fn new(from: u64, trained: &LearnedSimulator) -> WeightAverage {
        let averaged = trained.duplicate();
        let theirs: BTreeMap<String, Tensor> = trained.vs.variables().into_iter().collect();
        let pairs = averaged
            .vs
            .variables()
            .into_iter()
            .map(|(name, a)| (a, theirs[&name].shallow_clone()))
            .collect();
        WeightAverage { from, averaged, pairs }
    }

    /// Folds the trained weights after `step` in: mean += (w - mean) / n, n the steps from
    /// `from` to `step` (n = 1, a copy, before `from`). Each step's weights count once, so a
    /// resumed run's mean is the one it would have had.
    pub fn update(&mut self, step: u64) {
        let n = step.saturating_sub(self.from) + 1;
        let share = 1.0 / n as f64;
        tch::no_grad(|| {
            for (mean, w) in &mut self.pairs {
                let step = (&*w - &*mean) * share;
                let _ = mean.g_add_(&step);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{HgnConfig, ModelConfig, NetworkConfig};
    use crate::features::Normaliser;
    use tch::Device;

    fn weights(m: &LearnedSimulator) -> Vec<Vec<f32>> {
        let mut v: Vec<(String, Tensor)> = m.vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v.iter()
            .map(|(_, t)| Vec::<f32>::try_from(t.flatten(0, -1).to_kind(tch::Kind::Float)).unwrap())
            .collect()
    }

    /// The criterion is the definition: after steps 1..=5 with averaging from step 3, the
    /// average is the arithmetic mean of the weights after steps 3, 4 and 5, and before step 3
    /// it is the trained weights themselves.
    #[test]
    fn the_average_is_the_mean_of_the_weights_after_each_step_from_the_first_averaged_one() {
        let config = ModelConfig {
            name: "tiny".into(),
            network: NetworkConfig::Hgn(HgnConfig {
                levels: 2,
                message_passing: 1,
                normals: false,
            }),
            latent: 8,
            type_embedding: 2,
            history: 3,
            radius: 0.05,
            wall_clamp_radii: 8.0,
            precision: Default::default(),
            walls: Default::default(),
        };
        let trained = LearnedSimulator::new(config, Normaliser::identity(), Device::Cpu);
        let mut avg = WeightAverage::new(3, &trained);
        let mut after = Vec::new();
        for step in 1..=5u64 {
            // A stand-in for an update: every weight moves by a step-dependent amount.
            tch::no_grad(|| {
                for (_, mut t) in trained.vs.variables() {
                    let _ = t.g_add_scalar_(step as f64 * 0.5);
                }
            });
            avg.update(step);
            after.push(weights(&trained));
            if step < 3 {
                assert_eq!(weights(&avg.averaged), weights(&trained), "before averaging, a copy");
            }
        }
        let got = weights(&avg.averaged);
        for (k, var) in got.iter().enumerate() {
            for (i, &g) in var.iter().enumerate() {
                let want = (after[2][k][i] + after[3][k][i] + after[4][k][i]) / 3.0;
                assert!(
                    (g - want).abs() <= 1e-5 * want.abs().max(1.0),
                    "{g} against the mean {want}"
                );
            }
        }
    }
}
