//! The linear models against the nonlinear plants they linearise: the `plant` crate's models,
//! differentiated numerically at upright and rest, give the design's A and B.

use plant::{CartParams, RotaryParams, RotaryPhysical, numerical_jacobian};

#[test]
fn cart_linearisation_is_the_design_model() {
    let p = CartParams::document_000();
    let (a, b) = numerical_jacobian(|s, u| p.derivative(s, u), &[0.0; 4], 0.0, 1e-6);
    let model = design::Plant::cart(p).expect("document 000");
    assert_eq!(model.a.shape(), (4, 4));
    assert_eq!(model.b.shape(), (4, 1));
    let close = |x: f64, y: f64| (x - y).abs() < 1e-6 * y.abs().max(1.0);
    for (i, row) in a.iter().enumerate() {
        for (j, entry) in row.iter().enumerate() {
            assert!(close(*entry, model.a[(i, j)]), "A[{i}][{j}]");
        }
        assert!(close(b[i], model.b[(i, 0)]), "B[{i}]");
    }
}

#[test]
fn rotary_linearisations_are_the_design_models() {
    // The design's `rotary` is the printed matrix: agreement to half a printed digit (0.0005 in
    // A's third column, 0.005 elsewhere).
    let printed = design::Plant::rotary();
    let p = RotaryParams::printed();
    let (a, b) = numerical_jacobian(|s, u| p.derivative(s, u), &[0.0; 4], 0.0, 1e-6);
    for (i, row) in a.iter().enumerate() {
        for (j, entry) in row.iter().enumerate() {
            let half_digit = if j == 2 { 0.0005 } else { 0.005 };
            let want = printed.a[(i, j)];
            assert!((entry - want).abs() < half_digit, "A[{i}][{j}] = {entry}");
        }
        assert!(
            (b[i] - printed.b[(i, 0)]).abs() < 0.005,
            "B[{i}] = {}",
            b[i]
        );
    }
    // Its `rotary_physical` and the plant's come from the same table: agreement to round-off.
    let physical = design::Plant::rotary_physical(RotaryPhysical::document_001())
        .expect("document 001's table");
    let p = RotaryParams::physical();
    let (a, b) = numerical_jacobian(|s, u| p.derivative(s, u), &[0.0; 4], 0.0, 1e-6);
    let close = |x: f64, y: f64| (x - y).abs() < 1e-6 * y.abs().max(1.0);
    for (i, row) in a.iter().enumerate() {
        for (j, entry) in row.iter().enumerate() {
            let want = physical.a[(i, j)];
            assert!(close(*entry, want), "A[{i}][{j}] = {entry} vs {want}");
        }
        assert!(close(b[i], physical.b[(i, 0)]), "B[{i}]");
    }
}
