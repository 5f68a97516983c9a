//! The solver against experiments no one here ran (issue 41): each test names its source and
//! takes its band from it.

use generator::dam_break::{EXPERIMENTS, experiments_spread, surge_front};

#[test]
fn a_collapsing_water_column_surges_as_martin_and_moyce_measured() {
    // Martin & Moyce 1952 (Fig. 3, n^2 = 2, two column sizes) and Koshizuka & Oka 1996 measured
    // the same surge; their points differ from one another by up to `spread` (8.6%: the
    // experiments' own scatter, computed from their data). The solver's front, at the dataset's
    // resolution and a column 6.4 cells wide, must lie on average within that scatter of each.
    let spread = experiments_spread();
    let front = surge_front(0.1, 64, 5.5).unwrap();
    for e in &EXPERIMENTS {
        let d = front.against(e);
        eprintln!(
            "{}: mean {:+.1}%, largest {:.1}% over {} points (experiments' scatter {:.1}%)",
            d.experiment,
            100.0 * d.mean,
            100.0 * d.max_abs,
            d.points,
            100.0 * spread
        );
        assert!(d.points >= 7, "{}: only {} points compared", d.experiment, d.points);
        assert!(
            d.mean.abs() <= spread,
            "{}: front {:+.1}% on average",
            d.experiment,
            100.0 * d.mean
        );
    }
}
