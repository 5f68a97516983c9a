//! Obstacle geometry. Every obstacle shape is convex, so it is described two ways from one place:
//! - as an intersection of constraints (half-spaces, a ball, a cone), whose max is a signed
//!   distance: exact inside, a lower bound outside, with the exact zero set and sign. The Taichi
//!   solver evaluates the same constraints for its boundary condition;
//! - as surface patches (triangles, disks, a hemisphere, a cone's side) with area-uniform
//!   sampling and outward normals, for the normal grid and for ghost particles.

use dataset::{ObstacleKind, ObstacleRecord};
use rand::Rng;

use crate::geometry::*;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Constraint {
    /// n . p - d <= 0 inside; `n` unit and outward.
    Plane { n: Vec3, d: f32 },
    /// |p - c| - r <= 0 inside.
    Ball { c: Vec3, r: f32 },
    /// Infinite cone with `apex` and unit `axis` pointing into it, half-angle given by cos/sin.
    Cone { apex: Vec3, axis: Vec3, cos: f32, sin: f32 },
}

impl Constraint {
    /// The solver's code for each kind (`python/hgbench_mpm.py`'s PLANE, SPHERE, CONE; the driver
    /// checks at import that they agree).
    pub const CODES: [(&'static str, i32); 3] = [("PLANE", 0), ("SPHERE", 1), ("CONE", 2)];

    pub fn code(&self) -> i32 {
        let k = match self {
            Constraint::Plane { .. } => 0,
            Constraint::Ball { .. } => 1,
            Constraint::Cone { .. } => 2,
        };
        Constraint::CODES[k].1
    }

    pub fn distance(&self, p: Vec3) -> f32 {
        match *self {
            Constraint::Plane { n, d } => dot(n, p) - d,
            Constraint::Ball { c, r } => norm(sub(p, c)) - r,
            Constraint::Cone { apex, axis, cos, sin } => {
                let q = sub(p, apex);
                let h = dot(q, axis);
                let radial = norm(sub(q, scale(axis, h)));
                radial * cos - h * sin
            }
        }
    }

    fn transformed(&self, r: &Mat3, t: Vec3) -> Constraint {
        match *self {
            Constraint::Plane { n, d } => {
                let n = mat_vec(r, n);
                Constraint::Plane { n, d: d + dot(n, t) }
            }
            Constraint::Ball { c, r: radius } => Constraint::Ball {
                c: add(mat_vec(r, c), t),
                r: radius,
            },
            Constraint::Cone { apex, axis, cos, sin } => Constraint::Cone {
                apex: add(mat_vec(r, apex), t),
                axis: mat_vec(r, axis),
                cos,
                sin,
            },
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Patch {
    Triangle {
        a: Vec3,
        b: Vec3,
        c: Vec3,
    },
    Disk {
        c: Vec3,
        n: Vec3,
        r: f32,
    },
    /// The half of the sphere (c, r) on the side of `up`.
    Hemisphere {
        c: Vec3,
        up: Vec3,
        r: f32,
    },
    /// The side of a cone from `apex` along unit `axis`, of height `h` and base radius `r`.
    ConeSide {
        apex: Vec3,
        axis: Vec3,
        h: f32,
        r: f32,
    },
}

impl Patch {
    pub fn area(&self) -> f32 {
        use std::f32::consts::PI;
        match *self {
            Patch::Triangle { a, b, c } => 0.5 * norm(cross(sub(b, a), sub(c, a))),
            Patch::Disk { r, .. } => PI * r * r,
            Patch::Hemisphere { r, .. } => 2.0 * PI * r * r,
            Patch::ConeSide { h, r, .. } => PI * r * (h * h + r * r).sqrt(),
        }
    }

    /// An area-uniform random point and its outward normal. Triangles are wound so that
    /// (b - a) x (c - a) points outward.
    pub fn sample(&self, rng: &mut impl Rng) -> (Vec3, Vec3) {
        use std::f32::consts::TAU;
        match *self {
            Patch::Triangle { a, b, c } => {
                let (u, v): (f32, f32) = (rng.random(), rng.random());
                let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
                let p = add(a, add(scale(sub(b, a), u), scale(sub(c, a), v)));
                (p, normalize(cross(sub(b, a), sub(c, a))))
            }
            Patch::Disk { c, n, r } => {
                let (e1, e2) = orthonormal_basis(n);
                let (s, phi) = (r * rng.random::<f32>().sqrt(), TAU * rng.random::<f32>());
                (add(c, add(scale(e1, s * phi.cos()), scale(e2, s * phi.sin()))), n)
            }
            Patch::Hemisphere { c, up, r } => {
                // Archimedes: the height along `up` of an area-uniform point is uniform.
                let (e1, e2) = orthonormal_basis(up);
                let (z, phi) = (rng.random::<f32>(), TAU * rng.random::<f32>());
                let rho = (1.0 - z * z).max(0.0).sqrt();
                let n = add(
                    scale(up, z),
                    add(scale(e1, rho * phi.cos()), scale(e2, rho * phi.sin())),
                );
                (add(c, scale(n, r)), n)
            }
            Patch::ConeSide { apex, axis, h, r } => {
                // Area grows linearly with the distance from the apex.
                let (e1, e2) = orthonormal_basis(axis);
                let (t, phi) = (rng.random::<f32>().sqrt(), TAU * rng.random::<f32>());
                let radial = add(scale(e1, phi.cos()), scale(e2, phi.sin()));
                let p = add(apex, add(scale(axis, t * h), scale(radial, t * r)));
                let slant = (h * h + r * r).sqrt();
                (p, normalize(sub(scale(radial, h / slant), scale(axis, r / slant))))
            }
        }
    }

    fn transformed(&self, rot: &Mat3, t: Vec3) -> Patch {
        let p = |v: Vec3| add(mat_vec(rot, v), t);
        let d = |v: Vec3| mat_vec(rot, v);
        match *self {
            Patch::Triangle { a, b, c } => Patch::Triangle {
                a: p(a),
                b: p(b),
                c: p(c),
            },
            Patch::Disk { c, n, r } => Patch::Disk { c: p(c), n: d(n), r },
            Patch::Hemisphere { c, up, r } => Patch::Hemisphere { c: p(c), up: d(up), r },
            Patch::ConeSide { apex, axis, h, r } => Patch::ConeSide {
                apex: p(apex),
                axis: d(axis),
                h,
                r,
            },
        }
    }
}

/// A placed convex obstacle in world coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Solid {
    pub record: ObstacleRecord,
    pub constraints: Vec<Constraint>,
    pub patches: Vec<Patch>,
    /// Corner points (polyhedra) or extreme points (curved shapes) for containment checks.
    pub extremes: Vec<Vec3>,
}

impl Solid {
    pub fn new(record: ObstacleRecord) -> Solid {
        let (constraints, patches, extremes) = local_shape(record.kind, record.size);
        let (r, t) = (&record.rotation, record.centre);
        Solid {
            record,
            constraints: constraints.iter().map(|c| c.transformed(r, t)).collect(),
            patches: patches.iter().map(|p| p.transformed(r, t)).collect(),
            extremes: extremes.iter().map(|&v| add(mat_vec(r, v), t)).collect(),
        }
    }

    /// Signed distance: negative inside, exact there; outside a lower bound of the distance.
    pub fn distance(&self, p: Vec3) -> f32 {
        self.constraints
            .iter()
            .map(|c| c.distance(p))
            .fold(f32::NEG_INFINITY, f32::max)
    }

    pub fn area(&self) -> f32 {
        self.patches.iter().map(Patch::area).sum()
    }

    /// `count` area-uniform random surface points with outward normals.
    pub fn sample_surface(&self, count: usize, rng: &mut impl Rng) -> Vec<(Vec3, Vec3)> {
        let areas: Vec<f32> = self.patches.iter().map(Patch::area).collect();
        let total: f32 = areas.iter().sum();
        (0..count)
            .map(|_| {
                let mut pick = rng.random::<f32>() * total;
                let mut i = 0;
                while i + 1 < areas.len() && pick >= areas[i] {
                    pick -= areas[i];
                    i += 1;
                }
                self.patches[i].sample(rng)
            })
            .collect()
    }
}

/// A shape's constraints (what the solver keeps particles out of), its surface patches (for
/// normals and surface points) and its extreme points (for its bounding box after rotation).
type LocalShape = (Vec<Constraint>, Vec<Patch>, Vec<Vec3>);

/// The shape of `kind` with bounding-box extents `size`, centred on the origin, in local axes
/// (y up: flat faces of half spheres, cones and pyramids at the bottom).
fn local_shape(kind: ObstacleKind, size: Vec3) -> LocalShape {
    let h = scale(size, 0.5);
    match kind {
        ObstacleKind::Box => local_box(h),
        ObstacleKind::HalfBox => local_half_box(h),
        ObstacleKind::SquarePyramid => local_square_pyramid(h),
        ObstacleKind::HalfSphere => local_half_sphere(h),
        ObstacleKind::Cone => local_cone(h),
    }
}

/// The 8 corners of the box of half extents `h`; index x*4 + y*2 + z, with 0 = negative side.
fn box_corners([hx, hy, hz]: Vec3) -> Vec<Vec3> {
    let mut v = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                v.push([sx * hx, sy * hy, sz * hz]);
            }
        }
    }
    v
}

fn local_box(h: Vec3) -> LocalShape {
    let c = box_corners(h);
    // Corner index: x*4 + y*2 + z, with 0 = negative side.
    let quad = |a: usize, b: usize, cc: usize, d: usize| {
        [
            Patch::Triangle {
                a: c[a],
                b: c[b],
                c: c[cc],
            },
            Patch::Triangle {
                a: c[a],
                b: c[cc],
                c: c[d],
            },
        ]
    };
    let patches = [
        quad(4, 6, 7, 5), // +x
        quad(0, 1, 3, 2), // -x
        quad(2, 3, 7, 6), // +y
        quad(0, 4, 5, 1), // -y
        quad(1, 5, 7, 3), // +z
        quad(0, 2, 6, 4), // -z
    ]
    .concat();
    let planes = planes_of(&patches);
    (planes, patches, c)
}

fn local_half_box([hx, hy, hz]: Vec3) -> LocalShape {
    // The box cut by the plane through its edges (-hx, +hy, z) and (+hx, -hy, z):
    // what remains is the wedge with x / hx + y / hy <= 0.
    let a0 = [-hx, -hy, -hz];
    let b0 = [hx, -hy, -hz];
    let c0 = [-hx, hy, -hz];
    let (a1, b1, c1) = ([-hx, -hy, hz], [hx, -hy, hz], [-hx, hy, hz]);
    let patches = vec![
        Patch::Triangle { a: a0, b: c0, c: b0 }, // -z
        Patch::Triangle { a: a1, b: b1, c: c1 }, // +z
        Patch::Triangle { a: a0, b: b0, c: b1 }, // -y
        Patch::Triangle { a: a0, b: b1, c: a1 },
        Patch::Triangle { a: a0, b: a1, c: c1 }, // -x
        Patch::Triangle { a: a0, b: c1, c: c0 },
        Patch::Triangle { a: b0, b: c0, c: c1 }, // the diagonal cut
        Patch::Triangle { a: b0, b: c1, c: b1 },
    ];
    let planes = planes_of(&patches);
    (planes, patches, vec![a0, b0, c0, a1, b1, c1])
}

fn local_square_pyramid([hx, hy, hz]: Vec3) -> LocalShape {
    let apex = [0.0, hy, 0.0];
    let base = [[-hx, -hy, -hz], [hx, -hy, -hz], [hx, -hy, hz], [-hx, -hy, hz]];
    let mut patches = vec![
        Patch::Triangle {
            a: base[0],
            b: base[1],
            c: base[2],
        },
        Patch::Triangle {
            a: base[0],
            b: base[2],
            c: base[3],
        },
    ];
    for i in 0..4 {
        patches.push(Patch::Triangle {
            a: base[(i + 1) % 4],
            b: base[i],
            c: apex,
        });
    }
    let planes = planes_of(&patches);
    let mut extremes = base.to_vec();
    extremes.push(apex);
    (planes, patches, extremes)
}

fn local_half_sphere([hx, hy, _]: Vec3) -> LocalShape {
    // size = (2r, r, 2r); r from the x extent so the record stays self-consistent.
    let r = hx;
    let c = [0.0, -hy, 0.0];
    let up = [0.0, 1.0, 0.0];
    let constraints = vec![
        Constraint::Ball { c, r },
        Constraint::Plane {
            n: [0.0, -1.0, 0.0],
            d: hy,
        },
    ];
    let patches = vec![
        Patch::Disk {
            c,
            n: [0.0, -1.0, 0.0],
            r,
        },
        Patch::Hemisphere { c, up, r },
    ];
    let extremes = vec![
        [r, -hy, 0.0],
        [-r, -hy, 0.0],
        [0.0, -hy, r],
        [0.0, -hy, -r],
        [0.0, -hy + r, 0.0],
    ];
    (constraints, patches, extremes)
}

fn local_cone([hx, hy, _]: Vec3) -> LocalShape {
    let (r, h) = (hx, 2.0 * hy);
    let apex = [0.0, hy, 0.0];
    let axis = [0.0, -1.0, 0.0];
    let slant = (r * r + h * h).sqrt();
    let constraints = vec![
        Constraint::Cone {
            apex,
            axis,
            cos: h / slant,
            sin: r / slant,
        },
        Constraint::Plane {
            n: [0.0, -1.0, 0.0],
            d: hy,
        },
    ];
    let patches = vec![
        Patch::Disk {
            c: [0.0, -hy, 0.0],
            n: axis,
            r,
        },
        Patch::ConeSide { apex, axis, h, r },
    ];
    let extremes = vec![apex, [r, -hy, 0.0], [-r, -hy, 0.0], [0.0, -hy, r], [0.0, -hy, -r]];
    (constraints, patches, extremes)
}

/// One plane constraint per distinct face plane of a polyhedron's triangles.
fn planes_of(patches: &[Patch]) -> Vec<Constraint> {
    let mut planes: Vec<Constraint> = Vec::new();
    for p in patches {
        if let Patch::Triangle { a, b, c } = *p {
            let n = normalize(cross(sub(b, a), sub(c, a)));
            let d = dot(n, a);
            let seen = planes.iter().any(|q| {
                matches!(q, Constraint::Plane { n: m, d: e }
                if dot(*m, n) > 1.0 - 1e-6 && (e - d).abs() < 1e-6)
            });
            if !seen {
                planes.push(Constraint::Plane { n, d });
            }
        }
    }
    planes
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn placed(kind: ObstacleKind, size: Vec3, u: [f32; 3]) -> Solid {
        Solid::new(ObstacleRecord {
            kind,
            centre: [0.5, 0.4, 0.6],
            size,
            rotation: uniform_rotation(u),
        })
    }

    #[test]
    fn surface_samples_lie_on_the_zero_set_with_outward_normals() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for kind in ObstacleKind::ALL {
            let size = if matches!(kind, ObstacleKind::HalfSphere) {
                [0.3, 0.15, 0.3]
            } else {
                [0.3, 0.2, 0.25]
            };
            let s = placed(kind, size, [0.3, 0.7, 0.2]);
            for (p, n) in s.sample_surface(2000, &mut rng) {
                assert!(
                    s.distance(p).abs() < 1e-4,
                    "{kind:?}: sample {p:?} at distance {}",
                    s.distance(p)
                );
                // A step along the normal leaves the solid, a step against it enters.
                assert!(
                    s.distance(add(p, scale(n, 1e-3))) > 0.0,
                    "{kind:?}: normal {n:?} at {p:?} points inward"
                );
                assert!((norm(n) - 1.0).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn areas_match_closed_forms() {
        use std::f32::consts::PI;
        let close = |a: f32, b: f32| (a - b).abs() < 1e-4 * b.max(1.0);
        let b = placed(ObstacleKind::Box, [0.1, 0.2, 0.3], [0.0; 3]);
        assert!(close(b.area(), 2.0 * (0.02 + 0.03 + 0.06)));
        let h = placed(ObstacleKind::HalfSphere, [0.4, 0.2, 0.4], [0.0; 3]);
        assert!(close(h.area(), 3.0 * PI * 0.04));
        let w = placed(ObstacleKind::HalfBox, [0.3, 0.4, 0.2], [0.0; 3]);
        assert!(close(w.area(), 0.3 * 0.4 + 0.3 * 0.2 + 0.4 * 0.2 + 0.5 * 0.2));
        let c = placed(ObstacleKind::Cone, [0.2, 0.3, 0.2], [0.0; 3]);
        assert!(close(c.area(), PI * 0.01 + PI * 0.1 * (0.09f32 + 0.01).sqrt()));
    }

    #[test]
    fn inside_distance_is_exact_for_a_box() {
        let b = placed(ObstacleKind::Box, [0.2, 0.4, 0.6], [0.0; 3]);
        // The centre is 0.1 from the nearest (x) faces.
        assert!((b.distance([0.5, 0.4, 0.6]) + 0.1).abs() < 1e-6);
        assert!(b.distance([0.5, 0.9, 0.6]) > 0.0);
    }

    #[test]
    fn the_wedge_is_half_the_box() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let w = placed(ObstacleKind::HalfBox, [0.3, 0.3, 0.3], [0.0; 3]);
        let b = placed(ObstacleKind::Box, [0.3, 0.3, 0.3], [0.0; 3]);
        let (mut in_w, mut in_b) = (0, 0);
        for _ in 0..20000 {
            let p: Vec3 = std::array::from_fn(|k| [0.5, 0.4, 0.6][k] + 0.3 * (rng.random::<f32>() - 0.5));
            in_w += (w.distance(p) < 0.0) as u32;
            in_b += (b.distance(p) < 0.0) as u32;
        }
        let ratio = in_w as f32 / in_b as f32;
        assert!((ratio - 0.5).abs() < 0.02, "wedge / box volume {ratio}");
    }
}
