//! Scene sampling from a seed (paper section 3.3): obstacles that do not overlap, particle
//! groups clear of obstacles and of each other, each scene from its own random stream.

use dataset::{Material, ObstacleKind, ObstacleRecord};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::geometry::*;
use crate::shapes::Solid;
use dataset::config::{DatasetConfig, GroupShapes, SceneConfig, SceneId};

/// Scene resamplings (fresh obstacles) before the groups are declared impossible to place.
const SCENE_TRIES: u32 = 20;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroupShape {
    Cube,
    Sphere,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    pub shape: GroupShape,
    pub material: Material,
    pub centre: Vec3,
    pub velocity: Vec3,
    /// Range of this group's particles in the scene's arrays.
    pub particles: std::ops::Range<usize>,
}

/// The initial state of a scene, before simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSpec {
    pub id: SceneId,
    pub obstacles: Vec<Solid>,
    pub groups: Vec<Group>,
    pub positions: Vec<Vec3>,
    pub velocities: Vec<Vec3>,
    pub materials: Vec<Material>,
}

#[derive(Debug, thiserror::Error)]
pub enum SamplingError {
    #[error(
        "scene {id}: could not place {what} clear of obstacles, other groups and walls in \
         {tries} tries on each of {scenes} obstacle layouts; lower scene.groups, scene.group_size, \
         scene.obstacles or scene.obstacle_size"
    )]
    Impossible {
        id: SceneId,
        what: String,
        tries: u32,
        scenes: u32,
    },
}

/// The random stream of one scene: depends only on (its split's seed, split, index).
pub fn scene_rng(config: &DatasetConfig, id: SceneId) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(config.scene_seed(id.split));
    rng.set_stream(id.stream());
    rng
}

pub fn sample_scene(config: &DatasetConfig, id: SceneId, rng: &mut ChaCha8Rng) -> Result<SceneSpec, SamplingError> {
    let sc = &config.scene;
    let dx = config.solver.dx();
    let clear = sc.clearance_cells * dx;
    let mut last_failure = String::new();
    for _ in 0..SCENE_TRIES {
        let obstacles = match place_obstacles(sc, clear, rng) {
            Ok(o) => o,
            Err(what) => {
                last_failure = what;
                continue;
            }
        };
        match place_groups(sc, dx, clear, &obstacles, rng) {
            Ok((groups, positions, velocities, materials)) => {
                return Ok(SceneSpec {
                    id,
                    obstacles,
                    groups,
                    positions,
                    velocities,
                    materials,
                });
            }
            Err(what) => last_failure = what,
        }
    }
    Err(SamplingError::Impossible {
        id,
        what: last_failure,
        tries: sc.max_tries,
        scenes: SCENE_TRIES,
    })
}

fn place_obstacles(sc: &SceneConfig, clear: f32, rng: &mut ChaCha8Rng) -> Result<Vec<Solid>, String> {
    let mut placed: Vec<(Solid, Vec<Vec3>)> = Vec::new();
    for k in 0..sc.obstacles {
        let mut ok = false;
        for _ in 0..sc.max_tries {
            let kind = ObstacleKind::ALL[rng.random_range(0..ObstacleKind::ALL.len())];
            let [lo, hi] = sc.obstacle_size;
            let mut size: Vec3 = std::array::from_fn(|_| rng.random_range(lo..=hi));
            match kind {
                ObstacleKind::HalfSphere => size = [size[0], size[0] / 2.0, size[0]],
                ObstacleKind::Cone => size[2] = size[0],
                _ => {}
            }
            let rotation = uniform_rotation(std::array::from_fn(|_| rng.random()));
            let at_origin = Solid::new(ObstacleRecord {
                kind,
                centre: [0.0; 3],
                size,
                rotation,
            });
            let probe = check_points(&at_origin, clear, rng);
            // Centre range that keeps every probe point inside the walls.
            let mut centre = [0.0; 3];
            let mut fits = true;
            for a in 0..3 {
                let lo_a = probe.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min);
                let hi_a = probe.iter().map(|p| p[a]).fold(f32::NEG_INFINITY, f32::max);
                let (from, to) = (clear - lo_a, 1.0 - clear - hi_a);
                if from >= to {
                    fits = false;
                    break;
                }
                centre[a] = rng.random_range(from..to);
            }
            if !fits {
                continue;
            }
            let solid = Solid::new(ObstacleRecord {
                kind,
                centre,
                size,
                rotation,
            });
            let points: Vec<Vec3> = probe.iter().map(|p| add(*p, centre)).collect();
            let overlaps = placed.iter().any(|(other, other_points)| {
                points.iter().any(|p| other.distance(*p) <= clear)
                    || other_points.iter().any(|p| solid.distance(*p) <= clear)
            });
            if !overlaps {
                placed.push((solid, points));
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(format!("obstacle {} of {}", k + 1, sc.obstacles));
        }
    }
    Ok(placed.into_iter().map(|(s, _)| s).collect())
}

/// Surface points about `clear` apart plus the extreme points, for overlap and wall checks.
fn check_points(solid: &Solid, clear: f32, rng: &mut ChaCha8Rng) -> Vec<Vec3> {
    let count = ((solid.area() / (clear * clear)).ceil() as usize).clamp(200, 20_000);
    let mut pts: Vec<Vec3> = solid.sample_surface(count, rng).into_iter().map(|(p, _)| p).collect();
    pts.extend_from_slice(&solid.extremes);
    pts
}

type Placed = (Vec<Group>, Vec<Vec3>, Vec<Vec3>, Vec<Material>);

fn place_groups(
    sc: &SceneConfig,
    dx: f32,
    clear: f32,
    obstacles: &[Solid],
    rng: &mut ChaCha8Rng,
) -> Result<Placed, String> {
    let (mut groups, mut positions, mut velocities, mut materials) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let half = sc.group_size / 2.0;
    for g in 0..sc.groups {
        // Drawn whatever the config says, so a fixed shape leaves the rest of the scene as is.
        let drawn = if rng.random_bool(0.5) {
            GroupShape::Cube
        } else {
            GroupShape::Sphere
        };
        let shape = match sc.group_shape {
            GroupShapes::Random => drawn,
            GroupShapes::Cube => GroupShape::Cube,
            GroupShapes::Sphere => GroupShape::Sphere,
        };
        let material = Material::ALL[rng.random_range(0..Material::ALL.len())];
        let local = group_lattice(shape, sc.group_size, dx, sc.particles_per_cell, sc.jitter, rng);
        let radius = |shape: GroupShape| bounding_radius(shape, sc.group_size) + sc.jitter * dx;
        let bound = radius(shape);
        let mut centre = None;
        for _ in 0..sc.max_tries {
            let lo = half + clear + dx;
            if lo >= 1.0 - lo {
                break;
            }
            let c: Vec3 = std::array::from_fn(|_| rng.random_range(lo..1.0 - lo));
            let clear_of_groups = groups
                .iter()
                .all(|o: &Group| norm(sub(c, o.centre)) > bound + radius(o.shape) + clear);
            // The distance is a lower bound outside an obstacle: far centres need no particle check.
            let clear_of_obstacles = clear_of_groups
                && obstacles
                    .iter()
                    .all(|s| s.distance(c) > bound + clear || local.iter().all(|p| s.distance(add(c, *p)) > clear));
            if clear_of_obstacles {
                centre = Some(c);
                break;
            }
        }
        let Some(c) = centre else {
            return Err(format!(
                "particle group {} of {} (size {})",
                g + 1,
                sc.groups,
                sc.group_size
            ));
        };
        let velocity: Vec3 = std::array::from_fn(|_| {
            if sc.initial_speed > 0.0 {
                rng.random_range(-sc.initial_speed..=sc.initial_speed)
            } else {
                0.0
            }
        });
        let start = positions.len();
        positions.extend(local.iter().map(|p| add(c, *p)));
        velocities.extend(std::iter::repeat_n(velocity, local.len()));
        materials.extend(std::iter::repeat_n(material, local.len()));
        groups.push(Group {
            shape,
            material,
            centre: c,
            velocity,
            particles: start..positions.len(),
        });
    }
    Ok((groups, positions, velocities, materials))
}

/// Radius of the sphere around a group's centre that holds its lattice sites.
fn bounding_radius(shape: GroupShape, size: f32) -> f32 {
    match shape {
        GroupShape::Cube => 0.5 * size * 3f32.sqrt(),
        GroupShape::Sphere => 0.5 * size,
    }
}

/// Particles of one group around the origin: a lattice of `per_cell` points per dx^3 cell,
/// clipped to the shape, each jittered off its site by up to `jitter` lattice spacings.
pub fn group_lattice(
    shape: GroupShape,
    size: f32,
    dx: f32,
    per_cell: u32,
    jitter: f32,
    rng: &mut impl Rng,
) -> Vec<Vec3> {
    let per_axis = (per_cell as f32).cbrt().round();
    let a = dx / per_axis;
    let n = (size / a).round() as i32;
    let half = size / 2.0;
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let site: Vec3 = [i, j, k].map(|q| -half + (q as f32 + 0.5) * a);
                if shape == GroupShape::Sphere && norm(site) > half {
                    continue;
                }
                let jit: Vec3 = std::array::from_fn(|_| {
                    if jitter > 0.0 {
                        rng.random_range(-jitter..=jitter) * a
                    } else {
                        0.0
                    }
                });
                out.push(add(site, jit));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use dataset::Split;

    fn config() -> DatasetConfig {
        DatasetConfig::parse("name = \"t\"\nseed = 7\nframes = 4\n[splits]\ntrain = 3\nvalid = 1\ntest = 1\n").unwrap()
    }

    #[test]
    fn same_seed_same_scene_and_scenes_are_independent_of_each_other() {
        let c = config();
        let id = SceneId {
            split: Split::Train,
            index: 2,
        };
        let a = sample_scene(&c, id, &mut scene_rng(&c, id)).unwrap();
        let b = sample_scene(&c, id, &mut scene_rng(&c, id)).unwrap();
        assert_eq!(a, b);
        let other = SceneId {
            split: Split::Valid,
            index: 2,
        };
        let d = sample_scene(&c, other, &mut scene_rng(&c, other)).unwrap();
        assert_ne!(a.positions, d.positions);
    }

    /// A held-out test split is new scenes, not a reshuffle: with `test_seed` its scenes differ
    /// from the same indices under the dataset's seed, and the other splits' do not move.
    #[test]
    fn a_test_seed_draws_new_test_scenes_and_leaves_the_other_splits_alone() {
        let c = config();
        let held = DatasetConfig::parse(
            "name = \"t\"\nseed = 7\nframes = 4\n[splits]\ntrain = 3\nvalid = 1\ntest = 1\ntest_seed = 8\n",
        )
        .unwrap();
        let draw = |c: &DatasetConfig, split| {
            let id = SceneId { split, index: 0 };
            sample_scene(c, id, &mut scene_rng(c, id)).unwrap().positions
        };
        assert_ne!(draw(&c, Split::Test), draw(&held, Split::Test));
        assert_eq!(draw(&c, Split::Train), draw(&held, Split::Train));
        assert_eq!(draw(&c, Split::Valid), draw(&held, Split::Valid));
        assert_eq!((held.scene_seed(Split::Test), held.scene_seed(Split::Valid)), (8, 7));
        // Written back without the key when absent, so older folders keep their config.
        assert!(!toml::to_string(&c).unwrap().contains("test_seed"));
        assert!(toml::to_string(&held).unwrap().contains("test_seed = 8"));
    }

    #[test]
    fn scenes_follow_the_paper_rules() {
        let c = config();
        let dx = c.solver.dx();
        for index in 0..6 {
            let id = SceneId {
                split: Split::Train,
                index,
            };
            let s = sample_scene(&c, id, &mut scene_rng(&c, id)).unwrap();
            assert_eq!(s.obstacles.len(), 5);
            assert_eq!(s.groups.len(), 4);
            // Paper: 2k-5k particles a scene.
            assert!(
                (1500..6000).contains(&s.positions.len()),
                "{} particles",
                s.positions.len()
            );
            for o in &s.obstacles {
                let sz = o.record.size;
                assert!(sz.iter().all(|&v| (0.05..=0.5).contains(&v)), "size {sz:?}");
            }
            for p in &s.positions {
                assert!(p.iter().all(|&v| v > dx && v < 1.0 - dx), "particle {p:?} at a wall");
                for o in &s.obstacles {
                    assert!(
                        o.distance(*p) > dx * 0.99,
                        "particle {p:?} inside or touching an obstacle"
                    );
                }
            }
            // No two obstacles overlap: no surface point of one inside another.
            let mut rng = scene_rng(&DatasetConfig { seed: 99, ..c.clone() }, id);
            for (i, a) in s.obstacles.iter().enumerate() {
                for (p, _) in a.sample_surface(3000, &mut rng) {
                    assert!(
                        p.iter().all(|&v| (0.0..=1.0).contains(&v)),
                        "obstacle leaves the domain"
                    );
                    for (j, b) in s.obstacles.iter().enumerate() {
                        if i != j {
                            assert!(b.distance(p) > 0.0, "obstacles {i} and {j} overlap");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn about_eight_particles_per_cell() {
        let dx = 1.0 / 64.0;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let cube = group_lattice(GroupShape::Cube, 0.08, dx, 8, 0.25, &mut rng);
        let per_cell = cube.len() as f32 / (0.08f32.powi(3) / dx.powi(3));
        assert!((per_cell - 8.0).abs() < 1.0, "{per_cell} per cell");
    }

    #[test]
    fn groups_that_cannot_fit_are_an_error_naming_the_scene() {
        let mut c = config();
        c.scene.groups = 8;
        c.scene.group_size = 0.6;
        c.scene.max_tries = 50;
        let id = SceneId {
            split: Split::Test,
            index: 0,
        };
        let err = sample_scene(&c, id, &mut scene_rng(&c, id)).unwrap_err().to_string();
        assert!(err.contains("test/0") && err.contains("particle group"), "{err}");
    }
}
