//! What a training curve draws, for the report's curves and `harness bench curves` alike: the
//! log's error measures and its x axes.

use models::baselines::EvalBaselines;
use train::LogRow;

/// Which column of the log a figure draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    OneStep,
    Rollout,
}

impl Metric {
    pub fn name(self) -> &'static str {
        match self {
            Metric::OneStep => "one-step",
            Metric::Rollout => "rollout",
        }
    }

    pub const ALL: [Metric; 2] = [Metric::OneStep, Metric::Rollout];

    /// The validation scenes' value of a log row.
    pub fn of(self, r: &LogRow) -> f64 {
        match self {
            Metric::OneStep => r.one_step_valid,
            Metric::Rollout => r.rollout_valid,
        }
    }

    /// The training scenes' value of a log row.
    pub fn train_of(self, r: &LogRow) -> f64 {
        match self {
            Metric::OneStep => r.one_step_train,
            Metric::Rollout => r.rollout_train,
        }
    }

    pub fn baseline(self, b: &EvalBaselines) -> f64 {
        match self {
            Metric::OneStep => b.one_step_valid(),
            Metric::Rollout => b.rollout_valid(),
        }
    }

    pub fn axis(self) -> &'static str {
        match self {
            Metric::OneStep => "validation one-step MSE (normalised acceleration)",
            Metric::Rollout => "validation rollout position MSE (m^2)",
        }
    }

    /// The y axis of the report's curves, validation and training scenes together.
    pub fn curve_label(self) -> &'static str {
        match self {
            Metric::OneStep => "one-step MSE (normalised acceleration)",
            Metric::Rollout => "rollout position MSE",
        }
    }

    /// The baselines whose better one a figure draws.
    pub fn baselines(self) -> &'static str {
        match self {
            Metric::OneStep => "constant velocity / mean acceleration",
            Metric::Rollout => "stay / ballistic",
        }
    }

    pub fn baseline_name(self) -> String {
        format!("better baseline: {}", self.baselines())
    }
}

/// A training curve's x axis: the log's step or its training seconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum XAxis {
    Step,
    Seconds,
}

impl XAxis {
    pub fn of(by_seconds: bool) -> XAxis {
        if by_seconds { XAxis::Seconds } else { XAxis::Step }
    }

    pub fn value(self, r: &LogRow) -> f64 {
        match self {
            XAxis::Step => r.step as f64,
            XAxis::Seconds => r.elapsed_s,
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            XAxis::Step => "training step",
            XAxis::Seconds => "training seconds",
        }
    }
}
