//! `harness bench physics`: every scene of `physics` over a longer simulated time, one row a
//! law (its criterion, the measured value, whether it holds), as a table and markdown.

use dataset::{Material, ObstacleKind};

use crate::error::SolverError;
use crate::granular;
use crate::physics::*;
use commands::PhysicsCheck;

/// The physics checks over `seconds` of simulated time (the tests use 1 s; the dam break runs at
/// least 2 s); `log` gets each row as it is measured.
pub fn checks(seconds: f32, mut log: impl FnMut(&PhysicsCheck)) -> Result<Vec<PhysicsCheck>, SolverError> {
    let mut rows = Rows {
        out: Vec::new(),
        log: &mut log,
    };
    sand_rows(&mut rows, seconds)?;
    granular_rows(&mut rows, seconds)?;
    drop_and_incline_rows(&mut rows, seconds)?;
    obstacle_rows(&mut rows, seconds)?;
    water_rows(&mut rows, seconds)?;
    snow_rows(&mut rows, seconds)?;
    Ok(rows.out)
}

/// The checks measured so far, each also given to the log as it comes.
struct Rows<'a> {
    out: Vec<PhysicsCheck>,
    log: &'a mut dyn FnMut(&PhysicsCheck),
}

impl Rows<'_> {
    fn add(&mut self, scene: &str, criterion: &str, measured: String, holds: Option<bool>) {
        let c = PhysicsCheck {
            scene: scene.into(),
            criterion: criterion.into(),
            measured,
            holds,
        };
        (self.log)(&c);
        self.out.push(c);
    }
}

/// Heaps: the flank at three friction angles, and a tall column's heap.
fn sand_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let angles: Vec<f32> = [20.0, 30.0, 40.0]
        .into_iter()
        .map(|phi| sand_collapse(phi, 0.24, 0.144, seconds).map(|h| h.map_or(f32::NAN, |h| h.angle_deg)))
        .collect::<Result<_, _>>()?;
    let grows = angles[0] < angles[1] && angles[1] < angles[2];
    rows.add(
        "sand column h/w 0.6 on the floor",
        "flank in [20, 34] deg at friction angle 30",
        format!("{:.1} deg", angles[1]),
        Some((20.0..=34.0).contains(&angles[1])),
    );
    rows.add(
        "same, friction angle 20 / 30 / 40",
        "flank grows with the angle",
        format!("{:.1} / {:.1} / {:.1} deg", angles[0], angles[1], angles[2]),
        Some(grows),
    );
    let tall = sand_collapse(30.0, 0.16, 0.24, seconds)?;
    let (angle, top) = tall.map_or((f32::NAN, 0.0), |h| (h.angle_deg, h.top));
    rows.add(
        "sand column h/w 1.5",
        "a heap: top > 0.25 width, flank > 10 deg",
        format!("top {top:.3} m, flank {angle:.1} deg"),
        Some(top > 0.04 && angle > 10.0),
    );
    Ok(())
}

/// Spreading on the floor by material, and sliding off a 15-degree incline.
/// The axisymmetric sand collapses (`granular`): the deposit at three aspect ratios at the dataset's resolution and, in runs
/// of 3 s or more, a = 1 on a grid twice as fine (216k particles).
fn granular_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let mut cases: Vec<(f32, u32)> = [0.5, 1.0, 2.0].into_iter().map(|a| (a, 64)).collect();
    if seconds >= 3.0 {
        cases.push((1.0, 128));
    }
    for (a, resolution) in cases {
        let d = granular::collapse(a, granular::radius_for(a, 0.16, 0.05), resolution, 1.0)?;
        let (lo, hi) = granular::envelope(&granular::published_runout(d.aspect_ratio));
        let slack = 2.0 / resolution as f32 / d.r0;
        let scene = format!(
            "sand column, axisymmetric, a = {:.2}, r0 {:.1} cells",
            d.aspect_ratio,
            d.r0 * resolution as f32
        );
        rows.add(
            &scene,
            &format!("run-out in the laboratories' fits [{lo:.2}, {hi:.2}] +- 2 dx (Lube 2004 and others)"),
            format!(
                "{:.3} ({:.0}% of Lube's)",
                d.runout,
                100.0 * d.runout / granular::published_runout(d.aspect_ratio)[0].low
            ),
            Some(d.runout >= lo - slack && d.runout <= hi + slack),
        );
        if let Some(fits) = granular::published_height(d.aspect_ratio) {
            let (hlo, hhi) = granular::envelope(&fits);
            let slack = 1.0 / resolution as f32 / d.r0;
            rows.add(
                &scene,
                &format!("summit h / r0 in the fits [{hlo:.2}, {hhi:.2}] +- 1 dx"),
                format!("{:.3}", d.height),
                Some(d.height >= hlo - slack && d.height <= hhi + slack),
            );
        }
    }
    Ok(())
}

fn drop_and_incline_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let (sand, water) = (
        drop_on_floor(Material::Sand, seconds)?,
        drop_on_floor(Material::Water, seconds)?,
    );
    rows.add(
        "0.1 m cube dropped 0.3 m",
        "sand spreads < 0.7 x water",
        format!("{:.3} against {:.3} m", sand.spread, water.spread),
        Some(sand.spread < 0.7 * water.spread),
    );
    resting_rows(rows, seconds)?;
    let (w, s) = (
        left_on_incline(Material::Water, seconds)?,
        left_on_incline(Material::Sand, seconds)?,
    );
    rows.add(
        "15-degree incline",
        "water left <= 50%, sand left >= 90%",
        format!("water {:.1}%, sand {:.1}%", 100.0 * w, 100.0 * s),
        Some(w <= 0.5 && s >= 0.9),
    );
    Ok(())
}

/// Each material's resting height on the domain's floor against an obstacle's, aligned with the
/// node lattice and 0.6 cell off it.
fn resting_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let mut worst = 0.0f32;
    let mut measured = Vec::new();
    for material in Material::ALL {
        let domain = resting_offset(material, Floor::Domain, seconds)?;
        let on = |top| resting_offset(material, Floor::Obstacle { top }, seconds);
        let (aligned, off) = (on(OBSTACLE_FLOOR_TOPS[0])?, on(OBSTACLE_FLOOR_TOPS[1])?);
        worst = worst.max((domain - aligned).abs()).max((domain - off).abs());
        measured.push(format!("{material:?} {domain:.2} / {aligned:.2} / {off:.2}"));
    }
    rows.add(
        "0.1 m cube dropped 5 cm onto the domain floor / an obstacle's (aligned / 0.6 dx off)",
        "lowest layer rests within 0.5 dx of the same height (dx above half a spacing)",
        measured.join(", "),
        Some(worst <= 0.5),
    );
    Ok(())
}

/// Penetration into each obstacle shape at several alignments with the grid.
fn obstacle_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let mut deepest = 0.0f32;
    for kind in ObstacleKind::ALL {
        for shift in [0.0, 0.25, 0.5] {
            deepest = deepest.max(deepest_inside(kind, shift, seconds)?);
        }
    }
    rows.add(
        "5 shapes x 3 grid alignments",
        "no particle deeper than 0.25 dx",
        format!("{deepest:.2e} dx"),
        Some(deepest <= 0.25),
    );
    Ok(())
}

/// Water at rest (level, volume) and after a dam break (no tensile clumps).
fn water_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let rest = water_at_rest(seconds)?;
    let change = rest.depth_end / rest.depth_start - 1.0;
    rows.add(
        "water layer at rest in a tank",
        "surface sd < 0.5 dx",
        format!("{:.2} dx", rest.surface_sd_cells),
        Some(rest.surface_sd_cells < 0.5),
    );
    rows.add(
        "same",
        "volume (initial volumes x J) within 0.3% of hydrostatic rest's",
        format!("{:+.3}%", 100.0 * rest.volume_change),
        Some(rest.volume_change.abs() < 0.003),
    );
    rows.add(
        "same",
        "depth of the particles' surface (no criterion: particles rearrange within cells)",
        format!("{:+.2}%", 100.0 * change),
        None,
    );
    // Hydrostatics: at rest the pressure grows with depth at rho g (exact; the water's weak
    // compressibility changes its density by 0.6% over the depth). A criterion the positions'
    // projection cannot meet for the solver: it reads the tracked volume ratio J.
    let ratio = rest.pressure_gradient / rest.hydrostatic_gradient;
    rows.add(
        "same",
        "pressure K (1 - J) grows with depth at rho g (hydrostatics), within 10%",
        format!(
            "{:.0} Pa/m against {:.0}",
            rest.pressure_gradient, rest.hydrostatic_gradient
        ),
        Some((ratio - 1.0).abs() < 0.1),
    );
    dam_break_rows(rows, seconds)?;
    let clumps = dam_break_clumps(seconds.max(2.0))?;
    rows.add(
        "dam break in the tank (at least 2 s)",
        "< 1% of particles within spacing / 4 of another",
        format!("{:.1}%", 100.0 * clumps),
        Some(clumps < 0.01),
    );
    Ok(())
}

/// The surge front of a collapsing column against Martin & Moyce 1952 (`dam_break`), at the
/// dataset's resolution and, in runs of 3 s or more, one finer (35k particles: 162 s here
/// against 5 s, docs/solver-references.md).
fn dam_break_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let spread = crate::dam_break::experiments_spread();
    let resolutions: &[u32] = if seconds >= 3.0 { &[64, 128] } else { &[64] };
    for &res in resolutions {
        let front = crate::dam_break::surge_front(0.1, res, 5.5)?;
        let d: Vec<_> = crate::dam_break::EXPERIMENTS.iter().map(|e| front.against(e)).collect();
        rows.add(
            &format!("dam break n^2 = 2, a = 0.1 m, {res} cells"),
            &format!(
                "front on average within the experiments' scatter ({:.1}%) of the nearest of Martin & Moyce 1952 (two columns) and Koshizuka & Oka 1996",
                100.0 * spread
            ),
            d.iter()
                .map(|d| format!("{:+.1}% (max {:.1}%)", 100.0 * d.mean, 100.0 * d.max_abs))
                .collect::<Vec<_>>()
                .join(" / "),
            Some(crate::dam_break::nearest(&d) <= spread),
        );
    }
    Ok(())
}

/// Snow: angular momentum in free flight (APIC) and a plastic landing.
fn snow_rows(rows: &mut Rows, seconds: f32) -> Result<(), SolverError> {
    let spin = spin_change(seconds)?;
    rows.add(
        "spinning snow block, no gravity",
        "angular momentum within 1%",
        format!("{:.1e}", spin),
        Some(spin < 0.01),
    );
    let b = snow_bounce(seconds)?;
    rows.add(
        "snow cube dropped 0.4 m",
        "rebound < 0.2 x impact, spread < 0.12 m",
        format!("{:.2} of {:.2} m/s, {:.3} m", b.rebound, b.impact, b.spread),
        Some(b.rebound < 0.2 * b.impact && b.spread < 0.12),
    );
    Ok(())
}

/// The checks as a markdown table.
pub fn markdown(checks: &[PhysicsCheck], seconds: f32) -> String {
    let t = PhysicsCheck::table(checks);
    let mut s = format!("Physics checks over {seconds} s of simulated time (`harness bench physics`).\n\n");
    s += &t.markdown();
    s
}
