//! One design run for the CLI: a serialisable [`DesignReport`] built by [`report`] from
//! [`DesignOptions`], and its text layout (like the source documents': A, B, eigenvalues, ranks,
//! gains, closed-loop eigenvalues, F, G).

use std::fmt::{self, Write as _};

use nalgebra::{Complex, DMatrix};
use serde::{Serialize, Serializer};

use crate::discrete::discretize;
use crate::error::{DesignError, Result};
use crate::linalg::{
    check_finite, check_pd, check_psd, check_shape, ctrb, eigenvalues, obsv, rank,
};
use crate::lqr::{dlqr, lqr};
use crate::plant::Plant;

/// What to design besides the plant itself.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DesignOptions {
    /// State weight; `None` uses the plant's default.
    pub q: Option<DMatrix<f64>>,
    /// Input weight; `None` uses the plant's default.
    pub r: Option<DMatrix<f64>>,
    /// Sample time for the ZOH model and DLQR, in s.
    pub ts: Option<f64>,
    /// Whole samples of input delay added to the discrete model (needs `ts`).
    pub delay_steps: usize,
    /// `(q1, q2)` pairs: each sets `Q[0,0]` and `Q[1,1]` of the base Q and designs again.
    pub sweep: Vec<(f64, f64)>,
}

/// A gain matrix: serialised as a flat list for one input, a list of rows otherwise.
#[derive(Debug, Clone, PartialEq)]
pub struct Gain(pub Vec<Vec<f64>>);

impl Serialize for Gain {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        if self.0.len() == 1 {
            self.0[0].serialize(serializer)
        } else {
            self.0.serialize(serializer)
        }
    }
}

/// A model parameter as reported.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParameterEntry {
    pub name: String,
    pub value: f64,
    pub unit: String,
}

/// One row of a weight sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepRow {
    pub q1: f64,
    pub q2: f64,
    /// Continuous LQR gain, `null` if the design failed.
    pub k: Option<Gain>,
    pub closed_loop_eigenvalues: Option<Vec<[f64; 2]>>,
    /// DLQR gain when a sample time was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub k_discrete: Option<Gain>,
    /// Why a design of this row failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Everything `controller design` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DesignReport {
    pub plant: String,
    pub description: String,
    pub parameters: Vec<ParameterEntry>,
    pub state_names: Vec<String>,
    pub state_units: Vec<String>,
    pub input_names: Vec<String>,
    pub output_names: Vec<String>,
    #[serde(rename = "A")]
    pub a: Vec<Vec<f64>>,
    #[serde(rename = "B")]
    pub b: Vec<Vec<f64>>,
    #[serde(rename = "C")]
    pub c: Vec<Vec<f64>>,
    #[serde(rename = "D")]
    pub d: Vec<Vec<f64>>,
    /// `[re, im]` pairs by decreasing real part.
    pub open_loop_eigenvalues: Vec<[f64; 2]>,
    pub ctrb_matrix: Vec<Vec<f64>>,
    pub ctrb_rank: usize,
    /// SVD threshold of the rank decision: `max(rows, cols)·ε·σ_max`.
    pub ctrb_rank_tolerance: f64,
    pub obsv_matrix: Vec<Vec<f64>>,
    pub obsv_rank: usize,
    pub obsv_rank_tolerance: f64,
    #[serde(rename = "Q")]
    pub q: Vec<Vec<f64>>,
    #[serde(rename = "R")]
    pub r: Vec<Vec<f64>>,
    /// Continuous LQR gain, `null` if the design failed (see `lqr_error`).
    pub k: Option<Gain>,
    pub closed_loop_eigenvalues: Option<Vec<[f64; 2]>>,
    /// `A − Bk`.
    pub closed_loop_matrix: Option<Vec<Vec<f64>>>,
    pub riccati_residual_continuous: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lqr_error: Option<String>,
    /// Sample time of the discrete design, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ts: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_steps: Option<usize>,
    /// States of the discrete model (with stored inputs when delayed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub discrete_state_names: Option<Vec<String>>,
    /// Discrete state matrix (delay-augmented when `delay_steps > 0`).
    #[serde(rename = "F", skip_serializing_if = "Option::is_none")]
    pub f: Option<Vec<Vec<f64>>>,
    #[serde(rename = "G", skip_serializing_if = "Option::is_none")]
    pub g: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ctrb_matrix_discrete: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ctrb_rank_discrete: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obsv_matrix_discrete: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obsv_rank_discrete: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub k_discrete: Option<Gain>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub closed_loop_eigenvalues_discrete: Option<Vec<[f64; 2]>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub closed_loop_eigenvalue_magnitudes_discrete: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub riccati_residual_discrete: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dlqr_error: Option<String>,
    /// Largest relative Riccati residual of the designs that succeeded.
    pub riccati_residual: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweep: Option<Vec<SweepRow>>,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| m.row(r).iter().copied().collect())
        .collect()
}

/// Eigenvalues as `[re, im]`, parts below `1e-13 × max|λ|` (rounding noise) shown as 0.
fn pairs(values: &[Complex<f64>]) -> Vec<[f64; 2]> {
    let scale = values.iter().fold(1.0_f64, |m, v| m.max(v.norm()));
    let snap = |x: f64| if x.abs() < 1e-13 * scale { 0.0 } else { x };
    values.iter().map(|v| [snap(v.re), snap(v.im)]).collect()
}

/// Validate a weight matrix's shape and definiteness.
fn check_weight(what: &str, m: &DMatrix<f64>, size: usize, definite: bool) -> Result<()> {
    check_shape(what, m, size, size)?;
    check_finite(what, m)?;
    if definite {
        check_pd(what, m)
    } else {
        check_psd(what, m)
    }
}

/// Design everything `options` asks for on `plant`.
///
/// Bad input (weights of the wrong size or definiteness, a bad sample time, a delay without a
/// sample time, a sweep on a one-state plant) is an error; a design that has no solution
/// (unstabilisable, unweighted integrator, no convergence) is recorded in the report
/// (`lqr_error`, `dlqr_error`, a sweep row's `error`) so the other parts still print.
///
/// # Errors
/// `Dimension`, `NotSymmetric`, `QNotPsd`, `RNotPd`, `SampleTime` or `Parameter`.
pub fn report(plant: &Plant, options: &DesignOptions) -> Result<DesignReport> {
    let n = plant.n_states();
    let m = plant.n_inputs();
    let q = options.q.clone().unwrap_or_else(|| plant.default_q.clone());
    let r = options.r.clone().unwrap_or_else(|| plant.default_r.clone());
    check_weight("Q", &q, n, false)?;
    check_weight("R", &r, m, true)?;
    if let Some(ts) = options.ts {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(DesignError::SampleTime(ts));
        }
    } else if options.delay_steps > 0 {
        return Err(DesignError::Parameter {
            name: "delay steps".to_string(),
            value: options.delay_steps as f64,
            expected: "an input delay needs a sample time".to_string(),
        });
    }
    if !options.sweep.is_empty() && n < 2 {
        return Err(DesignError::Parameter {
            name: "sweep".to_string(),
            value: options.sweep.len() as f64,
            expected: "a (q1, q2) sweep needs at least two states".to_string(),
        });
    }
    for &(q1, q2) in &options.sweep {
        for (name, value) in [("q1", q1), ("q2", q2)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(DesignError::Parameter {
                    name: format!("sweep {name}"),
                    value,
                    expected: "a weight must be >= 0".to_string(),
                });
            }
        }
    }

    let open_loop = eigenvalues(&plant.a)?;
    let qr = ctrb(&plant.a, &plant.b)?;
    let qr_rank = rank(&qr)?;
    let qp = obsv(&plant.a, &plant.c)?;
    let qp_rank = rank(&qp)?;

    let mut out = DesignReport {
        plant: plant.name.clone(),
        description: plant.description.clone(),
        parameters: plant
            .parameters
            .iter()
            .map(|(name, value, unit)| ParameterEntry {
                name: name.clone(),
                value: *value,
                unit: unit.clone(),
            })
            .collect(),
        state_names: plant.state_names.clone(),
        state_units: plant.state_units.clone(),
        input_names: plant.input_names.clone(),
        output_names: plant.output_names.clone(),
        a: rows(&plant.a),
        b: rows(&plant.b),
        c: rows(&plant.c),
        d: rows(&plant.d),
        open_loop_eigenvalues: pairs(&open_loop),
        ctrb_matrix: rows(&qr),
        ctrb_rank: qr_rank.rank,
        ctrb_rank_tolerance: qr_rank.tolerance,
        obsv_matrix: rows(&qp),
        obsv_rank: qp_rank.rank,
        obsv_rank_tolerance: qp_rank.tolerance,
        q: rows(&q),
        r: rows(&r),
        k: None,
        closed_loop_eigenvalues: None,
        closed_loop_matrix: None,
        riccati_residual_continuous: None,
        lqr_error: None,
        ts: options.ts,
        delay_steps: options.ts.map(|_| options.delay_steps),
        discrete_state_names: None,
        f: None,
        g: None,
        ctrb_matrix_discrete: None,
        ctrb_rank_discrete: None,
        obsv_matrix_discrete: None,
        obsv_rank_discrete: None,
        k_discrete: None,
        closed_loop_eigenvalues_discrete: None,
        closed_loop_eigenvalue_magnitudes_discrete: None,
        riccati_residual_discrete: None,
        dlqr_error: None,
        riccati_residual: None,
        sweep: None,
    };

    match lqr(&plant.a, &plant.b, &q, &r) {
        Ok(design) => {
            out.k = Some(Gain(rows(&design.k)));
            out.closed_loop_eigenvalues = Some(pairs(&design.closed_loop_eigenvalues));
            out.closed_loop_matrix = Some(rows(&(&plant.a - &plant.b * &design.k)));
            out.riccati_residual_continuous = Some(design.residual);
        }
        Err(e) => out.lqr_error = Some(e.to_string()),
    }

    let discrete_model = match options.ts {
        Some(ts) => Some(discretize(plant, ts)?.with_input_delay(options.delay_steps)),
        None => None,
    };
    // The stored inputs of a delayed model carry no weight of their own.
    let widen = |q: &DMatrix<f64>, size: usize| {
        let mut wide = DMatrix::<f64>::zeros(size, size);
        wide.view_mut((0, 0), (n, n)).copy_from(q);
        wide
    };
    if let Some(model) = &discrete_model {
        out.discrete_state_names = Some(model.state_names.clone());
        out.f = Some(rows(&model.f));
        out.g = Some(rows(&model.g));
        let qr_discrete = ctrb(&model.f, &model.g)?;
        let qp_discrete = obsv(&model.f, &model.c)?;
        out.ctrb_rank_discrete = Some(rank(&qr_discrete)?.rank);
        out.obsv_rank_discrete = Some(rank(&qp_discrete)?.rank);
        out.ctrb_matrix_discrete = Some(rows(&qr_discrete));
        out.obsv_matrix_discrete = Some(rows(&qp_discrete));
        match dlqr(&model.f, &model.g, &widen(&q, model.n_states()), &r) {
            Ok(design) => {
                out.k_discrete = Some(Gain(rows(&design.k)));
                out.closed_loop_eigenvalues_discrete = Some(pairs(&design.closed_loop_eigenvalues));
                out.closed_loop_eigenvalue_magnitudes_discrete = Some(
                    design
                        .closed_loop_eigenvalues
                        .iter()
                        .map(|v| v.norm())
                        .map(|v| if v < 1e-13 { 0.0 } else { v })
                        .collect(),
                );
                out.riccati_residual_discrete = Some(design.residual);
            }
            Err(e) => out.dlqr_error = Some(e.to_string()),
        }
    }
    out.riccati_residual = match (
        out.riccati_residual_continuous,
        out.riccati_residual_discrete,
    ) {
        (Some(c), Some(d)) => Some(c.max(d)),
        (c, d) => c.or(d),
    };

    if !options.sweep.is_empty() {
        let mut sweep = Vec::with_capacity(options.sweep.len());
        for &(q1, q2) in &options.sweep {
            let mut qs = q.clone();
            qs[(0, 0)] = q1;
            qs[(1, 1)] = q2;
            let mut row = SweepRow {
                q1,
                q2,
                k: None,
                closed_loop_eigenvalues: None,
                k_discrete: None,
                error: None,
            };
            match lqr(&plant.a, &plant.b, &qs, &r) {
                Ok(design) => {
                    row.k = Some(Gain(rows(&design.k)));
                    row.closed_loop_eigenvalues = Some(pairs(&design.closed_loop_eigenvalues));
                }
                Err(e) => row.error = Some(format!("LQR: {e}")),
            }
            if let Some(model) = &discrete_model {
                match dlqr(&model.f, &model.g, &widen(&qs, model.n_states()), &r) {
                    Ok(design) => row.k_discrete = Some(Gain(rows(&design.k))),
                    Err(e) => {
                        let text = format!("DLQR: {e}");
                        row.error = Some(match row.error.take() {
                            Some(previous) => format!("{previous}; {text}"),
                            None => text,
                        });
                    }
                }
            }
            sweep.push(row);
        }
        out.sweep = Some(sweep);
    }
    Ok(out)
}

impl DesignReport {
    /// Failures of the designs that were asked for. The base-Q designs do not count when a
    /// sweep was given (the sweep replaces Q₁₁ and Q₂₂, so the base Q may be incomplete).
    pub fn failures(&self) -> Vec<String> {
        let mut failures = Vec::new();
        match &self.sweep {
            Some(rows) => {
                for row in rows {
                    if let Some(e) = &row.error {
                        failures.push(format!("sweep q1 = {}, q2 = {}: {e}", row.q1, row.q2));
                    }
                }
            }
            None => {
                if let Some(e) = &self.lqr_error {
                    failures.push(format!("LQR: {e}"));
                }
                if let Some(e) = &self.dlqr_error {
                    failures.push(format!("DLQR: {e}"));
                }
            }
        }
        failures
    }
}

/// A number as the documents print it: four decimals, scientific outside [1e-4, 1e5).
pub fn format_number(x: f64) -> String {
    if x == 0.0 {
        return "0".to_string();
    }
    let magnitude = x.abs();
    if (1e-4..1e5).contains(&magnitude) {
        format!("{x:.4}")
    } else {
        format!("{x:.4e}")
    }
}

fn format_eigenvalue(v: &[f64; 2]) -> String {
    let [re, im] = *v;
    if im == 0.0 {
        format_number(re)
    } else if im > 0.0 {
        format!("{} + {}i", format_number(re), format_number(im))
    } else {
        format!("{} - {}i", format_number(re), format_number(-im))
    }
}

fn format_set(items: impl IntoIterator<Item = String>) -> String {
    format!("{{{}}}", items.into_iter().collect::<Vec<_>>().join("; "))
}

fn format_gain(gain: &Gain) -> String {
    let rows: Vec<String> = gain
        .0
        .iter()
        .map(|row| {
            row.iter()
                .map(|v| format_number(*v))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    format!("[{}]", rows.join("; "))
}

fn write_matrix(out: &mut String, name: &str, m: &[Vec<f64>]) {
    let cells: Vec<Vec<String>> = m
        .iter()
        .map(|row| row.iter().map(|v| format_number(*v)).collect())
        .collect();
    let width = cells.iter().flatten().map(String::len).max().unwrap_or(1);
    let _ = writeln!(out, "{name} =");
    for row in &cells {
        let line: Vec<String> = row.iter().map(|c| format!("{c:>width$}")).collect();
        let _ = writeln!(out, "    {}", line.join("  "));
    }
}

fn format_weight(m: &[Vec<f64>]) -> String {
    let diagonal = m
        .iter()
        .enumerate()
        .all(|(i, row)| row.iter().enumerate().all(|(j, v)| i == j || *v == 0.0));
    if m.len() == 1 {
        format!("{}", m[0][0])
    } else if diagonal {
        let entries: Vec<String> = (0..m.len()).map(|i| format!("{}", m[i][i])).collect();
        format!("diag({})", entries.join(", "))
    } else {
        let rows: Vec<String> = m
            .iter()
            .map(|row| {
                row.iter()
                    .map(|v| format!("{v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .collect();
        format!("[{}]", rows.join("; "))
    }
}

impl fmt::Display for DesignReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut out = String::new();
        let _ = writeln!(out, "plant: {} — {}", self.plant, self.description);
        if !self.parameters.is_empty() {
            let list: Vec<String> = self
                .parameters
                .iter()
                .map(|p| {
                    format!("{} = {} {}", p.name, p.value, p.unit)
                        .trim_end()
                        .to_string()
                })
                .collect();
            let _ = writeln!(out, "parameters: {}", list.join(", "));
        }
        let states: Vec<String> = self
            .state_names
            .iter()
            .zip(&self.state_units)
            .map(|(name, unit)| {
                if unit.is_empty() {
                    name.clone()
                } else {
                    format!("{name} [{unit}]")
                }
            })
            .collect();
        let _ = writeln!(out, "state:  x = [{}]", states.join(", "));
        let _ = writeln!(out, "input:  u = [{}]", self.input_names.join(", "));
        let _ = writeln!(out, "output: y = [{}]", self.output_names.join(", "));
        out.push('\n');
        write_matrix(&mut out, "A", &self.a);
        write_matrix(&mut out, "B", &self.b);
        write_matrix(&mut out, "C", &self.c);
        if self.d.iter().flatten().any(|v| *v != 0.0) {
            write_matrix(&mut out, "D", &self.d);
        }
        let _ = writeln!(
            out,
            "σ(A) = {}",
            format_set(self.open_loop_eigenvalues.iter().map(format_eigenvalue))
        );
        write_matrix(&mut out, "Q_R", &self.ctrb_matrix);
        write_matrix(&mut out, "Q_P", &self.obsv_matrix);
        let n = self.a.len();
        let verdict = |rank: usize, yes: &str, no: &str| {
            if rank == n {
                yes.to_string()
            } else {
                no.to_string()
            }
        };
        let _ = writeln!(
            out,
            "rank Q_R = {} of {n} ({}), rank Q_P = {} of {n} ({})",
            self.ctrb_rank,
            verdict(self.ctrb_rank, "controllable", "not controllable"),
            self.obsv_rank,
            verdict(self.obsv_rank, "observable", "not observable"),
        );
        let _ = writeln!(
            out,
            "    (SVD, singular values above max(rows, cols)·ε·σ_max = {:.1e} and {:.1e})",
            self.ctrb_rank_tolerance, self.obsv_rank_tolerance
        );
        out.push('\n');
        let _ = writeln!(
            out,
            "LQR, u = -k x: Q = {}, R = {}",
            format_weight(&self.q),
            format_weight(&self.r)
        );
        match (&self.k, &self.lqr_error) {
            (Some(k), _) => {
                let _ = writeln!(out, "k = {}", format_gain(k));
                if let Some(m) = &self.closed_loop_matrix {
                    write_matrix(&mut out, "A - Bk", m);
                }
                if let Some(eig) = &self.closed_loop_eigenvalues {
                    let _ = writeln!(
                        out,
                        "σ(A - Bk) = {}",
                        format_set(eig.iter().map(format_eigenvalue))
                    );
                }
                if let Some(res) = self.riccati_residual_continuous {
                    let _ = writeln!(out, "CARE relative residual = {res:.1e}");
                }
            }
            (None, Some(e)) => {
                let _ = writeln!(out, "not designed: {e}");
            }
            (None, None) => {}
        }
        if let Some(ts) = self.ts {
            out.push('\n');
            let delay = self.delay_steps.unwrap_or(0);
            if delay > 0 {
                let _ = writeln!(
                    out,
                    "Discrete (ZOH, Ts = {ts} s, input delay {delay} sample{}): state [{}]",
                    if delay == 1 { "" } else { "s" },
                    self.discrete_state_names
                        .as_deref()
                        .unwrap_or(&[])
                        .join(", ")
                );
            } else {
                let _ = writeln!(out, "Discrete (ZOH, Ts = {ts} s)");
            }
            if let Some(fm) = &self.f {
                write_matrix(&mut out, "F", fm);
            }
            if let Some(gm) = &self.g {
                write_matrix(&mut out, "G", gm);
            }
            if let Some(m) = &self.ctrb_matrix_discrete {
                write_matrix(&mut out, "Q_R", m);
            }
            if let Some(m) = &self.obsv_matrix_discrete {
                write_matrix(&mut out, "Q_P", m);
            }
            if let (Some(rq), Some(rp)) = (self.ctrb_rank_discrete, self.obsv_rank_discrete) {
                let size = self.f.as_ref().map_or(0, Vec::len);
                let _ = writeln!(out, "rank Q_R = {rq} of {size}, rank Q_P = {rp} of {size}");
            }
            match (&self.k_discrete, &self.dlqr_error) {
                (Some(k), _) => {
                    let _ = writeln!(out, "DLQR k = {}", format_gain(k));
                    if let Some(eig) = &self.closed_loop_eigenvalues_discrete {
                        let _ = writeln!(
                            out,
                            "σ(F - Gk) = {}",
                            format_set(eig.iter().map(format_eigenvalue))
                        );
                    }
                    if let Some(mags) = &self.closed_loop_eigenvalue_magnitudes_discrete {
                        let _ = writeln!(
                            out,
                            "|σ(F - Gk)| = {}",
                            format_set(mags.iter().map(|v| format_number(*v)))
                        );
                    }
                    if let Some(res) = self.riccati_residual_discrete {
                        let _ = writeln!(out, "DARE relative residual = {res:.1e}");
                    }
                }
                (None, Some(e)) => {
                    let _ = writeln!(out, "DLQR not designed: {e}");
                }
                (None, None) => {}
            }
        }
        if let Some(rows) = &self.sweep {
            out.push('\n');
            let inputs = self.input_names.len();
            let gains = n * inputs;
            let _ = writeln!(
                out,
                "Sensitivity: Q[1,1] = q1, Q[2,2] = q2, rest of Q = {}, R = {}",
                format_weight(&self.q),
                format_weight(&self.r)
            );
            let mut header = format!("{:>8} {:>8}", "q1", "q2");
            for i in 1..=gains {
                let _ = write!(header, " {:>10}", format!("K{i}"));
            }
            let _ = writeln!(out, "{header}");
            for row in rows {
                let mut line = format!("{:>8} {:>8}", row.q1, row.q2);
                match &row.k {
                    Some(k) => {
                        for v in k.0.iter().flatten() {
                            let _ = write!(line, " {:>10}", format_number(*v));
                        }
                    }
                    None => {
                        let _ = write!(line, "  {}", row.error.as_deref().unwrap_or("failed"));
                    }
                }
                let _ = writeln!(out, "{line}");
                if let Some(kd) = &row.k_discrete {
                    let _ = writeln!(out, "{:>17} k_discrete = {}", "", format_gain(kd));
                }
            }
        }
        f.write_str(out.trim_end())
    }
}
