//! Plots of a simulated run, laid out like document 000's figures 8 and 9: position and its
//! reference, pendulum angle and controller output against time (PNG or SVG by extension).

use std::path::Path;

use crate::SimOutcome;
use controller::plot::{Panel, PlotError, Series, Style, render};
use controller::telemetry::Phase;

/// Draw the response of `outcome` into `path` (`.png` or `.svg`).
///
/// # Errors
/// An unsupported extension or a drawing/IO failure.
pub fn response(path: &Path, config: &rig::Config, outcome: &SimOutcome) -> Result<(), PlotError> {
    let rows: Vec<_> = outcome
        .rows
        .iter()
        .filter(|r| r.phase != Phase::Enabling)
        .collect();
    let rotary = config.plant.kind == rig::PlantKind::Rotary;
    let (p, a) = (outcome.plan.position_index, outcome.plan.angle_index);
    let series = |label: &str, f: &dyn Fn(&controller::telemetry::Row) -> f64| Series {
        label: label.to_string(),
        points: rows.iter().map(|r| (r.time_s, f(r))).collect(),
        style: Style::Line,
    };
    let (position_title, scale) = if rotary {
        ("arm angle θ", 180.0 / std::f64::consts::PI)
    } else {
        ("cart position x", 1.0)
    };
    let mut position = Panel::new(
        position_title,
        "t [s]",
        if rotary { "θ [deg]" } else { "x [m]" },
    );
    position.series = vec![
        series("estimate", &|r| r.estimate[p] * scale),
        series("reference", &|r| r.reference * scale),
    ];
    let mut angle = Panel::new(
        if rotary {
            "pendulum angle α"
        } else {
            "pendulum angle φ"
        },
        "t [s]",
        "[deg]",
    );
    angle.series = vec![series("estimate", &|r| r.estimate[a].to_degrees())];
    let mut output = Panel::new(
        if rotary {
            "motor voltage u"
        } else {
            "controller output u"
        },
        "t [s]",
        "[V]",
    );
    output.series = vec![series("u", &|r| r.u)];
    render(path, (1000, 900), &[position, angle, output])
}
