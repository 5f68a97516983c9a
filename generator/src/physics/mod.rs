//! Physics checks of the solver: small scenes built from lattice blocks and obstacles, and the
//! quantities the laws speak of (a heap's flank angle, the share of a block left on an incline,
//! the depth of the deepest particle inside an obstacle, ...). `generator/tests/boundaries.rs`
//! asserts the laws on one simulated second; `harness bench physics` (`physics_checks`) runs
//! longer versions and tabulates them.

use std::collections::HashMap;

use dataset::{Material, ObstacleKind, ObstacleRecord, Split};
use serde::Serialize;

use crate::driver::simulate;
use crate::error::SolverError;
use crate::geometry::{IDENTITY, Mat3, Vec3, cross, mat_vec, norm, sub};
use crate::sampler::{Group, GroupShape, SceneSpec};
use crate::shapes::Solid;
use dataset::config::{DatasetConfig, SceneId};

/// The dataset's cell and particle spacing (64 cells, 8 particles a cell).
pub const DX: f32 = 1.0 / 64.0;
pub const SPACING: f32 = DX / 2.0;
const FPS: f32 = 60.0;

/// The default dataset config with `seconds` of frames and extra TOML (materials, solver).
pub fn config(seconds: f32, extra: &str) -> DatasetConfig {
    let frames = (seconds * FPS).round() as usize + 1;
    DatasetConfig::parse(&format!(
        "name = \"physics\"\nseed = 3\nframes = {frames}\n[splits]\ntrain = 1\nvalid = 0\ntest = 0\n{extra}"
    ))
    .expect("the physics config parses")
}

/// A lattice block of particles at the dataset's spacing, its lowest corner at `lo`.
pub fn block(lo: Vec3, size: Vec3) -> Vec<Vec3> {
    block_at(lo, size, SPACING)
}

/// A lattice block of particles at `spacing`, its lowest corner at `lo`.
pub fn block_at(lo: Vec3, size: Vec3, spacing: f32) -> Vec<Vec3> {
    let n = size.map(|s| (s / spacing).round() as usize);
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                let site = [i, j, k].map(|q| (q as f32 + 0.5) * spacing);
                out.push(std::array::from_fn(|d| lo[d] + site[d]));
            }
        }
    }
    out
}

/// Particles of one material with their initial velocities.
pub struct Part {
    pub points: Vec<Vec3>,
    pub material: Material,
    pub velocities: Vec<Vec3>,
}

impl Part {
    pub fn at_rest(points: Vec<Vec3>, material: Material) -> Part {
        let velocities = vec![[0.0; 3]; points.len()];
        Part {
            points,
            material,
            velocities,
        }
    }
}

pub fn scene(parts: Vec<Part>, obstacles: Vec<Solid>) -> SceneSpec {
    let (mut positions, mut velocities, mut materials, mut groups) = (vec![], vec![], vec![], vec![]);
    for part in parts {
        let start = positions.len();
        materials.extend(std::iter::repeat_n(part.material, part.points.len()));
        velocities.extend(part.velocities);
        positions.extend(part.points);
        let (centre, material) = (positions[start], part.material);
        groups.push(Group {
            shape: GroupShape::Cube,
            material,
            centre,
            velocity: [0.0; 3],
            particles: start..positions.len(),
        });
    }
    SceneSpec {
        id: SceneId {
            split: Split::Train,
            index: 0,
        },
        obstacles,
        groups,
        positions,
        velocities,
        materials,
    }
}

pub fn solid(kind: ObstacleKind, centre: Vec3, size: Vec3, rotation: Mat3) -> Solid {
    Solid::new(ObstacleRecord {
        kind,
        centre,
        size,
        rotation,
    })
}

pub fn rotation_z(degrees: f32) -> Mat3 {
    let (s, c) = degrees.to_radians().sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Four thin boxes around a square `inner` wide, centred at (0.5, 0.5). They overlap at the
/// corners and reach below the floor: touching faces would leave a seam of zero thickness, and a
/// bottom face on the floor would be a wall particles could be pushed out through.
pub fn tank(inner: f32) -> Vec<Solid> {
    let (t, bottom, top) = (0.04, -0.1, 0.3);
    let (off, long, y) = (inner / 2.0 + t / 2.0, inner + 2.0 * t, (bottom + top) / 2.0);
    [
        ([off, 0.0], [t, long]),
        ([-off, 0.0], [t, long]),
        ([0.0, off], [long, t]),
        ([0.0, -off], [long, t]),
    ]
    .into_iter()
    .map(|(d, s)| {
        solid(
            ObstacleKind::Box,
            [0.5 + d[0], y, 0.5 + d[1]],
            [s[0], top - bottom, s[1]],
            IDENTITY,
        )
    })
    .collect()
}

/// A simulated scene's frames as points.
pub struct Run {
    pub frames: Vec<Vec<Vec3>>,
    pub frame_dt: f32,
    /// Each particle's volume ratio after the last frame (`Trajectory::volume_ratios`); empty
    /// from a solver that does not report it.
    pub volume_ratios: Vec<f32>,
}

impl Run {
    pub fn last(&self) -> &[Vec3] {
        self.frames.last().expect("at least one frame")
    }

    /// The particles' largest displacement over the last `seconds` (m): whether they stopped.
    pub fn largest_motion(&self, seconds: f32) -> f32 {
        let back = ((seconds / self.frame_dt).round() as usize).min(self.frames.len() - 1);
        let before = &self.frames[self.frames.len() - 1 - back];
        self.last()
            .iter()
            .zip(before)
            .map(|(p, q)| norm(sub(*p, *q)))
            .fold(0.0, f32::max)
    }
}

pub fn run(config: &DatasetConfig, spec: &SceneSpec) -> Result<Run, SolverError> {
    let traj = simulate(config, spec, |_| {})?;
    let n = spec.positions.len();
    let frames = traj.positions.chunks_exact(n * 3).map(dataset::triples).collect();
    Ok(Run {
        frames,
        frame_dt: config.solver.frame_dt,
        volume_ratios: traj.volume_ratios,
    })
}

pub fn centroid(points: &[Vec3]) -> [f64; 3] {
    let mut c = [0.0f64; 3];
    for p in points {
        for k in 0..3 {
            c[k] += p[k] as f64 / points.len() as f64;
        }
    }
    c
}

fn percentile(values: &mut [f32], q: f32) -> f32 {
    values.sort_by(f32::total_cmp);
    values[((values.len() - 1) as f32 * q).round() as usize]
}

/// Width along x of a set of points.
pub fn spread(points: &[Vec3]) -> f32 {
    let (lo, hi) = points
        .iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), p| (lo.min(p[0]), hi.max(p[0])));
    hi - lo
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Heap {
    pub angle_deg: f32,
    pub top: f32,
}

/// A heap's flank angle and its height: the surface (95th percentile of the height in rings one
/// cell wide around the vertical axis through the centroid), fitted by a line where it lies
/// between 20% and 80% of the top. None when the surface has no flank of three rings.
pub fn heap_shape(points: &[Vec3]) -> Option<Heap> {
    let c = centroid(points);
    let rings = 40;
    let mut by_ring: Vec<Vec<f32>> = vec![vec![]; rings];
    for p in points {
        let r = ((p[0] as f64 - c[0]).hypot(p[2] as f64 - c[2]) / DX as f64) as usize;
        if r < rings {
            by_ring[r].push(p[1]);
        }
    }
    let surface: Vec<(f32, f32)> = by_ring
        .iter_mut()
        .enumerate()
        .filter(|(_, ys)| ys.len() > 5)
        .map(|(r, ys)| ((r as f32 + 0.5) * DX, percentile(ys, 0.95)))
        .collect();
    let top = surface.iter().map(|s| s.1).fold(0.0, f32::max);
    let flank: Vec<&(f32, f32)> = surface.iter().filter(|s| s.1 > 0.2 * top && s.1 < 0.8 * top).collect();
    if flank.len() < 3 {
        return None;
    }
    let m = flank.len() as f32;
    let (mr, mh) = (
        flank.iter().map(|s| s.0).sum::<f32>() / m,
        flank.iter().map(|s| s.1).sum::<f32>() / m,
    );
    let slope = flank.iter().map(|s| (s.0 - mr) * (s.1 - mh)).sum::<f32>()
        / flank.iter().map(|s| (s.0 - mr).powi(2)).sum::<f32>();
    Some(Heap {
        angle_deg: (-slope).atan().to_degrees(),
        top,
    })
}

/// A square column of sand `width` wide and `height` tall released on the floor, at the given
/// friction angle (and so boundary friction tan(angle)); its shape `seconds` later.
pub fn sand_collapse(friction_angle: f64, width: f32, height: f32, seconds: f32) -> Result<Option<Heap>, SolverError> {
    let sand = format!(
        "[materials.sand]\ndensity = 2200.0\nyoungs_modulus = 3.537e5\npoisson_ratio = 0.3\nfriction_angle_deg = {friction_angle}\n"
    );
    let c = config(seconds, &sand);
    let lo = [0.5 - width / 2.0, 0.0, 0.5 - width / 2.0];
    let spec = scene(
        vec![Part::at_rest(block(lo, [width, height, width]), Material::Sand)],
        vec![],
    );
    Ok(heap_shape(run(&c, &spec)?.last()))
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Landing {
    /// Width along x at the end.
    pub spread: f32,
}

/// A 0.1 m cube of `material` dropped from 0.3 m onto the floor.
pub fn drop_on_floor(material: Material, seconds: f32) -> Result<Landing, SolverError> {
    let spec = scene(
        vec![Part::at_rest(block([0.45, 0.3, 0.45], [0.1, 0.1, 0.1]), material)],
        vec![],
    );
    let r = run(&config(seconds, ""), &spec)?;
    Ok(Landing {
        spread: spread(r.last()),
    })
}

/// The obstacle floors `resting_offset` is compared on: a top face on a node layer, and one 0.6
/// cell off it (whose node band reaches up to half a cell past the face).
pub const OBSTACLE_FLOOR_TOPS: [f32; 2] = [12.0 * DX, 12.6 * DX];

/// Where a dropped block comes to rest: on the domain's floor, or on an obstacle's top face at
/// `top` (m) whose box spans the domain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Floor {
    Domain,
    Obstacle { top: f32 },
}

impl Floor {
    fn height(self) -> f32 {
        match self {
            Floor::Domain => 0.0,
            Floor::Obstacle { top } => top,
        }
    }
}

/// A 0.1 m cube of `material` released 5 cm above `floor`: after `seconds`, the mean height
/// above the floor of its lowest layer (as many particles as a layer of the cube holds), less
/// the half spacing at which a lattice's lowest layer starts, in cells. A continuum at rest
/// meets the floor, so the lattice's bottom layer should sit where it started: 0.
pub fn resting_offset(material: Material, floor: Floor, seconds: f32) -> Result<f32, SolverError> {
    let (size, base) = (0.1, floor.height());
    let obstacles = match floor {
        Floor::Domain => vec![],
        Floor::Obstacle { top } => vec![solid(
            ObstacleKind::Box,
            [0.5, top / 2.0 - 0.05, 0.5],
            [1.2, top + 0.1, 1.2],
            IDENTITY,
        )],
    };
    let lo = [0.5 - size / 2.0, base + 0.05, 0.5 - size / 2.0];
    let spec = scene(vec![Part::at_rest(block(lo, [size, size, size]), material)], obstacles);
    let r = run(&config(seconds, ""), &spec)?;
    let per_layer = ((size / SPACING).round() as usize).pow(2);
    let mut heights: Vec<f32> = r.last().iter().map(|p| p[1] - base).collect();
    heights.sort_by(f32::total_cmp);
    let bottom = heights[..per_layer].iter().sum::<f32>() / per_layer as f32;
    Ok((bottom - SPACING / 2.0) / DX)
}

/// Share of an 8 cm cube of `material`, set down on the upper half of a 15-degree incline, still
/// on it (within two cells of its surface) after `seconds`.
pub fn left_on_incline(material: Material, seconds: f32) -> Result<f32, SolverError> {
    let rotation = rotation_z(15.0);
    let incline = solid(ObstacleKind::Box, [0.5, 0.35, 0.5], [0.5, 0.05, 0.3], rotation);
    // Just above the upper half of the top face (+x is uphill).
    let on_top = mat_vec(&rotation, [0.12, 0.025 + 0.045, 0.0]);
    let lo = [0.5 + on_top[0] - 0.04, 0.35 + on_top[1] - 0.04, 0.46];
    let spec = scene(
        vec![Part::at_rest(block(lo, [0.08, 0.08, 0.08]), material)],
        vec![incline.clone()],
    );
    let r = run(&config(seconds, ""), &spec)?;
    let on = r.last().iter().filter(|&&p| incline.distance(p) < 2.0 * DX).count();
    Ok(on as f32 / r.last().len() as f32)
}

/// Three 3 cm layers (water, sand, snow) dropped onto an obstacle of `kind` moved by `shift`
/// cells along each axis off the lattice: the deepest any particle is inside it in any frame
/// after the first, in cells.
pub fn deepest_inside(kind: ObstacleKind, shift: f32, seconds: f32) -> Result<f32, SolverError> {
    let o = shift * DX;
    let obstacle = solid(kind, [0.5 + o, 0.15 + o, 0.5 + o], [0.24, 0.14, 0.24], IDENTITY);
    let lo = [0.46 + o, 0.26 + o, 0.46 + o];
    let layer = |k: f32, material| Part::at_rest(block([lo[0], lo[1] + k * 0.03, lo[2]], [0.08, 0.03, 0.08]), material);
    let parts = vec![
        layer(0.0, Material::Water),
        layer(1.0, Material::Sand),
        layer(2.0, Material::Snow),
    ];
    let r = run(&config(seconds, ""), &scene(parts, vec![obstacle.clone()]))?;
    let deepest = r.frames[1..]
        .iter()
        .flatten()
        .map(|&p| -obstacle.distance(p))
        .fold(f32::MIN, f32::max);
    Ok(deepest / DX)
}

/// The water surface: the highest particle in each column of cells that holds particles.
fn surface_heights(points: &[Vec3]) -> Vec<f32> {
    let mut top = HashMap::new();
    for p in points {
        let h = top.entry(((p[0] / DX) as i32, (p[2] / DX) as i32)).or_insert(0.0f32);
        *h = h.max(p[1]);
    }
    top.into_values().collect()
}

fn mean_std(v: &[f32]) -> (f32, f32) {
    let m = v.iter().sum::<f32>() / v.len() as f32;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f32>() / v.len() as f32).sqrt(),
    )
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Rest {
    /// Standard deviation of the surface at the end, in cells.
    pub surface_sd_cells: f32,
    /// Depth at the start and the end: the surface's mean plus half a spacing. Not a volume:
    /// particles rearranging within cells move it while the grid's density stays.
    pub depth_start: f32,
    pub depth_end: f32,
    /// The water's volume at the end against hydrostatic rest's: the mean volume ratio J the
    /// solver tracks (a particle's volume is its initial one times J) over 1 - rho g h / (2 K),
    /// less 1.
    pub volume_change: f64,
    /// The pressure's gradient with depth, K (1 - J) fitted linearly against the depth below
    /// the mean surface over every particle at the end (Pa/m), and hydrostatics' rho g.
    pub pressure_gradient: f64,
    pub hydrostatic_gradient: f64,
}

/// A 6 cm water layer at rest in a 20 cm square tank, `seconds` later.
pub fn water_at_rest(seconds: f32) -> Result<Rest, SolverError> {
    // The tank's inside is the block's own width (26 spacings, 0.203 m), so the outermost
    // particles sit half a spacing off its walls as the lowest sit off the floor. A wider tank
    // lets the layer spread and lose depth that is no loss of volume (with 0.204 m: -2.36% at
    // 3 s, against -1.66% fitted).
    let inner = (0.2 / SPACING).round() * SPACING;
    let lo = [0.5 - inner / 2.0, 0.0, 0.5 - inner / 2.0];
    let spec = scene(
        vec![Part::at_rest(block(lo, [inner, 0.06, inner]), Material::Water)],
        tank(inner),
    );
    let c = config(seconds, "");
    let r = run(&c, &spec)?;
    let (h0, _) = mean_std(&surface_heights(&r.frames[0]));
    let depth_start = h0 + SPACING / 2.0;
    let (h1, sd) = mean_std(&surface_heights(r.last()));
    let water = &c.materials.water;
    // The solver's water: no shear, bulk modulus K = E / (3 (1 - 2 nu)), pressure K (1 - J).
    let bulk = water.youngs_modulus / (3.0 * (1.0 - 2.0 * water.poisson_ratio));
    let surface = f64::from(h1 + SPACING / 2.0);
    let mean_j = r.volume_ratios.iter().map(|&j| f64::from(j)).sum::<f64>() / r.volume_ratios.len() as f64;
    let hydrostatic_j = 1.0 - water.density * f64::from(c.solver.gravity) * f64::from(depth_start) / (2.0 * bulk);
    let points: Vec<(f64, f64)> = r
        .last()
        .iter()
        .zip(&r.volume_ratios)
        .map(|(p, &j)| (surface - f64::from(p[1]), bulk * (1.0 - f64::from(j))))
        .collect();
    Ok(Rest {
        surface_sd_cells: sd / DX,
        depth_start,
        depth_end: h1 + SPACING / 2.0,
        volume_change: mean_j / hydrostatic_j - 1.0,
        pressure_gradient: dataset::stats::slope(&points).unwrap_or(f64::NAN),
        hydrostatic_gradient: water.density * f64::from(c.solver.gravity),
    })
}

/// Fraction of particles with a neighbour closer than `radius` (a cell-hash search).
pub fn clumped(points: &[Vec3], radius: f32) -> f32 {
    let key = |p: &Vec3| p.map(|v| (v / radius).floor() as i32);
    let mut cells: HashMap<[i32; 3], Vec<usize>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i);
    }
    let close = |i: usize, p: &Vec3| {
        let k = key(p);
        (0..27).any(|o| {
            let cell = [k[0] + o % 3 - 1, k[1] + (o / 3) % 3 - 1, k[2] + o / 9 - 1];
            cells
                .get(&cell)
                .is_some_and(|js| js.iter().any(|&j| j != i && norm(sub(points[j], *p)) < radius))
        })
    };
    points.iter().enumerate().filter(|(i, p)| close(*i, p)).count() as f32 / points.len() as f32
}

/// A water column (8 x 16 x 20 cm) released at one end of the tank: the share of particles with
/// a neighbour within a quarter of the initial spacing, `seconds` later.
pub fn dam_break_clumps(seconds: f32) -> Result<f32, SolverError> {
    let inner = 0.2;
    let lo = [0.5 - inner / 2.0, 0.0, 0.5 - inner / 2.0];
    let spec = scene(
        vec![Part::at_rest(block(lo, [0.08, 0.16, inner]), Material::Water)],
        tank(inner + 0.004),
    );
    let r = run(&config(seconds, ""), &spec)?;
    Ok(clumped(r.last(), SPACING / 4.0))
}

/// Angular momentum per unit mass about the centroid at frame `t`, from central differences.
fn angular_momentum(r: &Run, t: usize) -> Vec3 {
    let (before, now, after) = (&r.frames[t - 1], &r.frames[t], &r.frames[t + 1]);
    let c = centroid(now).map(|v| v as f32);
    let n = now.len() as f32;
    let mut l = [0.0f32; 3];
    for i in 0..now.len() {
        let v = sub(after[i], before[i]).map(|d| d / (2.0 * r.frame_dt));
        let x = cross(sub(now[i], c), v);
        for k in 0..3 {
            l[k] += x[k] / n;
        }
    }
    l
}

/// A 10 cm snow block spinning at (1, 4, 0.5) rad/s without gravity: the relative change of its
/// angular momentum between the second frame and the second-to-last.
pub fn spin_change(seconds: f32) -> Result<f32, SolverError> {
    let (omega, centre) = ([1.0f32, 4.0, 0.5], [0.5, 0.5, 0.5]);
    let points = block([0.45, 0.45, 0.45], [0.1, 0.1, 0.1]);
    let velocities = points.iter().map(|&p| cross(omega, sub(p, centre))).collect();
    let spec = scene(
        vec![Part {
            points,
            material: Material::Snow,
            velocities,
        }],
        vec![],
    );
    let r = run(&config(seconds, "[solver]\ngravity = 0.0\n"), &spec)?;
    let (first, end) = (angular_momentum(&r, 1), angular_momentum(&r, r.frames.len() - 2));
    Ok(norm(sub(end, first)) / norm(first))
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Bounce {
    /// Fastest fall of the centroid (m/s, positive down) and fastest rise after it.
    pub impact: f32,
    pub rebound: f32,
    /// Width along x at the end.
    pub spread: f32,
}

/// An 8 cm snow cube dropped from 0.4 m onto the floor, simulated for `seconds`.
pub fn snow_bounce_scene(seconds: f32) -> (DatasetConfig, SceneSpec) {
    let spec = scene(
        vec![Part::at_rest(
            block([0.46, 0.4, 0.46], [0.08, 0.08, 0.08]),
            Material::Snow,
        )],
        vec![],
    );
    (config(seconds, ""), spec)
}

/// The fastest fall and rise of a run's centroid, and its spread at the end.
pub fn bounce_of(r: &Run) -> Bounce {
    let dt = r.frame_dt as f64;
    let vy: Vec<f64> = (1..r.frames.len() - 1)
        .map(|t| (centroid(&r.frames[t + 1])[1] - centroid(&r.frames[t - 1])[1]) / (2.0 * dt))
        .collect();
    let (after, impact) = vy
        .iter()
        .copied()
        .enumerate()
        .fold((0, 0.0), |best, (i, v)| if v < best.1 { (i, v) } else { best });
    let rebound = vy[after..].iter().copied().fold(0.0, f64::max);
    Bounce {
        impact: -impact as f32,
        rebound: rebound as f32,
        spread: spread(r.last()),
    }
}

/// `snow_bounce_scene` in this project's solver.
pub fn snow_bounce(seconds: f32) -> Result<Bounce, SolverError> {
    let (config, spec) = snow_bounce_scene(seconds);
    Ok(bounce_of(&run(&config, &spec)?))
}
