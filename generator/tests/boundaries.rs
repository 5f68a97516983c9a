//! Boundary and material physics of the solver: each test states the law it checks and fails
//! when the law is broken, not only when a number moves. One simulated second of a few thousand
//! particles each; `harness bench physics` runs longer versions (generator::physics holds the
//! scenes). One process, one embedded Python: the driver serialises the tests on its solver.

use dataset::{Material, ObstacleKind};
use generator::physics::{
    DX, Floor, Heap, OBSTACLE_FLOOR_TOPS, dam_break_clumps, deepest_inside, drop_on_floor, left_on_incline,
    resting_offset, sand_collapse, snow_bounce, spin_change, water_at_rest,
};

fn heap(friction_angle: f64, width: f32, height: f32) -> Heap {
    sand_collapse(friction_angle, width, height, 1.0)
        .unwrap()
        .expect("the sand left no surface with a flank")
}

#[test]
fn sand_collapsing_on_the_floor_heaps_at_an_angle_that_grows_with_its_friction_angle() {
    // A low column (height / width 0.6) spreads until its flank stands at the angle of repose,
    // which for Drucker-Prager sand lies somewhat below the friction angle (this solver on a
    // rough obstacle floor: 23 degrees at 30; Taichi Elements: 24). On a frictionless floor the
    // column spreads into a layer two cells thick at any friction angle.
    let angles: Vec<f32> = [20.0, 30.0, 40.0].map(|phi| heap(phi, 0.24, 0.144).angle_deg).to_vec();
    eprintln!("flank angles at friction angles 20, 30, 40 degrees: {angles:?}");
    assert!(
        (20.0..=34.0).contains(&angles[1]),
        "flank at friction angle 30: {} degrees",
        angles[1]
    );
    assert!(
        angles[0] < angles[1] && angles[1] < angles[2],
        "flank angles at 20, 30, 40 degrees: {angles:?}"
    );
    // A tall column (height / width 1.5) flattens more but still leaves a heap: a final height
    // of the order of its initial half-width (Lube et al. 2004), far above a layer's 2 cells.
    let tall = heap(30.0, 0.16, 0.24);
    eprintln!("tall column: {tall:?}");
    assert!(
        tall.top > 0.25 * 0.16 && tall.angle_deg > 10.0,
        "the tall column left a layer: {tall:?}"
    );
}

#[test]
fn dropped_from_the_same_height_sand_spreads_less_than_water() {
    // Water has no shear strength and slips on the floor; sand stops where friction holds it.
    let (sand, water) = (
        drop_on_floor(Material::Sand, 1.0).unwrap(),
        drop_on_floor(Material::Water, 1.0).unwrap(),
    );
    eprintln!("dropped: sand {sand:?}, water {water:?}");
    assert!(
        sand.spread < 0.7 * water.spread,
        "sand spread {} against water's {}",
        sand.spread,
        water.spread
    );
}

#[test]
fn water_runs_off_a_15_degree_incline_while_sand_stays_on_it() {
    // Coulomb: a block stays on a slope while tan(slope) = 0.27 is below its friction
    // coefficient (sand's tan 30 = 0.58) and slides off otherwise (water slips: 0).
    let (water, sand) = (
        left_on_incline(Material::Water, 1.0).unwrap(),
        left_on_incline(Material::Sand, 1.0).unwrap(),
    );
    eprintln!(
        "still on the incline after 1 s: water {:.1}%, sand {:.1}%",
        100.0 * water,
        100.0 * sand
    );
    assert!(
        water <= 0.5,
        "{:.0}% of the water is still on the incline after 1 s",
        100.0 * water
    );
    assert!(
        sand >= 0.9,
        "only {:.0}% of the sand stayed on the incline",
        100.0 * sand
    );
}

#[test]
fn no_particle_rests_inside_any_obstacle_at_any_alignment_with_the_grid() {
    // The boundary is the obstacle's surface, not the first node layer inside it: after impact
    // and at rest no particle is deeper than a quarter cell, whichever way the surface sits
    // against the node lattice.
    for kind in ObstacleKind::ALL {
        for shift in [0.0, 0.25, 0.5] {
            let deepest = deepest_inside(kind, shift, 1.0).unwrap();
            eprintln!("{kind:?} shifted {shift} dx: deepest particle {deepest} dx inside");
            assert!(
                deepest <= 0.25,
                "{kind:?} shifted {shift} dx: a particle {deepest} dx inside"
            );
        }
    }
}

#[test]
fn water_at_rest_in_a_tank_is_level_keeps_its_volume_and_its_pressure_is_hydrostatic() {
    // Hydrostatics, over the 5 s of the longest scenes: the free surface stays level, the
    // pressure K (1 - J) grows with depth at rho g (a law the positions' projection cannot fake:
    // it reads the volume ratio J the solver tracks), and the volume (the particles' initial
    // volumes times J, MPM's own measure) stays the hydrostatic one, 1 - rho g h / (2 K) = 0.29%
    // under the initial, within 0.3% (the bound, the size of that compression). The
    // depth of the particles' surface is not asserted: particles rearrange within cells where
    // the grid cannot see them (-2.3% in 1 s, docs/solver-references.md, "The floor band").
    let rest = water_at_rest(5.0).unwrap();
    eprintln!("water at rest: {rest:?}");
    assert!(
        rest.surface_sd_cells < 0.5,
        "surface not level: standard deviation {} dx",
        rest.surface_sd_cells
    );
    let ratio = rest.pressure_gradient / rest.hydrostatic_gradient;
    assert!(
        (ratio - 1.0).abs() < 0.1,
        "pressure grows at {:.0} Pa/m against rho g = {:.0}",
        rest.pressure_gradient,
        rest.hydrostatic_gradient
    );
    assert!(
        rest.volume_change.abs() < 0.003,
        "volume {:+.2}% off hydrostatic rest ({rest:?})",
        100.0 * rest.volume_change
    );
}

#[test]
fn material_rests_on_the_domain_floor_where_it_rests_on_an_obstacle_floor() {
    // A floor is a floor: the domain's and an obstacle's are the same boundary of the same
    // continuum, so a dropped block's lowest layer comes to rest at the same height above
    // either, to within the half cell by which a grid band of nodes can reach past a surface
    // that does not lie on a node layer (OBSTACLE_BAND). Obstacles aligned with the node
    // lattice and off it by 0.6 cell.
    for material in Material::ALL {
        let domain = resting_offset(material, Floor::Domain, 1.0).unwrap();
        for top in OBSTACLE_FLOOR_TOPS {
            let obstacle = resting_offset(material, Floor::Obstacle { top }, 1.0).unwrap();
            eprintln!(
                "{material:?}: lowest layer {domain:.3} dx above the domain floor, {obstacle:.3} above an obstacle's at {:.1} dx",
                top / DX
            );
            assert!(
                (domain - obstacle).abs() <= 0.5,
                "{material:?} rests {domain:.2} dx above the domain floor, {obstacle:.2} above an obstacle's"
            );
        }
    }
}

#[test]
fn a_dam_break_leaves_no_tensile_clumps() {
    // Tensile instability: where the water is stretched (J > 1) its pressure pulls, and
    // particles pair up inside a cell, where the grid cannot see how they sit. Without a remedy
    // a 1 s dam break leaves ~12% of its particles with a neighbour within a quarter of the
    // initial spacing; a fluid should leave almost none (the solver's separation keeps water
    // pairs half a spacing apart).
    let clumps = dam_break_clumps(1.0).unwrap();
    assert!(
        clumps < 0.01,
        "{:.1}% of the water particles are clumped after a dam break",
        100.0 * clumps
    );
}

#[test]
fn a_spinning_block_in_free_flight_keeps_its_angular_momentum() {
    // APIC transfers conserve angular momentum, and so does a symmetric stress: a spinning
    // elastic block far from every boundary keeps it (within 1% over a second; PIC, which drops
    // the affine term, would lose it).
    let change = spin_change(1.0).unwrap();
    eprintln!("angular momentum: {change:.2e} relative change");
    assert!(change < 0.01, "angular momentum changed by {:.2}%", 100.0 * change);
}

#[test]
fn snow_dropped_on_the_floor_barely_rebounds_and_stays_compact() {
    // Snow's plasticity absorbs the impact: it rebounds with less than 0.2 of its impact speed
    // (an elastic block would return most of it) and stays a lump, not a splash.
    let b = snow_bounce(1.0).unwrap();
    eprintln!("snow: {b:?}");
    assert!(b.impact > 2.0, "the block never fell: {b:?}");
    assert!(
        b.rebound < 0.2 * b.impact,
        "rebound {} m/s after an impact at {} m/s",
        b.rebound,
        b.impact
    );
    assert!(b.spread < 1.5 * 0.08, "the snow spread to {} from 0.08", b.spread);
}
