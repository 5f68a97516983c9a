//! Renders of particle clouds side by side (ground truth beside HGN and GNS at a few frames, as
//! the paper's figures 1 and 8): a side view (x across, y up), coloured by material, with the
//! obstacles' surface samples in grey behind.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{FONT, Figure};

#[derive(Debug, Clone)]
pub struct Panel {
    pub label: String,
    pub points: Vec<[f32; 3]>,
    /// Material code per point (dataset::Material::code).
    pub materials: Vec<u8>,
}

#[derive(Debug, Clone)]
pub struct Render {
    pub title: String,
    pub domain_min: [f32; 3],
    pub domain_max: [f32; 3],
    pub obstacles: Vec<[f32; 3]>,
    /// Row-major, `columns` a row.
    pub panels: Vec<Panel>,
    pub columns: usize,
}

fn material_colour(code: u8) -> RGBColor {
    match code {
        0 => RGBColor(30, 110, 220),  // water
        1 => RGBColor(214, 160, 60),  // sand
        2 => RGBColor(120, 200, 215), // snow
        _ => RGBColor(0, 0, 0),
    }
}

const PANEL: u32 = 300;

impl Figure for Render {
    fn size(&self) -> (u32, u32) {
        let rows = self.panels.len().div_ceil(self.columns.max(1)) as u32;
        (PANEL * self.columns.max(1) as u32, PANEL * rows.max(1) + 40)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let root = root.titled(&self.title, (FONT, 22)).map_err(e)?;
        let columns = self.columns.max(1);
        let rows = self.panels.len().div_ceil(columns).max(1);
        let areas = root.split_evenly((rows, columns));
        let grey = RGBColor(185, 185, 185);
        for (panel, area) in self.panels.iter().zip(areas) {
            let mut chart = ChartBuilder::on(&area)
                .caption(&panel.label, (FONT, 15))
                .margin(6)
                .build_cartesian_2d(
                    self.domain_min[0] as f64..self.domain_max[0] as f64,
                    self.domain_min[1] as f64..self.domain_max[1] as f64,
                )
                .map_err(e)?;
            chart.configure_mesh().disable_mesh().disable_axes().draw().map_err(e)?;
            let frame = [
                (self.domain_min[0] as f64, self.domain_min[1] as f64),
                (self.domain_max[0] as f64, self.domain_min[1] as f64),
                (self.domain_max[0] as f64, self.domain_max[1] as f64),
                (self.domain_min[0] as f64, self.domain_max[1] as f64),
                (self.domain_min[0] as f64, self.domain_min[1] as f64),
            ];
            chart
                .draw_series(std::iter::once(PathElement::new(frame.to_vec(), BLACK)))
                .map_err(e)?;
            chart
                .draw_series(
                    self.obstacles
                        .iter()
                        .map(|p| Circle::new((p[0] as f64, p[1] as f64), 1, grey.filled())),
                )
                .map_err(e)?;
            // Back to front along z, so nearer particles cover farther ones.
            let mut order: Vec<usize> = (0..panel.points.len()).collect();
            order.sort_by(|&a, &b| panel.points[b][2].total_cmp(&panel.points[a][2]));
            chart
                .draw_series(order.into_iter().map(|i| {
                    let p = panel.points[i];
                    let c = material_colour(panel.materials.get(i).copied().unwrap_or(255));
                    Circle::new((p[0] as f64, p[1] as f64), 2, c.filled())
                }))
                .map_err(e)?;
        }
        Ok(())
    }
}
