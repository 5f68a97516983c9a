//! The training curves (the paper's figures 6, 7, 9, 10), with the baselines drawn or named.

use super::*;

/// Each dataset's one-step and rollout curves, against steps and against training seconds.
pub(super) fn curve_figures(w: &mut Writer, runs: &[TrainedRun]) -> Result<()> {
    w.md += "### Training curves (paper figures 6, 7, 9, 10)\n\nSolid: the fixed validation scenes; dashed: the fixed training scenes (the budget's `eval_scenes` of each); one colour per model. Against training steps, then against training seconds on this machine (a GNS step costs many of HGN's). The training options' own curves (sampling, schedules, noise, loss, pushforward, frames an update, each against the quick budget) are in the repository's `docs/results/options/`; `harness bench curves` draws any runs side by side.\n\n";
    let mut kinds: Vec<_> = runs.iter().map(|r| r.dataset_kind).collect();
    kinds.dedup();
    for kind in kinds {
        for metric in Metric::ALL {
            // Against steps (the paper's axis) and against training seconds (what a budget buys).
            for (x, suffix) in [(XAxis::Step, ""), (XAxis::Seconds, "-time")] {
                let plot = curve_plot(runs, kind, metric, x);
                w.figure(
                    &plot,
                    &format!("curves-{}-{}{suffix}", kind.label(), metric.name()),
                    &format!("{} MSE against {}, {}", metric.name(), x.label(), kind.label()),
                )?;
            }
        }
    }
    Ok(())
}

/// A metric's value in a log row, of the validation or the training scenes.
type RowValue = fn(Metric, &LogRow) -> f64;

/// One training-curve figure: each run's validation (solid) and training (dashed) error in one
/// colour per model, against `x` (step or training seconds), with the first run's better
/// baseline.
pub(super) fn curve_plot(runs: &[TrainedRun], kind: DatasetKind, metric: Metric, x: XAxis) -> LinePlot {
    let mut series = Vec::new();
    let mut span = (f64::INFINITY, f64::NEG_INFINITY);
    let mut baselines: Baselines = Vec::new();
    for (model, run) in runs.iter().filter(|r| r.dataset_kind == kind).enumerate() {
        let rows = train::RunDir::read_log(&run.run_dir).unwrap_or_default();
        for r in &rows {
            span = (span.0.min(x.value(r)), span.1.max(x.value(r)));
        }
        let splits: [(&str, RowValue, Style); 2] = [
            ("valid", Metric::of, Style::LineAndPoints),
            ("train", Metric::train_of, Style::Dashed),
        ];
        for (split, value, style) in splits {
            series.push(Series {
                label: format!("{} {split}", run.model),
                points: rows.iter().map(|r| (x.value(r), value(metric, r))).collect(),
                style,
                names: vec![],
                colour: Some(model),
            });
        }
        // Budgets that evaluate on other scenes or frames (GNS's fewer) have other baselines:
        // each is drawn, named by the models it belongs to.
        if let Some(b) = train::RunDir::read_baselines(&run.run_dir) {
            let value = metric.baseline(&b);
            match baselines
                .iter_mut()
                .find(|(v, _)| (v - value).abs() <= 1e-9 * value.abs())
            {
                Some((_, names)) => names.push(run.model.clone()),
                None => baselines.push((value, vec![run.model.clone()])),
            }
        }
    }
    if span.0 <= span.1 {
        let (drawn, off_axis) = split_off_axis(baselines, lowest_positive(&series));
        let mut label = format!(
            "better baseline (valid, on each model's frames): {}",
            metric.baselines()
        );
        for (value, names) in &off_axis {
            let _ = write!(label, "; on {}'s frames {value:.1e}, off the axis", names.join(", "));
        }
        for (k, (value, names)) in drawn.into_iter().enumerate() {
            series.push(Series {
                label: if k == 0 {
                    std::mem::take(&mut label)
                } else {
                    String::new()
                },
                points: vec![(span.0, value), (span.1, value)],
                style: Style::Line,
                names: vec![format!("baseline on {}'s frames", names.join(", ")), String::new()],
                colour: Some(BASELINE_COLOUR),
            });
        }
    }
    LinePlot {
        title: format!("{} MSE during training, {} dataset", metric.name(), kind.label()),
        x_label: x.label().into(),
        y_label: metric.curve_label().into(),
        log_x: false,
        log_y: true,
        series,
    }
}

/// Decades below a curve's lowest point past which a baseline is named in the legend instead
/// of drawn: GNS's log rolls out from frame 0, where the ballistic baseline is exact (~1e-11
/// m^2), and a log axis stretched down to it left every model's curve in a few pixels.
const BASELINE_DECADES: f64 = 4.0;

/// The lowest positive finite value of any series (infinite if none).
fn lowest_positive(series: &[Series]) -> f64 {
    series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|y| *y > 0.0 && y.is_finite())
        .fold(f64::INFINITY, f64::min)
}

/// (value, models evaluated on frames with that baseline), one per distinct baseline.
type Baselines = Vec<(f64, Vec<String>)>;

/// (drawn, named only): baselines within `BASELINE_DECADES` of `lowest` and those below it.
fn split_off_axis(baselines: Baselines, lowest: f64) -> (Baselines, Baselines) {
    let floor = lowest * 10f64.powf(-BASELINE_DECADES);
    baselines
        .into_iter()
        .partition(|(v, _)| !lowest.is_finite() || *v >= floor)
}
