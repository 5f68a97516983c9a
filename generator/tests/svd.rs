//! The solver's own 3x3 SVD (`python/hgbench_svd.py`, in place of `ti.svd`, for speed): exact
//! on every kind of deformation gradient the MPM can meet, including the degenerate ones.

use generator::driver::svd_accuracy;

#[test]
fn the_svd_reconstructs_f_with_rotations_and_sorted_values_on_every_kind_of_f() {
    let cases = svd_accuracy(20_000).unwrap();
    assert_eq!(
        cases.len(),
        7,
        "cases: {:?}",
        cases.iter().map(|(n, _)| n).collect::<Vec<_>>()
    );
    for (name, e) in &cases {
        // f32 resolution, a few ulps of |F|; ti.svd's own worst was 2e-6 in bench_svd.py.
        assert!(e.reconstruction < 5e-6, "{name}: |USV^T - F| {:e}", e.reconstruction);
        assert!(
            e.orthogonality < 5e-6,
            "{name}: U or V not orthonormal by {:e}",
            e.orthogonality
        );
        assert!(
            e.determinant < 5e-6,
            "{name}: det U or det V off 1 by {:e}",
            e.determinant
        );
        assert!(
            e.unsorted < 5e-6,
            "{name}: singular values out of order by {:e}",
            e.unsorted
        );
    }
}
