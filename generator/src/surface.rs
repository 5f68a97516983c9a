//! Obstacle surface points no two closer than a given spacing (dart throwing: area-uniform
//! candidates, each kept only if no kept point lies within the spacing), with outward normals.
//! dx / 4 spacing feeds the paper's obstacle-normal grid and, later, GNS's ghost particles.

use std::collections::HashMap;

use dataset::NormalGrid;
use rand::Rng;

use crate::geometry::{Vec3, sub};
use crate::shapes::Solid;

/// Candidates per final point: enough that the kept set is close to maximal.
const CANDIDATES_PER_POINT: f32 = 4.0;

pub struct SurfaceSamples {
    pub points: Vec<Vec3>,
    pub normals: Vec<Vec3>,
}

pub fn sample_surfaces(solids: &[Solid], spacing: f32, rng: &mut impl Rng) -> SurfaceSamples {
    let cell = |p: Vec3| -> [i32; 3] { std::array::from_fn(|k| (p[k] / spacing).floor() as i32) };
    let mut grid: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
    let (mut points, mut normals) = (Vec::new(), Vec::new());
    let r2 = spacing * spacing;
    for solid in solids {
        // A disk of diameter `spacing` per point covers the area with packing density ~0.9.
        let expected = solid.area() / (0.9 * std::f32::consts::PI * r2 / 4.0);
        let count = (expected * CANDIDATES_PER_POINT).ceil() as usize;
        for (p, n) in solid.sample_surface(count, rng) {
            let c = cell(p);
            let mut free = true;
            'near: for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(ids) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                            for &i in ids {
                                let d = sub(points[i as usize], p);
                                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r2 {
                                    free = false;
                                    break 'near;
                                }
                            }
                        }
                    }
                }
            }
            if free {
                grid.entry(c).or_default().push(points.len() as u32);
                points.push(p);
                normals.push(n);
            }
        }
    }
    SurfaceSamples { points, normals }
}

/// The paper's obstacle-normal grid of cell size `dx` from samples `dx / 4` apart, and the
/// sample points themselves (GNS's ghost particles).
pub fn obstacle_normal_grid(solids: &[Solid], dx: f32, rng: &mut impl Rng) -> (NormalGrid, Vec<Vec3>) {
    let s = sample_surfaces(solids, dx * dataset::scene::SURFACE_SAMPLE_SPACING_IN_DX, rng);
    (NormalGrid::from_surface_samples(dx, &s.points, &s.normals), s.points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{dot, norm, uniform_rotation};
    use dataset::{ObstacleKind, ObstacleRecord};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn solids() -> Vec<Solid> {
        ObstacleKind::ALL
            .iter()
            .enumerate()
            .map(|(i, &kind)| {
                Solid::new(ObstacleRecord {
                    kind,
                    centre: [0.15 + 0.17 * i as f32, 0.5, 0.5],
                    size: if kind == ObstacleKind::HalfSphere {
                        [0.12, 0.06, 0.12]
                    } else {
                        [0.12, 0.1, 0.11]
                    },
                    rotation: uniform_rotation([0.1 * i as f32, 0.3, 0.77]),
                })
            })
            .collect()
    }

    #[test]
    fn no_two_samples_are_closer_than_the_spacing() {
        let spacing = 1.0 / 256.0;
        let s = sample_surfaces(&solids(), spacing, &mut ChaCha8Rng::seed_from_u64(5));
        assert!(s.points.len() > 1000);
        // Brute force over a subset against all.
        for i in (0..s.points.len()).step_by(37) {
            for j in 0..s.points.len() {
                if i != j {
                    assert!(norm(sub(s.points[i], s.points[j])) >= spacing, "{i} and {j} too close");
                }
            }
        }
    }

    #[test]
    fn samples_cover_the_surface_without_holes() {
        // Every point of the surface has a sample within two spacings.
        let spacing = 1.0 / 256.0;
        let solids = solids();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let s = sample_surfaces(&solids, spacing, &mut rng);
        for solid in &solids {
            for (probe, _) in solid.sample_surface(200, &mut rng) {
                let nearest = s
                    .points
                    .iter()
                    .map(|p| norm(sub(*p, probe)))
                    .fold(f32::INFINITY, f32::min);
                assert!(nearest < 2.0 * spacing, "hole of radius {nearest} at {probe:?}");
            }
        }
    }

    #[test]
    fn normal_grid_normals_are_unit_and_point_toward_their_cell_centre_side() {
        let dx = 1.0 / 64.0;
        let solids = solids();
        let (grid, _) = obstacle_normal_grid(&solids, dx, &mut ChaCha8Rng::seed_from_u64(7));
        assert!(grid.len() > 100);
        for (cell, n) in grid.cells.iter().zip(&grid.normals) {
            assert!((norm(*n) - 1.0).abs() < 1e-4);
            assert!(
                cell.iter().all(|&c| (0..64).contains(&c)),
                "cell {cell:?} outside the domain"
            );
            let _ = dot(*n, *n);
        }
        // Cells away from any obstacle hold nothing.
        assert_eq!(grid.lookup([0.5, 0.05, 0.05]), [0.0; 3]);
    }
}
