//! Each f32 model's speed ceiling on this machine: the shortest time its linear layers' FLOPs
//! allow at the run's matmul rate, and whether the paper's targets lie within it.

use super::markdown::*;
use super::*;

impl ModelsBench {
    /// Each f32 model's speed ceiling on this machine: its linear layers' FLOPs a frame at the
    /// run's plain matmul rate, the shortest time a frame could take were every other stage
    /// free and every product as fast as a 2048^3 one (HGN's are [rows x 128] x [128 x 128],
    /// slower than that), beside the time measured. Training counts 3x the forward's FLOPs
    /// (the backward's two products per forward one). bf16 models are left out: the matmul
    /// rate is f32's.
    pub fn ceiling_table(&self) -> TableBuilder {
        let mut t = TableBuilder::new(&[
            "dataset",
            "model",
            "particles",
            "inference GFLOP/frame",
            "inference floor ms",
            "inference ms",
            "inference ms / floor",
            "training GFLOP/step",
            "training floor ms",
            "training most steps/s",
            "training steps/s",
            "products GFLOP/s",
            "products / matmul",
        ]);
        let floor = |p: &Phase| self.floor_ms(p);
        for r in self.f32_results() {
            let tr = r.training.as_ref();
            let inference_floor = floor(&r.inference);
            let products = products_gflops(r);
            t.row(vec![
                r.dataset.clone().into(),
                r.model.clone().into(),
                r.particles_mean.into(),
                r.inference.gflop_per_frame.into(),
                inference_floor.into(),
                r.inference.ms_per_frame.into(),
                (r.inference.ms_per_frame / inference_floor).into(),
                tr.map(|p| p.gflop_per_frame).into(),
                tr.map(floor).into(),
                tr.map(|p| 1e3 / floor(p)).into(),
                tr.map(|p| 1e3 / p.ms_per_frame).into(),
                products.into(),
                products.map(|g| g / self.matmul_gflops).into(),
            ]);
        }
        t
    }

    /// Whether HGN's speed targets (issue 13: inference at most 30 ms a frame, training at
    /// least 10 steps a second, at ~3.6k particles) are within the ceiling of
    /// `ceiling_table`: a target beyond it cannot be met in f32 on this machine by any
    /// implementation of the same network, only by fewer FLOPs or a faster number format.
    pub fn ceiling_notes(&self) -> Vec<String> {
        let reach = |fits: bool| {
            if fits {
                "within reach"
            } else {
                "**out of reach** in f32 here"
            }
        };
        self.f32_results()
            .filter(|r| r.model == "hgn")
            .flat_map(|r| {
                let head = format!("- hgn on {} ({:.0} particles)", r.dataset, r.particles_mean);
                let inference = self.floor_ms(&r.inference);
                let mut lines = vec![format!(
                    "{head}: inference at least {inference:.0} ms a frame at {:.0} GFLOP/s against the target's \
                     {HGN_INFERENCE_TARGET_MS:.0} ms: {}",
                    self.matmul_gflops,
                    reach(inference <= HGN_INFERENCE_TARGET_MS)
                )];
                if let Some(g) = products_gflops(r) {
                    let share = g / self.matmul_gflops;
                    lines.push(format!(
                        "{head}: the linear layers' products at {g:.0} GFLOP/s, {:.0}% of the plain matmul's, against \
                         the target's {:.0}%: {}; the whole frame's linear FLOPs at {:.0}% of it (the floor over the \
                         time measured)",
                        100.0 * share,
                        100.0 * HGN_PRODUCTS_TARGET_SHARE,
                        if share >= HGN_PRODUCTS_TARGET_SHARE {
                            "met"
                        } else {
                            "**not met**"
                        },
                        100.0 * inference / r.inference.ms_per_frame
                    ));
                }
                if let Some(t) = &r.training {
                    let most = 1e3 / self.floor_ms(t);
                    lines.push(format!(
                        "{head}: training at most {most:.1} steps a second against the target's \
                         {HGN_TRAINING_TARGET_STEPS_PER_S:.0}: {}",
                        reach(most >= HGN_TRAINING_TARGET_STEPS_PER_S)
                    ));
                }
                lines
            })
            .collect()
    }

    /// The f32 models' results, whose ceiling the f32 matmul rate sets.
    pub(super) fn f32_results(&self) -> impl Iterator<Item = &ProbeResult> {
        self.results
            .iter()
            .filter(|r| r.precision == Some(models::Precision::F32) && self.matmul_gflops > 0.0)
    }

    /// The ms a phase's linear-layer FLOPs take at the run's plain matmul rate.
    pub(super) fn floor_ms(&self, phase: &Phase) -> f64 {
        phase.gflop_per_frame / self.matmul_gflops * 1e3
    }
}
