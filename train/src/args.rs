//! The line `harness train` ends with (its flags: `commands::TrainArgs`).

use std::path::Path;

use crate::TrainOutcome;

impl TrainOutcome {
    /// How the run ended, in one line: step, speed, best validation error, folder.
    pub fn summary(&self, run_dir: &Path) -> String {
        let s = &self.state;
        let what = if self.finished {
            "finished"
        } else if self.interrupted {
            "interrupted"
        } else {
            "stopped"
        };
        let mut line = String::new();
        if let Some(m) = &self.memory {
            line += &format!(
                "training memory: about {:.2} GiB per step (measured at {} sizes)\n",
                m.predicted_gib(),
                m.measured.len()
            );
        }
        line += &format!(
            "{what} at step {} ({:.1} steps/s); best validation one-step MSE {} at step {}; {}",
            s.step,
            s.step as f64 / s.train_seconds.max(1e-9),
            s.best_valid.map_or("-".into(), |v| format!("{v:.4e}")),
            s.best_step.map_or("-".into(), |v| v.to_string()),
            run_dir.display()
        );
        line
    }
}
