//! `controller timing`: timing analysis of a candump log.
//!
//! Reads a log (a file, `-` for standard input, gzip-compressed or not, detected from its
//! first bytes), streams it through [`timing::Analyzer`] and prints the report as text tables
//! or `--json`; `--plot FILE` draws the latency histogram, the SYNC lateness over time and the
//! bus load per second. `--max-latency`, `--max-jitter` and `--max-load` make it exit 1 when
//! the log exceeds them (after printing the report), so scripts can gate on the result. The
//! response-time table gives two verdicts per message, the bound within the deadline and the
//! measured worst case within the bound; a bound below a measured worst case is printed as a
//! finding (and listed in the JSON's `findings`) without changing the exit status.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::anyhow;
use serde::Serialize;
use timing::report::format_id;
use timing::{AnalysisConfig, Analyzer, CycleSpec, TimeFormat, TimingReport};

use super::Failure;
use crate::plot::{self, Bars, Panel, Series, Style};

/// Arguments of `controller timing`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// candump log: `candump -l`/`-L` format or the text of `candump -ta`/`-td`/`-tz`; `-` reads
    /// standard input; gzip-compressed input is recognised by its content.
    #[arg(value_name = "LOG")]
    pub log: PathBuf,
    /// With `--hop`: the other side's log, when each side was logged on its own (`candump -L
    /// IF_A` and `candump -L IF_B` on one host, or on hosts whose clocks agree); each log in
    /// time order, the two are read merged by time.
    #[arg(value_name = "LOG2", requires = "hop")]
    pub other_side: Option<PathBuf>,
    /// Rig configuration (TOML): SYNC and PDO COB-IDs, Ts and the bit rate come from it; the
    /// options below override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Nominal bit rate in bit/s (default: the configuration's, else 1000000).
    #[arg(long)]
    pub bitrate: Option<u32>,
    /// CAN FD data-phase bit rate in bit/s for frames with BRS (default: the nominal one).
    #[arg(long)]
    pub data_bitrate: Option<u32>,
    /// Nominal SYNC period, e.g. `10ms` (default: the configuration's, else 10 ms).
    #[arg(long, value_parser = parse_duration)]
    pub ts: Option<Duration>,
    /// SYNC COB-ID in hex (default 080).
    #[arg(long, value_parser = parse_cob_id)]
    pub sync_id: Option<u32>,
    /// Encoder TPDO COB-IDs in hex, comma-separated (default 182,183).
    #[arg(long, value_parser = parse_cob_id, value_delimiter = ',')]
    pub encoder_ids: Option<Vec<u32>>,
    /// Drive TPDO COB-IDs in hex, comma-separated (default 181,281).
    #[arg(long, value_parser = parse_cob_id, value_delimiter = ',')]
    pub drive_tpdo_ids: Option<Vec<u32>>,
    /// Command RPDO COB-ID in hex (default 201).
    #[arg(long, value_parser = parse_cob_id)]
    pub command_id: Option<u32>,
    /// Analyse only this interface (default: all; the cycle runs on the first that has SYNC).
    #[arg(long)]
    pub iface: Option<String>,
    /// How small text-form timestamps are read: `delta` for `candump -td`, `absolute` for
    /// `-tz`, `auto` to tell them apart from the log.
    #[arg(long, value_enum, default_value_t = Timestamps::Auto)]
    pub timestamps: Timestamps,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Draw the latency histogram, SYNC lateness and bus load into FILE (.png or .svg).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Exit 1 if any SYNC → message latency exceeds this (or a message misses a cycle).
    #[arg(long, value_parser = parse_duration)]
    pub max_latency: Option<Duration>,
    /// Exit 1 if the SYNC jitter (peak-to-peak lateness on the ideal grid) exceeds this.
    #[arg(long, value_parser = parse_duration)]
    pub max_jitter: Option<Duration>,
    /// Exit 1 if the bus load of any whole second (or of the whole log, if shorter) exceeds
    /// this fraction, e.g. 0.6.
    #[arg(long)]
    pub max_load: Option<f64>,
    /// Stuffing mode `--max-load` checks.
    #[arg(long, value_enum, default_value_t = LoadStuffing::Exact)]
    pub load_stuffing: LoadStuffing,
    /// Report the hop a CAN gateway adds between interfaces IF_A and IF_B instead (a log of
    /// both sides, e.g. `candump -L any`, or one log per side as LOG and LOG2): each frame
    /// paired with its copy on the other side, the latency p50/p99/max per direction and
    /// message class, frames not forwarded.
    #[arg(long, value_name = "IF_A,IF_B", value_parser = parse_hop)]
    pub hop: Option<(String, String)>,
    /// With `--hop`: the longest hop taken as a forward; an older unpaired frame was not
    /// forwarded.
    #[arg(long, value_parser = parse_duration, default_value = "100ms")]
    pub max_hop: Duration,
}

/// `--hop IF_A,IF_B`: two different interface names.
///
/// # Errors
/// A message naming the text and the expected form.
pub fn parse_hop(text: &str) -> Result<(String, String), String> {
    let expected = || format!("{text:?}: expected two interface names, e.g. vcan0,vxcan1");
    let (a, b) = text.split_once(',').ok_or_else(expected)?;
    let (a, b) = (a.trim(), b.trim());
    if a == b
        || timing::parse::Iface::new(a.as_bytes()).is_none()
        || timing::parse::Iface::new(b.as_bytes()).is_none()
    {
        return Err(expected());
    }
    Ok((a.to_owned(), b.to_owned()))
}

/// `controller timing LOG --hop IF_A,IF_B`: the hop report.
fn run_hop(args: &Args, (a, b): &(String, String)) -> Result<ExitCode, Failure> {
    let iface = |name: &str| {
        timing::parse::Iface::new(name.as_bytes())
            .ok_or_else(|| Failure::usage(anyhow!("--hop {name:?}: not an interface name")))
    };
    let config = timing::hop::HopConfig {
        max_hop_ns: u64::try_from(args.max_hop.as_nanos()).unwrap_or(u64::MAX),
    };
    let mut hop = timing::hop::HopAnalyzer::new(iface(a)?, iface(b)?, config);
    if let Some(other) = &args.other_side {
        let sides = [
            MergeSide::new(&args.log, BufReader::new(open_input(&args.log)?)),
            MergeSide::new(other, BufReader::new(open_input(other)?)),
        ];
        push_merged(&mut hop, sides)?;
    } else {
        let mut input = open_input(&args.log)?;
        let mut lines = timing::parse::LineSplitter::default();
        let mut buffer = vec![0u8; 256 * 1024];
        loop {
            match input.read(&mut buffer) {
                Ok(0) => break,
                Ok(n) => lines.push(&buffer[..n], |line, _| hop.push_line(line)),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    return Err(Failure::runtime(anyhow!("{}: {e}", args.log.display())));
                }
            }
        }
        lines.finish(|line, _| hop.push_line(line));
    }
    let report = hop.finish();
    if args.json {
        let text = serde_json::to_string_pretty(&report)
            .map_err(|e| Failure::runtime(anyhow!("writing JSON: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", report.to_text());
    }
    let frames: u64 = report
        .directions
        .iter()
        .map(|d| d.figures.forwarded + d.figures.not_forwarded)
        .sum();
    if frames == 0 {
        let logs = match &args.other_side {
            Some(other) => format!("{} and {}", args.log.display(), other.display()),
            None => args.log.display().to_string(),
        };
        return Err(Failure::runtime(anyhow!(
            "{logs}: no timed frame on {a} or {b}"
        )));
    }
    Ok(ExitCode::SUCCESS)
}

/// One side's log in a merge by time: the reader and its next timed frame.
struct MergeSide<'a, R> {
    path: &'a Path,
    reader: R,
    line: Vec<u8>,
    next: Option<timing::parse::Record>,
}

impl<'a, R: BufRead> MergeSide<'a, R> {
    fn new(path: &'a Path, reader: R) -> Self {
        MergeSide {
            path,
            reader,
            line: Vec::new(),
            next: None,
        }
    }

    /// Read on to the next frame with an absolute time; every other line on the way (not a
    /// frame, malformed, relative time, too long) goes to `hop` to be counted as it would be
    /// in one log.
    fn advance(&mut self, hop: &mut timing::hop::HopAnalyzer) -> Result<(), Failure> {
        use timing::parse::{MAX_LINE, Parsed, Record, TimeKind, parse_into};
        let limit = MAX_LINE as u64 + 1;
        let io = |e: std::io::Error| Failure::runtime(anyhow!("{}: {e}", self.path.display()));
        loop {
            self.line.clear();
            let n = (&mut self.reader)
                .take(limit)
                .read_until(b'\n', &mut self.line)
                .map_err(io)?;
            if n == 0 {
                self.next = None;
                return Ok(());
            }
            if self.line.last() == Some(&b'\n') {
                self.line.pop();
            } else if self.line.len() as u64 == limit {
                // Longer than any candump line: counted as malformed; skip to its end.
                let mut rest = Vec::new();
                loop {
                    rest.clear();
                    let m = (&mut self.reader)
                        .take(limit)
                        .read_until(b'\n', &mut rest)
                        .map_err(io)?;
                    if m == 0 || rest.last() == Some(&b'\n') {
                        break;
                    }
                }
            }
            let mut record = Record::default();
            match parse_into(&self.line, &mut record) {
                Ok(Parsed::Frame) if record.time_kind == TimeKind::Absolute => {
                    self.next = Some(record);
                    return Ok(());
                }
                _ => hop.push_line(&self.line),
            }
        }
    }
}

/// Feed `hop` the frames of two logs, each in time order, merged by time (the first log's
/// frame first on a tie).
fn push_merged<R: BufRead>(
    hop: &mut timing::hop::HopAnalyzer,
    mut sides: [MergeSide<'_, R>; 2],
) -> Result<(), Failure> {
    for side in &mut sides {
        side.advance(hop)?;
    }
    loop {
        let pick = match (&sides[0].next, &sides[1].next) {
            (None, None) => return Ok(()),
            (Some(_), None) => 0,
            (None, Some(_)) => 1,
            (Some(a), Some(b)) => usize::from(b.time_ns < a.time_ns),
        };
        if let Some(record) = sides[pick].next.take() {
            hop.push_record(&record);
        }
        sides[pick].advance(hop)?;
    }
}

/// `--timestamps`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Timestamps {
    Auto,
    Absolute,
    Delta,
}

/// `--load-stuffing`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LoadStuffing {
    None,
    WorstCase,
    Exact,
}

impl LoadStuffing {
    fn index(self) -> usize {
        match self {
            LoadStuffing::None => 0,
            LoadStuffing::WorstCase => 1,
            LoadStuffing::Exact => 2,
        }
    }
}

/// A duration with a unit: `2ms`, `500us`, `500µs`, `0.01s`, `250ns`; a bare number is seconds.
///
/// # Errors
/// A message naming the text and the expected form.
pub fn parse_duration(text: &str) -> Result<Duration, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let scale = match unit.trim() {
        "" | "s" => 1.0,
        "ms" => 1e-3,
        "us" | "µs" => 1e-6,
        "ns" => 1e-9,
        _ => f64::NAN,
    };
    let value: f64 = number.parse().unwrap_or(f64::NAN);
    let seconds = value * scale;
    if !seconds.is_finite() || seconds < 0.0 {
        return Err(format!(
            "{text:?}: expected a duration like 10ms, 500us or 0.01s"
        ));
    }
    Ok(Duration::from_secs_f64(seconds))
}

/// A COB-ID in hex as candump prints it (`080`, `0x080`), 11-bit.
///
/// # Errors
/// A message naming the text.
pub fn parse_cob_id(text: &str) -> Result<u32, String> {
    let t = text.trim();
    let digits = t
        .strip_prefix("0x")
        .or_else(|| t.strip_prefix("0X"))
        .unwrap_or(t);
    match u32::from_str_radix(digits, 16) {
        Ok(id) if id <= 0x7FF => Ok(id),
        _ => Err(format!(
            "{text:?}: expected an 11-bit COB-ID in hex, e.g. 080 or 0x201"
        )),
    }
}

/// One threshold and how the log measured against it.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// `max-latency`, `max-jitter` or `max-load`.
    pub name: &'static str,
    pub limit: f64,
    /// The worst value found (µs for times, a fraction for load), if any.
    pub worst: Option<f64>,
    pub passed: bool,
    /// What exceeded the limit, one entry per offender.
    pub violations: Vec<String>,
}

#[derive(Serialize)]
struct JsonOutput<'a> {
    #[serde(flatten)]
    report: &'a TimingReport,
    checks: &'a [Check],
}

/// The analysis configuration from the rig configuration (if given) and the options.
///
/// Precedence: an option, then the `--config` file, then the default catalogue.
fn analysis_config(args: &Args) -> Result<AnalysisConfig, Failure> {
    let mut config = AnalysisConfig::default();
    let mut spec = CycleSpec::default();
    if let Some(path) = &args.config {
        let rig = super::load_config(Some(path))?;
        spec = CycleSpec::from_catalogue(&rig.catalogue);
        config.bitrate = rig.bus.bitrate;
    }
    if let Some(id) = args.sync_id {
        spec.sync_id = id;
    }
    if let Some(ids) = &args.encoder_ids {
        spec.encoder_ids = ids.clone();
    }
    if let Some(ids) = &args.drive_tpdo_ids {
        spec.drive_tpdo_ids = ids.clone();
    }
    if let Some(id) = args.command_id {
        spec.command_id = id;
    }
    if let Some(ts) = args.ts {
        if ts.is_zero() {
            return Err(Failure::usage(anyhow!(
                "--ts 0: the SYNC period must be > 0"
            )));
        }
        spec.nominal_period = ts;
    }
    if let Some(bitrate) = args.bitrate {
        config.bitrate = bitrate;
    }
    if config.bitrate == 0 {
        return Err(Failure::usage(anyhow!(
            "--bitrate 0: the bit rate must be > 0 bit/s"
        )));
    }
    if args.data_bitrate == Some(0) {
        return Err(Failure::usage(anyhow!(
            "--data-bitrate 0: the bit rate must be > 0 bit/s"
        )));
    }
    if let Some(limit) = args.max_load {
        if !(limit.is_finite() && limit > 0.0) {
            return Err(Failure::usage(anyhow!(
                "--max-load {limit}: expected a fraction of the bus time > 0, e.g. 0.6"
            )));
        }
    }
    if let Some(name) = &args.iface {
        if name.is_empty() || name.len() > timing::parse::IFACE_MAX {
            return Err(Failure::usage(anyhow!(
                "--iface {name:?}: expected an interface name of 1 to 15 bytes"
            )));
        }
        spec.iface = Some(name.clone());
        config.only_iface = Some(name.clone());
    }
    config.data_bitrate = args.data_bitrate;
    config.timestamps = match args.timestamps {
        Timestamps::Auto => TimeFormat::Auto,
        Timestamps::Absolute => TimeFormat::Absolute,
        Timestamps::Delta => TimeFormat::Delta,
    };
    config.latency_limit = args.max_latency;
    config.series_points = if args.plot.is_some() { 4096 } else { 0 };
    config.cycle = spec;
    Ok(config)
}

/// The input, decompressed when it starts with the gzip magic bytes.
pub(crate) fn open_input(path: &Path) -> Result<Box<dyn Read>, Failure> {
    let raw: Box<dyn Read> = if path == Path::new("-") {
        Box::new(std::io::stdin().lock())
    } else {
        let file =
            File::open(path).map_err(|e| Failure::usage(anyhow!("{}: {e}", path.display())))?;
        Box::new(file)
    };
    let mut reader = BufReader::with_capacity(256 * 1024, raw);
    let head = reader
        .fill_buf()
        .map_err(|e| Failure::runtime(anyhow!("{}: {e}", path.display())))?;
    if head.starts_with(&[0x1F, 0x8B]) {
        Ok(Box::new(flate2::bufread::MultiGzDecoder::new(reader)))
    } else {
        Ok(Box::new(reader))
    }
}

/// Analyses the whole input.
fn analyse(path: &Path, config: AnalysisConfig) -> Result<TimingReport, Failure> {
    let mut input = open_input(path)?;
    let mut analyzer = Analyzer::new(config);
    let mut buffer = vec![0u8; 256 * 1024];
    loop {
        match input.read(&mut buffer) {
            Ok(0) => break,
            Ok(n) => analyzer.push_bytes(&buffer[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                return Err(Failure::runtime(anyhow!("{}: {e}", path.display())));
            }
        }
    }
    Ok(analyzer.finish())
}

/// Measures the report against the limits given.
pub fn checks(report: &TimingReport, args: &Args) -> Vec<Check> {
    let mut checks = Vec::new();
    if let Some(limit) = args.max_latency {
        let limit_us = limit.as_secs_f64() * 1e6;
        let mut check = Check {
            name: "max-latency",
            limit: limit_us,
            worst: None,
            passed: true,
            violations: Vec::new(),
        };
        match &report.cycle {
            None => check
                .violations
                .push("no control cycle in the log (no SYNC seen)".to_owned()),
            Some(cycle) => {
                for stream in &cycle.figures.streams {
                    let label = format!("{} {}", format_id(stream.id, false), stream.role.name());
                    if let Some(latency) = stream.latency_us {
                        check.worst = Some(check.worst.map_or(latency.max, |w| w.max(latency.max)));
                        if latency.max > limit_us {
                            check.violations.push(format!(
                                "{label}: latency {:.1} µs > {limit_us:.1} µs ({} of {} cycles over)",
                                latency.max,
                                stream.over_limit.unwrap_or(0),
                                stream.cycles
                            ));
                        }
                    }
                    if stream.missing > 0 {
                        check.violations.push(format!(
                            "{label}: missing in {} of {} cycles",
                            stream.missing, stream.cycles
                        ));
                    }
                }
            }
        }
        check.passed = check.violations.is_empty();
        checks.push(check);
    }
    if let Some(limit) = args.max_jitter {
        let limit_us = limit.as_secs_f64() * 1e6;
        let jitter = report.cycle.as_ref().and_then(|c| c.figures.jitter_us);
        let mut violations = Vec::new();
        match jitter {
            None => violations.push("no SYNC timing in the log".to_owned()),
            Some(j) if j > limit_us => {
                violations.push(format!("SYNC jitter {j:.1} µs > {limit_us:.1} µs"));
            }
            Some(_) => {}
        }
        checks.push(Check {
            name: "max-jitter",
            limit: limit_us,
            worst: jitter,
            passed: violations.is_empty(),
            violations,
        });
    }
    if let Some(limit) = args.max_load {
        let mode = args.load_stuffing.index();
        let mut worst: Option<f64> = None;
        let mut violations = Vec::new();
        for iface in &report.interfaces {
            let Some(load) = iface.load.get(mode) else {
                continue;
            };
            let (value, what) = match (load.per_second, load.overall) {
                (Some(per_second), _) => (per_second.max, "busiest second"),
                (None, Some(overall)) => (overall, "whole log"),
                (None, None) => continue,
            };
            worst = Some(worst.map_or(value, |w| w.max(value)));
            if value > limit {
                violations.push(format!(
                    "{}: bus load ({} stuffing, {what}) {:.3}% > {:.3}%",
                    iface.name,
                    load.stuffing,
                    value * 100.0,
                    limit * 100.0
                ));
            }
        }
        checks.push(Check {
            name: "max-load",
            limit,
            worst,
            passed: violations.is_empty(),
            violations,
        });
    }
    checks
}

/// The figure of `--plot`: latency histograms, SYNC lateness over time, load per second.
fn figure(report: &TimingReport) -> Vec<Panel> {
    let t0 = report.input.first_s.unwrap_or(0.0);
    let mut latency = Panel::new("Latency SYNC → message", "latency (µs)", "cycles");
    let mut lateness = Panel::new(
        "SYNC lateness against the ideal grid",
        "time since the first frame (s)",
        "lateness (µs)",
    );
    if let Some(cycle) = &report.cycle {
        for stream in &cycle.figures.streams {
            latency.bars.push(Bars {
                label: format!("{} {}", format_id(stream.id, false), stream.role.name()),
                bins: stream
                    .latency_histogram
                    .iter()
                    .map(|&(low, high, n)| (low, high, n as f64))
                    .collect(),
            });
        }
        lateness.series.push(Series {
            label: format!("SYNC {}", format_id(cycle.figures.sync_id, false)),
            points: cycle
                .figures
                .lateness_series
                .iter()
                .map(|&(t, l)| (t - t0, l))
                .collect(),
            style: Style::Points,
        });
    }
    let mut load = Panel::new(
        "Bus load per second (exact stuffing)",
        "time since the first frame (s)",
        "load (%)",
    );
    for iface in &report.interfaces {
        let points: Vec<(f64, f64)> = iface
            .load_series
            .iter()
            .map(|&(t, l)| (t - t0, l * 100.0))
            .collect();
        // A short log has a handful of whole seconds: show them as points.
        let style = if points.len() < 30 {
            Style::Points
        } else {
            Style::Line
        };
        load.series.push(Series {
            label: iface.name.clone(),
            points,
            style,
        });
    }
    vec![latency, lateness, load]
}

/// Run `controller timing`.
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    if let Some(hop) = &args.hop {
        return run_hop(&args, hop);
    }
    let config = analysis_config(&args)?;
    if let Some(path) = &args.plot {
        plot::ImageFormat::from_path(path).map_err(|e| Failure::usage(anyhow!("--plot {e}")))?;
    }
    let report = analyse(&args.log, config)?;
    let checks = checks(&report, &args);

    if args.json {
        let output = JsonOutput {
            report: &report,
            checks: &checks,
        };
        let text = serde_json::to_string_pretty(&output)
            .map_err(|e| Failure::runtime(anyhow!("writing JSON: {e}")))?;
        println!("{text}");
        if report.input.malformed > 0 {
            let first = report.input.malformed_examples.first();
            eprintln!(
                "controller timing: {} malformed lines skipped{}",
                report.input.malformed,
                first.map_or(String::new(), |m| format!(
                    " (first: line {}: {})",
                    m.line, m.reason
                ))
            );
        }
    } else {
        print!("{}", report.to_text());
        for check in &checks {
            println!(
                "\nCheck {} (limit {}): {}",
                check.name,
                check.limit,
                if check.passed { "passed" } else { "FAILED" }
            );
            for v in &check.violations {
                println!("  {v}");
            }
        }
    }
    if let Some(path) = &args.plot {
        plot::render(path, (1000, 1200), &figure(&report))
            .map_err(|e| Failure::runtime(anyhow!("--plot {e}")))?;
    }
    if report.input.frames == 0 && report.input.untimed_frames > 0 {
        return Err(Failure::runtime(anyhow!(
            "{}: the log has no timestamps: {} ({} frames without)",
            args.log.display(),
            timing::report::UNTIMED,
            report.input.untimed_frames
        )));
    }
    if report.input.frames == 0 {
        return Err(Failure::runtime(anyhow!(
            "{}: no frames in the log ({} lines, {} malformed)",
            args.log.display(),
            report.input.lines,
            report.input.malformed
        )));
    }
    let failed: Vec<String> = checks
        .iter()
        .filter(|c| !c.passed)
        .flat_map(|c| c.violations.iter().map(move |v| format!("{}: {v}", c.name)))
        .collect();
    if !failed.is_empty() {
        return Err(Failure::runtime(anyhow!("timing: {}", failed.join("; "))));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn durations() {
        assert_eq!(parse_duration("2ms"), Ok(Duration::from_millis(2)));
        assert_eq!(parse_duration("500us"), Ok(Duration::from_micros(500)));
        assert_eq!(parse_duration("500µs"), Ok(Duration::from_micros(500)));
        assert_eq!(parse_duration("0.01s"), Ok(Duration::from_millis(10)));
        assert_eq!(parse_duration("0.01"), Ok(Duration::from_millis(10)));
        assert_eq!(parse_duration("250ns"), Ok(Duration::from_nanos(250)));
        assert!(parse_duration("2xs").unwrap_err().contains("\"2xs\""));
        assert!(parse_duration("ms").is_err());
        assert!(parse_duration("-1ms").is_err());
    }

    #[test]
    fn hop_interfaces() {
        assert_eq!(
            parse_hop("vcan0,vxcan1"),
            Ok(("vcan0".to_owned(), "vxcan1".to_owned()))
        );
        assert!(
            parse_hop("vcan0")
                .unwrap_err()
                .contains("expected two interface names")
        );
        assert!(parse_hop("vcan0,vcan0").is_err());
        assert!(parse_hop("vcan0,").is_err());
    }

    #[test]
    fn cob_ids() {
        assert_eq!(parse_cob_id("080"), Ok(0x080));
        assert_eq!(parse_cob_id("0x201"), Ok(0x201));
        assert_eq!(parse_cob_id("7FF"), Ok(0x7FF));
        assert!(parse_cob_id("800").unwrap_err().contains("\"800\""));
        assert!(parse_cob_id("xyz").is_err());
    }

    /// Frames crossing a gateway both ways, in one time-ordered log of both sides.
    fn both_sides() -> Vec<String> {
        let mut lines = Vec::new();
        for i in 0..20_u64 {
            // µs since the epoch: candump -L's absolute times.
            let t = 1_797_564_548_000_000 + i * 10_000;
            lines.push((t, format!("vcan0 080#{i:02X}")));
            if i != 7 {
                lines.push((t + 50, format!("vxcan0 080#{i:02X}")));
            }
            lines.push((t + 2000, format!("vxcan0 181#{i:02X}00")));
            lines.push((t + 2070, format!("vcan0 181#{i:02X}00")));
        }
        lines.sort_by_key(|l| l.0);
        lines
            .into_iter()
            .map(|(t, rest)| format!("({}.{:06}) {rest}", t / 1_000_000, t % 1_000_000))
            .collect()
    }

    fn report(logs: &[String]) -> timing::hop::HopReport {
        let iface = |name: &str| timing::parse::Iface::new(name.as_bytes()).unwrap();
        let config = timing::hop::HopConfig {
            max_hop_ns: 100_000_000,
        };
        let mut hop = timing::hop::HopAnalyzer::new(iface("vcan0"), iface("vxcan0"), config);
        let path = Path::new("test.log");
        match logs {
            [one] => {
                for line in one.lines() {
                    hop.push_line(line.as_bytes());
                }
            }
            [a, b] => {
                let sides = [
                    MergeSide::new(path, a.as_bytes()),
                    MergeSide::new(path, b.as_bytes()),
                ];
                push_merged(&mut hop, sides).unwrap();
            }
            _ => unreachable!(),
        }
        hop.finish()
    }

    #[test]
    fn the_hop_of_two_logs_one_per_side_is_that_of_the_one_log_of_both() {
        let lines = both_sides();
        let junk = ["not a frame".to_owned(), "x".repeat(3000)];
        let one: String = lines
            .iter()
            .chain(&junk)
            .map(|l| format!("{l}\n"))
            .collect();
        let side = |iface: &str, extra: &str| -> String {
            lines
                .iter()
                .filter(|l| l.contains(&format!(") {iface} ")))
                .map(|l| format!("{l}\n"))
                .chain(std::iter::once(format!("{extra}\n")))
                .collect()
        };
        let merged = report(&[side("vcan0", &junk[0]), side("vxcan0", &junk[1])]);
        assert_eq!(merged, report(&[one]));
        // Read one after the other instead, the hops are not found: the merge is what pairs.
        let a_then_b = format!("{}{}", side("vcan0", ""), side("vxcan0", ""));
        assert_ne!(report(&[a_then_b]).directions, merged.directions);
        let forwarded: u64 = merged.directions.iter().map(|d| d.figures.forwarded).sum();
        let lost: u64 = merged
            .directions
            .iter()
            .map(|d| d.figures.not_forwarded)
            .sum();
        assert_eq!((forwarded, lost), (39, 1));
    }
}
