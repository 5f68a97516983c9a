//! The axisymmetric collapse of a sand column against the published laboratory scaling (issue
//! 41, item 2): a cylinder of radius r0 and height h0 = a r0 released at rest on the domain floor
//! spreads to a deposit of radius r and summit height h; the experiments find the run-out
//! (r - r0) / r0 and h / r0 functions of the aspect ratio a alone.
//!
//! Published fits (cohesionless grains, axisymmetric). The primary papers are closed access;
//! where a value is taken from a later paper's restatement, that paper is named.
//! - G. Lube, H. E. Huppert, R. S. J. Sparks and M. A. Hallworth (2004), "Axisymmetric collapses
//!   of granular columns", J. Fluid Mech. 508, 175-199, doi:10.1017/S0022112004009036, abstract:
//!   run-out 1.24 a for a < 1.7 and 1.6 a^(1/2) above; summit height 0.88 a^(1/6) above the
//!   critical ratio (as restated by Warnett et al. 2014, section 3.3).
//! - E. Lajeunesse, A. Mangeney-Castelnau and J. P. Vilotte (2004), "Spreading of a granular
//!   mass on a horizontal plane", Phys. Fluids 16, 2371-2381, doi:10.1063/1.1736611: summit
//!   untouched (h = h0) below a = 0.74, a plateau h / r0 = 0.74 above (as restated by Warnett et
//!   al. 2014, section 3.1, and Sharma et al. 2024, section IV.2).
//! - J. M. Warnett, P. Denissenko, P. J. Thomas, E. Kiraci and M. A. Williams (2014), "Scalings
//!   of axisymmetric granular column collapse", Granular Matter 16, 115-124,
//!   doi:10.1007/s10035-013-0469-x, Table 2 and Eq. 10: run-out 1.33-1.34 a^0.66 for a > 1.7
//!   (columns over 50 grains wide), h / r0 = 0.90 a^0.09, summit untouched below a = 0.90.
//! - R. Sharma et al. (2024), "The effects of interparticle cohesion on the collapse of granular
//!   columns", arXiv:2402.07285, Table II, no cohesion: run-out (1.34 +- 0.08) a for a < 3 and
//!   (2.05 +- 0.18) a^(1/2) above, h / r0 = 0.66 +- 0.03 above a = 0.71.
//!
//! The laboratories disagree with each other by more than their measurement errors (Warnett et
//! al. ascribe it to the grains and to r0 over the grain size), so the published scatter at an
//! aspect ratio is the envelope of every fit valid there, each at +- 1 sigma where one is given.

use dataset::Material;
use dataset::config::DatasetConfig;
use serde::Serialize;

use crate::error::SolverError;
use crate::geometry::Vec3;
use crate::physics::{Part, Run, config, run, scene};
use crate::sampler::SceneSpec;

/// One published fit's range at an aspect ratio.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Fit {
    pub source: &'static str,
    pub low: f32,
    pub high: f32,
}

impl Fit {
    fn exact(source: &'static str, value: f32) -> Fit {
        Fit {
            source,
            low: value,
            high: value,
        }
    }
}

/// The run-out fits (r - r0) / r0 valid at `a`.
pub fn published_runout(a: f32) -> Vec<Fit> {
    let mut fits = vec![Fit::exact(
        "Lube et al. 2004",
        if a < 1.7 { 1.24 * a } else { 1.6 * a.sqrt() },
    )];
    if a > 1.7 {
        fits.push(Fit {
            source: "Warnett et al. 2014",
            low: 1.33 * a.powf(0.66),
            high: 1.34 * a.powf(0.66),
        });
    }
    fits.push(if a < 3.0 {
        Fit {
            source: "Sharma et al. 2024",
            low: (1.34 - 0.08) * a,
            high: (1.34 + 0.08) * a,
        }
    } else {
        Fit {
            source: "Sharma et al. 2024",
            low: (2.05 - 0.18) * a.sqrt(),
            high: (2.05 + 0.18) * a.sqrt(),
        }
    });
    fits
}

/// The summit-height fits h / r0 valid at `a`; `None` between the authors' critical ratios
/// (0.71 to 0.90), where they disagree on whether the summit survives.
pub fn published_height(a: f32) -> Option<Vec<Fit>> {
    if a < 0.71 {
        return Some(vec![Fit::exact("every source: summit untouched", a)]);
    }
    if a <= 0.90 {
        return None;
    }
    Some(vec![
        Fit::exact("Lube et al. 2004", 0.88 * a.powf(1.0 / 6.0)),
        Fit::exact("Lajeunesse et al. 2004", 0.74),
        Fit::exact("Warnett et al. 2014", 0.90 * a.powf(0.09)),
        Fit {
            source: "Sharma et al. 2024",
            low: 0.63,
            high: 0.69,
        },
    ])
}

/// The lowest and highest value of any of `fits`.
pub fn envelope(fits: &[Fit]) -> (f32, f32) {
    fits.iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), f| (lo.min(f.low), hi.max(f.high)))
}

/// A simulated deposit, in units of the column's radius as discretised.
#[derive(Debug, Clone, Serialize)]
pub struct Deposit {
    pub aspect_ratio: f32,
    pub grid_resolution: u32,
    /// The column's radius (from its footprint's area) and height (its layers), m.
    pub r0: f32,
    pub h0: f32,
    /// (r - r0) / r0 and h / r0.
    pub runout: f32,
    pub height: f32,
    /// The largest displacement over the last 0.1 s, in cells: the deposit has stopped.
    pub last_motion_cells: f32,
    pub particles: usize,
}

/// Centre of the column on the floor.
const AXIS: [f32; 2] = [0.5, 0.5];

/// A cylinder of lattice sites at `spacing` whose columns lie within `r0` of the axis, `layers`
/// high; returns the points and the footprint's site count.
fn cylinder(r0: f32, layers: usize, spacing: f32) -> (Vec<Vec3>, usize) {
    let n = (r0 / spacing).ceil() as i32;
    let (mut points, mut footprint) = (Vec::new(), 0);
    for i in -n..n {
        for k in -n..n {
            let (x, z) = ((i as f32 + 0.5) * spacing, (k as f32 + 0.5) * spacing);
            if x.hypot(z) > r0 {
                continue;
            }
            footprint += 1;
            points.extend((0..layers).map(|j| [AXIS[0] + x, (j as f32 + 0.5) * spacing, AXIS[1] + z]));
        }
    }
    (points, footprint)
}

/// The deposit's edge and summit. The edge: the outer radius of the last ring (one cell wide,
/// contiguous from the axis) whose mean thickness, each particle standing for its initial
/// `spacing`^3, is at least a quarter of a particle layer (the experiments' edge of the
/// continuous deposit, measured to a few grains). The summit: the highest particle within one
/// cell of the axis, plus half a spacing, above the floor at y = 0.
fn edge_and_summit(points: &[Vec3], dx: f32, spacing: f32) -> (f32, f32) {
    let rings = (0.5 / dx).ceil() as usize + 1;
    let mut count = vec![0usize; rings];
    let mut summit = 0.0f32;
    for p in points {
        let r = (p[0] - AXIS[0]).hypot(p[2] - AXIS[1]);
        count[((r / dx) as usize).min(rings - 1)] += 1;
        if r < dx {
            summit = summit.max(p[1] + spacing / 2.0);
        }
    }
    let thick = |k: usize| {
        let area = std::f32::consts::PI * dx * dx * (2 * k + 1) as f32;
        count[k] as f32 * spacing.powi(3) / area >= spacing / 4.0
    };
    let edge = (0..rings).take_while(|&k| thick(k)).count();
    (edge as f32 * dx, summit)
}

/// The collapse as set up for a solver: the config, the scene, and the column as discretised.
pub struct Collapse {
    pub config: DatasetConfig,
    pub spec: SceneSpec,
    pub grid_resolution: u32,
    /// The column's radius (from its footprint's area) and height (its layers), m.
    pub r0: f32,
    pub h0: f32,
}

/// A column of aspect ratio `a` and radius `r0` (m) at `resolution` cells a metre (8 particles a
/// cell, the dataset's sand) on the domain floor, to be simulated for `seconds`.
pub fn collapse_scene(a: f32, r0: f32, resolution: u32, seconds: f32) -> Collapse {
    let spacing = 0.5 / resolution as f32;
    let layers = (a * r0 / spacing).round() as usize;
    let (column, footprint) = cylinder(r0, layers, spacing);
    Collapse {
        config: config(seconds, &format!("[solver]\ngrid_resolution = {resolution}\n")),
        spec: scene(vec![Part::at_rest(column, Material::Sand)], vec![]),
        grid_resolution: resolution,
        r0: (footprint as f32 * spacing * spacing / std::f32::consts::PI).sqrt(),
        h0: layers as f32 * spacing,
    }
}

impl Collapse {
    /// The deposit at the end of a run of this scene.
    pub fn deposit(&self, r: &Run) -> Deposit {
        let dx = 1.0 / self.grid_resolution as f32;
        let last = r.last();
        let (edge, summit) = edge_and_summit(last, dx, dx / 2.0);
        Deposit {
            aspect_ratio: self.h0 / self.r0,
            grid_resolution: self.grid_resolution,
            r0: self.r0,
            h0: self.h0,
            runout: (edge - self.r0) / self.r0,
            height: summit / self.r0,
            last_motion_cells: r.largest_motion(0.1) / dx,
            particles: last.len(),
        }
    }
}

/// Collapses a column of aspect ratio `a` and radius `r0` in this project's solver
/// (`collapse_scene`) and measures the deposit after `seconds`.
pub fn collapse(a: f32, r0: f32, resolution: u32, seconds: f32) -> Result<Deposit, SolverError> {
    let c = collapse_scene(a, r0, resolution, seconds);
    Ok(c.deposit(&run(&c.config, &c.spec)?))
}

/// The largest column radius whose deposit at aspect ratio `a` stays `margin` m inside the unit
/// domain's walls even at the highest published run-out, capped at `cap`.
pub fn radius_for(a: f32, cap: f32, margin: f32) -> f32 {
    let (_, high) = envelope(&published_runout(a));
    ((0.5 - margin) / (1.0 + high)).min(cap)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fits_meet_lube_at_his_regime_boundary_and_bracket_one_another() {
        // Lube's two branches are continuous to 1% at a = 1.7 (1.24 * 1.7 = 2.108, 1.6 *
        // sqrt(1.7) = 2.086): a typo in either prefactor would break it.
        let (lin, sqrt) = (1.24 * 1.7f32, 1.6 * 1.7f32.sqrt());
        assert!((lin - sqrt).abs() / lin < 0.015, "{lin} against {sqrt}");
        for a in [0.5f32, 1.0, 2.0, 3.0] {
            let (lo, hi) = envelope(&published_runout(a));
            assert!(lo > 0.0 && lo < hi, "a = {a}: [{lo}, {hi}]");
        }
        assert!(published_height(0.8).is_none(), "between the critical ratios");
        assert_eq!(envelope(&published_height(0.5).unwrap()), (0.5, 0.5));
    }

    #[test]
    fn a_cylinder_at_rest_measures_its_own_radius_and_height() {
        // The edge and summit of an undisturbed column: r0 within one ring, h0 exactly.
        let (dx, spacing) = (1.0 / 64.0, 1.0 / 128.0);
        let (points, footprint) = cylinder(0.1, 12, spacing);
        let r0 = (footprint as f32 * spacing * spacing / std::f32::consts::PI).sqrt();
        let (edge, summit) = edge_and_summit(&points, dx, spacing);
        assert!((edge - r0).abs() <= dx, "edge {edge} against r0 {r0}");
        assert!((summit - 12.0 * spacing).abs() < 1e-6, "summit {summit}");
    }
}
