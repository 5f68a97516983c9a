//! What LagrangeBench 0.2.0's neighbour list will ask of memory, estimated from the exported
//! trajectories, so that a check refuses before it runs instead of being killed in it.
//!
//! LagrangeBench 0.2.0 builds its graph with jax-md's cell list (`jax_sph.jax_md.partition`,
//! sparse format; its `neighbors.backend` setting is not passed on to it in that version). The
//! box is cut into `floor(extent / radius)` cells an axis; every cell holds `capacity =
//! floor(1.25 * the most particles in one cell)` slots; the candidate search broadcasts each
//! cell's slots against the slots of its 27 neighbouring cells as int32, so one list costs
//! `cells * capacity * 27 * capacity * 4` bytes, empty cells included. A rollout whose
//! particles crowd a cell more than the first frame did allocates a second list beside the
//! first. The densest cell of the true trajectories stands in for the rollout's.

use serde::Serialize;

/// jax-md's default capacity multiplier, which LagrangeBench keeps (`neighbors.multiplier`).
const CAPACITY_MULTIPLIER: f64 = 1.25;
/// A cell and its 26 neighbours in 3D.
const NEIGHBOURING_CELLS: u64 = 27;

/// The estimate written to the export's `metadata.json` as `neighbour_list`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeighbourListMemory {
    pub radius: f64,
    pub particles: usize,
    /// Neighbours within the radius, the particle itself included (LagrangeBench keeps self
    /// edges), averaged over the first frame of every trajectory.
    pub mean_neighbours: f64,
    pub cells: [usize; 3],
    /// The most particles in one cell over every trajectory's first frame, and over every frame.
    pub first_frame_occupancy: usize,
    pub worst_occupancy: usize,
    /// One list built for a first frame, and one for the densest frame.
    pub first_frame_bytes: u64,
    pub worst_bytes: u64,
    /// Both at once: a rollout that outgrows the first list holds the second beside it.
    pub peak_bytes: u64,
}

/// Cell counts over the trajectories of one export, accumulated frame by frame.
#[derive(Debug, Clone)]
pub struct CellOccupancy {
    radius: f64,
    origin: [f32; 3],
    cells: [usize; 3],
    cell_size: [f32; 3],
    counts: Vec<u32>,
    particles: usize,
    first_frame: usize,
    worst: usize,
    neighbours: f64,
    trajectories: usize,
}

impl CellOccupancy {
    /// A box from `lo` to `hi` (the export's `bounds`) cut into cells of at least `radius`.
    pub fn new(radius: f64, lo: [f32; 3], hi: [f32; 3]) -> CellOccupancy {
        let cells = std::array::from_fn(|k| ((f64::from(hi[k] - lo[k]) / radius).floor() as usize).max(1));
        let cell_size = std::array::from_fn(|k| (hi[k] - lo[k]) / cells[k] as f32);
        CellOccupancy {
            radius,
            origin: lo,
            cells,
            cell_size,
            counts: vec![0; cells.iter().product()],
            particles: 0,
            first_frame: 0,
            worst: 0,
            neighbours: 0.0,
            trajectories: 0,
        }
    }

    /// One trajectory, `frames` frames of `particles * 3` coordinates each.
    pub fn add_trajectory(&mut self, positions: &[f32], frames: usize, particles: usize) {
        let n = particles * 3;
        for t in 0..frames {
            let frame = &positions[t * n..(t + 1) * n];
            let most = self.densest_cell(frame);
            self.worst = self.worst.max(most);
            if t == 0 {
                self.first_frame = self.first_frame.max(most);
                self.neighbours += self.mean_neighbours(frame);
            }
        }
        self.particles = self.particles.max(particles);
        self.trajectories += 1;
    }

    pub fn estimate(&self) -> NeighbourListMemory {
        let cells: u64 = self.cells.iter().map(|&c| c as u64).product();
        let first_frame_bytes = list_bytes(cells, self.first_frame);
        let worst_bytes = list_bytes(cells, self.worst);
        NeighbourListMemory {
            radius: self.radius,
            particles: self.particles,
            mean_neighbours: self.neighbours / self.trajectories.max(1) as f64,
            cells: self.cells,
            first_frame_occupancy: self.first_frame,
            worst_occupancy: self.worst,
            first_frame_bytes,
            worst_bytes,
            peak_bytes: first_frame_bytes + worst_bytes,
        }
    }

    /// The cell of a point, clamped into the box as jax-md's cell hash keeps it.
    fn cell_of(&self, p: &[f32]) -> [usize; 3] {
        std::array::from_fn(|k| {
            let c = ((p[k] - self.origin[k]) / self.cell_size[k]).floor();
            (c.max(0.0) as usize).min(self.cells[k] - 1)
        })
    }

    fn index(&self, c: [usize; 3]) -> usize {
        (c[0] * self.cells[1] + c[1]) * self.cells[2] + c[2]
    }

    fn densest_cell(&mut self, frame: &[f32]) -> usize {
        self.counts.fill(0);
        let mut most = 0;
        for p in frame.chunks_exact(3) {
            let i = self.index(self.cell_of(p));
            self.counts[i] += 1;
            most = most.max(self.counts[i] as usize);
        }
        most
    }

    /// Mean count of particles within the radius of each particle, itself included: a search
    /// over each particle's 27 cells (cells are at least the radius wide).
    fn mean_neighbours(&self, frame: &[f32]) -> f64 {
        let points: Vec<&[f32]> = frame.chunks_exact(3).collect();
        let mut by_cell: Vec<Vec<usize>> = vec![Vec::new(); self.counts.len()];
        for (i, p) in points.iter().enumerate() {
            by_cell[self.index(self.cell_of(p))].push(i);
        }
        let r2 = (self.radius * self.radius) as f32;
        let mut pairs = 0usize;
        for p in &points {
            let c = self.cell_of(p);
            for d in neighbouring_offsets() {
                let Some(n) = self.shifted(c, d) else { continue };
                pairs += by_cell[self.index(n)]
                    .iter()
                    .filter(|&&j| (0..3).map(|k| (points[j][k] - p[k]).powi(2)).sum::<f32>() < r2)
                    .count();
            }
        }
        pairs as f64 / points.len().max(1) as f64
    }

    fn shifted(&self, c: [usize; 3], d: [isize; 3]) -> Option<[usize; 3]> {
        let mut out = [0; 3];
        for k in 0..3 {
            let v = c[k].checked_add_signed(d[k])?;
            if v >= self.cells[k] {
                return None;
            }
            out[k] = v;
        }
        Some(out)
    }
}

fn neighbouring_offsets() -> impl Iterator<Item = [isize; 3]> {
    (0..NEIGHBOURING_CELLS as isize).map(|i| [i / 9 - 1, (i / 3) % 3 - 1, i % 3 - 1])
}

/// One jax-md cell list's candidate buffer for a densest cell of `occupancy` particles.
pub fn list_bytes(cells: u64, occupancy: usize) -> u64 {
    let capacity = (occupancy as f64 * CAPACITY_MULTIPLIER).floor() as u64;
    cells * capacity * NEIGHBOURING_CELLS * capacity * 4
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_list_is_the_cells_times_the_capacity_squared() {
        // 66^3 cells and a densest cell of 14 (capacity 17): 8.36 GiB, as LagrangeBench 0.2.0's
        // allocation measured 8.85 GiB peak with jax and the data beside it (docs/dataset.md).
        assert_eq!(list_bytes(66 * 66 * 66, 14), 287_496 * 17 * 27 * 17 * 4);
    }

    #[test]
    fn a_lattice_counts_its_densest_cell_and_its_neighbours() {
        // A 4x4x4 lattice of spacing 0.1 from 0.04 in a unit box, radius 0.25: the first cell
        // of 0.25 holds 0.04, 0.14 and 0.24 an axis, 27 points.
        let mut points = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                for k in 0..4 {
                    points.extend([0.04 + 0.1 * i as f32, 0.04 + 0.1 * j as f32, 0.04 + 0.1 * k as f32]);
                }
            }
        }
        let mut occupancy = CellOccupancy::new(0.25, [0.0; 3], [1.0; 3]);
        occupancy.add_trajectory(&points, 1, 64);
        let e = occupancy.estimate();
        assert_eq!(e.cells, [4, 4, 4]);
        assert_eq!(e.first_frame_occupancy, 27);
        // Brute force: points within 0.25 of each other, self included.
        let p: Vec<&[f32]> = points.chunks_exact(3).collect();
        let within = p
            .iter()
            .flat_map(|a| p.iter().map(move |b| (a, b)))
            .filter(|(a, b)| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>() < 0.0625)
            .count();
        assert!((e.mean_neighbours - within as f64 / 64.0).abs() < 1e-12);
        assert_eq!(e.peak_bytes, 2 * list_bytes(64, 27));
    }

    #[test]
    fn the_densest_frame_sets_the_second_list() {
        let spread = [0.1, 0.1, 0.1, 0.9, 0.9, 0.9];
        let crowded = [0.1, 0.1, 0.1, 0.11, 0.1, 0.1];
        let mut occupancy = CellOccupancy::new(0.5, [0.0; 3], [1.0; 3]);
        occupancy.add_trajectory(&[spread, crowded].concat(), 2, 2);
        let e = occupancy.estimate();
        assert_eq!((e.first_frame_occupancy, e.worst_occupancy), (1, 2));
        assert_eq!(e.worst_bytes, list_bytes(8, 2));
    }
}
