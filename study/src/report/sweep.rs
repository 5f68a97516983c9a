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
    w.md += "## The speed/accuracy trade\n\nEvery point rolled out (or simulated) on the same validation scenes (development \
             data) and scored on the same frames (`scored`): each is given the truth to the frame before them, a model at k \
             frames a step on every k-th frame, and scored on every k-th (beside the ballistic baseline at its stride); error: \
             position MSE against the reference MPM; time: wall ms per simulated frame in this run (learned: on the study's \
             threads, a step's time over k; MPM: re-simulated on one thread, every frame after the first). The Pareto front \
             is the points no other beats on both, among those whose every rollout survived (a diverged rollout is scored on \
             its missing frames at the larger of its last error and the stay baseline's).\n\n";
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
        "frames/step",
        "scored",
        "ms/frame",
        "rollout MSE",
        "ballistic MSE",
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
            p.frames_per_step.into(),
            p.scored_frames
                .map_or("-".to_string(), |(a, b)| format!("{a}-{b}"))
                .into(),
            p.ms_per_frame.into(),
            p.rollout_mse.into(),
            p.ballistic_mse.into(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strided_point_shows_its_stride_window_and_baseline_and_an_older_record_reads_back() {
        let strided = SweepPoint {
            name: "hgn-stride4".into(),
            family: Family::Learned,
            settings: "at 4 frames a step".into(),
            ms_per_frame: Some(25.0),
            rollout_mse: Some(0.07),
            one_step_mse: None,
            diverged: 0,
            note: None,
            frames_per_step: Some(4),
            ballistic_mse: Some(0.06),
            scored_frames: Some((21, 96)),
        };
        // A point stored before strides: no stride, window or baseline.
        let old: SweepPoint = serde_json::from_str(
            r#"{"name":"mpm-cfl-1.0","family":"mpm","settings":"cfl 1","ms_per_frame":40.0,
                "rollout_mse":0.008,"one_step_mse":null,"note":null}"#,
        )
        .unwrap();
        assert_eq!(
            (old.frames_per_step, old.scored_frames, old.ballistic_mse),
            (None, None, None)
        );
        let points = [strided, old];
        let (_, front) = pareto_front(&points);
        let md = sweep_table(&points, &front).markdown();
        let row = md.lines().find(|l| l.contains("hgn-stride4")).unwrap();
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(&cells[4..8], ["4", "21-96", "25", "0.07"], "{row}");
        assert_eq!(cells[8], "0.06", "{row}");
        let old_row = md.lines().find(|l| l.contains("mpm-cfl-1.0")).unwrap();
        assert!(old_row.contains("| - |"), "{old_row}");
    }
}
