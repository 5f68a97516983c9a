use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::OnceLock;

/// The paper's sparse obstacle-normal grid (section 3): cells of size `cell_size` (the MPM dx)
/// that hold obstacle surface, each with the average outward normal of the surface inside it.
/// Stored as cell coordinates + normals; looked up through a hash of the integer cell
/// coordinates, so memory follows the obstacle surface, never the domain volume.
#[derive(Debug, Clone)]
pub struct NormalGrid {
    pub cell_size: f32,
    /// Integer cell coordinates, sorted, so files are byte-identical for the same scene.
    pub cells: Vec<[i32; 3]>,
    /// One normal per cell: unit on the surface's own cells; shorter with distance in a grid
    /// made by `reaching`.
    pub normals: Vec<[f32; 3]>,
    index: HashMap<[i32; 3], u32>,
    /// The grid `reaching` made for one reach, kept: a model asks for the same one every frame.
    reached: OnceLock<(u32, Box<NormalGrid>)>,
    /// `enclosed` of one box, kept: a rollout asks for the same one every frame.
    interior: OnceLock<Interior>,
}

/// A box (lo, hi) and the cells `enclosed` found in it.
type Interior = ([f32; 3], [f32; 3], HashSet<[i32; 3]>);

impl PartialEq for NormalGrid {
    fn eq(&self, other: &Self) -> bool {
        self.cell_size == other.cell_size && self.cells == other.cells && self.normals == other.normals
    }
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
            reached: OnceLock::new(),
            interior: OnceLock::new(),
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
        self.normal_of_cell(Self::cell_of(self.cell_size, p))
            .unwrap_or([0.0; 3])
    }

    /// The normal of `cell`, or `None` where it holds no obstacle surface.
    pub fn normal_of_cell(&self, cell: [i32; 3]) -> Option<[f32; 3]> {
        self.index.get(&cell).map(|&i| self.normals[i as usize])
    }

    /// The grid as a particle up to `reach` cells from the surface sees it (0: this grid, the
    /// paper's). Why: the paper's normal sits only in the cells the surface crosses, one cell
    /// thick, while a particle falling faster than a cell a frame (0.94 m/s at dx = 1/64 and
    /// 1/60 s frames) can pass from a cell above that band to one inside the obstacle between two
    /// frames, and nowhere on the way does its input say an obstacle is there. Each cell within
    /// `reach` cells (centre to centre) of surface cells, outside the band, gets the normalised
    /// sum of their normals, each turned toward it (the paper's rule, with that cell's centre)
    /// and weighted by 1 - d / (reach + 1), scaled to 1 - d_min / (reach + 1): it points from the
    /// surface to the cell and shortens with distance. The band's own cells keep their normals.
    pub fn reaching(&self, reach: u32) -> std::borrow::Cow<'_, NormalGrid> {
        if reach == 0 {
            return std::borrow::Cow::Borrowed(self);
        }
        let (kept, grid) = self.reached.get_or_init(|| (reach, Box::new(self.dilated(reach))));
        if *kept == reach {
            std::borrow::Cow::Borrowed(grid)
        } else {
            std::borrow::Cow::Owned(self.dilated(reach))
        }
    }

    fn dilated(&self, reach: u32) -> NormalGrid {
        let k = reach as i32;
        let scale = |d: f32| 1.0 - d / (reach as f32 + 1.0);
        // Per reached cell: the weighted sum of turned normals and the nearest surface cell.
        let mut sums: HashMap<[i32; 3], ([f32; 3], f32)> = HashMap::new();
        for (cell, n) in self.cells.iter().zip(&self.normals) {
            for dx in -k..=k {
                for dy in -k..=k {
                    for dz in -k..=k {
                        let o = [dx, dy, dz];
                        let d = ((dx * dx + dy * dy + dz * dz) as f32).sqrt();
                        let target = [cell[0] + dx, cell[1] + dy, cell[2] + dz];
                        if d > reach as f32 || self.index.contains_key(&target) {
                            continue;
                        }
                        let toward = o.map(|c| c as f32);
                        let sign = if dot(*n, toward) < 0.0 { -1.0 } else { 1.0 };
                        let (sum, nearest) = sums.entry(target).or_insert(([0.0; 3], f32::INFINITY));
                        for a in 0..3 {
                            sum[a] += sign * scale(d) * n[a];
                        }
                        *nearest = nearest.min(d);
                    }
                }
            }
        }
        let mut entries: Vec<([i32; 3], [f32; 3])> =
            self.cells.iter().copied().zip(self.normals.iter().copied()).collect();
        entries.extend(sums.into_iter().filter_map(|(cell, (sum, nearest))| {
            let len = dot(sum, sum).sqrt();
            // Opposite surfaces an equal distance away cancel: no direction to give.
            (len > 1e-6).then(|| (cell, sum.map(|c| c / len * scale(nearest))))
        }));
        entries.sort_by_key(|(c, _)| *c);
        let (cells, normals) = entries.into_iter().unzip();
        Self::from_cells(self.cell_size, cells, normals)
    }

    /// The cells of the box [`lo`, `hi`) that no path of face-adjacent cells free of surface
    /// cells joins to the box's faces: the obstacles' insides, for a surface that closes.
    /// The domain is a box of whole cells (the generator's), so this walks its cells once.
    pub fn enclosed(&self, lo: [f32; 3], hi: [f32; 3]) -> HashSet<[i32; 3]> {
        let first = Self::cell_of(self.cell_size, lo);
        let end: [i32; 3] = std::array::from_fn(|k| (hi[k] / self.cell_size).ceil() as i32);
        let size: [usize; 3] = std::array::from_fn(|k| (end[k] - first[k]).max(0) as usize);
        let at = |c: [usize; 3]| (c[0] * size[1] + c[1]) * size[2] + c[2];
        let cell = |c: [usize; 3]| std::array::from_fn(|k| first[k] + c[k] as i32);
        let all =
            || (0..size[0]).flat_map(move |i| (0..size[1]).flat_map(move |j| (0..size[2]).map(move |l| [i, j, l])));
        let mut outside = vec![false; size.iter().product()];
        let mut queue = VecDeque::new();
        let visit = |c: [usize; 3], outside: &mut Vec<bool>, queue: &mut VecDeque<[usize; 3]>| {
            if !outside[at(c)] && !self.index.contains_key(&cell(c)) {
                outside[at(c)] = true;
                queue.push_back(c);
            }
        };
        for c in all().filter(|c| (0..3).any(|k| c[k] == 0 || c[k] + 1 == size[k])) {
            visit(c, &mut outside, &mut queue);
        }
        while let Some(c) = queue.pop_front() {
            for k in 0..3 {
                for next in [c[k].checked_sub(1), Some(c[k] + 1).filter(|&n| n < size[k])]
                    .into_iter()
                    .flatten()
                {
                    let mut c = c;
                    c[k] = next;
                    visit(c, &mut outside, &mut queue);
                }
            }
        }
        all()
            .filter(|&c| !outside[at(c)] && !self.index.contains_key(&cell(c)))
            .map(cell)
            .collect()
    }

    /// `enclosed(lo, hi)`, made once for the first box asked and kept (a scene's domain box
    /// does not change); another box is computed afresh.
    pub fn interior(&self, lo: [f32; 3], hi: [f32; 3]) -> std::borrow::Cow<'_, HashSet<[i32; 3]>> {
        let (l, h, cells) = self.interior.get_or_init(|| (lo, hi, self.enclosed(lo, hi)));
        if (*l, *h) == (lo, hi) {
            std::borrow::Cow::Borrowed(cells)
        } else {
            std::borrow::Cow::Owned(self.enclosed(lo, hi))
        }
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }
}

/// The dot product of two 3-vectors (the normals' and their users').
pub fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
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

    /// A floor-like surface: the cells of the plane j = 10 with normal +y.
    fn plane(reach_test_size: i32) -> NormalGrid {
        let mut cells = Vec::new();
        for i in 0..reach_test_size {
            for l in 0..reach_test_size {
                cells.push([i, 10, l]);
            }
        }
        let normals = vec![[0.0, 1.0, 0.0]; cells.len()];
        NormalGrid::from_cells(0.5, cells, normals)
    }

    /// A particle falling at 2 cells a frame toward a surface must see it a frame before it
    /// could cross it: with reach 2 the two cells on either side of the band see the band's
    /// normal turned toward them, at 2/3 and 1/3 of its length, and the third does not.
    #[test]
    fn a_reach_shows_the_surface_normal_turned_toward_and_shortening_with_distance() {
        let grid = plane(20);
        let reached = grid.reaching(2);
        let at = |j: i32| reached.lookup([5.25, j as f32 * 0.5 + 0.25, 5.25]);
        let close = |a: [f32; 3], b: [f32; 3]| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-6);
        assert_eq!(at(10), [0.0, 1.0, 0.0], "the band keeps its own normal");
        assert!(close(at(11), [0.0, 2.0 / 3.0, 0.0]), "{:?}", at(11));
        assert!(close(at(12), [0.0, 1.0 / 3.0, 0.0]), "{:?}", at(12));
        assert_eq!(at(13), [0.0; 3], "beyond the reach");
        assert!(
            close(at(9), [0.0, -2.0 / 3.0, 0.0]),
            "below the band it points down: {:?}",
            at(9)
        );
        assert!(close(at(8), [0.0, -1.0 / 3.0, 0.0]), "{:?}", at(8));
        assert_eq!(*grid.reaching(0), grid, "reach 0 is the paper's grid");
        assert_eq!(*grid.reaching(2), *reached, "the kept grid is the one made");
        assert_eq!(*grid.reaching(1), grid.dilated(1), "another reach is made anew");
    }

    /// A closed box of surface cells encloses its inside; one missing cell opens it.
    #[test]
    fn enclosed_cells_are_the_inside_of_a_closed_surface_only() {
        let shell = |hole: bool| {
            let mut cells = Vec::new();
            for i in 2..=6 {
                for j in 2..=6 {
                    for l in 2..=6 {
                        let on_face = [i, j, l].iter().any(|&c| c == 2 || c == 6);
                        if on_face && !(hole && [i, j, l] == [4, 6, 4]) {
                            cells.push([i, j, l]);
                        }
                    }
                }
            }
            let normals = vec![[0.0, 1.0, 0.0]; cells.len()];
            NormalGrid::from_cells(0.1, cells, normals)
        };
        let inside = shell(false).enclosed([0.0; 3], [1.0; 3]);
        assert_eq!(inside.len(), 27);
        assert!(inside.contains(&[3, 3, 3]) && inside.contains(&[5, 5, 5]) && !inside.contains(&[2, 4, 4]));
        assert!(
            shell(true).enclosed([0.0; 3], [1.0; 3]).is_empty(),
            "a hole lets the outside in"
        );
        assert!(
            plane(20).enclosed([0.0; 3], [10.0; 3]).is_empty(),
            "a floor across the box encloses nothing"
        );
    }
}
