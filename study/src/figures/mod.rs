//! The report's figures, drawn with plotters as PNG and SVG from saved results only (so
//! `make figures` redraws them without recomputing). Text uses the committed DejaVu Sans
//! (`study/assets/`, with its licence): no system font is looked up.

mod plot;
mod render;

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

pub use plot::{LinePlot, Series, Style};
pub use render::{Panel, Render};

pub(crate) const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES)
            .unwrap_or_else(|_| panic!("the committed DejaVu Sans is a valid font"));
    });
}

/// A figure that can draw itself on any plotters backend.
pub trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Draws `figure` to `<dir>/<stem>.png` and `<dir>/<stem>.svg`; returns the PNG's path.
pub fn save(figure: &impl Figure, dir: &Path, stem: &str) -> Result<PathBuf, String> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, figure.size()).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        figure.draw(&root)?;
        root.present().map_err(|e| format!("{}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, figure.size()).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        figure.draw(&root)?;
        root.present().map_err(|e| format!("{}: {e}", svg.display()))?;
    }
    Ok(png)
}

/// The palette index of a baseline's line: grey (tab10's 8th), never a series' own colour
/// (the training curves, `compare`).
pub(crate) const BASELINE_COLOUR: usize = 7;

/// Distinct colours (matplotlib's tab10), one per series.
pub(crate) fn colour(k: usize) -> RGBColor {
    const TAB10: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = TAB10[k % TAB10.len()];
    RGBColor(r, g, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_log_plot_and_a_render_are_written_as_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let plot = LinePlot {
            title: "time against particles".into(),
            x_label: "particles".into(),
            y_label: "ms per frame".into(),
            log_x: true,
            log_y: true,
            series: vec![
                Series {
                    label: "hgn".into(),
                    points: vec![(4e3, 100.0), (4e4, 900.0), (4e5, 9500.0)],
                    style: Style::LineAndPoints,
                    names: vec![],
                    colour: None,
                },
                Series {
                    label: "front".into(),
                    points: vec![(4e3, 50.0)],
                    style: Style::Points,
                    names: vec!["a".into()],
                    colour: None,
                },
            ],
        };
        let png = save(&plot, dir.path(), "scaling").unwrap();
        assert!(png.metadata().unwrap().len() > 1000);
        let svg = std::fs::read_to_string(dir.path().join("scaling.svg")).unwrap();
        assert!(svg.contains("particles"), "axis labels are drawn as text");
        let render = Render {
            title: "test/0".into(),
            domain_min: [0.0; 3],
            domain_max: [1.0; 3],
            obstacles: vec![[0.5, 0.1, 0.5]],
            panels: vec![Panel {
                label: "truth, frame 0".into(),
                points: vec![[0.5, 0.5, 0.5]],
                materials: vec![0],
            }],
            columns: 1,
        };
        save(&render, dir.path(), "render").unwrap();
        assert!(dir.path().join("render.svg").exists());
    }
}
