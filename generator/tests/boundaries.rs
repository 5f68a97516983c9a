//! Boundary and material physics of the solver: each test states the law it checks and fails
//! when the law is broken, not only when a number moves. Short scenes (a few thousand
//! particles, about a simulated second); `harness bench physics` is not needed to see these.
//! One process, one embedded Python: the driver serialises the tests on its one solver.

use dataset::{Material, ObstacleKind, ObstacleRecord, Split};
use generator::config::{DatasetConfig, SceneId};
use generator::driver::{simulate, Trajectory};
use generator::geometry::{cross, norm, sub, Mat3, Vec3, IDENTITY};
use generator::sampler::{Group, GroupShape, SceneSpec};
use generator::shapes::Solid;

const DX: f32 = 1.0 / 64.0;
/// The initial particle spacing: 8 particles per cell.
const SPACING: f32 = DX / 2.0;

fn config(frames: usize, extra: &str) -> DatasetConfig {
    DatasetConfig::parse(&format!(
        "name = \"boundaries\"\nseed = 3\nframes = {frames}\n[splits]\ntrain = 1\nvalid = 0\ntest = 0\n{extra}"
    ))
    .unwrap()
}

/// A lattice block of particles at the dataset's spacing, its lowest corner at `lo`.
fn block(lo: Vec3, size: Vec3) -> Vec<Vec3> {
    let n = size.map(|s| (s / SPACING).round() as usize);
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                let site = [i, j, k].map(|q| (q as f32 + 0.5) * SPACING);
                out.push(std::array::from_fn(|d| lo[d] + site[d]));
            }
        }
    }
    out
}

/// A scene of particle sets, each of one material and initial velocity field, among obstacles.
fn scene(parts: Vec<(Vec<Vec3>, Material, Box<dyn Fn(Vec3) -> Vec3>)>, obstacles: Vec<Solid>) -> SceneSpec {
    let (mut positions, mut velocities, mut materials, mut groups) = (vec![], vec![], vec![], vec![]);
    for (points, material, velocity) in parts {
        let start = positions.len();
        velocities.extend(points.iter().map(|&p| velocity(p)));
        materials.extend(std::iter::repeat_n(material, points.len()));
        positions.extend(points);
        let centre = positions[start];
        groups.push(Group { shape: GroupShape::Cube, material, centre, velocity: [0.0; 3], particles: start..positions.len() });
    }
    SceneSpec { id: SceneId { split: Split::Train, index: 0 }, obstacles, groups, positions, velocities, materials }
}

fn at_rest(points: Vec<Vec3>, material: Material) -> (Vec<Vec3>, Material, Box<dyn Fn(Vec3) -> Vec3>) {
    (points, material, Box::new(|_| [0.0; 3]))
}

fn solid(kind: ObstacleKind, centre: Vec3, size: Vec3, rotation: Mat3) -> Solid {
    Solid::new(ObstacleRecord { kind, centre, size, rotation })
}

fn rotation_z(degrees: f32) -> Mat3 {
    let (s, c) = degrees.to_radians().sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn frame(traj: &Trajectory, n: usize, t: usize) -> Vec<Vec3> {
    traj.positions[t * n * 3..(t + 1) * n * 3].chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()
}

fn last(traj: &Trajectory, n: usize) -> Vec<Vec3> {
    frame(traj, n, traj.substeps.len() - 1)
}

fn centroid(points: &[Vec3]) -> [f64; 3] {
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

/// The flank angle of a heap in degrees and its height: the surface (95th percentile of the
/// height in rings one cell wide around the vertical axis through the centroid), fitted by a
/// line where it lies between 20% and 80% of the top.
fn heap_angle(points: &[Vec3]) -> (f32, f32) {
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
    assert!(flank.len() >= 3, "no flank to measure: surface {surface:?}");
    let m = flank.len() as f32;
    let (mr, mh) = (flank.iter().map(|s| s.0).sum::<f32>() / m, flank.iter().map(|s| s.1).sum::<f32>() / m);
    let slope = flank.iter().map(|s| (s.0 - mr) * (s.1 - mh)).sum::<f32>() / flank.iter().map(|s| (s.0 - mr).powi(2)).sum::<f32>();
    ((-slope).atan().to_degrees(), top)
}

/// A column of sand, `width` square and `height` tall, released on the floor; 1 s later.
fn collapse(friction_angle: f64, width: f32, height: f32) -> Vec<Vec3> {
    let tan = friction_angle.to_radians().tan();
    let c = config(
        61,
        &format!(
            "[materials.sand]\ndensity = 2200.0\nyoungs_modulus = 3.537e5\npoisson_ratio = 0.3\nfriction_angle_deg = {friction_angle}\n"
        ),
    );
    assert!((c.materials.sand.boundary_friction() - tan).abs() < 1e-12, "sand's boundary friction follows its angle");
    let lo = [0.5 - width / 2.0, 0.0, 0.5 - width / 2.0];
    let spec = scene(vec![at_rest(block(lo, [width, height, width]), Material::Sand)], vec![]);
    let n = spec.positions.len();
    last(&simulate(&c, &spec, |_| {}).unwrap(), n)
}

#[test]
fn sand_collapsing_on_the_floor_heaps_at_an_angle_that_grows_with_its_friction_angle() {
    // A low column (height / width 0.6) spreads until its flank stands at the angle of repose,
    // which for Drucker-Prager sand lies somewhat below the friction angle (this solver on a
    // rough obstacle floor: 23 degrees at 30; Taichi Elements: 24). On a frictionless floor the
    // column spreads into a layer two cells thick at any friction angle.
    let (w, h) = (0.24, 0.144);
    let angles: Vec<f32> = [20.0, 30.0, 40.0].map(|phi| heap_angle(&collapse(phi, w, h)).0).to_vec();
    eprintln!("flank angles at friction angles 20, 30, 40 degrees: {angles:?}");
    assert!((20.0..=34.0).contains(&angles[1]), "flank at friction angle 30: {} degrees", angles[1]);
    assert!(angles[0] < angles[1] && angles[1] < angles[2], "flank angles at 20, 30, 40 degrees: {angles:?}");
    // A tall column (height / width 1.5) flattens more but still leaves a heap: a final height
    // of the order of its initial half-width (Lube et al. 2004), far above a layer's 2 cells.
    let (angle, top) = heap_angle(&collapse(30.0, 0.16, 0.24));
    eprintln!("tall column: top {top} m, flank {angle} degrees");
    assert!(top > 0.25 * 0.16 && angle > 10.0, "tall column left a layer: top {top}, flank {angle} degrees");
}

fn spread(points: &[Vec3]) -> f32 {
    let (lo, hi) = points.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| (lo.min(p[0]), hi.max(p[0])));
    hi - lo
}

#[test]
fn dropped_from_the_same_height_sand_spreads_less_than_water() {
    // Water has no shear strength and slips on the floor; sand stops where friction holds it.
    let c = config(61, "");
    let mut spreads = vec![];
    for material in [Material::Sand, Material::Water] {
        let spec = scene(vec![at_rest(block([0.45, 0.3, 0.45], [0.1, 0.1, 0.1]), material)], vec![]);
        let n = spec.positions.len();
        let end = last(&simulate(&c, &spec, |_| {}).unwrap(), n);
        let lowest = end.iter().map(|p| p[1]).fold(f32::MAX, f32::min);
        eprintln!("{material:?} dropped: spread {} m, lowest particle {} dx above the floor", spread(&end), lowest / DX);
        spreads.push(spread(&end));
    }
    assert!(spreads[0] < 0.7 * spreads[1], "sand spread {} against water's {}", spreads[0], spreads[1]);
}

#[test]
fn water_runs_off_a_15_degree_incline_while_sand_stays_on_it() {
    // Coulomb: a block stays on a slope while tan(slope) = 0.27 is below its friction
    // coefficient (sand's tan 30 = 0.58) and slides off otherwise (water slips: 0).
    let c = config(61, "");
    let rotation = rotation_z(15.0);
    let incline = solid(ObstacleKind::Box, [0.5, 0.35, 0.5], [0.5, 0.05, 0.3], rotation);
    // Just above the upper half of the top face (+x is uphill).
    let on_top = generator::geometry::mat_vec(&rotation, [0.12, 0.025 + 0.045, 0.0]);
    let centre = [0.5 + on_top[0], 0.35 + on_top[1], 0.5];
    let mut kept = vec![];
    for material in [Material::Water, Material::Sand] {
        let lo = [centre[0] - 0.04, centre[1] - 0.04, centre[2] - 0.04];
        let spec = scene(vec![at_rest(block(lo, [0.08, 0.08, 0.08]), material)], vec![incline.clone()]);
        let n = spec.positions.len();
        let end = last(&simulate(&c, &spec, |_| {}).unwrap(), n);
        let on = end.iter().filter(|&&p| incline.distance(p) < 2.0 * DX).count();
        kept.push(on as f32 / n as f32);
    }
    eprintln!("still on the incline after 1 s: water {:.1}%, sand {:.1}%", 100.0 * kept[0], 100.0 * kept[1]);
    assert!(kept[0] <= 0.5, "{:.0}% of the water is still on the incline after 1 s", 100.0 * kept[0]);
    assert!(kept[1] >= 0.9, "only {:.0}% of the sand stayed on the incline", 100.0 * kept[1]);
}

#[test]
fn no_particle_rests_inside_any_obstacle_at_any_alignment_with_the_grid() {
    // The boundary is the obstacle's surface, not the first node layer inside it: after impact
    // and at rest no particle is deeper than a quarter cell, whichever way the surface sits
    // against the node lattice.
    let c = config(41, "");
    for kind in ObstacleKind::ALL {
        for shift in [0.0, 0.25, 0.5] {
            let o = shift * DX;
            let obstacle = solid(kind, [0.5 + o, 0.15 + o, 0.5 + o], [0.24, 0.14, 0.24], IDENTITY);
            let lo = [0.46 + o, 0.26 + o, 0.46 + o];
            let layer = |k: f32| block([lo[0], lo[1] + k * 0.03, lo[2]], [0.08, 0.03, 0.08]);
            let spec = scene(
                vec![at_rest(layer(0.0), Material::Water), at_rest(layer(1.0), Material::Sand), at_rest(layer(2.0), Material::Snow)],
                vec![obstacle.clone()],
            );
            let n = spec.positions.len();
            let traj = simulate(&c, &spec, |_| {}).unwrap();
            let deepest = (1..41).flat_map(|t| frame(&traj, n, t)).map(|p| -obstacle.distance(p)).fold(f32::MIN, f32::max);
            eprintln!("{kind:?} shifted {shift} dx: deepest particle {} dx inside", deepest / DX);
            assert!(deepest <= 0.25 * DX, "{kind:?} shifted {shift} dx: a particle {} dx inside", deepest / DX);
        }
    }
}

/// Four thin boxes around a square `inner` wide, centred at (0.5, 0.5). They overlap at the
/// corners and reach below the floor: touching faces would leave a seam of zero thickness, and a
/// bottom face on the floor would be a wall particles could be pushed out through.
fn tank(inner: f32) -> Vec<Solid> {
    let (t, bottom, top) = (0.04, -0.1, 0.3);
    let (off, long, y) = (inner / 2.0 + t / 2.0, inner + 2.0 * t, (bottom + top) / 2.0);
    [([off, 0.0], [t, long]), ([-off, 0.0], [t, long]), ([0.0, off], [long, t]), ([0.0, -off], [long, t])]
        .into_iter()
        .map(|(d, s)| solid(ObstacleKind::Box, [0.5 + d[0], y, 0.5 + d[1]], [s[0], top - bottom, s[1]], IDENTITY))
        .collect()
}

/// The water surface: the highest particle in each column of cells, over the columns that hold
/// particles.
fn surface_heights(points: &[Vec3]) -> Vec<f32> {
    let mut top = std::collections::HashMap::new();
    for p in points {
        let key = ((p[0] / DX) as i32, (p[2] / DX) as i32);
        let h = top.entry(key).or_insert(0.0f32);
        *h = h.max(p[1]);
    }
    top.into_values().collect()
}

fn mean_std(v: &[f32]) -> (f32, f32) {
    let m = v.iter().sum::<f32>() / v.len() as f32;
    (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f32>() / v.len() as f32).sqrt())
}

#[test]
fn water_at_rest_in_a_tank_stays_flat_and_keeps_its_volume() {
    // Hydrostatic rest: the free surface is level and, weakly compressible with K = 1e5 Pa,
    // water 6 cm deep compresses by rho g h / (2 K) = 0.15% on average. The bound is 2%, not
    // the 1% one would like: the particle layers at the floor rearrange within their cell (the
    // grid does not see sub-cell motion) and the depth drops by 1.3%; a wall condition on one
    // node layer instead of two lets them collapse into one layer and fails it at 4-6%.
    let inner = 0.2;
    let c = config(61, "");
    let lo = [0.5 - inner / 2.0, 0.0, 0.5 - inner / 2.0];
    let spec = scene(vec![at_rest(block(lo, [inner, 0.06, inner]), Material::Water)], tank(inner + 0.004));
    let n = spec.positions.len();
    let traj = simulate(&c, &spec, |_| {}).unwrap();
    let (h0, _) = mean_std(&surface_heights(&frame(&traj, n, 0)));
    let (h1, sd) = mean_std(&surface_heights(&last(&traj, n)));
    eprintln!("water at rest: surface sd {} dx, depth {} -> {} m", sd / DX, h0 + SPACING / 2.0, h1 + SPACING / 2.0);
    assert!(sd < 0.5 * DX, "surface not level: standard deviation {} dx", sd / DX);
    // Depth = surface height + half a spacing above the top particles, the same at both times.
    let (d0, d1) = (h0 + SPACING / 2.0, h1 + SPACING / 2.0);
    assert!((d1 / d0 - 1.0).abs() < 0.02, "volume changed by {:.2}% (depth {d0} -> {d1})", 100.0 * (d1 / d0 - 1.0));
}

/// Angular momentum per unit mass about the centroid at frame `t`, from central differences.
fn angular_momentum(traj: &Trajectory, n: usize, t: usize, dt: f32) -> Vec3 {
    let (before, now, after) = (frame(traj, n, t - 1), frame(traj, n, t), frame(traj, n, t + 1));
    let c = centroid(&now).map(|v| v as f32);
    let mut l = [0.0f32; 3];
    for i in 0..n {
        let v = sub(after[i], before[i]).map(|d| d / (2.0 * dt));
        let r = sub(now[i], c);
        let x = cross(r, v);
        for k in 0..3 {
            l[k] += x[k] / n as f32;
        }
    }
    l
}

#[test]
fn a_spinning_block_in_free_flight_keeps_its_angular_momentum() {
    // APIC transfers conserve angular momentum, and so does a symmetric stress: a spinning
    // elastic block far from every boundary keeps it (within 1% over a second).
    let c = config(61, "[solver]\ngravity = 0.0\n");
    let omega = [1.0f32, 4.0, 0.5];
    let centre = [0.5, 0.5, 0.5];
    let spin = move |p: Vec3| cross(omega, sub(p, centre));
    let spec = scene(vec![(block([0.45, 0.45, 0.45], [0.1, 0.1, 0.1]), Material::Snow, Box::new(spin))], vec![]);
    let n = spec.positions.len();
    let traj = simulate(&c, &spec, |_| {}).unwrap();
    let (first, end) = (angular_momentum(&traj, n, 1, c.solver.frame_dt), angular_momentum(&traj, n, 59, c.solver.frame_dt));
    let change = norm(sub(end, first)) / norm(first);
    eprintln!("angular momentum per unit mass {first:?} -> {end:?}: {:.2e} relative change", change);
    assert!(change < 0.01, "angular momentum {first:?} -> {end:?}: {:.2}% change", 100.0 * change);
}

#[test]
fn snow_dropped_on_the_floor_barely_rebounds_and_stays_compact() {
    // Snow's plasticity absorbs the impact: it rebounds with less than 0.2 of its impact speed
    // (an elastic block would return most of it) and stays a lump, not a splash.
    let c = config(61, "");
    let spec = scene(vec![at_rest(block([0.46, 0.4, 0.46], [0.08, 0.08, 0.08]), Material::Snow)], vec![]);
    let n = spec.positions.len();
    let traj = simulate(&c, &spec, |_| {}).unwrap();
    let dt = c.solver.frame_dt as f64;
    let vy: Vec<f64> = (1..60).map(|t| (centroid(&frame(&traj, n, t + 1))[1] - centroid(&frame(&traj, n, t - 1))[1]) / (2.0 * dt)).collect();
    let impact = vy.iter().copied().fold(0.0, f64::min);
    let after = vy.iter().position(|&v| v == impact).unwrap();
    let rebound = vy[after..].iter().copied().fold(0.0, f64::max);
    eprintln!("snow: impact {} m/s, rebound {rebound} m/s", -impact);
    assert!(impact < -2.0, "the block never fell: slowest {impact} m/s");
    assert!(rebound < 0.2 * -impact, "rebound {rebound} m/s after an impact at {} m/s", -impact);
    let width = spread(&last(&traj, n));
    assert!(width < 1.5 * 0.08, "the snow spread to {width} from 0.08");
}
