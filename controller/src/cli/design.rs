//! `controller design`: models, LQR/DLQR and weight sweeps, printed like the source documents
//! or as one JSON object.
//!
//! All numerics live in the `design` crate; this module parses flags, reads a plant file if
//! one is named, and prints. Bad flags and designs without a solution exit with code 2 and a
//! one-line reason that names the offending value.

use std::process::ExitCode;

use anyhow::anyhow;
use design::{DMatrix, DesignError, DesignOptions, Plant, Weight};
use plant::{CartParams, RotaryPhysical};

use super::Failure;

/// Arguments of `controller design`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Plant: `cart` (document 000), `rotary` (document 001 as printed), `rotary-physical`
    /// (document 001's formulas), or a TOML file describing an LTI plant.
    #[arg(long, value_name = "PLANT", default_value = "cart")]
    pub plant: String,
    /// Model parameters, NAME=VALUE separated by commas. cart: l, T, K, g
    /// (e.g. l=0.3,T=0.02,K=1,g=9.81); rotary-physical: Mp, lp, r, g, Jp, Jeq, Km, Kt, Rm, Br, Bp.
    #[arg(long, value_name = "NAME=VALUE,...")]
    pub param: Vec<String>,
    /// State weight Q: a diagonal `1,0,1,0`, a full matrix with rows split by `;`
    /// (`1,0;0,1`), or one number times I. Default: the plant's (cart diag(1,0,1,0),
    /// rotary diag(25,25,1,1)).
    #[arg(long, value_name = "Q", allow_hyphen_values = true)]
    pub q: Option<String>,
    /// Input weight R, written like Q. Default 1.
    #[arg(long, value_name = "R", allow_hyphen_values = true)]
    pub r: Option<String>,
    /// Sample time in s: also print the ZOH model F, G and the DLQR design.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub ts: Option<f64>,
    /// Whole samples of input delay in the discrete model (1 for cyclic synchronous drives);
    /// F, G and k_discrete then include the stored inputs. Needs --ts.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub delay_steps: usize,
    /// Weight sweep `q1:q2,...`: each pair sets Q[1,1] and Q[2,2], the rest of Q as given.
    #[arg(long, value_name = "Q1:Q2,...")]
    pub sweep: Option<String>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Design for the plant of a rig configuration (e.g. the one `controller identify`
    /// wrote): its model, weights, sample time and drive delay, unless given here; then the
    /// gain the loop would run with it.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["plant", "param"])]
    pub config: Option<std::path::PathBuf>,
}

/// Run `controller design`.
pub fn run(mut args: Args) -> Result<ExitCode, Failure> {
    let config = args
        .config
        .as_deref()
        .map(|path| super::load_config(Some(path)))
        .transpose()?;
    let (plant, loop_plan) = match &config {
        Some(config) => {
            let plan = crate::plan::plan(config).map_err(Failure::usage)?;
            let c = &config.controller;
            if args.q.is_none() && !c.q.is_empty() {
                args.q = Some(c.q.iter().map(f64::to_string).collect::<Vec<_>>().join(","));
            }
            args.r = args.r.or_else(|| Some(c.r.to_string()));
            if args.ts.is_none() {
                args.ts = Some(plan.sample_period_s);
                args.delay_steps = plan.delay_steps;
            }
            (plan.plant.clone(), Some(plan))
        }
        None => (load_plant(&args.plant, &args.param)?, None),
    };
    let options = options(&args, &plant)?;
    let report = design::report(&plant, &options)
        .map_err(|e| Failure::usage(anyhow!("{}{e}", flag_for(&e, &args))))?;
    if args.json {
        let text = serde_json::to_string_pretty(&report)
            .map_err(|e| Failure::runtime(anyhow!("cannot write the report as JSON: {e}")))?;
        println!("{text}");
    } else {
        println!("{report}");
        if let Some(plan) = &loop_plan {
            let g = &plan.gains;
            println!(
                "the loop's gain with {}: k = {:?}{}{}",
                args.config
                    .as_deref()
                    .map_or(String::new(), |p| p.display().to_string()),
                g.state
                    .iter()
                    .map(|v| (v * 1e4).round() / 1e4)
                    .collect::<Vec<_>>(),
                g.delayed_input
                    .map(|k| format!(", k_u = {k:.4}"))
                    .unwrap_or_default(),
                g.integral
                    .map(|k| format!(", k_i = {k:.4}"))
                    .unwrap_or_default(),
            );
        }
    }
    match report.failures().first() {
        None => Ok(ExitCode::SUCCESS),
        Some(failure) => {
            let weights = match (&args.q, &args.r) {
                (Some(q), Some(r)) => format!("--q {q} --r {r}: "),
                (Some(q), None) => format!("--q {q}: "),
                (None, Some(r)) => format!("--r {r}: "),
                (None, None) => format!("--plant {}: ", args.plant),
            };
            Err(Failure::usage(anyhow!("{weights}{failure}")))
        }
    }
}

/// The flag an invalid-input error of the design comes from, as a message prefix.
fn flag_for(error: &DesignError, args: &Args) -> String {
    let what = match error {
        DesignError::QNotPsd { what, .. }
        | DesignError::RNotPd { what, .. }
        | DesignError::NotSymmetric { what, .. }
        | DesignError::Dimension { what, .. }
        | DesignError::NonFinite { what, .. } => what.as_str(),
        _ => "",
    };
    match (what, &args.q, &args.r) {
        ("Q", Some(q), _) => format!("--q {q}: "),
        ("R", _, Some(r)) => format!("--r {r}: "),
        _ => format!("--plant {}: ", args.plant),
    }
}

/// Build the named plant, or read it from a TOML file.
fn load_plant(name: &str, params: &[String]) -> Result<Plant, Failure> {
    let pairs = parse_params(params)?;
    let no_params = |what: &str| -> Result<(), Failure> {
        match pairs.first() {
            None => Ok(()),
            Some((key, _)) => Err(Failure::usage(anyhow!(
                "--param {key}: {what} takes no parameters"
            ))),
        }
    };
    let plant = match name {
        "cart" => {
            let mut p = CartParams::default();
            for (key, value) in &pairs {
                match key.as_str() {
                    "l" => p.length_m = *value,
                    "T" => p.servo_time_constant_s = *value,
                    "K" => p.servo_gain = *value,
                    "g" => p.gravity_m_s2 = *value,
                    _ => {
                        return Err(Failure::usage(anyhow!(
                            "--param {key}: unknown cart parameter (expected l, T, K or g)"
                        )));
                    }
                }
            }
            Plant::cart(p)
        }
        "rotary" => {
            no_params("the rotary plant is document 001's printed model and")?;
            Ok(Plant::rotary())
        }
        "rotary-physical" => {
            let mut p = RotaryPhysical::document_001();
            for (key, value) in &pairs {
                let field = match key.as_str() {
                    "Mp" => &mut p.pendulum_mass_kg,
                    "lp" => &mut p.pendulum_com_m,
                    "r" => &mut p.arm_length_m,
                    "g" => &mut p.gravity_m_s2,
                    "Jp" => &mut p.pendulum_inertia_kg_m2,
                    "Jeq" => &mut p.arm_inertia_kg_m2,
                    "Km" => &mut p.back_emf_v_s_rad,
                    "Kt" => &mut p.torque_constant_n_m_a,
                    "Rm" => &mut p.resistance_ohm,
                    "Br" => &mut p.arm_damping_n_m_s_rad,
                    "Bp" => &mut p.pendulum_damping_n_m_s_rad,
                    _ => {
                        return Err(Failure::usage(anyhow!(
                            "--param {key}: unknown rotary-physical parameter (expected Mp, lp, \
                             r, g, Jp, Jeq, Km, Kt, Rm, Br or Bp)"
                        )));
                    }
                };
                *field = *value;
            }
            Plant::rotary_physical(p)
        }
        path => {
            let text = std::fs::read_to_string(path).map_err(|e| {
                Failure::usage(anyhow!(
                    "--plant {path}: expected cart, rotary, rotary-physical or a readable TOML \
                     file ({e})"
                ))
            })?;
            no_params("a plant read from a file")?;
            Plant::from_toml_str(&text)
        }
    };
    plant.map_err(|e| {
        let flag = if pairs.is_empty() {
            format!("--plant {name}")
        } else {
            format!("--param {}", params.join(","))
        };
        Failure::usage(anyhow!("{flag}: {e}"))
    })
}

/// `l=0.3,T=0.02` (possibly over several `--param` flags) as name/value pairs.
fn parse_params(params: &[String]) -> Result<Vec<(String, f64)>, Failure> {
    let mut pairs = Vec::new();
    for item in params.iter().flat_map(|p| p.split(',')) {
        let item = item.trim();
        if item.is_empty() {
            continue;
        }
        let (key, value) = item
            .split_once('=')
            .ok_or_else(|| Failure::usage(anyhow!("--param {item}: expected NAME=VALUE")))?;
        let number: f64 = value
            .trim()
            .parse()
            .map_err(|_| Failure::usage(anyhow!("--param {item}: {value:?} is not a number")))?;
        pairs.push((key.trim().to_string(), number));
    }
    Ok(pairs)
}

/// A weight flag: one number, a diagonal list, or rows split by `;`.
fn parse_weight(flag: &str, text: &str, size: usize) -> Result<DMatrix<f64>, Failure> {
    let bad = |detail: String| Failure::usage(anyhow!("{flag} {text}: {detail}"));
    let number = |s: &str| -> Result<f64, Failure> {
        s.trim()
            .parse::<f64>()
            .map_err(|_| bad(format!("{:?} is not a number", s.trim())))
    };
    let rows: Vec<Vec<f64>> = text
        .split(';')
        .map(|row| {
            row.split(',')
                .map(number)
                .collect::<Result<Vec<f64>, Failure>>()
        })
        .collect::<Result<_, _>>()?;
    let weight = match rows.as_slice() {
        [only] if only.len() == 1 => Weight::Scalar(only[0]),
        [only] => Weight::Diagonal(only.clone()),
        _ => {
            let cols = rows[0].len();
            if rows.iter().any(|r| r.len() != cols) {
                return Err(bad(
                    "rows of a full matrix must have equal length".to_string()
                ));
            }
            Weight::Full(rows)
        }
    };
    weight
        .to_matrix(&flag.trim_start_matches('-').to_uppercase(), size)
        .map_err(|e| bad(e.to_string()))
}

/// `5:150,10:100` as (q1, q2) pairs.
fn parse_sweep(text: &str) -> Result<Vec<(f64, f64)>, Failure> {
    text.split(',')
        .map(|pair| {
            let bad = || Failure::usage(anyhow!("--sweep {pair}: expected q1:q2 with numbers"));
            let (q1, q2) = pair.split_once(':').ok_or_else(bad)?;
            let q1: f64 = q1.trim().parse().map_err(|_| bad())?;
            let q2: f64 = q2.trim().parse().map_err(|_| bad())?;
            Ok((q1, q2))
        })
        .collect()
}

fn options(args: &Args, plant: &Plant) -> Result<DesignOptions, Failure> {
    let q = args
        .q
        .as_deref()
        .map(|text| parse_weight("--q", text, plant.n_states()))
        .transpose()?;
    let r = args
        .r
        .as_deref()
        .map(|text| parse_weight("--r", text, plant.n_inputs()))
        .transpose()?;
    if let Some(ts) = args.ts {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(Failure::usage(anyhow!(
                "--ts {ts}: sample time must be > 0 s"
            )));
        }
    } else if args.delay_steps > 0 {
        return Err(Failure::usage(anyhow!(
            "--delay-steps {}: an input delay needs a sample time (--ts)",
            args.delay_steps
        )));
    }
    let sweep = args
        .sweep
        .as_deref()
        .map(parse_sweep)
        .transpose()?
        .unwrap_or_default();
    Ok(DesignOptions {
        q,
        r,
        ts: args.ts,
        delay_steps: args.delay_steps,
        sweep,
    })
}
