use std::collections::HashMap;

/// The paper's sparse obstacle-normal grid (section 3): cells of size `cell_size` (the MPM dx)
/// that hold obstacle surface, each with the average outward normal of the surface inside it.
/// Stored as cell coordinates + normals; looked up through a hash of the integer cell
/// coordinates, so memory follows the obstacle surface, never the domain volume.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalGrid {
    pub cell_size: f32,
    /// Integer cell coordinates, sorted, so files are byte-identical for the same scene.
    pub cells: Vec<[i32; 3]>,
    /// Unit normals, one per cell.
    pub normals: Vec<[f32; 3]>,
    index: HashMap<[i32; 3], u32>,
}

impl NormalGrid {
    pub fn empty(cell_size: f32) -> Self {
        Self::from_cells(cell_size, Vec::new(), Vec::new())
    }

    pub fn from_cells(cell_size: f32, cells: Vec<[i32; 3]>, normals: Vec<[f32; 3]>) -> Self {
        assert_eq!(cells.len(), normals.len(), "one normal per cell");
        let index = cells.iter().enumerate().map(|(i, c)| (*c, i as u32)).collect();
        NormalGrid {
            cell_size,
            cells,
            normals,
            index,
        }
    }

    /// Builds the grid from surface samples (points with outward normals), by the paper's rule:
    /// each sample's normal is negated where it points away from the centre of its cell,
    /// the normals of a cell are summed, and the sum is normalised.
    pub fn from_surface_samples(cell_size: f32, points: &[[f32; 3]], normals: &[[f32; 3]]) -> Self {
        assert_eq!(points.len(), normals.len(), "one normal per sample");
        let mut sums: HashMap<[i32; 3], [f64; 3]> = HashMap::new();
        for (p, n) in points.iter().zip(normals) {
            let cell = Self::cell_of(cell_size, *p);
            let centre: [f32; 3] = std::array::from_fn(|k| (cell[k] as f32 + 0.5) * cell_size);
            let to_centre: [f32; 3] = std::array::from_fn(|k| centre[k] - p[k]);
            let sign = if dot(*n, to_centre) < 0.0 { -1.0 } else { 1.0 };
            let s = sums.entry(cell).or_insert([0.0; 3]);
            for k in 0..3 {
                s[k] += sign * n[k] as f64;
            }
        }
        let mut entries: Vec<([i32; 3], [f32; 3])> = sums
            .into_iter()
            .filter_map(|(cell, s)| {
                let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                // Opposite normals that cancel exactly carry no direction: leave the cell out.
                (len > 1e-9).then(|| (cell, std::array::from_fn(|k| (s[k] / len) as f32)))
            })
            .collect();
        entries.sort_by_key(|(c, _)| *c);
        let (cells, normals) = entries.into_iter().unzip();
        Self::from_cells(cell_size, cells, normals)
    }

    pub fn cell_of(cell_size: f32, p: [f32; 3]) -> [i32; 3] {
        std::array::from_fn(|k| (p[k] / cell_size).floor() as i32)
    }

    /// The normal of the cell holding `p`, or zero where that cell holds no obstacle surface.
    pub fn lookup(&self, p: [f32; 3]) -> [f32; 3] {
        self.index
            .get(&Self::cell_of(self.cell_size, p))
            .map_or([0.0; 3], |&i| self.normals[i as usize])
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_on_one_face_average_to_that_face_normal() {
        // A plane y = 0.3 crossing cells; samples with normal +y. Cell centres lie above or below
        // the plane, so the rule flips some normals toward the centre: each cell gets +y or -y.
        let h = 1.0 / 64.0;
        let mut pts = Vec::new();
        for i in 0..20 {
            for k in 0..20 {
                pts.push([0.2 + i as f32 * h / 4.0, 0.3, 0.2 + k as f32 * h / 4.0]);
            }
        }
        let nrm = vec![[0.0, 1.0, 0.0]; pts.len()];
        let grid = NormalGrid::from_surface_samples(h, &pts, &nrm);
        assert!(!grid.is_empty());
        for (cell, n) in grid.cells.iter().zip(&grid.normals) {
            let centre_y = (cell[1] as f32 + 0.5) * h;
            let expected = if centre_y >= 0.3 { 1.0 } else { -1.0 };
            assert_eq!(*n, [0.0, expected, 0.0], "cell {cell:?}");
        }
        assert_eq!(grid.lookup([0.21, 0.3, 0.21])[1].abs(), 1.0);
        assert_eq!(grid.lookup([0.9, 0.9, 0.9]), [0.0; 3]);
    }

    #[test]
    fn lookup_is_by_integer_cell_including_negative_coordinates() {
        let grid = NormalGrid::from_cells(0.5, vec![[-1, 0, 2]], vec![[1.0, 0.0, 0.0]]);
        assert_eq!(grid.lookup([-0.25, 0.1, 1.2]), [1.0, 0.0, 0.0]);
        assert_eq!(grid.lookup([0.25, 0.1, 1.2]), [0.0; 3]);
    }
}
