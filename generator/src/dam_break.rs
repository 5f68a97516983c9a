//! The collapse of a water column against experiment (issue 41, item 1): a column `a` wide and
//! `2a` tall (Martin & Moyce's n^2 = 2) released against the back wall of a long, narrow channel,
//! its surge front z against time in the experiments' dimensionless units Z = z / a and
//! T = t sqrt(2 g / a).
//!
//! References (their points, digitised from the papers' figures, as collected in PySPH's
//! `pysph/examples/db_exp_data.py`):
//! - J. C. Martin and W. J. Moyce (1952), "Part IV. An experimental study of the collapse of
//!   liquid columns on a rigid horizontal plane", Phil. Trans. R. Soc. Lond. A 244, 312-324,
//!   doi:10.1098/rsta.1952.0007, Fig. 3, n^2 = 2, columns a = 1.125 in and 2.25 in;
//! - S. Koshizuka and Y. Oka (1996), "Moving-particle semi-implicit method for fragmentation of
//!   incompressible fluid", Nucl. Sci. Eng. 123, 421-434, doi:10.13182/NSE96-A24205, their
//!   experiment (a = 0.146 m, height 2a).

use dataset::Material;
use serde::Serialize;

use crate::error::SolverError;
use crate::geometry::IDENTITY;
use crate::physics::{Part, Run, block_at, config, run, scene, solid};
use crate::sampler::SceneSpec;
use crate::shapes::Solid;
use dataset::ObstacleKind;
use dataset::config::DatasetConfig;

/// One published series of (T, Z) points.
pub struct Experiment {
    pub name: &'static str,
    pub points: &'static [(f32, f32)],
}

pub const EXPERIMENTS: [Experiment; 3] = [
    Experiment {
        name: "Martin & Moyce 1952, a = 2.25 in",
        points: &[
            (0.832, 1.217),
            (1.219, 1.474),
            (1.997, 2.292),
            (2.547, 2.995),
            (3.345, 4.134),
            (4.034, 4.944),
            (4.418, 5.881),
            (5.091, 6.980),
            (5.685, 7.945),
            (6.306, 8.966),
        ],
    },
    Experiment {
        name: "Martin & Moyce 1952, a = 1.125 in",
        points: &[
            (0.849, 1.245),
            (1.212, 1.443),
            (1.602, 1.884),
            (2.283, 2.689),
            (2.950, 3.728),
            (3.598, 4.528),
            (3.905, 4.999),
            (4.592, 5.841),
            (4.961, 6.271),
            (5.316, 6.717),
        ],
    },
    Experiment {
        name: "Koshizuka & Oka 1996",
        points: &[
            (0.381, 1.111),
            (0.769, 1.252),
            (1.153, 1.505),
            (1.537, 1.892),
            (1.935, 2.241),
            (2.323, 2.615),
            (2.719, 3.003),
            (3.096, 3.624),
        ],
    },
];

/// Channel length in column widths: the front is compared until it is one width short of the
/// far wall (the experiments' fronts ran freely).
const CHANNEL_WIDTHS: f32 = 8.0;

/// The simulated front.
#[derive(Debug, Clone, Serialize)]
pub struct Front {
    pub column_width: f32,
    pub grid_resolution: u32,
    /// (T, Z) each stored frame.
    pub points: Vec<(f32, f32)>,
}

/// How far the simulated front runs ahead of one experiment, over that experiment's points
/// with Z below `CHANNEL_WIDTHS - 1`.
#[derive(Debug, Clone, Serialize)]
pub struct Deviation {
    pub experiment: &'static str,
    /// Mean and largest (Z_ours - Z_exp) / Z_exp, signed (ahead > 0).
    pub mean: f32,
    pub max_abs: f32,
    pub points: usize,
}

/// The smallest mean deviation, in size, of a front from any of the experiments: within
/// `experiments_spread` of the nearest, it agrees as well as they agree with one another.
pub fn nearest(deviations: &[Deviation]) -> f32 {
    deviations.iter().map(|d| d.mean.abs()).fold(f32::MAX, f32::min)
}

/// Walls of a channel along x: a back wall at `x0`, a far wall at `x1`, sides at `z0`, `z1`;
/// thin boxes that overlap at the corners and reach below the floor (as `physics::tank`).
fn channel(x0: f32, x1: f32, z0: f32, z1: f32) -> Vec<Solid> {
    let (t, bottom, top) = (0.04, -0.1, 0.5);
    let (y, h) = ((bottom + top) / 2.0, top - bottom);
    let (xc, zc, lx, lz) = ((x0 + x1) / 2.0, (z0 + z1) / 2.0, x1 - x0 + 2.0 * t, z1 - z0 + 2.0 * t);
    [
        ([x0 - t / 2.0, zc], [t, lz]),
        ([x1 + t / 2.0, zc], [t, lz]),
        ([xc, z0 - t / 2.0], [lx, t]),
        ([xc, z1 + t / 2.0], [lx, t]),
    ]
    .into_iter()
    .map(|(c, s)| solid(ObstacleKind::Box, [c[0], y, c[1]], [s[0], h, s[1]], IDENTITY))
    .collect()
}

/// The dam break as set up for a solver: the config, the scene, and where its channel lies.
pub struct DamBreak {
    pub config: DatasetConfig,
    pub spec: SceneSpec,
    pub column_width: f32,
    pub grid_resolution: u32,
    /// The channel's back and far walls along x, its sides along z.
    pub channel_x: [f32; 2],
    pub channel_z: [f32; 2],
    /// Seconds per unit of T: sqrt(a / 2g).
    pub time_unit: f32,
}

/// The column `a` wide (and as deep across the channel), `2a` tall, at `resolution` cells a
/// metre, to be simulated until T = `t_max`, 240 frames a second.
pub fn dam_break(a: f32, resolution: u32, t_max: f32) -> DamBreak {
    let g = 9.81f32;
    let time_unit = (a / (2.0 * g)).sqrt();
    let seconds = t_max * time_unit;
    let frame_dt = 1.0 / 240.0;
    let frames = (seconds / frame_dt).ceil() as usize + 1;
    let mut c = config(
        1.0,
        &format!("[solver]\ngrid_resolution = {resolution}\nframe_dt = {frame_dt}\n"),
    );
    c.frames = frames;
    let spacing = 0.5 / resolution as f32;
    let length = CHANNEL_WIDTHS * a;
    let (x0, z0) = (0.5 - length / 2.0, 0.5 - a / 2.0);
    // The channel and its walls inside the unit domain, clear of its boundary band.
    assert!(
        x0 - 0.04 > 0.05,
        "a column {a} m wide needs a channel longer than the domain"
    );
    let column = block_at([x0, 0.0, z0], [a, 2.0 * a, a], spacing);
    let spec = scene(
        vec![Part::at_rest(column, Material::Water)],
        channel(x0, x0 + length, z0, z0 + a),
    );
    DamBreak {
        config: c,
        spec,
        column_width: a,
        grid_resolution: resolution,
        channel_x: [x0, x0 + length],
        channel_z: [z0, z0 + a],
        time_unit,
    }
}

impl DamBreak {
    /// The front (the largest x of any particle, from the back wall) of a run of this scene.
    pub fn front(&self, r: &Run) -> Front {
        let points = r
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let front = f.iter().map(|p| p[0]).fold(f32::MIN, f32::max) - self.channel_x[0];
                (i as f32 * r.frame_dt / self.time_unit, front / self.column_width)
            })
            .collect();
        Front {
            column_width: self.column_width,
            grid_resolution: self.grid_resolution,
            points,
        }
    }
}

/// The surge front of `dam_break(a, resolution, t_max)` in this project's solver.
pub fn surge_front(a: f32, resolution: u32, t_max: f32) -> Result<Front, SolverError> {
    let d = dam_break(a, resolution, t_max);
    Ok(d.front(&run(&d.config, &d.spec)?))
}

/// Z at T along (T, Z) points, linear between them; the first Z before them, `None` past them.
fn interpolate(points: &[(f32, f32)], t: f32) -> Option<f32> {
    let i = points.iter().position(|&(ti, _)| ti >= t)?;
    if i == 0 {
        return Some(points[0].1);
    }
    let ((t0, z0), (t1, z1)) = (points[i - 1], points[i]);
    Some(z0 + (z1 - z0) * (t - t0) / (t1 - t0))
}

impl Front {
    pub fn against(&self, e: &Experiment) -> Deviation {
        // Ours at the experiment's times, relative to the experiment: (ours - z) / z.
        let d: Vec<f32> = e
            .points
            .iter()
            .filter(|&&(_, z)| z < CHANNEL_WIDTHS - 1.0)
            .filter_map(|&(t, z)| interpolate(&self.points, t).map(|ours| (ours - z) / z))
            .collect();
        Deviation {
            experiment: e.name,
            mean: d.iter().sum::<f32>() / d.len().max(1) as f32,
            max_abs: d.iter().map(|v| v.abs()).fold(0.0, f32::max),
            points: d.len(),
        }
    }
}

/// How far the experiments lie from one another: the largest relative difference of a point of
/// the others from the first (Martin & Moyce's larger column), within the first's range.
pub fn experiments_spread() -> f32 {
    let reference = EXPERIMENTS[0].points;
    EXPERIMENTS[1..]
        .iter()
        .flat_map(|e| e.points.iter().filter(|&&(t, _)| t >= reference[0].0))
        .filter_map(|&(t, z)| interpolate(reference, t).map(|r| ((z - r) / r).abs()))
        .fold(0.0, f32::max)
}
