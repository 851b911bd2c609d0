//! Plants no document printed: golden values computed independently with Python, SciPy 1.17
//! and python-control 0.10 (NumPy 2.4), pasted here at full precision.
//!
//! How each was computed is stated above it: `scipy.linalg.expm` of the augmented `[[A, B], [0, 0]]`
//! for ZOH, `scipy.linalg.solve_continuous_are` / `solve_discrete_are` for the Riccati solutions,
//! `K = R⁻¹BᵀX` and `K = (R + BᵀXB)⁻¹BᵀXA` by `numpy.linalg.solve`, the Kalman gains
//! cross-checked with `control.dlqe` / `control.lqe`, and the fractional-delay integrals by
//! numerical quadrature (`scipy.integrate.quad_vec` of `expm(A s) B`) rather than by the
//! exponential method this crate uses.

use design::{
    DMatrix, Plant, discretize, discretize_with_delay, dlqi, dlqr, eigenvalues, kalman_continuous,
    kalman_discrete, lqi, lqr,
};
use plant::{CartParams, RotaryPhysical};

fn diag(values: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&design::DVector::from_column_slice(values))
}

fn scalar(x: f64) -> DMatrix<f64> {
    DMatrix::from_element(1, 1, x)
}

/// Assert each entry agrees to `relative` of the largest golden magnitude.
fn assert_close<'a>(
    what: &str,
    actual: impl IntoIterator<Item = &'a f64>,
    golden: &[f64],
    relative: f64,
) {
    let actual: Vec<f64> = actual.into_iter().copied().collect();
    assert_eq!(actual.len(), golden.len(), "{what}: length");
    let scale = golden
        .iter()
        .fold(0.0_f64, |m, v| m.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    for (i, (a, g)) in actual.iter().zip(golden).enumerate() {
        assert!(
            (a - g).abs() <= relative * scale,
            "{what}[{i}]: computed {a}, golden {g} (tolerance {relative:e} × {scale})"
        );
    }
}

/// Row-major entries of a matrix.
fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    m.transpose().iter().copied().collect()
}

fn cart_plant() -> Plant {
    Plant::cart(CartParams::default()).unwrap()
}

#[test]
fn cart_with_other_parameters() {
    // Cart l = 0.3 m, T = 0.02 s, K = 1, g = 9.81; Q = diag(1, 0, 1, 0), R = 1, Ts = 10 ms.
    // solve_continuous_are, expm, solve_discrete_are.
    let p = Plant::cart(CartParams {
        length_m: 0.3,
        servo_time_constant_s: 0.02,
        servo_gain: 1.0,
        gravity_m_s2: 9.81,
        ..CartParams::default()
    })
    .unwrap();
    let q = diag(&[1.0, 0.0, 1.0, 0.0]);
    let c = lqr(&p.a, &p.b, &q, &scalar(1.0)).unwrap();
    assert_close(
        "k",
        c.k.iter(),
        &[
            -1.0000000000000426,
            -2.379919128035912,
            -4.631187203604068,
            -0.7907704390678446,
        ],
        1e-10,
    );
    let eig: Vec<f64> = c.closed_loop_eigenvalues.iter().map(|v| v.re).collect();
    assert_close(
        "σ(A − Bk)",
        eig.iter(),
        &[
            -1.0058508453524322,
            -4.250470855765062,
            -7.667664111237777,
            -49.87513096382327,
        ],
        1e-10,
    );
    let d = discretize(&p, 0.01).unwrap();
    #[rustfmt::skip]
    let f = [
        1.0, 0.00786938680574733, 0.0, 0.0,
        0.0, 0.6065306597126334, 0.0, 0.0,
        0.0, 0.007104105613679326, 1.0016354455860663, 0.010005450891144383,
        0.0, 1.312369867840097, 0.3271782441404213, 1.0016354455860663,
    ];
    assert_close("F", row_major(&d.f).iter(), &f, 1e-14);
    assert_close(
        "G",
        d.g.iter(),
        &[
            0.0021306131942526686,
            0.39346934028736663,
            -0.007104105613679326,
            -1.312369867840097,
        ],
        1e-14,
    );
    let k = dlqr(&d.f, &d.g, &q, &scalar(1.0)).unwrap();
    assert_close(
        "k_discrete",
        k.k.iter(),
        &[
            -0.9380189634231115,
            -2.299173893397303,
            -4.469213302243701,
            -0.7641426601442138,
        ],
        1e-9,
    );
}

#[test]
fn rotary_physical_model() {
    // 001's formulas with its table's parameters (J_p measured, 1.7803e-4 kg·m²): numpy
    // evaluation of the same formulas, eigenvalues by numpy.linalg.eigvals, LQR by
    // solve_continuous_are with Q = diag(25, 25, 1, 1), R = 1.
    let p = Plant::rotary_physical(RotaryPhysical::default()).unwrap();
    #[rustfmt::skip]
    let a = [
        0.0, 0.0, 1.0, 0.0,
        0.0, 0.0, 0.0, 1.0,
        0.0, 289.59036317075714, -2.1697264124497755, 0.0,
        0.0, 171.95682919046698, -0.9139338717990076, 0.0,
    ];
    assert_close("A", row_major(&p.a).iter(), &a, 1e-14);
    assert_close(
        "B",
        p.b.iter(),
        &[0.0, 0.0, 65.07877661816963, 27.412533647240775],
        1e-14,
    );
    let eig: Vec<f64> = eigenvalues(&p.a).unwrap().iter().map(|v| v.re).collect();
    assert_close(
        "σ(A)",
        eig.iter(),
        &[
            12.401329840676388,
            0.0,
            -0.6270542359977063,
            -13.944002017128453,
        ],
        1e-12,
    );
    let c = lqr(&p.a, &p.b, &diag(&[25.0, 25.0, 1.0, 1.0]), &scalar(1.0)).unwrap();
    assert_close(
        "K",
        c.k.iter(),
        &[
            -5.000000000000026,
            70.15342553047324,
            -2.560260058580474,
            9.299749456002854,
        ],
        1e-10,
    );
    let mut eig = c.closed_loop_eigenvalues.clone();
    eig.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
    assert!((eig[0].re - -72.28743096830345).abs() < 1e-8);
    assert!((eig[2].re - -5.739411613102471).abs() < 1e-8);
    assert!((eig[2].im.abs() - 0.7497806199647619).abs() < 1e-8);
}

#[test]
fn cart_with_one_sample_input_delay() {
    // Cart at 10 ms with one whole sample of input delay (cyclic synchronous mode), state
    // [x; u[k−1]], Q = diag(1, 0, 1, 0, 0), R = 1: solve_discrete_are on the augmented pair.
    let d = discretize(&cart_plant(), 0.01).unwrap().with_input_delay(1);
    assert_eq!(d.n_states(), 5);
    let k = dlqr(&d.f, &d.g, &diag(&[1.0, 0.0, 1.0, 0.0, 0.0]), &scalar(1.0)).unwrap();
    assert_close(
        "k",
        k.k.iter(),
        &[
            -0.9285753398673596,
            -2.3927130341427474,
            -3.8947794762281043,
            -0.5728380778675173,
            0.14801794460524487,
        ],
        1e-9,
    );
    let mut magnitudes: Vec<f64> = k.closed_loop_eigenvalues.iter().map(|v| v.norm()).collect();
    magnitudes.sort_by(f64::total_cmp);
    assert!(magnitudes[0] < 1e-7);
    assert_close(
        "|σ|",
        magnitudes[1..].iter(),
        &[
            0.3682948941140325,
            0.9119190960692047,
            0.954014777319299,
            0.9899943134272431,
        ],
        1e-9,
    );
    assert!(k.residual < 1e-12, "residual {}", k.residual);
}

#[test]
fn rotary_with_two_sample_input_delay() {
    // Printed rotary model at 10 ms, two samples of delay (singular 6×6 F),
    // Q = diag(25, 25, 1, 1, 0, 0), R = 1: solve_discrete_are.
    let d = discretize(&Plant::rotary(), 0.01)
        .unwrap()
        .with_input_delay(2);
    let k = dlqr(
        &d.f,
        &d.g,
        &diag(&[25.0, 25.0, 1.0, 1.0, 0.0, 0.0]),
        &scalar(1.0),
    )
    .unwrap();
    assert_close(
        "k",
        k.k.iter(),
        &[
            -4.146983131134575,
            89.6698192065308,
            -2.41163569621237,
            11.635562031585152,
            0.40892346048024447,
            0.35814505732517715,
        ],
        1e-9,
    );
}

#[test]
fn fractional_input_delay_against_quadrature() {
    // Cart, Ts = 10 ms, delay 13 ms = one sample + τ = 3 ms: Γ₀ = ∫₀^{7 ms} e^{As}B ds and
    // Γ₁ = e^{A·7 ms}∫₀^{3 ms} e^{As}B ds by scipy.integrate.quad_vec.
    let d = discretize_with_delay(&cart_plant(), 0.01, 0.013).unwrap();
    assert_eq!(d.n_states(), 6);
    let gamma_1: Vec<f64> = d.f.view((0, 4), (4, 1)).iter().copied().collect();
    let gamma_0: Vec<f64> = d.f.view((0, 5), (4, 1)).iter().copied().collect();
    assert_close(
        "Γ₀",
        gamma_0.iter(),
        &[
            0.0019658530379140955,
            0.5034146962085906,
            -0.008738820675710957,
            -2.2383369248402376,
        ],
        1e-11,
    );
    assert_close(
        "Γ₁",
        gamma_1.iter(),
        &[
            0.0017129413738003279,
            0.1287058626199672,
            -0.007618072002414506,
            -0.5736485855536417,
        ],
        1e-11,
    );
}

#[test]
fn discrete_kalman_filter_for_the_cart() {
    // Cart at 10 ms, process noise through G with variance 0.01, Rn = diag(1e-8, 1e-6):
    // P from solve_discrete_are(Fᵀ, Cᵀ, G·0.01·Gᵀ, Rn), M = PCᵀ(CPCᵀ + Rn)⁻¹, L = FM;
    // L agrees with control.dlqe to 1e-14.
    let d = discretize(&cart_plant(), 0.01).unwrap();
    let kf = kalman_discrete(&d.f, Some(&d.g), &d.c, &scalar(0.01), &diag(&[1e-8, 1e-6])).unwrap();
    #[rustfmt::skip]
    let l = [
        1.501687760423945, -0.061350017151805665,
        39.74470730435184, -1.7518709917675204,
        -6.144452365068323, 0.3970884394733563,
        -176.25842468538016, 8.68026624927368,
    ];
    #[rustfmt::skip]
    let m = [
        0.8187616770390322, -0.0312479362422191,
        108.03731564284308, -4.762079082726176,
        -3.1247936242219008, 0.2551450363149064,
        -477.6527292633619, 21.9120539032015,
    ];
    assert_close("L", row_major(&kf.l).iter(), &l, 1e-9);
    assert_close("M", row_major(&kf.m).iter(), &m, 1e-9);
    assert!(kf.residual < 1e-10, "residual {}", kf.residual);
    assert!(kf.observer_eigenvalues.iter().all(|v| v.norm() < 1.0));
}

#[test]
fn continuous_kalman_filter_for_the_rotary_pendulum() {
    // Printed rotary model, Qn = diag(0, 0, 1, 1) on the states, Rn = 1e-4·I:
    // solve_continuous_are(Aᵀ, Cᵀ, Qn, Rn), L = PCᵀRn⁻¹; agrees with control.lqe.
    let p = Plant::rotary();
    let kf = kalman_continuous(
        &p.a,
        None,
        &p.c,
        &diag(&[0.0, 0.0, 1.0, 1.0]),
        &diag(&[1e-4, 1e-4]),
    )
    .unwrap();
    #[rustfmt::skip]
    let l = [
        14.8212740645557, 3.5160267634785782,
        3.5160267634785782, 20.153539842557905,
        116.01630454908418, 96.84723251604586,
        26.12514922904695, 209.26380619352565,
    ];
    assert_close("L", row_major(&kf.l).iter(), &l, 1e-10);
    assert!(kf.observer_eigenvalues.iter().all(|v| v.re < 0.0));
}

#[test]
fn lqi_on_cart_position() {
    // Integral of (r − x) appended as a fifth state, Q = diag(1, 0, 1, 0, 1), R = 1.
    // Continuous: ż = r − x, solve_continuous_are. Discrete (10 ms): z⁺ = z + Ts(r − x),
    // solve_discrete_are.
    let p = cart_plant();
    let c_int = p.c.rows(0, 1).into_owned();
    let q = diag(&[1.0, 0.0, 1.0, 0.0, 1.0]);
    let c = lqi(&p.a, &p.b, &c_int, &q, &scalar(1.0)).unwrap();
    assert_close(
        "k (LQI)",
        c.k.iter(),
        &[
            -2.056632843133934,
            -2.6148693257285425,
            -4.235749476609389,
            -0.6233523902984185,
            1.0000000000000162,
        ],
        1e-10,
    );
    let d = discretize(&p, 0.01).unwrap();
    let k = dlqi(&d.f, &d.g, &c_int, 0.01, &q, &scalar(1.0)).unwrap();
    assert_close(
        "k (DLQI)",
        k.k.iter(),
        &[
            -1.912138876283702,
            -2.503806747504809,
            -4.0493027100499575,
            -0.597027773778938,
            0.9251887080430484,
        ],
        1e-9,
    );
}

#[test]
fn stiff_cart_with_extreme_weights() {
    // T = 1 ms (A has −1000), Q = diag(1e4, 0, 1e-2, 0), R = 1e-2, Ts = 1 ms. SciPy's
    // solve_continuous_are / solve_discrete_are lose digits here (its DLQR k₁ is −696.0845287,
    // off by 6e-5), so the golden gains come from mpmath at 60 digits: F, G by mpmath.expm, then
    // Newton–Kleinman (continuous) and Hewer (discrete) iterations with exact Kronecker Lyapunov
    // solves, started from SciPy's gains and run to a 1e-40 change (pasted rounded to f64). Exactly, k₁ = −√(q₁/r) = −1000.
    let p = Plant::cart(CartParams {
        servo_time_constant_s: 0.001,
        ..CartParams::default()
    })
    .unwrap();
    let q = diag(&[1e4, 0.0, 1e-2, 0.0]);
    let c = lqr(&p.a, &p.b, &q, &scalar(1e-2)).unwrap();
    assert_close(
        "k",
        c.k.iter(),
        &[
            -1000.0,
            -305.6240537833463,
            -455.1683733733725,
            -68.93309615748391,
        ],
        1e-10,
    );
    let d = discretize(&p, 0.001).unwrap();
    let k = dlqr(&d.f, &d.g, &q, &scalar(1e-2)).unwrap();
    assert_close(
        "k_discrete",
        k.k.iter(),
        &[
            -696.0845862528357,
            -213.417905280899,
            -317.9611000606628,
            -48.15370474044728,
        ],
        1e-9,
    );
    assert!(
        c.residual < 1e-10 && k.residual < 1e-10,
        "{} {}",
        c.residual,
        k.residual
    );
}
