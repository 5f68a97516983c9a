//! The model benchmark as markdown: the results table, the paper's ratios, the speed ceiling
//! (`ceiling`), where a frame's time goes, and the notes.

use super::*;

impl ModelsBench {
    /// Where a frame's time goes on the first dataset with obstacles (`models::profile`): one
    /// row per stage, per model its inference and training ms a frame with the share of the
    /// frame. Stages nest (the network's inside a training step's forward), so shares of one
    /// column add up to more than 100% only where a stage holds others.
    pub fn profile_table(&self) -> TableBuilder {
        let dataset = self
            .results
            .iter()
            .find(|r| r.with_obstacles == Some(true))
            .map(|r| r.dataset.clone());
        let results: Vec<&ProbeResult> = self
            .results
            .iter()
            .filter(|r| Some(&r.dataset) == dataset.as_ref() && !r.inference_profile.is_empty())
            .collect();
        let mut stages: Vec<String> = Vec::new();
        for r in &results {
            for s in r.inference_profile.iter().chain(&r.training_profile) {
                if !stages.contains(&s.name) {
                    stages.push(s.name.clone());
                }
            }
        }
        // The products cut across the stages: last, after the frame they add up in.
        stages.sort_by_key(|s| s == models::profile::LINEAR_PRODUCTS);
        let mut header = vec!["stage".to_string()];
        for r in &results {
            header.push(format!("{} inference ms (share)", r.model));
            header.push(format!("{} training ms (share)", r.model));
        }
        let mut t = TableBuilder::new(&header.iter().map(String::as_str).collect::<Vec<_>>());
        for stage in &stages {
            let mut row: Vec<Cell> = vec![stage.clone().into()];
            for r in &results {
                for sections in [&r.inference_profile, &r.training_profile] {
                    row.push(profile_cell(sections, stage).into());
                }
            }
            t.row(row);
        }
        t
    }

    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Model benchmark\n\n{} thread(s) on {} ({}); plain 2048^3 f32 matmul: **{:.0} GFLOP/s**. Up to {} validation \
             (inference) and {} training scenes per dataset, every {}th frame, taken round the scenes until a phase has \
             spent {:.0} s. Untrained weights: time and memory do not depend on them. An inference ratio is paired over \
             the frames both models timed, with its 95% interval.\n\n",
            self.threads,
            self.device,
            self.host.as_ref().map_or("host not recorded".into(), |h| h.describe()),
            self.matmul_gflops,
            self.scenes,
            self.scenes,
            self.stride,
            self.seconds_per_phase
        );
        s += &self.results_table().markdown();
        let mut t = TableBuilder::new(&["ratio", "here", "paper", "target", "met"]);
        for r in self.ratios() {
            t.row(vec![
                r.what.clone().into(),
                r.value_text().into(),
                r.paper_text().into(),
                r.target_text().into(),
                r.met_text().into(),
            ]);
        }
        s += "\n";
        s += &t.markdown();
        let ceiling = self.ceiling_table();
        if !ceiling.is_empty() {
            s += &format!("\n{CEILING_CAPTION}\n\n");
            s += &ceiling.markdown();
            s += "\n";
            for line in self.ceiling_notes() {
                s += &format!("{line}\n");
            }
        }
        let profile = self.profile_table();
        if !profile.is_empty() {
            s += "\nWhere a frame's time goes (each stage timed on its own, over some of the timed frames):\n\n";
            s += &profile.markdown();
        }
        s += &self.notes();
        s
    }

    /// One row per model and dataset: graph sizes, inference and training time and memory.
    pub(super) fn results_table(&self) -> TableBuilder {
        let mut t = TableBuilder::new(&[
            "dataset",
            "model",
            "particles",
            "graph nodes",
            "graph edges",
            "inference frames",
            "ms/frame",
            "GFLOP/s",
            "peak MiB",
            "training frames",
            "ms/step",
            "GFLOP/s (3x forward FLOPs)",
            "peak MiB",
        ]);
        for r in &self.results {
            let training: [String; 4] = match &r.training {
                Some(t) => [
                    t.frames.to_string(),
                    format!("{:.1} ± {:.1}", t.ms_per_frame, t.ms_std),
                    format!("{:.0}", t.achieved_gflops),
                    fixed(t.peak_mib, 0),
                ],
                None => [
                    "0".into(),
                    r.training_estimate_gib
                        .map_or("-".into(), |g| format!("would need {g:.1} GiB")),
                    "-".into(),
                    "-".into(),
                ],
            };
            let inference = [
                r.dataset.clone(),
                r.model.clone(),
                format!("{:.0}", r.particles_mean),
                format!("{:.0}", r.nodes_mean),
                format!("{:.0}", r.edges_mean),
                r.inference.frames.to_string(),
                format!("{:.1} ± {:.1}", r.inference.ms_per_frame, r.inference.ms_std),
                format!("{:.0}", r.inference.achieved_gflops),
                fixed(r.inference.peak_mib, 0),
            ];
            t.row(inference.into_iter().chain(training).map(Cell::from).collect());
        }
        t
    }

    /// The frames a phase skipped and the cases that failed, as a markdown list.
    pub(super) fn notes(&self) -> String {
        let mut s = String::new();
        let notes: Vec<String> = self
            .results
            .iter()
            .flat_map(|r| {
                let memory = [("inference", &r.inference_memory), ("training", &r.training_memory)]
                    .map(|(phase, c)| (phase, c.and_then(|c| c.text())));
                [
                    ("inference", r.inference_skipped.clone()),
                    ("training", r.training_skipped.clone()),
                ]
                .into_iter()
                .chain(memory)
                .filter_map(move |(phase, n)| n.map(|n| format!("- {} on {}, {phase}: {n}\n", r.model, r.dataset)))
            })
            .collect();
        if !notes.is_empty() {
            s += "\n";
            s += &notes.concat();
        }
        for line in self.case_notes() {
            s += &format!("\n{line}\n");
        }
        s
    }

    /// One markdown bullet per case that failed or was not timed, with why.
    pub fn case_notes(&self) -> Vec<String> {
        let failed = self.failures.iter().map(|f| (f, ""));
        let skipped = self.skipped.iter().map(|f| (f, "not timed: "));
        failed
            .chain(skipped)
            .map(|(f, what)| {
                format!(
                    "- {} on {}: {what}{}",
                    f.case.model.display(),
                    f.case.dataset.display(),
                    f.message
                )
            })
            .collect()
    }
}

/// `v` with `p` decimals, "-" where absent.
pub(super) fn fixed(v: Option<f64>, p: usize) -> String {
    v.map_or("-".to_string(), |x| format!("{x:.p$}"))
}

/// The rate of the linear layers' products in the profiled inference frames: their FLOPs over
/// the time inside them (`profile::LINEAR_PRODUCTS`); None for records without either.
pub(super) fn products_gflops(r: &ProbeResult) -> Option<f64> {
    let gflop = r.inference_profile_gflop?;
    let products = r
        .inference_profile
        .iter()
        .find(|s| s.name == models::profile::LINEAR_PRODUCTS)?;
    (products.ms > 0.0).then(|| gflop / (products.ms / 1e3))
}

/// A stage's ms per profiled frame and its share of the frame, "-" where it did not run.
pub(super) fn profile_cell(sections: &[models::profile::Section], stage: &str) -> String {
    let frame = sections.iter().find(|s| s.name == models::profile::FRAME);
    match (sections.iter().find(|s| s.name == stage), frame) {
        (Some(s), Some(f)) if f.calls > 0 && f.ms > 0.0 => {
            format!("{:.1} ({:.0}%)", s.ms / f.calls as f64, 100.0 * s.ms / f.ms)
        }
        _ => "-".into(),
    }
}
