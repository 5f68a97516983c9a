//! The models against each other at equal training steps and seconds.

use super::*;

/// The solver's physics checks, where the study ran them (`[physics]` in its config).
pub(super) fn budgets_section(w: &mut Writer, dir: &Path) -> Result<()> {
    let records: Vec<BudgetsRecord> = stages(dir)?;
    if records.is_empty() {
        return Ok(());
    }
    w.md += "## Equal budgets\n\nEvery model at the fewest training steps any model had and at the fewest training \
             seconds (evaluations excluded), from the weights its run kept on the way (its last ones within the budget), \
             all on the same scenes and frames. `-` where a run kept no weights within the budget. Ratios are over the \
             better baseline on these frames, as in the accuracy tables.\n\n";
    for r in &records {
        let _ = write!(
            w.md,
            "On {} ({}: {} scene(s), one step every {}th frame, {}-frame rollouts from frame {}): {} steps, {:.0} training \
             seconds.\n\n",
            r.dataset_kind.label(),
            r.split.name(),
            r.scenes,
            r.frame_stride,
            r.rollout_frames,
            r.rollout_start,
            r.steps,
            r.seconds
        );
    }
    let mut t = TableBuilder::new(&[
        "dataset",
        "budget",
        "model",
        "steps",
        "train s",
        "one-step MSE",
        "constant velocity",
        "one-step ratio",
        "rollout MSE (m^2)",
        "ballistic",
        "rollout ratio",
        "survived",
    ]);
    for r in &records {
        for row in &r.rows {
            let s = row.summary.as_ref();
            t.row(vec![
                r.dataset_kind.label().into(),
                row.budget.name().into(),
                row.model.clone().into(),
                row.step.map(|n| n as usize).into(),
                row.train_seconds.into(),
                s.map(|s| s.one_step.text()).unwrap_or_else(|| "-".into()).into(),
                s.map(|s| s.constant_velocity.text())
                    .unwrap_or_else(|| "-".into())
                    .into(),
                s.map(|s| s.one_step_ratio.text()).unwrap_or_else(|| "-".into()).into(),
                s.map(|s| s.rollout.text()).unwrap_or_else(|| "-".into()).into(),
                s.map(|s| s.ballistic.text()).unwrap_or_else(|| "-".into()).into(),
                s.map(|s| s.rollout_ratio.text()).unwrap_or_else(|| "-".into()).into(),
                s.map(|s| format!("{}/{}", s.survived, s.scenes))
                    .unwrap_or_else(|| "-".into())
                    .into(),
            ]);
        }
    }
    w.table(t, "budgets")?;
    budget_pairs_table(w, &records)
}

/// Each model over each later one at the same budget, paired by scene: the paper's claim that
/// HGN errs less than GNS is this table's HGN / GNS rows.
fn budget_pairs_table(w: &mut Writer, records: &[BudgetsRecord]) -> Result<()> {
    let pairs: Vec<(DatasetKind, crate::budgets::ModelPair)> = records
        .iter()
        .flat_map(|r| crate::budgets::model_pairs(r).into_iter().map(|p| (r.dataset_kind, p)))
        .collect();
    if pairs.is_empty() {
        return Ok(());
    }
    w.md += "Model against model at the same budget, on the same scenes and frames: the geometric mean of the per-scene \
             ratios of their errors with a paired 95% Student-t interval on its log, and the scenes where the first \
             model was the lower. Below 1 with the interval: the first model errs less at that budget; an interval \
             across 1: no difference shown on these scenes.\n\n";
    let mut t = TableBuilder::new(&[
        "dataset",
        "budget",
        "model",
        "against",
        "one-step ratio",
        "rollout ratio",
    ]);
    for (kind, p) in &pairs {
        t.row(vec![
            kind.label().into(),
            p.budget.name().into(),
            p.model.clone().into(),
            p.against.clone().into(),
            p.one_step.text().into(),
            p.rollout.text().into(),
        ]);
    }
    w.table(t, "budgets-pairs")
}
