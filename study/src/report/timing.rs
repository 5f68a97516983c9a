//! The timing and memory section, from the model benchmark's record.

use super::*;

pub(super) fn timing_section(w: &mut Writer, dir: &Path) -> Result<()> {
    w.md += "## Timing and memory\n\n";
    let Some(bench) = w.record::<ModelsBench>(dir, Stage::Timing)? else {
        return Ok(());
    };
    let _ = write!(
        w.md,
        "Each model in its own process on {} thread(s), {} ({}); plain 2048^3 matmul {:.0} GFLOP/s. Inference: every {}th \
         frame of up to {} validation scenes, graph building included; training: the same on training scenes, one step per \
         frame. Peak memory: the resident set above the process's baseline. An inference ratio is paired over the frames \
         both models timed, with its 95% interval.\n\n",
        bench.threads,
        bench.device,
        bench.host.as_ref().map_or("host not recorded".into(), |h| h.describe()),
        bench.matmul_gflops,
        bench.stride,
        bench.scenes
    );
    w.table(timing_table(&bench), "timing")?;
    let mut t = TableBuilder::new(&["ratio", "here", "95% interval", "paper", "target", "met"]);
    for r in bench.ratios() {
        let interval = r.interval.map(|(lo, hi)| format!("[{lo:.3}, {hi:.3}]"));
        t.row(vec![
            r.what.clone().into(),
            r.value.into(),
            interval.unwrap_or_default().into(),
            r.paper_text().into(),
            r.target_text().into(),
            r.met_text().into(),
        ]);
    }
    w.table(t, "ratios")?;
    let ceiling = bench.ceiling_table();
    if !ceiling.is_empty() {
        let _ = writeln!(w.md, "{}\n", eval::bench_models::CEILING_CAPTION);
        w.table(ceiling, "ceiling")?;
        for line in bench.ceiling_notes() {
            let _ = writeln!(w.md, "{line}");
        }
        w.md += "\n";
    }
    let profile = bench.profile_table();
    if !profile.is_empty() {
        w.md += "Where a frame's time goes (`models::profile`): each stage timed on its own over some of the timed frames, \
                 ms a frame and share of the frame. The network's stages of a training step are its forward pass; the \
                 backward pass and the optimiser's update follow them.\n\n";
        w.table(profile, "profile")?;
    }
    for line in bench.case_notes() {
        let _ = writeln!(w.md, "{line}");
    }
    Ok(())
}

/// One row per model and dataset of the timing stage, with the note of a skipped phase.
fn timing_table(bench: &ModelsBench) -> TableBuilder {
    let mut t = TableBuilder::new(&[
        "dataset",
        "model",
        "particles",
        "edges",
        "inference ms/frame",
        "inference GFLOP/s",
        "inference peak MiB",
        "training ms/step",
        "training GFLOP/s (3x forward FLOPs)",
        "training peak MiB",
        "note",
    ]);
    for r in &bench.results {
        let tr = r.training.as_ref();
        t.row(vec![
            r.dataset.clone().into(),
            r.model.clone().into(),
            r.particles_mean.into(),
            r.edges_mean.into(),
            r.inference.ms_per_frame.into(),
            r.inference.achieved_gflops.into(),
            r.inference.peak_mib.into(),
            tr.map(|t| t.ms_per_frame).into(),
            tr.map(|t| t.achieved_gflops).into(),
            tr.and_then(|t| t.peak_mib).into(),
            r.training_skipped
                .clone()
                .or(r.inference_skipped.clone())
                .unwrap_or_default()
                .into(),
        ]);
    }
    t
}
