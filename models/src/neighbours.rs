//! Radius neighbour search by a cell list: points sorted by the integer cell of size `radius`
//! holding them, each query scanning its 27 surrounding cells. Cost follows the points only.

use rayon::prelude::*;

pub struct CellList<'a> {
    points: &'a [[f32; 3]],
    cell_size: f64,
    /// (cell, point index), sorted.
    sorted: Vec<([i32; 3], u32)>,
}

impl<'a> CellList<'a> {
    pub fn new(points: &'a [[f32; 3]], cell_size: f64) -> Self {
        let mut sorted: Vec<([i32; 3], u32)> = points
            .par_iter()
            .enumerate()
            .map(|(i, p)| (cell_of(*p, cell_size), i as u32))
            .collect();
        sorted.par_sort_unstable();
        CellList {
            points,
            cell_size,
            sorted,
        }
    }

    /// Calls `f(j)` for every point `j` with |points[j] - q| < r (r <= the cell size).
    pub fn for_each_within(&self, q: [f32; 3], r: f32, mut f: impl FnMut(u32)) {
        debug_assert!(r as f64 <= self.cell_size * (1.0 + 1e-6));
        let c = cell_of(q, self.cell_size);
        let r2 = r * r;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let key = [c[0] + dx, c[1] + dy, c[2] + dz];
                    let start = self.sorted.partition_point(|e| e.0 < key);
                    for &(k, j) in &self.sorted[start..] {
                        if k != key {
                            break;
                        }
                        let p = self.points[j as usize];
                        let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                        if d2 < r2 {
                            f(j);
                        }
                    }
                }
            }
        }
    }

    pub fn any_within(&self, q: [f32; 3], r: f32) -> bool {
        let mut found = false;
        self.for_each_within(q, r, |_| found = true);
        found
    }
}

fn cell_of(p: [f32; 3], size: f64) -> [i32; 3] {
    p.map(|x| (x as f64 / size).floor() as i32)
}

/// Directed edges (sender, receiver) between distinct points closer than `radius`, grouped by
/// receiver in increasing order.
pub fn radius_graph(points: &[[f32; 3]], radius: f32) -> (Vec<i64>, Vec<i64>) {
    let list = CellList::new(points, radius as f64);
    let per_receiver: Vec<Vec<i64>> = points
        .par_iter()
        .enumerate()
        .map(|(i, q)| {
            let mut senders = Vec::new();
            list.for_each_within(*q, radius, |j| {
                if j as usize != i {
                    senders.push(j as i64);
                }
            });
            senders.sort_unstable();
            senders
        })
        .collect();
    let mut senders = Vec::new();
    let mut receivers = Vec::new();
    for (i, s) in per_receiver.into_iter().enumerate() {
        receivers.extend(std::iter::repeat_n(i as i64, s.len()));
        senders.extend(s);
    }
    (senders, receivers)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radius_graph_equals_brute_force_including_negative_coordinates() {
        let pts: Vec<[f32; 3]> = (0..400)
            .map(|i| {
                let h = |b: f32| ((i as f32 + 1.0) * b).fract();
                [h(0.754877) * 0.3 - 0.15, h(0.569840) * 0.3, h(0.438202) * 0.3 + 5.0]
            })
            .collect();
        let r = 0.035;
        let (s, rcv) = radius_graph(&pts, r);
        let mut expected = Vec::new();
        for i in 0..pts.len() {
            for j in 0..pts.len() {
                let d2: f32 = (0..3).map(|k| (pts[i][k] - pts[j][k]).powi(2)).sum();
                if i != j && d2 < r * r {
                    expected.push((j as i64, i as i64));
                }
            }
        }
        let got: Vec<(i64, i64)> = s.into_iter().zip(rcv).collect();
        assert!(!expected.is_empty());
        assert_eq!(got, expected);
    }
}
