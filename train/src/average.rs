//! Stochastic weight averaging (Izmailov et al. 2018, "Averaging weights leads to wider optima
//! and better generalization"): from `average_weights_from` on, the weights a run evaluates,
//! keeps as `best/` and snapshots, and hands to the study are the running mean of the weights
//! after each update since that step; Adam goes on updating the trained ones. With one frame
//! per update the iterates wander around the minimum at the held learning rate (the medium
//! study's log swings 0.29-1.37 in validation one-step MSE between evaluations), and their mean
//! lies nearer its centre than any one of them.

use std::collections::BTreeMap;

use tch::Tensor;

use models::simulator::LearnedSimulator;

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
                let _ = mean.lerp_(w, share); // mean + share (w - mean), one pass
            }
        });
    }
}
