//! The speed/accuracy sweep and its Pareto front.

use super::*;

/// Points not beaten on both time and error by another.
pub fn pareto(points: &[(f64, f64)]) -> Vec<bool> {
    points
        .iter()
        .map(|&(t, e)| !points.iter().any(|&(t2, e2)| t2 <= t && e2 <= e && (t2 < t || e2 < e)))
        .collect()
}

pub(super) fn sweep_section(w: &mut Writer, dir: &Path) -> Result<()> {
    w.md += "## The speed/accuracy trade\n\nEvery point rolled out (or simulated) on the same validation scenes and frames; error: \
             position MSE against the reference MPM; time: wall ms per frame in this run (learned: on the study's threads; MPM: \
             re-simulated on one thread, every frame after the first). The Pareto front is the points no other beats on both, among those whose every rollout survived (a \
             diverged rollout is scored on its missing frames at the larger of its last error and the stay baseline's).\n\n";
    let points: Vec<SweepPoint> = stages(dir)?;
    let (xy, front) = pareto_front(&points);
    w.table(sweep_table(&points, &front), "sweep")?;
    w.figure(
        &pareto_plot(&points, &xy, &front),
        "pareto",
        "error against ms per frame; the reference MPM (zero error) is off the log axis",
    )
}

/// Each point's (ms a frame, rollout MSE), NaN where unmeasured, and whether it is on the
/// Pareto front. Only points whose every rollout survived compete for the front: a model that
/// diverged cannot beat a stable one by having fewer frames.
fn pareto_front(points: &[SweepPoint]) -> (Vec<(f64, f64)>, Vec<bool>) {
    let xy: Vec<(f64, f64)> = points
        .iter()
        .map(|p| (p.ms_per_frame.unwrap_or(f64::NAN), p.rollout_mse.unwrap_or(f64::NAN)))
        .collect();
    let eligible = |k: usize| xy[k].0.is_finite() && xy[k].1.is_finite() && points[k].diverged == 0;
    let valid: Vec<(f64, f64)> = (0..xy.len()).filter(|&k| eligible(k)).map(|k| xy[k]).collect();
    let on_front = pareto(&valid);
    let front: Vec<bool> = (0..xy.len())
        .map(|k| eligible(k) && on_front[valid.iter().position(|&q| q == xy[k]).expect("kept")])
        .collect();
    (xy, front)
}

fn sweep_table(points: &[SweepPoint], front: &[bool]) -> TableBuilder {
    let mut t = TableBuilder::new(&[
        "point",
        "family",
        "settings",
        "ms/frame",
        "rollout MSE",
        "one-step MSE",
        "diverged",
        "Pareto front",
        "note",
    ]);
    for (p, &f) in points.iter().zip(front) {
        t.row(vec![
            p.name.clone().into(),
            p.family.name().into(),
            p.settings.clone().into(),
            p.ms_per_frame.into(),
            p.rollout_mse.into(),
            p.one_step_mse.into(),
            p.diverged.into(),
            (if f { "yes" } else { "" }).into(),
            p.note.clone().unwrap_or_default().into(),
        ]);
    }
    t
}

/// Error against time, learned and MPM points on and off the front, the front as a line.
fn pareto_plot(points: &[SweepPoint], xy: &[(f64, f64)], front: &[bool]) -> LinePlot {
    let series_of = |family: Family, on_front: bool| -> Series {
        let chosen: Vec<(&SweepPoint, (f64, f64))> = points
            .iter()
            .zip(xy)
            .zip(front)
            .filter(|((p, _), f)| p.family == family && **f == on_front)
            .map(|((p, &q), _)| (p, q))
            .collect();
        Series {
            label: format!("{}{}", family.name(), if on_front { ", on the front" } else { "" }),
            points: chosen.iter().map(|c| c.1).collect(),
            style: Style::Points,
            names: chosen.iter().map(|c| format!("  {}", c.0.name)).collect(),
            colour: None,
        }
    };
    let mut front_line: Vec<(f64, f64)> = xy
        .iter()
        .zip(front)
        .filter(|(q, f)| **f && q.1 > 0.0)
        .map(|(q, _)| *q)
        .collect();
    front_line.sort_by(|a, b| a.0.total_cmp(&b.0));
    LinePlot {
        title: "error against time per frame".into(),
        x_label: "ms per frame".into(),
        y_label: "rollout position MSE".into(),
        log_x: true,
        log_y: true,
        series: vec![
            series_of(Family::Learned, true),
            series_of(Family::Learned, false),
            series_of(Family::Mpm, true),
            series_of(Family::Mpm, false),
            Series::new("Pareto front", front_line, Style::Dashed),
        ],
    }
}
