//! `controller design` as a user runs it: the commands for the cart at 10 ms, the rotary
//! pendulum and the weight sweep print the source documents' numbers (docs/sources.md), and
//! bad parameters exit with code 2 and a one-line reason.

use std::process::{Command, Output};

use serde_json::Value;

fn design(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_controller"))
        .arg("design")
        .args(args)
        .output()
        .expect("the controller binary runs")
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn json(args: &[&str]) -> Value {
    let mut all = args.to_vec();
    all.push("--json");
    let output = design(&all);
    assert!(output.status.success(), "{args:?}: {}", stderr(&output));
    serde_json::from_str(&stdout(&output)).expect("one JSON object")
}

fn numbers(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .unwrap_or_else(|| panic!("not a list: {value}"))
        .iter()
        .map(|v| v.as_f64().unwrap_or_else(|| panic!("not a number: {v}")))
        .collect()
}

fn matrix(value: &Value) -> Vec<Vec<f64>> {
    value.as_array().unwrap().iter().map(numbers).collect()
}

/// Each entry rounds to the printed digits (half a unit of the last decimal).
fn assert_printed(what: &str, actual: &[f64], printed: &[f64], decimals: i32) {
    assert_eq!(actual.len(), printed.len(), "{what}: {actual:?}");
    let half_unit = 0.5 * 10f64.powi(-decimals) * (1.0 + 1e-9);
    for (a, p) in actual.iter().zip(printed) {
        assert!(
            (a - p).abs() <= half_unit,
            "{what}: computed {actual:?}, printed {printed:?}"
        );
    }
}

/// Eigenvalue pairs `[re, im]`, matched to printed values in any order.
fn assert_spectrum(what: &str, actual: &Value, printed: &[(f64, f64)], decimals: i32) {
    let mut pairs: Vec<(f64, f64)> = matrix(actual).iter().map(|p| (p[0], p[1])).collect();
    assert_eq!(pairs.len(), printed.len(), "{what}: {pairs:?}");
    let half_unit = 0.5 * 10f64.powi(-decimals) * (1.0 + 1e-9);
    for &(re, im) in printed {
        let i = pairs
            .iter()
            .position(|(r, m)| (r - re).abs() <= half_unit && (m - im).abs() <= half_unit)
            .unwrap_or_else(|| panic!("{what}: {re} {im}i not in {pairs:?}"));
        pairs.remove(i);
    }
}

#[test]
fn cart_at_10_ms_prints_document_000() {
    let v = json(&["--plant", "cart", "--ts", "0.01"]);
    let a = matrix(&v["A"]);
    assert_printed("A row 2", &a[1], &[0.0, -100.0, 0.0, 0.0], 4);
    assert_printed("A row 4", &a[3], &[0.0, 444.4444, 43.6, 0.0], 4);
    let b: Vec<f64> = matrix(&v["B"]).into_iter().flatten().collect();
    assert_printed("B", &b, &[0.0, 100.0, 0.0, -444.4444], 4);
    assert_spectrum(
        "open_loop_eigenvalues",
        &v["open_loop_eigenvalues"],
        &[(0.0, 0.0), (-100.0, 0.0), (6.603, 0.0), (-6.603, 0.0)],
        3,
    );
    assert_eq!(v["ctrb_rank"], 4);
    assert_eq!(v["obsv_rank"], 4);
    assert_printed(
        "k",
        &numbers(&v["k"]),
        &[-1.0, -2.3253, -3.8086, -0.5566],
        4,
    );
    assert_spectrum(
        "closed_loop_eigenvalues",
        &v["closed_loop_eigenvalues"],
        &[
            (-1.0056, 0.0),
            (-99.8951, 0.0),
            (-9.2194, 0.0),
            (-4.7078, 0.0),
        ],
        4,
    );
    let f = matrix(&v["F"]);
    assert_printed("F row 1", &f[0], &[1.0, 0.0063, 0.0, 0.0], 4);
    assert_printed("F row 2", &f[1], &[0.0, 0.3679, 0.0, 0.0], 4);
    assert_printed("F row 3", &f[2], &[0.0, 0.0164, 1.0022, 0.01], 4);
    assert_printed("F row 4", &f[3], &[0.0, 2.812, 0.4363, 1.0022], 3);
    let g: Vec<f64> = matrix(&v["G"]).into_iter().flatten().collect();
    assert_printed("G", &g[..3], &[0.0037, 0.6321, -0.0164], 4);
    assert_printed("G[4]", &g[3..], &[-2.812], 3);
    assert_printed(
        "k_discrete",
        &numbers(&v["k_discrete"]),
        &[-0.9286, -2.2354, -3.6533, -0.5351],
        4,
    );
    let mut magnitudes: Vec<f64> = matrix(&v["closed_loop_eigenvalues_discrete"])
        .iter()
        .map(|p| p[0].hypot(p[1]))
        .collect();
    magnitudes.sort_by(f64::total_cmp);
    assert_printed("|eig|", &magnitudes[..2], &[0.3683, 0.9119], 4);
    assert_printed("|eig|", &magnitudes[2..3], &[0.954], 3);
    assert_printed("|eig|", &magnitudes[3..], &[0.99], 2);
    assert!(v["riccati_residual"].as_f64().unwrap() < 1e-9);
}

#[test]
fn cart_text_is_laid_out_like_the_document() {
    let output = design(&["--plant", "cart", "--ts", "0.01"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = stdout(&output);
    for expected in [
        "k = [-1.0000, -2.3253, -3.8086, -0.5566]",
        "σ(A - Bk) = {-1.0056; -4.7078; -9.2194; -99.8951}",
        "DLQR k = [-0.9286, -2.2354, -3.6533, -0.5351]",
        "|σ(F - Gk)| = {0.9900; 0.9540; 0.9119; 0.3683}",
        "rank Q_R = 4 of 4 (controllable), rank Q_P = 4 of 4 (observable)",
    ] {
        assert!(text.contains(expected), "missing {expected:?} in\n{text}");
    }
}

#[test]
fn rotary_prints_document_001() {
    let v = json(&["--plant", "rotary"]);
    assert_spectrum(
        "open_loop_eigenvalues",
        &v["open_loop_eigenvalues"],
        &[(0.0, 0.0), (9.0225, 0.0), (-9.2489, 0.0), (-0.3466, 0.0)],
        4,
    );
    assert_printed(
        "K",
        &numbers(&v["k"]),
        &[-5.0, 86.7103, -2.7431, 11.5722],
        4,
    );
    assert_spectrum(
        "closed_loop_eigenvalues",
        &v["closed_loop_eigenvalues"],
        &[
            (-20.3610, 0.0),
            (-6.9304, 0.0),
            (-5.3604, 1.4264),
            (-5.3604, -1.4264),
        ],
        4,
    );
    assert_eq!(v["ctrb_rank"], 4);
    assert!(v.get("F").is_none(), "no discrete design without --ts");

    let text = stdout(&design(&["--plant", "rotary"]));
    assert!(
        text.contains("k = [-5.0000, 86.7103, -2.7431, 11.5722]"),
        "{text}"
    );
    assert!(
        text.contains("-5.3604 + 1.4264i; -5.3604 - 1.4264i; -6.9304; -20.3610"),
        "{text}"
    );
}

const SWEEP: &[&str] = &[
    "--plant",
    "rotary",
    "--q",
    "0,0,0,0",
    "--sweep",
    "5:150,10:100,15:50,20:25,25:20,50:15,100:10,150:5",
];

#[rustfmt::skip]
const TABLE: [(f64, f64, [f64; 4]); 8] = [
    (5.0, 150.0, [-2.2361, 52.8071, -1.2825, 6.5450]),
    (10.0, 100.0, [-3.1623, 58.8431, -1.6232, 7.4895]),
    (15.0, 50.0, [-3.8730, 63.1290, -1.8704, 8.1651]),
    (20.0, 25.0, [-4.4721, 67.0133, -2.0801, 8.7453]),
    (25.0, 20.0, [-5.0000, 70.6880, -2.2678, 9.2705]),
    (50.0, 15.0, [-7.0711, 84.8593, -2.9910, 11.2763]),
    (100.0, 10.0, [-10.0000, 104.0041, -3.9824, 13.9794]),
    (150.0, 5.0, [-12.2474, 118.1997, -4.7266, 15.9825]),
];

#[test]
fn sweep_prints_the_sensitivity_table_of_001() {
    let v = json(SWEEP);
    let rows = v["sweep"].as_array().expect("a sweep list");
    assert_eq!(rows.len(), 8);
    for (row, (q1, q2, k)) in rows.iter().zip(TABLE) {
        assert_eq!(row["q1"].as_f64(), Some(q1));
        assert_eq!(row["q2"].as_f64(), Some(q2));
        assert_printed(&format!("K({q1}, {q2})"), &numbers(&row["k"]), &k, 4);
    }
    // The base Q (all zeros) leaves the arm's integrator unweighted: reported, not fatal.
    assert!(v["k"].is_null());
    assert!(
        v["lqr_error"]
            .as_str()
            .unwrap()
            .contains("not weighted by Q")
    );

    let output = design(SWEEP);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = stdout(&output);
    for (q1, q2, k) in TABLE {
        let cells: Vec<String> = k.iter().map(|v| format!("{v:.4}")).collect();
        let line = text
            .lines()
            .find(|l| {
                let words: Vec<&str> = l.split_whitespace().collect();
                words.len() == 6 && words[0] == q1.to_string() && words[1] == q2.to_string()
            })
            .unwrap_or_else(|| panic!("no row {q1} {q2} in\n{text}"));
        let words: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(
            &words[2..],
            cells.iter().map(String::as_str).collect::<Vec<_>>(),
            "{line}"
        );
    }
}

#[test]
fn parameters_and_delay_change_the_design() {
    // Golden values from SciPy (see crates/design/tests/golden.rs).
    let v = json(&[
        "--plant",
        "cart",
        "--param",
        "l=0.3,T=0.02,K=1,g=9.81",
        "--ts",
        "0.01",
    ]);
    let k = numbers(&v["k"]);
    assert!((k[2] - -4.631187203604068).abs() < 1e-9, "{k:?}");
    let kd = numbers(&v["k_discrete"]);
    assert!((kd[3] - -0.7641426601442138).abs() < 1e-9, "{kd:?}");

    let v = json(&["--plant", "cart", "--ts", "0.01", "--delay-steps", "1"]);
    let kd = numbers(&v["k_discrete"]);
    assert_eq!(kd.len(), 5);
    assert!((kd[4] - 0.14801794460524487).abs() < 1e-9, "{kd:?}");
    assert_eq!(matrix(&v["F"]).len(), 5);
}

#[test]
fn full_matrix_and_scalar_weights() {
    // Q written as a full matrix and R as a scalar give the same design as the diagonal form.
    let diagonal = json(&["--plant", "rotary", "--q", "25,25,1,1", "--r", "1"]);
    let full = json(&[
        "--plant",
        "rotary",
        "--q",
        "25,0,0,0;0,25,0,0;0,0,1,0;0,0,0,1",
        "--r",
        "1",
    ]);
    assert_eq!(numbers(&diagonal["k"]), numbers(&full["k"]));
    assert_printed(
        "K",
        &numbers(&full["k"]),
        &[-5.0, 86.7103, -2.7431, 11.5722],
        4,
    );
}

#[test]
fn rotary_physical_is_a_separate_model() {
    let v = json(&["--plant", "rotary-physical"]);
    let a = matrix(&v["A"]);
    assert!((a[2][1] - 289.59036317075714).abs() < 1e-9, "{a:?}");
    let v = json(&["--plant", "rotary-physical", "--param", "Jp=6.9757e-4"]);
    let a = matrix(&v["A"]);
    assert!(
        a[2][1] < 100.0,
        "a heavier pendulum inertia lowers A[2,1]: {a:?}"
    );
}

#[test]
fn plant_from_a_toml_file() {
    let dir = std::env::temp_dir().join(format!("design-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("integrator.toml");
    std::fs::write(
        &path,
        "name = \"double integrator\"\na = [[0, 1], [0, 0]]\nb = [0, 1]\nc = [[1, 0]]\n",
    )
    .unwrap();
    // Double integrator, Q = I, R = 1: k = [1, √3] exactly.
    let v = json(&["--plant", path.to_str().unwrap()]);
    let k = numbers(&v["k"]);
    assert!(
        (k[0] - 1.0).abs() < 1e-12 && (k[1] - 3f64.sqrt()).abs() < 1e-12,
        "{k:?}"
    );
    assert_eq!(v["plant"], "double integrator");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_parameters_exit_2_with_one_line() {
    let cases: &[(&[&str], &str)] = &[
        (&["--ts", "0"], "--ts 0: sample time must be > 0 s"),
        (&["--ts", "-0.01"], "--ts -0.01"),
        (&["--param", "l=-1"], "l = -1"),
        (&["--param", "T=0"], "T = 0"),
        (&["--param", "x=1"], "--param x"),
        (&["--param", "l"], "--param l: expected NAME=VALUE"),
        (&["--q", "1,2,3"], "--q 1,2,3"),
        (&["--q", "-1,0,0,0"], "not positive semidefinite"),
        (&["--q", "1,2;3,4;5,6;7,8"], "--q 1,2;3,4;5,6;7,8"),
        (&["--r", "0"], "R is not positive definite"),
        (&["--r", "abc"], "\"abc\" is not a number"),
        (
            &["--plant", "rotary", "--q", "0,0,0,0"],
            "not weighted by Q",
        ),
        (
            &["--plant", "rotary", "--param", "l=1"],
            "takes no parameters",
        ),
        (
            &["--plant", "no-such-plant.toml"],
            "--plant no-such-plant.toml",
        ),
        (&["--delay-steps", "1"], "--delay-steps 1"),
        (&["--sweep", "5-150"], "--sweep 5-150"),
    ];
    for (args, expected) in cases {
        let output = design(args);
        assert_eq!(
            output.status.code(),
            Some(2),
            "{args:?}: {}",
            stderr(&output)
        );
        let err = stderr(&output);
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line: {err:?}"
        );
        assert!(
            err.contains(expected),
            "{args:?}: {err:?} lacks {expected:?}"
        );
    }
}

#[test]
fn unstabilisable_plant_file_exits_2() {
    let dir = std::env::temp_dir().join(format!("design-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    // The unstable mode λ = 2 is not reachable from the input.
    std::fs::write(&path, "a = [[1, 0], [0, 2]]\nb = [1, 0]\nc = [[1, 1]]\n").unwrap();
    let output = design(&["--plant", path.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(2));
    let err = stderr(&output);
    assert!(
        err.contains("not stabilisable") && err.contains("λ = 2"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
