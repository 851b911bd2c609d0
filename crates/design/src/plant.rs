//! Plant models: the cart pendulum of document 000, the rotary (Furuta) pendulum of document 001
//! (printed numbers and physical derivation), and any LTI plant described in TOML.
//!
//! The physical parameters are the `plant` crate's types; this module only linearises them.

use nalgebra::DMatrix;
use plant::{CartParams, RotaryPhysical};
use serde::Deserialize;

use crate::error::{DesignError, Result};
use crate::linalg::{check_finite, check_shape, check_square};

/// A continuous-time LTI plant `ẋ = Ax + Bu`, `y = Cx + Du` with names for reports.
#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    /// Short name (`cart`, `rotary`, `rotary-physical`, or the TOML's `name`).
    pub name: String,
    /// One line saying what the model is and where it comes from.
    pub description: String,
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
    pub state_names: Vec<String>,
    pub input_names: Vec<String>,
    pub output_names: Vec<String>,
    /// SI unit of each state, e.g. `m/s`.
    pub state_units: Vec<String>,
    /// Model parameters for the report, `(name, value, unit)`.
    pub parameters: Vec<(String, f64, String)>,
    /// State weight used when the caller gives none.
    pub default_q: DMatrix<f64>,
    /// Input weight used when the caller gives none.
    pub default_r: DMatrix<f64>,
}

fn strings(names: &[&str]) -> Vec<String> {
    names.iter().map(|s| s.to_string()).collect()
}

fn require(name: &str, value: f64, ok: bool, expected: &str) -> Result<()> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(DesignError::Parameter {
            name: name.to_string(),
            value,
            expected: expected.to_string(),
        })
    }
}

fn diagonal(values: &[f64]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(values))
}

impl Plant {
    /// A plant from its matrices, with generic names (`x1`…, `u1`…, `y1`…), no units,
    /// `Q = I` and `R = I`. Pass `d = None` for a strictly proper plant.
    ///
    /// # Errors
    /// `Empty`, `Dimension` or `NonFinite` if the matrices do not form a plant.
    pub fn new(
        name: &str,
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: Option<DMatrix<f64>>,
    ) -> Result<Plant> {
        let n = check_square("A", &a)?;
        if b.ncols() == 0 {
            return Err(DesignError::Empty {
                what: "B".to_string(),
            });
        }
        check_shape("B", &b, n, b.ncols())?;
        check_shape("C", &c, c.nrows(), n)?;
        let d = d.unwrap_or_else(|| DMatrix::zeros(c.nrows(), b.ncols()));
        check_shape("D", &d, c.nrows(), b.ncols())?;
        for (what, m) in [("A", &a), ("B", &b), ("C", &c), ("D", &d)] {
            check_finite(what, m)?;
        }
        let numbered = |prefix: &str, count: usize| -> Vec<String> {
            (1..=count).map(|i| format!("{prefix}{i}")).collect()
        };
        Ok(Plant {
            name: name.to_string(),
            description: "LTI plant".to_string(),
            state_names: numbered("x", n),
            input_names: numbered("u", b.ncols()),
            output_names: numbered("y", c.nrows()),
            state_units: vec![String::new(); n],
            parameters: Vec::new(),
            default_q: DMatrix::identity(n, n),
            default_r: DMatrix::identity(b.ncols(), b.ncols()),
            a,
            b,
            c,
            d,
        })
    }

    /// Document 000's cart pendulum, state `[x, ẋ, φ, φ̇]`, input U, outputs `[x, φ]`:
    ///
    /// `A = [0 1 0 0; 0 −1/T 0 0; 0 0 0 1; 0 1/(lT) g/l 0]`, `B = [0; K/T; 0; −K/(lT)]`.
    ///
    /// Default weights `Q = diag(1, 0, 1, 0)`, `R = 1` (these reproduce the document's gains).
    ///
    /// # Errors
    /// `Parameter` if l, T or K is not positive and finite, or g is negative.
    ///
    /// The pendulum is the point mass of the document whatever `pendulum_model` says; the
    /// limits, the mass and the pivot friction play no part in the linear model.
    pub fn cart(params: CartParams) -> Result<Plant> {
        let (l, t, k, g) = (
            params.length_m,
            params.servo_time_constant_s,
            params.servo_gain,
            params.gravity_m_s2,
        );
        require("l", l, l > 0.0, "pendulum length must be > 0 m")?;
        require("T", t, t > 0.0, "servo time constant must be > 0 s")?;
        require("K", k, k != 0.0, "servo gain must be non-zero")?;
        require("g", g, g >= 0.0, "gravity must be >= 0 m/s²")?;
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(4, 4, &[
            0.0, 1.0, 0.0, 0.0,
            0.0, -1.0 / t, 0.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
            0.0, 1.0 / (l * t), g / l, 0.0,
        ]);
        let b = DMatrix::from_row_slice(4, 1, &[0.0, k / t, 0.0, -k / (l * t)]);
        #[rustfmt::skip]
        let c = DMatrix::from_row_slice(2, 4, &[
            1.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 1.0, 0.0,
        ]);
        Ok(Plant {
            name: "cart".to_string(),
            description: "cart pendulum on a velocity-servo linear motor (document 000)"
                .to_string(),
            a,
            b,
            c,
            d: DMatrix::zeros(2, 1),
            state_names: strings(&["x", "x_dot", "phi", "phi_dot"]),
            input_names: strings(&["U"]),
            output_names: strings(&["x", "phi"]),
            state_units: strings(&["m", "m/s", "rad", "rad/s"]),
            parameters: vec![
                ("l".to_string(), l, "m".to_string()),
                ("T".to_string(), t, "s".to_string()),
                ("K".to_string(), k, "(m/s)/V".to_string()),
                ("g".to_string(), g, "m/s²".to_string()),
            ],
            default_q: diagonal(&[1.0, 0.0, 1.0, 0.0]),
            default_r: DMatrix::identity(1, 1),
        })
    }

    /// Document 001's rotary pendulum as printed (the model of record), state
    /// `[θ, α, θ̇, α̇]`, input V_m, outputs `[θ, α]`. Default weights `Q = diag(25, 25, 1, 1)`, `R = 1`.
    pub fn rotary() -> Plant {
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(4, 4, &[
            0.0, 0.0, 1.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
            0.0, 77.26, -0.573, 0.0,
            0.0, 83.37, -0.244, 0.0,
        ]);
        let b = DMatrix::from_row_slice(4, 1, &[0.0, 0.0, 17.19, 7.31]);
        Self::rotary_shell(
            "rotary",
            "rotary (Furuta) pendulum, Quanser QNET, printed numeric model (document 001)",
            a,
            b,
            Vec::new(),
        )
    }

    /// Document 001's rotary pendulum derived from physical parameters by its Lagrange formulas:
    ///
    /// `J_T = J_eq·J_p + J_eq·M_p·l_p² + J_p·M_p·r²`, `G = K_t·K_m + B_r·R_m`,
    /// `A₃₂ = M_p²l_p²rg/J_T`, `A₃₃ = −(J_p + M_pl_p²)G/(J_T R_m)`, `A₃₄ = −M_pl_prB_p/J_T`,
    /// `A₄₂ = M_pl_pg(J_eq + M_pr²)/J_T`, `A₄₃ = −M_pl_prG/(J_T R_m)`,
    /// `A₄₄ = −(J_eq + M_pr²)B_p/J_T`, `B₃ = (J_p + M_pl_p²)K_t/(J_T R_m)`, `B₄ = M_pl_prK_t/(J_T R_m)`.
    ///
    /// With the document's own parameters this does **not** reproduce its printed A, B (A₃₂ ≈ 289.6
    /// against 77.26); [`Plant::rotary`] stays the model of record.
    ///
    /// # Errors
    /// `Parameter` if a mass, length, inertia or the resistance is not positive, or a damping,
    /// constant or g is negative.
    pub fn rotary_physical(params: RotaryPhysical) -> Result<Plant> {
        let p = params;
        require(
            "Mp",
            p.pendulum_mass_kg,
            p.pendulum_mass_kg > 0.0,
            "pendulum mass must be > 0 kg",
        )?;
        require(
            "lp",
            p.pendulum_com_m,
            p.pendulum_com_m > 0.0,
            "pendulum centre of mass must be > 0 m",
        )?;
        require(
            "r",
            p.arm_length_m,
            p.arm_length_m > 0.0,
            "arm length must be > 0 m",
        )?;
        require(
            "g",
            p.gravity_m_s2,
            p.gravity_m_s2 >= 0.0,
            "gravity must be >= 0 m/s²",
        )?;
        require(
            "Jp",
            p.pendulum_inertia_kg_m2,
            p.pendulum_inertia_kg_m2 > 0.0,
            "pendulum inertia must be > 0 kg·m²",
        )?;
        require(
            "Jeq",
            p.arm_inertia_kg_m2,
            p.arm_inertia_kg_m2 > 0.0,
            "arm inertia must be > 0 kg·m²",
        )?;
        require(
            "Km",
            p.back_emf_v_s_rad,
            p.back_emf_v_s_rad >= 0.0,
            "back-EMF constant must be >= 0",
        )?;
        require(
            "Kt",
            p.torque_constant_n_m_a,
            p.torque_constant_n_m_a > 0.0,
            "torque constant must be > 0",
        )?;
        require(
            "Rm",
            p.resistance_ohm,
            p.resistance_ohm > 0.0,
            "armature resistance must be > 0 Ω",
        )?;
        require(
            "Br",
            p.arm_damping_n_m_s_rad,
            p.arm_damping_n_m_s_rad >= 0.0,
            "arm damping must be >= 0",
        )?;
        require(
            "Bp",
            p.pendulum_damping_n_m_s_rad,
            p.pendulum_damping_n_m_s_rad >= 0.0,
            "pendulum damping must be >= 0",
        )?;
        let (mp, lp, r, g) = (
            p.pendulum_mass_kg,
            p.pendulum_com_m,
            p.arm_length_m,
            p.gravity_m_s2,
        );
        let (jp, jeq, km, kt, rm) = (
            p.pendulum_inertia_kg_m2,
            p.arm_inertia_kg_m2,
            p.back_emf_v_s_rad,
            p.torque_constant_n_m_a,
            p.resistance_ohm,
        );
        let (br, bp) = (p.arm_damping_n_m_s_rad, p.pendulum_damping_n_m_s_rad);
        let jt = jeq * jp + jeq * mp * lp * lp + jp * mp * r * r;
        let gm = kt * km + br * rm;
        let arm_total = jeq + mp * r * r;
        let pendulum_total = jp + mp * lp * lp;
        let coupling = mp * lp * r;
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(4, 4, &[
            0.0, 0.0, 1.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
            0.0, mp * mp * lp * lp * r * g / jt, -pendulum_total * gm / (jt * rm), -coupling * bp / jt,
            0.0, mp * lp * g * arm_total / jt, -coupling * gm / (jt * rm), -arm_total * bp / jt,
        ]);
        let b = DMatrix::from_row_slice(
            4,
            1,
            &[
                0.0,
                0.0,
                pendulum_total * kt / (jt * rm),
                coupling * kt / (jt * rm),
            ],
        );
        let parameters = vec![
            ("Mp".to_string(), mp, "kg".to_string()),
            ("lp".to_string(), lp, "m".to_string()),
            ("r".to_string(), r, "m".to_string()),
            ("g".to_string(), g, "m/s²".to_string()),
            ("Jp".to_string(), jp, "kg·m²".to_string()),
            ("Jeq".to_string(), jeq, "kg·m²".to_string()),
            ("Km".to_string(), km, "V·s/rad".to_string()),
            ("Kt".to_string(), kt, "N·m/A".to_string()),
            ("Rm".to_string(), rm, "Ω".to_string()),
            ("Br".to_string(), br, "N·m·s/rad".to_string()),
            ("Bp".to_string(), bp, "N·m·s/rad".to_string()),
        ];
        let plant = Self::rotary_shell(
            "rotary-physical",
            "rotary pendulum from document 001's Lagrange formulas and physical parameters \
             (does not match its printed A, B)",
            a,
            b,
            parameters,
        );
        for (what, m) in [("A", &plant.a), ("B", &plant.b)] {
            check_finite(what, m)?;
        }
        Ok(plant)
    }

    fn rotary_shell(
        name: &str,
        description: &str,
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        parameters: Vec<(String, f64, String)>,
    ) -> Plant {
        #[rustfmt::skip]
        let c = DMatrix::from_row_slice(2, 4, &[
            1.0, 0.0, 0.0, 0.0,
            0.0, 1.0, 0.0, 0.0,
        ]);
        Plant {
            name: name.to_string(),
            description: description.to_string(),
            a,
            b,
            c,
            d: DMatrix::zeros(2, 1),
            state_names: strings(&["theta", "alpha", "theta_dot", "alpha_dot"]),
            input_names: strings(&["V_m"]),
            output_names: strings(&["theta", "alpha"]),
            state_units: strings(&["rad", "rad", "rad/s", "rad/s"]),
            parameters,
            default_q: diagonal(&[25.0, 25.0, 1.0, 1.0]),
            default_r: DMatrix::identity(1, 1),
        }
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }

    /// Number of inputs.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }

    /// Number of outputs.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// Read an LTI plant from TOML.
    ///
    /// ```toml
    /// name = "double integrator"          # optional
    /// a = [[0, 1], [0, 0]]
    /// b = [0, 1]                          # a flat list is one column; or [[0], [1]]
    /// c = [[1, 0]]
    /// d = [[0]]                           # optional, zeros
    /// state_names = ["x", "v"]            # optional, x1, x2, …
    /// state_units = ["m", "m/s"]          # optional
    /// input_names = ["F"]                 # optional, u1, …
    /// output_names = ["x"]                # optional, y1, …
    /// q = [1, 0]                          # optional default Q: diagonal list or full matrix
    /// r = 1                               # optional default R: scalar, diagonal or full
    /// ```
    ///
    /// # Errors
    /// `Description` for malformed TOML, unknown keys, ragged matrices or name lists of the wrong
    /// length; `Dimension`/`NonFinite` as [`Plant::new`].
    pub fn from_toml_str(text: &str) -> Result<Plant> {
        let file: PlantFile =
            toml::from_str(text).map_err(|e| DesignError::Description(one_line(&e.to_string())))?;
        let a = rows_to_matrix("a", &file.a)?;
        let b = match &file.b {
            MatrixOrColumn::Column(column) => DMatrix::from_column_slice(column.len(), 1, column),
            MatrixOrColumn::Rows(rows) => rows_to_matrix("b", rows)?,
        };
        let c = rows_to_matrix("c", &file.c)?;
        let d = file
            .d
            .as_ref()
            .map(|rows| rows_to_matrix("d", rows))
            .transpose()?;
        let mut plant = Plant::new(file.name.as_deref().unwrap_or("plant"), a, b, c, d)?;
        plant.description = file
            .description
            .unwrap_or_else(|| "LTI plant from a TOML description".to_string());
        let n = plant.n_states();
        let replace = |what: &str, target: &mut Vec<String>, given: Option<Vec<String>>| {
            if let Some(given) = given {
                if given.len() != target.len() {
                    return Err(DesignError::Description(format!(
                        "{what} has {} entries, the plant needs {}",
                        given.len(),
                        target.len()
                    )));
                }
                *target = given;
            }
            Ok(())
        };
        replace("state_names", &mut plant.state_names, file.state_names)?;
        replace("state_units", &mut plant.state_units, file.state_units)?;
        replace("input_names", &mut plant.input_names, file.input_names)?;
        replace("output_names", &mut plant.output_names, file.output_names)?;
        if let Some(q) = file.q {
            plant.default_q = q.to_matrix("q", n)?;
        }
        if let Some(r) = file.r {
            plant.default_r = r.to_matrix("r", plant.n_inputs())?;
        }
        Ok(plant)
    }
}

fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The TOML layout read by [`Plant::from_toml_str`].
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantFile {
    name: Option<String>,
    description: Option<String>,
    a: Vec<Vec<f64>>,
    b: MatrixOrColumn,
    c: Vec<Vec<f64>>,
    d: Option<Vec<Vec<f64>>>,
    state_names: Option<Vec<String>>,
    state_units: Option<Vec<String>>,
    input_names: Option<Vec<String>>,
    output_names: Option<Vec<String>>,
    q: Option<Weight>,
    r: Option<Weight>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum MatrixOrColumn {
    Column(Vec<f64>),
    Rows(Vec<Vec<f64>>),
}

/// A weight matrix written as a scalar (times I), a diagonal list or a full matrix.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Weight {
    Scalar(f64),
    Diagonal(Vec<f64>),
    Full(Vec<Vec<f64>>),
}

impl Weight {
    /// The `size × size` matrix this weight stands for.
    ///
    /// # Errors
    /// `Dimension` if a list or matrix has the wrong size, `Description` for a ragged matrix.
    pub fn to_matrix(&self, what: &str, size: usize) -> Result<DMatrix<f64>> {
        let m = match self {
            Weight::Scalar(s) => DMatrix::identity(size, size) * *s,
            Weight::Diagonal(values) => {
                if values.len() != size {
                    return Err(DesignError::Dimension {
                        what: format!("{what} (diagonal)"),
                        expected_rows: size,
                        expected_cols: 1,
                        rows: values.len(),
                        cols: 1,
                    });
                }
                diagonal(values)
            }
            Weight::Full(rows) => rows_to_matrix(what, rows)?,
        };
        check_shape(what, &m, size, size)?;
        check_finite(what, &m)?;
        Ok(m)
    }
}

fn rows_to_matrix(what: &str, rows: &[Vec<f64>]) -> Result<DMatrix<f64>> {
    let cols = rows.first().map_or(0, Vec::len);
    if let Some((i, row)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
        return Err(DesignError::Description(format!(
            "{what}: row {} has {} entries, row 1 has {cols}",
            i + 1,
            row.len()
        )));
    }
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Ok(DMatrix::from_row_slice(rows.len(), cols, &flat))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cart_matrices_follow_the_parameters() {
        let p = Plant::cart(CartParams {
            length_m: 0.3,
            servo_time_constant_s: 0.02,
            servo_gain: 2.0,
            gravity_m_s2: 9.81,
            ..CartParams::default()
        })
        .unwrap();
        assert_eq!(p.a[(1, 1)], -50.0);
        assert!((p.a[(3, 1)] - 1.0 / (0.3 * 0.02)).abs() < 1e-12);
        assert!((p.a[(3, 2)] - 9.81 / 0.3).abs() < 1e-12);
        assert_eq!(p.b[(1, 0)], 100.0);
        assert!((p.b[(3, 0)] + 2.0 / (0.3 * 0.02)).abs() < 1e-12);
    }

    #[test]
    fn cart_rejects_bad_parameters() {
        let e = Plant::cart(CartParams {
            servo_time_constant_s: 0.0,
            ..CartParams::default()
        })
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "parameter T = 0: servo time constant must be > 0 s"
        );
        let e = Plant::cart(CartParams {
            length_m: f64::NAN,
            ..CartParams::default()
        })
        .unwrap_err();
        assert!(matches!(e, DesignError::Parameter { ref name, .. } if name == "l"));
    }

    #[test]
    fn measured_inertia_matches_document() {
        // 001 prints J_p = 1.780324e-4 kg·m² for f = 3 / 1.25 s.
        let jp = RotaryPhysical::default().pendulum_inertia_kg_m2;
        assert!((jp - 1.780324e-4).abs() < 5e-11, "{jp}");
        // And its theoretical formula gives 1.479e-3, not the printed 6.9757e-4.
        let theory = plant::rotary::theoretical_pendulum_inertia(0.008, 0.171, 0.019, 0.190);
        assert!((theory - 1.4794e-3).abs() < 1e-7, "{theory}");
    }

    #[test]
    fn toml_plant_round_trip() {
        let p = Plant::from_toml_str(
            r#"
            name = "double integrator"
            a = [[0, 1], [0, 0]]
            b = [0, 1]
            c = [[1, 0]]
            state_names = ["x", "v"]
            state_units = ["m", "m/s"]
            q = [1, 0.5]
            r = 2
            "#,
        )
        .unwrap();
        assert_eq!(p.name, "double integrator");
        assert_eq!(p.b, DMatrix::from_column_slice(2, 1, &[0.0, 1.0]));
        assert_eq!(p.d, DMatrix::zeros(1, 1));
        assert_eq!(p.default_q[(1, 1)], 0.5);
        assert_eq!(p.default_r[(0, 0)], 2.0);
        assert_eq!(p.input_names, vec!["u1".to_string()]);
    }

    #[test]
    fn toml_errors_name_the_problem() {
        let e = Plant::from_toml_str("a = [[0, 1], [0]]\nb = [0, 1]\nc = [[1, 0]]").unwrap_err();
        assert!(e.to_string().contains("a: row 2 has 1 entries"), "{e}");
        let e =
            Plant::from_toml_str("a = [[0, 1], [0, 0]]\nb = [0, 1, 2]\nc = [[1, 0]]").unwrap_err();
        assert_eq!(e.to_string(), "B must be 2×1, got 3×1");
        let e = Plant::from_toml_str("a = [[0]]\nb = [1]\nc = [[1]]\nbogus = 1").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e =
            Plant::from_toml_str("a = [[0]]\nb = [1]\nc = [[1]]\nstate_names = []").unwrap_err();
        assert!(e.to_string().contains("state_names has 0 entries"), "{e}");
    }
}
