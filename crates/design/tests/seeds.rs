//! Every number of the two source documents, at the digits they print.
//!
//! 000: cart pendulum on a velocity servo (Czech paper); 001: rotary pendulum, Quanser QNET
//! (Chinese course report); `docs/sources.md` at the repository root describes both. Tolerances are half a unit of the last printed digit unless a
//! comment says otherwise.

use design::{Complex, DMatrix, Plant, ctrb, discretize, dlqr, eigenvalues, lqr, obsv, rank};
use plant::CartParams;

/// Assert `actual` rounds to `printed` at `decimals` decimals (half a unit of the last digit).
fn assert_printed(what: &str, actual: f64, printed: f64, decimals: i32) {
    let half_unit = 0.5 * 10f64.powi(-decimals) * (1.0 + 1e-9);
    assert!(
        (actual - printed).abs() <= half_unit,
        "{what}: computed {actual}, printed {printed} ({decimals} decimals)"
    );
}

fn assert_row<'a>(
    what: &str,
    actual: impl IntoIterator<Item = &'a f64>,
    printed: &[f64],
    decimals: i32,
) {
    let actual: Vec<f64> = actual.into_iter().copied().collect();
    assert_eq!(actual.len(), printed.len(), "{what}: length");
    for (i, (a, p)) in actual.iter().zip(printed).enumerate() {
        assert_printed(&format!("{what}[{i}]"), *a, *p, decimals);
    }
}

/// Match a computed spectrum against a printed one, each printed value used once.
fn assert_spectrum(what: &str, actual: &[Complex<f64>], printed: &[(f64, f64)], decimals: i32) {
    assert_eq!(actual.len(), printed.len(), "{what}: count");
    let mut unused: Vec<Complex<f64>> = actual.to_vec();
    for &(re, im) in printed {
        let half_unit = 0.5 * 10f64.powi(-decimals) * (1.0 + 1e-9);
        let position = unused
            .iter()
            .position(|v| (v.re - re).abs() <= half_unit && (v.im - im).abs() <= half_unit)
            .unwrap_or_else(|| panic!("{what}: printed {re} {im}i not among {unused:?}"));
        unused.remove(position);
    }
}

fn diag(values: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&design::DVector::from_column_slice(values))
}

fn one() -> DMatrix<f64> {
    DMatrix::identity(1, 1)
}

// ---------------------------------------------------------------- 000: cart pendulum

fn cart() -> Plant {
    Plant::cart(CartParams::default()).unwrap()
}

#[test]
fn cart_a_and_b_as_printed() {
    // 000 prints A and B to one decimal: 444.4 = 1/(lT), 43.6 = g/l.
    let p = cart();
    #[rustfmt::skip]
    let a = [
        0.0, 1.0, 0.0, 0.0,
        0.0, -100.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
        0.0, 444.4, 43.6, 0.0,
    ];
    for (i, v) in a.iter().enumerate() {
        assert_printed(
            &format!("A[{}, {}]", i / 4, i % 4),
            p.a[(i / 4, i % 4)],
            *v,
            1,
        );
    }
    assert_row("B", &p.b, &[0.0, 100.0, 0.0, -444.4], 1);
    assert_eq!(
        p.c,
        DMatrix::from_row_slice(2, 4, &[1., 0., 0., 0., 0., 0., 1., 0.])
    );
}

#[test]
fn cart_open_loop_eigenvalues() {
    // 000: {0, −100, +6.6, −6.6}; recomputed independently: ±6.603.
    let eig = eigenvalues(&cart().a).unwrap();
    assert_spectrum(
        "σ(A)",
        &eig,
        &[(0.0, 0.0), (-100.0, 0.0), (6.6, 0.0), (-6.6, 0.0)],
        1,
    );
    assert_spectrum(
        "σ(A)",
        &eig,
        &[(0.0, 0.0), (-100.0, 0.0), (6.603, 0.0), (-6.603, 0.0)],
        3,
    );
}

#[test]
fn cart_controllability_and_observability_rank_4() {
    let p = cart();
    assert_eq!(rank(&ctrb(&p.a, &p.b).unwrap()).unwrap().rank, 4);
    assert_eq!(rank(&obsv(&p.a, &p.c).unwrap()).unwrap().rank, 4);
    let d = discretize(&p, 0.01).unwrap();
    assert_eq!(rank(&ctrb(&d.f, &d.g).unwrap()).unwrap().rank, 4);
    assert_eq!(rank(&obsv(&d.f, &d.c).unwrap()).unwrap().rank, 4);
}

#[test]
fn cart_controllability_matrix_entries() {
    // 000's Q_R, first two rows and the readable entries of rows 3-4 (the printed
    // matrix is garbled in places): B, AB, A²B, A³B.
    let m = ctrb(&cart().a, &cart().b).unwrap();
    assert_row("Q_R row 1", m.row(0).iter(), &[0.0, 100.0, -1e4, 100e4], 1);
    assert_row("Q_R row 2", m.row(1).iter(), &[100.0, -1e4, 100e4, -1e8], 1);
    assert_printed("Q_R[4, 1]", m[(3, 0)], -444.4, 1);
}

#[test]
fn cart_continuous_lqr() {
    let p = cart();
    let design = lqr(&p.a, &p.b, &diag(&[1.0, 0.0, 1.0, 0.0]), &one()).unwrap();
    assert_row("k", &design.k, &[-1.0, -2.3253, -3.8086, -0.5566], 4);
    assert_spectrum(
        "σ(A − Bk)",
        &design.closed_loop_eigenvalues,
        &[
            (-1.0056, 0.0),
            (-99.8951, 0.0),
            (-9.2194, 0.0),
            (-4.7078, 0.0),
        ],
        4,
    );
    assert!(design.residual < 1e-12, "residual {}", design.residual);
}

#[test]
fn cart_closed_loop_matrix_as_printed() {
    // 000 prints A − Bk to one decimal (first column shows 100/-444.4: the printed k1 = −1).
    let p = cart();
    let design = lqr(&p.a, &p.b, &diag(&[1.0, 0.0, 1.0, 0.0]), &one()).unwrap();
    let ac = &p.a - &p.b * &design.k;
    assert_row(
        "A − Bk row 2",
        ac.row(1).iter(),
        &[100.0, 132.5, 380.9, 55.7],
        1,
    );
    assert_row(
        "A − Bk row 4",
        ac.row(3).iter(),
        &[-444.4, -589.0, -1649.1, -247.4],
        1,
    );
}

#[test]
fn cart_zoh_at_10_ms() {
    let d = discretize(&cart(), 0.01).unwrap();
    // 000 prints F with 4 decimals except 0.01 and 2.812 (and 1.002 in F[4,4], read as
    // 1.0022); check each at its own printed digits.
    let f_printed: [[(f64, i32); 4]; 4] = [
        [(1.0, 4), (0.0063, 4), (0.0, 4), (0.0, 4)],
        [(0.0, 4), (0.3679, 4), (0.0, 4), (0.0, 4)],
        [(0.0, 4), (0.0164, 4), (1.0022, 4), (0.01, 4)],
        [(0.0, 4), (2.812, 3), (0.4363, 4), (1.0022, 4)],
    ];
    for (r, row) in f_printed.iter().enumerate() {
        for (c, (value, decimals)) in row.iter().enumerate() {
            assert_printed(&format!("F[{r}, {c}]"), d.f[(r, c)], *value, *decimals);
        }
    }
    let g = [(0.0037, 4), (0.6321, 4), (-0.0164, 4), (-2.812, 3)];
    for (i, (value, decimals)) in g.iter().enumerate() {
        assert_printed(&format!("G[{i}]"), d.g[(i, 0)], *value, *decimals);
    }
    // Closed forms: F₂₂ = e^{−ts/T}, G₂ = K(1 − e^{−ts/T}).
    assert!((d.f[(1, 1)] - (-1.0_f64).exp()).abs() < 1e-15);
    assert!((d.g[(1, 0)] - (1.0 - (-1.0_f64).exp())).abs() < 1e-15);
}

#[test]
fn cart_discrete_controllability_matrix() {
    // 000's discrete Q_R (4 decimals; the first row reads 0.0037 0.0077 0.0091 0.0097).
    let d = discretize(&cart(), 0.01).unwrap();
    let m = ctrb(&d.f, &d.g).unwrap();
    assert_row(
        "Q_R row 1",
        m.row(0).iter(),
        &[0.0037, 0.0077, 0.0091, 0.0097],
        4,
    );
    assert_row(
        "Q_R row 2",
        m.row(1).iter(),
        &[0.6321, 0.2325, 0.0855, 0.0315],
        4,
    );
    assert_row(
        "Q_R row 3",
        m.row(2).iter(),
        &[-0.0164, -0.0342, -0.0409, -0.0438],
        4,
    );
    assert_printed("Q_R[4, 1]", m[(3, 0)], -2.812, 3);
    assert_printed("Q_R[4, 2]", m[(3, 1)], -1.0477, 4);
    assert_printed("Q_R[4, 3]", m[(3, 2)], -0.411, 3);
    assert_printed("Q_R[4, 4]", m[(3, 3)], -0.1892, 4);
}

#[test]
fn cart_discrete_observability_matrix() {
    // 000's discrete Q_P = [C; CF; CF²; CF³] (4 decimals; its last entry 0.302 is a typo for
    // 0.0302, the value F's 0.01 coupling implies).
    let d = discretize(&cart(), 0.01).unwrap();
    let m = obsv(&d.f, &d.c).unwrap();
    #[rustfmt::skip]
    let printed = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [1.0, 0.0063, 0.0, 0.0],
        [0.0, 0.0164, 1.0022, 0.01],
        [1.0, 0.0086, 0.0, 0.0],
        [0.0, 0.0506, 1.0087, 0.0201],
        [1.0, 0.0095, 0.0, 0.0],
        [0.0, 0.0915, 1.0197, 0.0302],
    ];
    for (r, row) in printed.iter().enumerate() {
        assert_row(&format!("Q_P row {}", r + 1), m.row(r).iter(), row, 4);
    }
}

#[test]
fn cart_dlqr_at_10_ms() {
    let d = discretize(&cart(), 0.01).unwrap();
    let design = dlqr(&d.f, &d.g, &diag(&[1.0, 0.0, 1.0, 0.0]), &one()).unwrap();
    assert_row("k", &design.k, &[-0.9286, -2.2354, -3.6533, -0.5351], 4);
    let mut magnitudes: Vec<f64> = design
        .closed_loop_eigenvalues
        .iter()
        .map(|v| v.norm())
        .collect();
    magnitudes.sort_by(f64::total_cmp);
    for (got, (printed, decimals)) in
        magnitudes
            .iter()
            .zip([(0.3683, 4), (0.9119, 4), (0.954, 3), (0.99, 2)])
    {
        assert_printed("|σ(F − Gk)|", *got, printed, decimals);
    }
    assert!(design.residual < 1e-12, "residual {}", design.residual);
}

// ---------------------------------------------------------------- 001: rotary pendulum

#[test]
fn rotary_open_loop_eigenvalues() {
    let eig = eigenvalues(&Plant::rotary().a).unwrap();
    assert_spectrum(
        "σ(A)",
        &eig,
        &[(0.0, 0.0), (9.0225, 0.0), (-9.2489, 0.0), (-0.3466, 0.0)],
        4,
    );
}

#[test]
fn rotary_controllability_matrix() {
    // 001's M. Its typos −9.849 and −9.8849 are read as −9.8499. The document
    // truncates some entries (570.4146 → 570.414, 611.8381 → 611.83) and rounds others
    // (−488.8650 → −488.87), so each entry must lie within one unit of its last printed digit.
    let p = Plant::rotary();
    let m = ctrb(&p.a, &p.b).unwrap();
    let printed: [[(f64, i32); 4]; 4] = [
        [(0.0, 4), (17.19, 2), (-9.8499, 4), (570.41, 2)],
        [(0.0, 4), (7.31, 2), (-4.1944, 4), (611.83, 2)],
        [(17.19, 2), (-9.8499, 4), (570.414, 3), (-650.90, 2)],
        [(7.31, 2), (-4.194, 3), (611.83, 2), (-488.87, 2)],
    ];
    for (r, row) in printed.iter().enumerate() {
        for (c, (value, decimals)) in row.iter().enumerate() {
            let unit = 10f64.powi(-decimals) * (1.0 + 1e-9);
            assert!(
                (m[(r, c)] - value).abs() <= unit,
                "M[{r}, {c}]: computed {}, printed {value}",
                m[(r, c)]
            );
        }
    }
    assert_eq!(rank(&m).unwrap().rank, 4);
}

#[test]
fn rotary_lqr() {
    let p = Plant::rotary();
    let design = lqr(&p.a, &p.b, &diag(&[25.0, 25.0, 1.0, 1.0]), &one()).unwrap();
    assert_row("K", &design.k, &[-5.0000, 86.7103, -2.7431, 11.5722], 4);
    assert_spectrum(
        "σ(A − BK)",
        &design.closed_loop_eigenvalues,
        &[
            (-20.3610, 0.0),
            (-6.9304, 0.0),
            (-5.3604, 1.4264),
            (-5.3604, -1.4264),
        ],
        4,
    );
    assert!(design.residual < 1e-12, "residual {}", design.residual);
}

#[test]
fn rotary_sensitivity_table() {
    // 001, section 4.4: Q = diag(q1, q2, 0, 0), R = 1 (its appendix code), all 8 rows.
    #[rustfmt::skip]
    let table: [(f64, f64, [f64; 4]); 8] = [
        (5.0, 150.0, [-2.2361, 52.8071, -1.2825, 6.5450]),
        (10.0, 100.0, [-3.1623, 58.8431, -1.6232, 7.4895]),
        (15.0, 50.0, [-3.8730, 63.1290, -1.8704, 8.1651]),
        (20.0, 25.0, [-4.4721, 67.0133, -2.0801, 8.7453]),
        (25.0, 20.0, [-5.0000, 70.6880, -2.2678, 9.2705]),
        (50.0, 15.0, [-7.0711, 84.8593, -2.9910, 11.2763]),
        (100.0, 10.0, [-10.0000, 104.0041, -3.9824, 13.9794]),
        (150.0, 5.0, [-12.2474, 118.1997, -4.7266, 15.9825]),
    ];
    let p = Plant::rotary();
    for (q1, q2, k) in table {
        let design = lqr(&p.a, &p.b, &diag(&[q1, q2, 0.0, 0.0]), &one()).unwrap();
        assert_row(&format!("K(q1 = {q1}, q2 = {q2})"), &design.k, &k, 4);
        // K1 = −√q1 exactly for this plant and weight structure.
        assert!((design.k[(0, 0)] + q1.sqrt()).abs() < 1e-9);
    }
}

#[test]
fn rotary_physical_does_not_match_printed_model() {
    // With the measured J_p, 001's own formulas give A[2,1] ≈ 289.6, not 77.26.
    let physical = Plant::rotary_physical(Default::default()).unwrap();
    assert_printed("A[2, 1]", physical.a[(2, 1)], 289.6, 1);
    assert!((physical.a[(2, 1)] - Plant::rotary().a[(2, 1)]).abs() > 100.0);
}
