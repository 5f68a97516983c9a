//! Training budgets (`configs/train/*.toml`): steps, the learning rate's schedule, noise,
//! evaluation, the objective and how frames are drawn.

use dataset::config_file::{ConfigFile, in_range, positive_up_to};
use serde::{Deserialize, Serialize};

use models::config::is_default;

/// How training draws its frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrameSampling {
    /// Every (scene, frame) equally likely: the paper's.
    #[default]
    Uniform,
    /// Importance sampling against the heavy tail: half the frames drawn uniformly, half in
    /// proportion to the constant-velocity baseline's error (impacts), each loss weighted by
    /// 1 / (N p) so the expected gradient is the uniform one's. The same objective, with the
    /// rare impact frames that dominate it seen often instead of once in hundreds of steps.
    Impact,
}

/// The training objective on each particle's normalised acceleration error e (x, y, z summed,
/// particles averaged). The evaluation's one-step MSE is always the squared error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingLoss {
    /// e^2: the paper's, and the evaluation's measure.
    #[default]
    Mse,
    /// e^2 where |e| <= `huber_delta`, 2 delta |e| - delta^2 beyond (twice Huber's loss, so
    /// equal to the MSE on small errors): an impact frame's error of 10 pulls on the weights
    /// as one of delta does, not ten times harder, so the calm frames a rollout is made of (free
    /// fall, rest) are not traded away for the impacts that dominate the MSE.
    Huber,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub steps: u64,
    /// Decayed exponentially from the first to the second over `decay_steps`.
    pub learning_rate: [f64; 2],
    /// Steps the learning rate decays over, then holds at its second value; absent = `steps`.
    /// A finished run trains on with a larger `steps` and this set to its old `steps`: the
    /// schedule of the steps done is then unchanged (`extends`), and the run resumes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decay_steps: Option<u64>,
    /// Std of the random-walk noise on input velocities, frame units (GNS's scheme).
    pub noise_std: f32,
    /// Steps between evaluations (one-step and rollout MSE on fixed scenes).
    pub eval_every: u64,
    /// Fixed training and validation scenes in each evaluation.
    pub eval_scenes: usize,
    /// Frames per evaluation rollout; 0 = the full horizon (the paper's).
    #[serde(default)]
    pub eval_rollout_frames: usize,
    /// One-step evaluation over every N-th frame; 1 = all frames (the paper's).
    #[serde(default = "defaults::eval_frame_stride")]
    pub eval_frame_stride: usize,
    /// Steps between checkpoints (and at every evaluation and on Ctrl-C).
    pub checkpoint_every: u64,
    pub seed: u64,
    /// GNS: keep only each interaction step's inputs and recompute in the backward pass
    /// (~one more forward of time, a fraction of the memory). HGN ignores it.
    #[serde(default)]
    pub checkpoint_activations: bool,
    /// Largest training memory allowed, GiB; 0 = the machine's available memory.
    #[serde(default)]
    pub memory_limit_gib: f64,
    /// Frames per update, their losses averaged (gradients accumulated one frame at a time,
    /// so memory stays that of one frame); 1 = the paper's one frame per step.
    #[serde(default = "defaults::frames_per_step")]
    pub frames_per_step: usize,
    /// Clip the gradient's global norm to this before each update (impact frames' heavy tail
    /// makes rare huge gradients); 0 = no clipping.
    #[serde(default)]
    pub clip_grad_norm: f64,
    /// Linear warm-up of the learning rate over the first N steps; 0 = none.
    #[serde(default)]
    pub warmup_steps: u64,
    /// How frames are drawn: "uniform" (the paper's) or "impact" (importance sampling).
    #[serde(default)]
    pub sampling: FrameSampling,
    /// Keep the weights every N steps in `snapshots/step-NNNNNNN/`, with the steps and the
    /// training seconds behind them (the bench compares models at equal steps and at equal
    /// wall time from these); 0 = none.
    #[serde(default, skip_serializing_if = "is_default")]
    pub snapshot_every: u64,
    /// And at these steps.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub snapshot_at: Vec<u64>,
    /// Stochastic weight averaging: from this step on, the weights evaluated and kept (`best/`,
    /// snapshots, `last/model`) are the mean of the weights after each step since it
    /// (`train::average`); absent = the trained weights themselves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub average_weights_from: Option<u64>,
    /// The pushforward trick (Brandstetter, Worrall & Welling 2022): each frame's input history
    /// ends in the model's own rollout of u steps from the true frames before it, u drawn
    /// uniformly from 0..=N, with no gradient through those steps; the target is the step back
    /// to the true next velocity (the target convention of the input noise). A rollout drifts
    /// where the model meets inputs its own errors made; the true frames never show it them.
    /// 0 = the true history (the paper's).
    #[serde(default, skip_serializing_if = "is_default")]
    pub pushforward_steps: usize,
    /// "mse" (the paper's) or "huber" (`TrainingLoss`).
    #[serde(default, skip_serializing_if = "is_default")]
    pub loss: TrainingLoss,
    /// The error (normalised units, per component) where "huber" turns linear; huber only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub huber_delta: Option<f64>,
}

impl TrainConfig {
    /// Every value finite and in range: a learning rate of 1e300 or inf would turn every
    /// weight non-finite within two steps.
    pub fn validate(&self) -> Result<(), String> {
        in_range("steps", self.steps, 1, 1_000_000_000)?;
        for (k, rate) in self.learning_rate.into_iter().enumerate() {
            positive_up_to(&format!("learning_rate[{k}]"), rate, 1.0)?;
        }
        in_range("noise_std", self.noise_std as f64, 0.0, 1.0)?;
        in_range("eval_every", self.eval_every, 1, u64::MAX)?;
        in_range("checkpoint_every", self.checkpoint_every, 1, u64::MAX)?;
        in_range("eval_scenes", self.eval_scenes, 1, 10_000)?;
        in_range("eval_frame_stride", self.eval_frame_stride, 1, 100_000)?;
        in_range("frames_per_step", self.frames_per_step, 1, 1024)?;
        // Each pushforward step is a forward pass more: past a few the steps cost more than
        // the frames they unroll from a scene's start.
        in_range("pushforward_steps", self.pushforward_steps, 0, 64)?;
        in_range("clip_grad_norm", self.clip_grad_norm, 0.0, 1e12)?;
        in_range("warmup_steps", self.warmup_steps, 0, self.steps)?;
        if let Some(d) = self.decay_steps {
            in_range("decay_steps", d, 1, self.steps)?;
        }
        for &step in &self.snapshot_at {
            in_range("snapshot_at", step, 1, self.steps)?;
        }
        if let Some(from) = self.average_weights_from {
            in_range("average_weights_from", from, 1, self.steps)?;
        }
        match (self.loss, self.huber_delta) {
            (TrainingLoss::Huber, Some(delta)) => positive_up_to("huber_delta", delta, 1e6)?,
            (TrainingLoss::Huber, None) => return Err("loss = \"huber\" needs huber_delta".into()),
            (TrainingLoss::Mse, Some(_)) => return Err("huber_delta is for loss = \"huber\" only".into()),
            (TrainingLoss::Mse, None) => {}
        }
        // 0 = the machine's available memory.
        in_range("memory_limit_gib", self.memory_limit_gib, 0.0, 1e6)
    }

    /// Whether the weights after `step` are kept as a snapshot.
    pub fn snapshot_due(&self, step: u64) -> bool {
        (self.snapshot_every > 0 && step.is_multiple_of(self.snapshot_every)) || self.snapshot_at.contains(&step)
    }

    /// Learning rate at `step`: lr0 * (lr1 / lr0)^(min(step, decay) / decay), times
    /// (step + 1) / warmup during the warm-up.
    pub fn learning_rate_at(&self, step: u64) -> f64 {
        let [a, b] = self.learning_rate;
        let warm = if step < self.warmup_steps {
            (step + 1) as f64 / self.warmup_steps as f64
        } else {
            1.0
        };
        let decay = self.decay_length();
        warm * a * (b / a).powf(step.min(decay) as f64 / decay as f64)
    }

    /// Steps the learning rate decays over (`decay_steps`, or all of them).
    pub fn decay_length(&self) -> u64 {
        self.decay_steps.unwrap_or(self.steps)
    }

    /// Whether this budget continues a run trained under `earlier`: more (or as many) steps,
    /// every other setting equal, and the same learning rate at every step `earlier` took.
    /// Weight averaging may be added from a step at or past `earlier`'s end, which changes
    /// none of the steps it took.
    pub fn extends(&self, earlier: &TrainConfig) -> bool {
        let averages_only_new_steps =
            earlier.average_weights_from.is_none() && self.average_weights_from.is_some_and(|f| f >= earlier.steps);
        let same_rest = TrainConfig {
            steps: earlier.steps,
            decay_steps: earlier.decay_steps,
            average_weights_from: if averages_only_new_steps {
                None
            } else {
                self.average_weights_from
            },
            ..self.clone()
        } == *earlier;
        self.steps >= earlier.steps && self.decay_length() == earlier.decay_length() && same_rest
    }
}

impl ConfigFile for TrainConfig {
    fn check(&self) -> Result<(), String> {
        self.validate()
    }
}

/// The shipped laptop budget, `configs/train/quick.toml`.
#[cfg(test)]
fn quick_budget() -> TrainConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/train/quick.toml");
    dataset::config_file::parse(&std::fs::read_to_string(path).unwrap()).unwrap()
}

mod defaults {
    pub fn frames_per_step() -> usize {
        1
    }
    pub fn eval_frame_stride() -> usize {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loss_is_mse_by_default_and_huber_needs_its_delta() {
        let run = quick_budget();
        assert_eq!(run.loss, TrainingLoss::Mse);
        assert!(
            !toml::to_string(&run).unwrap().contains("loss"),
            "mse is left out of written budgets"
        );
        let huber = TrainConfig {
            loss: TrainingLoss::Huber,
            huber_delta: Some(1.0),
            ..run.clone()
        };
        huber.validate().unwrap();
        let text = toml::to_string(&huber).unwrap();
        assert!(text.contains("loss = \"huber\""), "{text}");
        assert_eq!(dataset::config_file::parse::<TrainConfig>(&text).unwrap(), huber);
        for (bad, key) in [
            (
                TrainConfig {
                    huber_delta: None,
                    ..huber.clone()
                },
                "huber_delta",
            ),
            (
                TrainConfig {
                    huber_delta: Some(-1.0),
                    ..huber.clone()
                },
                "huber_delta",
            ),
            (
                TrainConfig {
                    huber_delta: Some(f64::NAN),
                    ..huber.clone()
                },
                "huber_delta",
            ),
            (
                TrainConfig {
                    loss: TrainingLoss::Mse,
                    ..huber.clone()
                },
                "huber_delta",
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
        let e = dataset::config_file::parse::<TrainConfig>(&text.replace("\"huber\"", "\"l1\"")).unwrap_err();
        assert!(e.to_string().contains("l1"), "{e}");
    }

    #[test]
    fn the_rate_decays_over_decay_steps_then_holds_and_only_such_a_budget_extends_a_run() {
        let run = quick_budget();
        let [a, b] = run.learning_rate;
        let on = TrainConfig {
            steps: 3 * run.steps,
            decay_steps: Some(run.steps),
            ..run.clone()
        };
        on.validate().unwrap();
        for step in [0, run.steps / 2, run.steps - 1] {
            assert_eq!(on.learning_rate_at(step), run.learning_rate_at(step), "step {step}");
        }
        for step in [run.steps, 2 * run.steps, 3 * run.steps - 1] {
            assert!(
                (on.learning_rate_at(step) - b).abs() <= 1e-12 * b,
                "held at {b} (from {a})"
            );
        }
        assert!(on.extends(&run) && run.extends(&run));
        let refused = [
            TrainConfig {
                steps: 3 * run.steps,
                ..run.clone()
            },
            TrainConfig {
                steps: run.steps / 2,
                decay_steps: Some(run.steps),
                ..run.clone()
            },
            TrainConfig {
                learning_rate: [a, b / 2.0],
                ..on.clone()
            },
            TrainConfig {
                seed: run.seed + 1,
                ..on.clone()
            },
        ];
        for other in refused {
            assert!(!other.extends(&run), "{other:?}");
        }
        // Averaging may start where the earlier run ended, not within its steps.
        let averaged_from = |from: u64| TrainConfig {
            average_weights_from: Some(from),
            ..on.clone()
        };
        assert!(averaged_from(run.steps).extends(&run));
        assert!(!averaged_from(run.steps - 1).extends(&run));
        assert!(averaged_from(run.steps).extends(&averaged_from(run.steps)));
        for bad in [0, 3 * run.steps + 1] {
            let e = averaged_from(bad).validate().unwrap_err();
            assert!(e.contains("average_weights_from"), "{e}");
        }
        let e = TrainConfig {
            decay_steps: Some(4 * run.steps),
            ..on
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("decay_steps"), "{e}");
    }

    #[test]
    fn a_budget_out_of_range_is_refused_naming_its_key() {
        let train = quick_budget();
        train.validate().unwrap();
        for (edit, key) in [
            (
                TrainConfig {
                    learning_rate: [f64::INFINITY, 1e-4],
                    ..train.clone()
                },
                "learning_rate[0]",
            ),
            (
                TrainConfig {
                    learning_rate: [1e-3, 1e300],
                    ..train.clone()
                },
                "learning_rate[1]",
            ),
            (
                TrainConfig {
                    noise_std: f32::INFINITY,
                    ..train.clone()
                },
                "noise_std",
            ),
            (
                TrainConfig {
                    memory_limit_gib: f64::NAN,
                    ..train.clone()
                },
                "memory_limit_gib",
            ),
            (
                TrainConfig {
                    memory_limit_gib: -5.0,
                    ..train.clone()
                },
                "memory_limit_gib",
            ),
            (
                TrainConfig {
                    pushforward_steps: 1000,
                    ..train.clone()
                },
                "pushforward_steps",
            ),
        ] {
            let e = edit.validate().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
    }
}
