//! Obstacle contact in a rollout (`obstacle_contact = "project"`): a predicted step that
//! enters an obstacle's inside is cut where it enters, and its part into the surface removed.
//!
//! Why: the network sees an obstacle only through the normals of the cells its surface crosses
//! (a band one cell thick), and a particle faster than a cell a frame can step over that band
//! into the obstacle; once inside, its input says nothing and it falls through to the floor
//! (data/medium's valid/3: sand that should rest on an obstacle). The solver itself moves a
//! particle that entered an obstacle back onto its surface and drops its inward velocity
//! (`project_out` in `hgbench_mpm.py`); this is that rule, on what a learned simulator knows of
//! the obstacle: its surface cells and the cells they close off (`NormalGrid::interior`).

use std::collections::HashSet;

use dataset::NormalGrid;
use dataset::normal_grid::dot;

use crate::features::History;

/// Moves each particle whose last step (x_prev -> x, x_prev = x - v) entered an inside cell
/// back to the last point of that step outside it, plus the rest of the step without its
/// component into the surface (slip: the tangential part is the network's), and makes the
/// newest velocity the step the particle then took, as the domain walls' projection does.
/// The surface's outward normal there is the last surface cell's on the way, turned to point
/// away from the entered cell (the paper's normals point toward their cell's centre, inward in
/// cells whose centre lies inside). A particle already inside before the step is left alone:
/// there is no outside point on its way to return it to. Returns how many particles it moved.
pub fn project_out_of_obstacles(history: &mut History, grid: &NormalGrid, inside: &HashSet<[i32; 3]>) -> usize {
    if inside.is_empty() {
        return 0;
    }
    let m = history.steps;
    let mut moved = 0;
    for (i, x) in history.positions.iter_mut().enumerate() {
        let v = history.velocities[i * m];
        let from: [f32; 3] = std::array::from_fn(|k| x[k] - v[k]);
        if let Some(to) = contact(from, v, grid, inside) {
            let taken: [f32; 3] = std::array::from_fn(|k| to[k] - from[k]);
            history.velocities[i * m] = taken;
            *x = to;
            moved += 1;
        }
    }
    moved
}

/// Where a step `v` from `from` ends under the contact rule, or `None` where it enters no
/// inside cell.
fn contact(from: [f32; 3], v: [f32; 3], grid: &NormalGrid, inside: &HashSet<[i32; 3]>) -> Option<[f32; 3]> {
    let e = entry(from, v, grid, inside)?;
    let h = grid.cell_size;
    let centre: [f32; 3] = std::array::from_fn(|d| (e.cell[d] as f32 + 0.5) * h);
    let away: [f32; 3] = std::array::from_fn(|d| e.free[d] - centre[d]);
    let normal = outward(e.surface, away, v);
    let into = dot(v, normal).min(0.0);
    let to: [f32; 3] = std::array::from_fn(|d| e.free[d] + e.rest * (v[d] - into * normal[d]));
    // A slanted or curved surface can still hold the slid point: then stop at the surface.
    Some(if inside.contains(&NormalGrid::cell_of(h, to)) {
        e.free
    } else {
        to
    })
}

/// Where a step first enters an obstacle's inside.
pub(crate) struct Entry {
    /// The step's last sample outside.
    pub free: [f32; 3],
    /// The inside cell it entered.
    pub cell: [i32; 3],
    /// The normal of the last surface cell on the way, if it met one.
    pub surface: Option<[f32; 3]>,
    /// The share of the step left from `free`.
    pub rest: f32,
}

/// The first entry of a step `v` from `from` into an inside cell, walked in samples at most half
/// a cell apart (a step of several cells cannot jump the surface band unseen); `None` where it
/// enters none or starts inside.
pub(crate) fn entry(from: [f32; 3], v: [f32; 3], grid: &NormalGrid, inside: &HashSet<[i32; 3]>) -> Option<Entry> {
    let h = grid.cell_size;
    let cell = |p: [f32; 3]| NormalGrid::cell_of(h, p);
    if inside.contains(&cell(from)) {
        return None;
    }
    let samples = ((dot(v, v).sqrt() / (0.5 * h)).ceil() as usize).max(1);
    let at = |k: usize| -> [f32; 3] { std::array::from_fn(|d| from[d] + v[d] * k as f32 / samples as f32) };
    let mut surface = grid.normal_of_cell(cell(from));
    for k in 1..=samples {
        let c = cell(at(k));
        if inside.contains(&c) {
            let rest = (samples - k + 1) as f32 / samples as f32;
            return Some(Entry {
                free: at(k - 1),
                cell: c,
                surface,
                rest,
            });
        }
        surface = grid.normal_of_cell(c).or(surface);
    }
    None
}

/// The unit outward normal at an entry: the surface cell's normal turned away from the entered
/// cell, or where the step met no surface cell (it cut a corner between two), the direction
/// from the entered cell back to the step, or against the step.
fn outward(surface: Option<[f32; 3]>, away: [f32; 3], v: [f32; 3]) -> [f32; 3] {
    if let Some(n) = surface {
        let sign = if dot(n, away) < 0.0 { -1.0 } else { 1.0 };
        return n.map(|c| sign * c);
    }
    let (a, b) = (dot(away, away).sqrt(), dot(v, v).sqrt());
    if a > 0.0 {
        away.map(|c| c / a)
    } else {
        v.map(|c| -c / b.max(f32::MIN_POSITIVE))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A closed box of surface cells 2..=6 on each axis (cell 0.1): the obstacle [0.2, 0.7)^3,
    /// its inside the 27 cells 3..=5, each surface cell's normal pointing out of its face.
    pub(crate) fn block() -> (NormalGrid, HashSet<[i32; 3]>) {
        let mut cells = Vec::new();
        let mut normals = Vec::new();
        for i in 2..=6 {
            for j in 2..=6 {
                for l in 2..=6 {
                    let c = [i, j, l];
                    if c.iter().any(|&x| x == 2 || x == 6) {
                        let n: [f32; 3] = std::array::from_fn(|k| match c[k] {
                            2 => -1.0,
                            6 => 1.0,
                            _ => 0.0,
                        });
                        let len = dot(n, n).sqrt();
                        cells.push(c);
                        normals.push(n.map(|x| x / len));
                    }
                }
            }
        }
        let grid = NormalGrid::from_cells(0.1, cells, normals);
        let inside = grid.interior([0.0; 3], [1.0; 3]).into_owned();
        (grid, inside)
    }

    fn one_particle(x: [f32; 3], v: [f32; 3]) -> History {
        History {
            positions: vec![x],
            velocities: vec![v, [0.0; 3]],
            steps: 2,
        }
    }

    /// Criterion: an obstacle is impenetrable. Sand falling on the block's top at 3 cells a
    /// frame (faster than the band is thick, so it can step over it) under gravity never ends a
    /// frame inside, comes to rest on the top (its height stops falling), and keeps its
    /// tangential velocity at the impact (slip).
    #[test]
    fn a_particle_falling_onto_an_obstacle_stops_on_it_and_slides_instead_of_passing_through() {
        let (grid, inside) = block();
        let mut h = one_particle([0.41, 1.0, 0.45], [0.002, -0.3, 0.0]);
        let gravity = -0.01;
        let mut heights = Vec::new();
        for _ in 0..40 {
            h.advance(&[[0.0, gravity, 0.0]]);
            project_out_of_obstacles(&mut h, &grid, &inside);
            let x = h.positions[0];
            assert!(!inside.contains(&NormalGrid::cell_of(0.1, x)), "entered at {x:?}");
            heights.push(x[1]);
        }
        let rest = heights[heights.len() - 1];
        assert!((0.6..0.7).contains(&rest), "rests in the top's band, not at {rest}");
        assert!(
            heights[30..].iter().all(|&y| (y - rest).abs() < 1e-6),
            "still sinking: {heights:?}"
        );
        // Its x velocity carried it along the top, 40 frames of 0.002.
        assert!(
            (h.positions[0][0] - (0.41 + 40.0 * 0.002)).abs() < 1e-4,
            "slid {:?}",
            h.positions[0]
        );
    }

    #[test]
    fn steps_that_enter_no_inside_cell_are_left_as_they_are() {
        let (grid, inside) = block();
        // Leaving the top, sliding along it in its band, and falling beside the block.
        for (x, v) in [
            ([0.45, 0.8, 0.45], [0.0, 0.1, 0.0]),
            ([0.45, 0.65, 0.45], [0.05, 0.0, 0.0]),
            ([0.1, 0.5, 0.1], [0.0, -0.3, 0.0]),
        ] {
            let mut h = one_particle(x, v);
            assert_eq!(project_out_of_obstacles(&mut h, &grid, &inside), 0);
            assert_eq!(h.positions[0], x);
            assert_eq!(h.velocities[0], v);
        }
    }

    /// A side hit: the step into the block's x = 0.2 face keeps its y and z motion and loses
    /// its x motion past the last outside point; the newest velocity is the step taken.
    #[test]
    fn a_step_into_a_side_face_loses_only_its_part_into_the_face() {
        let (grid, inside) = block();
        let (from, v) = ([0.05, 0.45, 0.45], [0.3, 0.02, 0.01]);
        let mut h = one_particle(std::array::from_fn(|k| from[k] + v[k]), v);
        assert_eq!(project_out_of_obstacles(&mut h, &grid, &inside), 1);
        let x = h.positions[0];
        assert!(x[0] < 0.3 && x[0] >= 0.2, "stopped in the face's band: {x:?}");
        assert!((x[1] - (from[1] + v[1])).abs() < 1e-6 && (x[2] - (from[2] + v[2])).abs() < 1e-6);
        let step: [f32; 3] = std::array::from_fn(|k| x[k] - from[k]);
        assert!(
            (0..3).all(|k| (h.velocities[0][k] - step[k]).abs() < 1e-6),
            "{:?} against {step:?}",
            h.velocities[0]
        );
    }
}
