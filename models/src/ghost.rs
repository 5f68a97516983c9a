//! GNS's way with obstacles: surface samples within a range of any simulated particle join the
//! graph as static particles. Exact, with cost following the occupied cells: surface points are
//! bucketed once per scene, and each frame a bucket is taken whole, dropped whole, or checked
//! point by point only where its bounds straddle the range.

use rayon::prelude::*;

use crate::neighbours::CellList;

pub struct GhostSelector {
    cell: f64,
    /// (bucket cell, indices of its surface points), sorted by cell.
    buckets: Vec<([i32; 3], Vec<u32>)>,
}

fn cell_of(p: [f32; 3], size: f64) -> [i32; 3] {
    p.map(|x| (x as f64 / size).floor() as i32)
}

fn centre_distance(a: [i32; 3], b: [i32; 3], size: f64) -> f64 {
    ((0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>()).sqrt() * size
}

impl GhostSelector {
    /// Buckets of size `cell` (the finest radius is a good choice).
    pub fn new(surface: &[[f32; 3]], cell: f64) -> GhostSelector {
        let mut map: std::collections::BTreeMap<[i32; 3], Vec<u32>> = Default::default();
        for (i, p) in surface.iter().enumerate() {
            map.entry(cell_of(*p, cell)).or_default().push(i as u32);
        }
        GhostSelector {
            cell,
            buckets: map.into_iter().collect(),
        }
    }

    /// Indices (ascending) of the surface points closer than `range` to some particle.
    pub fn select(&self, surface: &[[f32; 3]], particles: &[[f32; 3]], range: f32) -> Vec<u32> {
        if particles.is_empty() || self.buckets.is_empty() {
            return Vec::new();
        }
        let mut occupied: Vec<[i32; 3]> = particles.iter().map(|p| cell_of(*p, self.cell)).collect();
        occupied.sort_unstable();
        occupied.dedup();
        // Any two points of two cells are within centre distance +- the cell diagonal.
        let diagonal = self.cell * 3f64.sqrt();
        let range = range as f64;
        let near = CellList::new(particles, range);
        let mut chosen: Vec<u32> = self
            .buckets
            .par_iter()
            .flat_map_iter(|(bucket, points)| {
                let nearest = occupied
                    .iter()
                    .map(|c| centre_distance(*bucket, *c, self.cell))
                    .fold(f64::INFINITY, f64::min);
                let take: Vec<u32> = if nearest + diagonal < range {
                    points.clone()
                } else if nearest - diagonal >= range {
                    Vec::new()
                } else {
                    points
                        .iter()
                        .copied()
                        .filter(|&i| near.any_within(surface[i as usize], range as f32))
                        .collect()
                };
                take.into_iter()
            })
            .collect();
        chosen.sort_unstable();
        chosen
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ghosts_are_exactly_the_surface_points_in_range() {
        let surface: Vec<[f32; 3]> = (0..3000)
            .map(|i| {
                let h = |b: f32| ((i as f32 + 1.0) * b).fract();
                [h(0.754877), 0.2, h(0.569840)]
            })
            .collect();
        let particles: Vec<[f32; 3]> = (0..50).map(|i| [0.3 + 0.004 * i as f32, 0.3, 0.5]).collect();
        let range = 0.35;
        let got = GhostSelector::new(&surface, 0.035).select(&surface, &particles, range);
        let expected: Vec<u32> = (0..surface.len() as u32)
            .filter(|&i| {
                let q = surface[i as usize];
                particles
                    .iter()
                    .any(|p| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>() < range * range)
            })
            .collect();
        assert!(!expected.is_empty() && expected.len() < surface.len());
        assert_eq!(got, expected);
    }
}
