//! The accuracy section: every model beside its baselines, by split, scene and material.

use super::*;

/// What the accuracy tables hold and how each measure is defined.
const ACCURACY_INTRO: &str = "## Accuracy\n\nEvery model beside the baselines it must beat (`models::baselines`). One step: constant velocity \
             (zero acceleration; the training set's mean acceleration is ~0, since scenes start and end at rest) and \
             gravity (g, or the ballistic step's stop at the floor, walls and obstacles: what knowing g is worth); rollouts: every particle \
             staying where the last given frame left it, and every particle falling ballistically and stopping at the floor, \
             walls and obstacles (where a step would enter an obstacle's inside, at its last point outside). `ratio` is the model's error over the better baseline's (the one with the \
             lower mean over the split, named under `against`), taken per scene: the geometric mean of the per-scene ratios \
             with a paired 95% Student-t interval on their log and the scenes where the model was the lower (below 1 with \
             the interval: it learned something; an interval across 1: no difference shown). `walls`: what the rollouts did \
             with a particle predicted outside the box: `project` moves it back onto the face, so no rollout can escape \
             and `survived` means only that positions stayed finite; `none` is the paper's rollout. `valid` scenes are \
             development scenes (the training log's validation scenes, which choose `best/`, are the first of them); \
             `test` scenes are held out when the dataset draws them from a seed of their own (`test_seed`). Means over \
             scenes with 95% percentile-bootstrap intervals over scenes in brackets (marginal, and too narrow at 5 scenes: \
             compare with the paired ratios); the one-step error's \
             per-frame median, 90th percentile and max over all frames show its heavy tail (impacts). One-step MSE: the \
             paper's, the squared acceleration error summed over x, y, z and averaged over particles, normalised by the \
             training set's statistics and in (m/s^2)^2. One frame rule: the rollout MSE and MSE@h score every \
             predicted frame, a rollout that blew up on the frames it never reached at the larger of its last error and \
             the stay baseline's, and `survived` stands beside it; the measures over the frames a rollout reached \
             (Sinkhorn, KE error, by material, entered obstacles) are averaged over the surviving rollouts only, and a \
             diverged scene shows `diverged at N` in their per-scene cells. MSE@h (LB): \
             LagrangeBench's, averaged over dimensions too (a third of the paper's measure), over the first h predicted \
             frames where more than h were predicted; Sinkhorn (eps fixed): the debiased divergence averaged over every \
             10th frame as LagrangeBench does, with eps = (dx/2)^2 rather than ott's default; KE error (LB): LagrangeBench's \
             kinetic-energy error. `free fall (g)`: the predicted acceleration along gravity over g on the particles the \
             MPM has in free fall (1 falls at g; both one-step baselines ~0; not a published measure), the one law of \
             these scenes known exactly, whose bias a rollout pays for every frame while the one-step MSE barely sees \
             it. `entered obstacles (ballistic; truth)`: the share of particles inside an obstacle (the cells its \
             surface closes off) at some predicted frame, the ballistic baseline's and the truth's on the same frames in \
             brackets (ours; the MPM stops its particles at the surface, so any entry is the model's). `steps`, `train s` and `averaged from` describe the weights evaluated \
             (`best/`, else `last/`; with weight averaging the mean of the weights after each step from `averaged from` \
             on; `-` in records made before they were kept): rows are comparable only at equal budgets.\n\n";

pub(super) fn accuracy_section(w: &mut Writer, dir: &Path, runs: &[TrainedRun]) -> Result<()> {
    w.md += ACCURACY_INTRO;
    let records: Vec<AccuracyRecord> = stages(dir)?;
    let (mut one_step, mut roll, mut per_scene) = (one_step_table(), rollout_table(), per_scene_table());
    let (mut materials, mut any_material) = (material_table(), false);
    for r in &records {
        let sum = r.accuracy.summary();
        one_step.row(one_step_row(r, &sum));
        roll.row(rollout_row(r, &sum));
        for s in &r.accuracy.scenes {
            per_scene.row(scene_row(r, s));
        }
        for m in r.accuracy.by_material() {
            materials.row(material_row(r, &m));
            any_material = true;
        }
    }
    w.md += "One step:\n\n";
    w.table(one_step, "accuracy")?;
    w.md += "Rollouts:\n\n";
    w.table(roll, "accuracy-rollouts")?;
    seed_spread(w, &records, runs)?;
    if any_material {
        w.md += "Rollouts by material: the rollout position MSE over each material's particles (m^2, over the frames \
                 each rollout reached), the ballistic baseline's on the same particles, and the material's share of its \
                 scenes' rollout error (mean over the scenes that hold it):\n\n";
        w.table(materials, "accuracy-materials")?;
    }
    w.md += "Per scene:\n\n";
    w.table(per_scene, "accuracy-scenes")?;
    curve_figures(w, runs)
}

/// Each model trained with further seeds (`ModelEntry::seeds`): the range of its ratios over
/// its seeds, on each split and walls setting, beside the intervals over scenes above.
fn seed_spread(w: &mut Writer, records: &[AccuracyRecord], runs: &[TrainedRun]) -> Result<()> {
    // A seed run's name -> its entry's first run's name.
    let base_of = |model: &str| -> String {
        runs.iter()
            .find(|r| r.model == model)
            .and_then(|r| r.seed_of.as_ref())
            .and_then(|(config, _)| runs.iter().find(|b| &b.config == config && b.seed_of.is_none()))
            .map_or(model.to_string(), |b| b.model.clone())
    };
    // (dataset, model, split, walls)
    type Group = (&'static str, String, String, &'static str);
    let mut groups: Vec<(Group, Vec<&AccuracyRecord>)> = Vec::new();
    for r in records {
        let key = (
            r.dataset_kind.label(),
            base_of(&r.accuracy.model),
            r.accuracy.split_label(),
            r.accuracy.walls.map_or("-", |w| w.name()),
        );
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, g)) => g.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    groups.retain(|(_, g)| g.len() > 1);
    if groups.is_empty() {
        return Ok(());
    }
    w.md += "Seed spread: each model trained again with other seeds (the same budget, data and evaluation), the lowest \
             and highest of its seeds' paired ratios to the better baseline; a difference between models or recipes \
             smaller than this spread is not one a single seed can show.\n\n";
    let mut t = TableBuilder::new(&[
        "dataset",
        "model",
        "split",
        "walls",
        "seeds",
        "one-step ratio",
        "rollout ratio",
    ]);
    for ((dataset, model, split, walls), g) in &groups {
        let range = |f: fn(&eval::accuracy::Summary) -> f64| -> String {
            let v: Vec<f64> = g.iter().map(|r| f(&r.accuracy.summary())).collect();
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
            format!("{lo:.2}x - {hi:.2}x")
        };
        let mut names: Vec<&str> = g.iter().map(|r| r.accuracy.model.as_str()).collect();
        names.sort();
        t.row(vec![
            (*dataset).into(),
            model.clone().into(),
            split.clone().into(),
            (*walls).into(),
            names.join(", ").into(),
            range(|s| s.one_step_ratio.ratio).into(),
            range(|s| s.rollout_ratio.ratio).into(),
        ]);
    }
    w.table(t, "accuracy-seeds")
}

fn one_step_table() -> TableBuilder {
    TableBuilder::new(&[
        "dataset",
        "model",
        "split",
        "walls",
        "steps",
        "train s",
        "averaged from",
        "scenes",
        "one-step MSE",
        "constant velocity",
        "gravity",
        "ratio (paired 95%)",
        "against",
        "frame median",
        "frame p90",
        "frame max",
        "one-step MSE (m/s^2)^2",
        "free fall (g)",
    ])
}

fn rollout_table() -> TableBuilder {
    let mut cols: Vec<String> = [
        "dataset",
        "model",
        "split",
        "walls",
        "scenes",
        "frames",
        "survived",
        "rollout MSE (m^2)",
        "stay",
        "ballistic",
        "ratio (paired 95%)",
        "against",
    ]
    .map(String::from)
    .into();
    cols.extend(HORIZONS.iter().map(|h| format!("MSE@{h} (LB)")));
    cols.extend(
        [
            "Sinkhorn (eps fixed)",
            "KE error (LB)",
            "entered obstacles (ballistic; truth)",
            "ms/frame",
        ]
        .map(String::from),
    );
    TableBuilder::new(&cols.iter().map(String::as_str).collect::<Vec<_>>())
}

fn per_scene_table() -> TableBuilder {
    TableBuilder::new(&[
        "dataset",
        "model",
        "split",
        "walls",
        "scene",
        "particles",
        "one-step MSE",
        "constant velocity",
        "rollout MSE (m^2)",
        "stay",
        "ballistic",
        "frames reached",
        "frames",
        "blow-up",
    ])
}

fn material_table() -> TableBuilder {
    TableBuilder::new(&[
        "dataset",
        "model",
        "split",
        "walls",
        "material",
        "scenes",
        "rollout MSE (m^2)",
        "ballistic",
        "ratio",
        "share",
    ])
}

fn material_row(r: &AccuracyRecord, m: &eval::accuracy::MaterialSummary) -> Vec<Cell> {
    let mut row = accuracy_head(r);
    row.extend([
        m.material.name().into(),
        m.scenes.into(),
        m.mse.text().into(),
        m.ballistic.text().into(),
        m.ratio.into(),
        m.share.into(),
    ]);
    row
}

/// The dataset, model and split every accuracy row starts with.
fn accuracy_head(r: &AccuracyRecord) -> Vec<Cell> {
    vec![
        r.dataset_kind.label().into(),
        r.accuracy.model.clone().into(),
        r.accuracy.split_label().into(),
        r.accuracy.walls.map_or("-", |w| w.name()).into(),
    ]
}

fn one_step_row(r: &AccuracyRecord, sum: &Summary) -> Vec<Cell> {
    let mut row = accuracy_head(r);
    let w = r.weights.as_ref();
    row.extend([
        w.map(|w| w.step as usize).into(),
        w.map(|w| w.train_seconds).into(),
        w.and_then(|w| w.averaged_from).map(|f| f as usize).into(),
        sum.scenes.into(),
        sum.one_step.text().into(),
        sum.constant_velocity.text().into(),
        sum.gravity.map_or_else(|| "-".into(), |g| g.text()).into(),
        sum.one_step_ratio.text().into(),
        sum.one_step_baseline.clone().into(),
        sum.frame_median.into(),
        sum.frame_p90.into(),
        sum.frame_max.into(),
        sum.one_step_physical.text().into(),
        sum.free_fall.map_or_else(|| "-".into(), |f| f.text()).into(),
    ]);
    row
}

fn rollout_row(r: &AccuracyRecord, sum: &Summary) -> Vec<Cell> {
    let a = &r.accuracy;
    // Over the scenes that have the measure (MSE@h only where more than h frames were predicted).
    let avg = |f: &dyn Fn(&eval::accuracy::SceneAccuracy) -> Option<f64>| -> Option<f64> {
        let v: Vec<f64> = a.scenes.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mut row = accuracy_head(r);
    row.extend([
        sum.scenes.into(),
        a.scenes.first().map(|s| s.frames).into(),
        format!("{}/{}", sum.survived, sum.scenes).into(),
        sum.rollout.text().into(),
        sum.stay.text().into(),
        sum.ballistic.text().into(),
        sum.rollout_ratio.text().into(),
        sum.rollout_baseline.clone().into(),
    ]);
    for k in 0..HORIZONS.len() {
        row.push(avg(&|s| s.horizon_mse.get(k).and_then(|h| h.1)).into());
    }
    row.extend([
        // Over the frames reached: the surviving rollouts only (`Accuracy::survivors`).
        avg(&|s| s.blow_up.is_none().then_some(s.sinkhorn)).into(),
        avg(&|s| s.blow_up.is_none().then_some(s.kinetic_energy_error)).into(),
        // "model (ballistic; truth)"; "-" for records made before the measure.
        sum.obstacle_entries
            .map_or_else(
                || "-".into(),
                |e| format!("{:.3} ({:.3}; {:.3})", e.model.mean, e.ballistic.mean, e.truth.mean),
            )
            .into(),
        avg(&|s| Some(s.ms_per_frame)).into(),
    ]);
    row
}

fn scene_row(r: &AccuracyRecord, s: &eval::accuracy::SceneAccuracy) -> Vec<Cell> {
    let mut row = accuracy_head(r);
    row.extend([
        s.scene.clone().into(),
        s.particles.into(),
        s.one_step_mse.into(),
        models::metrics::mean_normalised(&s.constant_velocity).into(),
        s.rollout_mse.into(),
        models::metrics::mean(&s.stay_errors).into(),
        models::metrics::mean(&s.ballistic_errors).into(),
        s.frames_reached.into(),
        s.frames.into(),
        s.blow_up.clone().unwrap_or_default().into(),
    ]);
    row
}
