//! The report: one set of figures, serialised as JSON or rendered as text tables.

use std::fmt::Write as _;

use serde::Serialize;

use crate::cycle::CycleReport;
use crate::load::ModeLoad;
use crate::rta::Bound;
use crate::stats::DistributionSummary;

/// Everything the analysis found.
#[derive(Debug, Clone, Serialize)]
pub struct TimingReport {
    pub input: InputReport,
    /// Nominal bit rate used, bit/s.
    pub bitrate: u32,
    /// CAN FD data bit rate used, bit/s.
    pub data_bitrate: u32,
    pub interfaces: Vec<IfaceReport>,
    /// The control cycle, when a SYNC was seen.
    pub cycle: Option<CycleSection>,
}

/// What the input held.
#[derive(Debug, Clone, Default, Serialize)]
pub struct InputReport {
    pub lines: u64,
    /// Frames analysed.
    pub frames: u64,
    /// Frames of other interfaces than the one asked for.
    pub filtered: u64,
    /// Frames that came after a later-stamped one and were put back in timestamp order.
    pub reordered: u64,
    pub blank: u64,
    /// Comments and error-frame explanation lines.
    pub annotations: u64,
    pub malformed: u64,
    /// Frames without a timestamp (console output of plain `candump`), which cannot be timed.
    #[serde(skip_serializing_if = "is_zero")]
    pub untimed_frames: u64,
    /// The first malformed lines.
    pub malformed_examples: Vec<Malformed>,
    pub capture_loss: CaptureLoss,
    /// How relative timestamps were read: `absolute` or `delta`.
    pub timestamps: &'static str,
    pub first_s: Option<f64>,
    pub last_s: Option<f64>,
    pub duration_s: Option<f64>,
}

/// What a timing analysis needs that a log without timestamps does not have.
pub const UNTIMED: &str = "timing analysis needs candump -l, -L or -t (-ta, -td, -tz, -tA)";

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// A line that could not be read.
#[derive(Debug, Clone, Serialize)]
pub struct Malformed {
    pub line: u64,
    pub reason: String,
    /// The line (at most 120 bytes).
    pub text: String,
}

/// Frames the capture lost (`DROPCOUNT` lines).
#[derive(Debug, Clone, Default, Serialize)]
pub struct CaptureLoss {
    pub events: u64,
    pub frames_dropped: u64,
    pub examples: Vec<DropExample>,
}

/// One `DROPCOUNT` line.
#[derive(Debug, Clone, Serialize)]
pub struct DropExample {
    pub line: u64,
    pub iface: Option<String>,
    pub dropped: u64,
    pub total: Option<u64>,
    /// Time of the last frame before it, in s.
    pub after_s: Option<f64>,
}

/// One interface.
#[derive(Debug, Clone, Serialize)]
pub struct IfaceReport {
    pub name: String,
    pub frames: u64,
    pub error_frames: u64,
    pub fd_frames: u64,
    /// Frames of identifiers beyond the tracking limit (in the bus load only).
    pub untracked_frames: u64,
    pub first_s: f64,
    pub last_s: f64,
    pub duration_s: f64,
    /// Bus load in the three stuffing modes: none, worst-case, exact.
    pub load: Vec<ModeLoad>,
    pub ids: Vec<IdReport>,
    /// Worst-case response-time analysis of the periodic classic messages.
    pub response_times: Vec<ResponseRow>,
    /// Σ C/T of the analysed messages.
    pub utilisation: Option<f64>,
    /// Messages whose measured worst case exceeds their bound, one sentence each.
    pub findings: Vec<String>,
    /// Exact-stuffing load per second `(s, fraction)`; for plots, not serialised.
    #[serde(skip)]
    pub load_series: Vec<(f64, f64)>,
}

/// One identifier.
#[derive(Debug, Clone, Serialize)]
pub struct IdReport {
    pub id: u32,
    pub extended: bool,
    /// `data`, `remote`, `fd`, `classic+fd` or `error`.
    pub kind: &'static str,
    pub count: u64,
    pub first_s: f64,
    pub last_s: f64,
    /// Time between consecutive frames.
    pub period_us: Option<DistributionSummary>,
    /// Frames with a timestamp before the previous one of the identifier.
    pub out_of_order: u64,
    /// Payload bytes in total.
    pub bytes: u64,
    pub min_len: u8,
    pub max_len: u8,
    pub load: IdLoad,
}

/// An identifier's share of the bus time, per stuffing mode.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct IdLoad {
    pub none: Option<f64>,
    pub worst_case: Option<f64>,
    pub exact: Option<f64>,
}

/// One message of the response-time analysis.
#[derive(Debug, Clone, Serialize)]
pub struct ResponseRow {
    pub id: u32,
    pub extended: bool,
    /// Period T (median observed period).
    pub period_us: f64,
    /// Release jitter J: the latest release the log shows, after the cycle's SYNC for the
    /// messages the cycle expects, after the grid slot for the others (SYNC included); seen
    /// where a frame started on an idle bus.
    pub jitter_us: f64,
    /// Whether the bound is within the deadline (`R ≤ D`; `schedulable` says the same).
    pub within_deadline: bool,
    /// Whether the measured worst case is within the bound (`None`: no bound or no
    /// measurement).
    pub measured_within_bound: Option<bool>,
    #[serde(flatten)]
    pub bound: Bound,
    /// Deadline D = T.
    pub deadline_us: f64,
    /// The measured worst case (see `measured_basis`).
    pub measured_us: Option<f64>,
    /// `sync-latency`: largest SYNC → frame latency; `grid`: latest end against the message's
    /// own grid of period T, through the frame that started the earliest against it.
    pub measured_basis: &'static str,
}

/// The cycle analysis and the interface it ran on.
#[derive(Debug, Clone, Serialize)]
pub struct CycleSection {
    pub iface: String,
    #[serde(flatten)]
    pub figures: CycleReport,
}

/// `080` for a standard identifier, `12345678` for an extended one (candump's spelling).
pub fn format_id(id: u32, extended: bool) -> String {
    if extended {
        format!("{id:08X}")
    } else {
        format!("{id:03X}")
    }
}

fn opt(value: Option<f64>, decimals: usize) -> String {
    match value {
        Some(v) => format!("{v:.decimals$}"),
        None => "-".to_owned(),
    }
}

fn percent(value: Option<f64>) -> String {
    match value {
        Some(v) => format!("{:.2}%", v * 100.0),
        None => "-".to_owned(),
    }
}

impl TimingReport {
    /// The report as text tables.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        self.write_input(&mut out);
        if let Some(cycle) = &self.cycle {
            write_cycle(&mut out, cycle);
        } else {
            let _ = writeln!(out, "\nControl cycle: no SYNC seen.");
        }
        for iface in &self.interfaces {
            self.write_iface(&mut out, iface);
        }
        out
    }

    fn write_input(&self, out: &mut String) {
        let i = &self.input;
        let _ = writeln!(
            out,
            "Input: {} lines, {} frames{}, {} malformed, {} blank/annotation; timestamps {}; {} s",
            i.lines,
            i.frames,
            match (i.filtered, i.reordered) {
                (0, 0) => String::new(),
                (f, 0) => format!(" ({f} of other interfaces skipped)"),
                (0, r) => format!(" ({r} put back in timestamp order)"),
                (f, r) =>
                    format!(" ({f} of other interfaces skipped, {r} put back in timestamp order)"),
            },
            i.malformed,
            i.blank + i.annotations,
            i.timestamps,
            opt(i.duration_s, 3)
        );
        if i.untimed_frames > 0 {
            let _ = writeln!(
                out,
                "  {} frames without a timestamp skipped: {UNTIMED}",
                i.untimed_frames
            );
        }
        for m in &i.malformed_examples {
            let _ = writeln!(out, "  line {}: {}: {}", m.line, m.reason, m.text);
        }
        if i.malformed > i.malformed_examples.len() as u64 {
            let _ = writeln!(
                out,
                "  ... {} more malformed lines",
                i.malformed - i.malformed_examples.len() as u64
            );
        }
        let loss = &i.capture_loss;
        if loss.events > 0 {
            let _ = writeln!(
                out,
                "CAPTURE LOSS: {} frames dropped by the capture socket ({} DROPCOUNT lines)",
                loss.frames_dropped, loss.events
            );
            for d in &loss.examples {
                let _ = writeln!(
                    out,
                    "  line {}: {} dropped on {} after t = {} s",
                    d.line,
                    d.dropped,
                    d.iface.as_deref().unwrap_or("?"),
                    opt(d.after_s, 6)
                );
            }
        }
    }

    fn write_iface(&self, out: &mut String, iface: &IfaceReport) {
        let _ = writeln!(
            out,
            "\nInterface {}: {} frames ({} error, {} FD) over {:.3} s",
            iface.name, iface.frames, iface.error_frames, iface.fd_frames, iface.duration_s
        );
        if iface.untracked_frames > 0 {
            let _ = writeln!(
                out,
                "  {} frames of identifiers beyond the tracking limit (counted in the load only)",
                iface.untracked_frames
            );
        }
        let _ = writeln!(
            out,
            "\nBus load at {} bit/s{}:",
            self.bitrate,
            if self.data_bitrate != self.bitrate {
                format!(" (FD data {} bit/s)", self.data_bitrate)
            } else {
                String::new()
            }
        );
        let _ = writeln!(
            out,
            "  {:<11} {:>12} {:>8} {:>8} {:>8} {:>8} {:>8}  peak second",
            "stuffing", "bits", "overall", "mean/s", "p50/s", "p99/s", "max/s"
        );
        for mode in &iface.load {
            let ps = mode.per_second;
            let _ = writeln!(
                out,
                "  {:<11} {:>12} {:>8} {:>8} {:>8} {:>8} {:>8}  {}",
                mode.stuffing,
                mode.bits,
                percent(mode.overall),
                percent(ps.map(|s| s.mean)),
                percent(ps.map(|s| s.p50)),
                percent(ps.map(|s| s.p99)),
                percent(ps.map(|s| s.max)),
                opt(mode.peak_second_s, 0)
            );
        }

        let _ = writeln!(
            out,
            "\nIdentifiers (periods in µs; load with exact stuffing):"
        );
        let _ = writeln!(
            out,
            "  {:<8} {:<6} {:>9} {:>10} {:>9} {:>10} {:>10} {:>10} {:>10} {:>4} {:>10} {:>7}  first/last s",
            "id",
            "kind",
            "count",
            "mean",
            "std",
            "min",
            "p50",
            "p99",
            "max",
            "len",
            "bytes",
            "load"
        );
        for id in &iface.ids {
            let p = id.period_us;
            let len = if id.min_len == id.max_len {
                format!("{}", id.max_len)
            } else {
                format!("{}-{}", id.min_len, id.max_len)
            };
            let _ = writeln!(
                out,
                "  {:<8} {:<6} {:>9} {:>10} {:>9} {:>10} {:>10} {:>10} {:>10} {:>4} {:>10} {:>7}  {:.6} / {:.6}",
                format_id(id.id, id.extended),
                id.kind,
                id.count,
                opt(p.map(|s| s.mean), 1),
                opt(p.map(|s| s.std), 1),
                opt(p.map(|s| s.min), 1),
                opt(p.map(|s| s.p50), 1),
                opt(p.map(|s| s.p99), 1),
                opt(p.map(|s| s.max), 1),
                len,
                id.bytes,
                percent(id.load.exact),
                id.first_s,
                id.last_s
            );
        }

        if !iface.response_times.is_empty() {
            let _ = writeln!(
                out,
                "\nWorst-case response times (Davis, Burns, Bril, Lukkien 2007; µs; U = {}):",
                opt(iface.utilisation, 3)
            );
            let _ = writeln!(
                out,
                "  {:<8} {:>9} {:>8} {:>7} {:>8} {:>3} {:>9} {:>9} {:>10} {:>12}  basis",
                "id", "T", "J", "C", "B", "q", "bound R", "measured", "R<=D", "measured<=R"
            );
            for row in &iface.response_times {
                let b = &row.bound;
                let within_deadline = match (b.response_us, row.within_deadline) {
                    (None, _) => "unbounded",
                    (Some(_), true) => "yes",
                    (Some(_), false) => "MISS",
                };
                let within_bound = match row.measured_within_bound {
                    None => "-",
                    Some(true) => "yes",
                    Some(false) => "EXCEEDED",
                };
                let _ = writeln!(
                    out,
                    "  {:<8} {:>9.1} {:>8.1} {:>7.1} {:>8.1} {:>3} {:>9} {:>9} {:>10} {:>12}  {}",
                    format_id(row.id, row.extended),
                    row.period_us,
                    row.jitter_us,
                    b.transmission_us,
                    b.blocking_us,
                    b.instances,
                    opt(b.response_us, 1),
                    opt(row.measured_us, 1),
                    within_deadline,
                    within_bound,
                    row.measured_basis
                );
            }
            let _ = writeln!(
                out,
                "  J: latest release seen (a frame started on an idle bus) after the SYNC \
                 (sync-latency) or the message's own grid slot (grid)"
            );
            for finding in &iface.findings {
                let _ = writeln!(out, "  FINDING: {finding}");
            }
        }
    }
}

fn write_cycle(out: &mut String, section: &CycleSection) {
    let c = &section.figures;
    let _ = writeln!(
        out,
        "\nControl cycle on {} (SYNC {}, Ts = {} µs):",
        section.iface,
        format_id(c.sync_id, false),
        c.nominal_period_us
    );
    let _ = writeln!(
        out,
        "  SYNCs {} ({} with counter), lost {}, duplicate {}, skipped grid slots {}",
        c.syncs, c.syncs_with_counter, c.lost_syncs, c.duplicate_syncs, c.skipped_slots
    );
    let _ = writeln!(out, "  {:<22} {}", "", header());
    if let Some(p) = c.period_us {
        let _ = writeln!(out, "  {:<22} {}", "SYNC period", row(&p));
    }
    if let Some(l) = c.lateness_us {
        let _ = writeln!(out, "  {:<22} {}", "SYNC lateness (grid)", row(&l));
    }
    let _ = writeln!(
        out,
        "  SYNC jitter (peak-to-peak lateness) {} µs, largest |period − Ts| {} µs, drift {} ppm",
        opt(c.jitter_us, 1),
        opt(c.period_deviation_us, 1),
        opt(c.drift_ppm, 1)
    );
    if c.out_of_order > 0 {
        let _ = writeln!(
            out,
            "  {} frames before their SYNC (ignored)",
            c.out_of_order
        );
    }
    let _ = writeln!(out, "\n  Latency SYNC → message (µs):");
    let _ = writeln!(
        out,
        "  {:<22} {}  {:>7} {:>7} {:>7} {:>7} {:>5}",
        "",
        header(),
        "cycles",
        "missing",
        "dup",
        "gap",
        "over"
    );
    for s in &c.streams {
        let label = format!("{} {}", format_id(s.id, false), s.role.name());
        let figures = match s.latency_us {
            Some(l) => row(&l),
            None => format!("{:>60}", "never seen"),
        };
        let _ = writeln!(
            out,
            "  {:<22} {}  {:>7} {:>7} {:>7} {:>7} {:>5}",
            label,
            figures,
            s.cycles,
            s.missing,
            s.duplicates,
            s.gap_cycles,
            s.over_limit.map_or("-".to_owned(), |n| n.to_string())
        );
    }
    for s in &c.streams {
        if let Some(worst) = s
            .worst
            .first()
            .filter(|_| s.worst.len() > 1 || s.missing > 0)
        {
            let _ = writeln!(
                out,
                "  {} {}: worst {} µs at SYNC t = {:.6} s (counter {})",
                format_id(s.id, false),
                s.role.name(),
                opt(worst.latency_us, 1),
                worst.sync_s,
                worst.counter.map_or("-".to_owned(), |c| c.to_string())
            );
        }
        for m in &s.missing_examples {
            let _ = writeln!(
                out,
                "  {} {}: missing in the cycle of SYNC t = {:.6} s (counter {})",
                format_id(s.id, false),
                s.role.name(),
                m.sync_s,
                m.counter.map_or("-".to_owned(), |c| c.to_string())
            );
        }
    }
}

fn header() -> String {
    format!(
        "{:>9} {:>9} {:>8} {:>9} {:>9} {:>9} {:>9}",
        "count", "mean", "std", "min", "p50", "p99", "max"
    )
}

fn row(s: &DistributionSummary) -> String {
    format!(
        "{:>9} {:>9.1} {:>8.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
        s.count, s.mean, s.std, s.min, s.p50, s.p99, s.max
    )
}
