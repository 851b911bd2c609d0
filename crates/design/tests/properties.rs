//! Properties over randomised well-posed plants: every Riccati solution has a relative
//! residual below 1e-9 and stabilises its closed loop, including singular (delay-augmented)
//! state matrices; ZOH composes over time like the exponential it is.

use design::{DMatrix, Plant, care, dare, discretize, dlqr, eigenvalues, kalman_discrete, lqr};
use proptest::prelude::*;

/// A matrix of the given shape with entries in [-scale, scale].
fn matrix(rows: usize, cols: usize, scale: f64) -> impl Strategy<Value = DMatrix<f64>> {
    prop::collection::vec(-scale..scale, rows * cols)
        .prop_map(move |v| DMatrix::from_row_slice(rows, cols, &v))
}

/// `LLᵀ + floor·I`: symmetric positive (semi)definite.
fn weight(size: usize, floor: f64) -> impl Strategy<Value = DMatrix<f64>> {
    matrix(size, size, 1.0)
        .prop_map(move |l| &l * l.transpose() + DMatrix::identity(size, size) * floor)
}

/// (A, B, Q, R) with n ≤ 6 states and m ≤ 3 inputs; Q ≻ 0 keeps every mode weighted.
fn lq_problem() -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)> {
    (1usize..=6, 1usize..=3).prop_flat_map(|(n, m)| {
        (
            matrix(n, n, 3.0),
            matrix(n, m, 2.0),
            weight(n, 0.1),
            weight(m, 0.1),
        )
    })
}

/// Reject the rare draws that are (nearly) uncontrollable: not "well-posed".
fn well_posed(a: &DMatrix<f64>, b: &DMatrix<f64>) -> bool {
    let controllability = design::ctrb(a, b).unwrap();
    let rank = design::rank(&controllability).unwrap();
    let sv = &rank.singular_values;
    rank.rank == a.nrows() && sv[a.nrows() - 1] > 1e-6 * sv[0]
}

/// A fixed seed keeps CI reproducible; `DESIGN_PROPTEST_CASES` runs a longer random search.
fn config() -> ProptestConfig {
    match std::env::var("DESIGN_PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        Some(cases) => ProptestConfig::with_cases(cases),
        None => ProptestConfig {
            cases: 200,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x000d_e519),
            ..ProptestConfig::default()
        },
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn care_solutions_are_accurate_and_stabilising((a, b, q, r) in lq_problem()) {
        prop_assume!(well_posed(&a, &b));
        let s = care(&a, &b, &q, &r).unwrap();
        prop_assert!(s.residual < 1e-9, "residual {}", s.residual);
        prop_assert!((&s.x - s.x.transpose()).norm() <= 1e-12 * s.x.norm());
        let design = lqr(&a, &b, &q, &r).unwrap();
        let worst = design.closed_loop_eigenvalues.iter().fold(f64::NEG_INFINITY, |m, v| m.max(v.re));
        prop_assert!(worst < 0.0, "closed loop not stable: {:?}", design.closed_loop_eigenvalues);
    }

    #[test]
    fn dare_solutions_are_accurate_and_stabilising(
        (a, b, q, r) in lq_problem(),
        ts in 0.01f64..0.5,
    ) {
        prop_assume!(well_posed(&a, &b));
        let plant = Plant::new("random", a.clone(), b.clone(), DMatrix::identity(a.nrows(), a.nrows()), None).unwrap();
        let d = discretize(&plant, ts).unwrap();
        prop_assume!(well_posed(&d.f, &d.g));
        let s = dare(&d.f, &d.g, &q, &r).unwrap();
        prop_assert!(s.residual < 1e-9, "residual {}", s.residual);
        let design = dlqr(&d.f, &d.g, &q, &r).unwrap();
        let radius = design.closed_loop_eigenvalues.iter().fold(0.0_f64, |m, v| m.max(v.norm()));
        prop_assert!(radius < 1.0, "closed loop not stable: {:?}", design.closed_loop_eigenvalues);
    }

    #[test]
    fn dare_handles_singular_delay_augmented_models(
        (a, b, q, r) in lq_problem(),
        ts in 0.01f64..0.2,
        steps in 1usize..=3,
    ) {
        prop_assume!(well_posed(&a, &b));
        let n = a.nrows();
        let plant = Plant::new("random", a, b, DMatrix::identity(n, n), None).unwrap();
        let d = discretize(&plant, ts).unwrap();
        prop_assume!(well_posed(&d.f, &d.g));
        let delayed = d.with_input_delay(steps);
        let size = delayed.n_states();
        // The shift register makes F singular.
        prop_assert!(design::rank(&delayed.f).unwrap().rank < size);
        let mut q_wide = DMatrix::zeros(size, size);
        q_wide.view_mut((0, 0), (n, n)).copy_from(&q);
        let design = dlqr(&delayed.f, &delayed.g, &q_wide, &r).unwrap();
        prop_assert!(design.residual < 1e-9, "residual {}", design.residual);
        let radius = design.closed_loop_eigenvalues.iter().fold(0.0_f64, |m, v| m.max(v.norm()));
        prop_assert!(radius < 1.0, "closed loop not stable: {:?}", design.closed_loop_eigenvalues);
    }

    #[test]
    fn kalman_observers_are_stable(
        (a, c_t, qn, rn) in lq_problem(),
        ts in 0.01f64..0.3,
    ) {
        // Dual draw: C = (c_t)ᵀ with p outputs; (A, C) observable like (Aᵀ, Cᵀ) controllable.
        let c = c_t.transpose();
        prop_assume!(well_posed(&a.transpose(), &c_t));
        let n = a.nrows();
        let plant = Plant::new("random", a, DMatrix::identity(n, n), c.clone(), None).unwrap();
        let d = discretize(&plant, ts).unwrap();
        prop_assume!(well_posed(&d.f.transpose(), &c_t));
        let kf = kalman_discrete(&d.f, None, &c, &qn, &rn).unwrap();
        prop_assert!(kf.residual < 1e-9, "residual {}", kf.residual);
        let radius = kf.observer_eigenvalues.iter().fold(0.0_f64, |m, v| m.max(v.norm()));
        prop_assert!(radius < 1.0);
        // The predictor gain is the filter gain carried one step: L = F M.
        prop_assert!((&kf.l - &d.f * &kf.m).norm() <= 1e-12 * kf.l.norm().max(1.0));
    }

    #[test]
    fn zoh_composes_over_time((a, b, _q, _r) in lq_problem(), ts in 0.001f64..0.5) {
        // x(2h) from two steps of h equals one step of 2h: F₂ = F², G₂ = FG + G.
        let n = a.nrows();
        let plant = Plant::new("random", a, b, DMatrix::identity(n, n), None).unwrap();
        let one = discretize(&plant, ts).unwrap();
        let two = discretize(&plant, 2.0 * ts).unwrap();
        let f2 = &one.f * &one.f;
        let g2 = &one.f * &one.g + &one.g;
        prop_assert!((&two.f - &f2).norm() <= 1e-12 * f2.norm().max(1.0));
        prop_assert!((&two.g - &g2).norm() <= 1e-12 * g2.norm().max(1.0));
        // And the eigenvalues of F are e^{λ·ts}.
        let mut expected: Vec<f64> = eigenvalues(&plant.a).unwrap().iter().map(|v| (v.re * ts).exp()).collect();
        let mut got: Vec<f64> = eigenvalues(&one.f).unwrap().iter().map(|v| v.norm()).collect();
        expected.sort_by(f64::total_cmp);
        got.sort_by(f64::total_cmp);
        for (e, g) in expected.iter().zip(&got) {
            prop_assert!((e - g).abs() <= 1e-6 * e.max(1.0), "{expected:?} vs {got:?}");
        }
    }

    #[test]
    fn gains_follow_a_change_of_state_units(
        (a, b, q, r) in lq_problem(),
        exponents in prop::collection::vec(-1.5f64..1.5, 6),
        ts in 0.01f64..0.2,
    ) {
        // x' = D x with D = diag(10^e): A' = DAD⁻¹, B' = DB, Q' = D⁻¹QD⁻¹ is the same problem
        // in other units (badly scaled on purpose), so K' = K D⁻¹ for LQR and DLQR alike.
        prop_assume!(well_posed(&a, &b));
        let n = a.nrows();
        let d = DMatrix::from_diagonal(&design::DVector::from_iterator(
            n,
            exponents.iter().take(n).map(|e| 10f64.powf(*e)),
        ));
        let d_inv = d.clone().try_inverse().unwrap();
        let a2 = &d * &a * &d_inv;
        let b2 = &d * &b;
        let q2 = &d_inv * &q * &d_inv;
        let k = lqr(&a, &b, &q, &r).unwrap().k;
        let k2 = lqr(&a2, &b2, &q2, &r).unwrap().k;
        let back = &k2 * &d;
        prop_assert!((&back - &k).norm() <= 1e-8 * k.norm().max(1.0), "{k} vs {back}");

        let plant = Plant::new("random", a, b, DMatrix::identity(n, n), None).unwrap();
        let model = discretize(&plant, ts).unwrap();
        prop_assume!(well_posed(&model.f, &model.g));
        let f2 = &d * &model.f * &d_inv;
        let g2 = &d * &model.g;
        let k = dlqr(&model.f, &model.g, &q, &r).unwrap().k;
        let k2 = dlqr(&f2, &g2, &q2, &r).unwrap().k;
        let back = &k2 * &d;
        prop_assert!((&back - &k).norm() <= 1e-8 * k.norm().max(1.0), "{k} vs {back}");
    }

    #[test]
    fn arbitrary_input_gives_an_answer_or_an_error(
        n in 1usize..=4,
        m in 1usize..=2,
        values in prop::collection::vec(
            prop_oneof![
                8 => -3.0f64..3.0,
                1 => Just(0.0),
                1 => prop::sample::select(vec![f64::NAN, f64::INFINITY, 1e300, -1e-300]),
            ],
            40,
        ),
        ts in prop_oneof![-0.1f64..0.3, Just(0.0)],
    ) {
        // Any shapes of data, sparse or poisoned: never a panic, never a NaN gain.
        let mut it = values.iter().copied().cycle();
        let mut take = |rows: usize, cols: usize| DMatrix::from_fn(rows, cols, |_, _| it.next().unwrap());
        let a = take(n, n);
        let b = take(n, m);
        let q_half = take(n, n);
        let q = &q_half + q_half.transpose();
        let r = take(m, m);
        for design in [lqr(&a, &b, &q, &r), dlqr(&a, &b, &q, &r)].into_iter().flatten() {
            prop_assert!(design.k.iter().all(|v| v.is_finite()));
            prop_assert!(design.residual.is_finite());
        }
        if let Ok(plant) = Plant::new("any", a, b, DMatrix::identity(n, n), None) {
            if let Ok(model) = discretize(&plant, ts) {
                prop_assert!(model.f.iter().all(|v| v.is_finite()));
                let _ = design::report(&plant, &design::DesignOptions { ts: Some(ts), ..Default::default() });
            }
        }
    }
}
