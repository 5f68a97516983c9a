//! The paper's sparse hierarchical grid (section 3.2), built per frame from particle positions.
//!
//! The finest level holds the cells of size R whose centres have a non-zero trilinear weight
//! for some particle; each coarser level merges 2x2x2 cells of the one below. Cells are kept as
//! sorted integer coordinates and found by binary search, so the cost follows the particles and
//! occupied cells only, wherever the scene sits, and the order is deterministic.
//!
//! Cell coordinates are counted from the scene's lowest occupied finest cell (the anchor), and
//! the 2x2x2 merges follow those coordinates: moving a scene by whole finest cells moves the
//! anchor with it and leaves every level, edge and offset as it was.

use rayon::prelude::*;

/// One level of the hierarchy.
#[derive(Debug, Clone, PartialEq)]
pub struct GridLevel {
    pub spacing: f64,
    /// Integer cell coordinates, sorted.
    pub cells: Vec<[i32; 3]>,
    /// Directed edges between face-adjacent cells (up to 6 per cell), source -> destination.
    pub edge_src: Vec<i64>,
    pub edge_dst: Vec<i64>,
    /// (centre of destination - centre of source) / spacing: a unit axis vector, 3 per edge.
    pub edge_dir: Vec<f32>,
}

/// Links of level `l` to level `l + 1`: the parent of every cell of level `l`.
#[derive(Debug, Clone, PartialEq)]
pub struct LevelLinks {
    pub parent: Vec<i64>,
    /// (parent centre - child centre) / child spacing, 3 per child: each component is +-0.5.
    pub offset: Vec<f32>,
}

/// Particle <-> finest-cell pairs with their trilinear weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ParticleCellPairs {
    pub particle: Vec<i64>,
    pub cell: Vec<i64>,
    pub weight: Vec<f32>,
    /// (cell centre - particle) / R, 3 per pair; each component lies in (-1, 1).
    pub offset: Vec<f32>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct HierarchicalGrid {
    pub origin: [f64; 3],
    /// Absolute coordinates of the finest cell counted as (0, 0, 0): the per-axis minimum of
    /// the occupied cells.
    pub anchor: [i32; 3],
    pub levels: Vec<GridLevel>,
    /// `links[l]` joins level `l` to level `l + 1`.
    pub links: Vec<LevelLinks>,
    pub pairs: ParticleCellPairs,
}

impl HierarchicalGrid {
    /// Builds `levels` levels over `positions`, the finest of spacing `radius`, with cell
    /// centres at `origin + (c + 0.5) * spacing` for integer `c`.
    pub fn build(positions: &[[f32; 3]], radius: f64, levels: usize, origin: [f64; 3]) -> HierarchicalGrid {
        assert!(levels >= 1, "a hierarchy has at least one level");
        let candidates: Vec<([i32; 3], i64, f32, [f32; 3])> = positions
            .par_iter()
            .enumerate()
            .flat_map_iter(|(i, p)| trilinear_pairs(*p, radius, origin).map(move |(c, w, o)| (c, i as i64, w, o)))
            .collect();
        let anchor: [i32; 3] = std::array::from_fn(|k| candidates.iter().map(|c| c.0[k]).min().unwrap_or(0));
        let candidates: Vec<_> = candidates
            .into_iter()
            .map(|(c, i, w, o)| (std::array::from_fn(|k| c[k] - anchor[k]), i, w, o))
            .collect();
        let mut cells: Vec<[i32; 3]> = candidates.iter().map(|c| c.0).collect();
        cells.par_sort_unstable();
        cells.dedup();
        let cell: Vec<i64> = candidates
            .par_iter()
            .map(|c| find(&cells, c.0).expect("cell of a pair exists"))
            .collect();
        let pairs = ParticleCellPairs {
            particle: candidates.iter().map(|c| c.1).collect(),
            cell,
            weight: candidates.iter().map(|c| c.2).collect(),
            offset: candidates.iter().flat_map(|c| c.3).collect(),
        };

        let mut all = vec![level_with_edges(cells, radius)];
        let mut links = Vec::new();
        for _ in 1..levels {
            let fine = all.last().expect("finest level exists");
            let mut coarse: Vec<[i32; 3]> = fine.cells.iter().map(|c| c.map(|x| x.div_euclid(2))).collect();
            coarse.dedup(); // sorted input, merged children are often adjacent
            coarse.par_sort_unstable();
            coarse.dedup();
            let parent: Vec<i64> = fine
                .cells
                .par_iter()
                .map(|c| find(&coarse, c.map(|x| x.div_euclid(2))).expect("parent exists"))
                .collect();
            let offset = fine
                .cells
                .iter()
                .flat_map(|c| c.map(|x| (2 * x.div_euclid(2) - x) as f32 + 0.5))
                .collect();
            let spacing = fine.spacing * 2.0;
            links.push(LevelLinks { parent, offset });
            all.push(level_with_edges(coarse, spacing));
        }
        HierarchicalGrid {
            origin,
            anchor,
            levels: all,
            links,
            pairs,
        }
    }

    pub fn finest(&self) -> &GridLevel {
        &self.levels[0]
    }
}

/// The (cell, weight, offset) of the up-to-8 finest cells around `p` with a non-zero weight.
fn trilinear_pairs(p: [f32; 3], radius: f64, origin: [f64; 3]) -> impl Iterator<Item = ([i32; 3], f32, [f32; 3])> {
    // Work in f64: a scene far from the origin keeps its sub-cell position.
    let u: [f64; 3] = std::array::from_fn(|k| (p[k] as f64 - origin[k]) / radius - 0.5);
    let base: [f64; 3] = u.map(f64::floor);
    let frac: [f64; 3] = std::array::from_fn(|k| u[k] - base[k]);
    (0..8).filter_map(move |corner| {
        let bit = |k: usize| (corner >> k) & 1;
        let mut w = 1.0;
        for k in 0..3 {
            w *= if bit(k) == 1 { frac[k] } else { 1.0 - frac[k] };
        }
        (w > 0.0).then(|| {
            let cell = std::array::from_fn(|k| base[k] as i32 + bit(k));
            let offset = std::array::from_fn(|k| (bit(k) as f64 - frac[k]) as f32);
            (cell, w as f32, offset)
        })
    })
}

fn find(sorted: &[[i32; 3]], c: [i32; 3]) -> Option<i64> {
    sorted.binary_search(&c).ok().map(|i| i as i64)
}

const DIRECTIONS: [[i32; 3]; 6] = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]];

fn level_with_edges(cells: Vec<[i32; 3]>, spacing: f64) -> GridLevel {
    let edges: Vec<(i64, i64, [i32; 3])> = cells
        .par_iter()
        .enumerate()
        .flat_map_iter(|(i, c)| {
            let cells = &cells;
            DIRECTIONS
                .iter()
                .filter_map(move |d| find(cells, [c[0] + d[0], c[1] + d[1], c[2] + d[2]]).map(|j| (i as i64, j, *d)))
        })
        .collect();
    GridLevel {
        spacing,
        edge_src: edges.iter().map(|e| e.0).collect(),
        edge_dst: edges.iter().map(|e| e.1).collect(),
        edge_dir: edges.iter().flat_map(|e| e.2.map(|x| x as f32)).collect(),
        cells,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{BTreeSet, HashMap};

    fn cloud(n: usize, centre: [f32; 3], spread: f32) -> Vec<[f32; 3]> {
        // A deterministic low-discrepancy cloud (no rand dependency in unit tests).
        (0..n)
            .map(|i| {
                let h = |b: f32| ((i as f32 + 1.0) * b).fract() - 0.5;
                [
                    centre[0] + spread * h(0.754877),
                    centre[1] + spread * h(0.569840),
                    centre[2] + spread * h(0.438202),
                ]
            })
            .collect()
    }

    #[test]
    fn finest_level_holds_exactly_the_cells_with_nonzero_weight_and_weights_sum_to_one() {
        let r = 0.035;
        let pts = cloud(500, [0.5, 0.4, 0.6], 0.2);
        let grid = HierarchicalGrid::build(&pts, r, 4, [-0.01, 0.0, -0.02]);
        // Brute force: every cell centre within one spacing (per axis) of a particle.
        let mut expected = BTreeSet::new();
        for p in &pts {
            let lo: [i32; 3] = std::array::from_fn(|k| ((p[k] as f64 - grid.origin[k]) / r - 2.0).floor() as i32);
            for a in 0..4 {
                for b in 0..4 {
                    for c in 0..4 {
                        let cell = [lo[0] + a, lo[1] + b, lo[2] + c];
                        let w: f64 = (0..3)
                            .map(|k| {
                                let centre = grid.origin[k] + (cell[k] as f64 + 0.5) * r;
                                (1.0 - (p[k] as f64 - centre).abs() / r).max(0.0)
                            })
                            .product();
                        if w > 0.0 {
                            expected.insert(cell);
                        }
                    }
                }
            }
        }
        let absolute: Vec<[i32; 3]> = grid
            .finest()
            .cells
            .iter()
            .map(|c| std::array::from_fn(|k| c[k] + grid.anchor[k]))
            .collect();
        assert_eq!(absolute, expected.into_iter().collect::<Vec<_>>());
        let mut sums: HashMap<i64, f64> = HashMap::new();
        for (i, w) in grid.pairs.particle.iter().zip(&grid.pairs.weight) {
            *sums.entry(*i).or_default() += *w as f64;
        }
        assert_eq!(sums.len(), pts.len());
        assert!(
            sums.values().all(|s| (s - 1.0).abs() < 1e-5),
            "weights sum to 1 per particle"
        );
        // Offsets put the cell centre where the weight says: |offset| = 1 - weight per axis.
        for (k, &c) in grid.pairs.cell.iter().enumerate() {
            let cell: [i32; 3] = std::array::from_fn(|a| grid.finest().cells[c as usize][a] + grid.anchor[a]);
            let p = pts[grid.pairs.particle[k] as usize];
            for a in 0..3 {
                let centre = grid.origin[a] + (cell[a] as f64 + 0.5) * r;
                assert!(((centre - p[a] as f64) / r - grid.pairs.offset[3 * k + a] as f64).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn coarser_levels_merge_2x2x2_and_edges_join_face_neighbours() {
        let pts = cloud(300, [0.3, 0.3, 0.3], 0.25);
        let grid = HierarchicalGrid::build(&pts, 0.035, 4, [0.0; 3]);
        assert_eq!(grid.levels.len(), 4);
        for l in 0..3 {
            let (fine, coarse, link) = (&grid.levels[l], &grid.levels[l + 1], &grid.links[l]);
            assert!(coarse.cells.len() < fine.cells.len());
            assert!((coarse.spacing - 2.0 * fine.spacing).abs() < 1e-12);
            for (i, c) in fine.cells.iter().enumerate() {
                let parent = coarse.cells[link.parent[i] as usize];
                for k in 0..3 {
                    assert_eq!(parent[k], c[k].div_euclid(2));
                    // Parent centre - child centre, in child spacings.
                    let d = (parent[k] as f32 + 0.5) * 2.0 - (c[k] as f32 + 0.5);
                    assert_eq!(link.offset[3 * i + k], d);
                }
            }
        }
        for level in &grid.levels {
            let set: BTreeSet<(i64, i64)> = level
                .edge_src
                .iter()
                .copied()
                .zip(level.edge_dst.iter().copied())
                .collect();
            assert_eq!(set.len(), level.edge_src.len(), "no duplicate edges");
            for (e, (&s, &d)) in level.edge_src.iter().zip(&level.edge_dst).enumerate() {
                let (a, b) = (level.cells[s as usize], level.cells[d as usize]);
                let diff: Vec<i32> = (0..3).map(|k| b[k] - a[k]).collect();
                assert_eq!(diff.iter().map(|x| x.abs()).sum::<i32>(), 1, "face neighbours only");
                assert_eq!(
                    diff.iter().map(|&x| x as f32).collect::<Vec<_>>(),
                    level.edge_dir[3 * e..3 * e + 3]
                );
                assert!(set.contains(&(d, s)), "edges come in both directions");
            }
        }
    }

    #[test]
    fn a_scene_moved_by_whole_cells_builds_the_same_grid_with_a_moved_anchor() {
        let r = 0.035;
        let pts = cloud(200, [0.5, 0.5, 0.5], 0.1);
        let shift_cells = [1000, -2000, 30];
        let far: Vec<[f32; 3]> = pts
            .iter()
            .map(|p| std::array::from_fn(|k| (p[k] as f64 + shift_cells[k] as f64 * r) as f32))
            .collect();
        let (a, b) = (
            HierarchicalGrid::build(&pts, r, 4, [0.0; 3]),
            HierarchicalGrid::build(&far, r, 4, [0.0; 3]),
        );
        assert_eq!(b.anchor, std::array::from_fn(|k| a.anchor[k] + shift_cells[k]));
        assert_eq!(a.levels, b.levels, "levels, edges and parent links are the same");
        assert_eq!(a.links, b.links);
        assert_eq!(a.pairs.cell, b.pairs.cell);
        for (w, v) in a.pairs.weight.iter().zip(&b.pairs.weight) {
            assert!(
                (w - v).abs() < 2e-3,
                "{w} vs {v}: f32 positions far away keep ~1e-4 of a cell"
            );
        }
    }
}
