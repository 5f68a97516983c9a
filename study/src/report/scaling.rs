//! Inference time and memory against particles, extent and obstacles.

use super::*;

pub(super) fn scaling_section(w: &mut Writer, dir: &Path) -> Result<()> {
    w.md += "## Scaling\n\nSynthetic clouds (cubes of particles at the datasets' spacing) for particle count and domain extent; \
             generated one-scene datasets for obstacle count. Inference, graph building included, median of the timed frames.\n\n";
    let points: Vec<Point> = flatten(stages(dir)?);
    w.table(scaling_table(&points), "scaling")?;
    let mut model_names: Vec<String> = points.iter().map(|p| p.model.clone()).collect();
    model_names.sort();
    model_names.dedup();
    for (axis, x_label, log_x) in [
        (Axis::Particles, "particles", true),
        (Axis::Extent, "domain side (particles fixed)", true),
        (Axis::Obstacles, "obstacles in the scene", false),
    ] {
        scaling_axis(w, &points, &model_names, axis, x_label, log_x)?;
    }
    Ok(())
}

fn scaling_table(points: &[Point]) -> TableBuilder {
    let mut t = TableBuilder::new(&[
        "model",
        "axis",
        "value",
        "particles",
        "graph nodes",
        "graph edges",
        "ms/frame",
        "peak MiB",
        "note",
    ]);
    for p in points {
        t.row(vec![
            p.model.clone().into(),
            p.axis.name().into(),
            p.x.into(),
            p.particles.into(),
            p.nodes.into(),
            p.edges.into(),
            p.ms_per_frame.into(),
            p.peak_mib.into(),
            p.note.clone().unwrap_or_default().into(),
        ]);
    }
    t
}

/// One axis's time and memory figures, each model's time with its fitted log-log slope (none
/// for the obstacle count, whose axis is linear and starts at 0).
fn scaling_axis(
    w: &mut Writer,
    points: &[Point],
    model_names: &[String],
    axis: Axis,
    x_label: &str,
    log_x: bool,
) -> Result<()> {
    let (mut time, mut memory, mut slopes) = (Vec::new(), Vec::new(), Vec::new());
    let axis_name = axis.name();
    for m in model_names {
        let of: Vec<&Point> = points.iter().filter(|p| &p.model == m && p.axis == axis).collect();
        if of.is_empty() {
            continue;
        }
        let tp: Vec<(f64, f64)> = of.iter().filter_map(|p| Some((p.x, p.ms_per_frame?))).collect();
        let mp: Vec<(f64, f64)> = of.iter().filter_map(|p| Some((p.x, p.peak_mib?))).collect();
        let slope = if axis == Axis::Obstacles {
            None
        } else {
            log_log_slope(&tp)
        };
        let label = match slope {
            Some(s) => {
                slopes.push(format!("{m}: time ~ {axis_name}^{s:.2}"));
                format!("{m} (slope {s:.2})")
            }
            None => m.clone(),
        };
        time.push(Series::new(label, tp, Style::LineAndPoints));
        memory.push(Series::new(m.clone(), mp, Style::LineAndPoints));
    }
    if time.is_empty() {
        return Ok(());
    }
    if !slopes.is_empty() {
        let _ = writeln!(
            w.md,
            "Fitted log-log slopes against {axis_name}: {}.\n",
            slopes.join("; ")
        );
    }
    for (series, what, y_label, stem) in [
        (time, "time", "ms per frame", "inference ms per frame"),
        (
            memory,
            "peak memory",
            "peak MiB above baseline",
            "inference peak memory",
        ),
    ] {
        let plot = LinePlot {
            title: format!("inference {what} against {axis_name}"),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_x,
            log_y: true,
            series,
        };
        let file = if what == "time" { "time" } else { "memory" };
        w.figure(
            &plot,
            &format!("scaling-{axis_name}-{file}"),
            &format!("{stem} against {axis_name}"),
        )?;
    }
    Ok(())
}
