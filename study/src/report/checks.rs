//! The predictability floor, the solver's physics checks and the stability suite.

use super::*;

/// The MPM against itself (`eval::predictability`), each model's rollout ratio beside it on
/// the same dataset, split and particles.
pub(super) fn predictability_section(w: &mut Writer, dir: &Path) -> Result<()> {
    let path = stage_path(dir, Stage::Predictability);
    if !path.exists() {
        return Ok(());
    }
    let p: eval::predictability::Predictability = read(&path)?;
    let records: Vec<AccuracyRecord> = stages(dir)?;
    let beside: Vec<eval::predictability::Beside> = records
        .iter()
        .filter(|r| r.accuracy.dataset == p.dataset && r.accuracy.split == p.split)
        .map(|r| eval::predictability::Beside::of(&r.accuracy))
        .collect();
    let _ = write!(
        w.md,
        "## The predictability floor\n\n{} On {} ({}); `models / ballistic`: each model's rollout MSE over the \
         ballistic baseline's on the same scenes (the accuracy tables above).\n\n",
        eval::predictability::INTRO,
        p.dataset,
        p.split
    );
    w.table(p.table(&beside), "predictability")
}

pub(super) fn physics_section(w: &mut Writer, dir: &Path) -> Result<()> {
    let path = stage_path(dir, Stage::Physics);
    if !path.exists() {
        return Ok(());
    }
    use dataset::config_file::ConfigFile;
    let checks: Vec<commands::PhysicsCheck> = read(&path)?;
    let seconds = crate::config::BenchConfig::load(&dir.join(crate::CONFIG_STAMP))
        .ok()
        .and_then(|c| c.physics)
        .map_or("the planned".to_string(), |p| format!("{}", p.seconds));
    let _ = write!(
        w.md,
        "## The solver's physics

The data's solver against laws it must obey (`generator::physics`, the scenes of the \
         physics tests): {seconds} s of simulated time per scene. A criterion states the law; `holds` is `-` where a row \
         only reports.\n\n"
    );
    w.table(commands::PhysicsCheck::table(&checks), "physics")
}

pub(super) fn stability_section(w: &mut Writer, dir: &Path) -> Result<()> {
    w.md += "## Stability at the extremes\n\nEach case starts from a validation scene changed as named; a rollout stops where \
             particles turn non-finite, leave the domain by half its size or cross half of it in a frame. Drifts compare the \
             last frame reached with the first predicted one.\n\n";
    let outcomes: Vec<Outcome> = flatten(stages(dir)?);
    let mut t = TableBuilder::new(&[
        "model",
        "case",
        "particles",
        "frames",
        "verdict",
        "KE drift",
        "extent drift",
        "ms/frame",
    ]);
    for o in &outcomes {
        t.row(vec![
            o.model.clone().into(),
            o.case.clone().into(),
            o.particles.into(),
            format!("{}/{}", o.frames_reached, o.frames).into(),
            o.verdict().into(),
            o.kinetic_energy_drift.into(),
            o.extent_drift.into(),
            o.ms_per_frame.into(),
        ]);
    }
    w.table(t, "stability")
}
