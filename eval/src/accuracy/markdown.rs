//! An accuracy record as markdown: the summary against the baselines, the horizons, the
//! scenes and the materials.

use super::*;

impl Accuracy {
    pub fn markdown(&self) -> String {
        let sum = self.summary();
        let mut s = format!("# {} on {} ({})\n\n", self.model, self.dataset, self.split_label());
        s += &format!(
            "Means over {} scenes with 95% bootstrap intervals over scenes; ratios are the geometric mean of the per-scene \
             ratios with a paired 95% Student-t interval on their log. One-step MSE (normalised acceleration): model {}, \
             constant velocity {}, gravity {} (model / {}: {}); per frame median {}, 90th percentile {}, max {}. Rollout \
             position MSE (m^2): model {}, stay {}, ballistic {} (model / {}: {}); {} of {} rollouts survived ({}).\n\n",
            sum.scenes,
            sum.one_step.text(),
            sum.constant_velocity.text(),
            sum.gravity.map_or("-".into(), |g| g.text()),
            sum.one_step_baseline,
            sum.one_step_ratio.text(),
            sum.frame_median.map_or("-".into(), sig),
            sum.frame_p90.map_or("-".into(), sig),
            sum.frame_max.map_or("-".into(), sig),
            sum.rollout.text(),
            sum.stay.text(),
            sum.ballistic.text(),
            sum.rollout_baseline,
            sum.rollout_ratio.text(),
            sum.survived,
            sum.scenes,
            walls_text(self.walls),
        );
        if let Some(f) = sum.free_fall {
            s += &format!(
                "Free-fall ratio (the predicted acceleration along gravity over g, on the particles the MPM has in free \
                 fall on the evaluated frames; 1 falls at g, both one-step baselines ~0): {}.\n\n",
                f.text()
            );
        }
        if let Some(e) = sum.obstacle_entries {
            s += &format!(
                "Entered obstacles (ours): the share of particles inside an obstacle at some predicted frame, model {} \
                 against the ballistic baseline's {} and the truth's {} on the same frames (the MPM stops its particles at \
                 the surface).\n\n",
                e.model.text(),
                e.ballistic.text(),
                e.truth.text()
            );
        }
        let horizons: Vec<String> = HORIZONS.iter().map(|h| format!("MSE@{h} (LB)")).collect();
        let mut names = vec![
            "scene",
            "particles",
            "one-step MSE",
            "constant velocity",
            "gravity",
            "free fall (g)",
            "rollout MSE (m^2)",
            "stay",
            "ballistic",
        ];
        names.extend(horizons.iter().map(String::as_str));
        names.extend([
            "Sinkhorn (eps fixed)",
            "KE error (LB)",
            "entered obstacles (truth)",
            "frames reached",
            "ms/frame",
        ]);
        let mut t = TableBuilder::new(&names);
        for a in &self.scenes {
            let mut row: Vec<Cell> = vec![
                a.scene.clone().into(),
                a.particles.into(),
                sig(a.one_step_mse).into(),
                sig(mean_normalised(&a.constant_velocity)).into(),
                if a.gravity.is_empty() {
                    "-".into()
                } else {
                    sig(mean_normalised(&a.gravity)).into()
                },
                Self::scene_free_fall(a)
                    .map_or("-".into(), |r| format!("{r:.3}"))
                    .into(),
                sig(a.rollout_mse).into(),
                sig(mean(&a.stay_errors)).into(),
                sig(mean(&a.ballistic_errors)).into(),
            ];
            row.extend(a.horizon_mse.iter().map(|(_, v)| v.map_or("-".into(), sig).into()));
            let blew_up = if a.blow_up.is_some() { " (blew up)" } else { "" };
            // The measures over the frames reached are not numbers for a rollout that died.
            let reached = |text: String| -> Cell {
                match a.blow_up {
                    Some(_) => format!("diverged at {}", a.frames_reached).into(),
                    None => text.into(),
                }
            };
            row.extend([
                reached(sig(a.sinkhorn)),
                reached(sig(a.kinetic_energy_error)),
                reached(
                    a.obstacle_entries
                        .map_or("-".into(), |o| format!("{:.3} ({:.3})", o.model, o.truth)),
                ),
                format!("{}/{}{blew_up}", a.frames_reached, a.frames).into(),
                format!("{:.1}", a.ms_per_frame).into(),
            ]);
            t.row(row);
        }
        s += &t.markdown();
        for a in self.scenes.iter().filter(|a| a.blow_up.is_some()) {
            s += &format!("\n- {}: {}", a.scene, a.blow_up.as_deref().unwrap_or_default());
        }
        s + &self.material_markdown()
    }

    pub(super) fn material_markdown(&self) -> String {
        let materials = self.by_material();
        if materials.is_empty() {
            return String::new();
        }
        let s = "\n\nRollout position MSE (m^2) by material, over the frames each rollout reached; `share`: the \
                     material's part of its scenes' rollout error (mean over the scenes that hold it).\n\n"
            .to_string();
        let mut t = TableBuilder::new(&["material", "scenes", "rollout MSE (m^2)", "ballistic", "ratio", "share"]);
        for m in &materials {
            t.row(vec![
                m.material.name().into(),
                m.scenes.into(),
                m.mse.text().into(),
                m.ballistic.text().into(),
                format!("{:.2}", m.ratio).into(),
                format!("{:.2}", m.share).into(),
            ]);
        }
        s + &t.markdown()
    }
}
