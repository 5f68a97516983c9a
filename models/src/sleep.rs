//! Sleeping particles in a rollout (issue 40, item 2): material that has come to rest is held
//! still and costs nothing, so a frame's cost follows the moving material, not the scene's
//! particle count, as physics engines put resting bodies to sleep in islands.
//!
//! A particle falls asleep once its speed has stayed under `still_speed` for `still_frames`
//! frames; it is then held where it is (zero velocity) and left out of the network, except as
//! context: the sleeping particles within `reach_radii` connectivity radii of an awake one stay
//! in the graph (their predictions discarded), so an awake particle next to resting material
//! sees it. A moving particle (speed at least `still_speed`) within that reach wakes a sleeper.
//! The reach is not the network's whole receptive field (GNS's message passing and HGN's
//! coarse levels see further): awake predictions near the edge of the context can differ from
//! the full model's, which is why the rollout error is measured with and without sleeping on
//! the same scenes.

use serde::{Deserialize, Serialize};

use crate::features::{History, SceneStatics};
use crate::ghost::GhostSelector;
use crate::simulator::LearnedSimulator;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SleepRule {
    /// Speed under which a particle counts as still, domain units per frame. The default,
    /// 1e-4 (0.1 mm a frame, 6 mm/s at 60 frames a second), sits between the truth's settled
    /// material (~1e-6 a frame) and the creep of the models' settled material (~6e-5).
    pub still_speed: f32,
    /// Frames a particle must stay still before it sleeps.
    pub still_frames: u32,
    /// Context and wake-up distance, in connectivity radii.
    pub reach_radii: f32,
}

impl Default for SleepRule {
    fn default() -> Self {
        SleepRule {
            still_speed: 1e-4,
            still_frames: 10,
            reach_radii: 2.0,
        }
    }
}

impl SleepRule {
    /// The rule for a rollout at `k` frames a step: the same speed in metres a second (per step,
    /// k times the distance) and at least the same seconds still.
    pub fn at_stride(self, k: usize) -> SleepRule {
        SleepRule {
            still_speed: self.still_speed * k as f32,
            still_frames: self.still_frames.div_ceil(k as u32),
            ..self
        }
    }
}

/// Which particles sleep, and for how long each has been still.
#[derive(Debug, Clone)]
pub struct Sleep {
    rule: SleepRule,
    still: Vec<u32>,
    asleep: Vec<bool>,
    /// The scene's statics with the graph's particles' types, kept between frames (cloning
    /// the normal grid every frame would cost more than a small graph).
    context: Option<SceneStatics>,
}

impl Sleep {
    /// Every particle awake.
    pub fn new(particles: usize, rule: SleepRule) -> Sleep {
        Sleep {
            rule,
            still: vec![0; particles],
            asleep: vec![false; particles],
            context: None,
        }
    }

    pub fn awake(&self) -> usize {
        self.asleep.iter().filter(|&&s| !s).count()
    }

    pub fn is_asleep(&self, i: usize) -> bool {
        self.asleep[i]
    }

    /// After a frame: counts each particle's still frames, puts the long-still ones to sleep,
    /// and wakes the sleepers a moving particle has come within reach of.
    pub fn update(&mut self, history: &History, radius: f32) {
        let speed = |i: usize| history.velocity(i).iter().map(|v| v * v).sum::<f32>().sqrt();
        let mut moving = Vec::new();
        for i in 0..history.particles() {
            if speed(i) < self.rule.still_speed {
                self.still[i] = self.still[i].saturating_add(1);
                self.asleep[i] |= self.still[i] >= self.rule.still_frames;
            } else {
                self.still[i] = 0;
                self.asleep[i] = false;
                moving.push(i);
            }
        }
        let reach = self.rule.reach_radii * radius;
        let near = Cells::of(&history.positions, &moving, reach);
        for i in 0..history.particles() {
            if self.asleep[i] && near.any_within(&history.positions, history.positions[i], reach) {
                self.asleep[i] = false;
                self.still[i] = 0;
            }
        }
    }

    /// The particles the network sees this frame: the awake ones and the sleepers within reach
    /// of one, in index order.
    fn in_graph(&self, positions: &[[f32; 3]], radius: f32) -> Vec<usize> {
        let reach = self.rule.reach_radii * radius;
        let awake: Vec<usize> = (0..positions.len()).filter(|&i| !self.asleep[i]).collect();
        let near = Cells::of(positions, &awake, reach);
        (0..positions.len())
            .filter(|&i| !self.asleep[i] || near.any_within(positions, positions[i], reach))
            .collect()
    }
}

/// One frame of Algorithm 1 with sleeping particles: the network on the awake particles and
/// their sleeping context, the sleepers held still; then the same projections as
/// `rollout::step`, and the sleep state updated. With nobody asleep it is the full model's
/// frame; with everybody asleep nothing is computed.
pub fn step(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    history: &mut History,
    ghosts: Option<&GhostSelector>,
    sleep: &mut Sleep,
) {
    let a = accelerations(model, statics, history, ghosts, sleep);
    history.advance(&a);
    model.project(statics, history);
    sleep.update(history, model.config.radius);
}

/// The frame's accelerations: the full model's where nobody sleeps; else the sleepers' own
/// velocity taken back (held still) and the awake ones' from the network on them and their
/// sleeping context.
fn accelerations(
    model: &LearnedSimulator,
    statics: &SceneStatics,
    history: &History,
    ghosts: Option<&GhostSelector>,
    sleep: &mut Sleep,
) -> Vec<[f32; 3]> {
    let n = history.particles();
    let awake = sleep.awake();
    if awake == n {
        return model.accelerations(statics, history, ghosts);
    }
    let mut a: Vec<[f32; 3]> = (0..n).map(|i| history.velocity(i).map(|v| -v)).collect();
    if awake == 0 {
        return a;
    }
    let keep = sleep.in_graph(&history.positions, model.config.radius);
    let mut sub_statics = sleep.context.take().unwrap_or_else(|| statics.clone());
    sub_statics.types.clear();
    sub_statics.types.extend(keep.iter().map(|&i| statics.types[i]));
    let predicted = model.accelerations(&sub_statics, &history.subset(&keep), ghosts);
    sleep.context = Some(sub_statics);
    for (&i, p) in keep.iter().zip(predicted) {
        if !sleep.is_asleep(i) {
            a[i] = p;
        }
    }
    a
}

/// Particle indices hashed by cells of side `size`, for "is one of them within `size`".
struct Cells {
    size: f32,
    map: std::collections::HashMap<[i32; 3], Vec<usize>>,
}

impl Cells {
    fn of(positions: &[[f32; 3]], members: &[usize], size: f32) -> Cells {
        let mut map: std::collections::HashMap<[i32; 3], Vec<usize>> = Default::default();
        for &i in members {
            map.entry(cell(positions[i], size)).or_default().push(i);
        }
        Cells { size, map }
    }

    fn any_within(&self, positions: &[[f32; 3]], p: [f32; 3], distance: f32) -> bool {
        let c = cell(p, self.size);
        (0..27).any(|o| {
            let k = [c[0] + o % 3 - 1, c[1] + (o / 3) % 3 - 1, c[2] + o / 9 - 1];
            self.map.get(&k).is_some_and(|js| {
                js.iter().any(|&j| {
                    let q = positions[j];
                    (0..3).map(|d| (p[d] - q[d]).powi(2)).sum::<f32>() <= distance * distance
                })
            })
        })
    }
}

fn cell(p: [f32; 3], size: f32) -> [i32; 3] {
    p.map(|x| (x / size).floor() as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_a_stride_the_rule_keeps_its_speed_and_seconds() {
        let r = SleepRule::default();
        assert_eq!(r.at_stride(1), r);
        let r4 = r.at_stride(4);
        assert_eq!(
            (r4.still_speed, r4.still_frames, r4.reach_radii),
            (4e-4, 3, r.reach_radii)
        );
        assert!(r4.still_frames as usize * 4 >= r.still_frames as usize);
    }

    fn history(positions: Vec<[f32; 3]>, velocity: [f32; 3]) -> History {
        let n = positions.len();
        History {
            positions,
            velocities: vec![velocity; n],
            steps: 1,
        }
    }

    #[test]
    fn still_particles_sleep_after_their_frames_and_a_moving_neighbour_wakes_them() {
        let rule = SleepRule {
            still_speed: 1e-3,
            still_frames: 3,
            reach_radii: 2.0,
        };
        // Two particles 0.05 apart (within 2 radii of 0.03), one far away.
        let mut h = history(vec![[0.1, 0.1, 0.1], [0.15, 0.1, 0.1], [0.9, 0.9, 0.9]], [0.0; 3]);
        let mut s = Sleep::new(3, rule);
        for frame in 1..=3 {
            s.update(&h, 0.03);
            assert_eq!(s.awake(), if frame < 3 { 3 } else { 0 }, "frame {frame}");
        }
        // Particle 1 moves: it wakes, and wakes particle 0 within reach; 2 sleeps on.
        h.velocities[1] = [0.01, 0.0, 0.0];
        s.update(&h, 0.03);
        assert!(!s.is_asleep(0) && !s.is_asleep(1) && s.is_asleep(2));
        // The graph holds the awake ones and no sleeper out of reach.
        assert_eq!(s.in_graph(&h.positions, 0.03), vec![0, 1]);
    }
}
