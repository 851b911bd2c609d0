//! `controller study`: the estimator comparison, the delay-aware against the naive gain and the
//! region of attraction, on the simulated rig in virtual time. Margins are checked against
//! closed forms and against values recomputed independently (SciPy: `expm` ZOH,
//! `solve_discrete_are`, eigenvalue bisection); closed-loop figures are read from ground truth.

use std::process::{Command, Output};

use design::{DMatrix, DVector};
use sim::study::{
    self, EstimatorOptions, RoaOptions, StudyPlant, Trial, TruePoint, bisect, closed_loop, margins,
    rms_du, true_points,
};
use sim::{self, SimOptions};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// ---------------------------------------------------------------------------------------------
// Margins: closed forms

fn scalar(a: f64, g: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    (
        DMatrix::from_element(1, 1, a),
        DMatrix::from_element(1, 1, g),
    )
}

#[test]
fn scalar_loop_without_delay_has_the_closed_form_gain_margins() {
    // x⁺ = 1.1·x + α·u, u = −0.5·x: stable iff |1.1 − 0.5·α| < 1, α ∈ (0.2, 4.2).
    let (f, g) = scalar(1.1, 1.0);
    let k = DVector::from_element(1, 0.5);
    let m = margins(&f, &g, &k, None, 0, 0.01).unwrap();
    assert!(
        close(m.spectral_radius, 0.6, 1e-12),
        "{}",
        m.spectral_radius
    );
    assert!(close(m.alpha_min, 0.2, 1e-8), "{}", m.alpha_min);
    assert!(close(m.alpha_max.unwrap(), 4.2, 1e-8), "{:?}", m.alpha_max);
    assert!(close(m.lower_db.unwrap(), 20.0 * 0.2f64.log10(), 1e-6));
    assert!(close(m.upper_db.unwrap(), 20.0 * 4.2f64.log10(), 1e-6));
    // Nyquist view: L(−1) = 0.5 / (−1 − 1.1), so −1/L = 4.2 at ω = π/Ts.
    assert!(
        m.phase_crossings
            .iter()
            .any(|&(w, a)| close(w, std::f64::consts::PI / 0.01, 1e-6) && close(a, 4.2, 1e-9)),
        "{:?}",
        m.phase_crossings
    );
}

#[test]
fn scalar_loop_with_one_sample_delay_has_the_jury_margins() {
    // State [x; u[k−1]]: z² − (1.1 − k_u)·z + (0.5·α − 1.1·k_u). Jury's conditions give
    // α ∈ (0.2, 2) without k_u and α ∈ (0.24, 2.44) with k_u = 0.2.
    let (f, g) = scalar(1.1, 1.0);
    let k = DVector::from_element(1, 0.5);
    let m = margins(&f, &g, &k, None, 1, 0.01).unwrap();
    assert!(close(m.alpha_min, 0.2, 1e-8), "{}", m.alpha_min);
    assert!(close(m.alpha_max.unwrap(), 2.0, 1e-8), "{:?}", m.alpha_max);
    let m = margins(&f, &g, &k, Some(0.2), 1, 0.01).unwrap();
    assert!(close(m.alpha_min, 0.24, 1e-8), "{}", m.alpha_min);
    assert!(close(m.alpha_max.unwrap(), 2.44, 1e-8), "{:?}", m.alpha_max);
    // The loop gain sits at the plant input: k_u is the controller's memory and is not scaled.
    let cl = closed_loop(&f, &g, &k, Some(0.2), 1, 2.0);
    assert_eq!(cl.as_slice(), &[1.1, -0.5, 2.0, -0.2]);
}

#[test]
fn unstable_nominal_loop_is_a_parameter_error() {
    let (f, g) = scalar(1.1, 1.0);
    let k = DVector::from_element(1, 0.05);
    let error = margins(&f, &g, &k, None, 0, 0.01).unwrap_err();
    assert!(error.is_usage());
    assert!(error.to_string().contains("unstable"), "{error}");
}

// ---------------------------------------------------------------------------------------------
// Delay study on the cart rig

/// Document 000's discrete DLQR gain (docs/sources.md).
const DOCUMENT_000_DLQR_K: [f64; 4] = [-0.9286, -2.2354, -3.6533, -0.5351];

/// α ranges recomputed with SciPy (ZOH by `expm`, `solve_discrete_are`, eigenvalue bisection).
const SCIPY_ALPHA: [(f64, f64); 3] = [
    (0.479292, 14.001037),
    (0.481407, 6.746345),
    (0.513645, 7.300420),
];

/// Phase margins from the same loop transfer evaluated with NumPy, in degrees.
const NUMPY_PHASE_MARGIN_DEG: [f64; 3] = [57.74, 50.52, 50.01];

#[test]
fn delay_aware_gain_has_more_upper_gain_margin_on_the_delayed_loop() {
    let rows = study::delay(&rig::Config::default()).unwrap();
    assert_eq!(rows.len(), 3);
    let (design_case, naive, aware) = (&rows[0], &rows[1], &rows[2]);
    for (i, v) in DOCUMENT_000_DLQR_K.iter().enumerate() {
        assert!(close(naive.gain[i], *v, 5e-5), "naive k = {:?}", naive.gain);
        assert_eq!(design_case.gain[i], naive.gain[i]);
    }
    assert_eq!(
        (
            design_case.delay_steps,
            naive.delay_steps,
            aware.delay_steps
        ),
        (0, 1, 1)
    );
    assert_eq!(naive.delayed_input_gain, None);
    let k_u = aware
        .delayed_input_gain
        .expect("the delay-aware design feeds back u[k−1]");
    assert!(close(k_u, 0.1480, 5e-5), "k_u = {k_u}");

    for (row, ((lo, hi), pm)) in rows
        .iter()
        .zip(SCIPY_ALPHA.iter().zip(NUMPY_PHASE_MARGIN_DEG))
    {
        let m = &row.margin;
        assert!(
            close(m.alpha_min, *lo, 2e-6),
            "{}: {}",
            row.name,
            m.alpha_min
        );
        let alpha_max = m.alpha_max.unwrap();
        assert!(close(alpha_max, *hi, 2e-6), "{}: {alpha_max}", row.name);
        let phase = m.phase_margin_deg.unwrap();
        assert!(close(phase, pm, 0.02), "{}: PM {phase}", row.name);
        // The eigenvalue edges are where the loop transfer crosses the negative real axis.
        for edge in [m.alpha_min, alpha_max] {
            assert!(
                m.phase_crossings
                    .iter()
                    .any(|&(_, a)| close(a, edge, 1e-6 * edge)),
                "{}: {edge} not among {:?}",
                row.name,
                m.phase_crossings
            );
        }
    }
    // The delay costs the naive gain half its upper margin; the delay-aware gain wins some back.
    let upper = |r: &study::DelayRow| r.margin.upper_db.unwrap();
    assert!(upper(naive) < upper(design_case) - 6.0);
    assert!(
        upper(aware) > upper(naive) + 0.5,
        "aware {} dB, naive {} dB",
        upper(aware),
        upper(naive)
    );
    // All three balance the 0.1 m step; with the delay, the delay-aware one settles first.
    for r in &rows {
        assert_eq!(r.step.stop, "requested", "{}", r.name);
        assert!(
            r.step.max_abs_u < 0.2 && r.step.saturated_s == 0.0,
            "{}",
            r.name
        );
    }
    let settling = |r: &study::DelayRow| r.step.settling_time_s.expect("settles");
    assert!(settling(aware) < 5.0 && settling(aware) < settling(naive));
    assert!(
        aware.step.overshoot_percent.unwrap() < naive.step.overshoot_percent.unwrap(),
        "{:?} vs {:?}",
        aware.step,
        naive.step
    );
}

#[test]
fn a_longer_sample_period_widens_the_gap() {
    // Ts = 40 ms: the one-sample delay is 40 ms; the naive gain keeps about 4.6 dB.
    let mut c = rig::Config::default();
    c.timing.sample_period_s = 0.04;
    c.sync_catalogue_timing().unwrap();
    let naive = study::config_for(&c, StudyPlant::Cart).unwrap();
    let mut pv = naive.clone();
    pv.drive.mode = rig::DriveMode::ProfileVelocity;
    let k = controller::plan::plan(&pv).unwrap().gains.state;
    let aware = controller::plan::plan(&naive).unwrap();
    let discrete = design::discretize(&aware.plant, 0.04).unwrap();
    let m_naive = margins(&discrete.f, &discrete.g, &k, None, 1, 0.04).unwrap();
    let m_aware = margins(
        &discrete.f,
        &discrete.g,
        &aware.gains.state,
        aware.gains.delayed_input,
        1,
        0.04,
    )
    .unwrap();
    let (n, a) = (m_naive.upper_db.unwrap(), m_aware.upper_db.unwrap());
    assert!(n < 5.0 && a > n + 2.0, "naive {n} dB, aware {a} dB");
    let (pn, pa) = (
        m_naive.phase_margin_deg.unwrap(),
        m_aware.phase_margin_deg.unwrap(),
    );
    assert!(pa > pn + 5.0, "PM naive {pn}°, aware {pa}°");
}

// ---------------------------------------------------------------------------------------------
// Estimators

#[test]
fn true_points_agree_with_the_sim_summary() {
    let c = rig::Config::default();
    let out = sim::run(&c, &SimOptions::default()).unwrap();
    let points = true_points(&out);
    assert_eq!(points.len(), out.summary.samples);
    let s = &out.summary;
    let from = s.step_time_s.unwrap() + s.settling_time_s.unwrap();
    let settled: Vec<&TruePoint> = points.iter().filter(|p| p.t >= from).collect();
    let rms = (settled.iter().map(|p| p.angle * p.angle).sum::<f64>() / settled.len() as f64)
        .sqrt()
        .to_degrees();
    assert!(
        close(rms, s.rms_angle_deg, 1e-12),
        "{rms} vs {}",
        s.rms_angle_deg
    );
    let last = points.last().unwrap();
    assert!(close(last.position - last.reference, s.final_error, 1e-12));
}

#[test]
fn rms_du_is_the_rms_of_the_command_increments() {
    let points: Vec<TruePoint> = (0..101)
        .map(|k| TruePoint {
            t: k as f64 * 0.01,
            position: 0.0,
            angle: 0.0,
            reference: 0.0,
            u: if k % 2 == 0 { 1.0 } else { -1.0 },
        })
        .collect();
    assert!(close(rms_du(&points), 2.0, 1e-12));
    assert_eq!(rms_du(&points[..1]), 0.0);
}

#[test]
fn kalman_chatters_less_than_finite_differences_on_the_cart() {
    let options = EstimatorOptions {
        plants: vec![StudyPlant::Cart],
        noise_counts: 1.0,
        duration_s: 11.0,
    };
    let rows = study::estimators(&rig::Config::default(), &options).unwrap();
    assert_eq!(rows.len(), 4);
    for pair in rows.chunks(2) {
        let (kalman, fd) = (&pair[0], &pair[1]);
        assert_eq!((kalman.estimator, fd.estimator), ("kalman", "fd"));
        assert_eq!(kalman.noise_counts, fd.noise_counts);
        assert_eq!((kalman.stop, fd.stop), ("requested", "requested"));
        assert!(
            kalman.rms_du * 10.0 < fd.rms_du,
            "noise {}: chatter Kalman {} vs FD {}",
            kalman.noise_counts,
            kalman.rms_du,
            fd.rms_du
        );
        assert!(kalman.rms_angle_deg < fd.rms_angle_deg);
        assert!(kalman.max_abs_u <= fd.max_abs_u);
    }
    // The Kalman filter's target: RMS angle after settling below 0.1° with the default
    // encoders, without noise and with 1 count of noise.
    assert!(rows[0].rms_angle_deg < 0.1 && rows[2].rms_angle_deg < 0.1);
    // Noise makes both worse.
    assert!(rows[2].rms_du > rows[0].rms_du && rows[3].rms_du > rows[1].rms_du);
}

// ---------------------------------------------------------------------------------------------
// Region of attraction

fn threshold_trial(threshold: f64) -> impl FnMut(f64) -> Result<Trial, ()> {
    move |value| {
        Ok(Trial {
            value,
            recovered: value < threshold,
            stop: if value < threshold {
                "requested"
            } else {
                "angle-limit"
            },
            final_max_angle_deg: 0.0,
            max_abs_position: 0.0,
            max_abs_u: 0.0,
            solve_times: None,
            trajectory: Vec::new(),
        })
    }
}

#[test]
fn bisection_brackets_a_threshold_to_the_tolerance() {
    let b = bisect(0.0, 10.0, 0.01, threshold_trial(3.3)).unwrap();
    let (good, bad) = (b.recovered.unwrap(), b.failed.unwrap());
    assert!(good.recovered && !bad.recovered);
    assert!(good.value < 3.3 && bad.value >= 3.3);
    assert!(bad.value - good.value <= 0.01);
    // Both ends, then ⌈log2(10 / 0.01)⌉ = 10 halvings.
    assert_eq!(b.runs, 12);

    let beyond = bisect(0.0, 10.0, 0.01, threshold_trial(20.0)).unwrap();
    assert_eq!(
        (
            beyond.recovered.map(|t| t.value),
            beyond.failed,
            beyond.runs
        ),
        (Some(10.0), None, 1)
    );
    let none = bisect(0.0, 10.0, 0.01, threshold_trial(0.0)).unwrap();
    assert!(none.recovered.is_none() && none.failed.as_ref().unwrap().value == 0.0);
    assert_eq!(none.largest_recovered(), 0.0);
}

fn coarse(plant: StudyPlant, u_max: Vec<f64>) -> RoaOptions {
    RoaOptions {
        plant,
        u_max,
        duration_s: 4.0,
        angle_tolerance_deg: 2.0,
        kicks: false,
        ..RoaOptions::default()
    }
}

#[test]
fn cart_region_boundary_separates_a_recovered_and_a_failed_run() {
    let rows = study::roa(
        &rig::Config::default(),
        &coarse(StudyPlant::Cart, vec![1.0]),
    )
    .unwrap();
    let b = &rows[0].angle;
    let (good, bad) = (b.recovered.as_ref().unwrap(), b.failed.as_ref().unwrap());
    assert!(good.recovered && good.stop == "requested" && good.final_max_angle_deg <= 1.0);
    assert!(!bad.recovered && bad.stop != "requested", "{bad:?}");
    assert!(bad.value > good.value && bad.value - good.value <= 2.0);
    // With ±1 V the edge is near 25°: the cart runs into the 0.45 m soft limit beyond it.
    assert!(
        good.value > 18.0 && bad.value < 32.0,
        "{} / {}",
        good.value,
        bad.value
    );
    assert!(good.max_abs_u <= 1.0 + 1e-12 && good.max_abs_position < 0.45);
}

#[test]
fn rotary_region_grows_with_the_voltage_limit() {
    let rows = study::roa(
        &rig::Config::default(),
        &coarse(StudyPlant::Rotary, vec![2.0, 10.0]),
    )
    .unwrap();
    let (low, high) = (
        rows[0].angle.largest_recovered(),
        rows[1].angle.largest_recovered(),
    );
    assert!(low > 2.0 && high > low + 8.0, "2 V: {low}°, 10 V: {high}°");
    for r in &rows {
        let bad = r.angle.failed.as_ref().expect("a failed edge inside 89°");
        assert!(!bad.recovered);
    }
}

// ---------------------------------------------------------------------------------------------
// Command line

fn controller(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_controller"))
        .arg("study")
        .args(args)
        .output()
        .expect("the controller binary runs")
}

#[test]
fn delay_json_and_plot_from_the_command_line() {
    let dir = std::env::temp_dir().join(format!("study-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plot = dir.join("delay.svg");
    let out = controller(&[
        "delay",
        "--json",
        "--duration",
        "6",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    let upper = |i: usize| rows[i]["margin"]["upper_db"].as_f64().unwrap();
    assert!(upper(2) > upper(1));
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("<svg") && svg.contains("delay-aware k"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_exit_2_naming_the_value() {
    for (args, name) in [
        (&["roa", "--u-max", "2,-1"][..], "--u-max -1"),
        (&["roa", "--plot", "roa.jpg"][..], "roa.jpg"),
        (&["roa", "--duration", "1"][..], "--duration 1"),
        (&["estimators", "--noise=-2"][..], "--noise -2"),
        (&["estimators", "--duration", "8.5"][..], "--duration 8.5"),
        (&["delay", "--ts", "0"][..], "sample_period_s = 0"),
        (
            &["roa", "--law", "mpc", "--block", "0"][..],
            "block_samples = 0",
        ),
        (&["crane", "--target", "0.6"][..], "--target 0.6"),
        (&["crane", "--q", "1,2"][..], "--q [1.0, 2.0]"),
        (&["crane", "--move-time", "0.4"][..], "--move-time 0.4"),
    ] {
        let out = controller(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(name), "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
    }
}

#[test]
fn the_region_runs_take_the_studys_law() {
    let base = rig::Config::default();
    let mpc = RoaOptions {
        law: rig::Law::Mpc,
        ..coarse(StudyPlant::Rotary, vec![10.0])
    };
    let c = study::roa_config(&base, &mpc, 10.0).unwrap();
    assert_eq!(c.controller.law, rig::Law::Mpc);
    let plan = controller::plan::plan(&c).unwrap();
    assert!(plan.law().is_predictive());
    let c = study::roa_config(&base, &coarse(StudyPlant::Rotary, vec![10.0]), 10.0).unwrap();
    assert_eq!(c.controller.law, rig::Law::Lqr);
}
