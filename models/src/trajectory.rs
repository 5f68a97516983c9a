//! The trajectories the rest of the crate reads and writes: a scene as evaluation holds it, a
//! rollout and the blow-up that can stop one. Data only: the metrics read these, the rollout
//! code writes them, and neither needs the other.

use dataset::Scene;

use crate::features::SceneStatics;

/// When a rollout counts as blown up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlowUpLimits {
    /// Distance outside the domain box, as a fraction of its largest side.
    pub escape_fraction: f32,
    /// Speed per frame, as a fraction of the domain's largest side.
    pub speed_fraction: f32,
}

impl Default for BlowUpLimits {
    fn default() -> Self {
        // The solver keeps particles inside the box and moves them < 0.1 of it per frame; a
        // particle half a domain out, or crossing half of it in one frame, is no physics.
        BlowUpLimits {
            escape_fraction: 0.5,
            speed_fraction: 0.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BlowUp {
    #[error("frame {frame}: {count} particles have non-finite positions (first: {first:?})")]
    NonFinite {
        frame: usize,
        count: usize,
        first: Vec<usize>,
    },
    #[error("frame {frame}: {count} particles are more than {limit:.3} outside the domain (first: {first:?})")]
    Escaped {
        frame: usize,
        count: usize,
        first: Vec<usize>,
        limit: f32,
    },
    #[error(
        "frame {frame}: {count} particles move faster than {limit:.3} per frame (first: {first:?}, fastest {fastest:.3})"
    )]
    TooFast {
        frame: usize,
        count: usize,
        first: Vec<usize>,
        limit: f32,
        fastest: f32,
    },
}

impl BlowUp {
    pub fn frame(&self) -> usize {
        match self {
            BlowUp::NonFinite { frame, .. } | BlowUp::Escaped { frame, .. } | BlowUp::TooFast { frame, .. } => *frame,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Rollout {
    /// `frames * particles * 3`, the m + 1 given frames first.
    pub positions: Vec<f32>,
    pub frames: usize,
    pub particles: usize,
    /// Wall seconds of each predicted frame: features, graph, network and update.
    pub step_seconds: Vec<f64>,
    /// Set when the rollout stopped early; `frames` counts the good frames before it.
    pub blow_up: Option<BlowUp>,
}

impl Rollout {
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.particles * 3;
        &self.positions[t * n..(t + 1) * n]
    }
}

/// A scene as evaluation reads it: all frames in memory.
pub struct EvalScene {
    pub name: String,
    pub statics: SceneStatics,
    pub positions: Vec<f32>,
    pub frames: usize,
    pub particles: usize,
    /// Seconds between frames, and gravity's magnitude (m/s^2, along -y): the physical units.
    pub frame_dt: f32,
    pub gravity: f32,
}

impl EvalScene {
    /// Takes the scene's positions over (no copy of the trajectory).
    pub fn of(scene: Scene) -> EvalScene {
        EvalScene {
            name: format!("{}/{}", scene.header.split, scene.header.index),
            statics: SceneStatics::of(&scene),
            frames: scene.header.frames,
            particles: scene.header.particles,
            frame_dt: scene.header.frame_dt,
            gravity: scene.header.gravity,
            positions: scene.positions,
        }
    }

    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.particles * 3;
        &self.positions[t * n..(t + 1) * n]
    }

    /// The scene from frame `t0` on, a copy: the rollouts that start after the scenes' free fall
    /// (where the ballistic baseline is exact and every ratio to it meaningless).
    pub fn from_frame(&self, t0: usize) -> EvalScene {
        assert!(t0 < self.frames, "frame {t0} of {}", self.frames);
        EvalScene {
            name: self.name.clone(),
            statics: self.statics.clone(),
            positions: self.positions[t0 * self.particles * 3..].to_vec(),
            frames: self.frames - t0,
            ..*self
        }
    }

    /// The m + 1 frames a prediction of frame `t + 1` starts from.
    pub fn window(&self, t: usize, m: usize) -> Vec<&[f32]> {
        (t - m..=t).map(|f| self.frame(f)).collect()
    }
}
