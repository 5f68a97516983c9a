//! The fixed-scene evaluations a run logs every K steps: one-step and rollout errors on
//! training and validation scenes.

use super::*;

#[derive(Debug, Clone, Copy)]
pub struct Evaluation {
    pub one_step_train: f64,
    pub one_step_valid: f64,
    pub rollout_train: f64,
    pub rollout_valid: f64,
    /// Evaluation rollouts that blew up.
    pub blow_ups: usize,
}

/// Which frames an evaluation reads. The paper's: every frame and the full horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvalPlan {
    /// One-step MSE over every `frame_stride`-th frame.
    pub frame_stride: usize,
    /// Frames per rollout; 0 = the full horizon.
    pub rollout_frames: usize,
}

impl EvalPlan {
    pub const FULL: EvalPlan = EvalPlan {
        frame_stride: 1,
        rollout_frames: 0,
    };

    pub fn of(budget: &TrainConfig) -> EvalPlan {
        EvalPlan {
            frame_stride: budget.eval_frame_stride,
            rollout_frames: budget.eval_rollout_frames,
        }
    }
}

/// One-step MSE and rollout MSE of each scene, averaged over the scenes of each set.
pub fn evaluate(model: &LearnedSimulator, train: &[EvalScene], valid: &[EvalScene], plan: EvalPlan) -> Evaluation {
    let rollout_frames = plan.rollout_frames;
    let m = model.config.history;
    let mut blow_ups = 0;
    let mut measure = |scenes: &[EvalScene]| -> (f64, f64) {
        let (mut one, mut roll) = (0.0, 0.0);
        for s in scenes {
            one += one_step_mse(model, s, plan.frame_stride);
            let frames = if rollout_frames == 0 {
                s.frames
            } else {
                rollout_frames.min(s.frames)
            };
            let r = rollout(model, &s.statics, &s.window(m, m), frames, BlowUpLimits::default());
            blow_ups += r.blow_up.is_some() as usize;
            roll += rollout_mse(&r, s, m + 1);
        }
        let k = scenes.len().max(1) as f64;
        (one / k, roll / k)
    };
    let (one_step_train, rollout_train) = measure(train);
    let (one_step_valid, rollout_valid) = measure(valid);
    Evaluation {
        one_step_train,
        one_step_valid,
        rollout_train,
        rollout_valid,
        blow_ups,
    }
}
