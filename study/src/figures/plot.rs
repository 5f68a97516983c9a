//! Line and scatter plots on linear or log axes: training curves, scaling, the Pareto front.

use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{FONT, Figure, colour};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    Line,
    Points,
    LineAndPoints,
    /// A dashed line, for a second quantity of the same series (training beside validation).
    Dashed,
}

#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
    /// Text beside each point (empty: none).
    pub names: Vec<String>,
    /// Palette index: series that share one differ by their style (a model's validation line
    /// and its dashed training line). None: the series' own position.
    pub colour: Option<usize>,
}

impl Series {
    /// A series in its own colour with no point labels.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, style: Style) -> Series {
        Series {
            label: label.into(),
            points,
            style,
            names: vec![],
            colour: None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
}

/// The first downward offset, in steps of `h`, at which a `w` x `h` box at `at` overlaps no
/// placed box (at most 8 steps); the box is added to `placed`.
fn free_offset(placed: &mut Vec<[i32; 4]>, at: (i32, i32), w: i32, h: i32) -> i32 {
    let overlaps = |dy: i32| {
        placed
            .iter()
            .any(|b| at.0 < b[2] && at.0 + w > b[0] && at.1 + dy < b[3] && at.1 + dy + h > b[1])
    };
    let dy = (0..=8).map(|k| k * h).find(|&dy| !overlaps(dy)).unwrap_or(8 * h);
    placed.push([at.0, at.1 + dy, at.0 + w, at.1 + dy + h]);
    dy
}

/// The upper bound that leaves the top `fraction` of the axis free of data (on a log axis in
/// log space), so the legend drawn there covers nothing.
fn headroom(lo: f64, hi: f64, log: bool, fraction: f64) -> f64 {
    let stretch = 1.0 / (1.0 - fraction.clamp(0.0, 0.8));
    if log {
        lo * (hi / lo).powf(stretch)
    } else {
        lo + (hi - lo) * stretch
    }
}

/// The legend's height in pixels as plotters lays it out at 14 px: a row per labelled series.
fn legend_height(series: &[Series]) -> f64 {
    let rows = series.iter().filter(|s| !s.label.is_empty()).count();
    if rows == 0 { 0.0 } else { 16.0 + 19.0 * rows as f64 }
}

fn bounds(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        (lo / 1.5, hi * 1.5)
    } else {
        let pad = ((hi - lo) * 0.08).max(1e-12 + hi.abs() * 0.05);
        (lo - pad, hi + pad)
    }
}

/// Ticks for a log axis over [lo, hi]: the sparsest of 1, 1-3, 1-2-5 and 1-9 per decade that
/// gives at least four in range (the densest otherwise); over many decades, every k-th power
/// of ten so that at most ten remain.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return vec![];
    }
    let (first, last) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    let within = |mantissas: &[f64]| -> Vec<f64> {
        (first..=last)
            .flat_map(|e| mantissas.iter().map(move |m| m * 10f64.powi(e)))
            .filter(|v| *v >= lo && *v <= hi)
            .collect()
    };
    let sets: [&[f64]; 4] = [
        &[1.0],
        &[1.0, 3.0],
        &[1.0, 2.0, 5.0],
        &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
    ];
    let mut ticks = sets
        .iter()
        .map(|m| within(m))
        .find(|t| t.len() >= 4)
        .unwrap_or_else(|| within(sets[3]));
    if ticks.len() > 10 {
        let every = ticks.len().div_ceil(10);
        ticks = ticks
            .into_iter()
            .enumerate()
            .filter(|(i, _)| i % every == 0)
            .map(|(_, v)| v)
            .collect();
    }
    ticks
}

/// Short tick labels: 0.05, 120, 1e-5 (never 9.999999e-6).
fn tick(v: &f64) -> String {
    let a = v.abs();
    if *v == 0.0 {
        "0".into()
    } else if (0.01..1e4).contains(&a) {
        let s = format!("{v:.2}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

impl Figure for LinePlot {
    fn size(&self) -> (u32, u32) {
        (900, 600)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let points = || self.series.iter().flat_map(|s| s.points.iter().copied());
        let (x0, x1) = bounds(points().map(|p| p.0), self.log_x);
        let (y0, y1) = bounds(points().map(|p| p.1), self.log_y);
        // The plotting area is the figure less the caption, margins and x labels (~115 px).
        let y1 = headroom(
            y0,
            y1,
            self.log_y,
            legend_height(&self.series) / (self.size().1 as f64 - 115.0),
        );
        // Log axes get their own ticks: plotters' own label only powers of ten, and a range
        // within a decade (one-step errors of 3-8) would show none or one.
        let log = |a: f64, b: f64| (a..b).log_scale().with_key_points(log_ticks(a, b));
        match (self.log_x, self.log_y) {
            (false, false) => self.chart(root, RangedCoordf64::from(x0..x1), RangedCoordf64::from(y0..y1)),
            (true, false) => self.chart(root, log(x0, x1), RangedCoordf64::from(y0..y1)),
            (false, true) => self.chart(root, RangedCoordf64::from(x0..x1), log(y0, y1)),
            (true, true) => self.chart(root, log(x0, x1), log(y0, y1)),
        }
    }
}

impl LinePlot {
    fn chart<DB, X, Y>(&self, root: &DrawingArea<DB, Shift>, x: X, y: Y) -> Result<(), String>
    where
        DB: DrawingBackend,
        X: Ranged<ValueType = f64> + ValueFormatter<f64>,
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, 22))
            .margin(14)
            .x_label_area_size(45)
            .y_label_area_size(80)
            .build_cartesian_2d(x, y)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        let mut labelled = false;
        let shown =
            |a: f64, b: f64| a.is_finite() && b.is_finite() && (!self.log_x || a > 0.0) && (!self.log_y || b > 0.0);
        // Pixel boxes of the point markers and of the names drawn so far: a name that would
        // cover one moves down.
        let mut placed: Vec<[i32; 4]> = Vec::new();
        for s in self
            .series
            .iter()
            .filter(|s| matches!(s.style, Style::Points | Style::LineAndPoints))
        {
            for &(a, b) in s.points.iter().filter(|p| shown(p.0, p.1)) {
                let (x, y) = chart.backend_coord(&(a, b));
                placed.push([x - 5, y - 5, x + 6, y + 6]);
            }
        }
        for (k, s) in self.series.iter().enumerate() {
            let c = colour(s.colour.unwrap_or(k));
            let kept: Vec<usize> = (0..s.points.len())
                .filter(|&i| shown(s.points[i].0, s.points[i].1))
                .collect();
            let finite: Vec<(f64, f64)> = kept.iter().map(|&i| s.points[i]).collect();
            let legend =
                |c: RGBColor| move |(x, y): (i32, i32)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2));
            match s.style {
                Style::Line | Style::LineAndPoints => {
                    let anno = chart
                        .draw_series(LineSeries::new(finite.clone(), c.stroke_width(2)))
                        .map_err(e)?;
                    // An unlabelled series (a second baseline, named on the plot) has no entry.
                    if !s.label.is_empty() {
                        anno.label(&s.label).legend(legend(c));
                    }
                    if s.style == Style::LineAndPoints {
                        chart
                            .draw_series(finite.iter().map(|&p| Circle::new(p, 4, c.filled())))
                            .map_err(e)?;
                    }
                }
                Style::Dashed => {
                    let anno = chart
                        .draw_series(DashedLineSeries::new(finite.clone(), 6, 4, c.stroke_width(2)))
                        .map_err(e)?;
                    if !s.label.is_empty() {
                        // Dashed in the legend too, or it reads as the solid line of its colour.
                        anno.label(&s.label).legend(move |(x, y)| {
                            EmptyElement::at((x, y))
                                + PathElement::new(vec![(0, 0), (6, 0)], c.stroke_width(2))
                                + PathElement::new(vec![(10, 0), (16, 0)], c.stroke_width(2))
                        });
                    }
                }
                Style::Points => {
                    chart
                        .draw_series(finite.iter().map(|&p| Circle::new(p, 5, c.filled())))
                        .map_err(e)?
                        .label(&s.label)
                        .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
                }
            }
            labelled |= !s.label.is_empty();
            for &i in &kept {
                if let Some(name) = s.names.get(i).filter(|n| !n.is_empty()) {
                    // Right of the marker, centred on it.
                    let (x, y) = chart.backend_coord(&s.points[i]);
                    let (dx, dy0) = (7, -7);
                    let dy = dy0 + free_offset(&mut placed, (x + dx, y + dy0), 7 * name.chars().count() as i32, 15);
                    let text = Text::new(name.clone(), (dx, dy), (FONT, 13).into_font().color(&BLACK));
                    chart
                        .draw_series(std::iter::once(EmptyElement::at(s.points[i]) + text))
                        .map_err(e)?;
                }
            }
        }
        if labelled {
            // In the band `headroom` kept free above the data.
            chart
                .configure_series_labels()
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(e)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{free_offset, headroom, log_ticks};

    #[test]
    fn the_legend_band_at_the_top_holds_no_data() {
        // The highest point must sit below the top 30% of the axis, on linear and log axes.
        let hi = headroom(0.0, 10.0, false, 0.3);
        assert!((10.0 / hi - 0.7).abs() < 1e-9, "{hi}");
        let hi = headroom(2.0, 20.0, true, 0.3);
        let at = (20f64 / 2.0).log10() / (hi / 2.0).log10();
        assert!((at - 0.7).abs() < 1e-9, "{at}");
        assert_eq!(headroom(1.0, 5.0, false, 0.0), 5.0, "no legend, no headroom");
    }

    #[test]
    fn a_log_axis_within_one_decade_still_gets_labelled_ticks() {
        // One-step errors of 3-8: powers of ten alone would give no label at all.
        let t = log_ticks(3.0, 8.0);
        assert!(t.len() >= 4 && t.iter().all(|v| (3.0..=8.0).contains(v)), "{t:?}");
        // Over three decades, 1-3 or 1-2-5 per decade; over twenty, at most ten.
        let t = log_ticks(0.02, 40.0);
        assert!(
            t.contains(&0.1) && t.contains(&1.0) && t.contains(&10.0) && t.len() <= 10,
            "{t:?}"
        );
        assert!(log_ticks(1e-12, 1e9).len() <= 10);
        assert!(log_ticks(-1.0, 5.0).is_empty(), "no log axis over non-positive values");
    }

    #[test]
    fn a_point_name_that_would_cover_another_moves_below_it_and_a_clear_one_stays() {
        let mut placed = Vec::new();
        assert_eq!(free_offset(&mut placed, (100, 50), 42, 15), 0);
        // Three pixels to the right of the first: it would overlap, so it goes one line down.
        assert_eq!(free_offset(&mut placed, (103, 50), 42, 15), 15);
        // A third in the same place clears both.
        assert_eq!(free_offset(&mut placed, (100, 50), 42, 15), 30);
        // Far away: no offset.
        assert_eq!(free_offset(&mut placed, (400, 300), 42, 15), 0);
    }
}
