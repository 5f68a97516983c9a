//! The models against the solver, both timed in the same run.

use super::*;

pub(super) fn solver_section(w: &mut Writer, dir: &Path) -> Result<()> {
    w.md += "## Against the solver\n\n";
    let Some(s) = w.record::<SolverRecord>(dir, Stage::Solver)? else {
        return Ok(());
    };
    w.md += &solver_caption(&s);
    let mut t = TableBuilder::new(&[
        "scene",
        "model",
        "frames/step",
        "particles",
        "frames",
        "MPM CPU-s/frame",
        "MPM s/frame",
        "MPM substeps/frame",
        "model CPU-s/frame",
        "model ms/frame",
        "MPM / model, CPU",
        "MPM / model, wall",
        "model rollout MSE",
        "frames reached",
        "sleeping: CPU-s/frame",
        "sleeping: awake",
        "sleeping: rollout MSE",
    ]);
    let main = s.scenes.iter().map(|c| (c, s.model.as_str(), 1));
    let strided = s.strides.iter().flat_map(|st| {
        st.scenes
            .iter()
            .map(move |c| (c, st.model.as_str(), st.frames_per_step))
    });
    for (c, model, k) in main.chain(strided) {
        let (cpu, wall) = solver_ratios(c);
        t.row(vec![
            c.scene.clone().into(),
            model.to_string().into(),
            k.into(),
            c.particles.into(),
            c.frames.into(),
            c.mpm_cpu_seconds_per_frame.into(),
            c.mpm_wall_seconds_per_frame.into(),
            c.mpm_substeps_per_frame.into(),
            c.model_cpu_seconds_per_frame.into(),
            c.model_ms_per_frame.into(),
            cpu.into(),
            wall.into(),
            c.model_rollout_mse.into(),
            c.model_frames_reached.into(),
            c.sleeping.as_ref().and_then(|z| z.cpu_seconds_per_frame).into(),
            c.sleeping
                .as_ref()
                .map(|z| format!("{:.0}%", 100.0 * z.awake_fraction))
                .unwrap_or("-".into())
                .into(),
            c.sleeping.as_ref().map(|z| z.rollout_mse).into(),
        ]);
    }
    w.table(t, "solver")
}

/// The scene's MPM time over the model's, in CPU seconds and in wall seconds.
pub(super) fn solver_ratios(c: &SolverScene) -> (Option<f64>, Option<f64>) {
    let cpu = c
        .mpm_cpu_seconds_per_frame
        .zip(c.model_cpu_seconds_per_frame)
        .map(|(m, l)| m / l);
    let wall = c.mpm_wall_seconds_per_frame.map(|m| 1e3 * m / c.model_ms_per_frame);
    (cpu, wall)
}

/// What was timed where, and the paired ratios over the scenes.
pub(super) fn solver_caption(s: &SolverRecord) -> String {
    let host = s.host.as_ref().map_or("an unrecorded host".into(), |h| h.describe());
    let matmul = s
        .matmul_gflops
        .map_or(String::new(), |g| format!(", 2048^3 f32 matmul {g:.0} GFLOP/s"));
    let mut md = format!(
        "Validation scenes with {}x the particle groups (the paper compares HGN with Taichi Elements at ~40k particles; \
         the solver here is this project's). Both timed in this run on {host}{matmul}: the MPM re-simulating each scene \
         on one Taichi thread, {} rolling it out from the MPM's first frames on {} thread(s), graph building included; \
         every frame after each side's first (kernel compilation, first allocations). Ratios above 1: the MPM is \
         slower.\n\n",
        s.groups_factor, s.model, s.model_threads
    );
    md += &ratio_lines(&s.scenes, &s.model);
    md += &sleeping_lines(&s.scenes);
    for st in &s.strides {
        let _ = writeln!(
            md,
            "- {} at {} frames a step (trained on the training scenes at that stride; its times a step over {}, per \
             simulated frame; its rollout error on its own frames, {} apart, given the first m + 1 of them):",
            st.model, st.frames_per_step, st.frames_per_step, st.frames_per_step
        );
        md += &indented(&ratio_lines(&st.scenes, &st.model));
        md += &indented(&sleeping_lines(&st.scenes));
    }
    if s.scenes.iter().any(|c| c.mpm_reproduced == Some(false)) {
        md += "- A replay did not reproduce its stored frames bit for bit (another CPU or code made the data).\n";
    }
    md + "\n"
}

/// The MPM over `model` in CPU and in wall seconds, paired over the scenes.
fn ratio_lines(scenes: &[SolverScene], model: &str) -> String {
    let nan = |x: Option<f64>| x.unwrap_or(f64::NAN);
    let side = |f: &dyn Fn(&SolverScene) -> f64| scenes.iter().map(f).collect::<Vec<f64>>();
    let cpu = PairedRatio::of(
        &side(&|c| nan(c.mpm_cpu_seconds_per_frame)),
        &side(&|c| nan(c.model_cpu_seconds_per_frame)),
    );
    let wall = PairedRatio::of(
        &side(&|c| nan(c.mpm_wall_seconds_per_frame)),
        &side(&|c| c.model_ms_per_frame / 1e3),
    );
    let mut md = String::new();
    for (what, ratio) in [("CPU seconds", cpu), ("wall seconds", wall)] {
        if ratio.scenes > 0 {
            let _ = writeln!(
                md,
                "- MPM / {model} in {what}, paired over scenes: {} (lower: the MPM was faster)",
                ratio.text()
            );
        }
    }
    md
}

fn indented(lines: &str) -> String {
    lines.lines().map(|l| format!("  {l}\n")).collect()
}

/// The sleeping rollouts against the MPM (CPU seconds) and against the full rollouts (error),
/// paired over the scenes; empty for records made before them.
fn sleeping_lines(scenes: &[SolverScene]) -> String {
    let with: Vec<(&SolverScene, &SleepingRollout)> = scenes
        .iter()
        .filter_map(|c| c.sleeping.as_ref().map(|z| (c, z)))
        .collect();
    let Some((_, first)) = with.first() else {
        return String::new();
    };
    let nan = |x: Option<f64>| x.unwrap_or(f64::NAN);
    let col = |f: &dyn Fn(&SolverScene, &SleepingRollout) -> f64| with.iter().map(|(c, z)| f(c, z)).collect::<Vec<_>>();
    let speed = PairedRatio::of(
        &col(&|c, _| nan(c.mpm_cpu_seconds_per_frame)),
        &col(&|_, z| nan(z.cpu_seconds_per_frame)),
    );
    let error = PairedRatio::of(&col(&|_, z| z.rollout_mse), &col(&|c, _| c.model_rollout_mse));
    let awake = col(&|_, z| z.awake_fraction);
    let r = first.rule;
    format!(
        "- With particles at rest asleep (still under {} a frame for {} frames; context and wake-up within {} \
         connectivity radii; `models::sleep`), {:.0}% of the particles awake on average: MPM / model in CPU seconds \
         {}; rollout MSE with sleeping / without {}\n",
        r.still_speed,
        r.still_frames,
        r.reach_radii,
        100.0 * models::metrics::mean(&awake),
        speed.text(),
        error.text()
    )
}
