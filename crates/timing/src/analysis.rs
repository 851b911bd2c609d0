//! The streaming analyser: lines in, [`TimingReport`] out.

use std::collections::{HashMap, VecDeque};
use std::time::Duration;

use crate::cycle::{CycleAnalyzer, CycleSpec};
use crate::load::{self, Bitrates, FrameBits, LoadMeter};
use crate::parse::{self, CanFrame, FrameKind, Iface, ParseError, Parsed, Record, TimeKind};
use crate::release::{self, Grid};
use crate::report::format_id;
use crate::report::{
    CycleSection, DropExample, IdLoad, IdReport, IfaceReport, InputReport, Malformed, ResponseRow,
    TimingReport,
};
use crate::rta::{self, Message};
use crate::stats::RelativeDistribution;

/// How text-form timestamps of `candump -td` / `-tz` are read (log-format and `-ta` times are
/// wall-clock times either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeFormat {
    /// Decide from the log: small timestamps that ever decrease are deltas (`-td`); if the
    /// first [`DETECT_WINDOW`] never decrease they are times since the start (`-tz`).
    #[default]
    Auto,
    /// Every timestamp is a point in time (`-l`, `-L`, `-ta`, `-tz`).
    Absolute,
    /// Small timestamps are the time since the previous frame (`-td`).
    Delta,
}

/// Relative timestamps buffered before deciding between `-td` and `-tz`.
pub const DETECT_WINDOW: usize = 256;

/// Malformed lines and capture-loss events quoted in the report (all are counted).
pub const EXAMPLES: usize = 20;

/// What to analyse and how.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalysisConfig {
    /// Nominal bit rate in bit/s (bus load, transmission times).
    pub bitrate: u32,
    /// CAN FD data-phase bit rate in bit/s (frames with BRS); `None` = the nominal one.
    pub data_bitrate: Option<u32>,
    /// The control cycle.
    pub cycle: CycleSpec,
    /// How relative timestamps are read.
    pub timestamps: TimeFormat,
    /// Cycle latencies over this are counted per message.
    pub latency_limit: Option<Duration>,
    /// Identifiers tracked per interface; frames of further ones are counted in the bus load
    /// only (bounds memory on a bus with arbitrary extended identifiers).
    pub max_streams: usize,
    /// Points kept per time series for plots (0: none).
    pub series_points: usize,
    /// Analyse only this interface (frames of others are counted as `filtered`).
    pub only_iface: Option<String>,
}

impl Default for AnalysisConfig {
    fn default() -> Self {
        AnalysisConfig {
            bitrate: 1_000_000,
            data_bitrate: None,
            cycle: CycleSpec::default(),
            timestamps: TimeFormat::Auto,
            latency_limit: None,
            max_streams: 4096,
            series_points: 0,
            only_iface: None,
        }
    }
}

/// Per-identifier state.
#[derive(Debug, Clone)]
struct Stream {
    key: u32,
    count: u64,
    fd_frames: u64,
    first_ns: u64,
    last_ns: u64,
    period: Option<Box<RelativeDistribution>>,
    out_of_order: u64,
    bytes: u64,
    min_len: u8,
    max_len: u8,
    max_exact_bits: u32,
    bits: load::BitTotals,
    /// Whether the cycle analysis wants this identifier's data frames.
    in_cycle: bool,
    /// Serialiser state of the identifier's frame header, for the exact bit count.
    header: Option<protocol::bits::ClassicHeader>,
    /// The frames' lateness against the stream's own release grid.
    grid: Grid,
    /// The latest release after the cycle's SYNC seen (a frame started on an idle bus), ns.
    latest_sync_release_ns: Option<u64>,
}

impl Stream {
    fn new(key: u32, t_ns: u64, in_cycle: bool) -> Self {
        Stream {
            in_cycle,
            header: None,
            grid: Grid::default(),
            latest_sync_release_ns: None,
            key,
            count: 0,
            fd_frames: 0,
            first_ns: t_ns,
            last_ns: t_ns,
            period: None,
            out_of_order: 0,
            bytes: 0,
            min_len: u8::MAX,
            max_len: 0,
            max_exact_bits: 0,
            bits: load::BitTotals::default(),
        }
    }

    fn add(&mut self, t_ns: u64, frame: &CanFrame, bits: Option<&FrameBits>) {
        if self.count > 0 {
            if t_ns >= self.last_ns {
                let period = self.period.get_or_insert_with(Default::default);
                period.add((t_ns - self.last_ns) as i64);
                self.last_ns = t_ns;
            } else {
                self.out_of_order += 1;
            }
        }
        self.count += 1;
        if frame.kind == FrameKind::Fd {
            self.fd_frames += 1;
        }
        let len = frame.payload().len() as u8;
        self.bytes += u64::from(len);
        self.min_len = self.min_len.min(frame.len);
        self.max_len = self.max_len.max(frame.len);
        if let Some(bits) = bits {
            self.bits.add(bits);
            self.max_exact_bits = self.max_exact_bits.max(bits.nominal[2] + bits.data[2]);
        }
    }
}

/// Per-interface state.
#[derive(Debug, Clone)]
struct IfaceState {
    name: Iface,
    frames: u64,
    error_frames: u64,
    fd_frames: u64,
    untracked_frames: u64,
    first_ns: u64,
    last_ns: u64,
    /// Stream index + 1 of standard identifiers (data at `id`, remote at `id + 0x800`).
    standard: Vec<u32>,
    other: HashMap<u32, u32>,
    streams: Vec<Stream>,
    load: LoadMeter,
    /// When the last frame ended, ns.
    last_end_ns: Option<u64>,
    /// When the last SYNC of the cycle ended, ns.
    last_sync_ns: Option<u64>,
}

impl IfaceState {
    fn new(name: Iface, t_ns: u64, rates: Bitrates, series_points: usize) -> Self {
        IfaceState {
            name,
            frames: 0,
            error_frames: 0,
            fd_frames: 0,
            untracked_frames: 0,
            first_ns: t_ns,
            last_ns: t_ns,
            standard: vec![0; 0x1000],
            other: HashMap::new(),
            streams: Vec::new(),
            load: LoadMeter::new(rates, series_points),
            last_end_ns: None,
            last_sync_ns: None,
        }
    }

    fn stream(
        &mut self,
        key: u32,
        t_ns: u64,
        max_streams: usize,
        cycle: &CycleAnalyzer,
    ) -> Option<&mut Stream> {
        let standard_slot = if key & (parse::EFF_FLAG | parse::ERR_FLAG) == 0 {
            let remote = usize::from(key & parse::RTR_FLAG != 0);
            Some((key & parse::SFF_MASK) as usize | remote << 11)
        } else {
            None
        };
        let existing = match standard_slot {
            Some(slot) => self.standard[slot],
            None => self.other.get(&key).copied().unwrap_or(0),
        };
        let index = if existing > 0 {
            existing as usize - 1
        } else {
            if self.streams.len() >= max_streams {
                return None;
            }
            self.streams
                .push(Stream::new(key, t_ns, cycle.is_relevant(key)));
            // At most `max_streams` entries, far below u32::MAX.
            let index = self.streams.len() as u32;
            match standard_slot {
                Some(slot) => self.standard[slot] = index,
                None => {
                    self.other.insert(key, index);
                }
            }
            index as usize - 1
        };
        self.streams.get_mut(index)
    }
}

/// Streams candump text into timing figures, in bounded memory.
///
/// Feed it bytes with [`Analyzer::push_bytes`] (any chunking; lines may straddle chunks), whole
/// lines with [`Analyzer::push_line`], or frames with [`Analyzer::push_frame`]; then
/// [`Analyzer::finish`]. It never reads a clock or does I/O.
#[derive(Debug)]
pub struct Analyzer {
    config: AnalysisConfig,
    rates: Bitrates,
    bits: load::BitCounter,
    line_no: u64,
    lines: parse::LineSplitter,
    input: InputReport,
    delta: Option<bool>,
    relative_buffer: Vec<(Record, u64)>,
    last_relative: Option<u64>,
    delta_clock: u64,
    ifaces: Vec<IfaceState>,
    last_iface: usize,
    cycle: CycleAnalyzer,
    cycle_iface: Option<usize>,
    first_ns: Option<u64>,
    last_ns: u64,
    only_iface: Option<Iface>,
    /// Frames waiting to be analysed, in timestamp order (see [`REORDER_WINDOW_NS`]).
    reorder: VecDeque<(u64, Iface, CanFrame)>,
    /// The timestamp of the last frame taken out of `reorder`.
    released_ns: Option<u64>,
}

/// How long a frame waits behind the newest one before it is analysed, in ns. candump on a
/// host with several CPUs can receive two frames in the other order than their kernel
/// timestamps (frames sent on two CPUs microseconds apart; seen on vcan: 16 µs); the
/// timestamps say which cycle a frame belongs to, so frames are analysed in their order. A
/// frame that comes later than this is analysed where it comes.
pub const REORDER_WINDOW_NS: u64 = 1_000_000;

impl Analyzer {
    /// An analyser with `config`.
    pub fn new(config: AnalysisConfig) -> Self {
        let rates = Bitrates {
            nominal: config.bitrate,
            data: config.data_bitrate.unwrap_or(config.bitrate),
        };
        let cycle = CycleAnalyzer::new(
            config.cycle.clone(),
            config.latency_limit,
            config.series_points,
        );
        let delta = match config.timestamps {
            TimeFormat::Auto => None,
            TimeFormat::Absolute => Some(false),
            TimeFormat::Delta => Some(true),
        };
        Analyzer {
            rates,
            bits: load::BitCounter::new(),
            line_no: 0,
            lines: parse::LineSplitter::default(),
            input: InputReport::default(),
            delta,
            relative_buffer: Vec::new(),
            last_relative: None,
            delta_clock: 0,
            ifaces: Vec::new(),
            last_iface: 0,
            cycle,
            cycle_iface: None,
            first_ns: None,
            last_ns: 0,
            only_iface: config
                .only_iface
                .as_deref()
                .map(|name| Iface::new(name.as_bytes()).unwrap_or_default()),
            config,
            reorder: VecDeque::new(),
            released_ns: None,
        }
    }

    /// Feeds a chunk of the log.
    pub fn push_bytes(&mut self, chunk: &[u8]) {
        let mut lines = std::mem::take(&mut self.lines);
        lines.push(chunk, |line, too_long| self.split_line(line, too_long));
        self.lines = lines;
    }

    fn split_line(&mut self, line: &[u8], too_long: bool) {
        if too_long {
            self.line_no += 1;
            self.input.lines += 1;
            self.malformed(ParseError::TooLong, line);
        } else {
            self.push_line(line);
        }
    }

    /// Feeds one line (without its newline).
    pub fn push_line(&mut self, line: &[u8]) {
        self.line_no += 1;
        self.input.lines += 1;
        let mut record = Record::default();
        match parse::parse_into(line, &mut record) {
            Ok(Parsed::Frame) => self.record(&record, self.line_no),
            Ok(Parsed::DropCount(drop)) => {
                // The loss happened where the line is: after every frame before it.
                self.flush_reorder();
                self.input.capture_loss.events += 1;
                self.input.capture_loss.frames_dropped += drop.dropped;
                if self.input.capture_loss.examples.len() < EXAMPLES {
                    self.input.capture_loss.examples.push(DropExample {
                        line: self.line_no,
                        iface: drop.iface.map(|i| i.to_string_lossy()),
                        dropped: drop.dropped,
                        total: drop.total,
                        after_s: self.first_ns.map(|_| self.last_ns as f64 * 1e-9),
                    });
                }
                let affects_cycle = match (drop.iface, self.cycle_iface) {
                    (Some(name), Some(index)) => {
                        name == self.ifaces[index].name || name.as_bytes() == b"any"
                    }
                    _ => true,
                };
                if affects_cycle {
                    self.cycle.capture_loss();
                }
            }
            Ok(Parsed::Blank) => self.input.blank += 1,
            Ok(Parsed::Annotation | Parsed::Elision | Parsed::Notice) => {
                self.input.annotations += 1;
            }
            Err(error) => self.malformed(error, line),
        }
    }

    fn malformed(&mut self, error: ParseError, line: &[u8]) {
        self.input.malformed += 1;
        if self.input.malformed_examples.len() < EXAMPLES {
            let text = String::from_utf8_lossy(&line[..line.len().min(120)]);
            self.input.malformed_examples.push(Malformed {
                line: self.line_no,
                reason: error.to_string(),
                text: text.trim_end().to_owned(),
            });
        }
    }

    /// Feeds one frame directly (e.g. from a simulation), at `time` since the epoch.
    pub fn push_frame(&mut self, iface: &str, time: Duration, frame: &CanFrame) {
        let Some(iface) = Iface::new(iface.as_bytes()) else {
            self.input.malformed += 1;
            return;
        };
        self.input.lines += 1;
        let t_ns = u64::try_from(time.as_nanos()).unwrap_or(u64::MAX);
        self.frame(iface, t_ns, frame);
    }

    fn record(&mut self, record: &Record, line_no: u64) {
        match record.time_kind {
            TimeKind::Absolute => {
                self.frame(record.iface, record.time_ns, &record.frame);
                return;
            }
            TimeKind::None => {
                self.input.untimed_frames += 1;
                return;
            }
            TimeKind::Relative => {}
        }
        match self.delta {
            Some(true) => {
                self.delta_clock = self.delta_clock.saturating_add(record.time_ns);
                self.frame(record.iface, self.delta_clock, &record.frame);
            }
            Some(false) => self.frame(record.iface, record.time_ns, &record.frame),
            None => {
                let decreased = self.last_relative.is_some_and(|last| record.time_ns < last);
                self.last_relative = Some(record.time_ns);
                self.relative_buffer.push((*record, line_no));
                if decreased {
                    self.decide(true);
                } else if self.relative_buffer.len() >= DETECT_WINDOW {
                    self.decide(false);
                }
            }
        }
    }

    fn decide(&mut self, delta: bool) {
        self.delta = Some(delta);
        let buffered = std::mem::take(&mut self.relative_buffer);
        for (record, line_no) in &buffered {
            self.record(record, *line_no);
        }
    }

    /// Take a frame into timestamp order; analyse those more than [`REORDER_WINDOW_NS`] older
    /// than the newest.
    fn frame(&mut self, iface: Iface, t_ns: u64, frame: &CanFrame) {
        match self.reorder.back() {
            // Later than the window: analysed where it comes.
            _ if self.released_ns.is_some_and(|released| t_ns < released) => {
                self.analyse(iface, t_ns, frame);
                return;
            }
            // In order, the common case.
            None => {}
            Some(&(newest, ..)) if newest <= t_ns => {}
            Some(_) => {
                let at = self
                    .reorder
                    .iter()
                    .rposition(|&(t, ..)| t <= t_ns)
                    .map_or(0, |i| i + 1);
                self.reorder.insert(at, (t_ns, iface, *frame));
                self.input.reordered += 1;
                return;
            }
        }
        self.release_until(t_ns.saturating_sub(REORDER_WINDOW_NS));
        self.reorder.push_back((t_ns, iface, *frame));
    }

    /// Analyse, oldest first, the waiting frames stamped before `t_ns`.
    fn release_until(&mut self, t_ns: u64) {
        if self.reorder.front().is_none_or(|&(t, ..)| t >= t_ns) {
            return;
        }
        // Analysed in place, not copied out: the queue is put aside meanwhile.
        let mut queue = std::mem::take(&mut self.reorder);
        while let Some((t, iface, frame)) = queue.front() {
            if *t >= t_ns {
                break;
            }
            self.released_ns = Some(*t);
            self.analyse(*iface, *t, frame);
            queue.pop_front();
        }
        self.reorder = queue;
    }

    /// Analyse every waiting frame.
    fn flush_reorder(&mut self) {
        self.release_until(u64::MAX);
        if let Some((t, iface, frame)) = self.reorder.pop_front() {
            // Only a frame stamped u64::MAX ns is left.
            self.released_ns = Some(t);
            self.analyse(iface, t, &frame);
        }
    }

    fn analyse(&mut self, iface: Iface, t_ns: u64, frame: &CanFrame) {
        if self.only_iface.is_some_and(|only| only != iface) {
            self.input.filtered += 1;
            return;
        }
        self.input.frames += 1;
        if self.first_ns.is_none() {
            self.first_ns = Some(t_ns);
        }
        self.last_ns = self.last_ns.max(t_ns);

        let index = self.iface_index(iface, t_ns);
        let max_streams = self.config.max_streams;
        let state = &mut self.ifaces[index];
        state.frames += 1;
        state.last_ns = state.last_ns.max(t_ns);
        match frame.kind {
            FrameKind::Error => state.error_frames += 1,
            FrameKind::Fd => state.fd_frames += 1,
            _ => {}
        }
        let key = frame.key();
        let rates = self.rates;
        let is_sync = self.cycle.is_sync(key);
        let bit_ns = 1_000_000_000 / u64::from(rates.nominal.max(1));
        let (previous_end, last_sync) = (state.last_end_ns, state.last_sync_ns);
        let (bits, in_cycle) = match state.stream(key, t_ns, max_streams, &self.cycle) {
            Some(stream) => {
                let bits = self.bits.bits_cached(frame, &mut stream.header);
                stream.add(t_ns, frame, bits.as_ref());
                if let Some(bits) = &bits {
                    let transmission =
                        rates.busy_ns(u64::from(bits.nominal[2]), u64::from(bits.data[2])) as u64;
                    let idle =
                        release::starts_on_idle_bus(t_ns, transmission, previous_end, bit_ns);
                    stream.grid.frame(t_ns, transmission, idle);
                    if let (true, false, true, Some(sync)) =
                        (stream.in_cycle, is_sync, idle, last_sync)
                    {
                        let released = t_ns.saturating_sub(transmission).saturating_sub(sync);
                        stream.latest_sync_release_ns = Some(
                            stream
                                .latest_sync_release_ns
                                .map_or(released, |l| l.max(released)),
                        );
                    }
                }
                (bits, stream.in_cycle)
            }
            None => {
                state.untracked_frames += 1;
                (self.bits.bits(frame), self.cycle.is_relevant(key))
            }
        };
        if let Some(bits) = &bits {
            state.load.add(t_ns, bits);
            state.last_end_ns = Some(t_ns);
        }
        if is_sync && in_cycle {
            state.last_sync_ns = Some(t_ns);
        }

        if in_cycle && matches!(frame.kind, FrameKind::Data | FrameKind::Fd) {
            if self.cycle_iface.is_none() && self.cycle.is_sync(key) {
                let wanted = self.cycle.spec().iface.as_deref();
                if wanted.is_none_or(|name| name.as_bytes() == iface.as_bytes()) {
                    self.cycle_iface = Some(index);
                }
            }
            if self.cycle_iface == Some(index) {
                self.cycle.frame(t_ns, key, frame.payload());
            }
        }
    }

    fn iface_index(&mut self, iface: Iface, t_ns: u64) -> usize {
        if self
            .ifaces
            .get(self.last_iface)
            .is_some_and(|s| s.name == iface)
        {
            return self.last_iface;
        }
        let index = match self.ifaces.iter().position(|s| s.name == iface) {
            Some(index) => index,
            None => {
                self.ifaces.push(IfaceState::new(
                    iface,
                    t_ns,
                    self.rates,
                    self.config.series_points,
                ));
                self.ifaces.len() - 1
            }
        };
        self.last_iface = index;
        index
    }

    /// Ends the input and computes the report.
    pub fn finish(mut self) -> TimingReport {
        let mut lines = std::mem::take(&mut self.lines);
        lines.finish(|line, too_long| self.split_line(line, too_long));
        if self.delta.is_none() {
            let delta = false;
            self.decide(delta);
        }
        self.flush_reorder();
        self.input.timestamps = match self.delta {
            Some(true) => "delta",
            _ => "absolute",
        };
        self.input.first_s = self.first_ns.map(|t| t as f64 * 1e-9);
        self.input.last_s = self.first_ns.map(|_| self.last_ns as f64 * 1e-9);
        self.input.duration_s = self
            .first_ns
            .map(|first| (self.last_ns - first) as f64 * 1e-9);

        let cycle = self.cycle_iface.map(|index| {
            let state = &self.ifaces[index];
            CycleSection {
                iface: state.name.to_string_lossy(),
                figures: self.cycle.finish(state.last_ns),
            }
        });
        let interfaces = self
            .ifaces
            .iter()
            .enumerate()
            .map(|(index, state)| {
                let cycle = cycle
                    .as_ref()
                    .filter(|_| self.cycle_iface == Some(index))
                    .map(|c| &c.figures);
                iface_report(state, &self.rates, cycle)
            })
            .collect();
        TimingReport {
            input: self.input,
            bitrate: self.rates.nominal,
            data_bitrate: self.rates.data,
            interfaces,
            cycle,
        }
    }
}

fn iface_report(
    state: &IfaceState,
    rates: &Bitrates,
    cycle: Option<&crate::cycle::CycleReport>,
) -> IfaceReport {
    let span = state.last_ns - state.first_ns;
    let mut streams: Vec<&Stream> = state.streams.iter().collect();
    streams.sort_by_key(|s| {
        let extended = s.key & parse::EFF_FLAG != 0;
        let id = s.key & parse::EFF_MASK;
        (
            s.key & parse::ERR_FLAG != 0,
            rta::arbitration_key(id, extended, s.key & parse::RTR_FLAG != 0),
        )
    });
    let ids = streams
        .iter()
        .map(|s| {
            let busy = s.bits.busy_ns(rates);
            let fraction = |i: usize| (span > 0).then(|| busy[i] / span as f64);
            IdReport {
                id: s.key & parse::EFF_MASK,
                extended: s.key & parse::EFF_FLAG != 0,
                kind: stream_kind(s),
                count: s.count,
                first_s: s.first_ns as f64 * 1e-9,
                last_s: s.last_ns as f64 * 1e-9,
                period_us: s.period.as_ref().and_then(|p| p.summary(1e-3)),
                out_of_order: s.out_of_order,
                bytes: s.bytes,
                min_len: if s.count > 0 { s.min_len } else { 0 },
                max_len: s.max_len,
                load: IdLoad {
                    none: fraction(0),
                    worst_case: fraction(1),
                    exact: fraction(2),
                },
            }
        })
        .collect();
    let (response_times, utilisation, findings) = response_rows(&streams, rates, cycle, span);
    IfaceReport {
        name: state.name.to_string_lossy(),
        frames: state.frames,
        error_frames: state.error_frames,
        fd_frames: state.fd_frames,
        untracked_frames: state.untracked_frames,
        first_s: state.first_ns as f64 * 1e-9,
        last_s: state.last_ns as f64 * 1e-9,
        duration_s: span as f64 * 1e-9,
        load: state.load.figures(span).to_vec(),
        ids,
        response_times,
        utilisation,
        findings,
        load_series: state.load.series(),
    }
}

fn stream_kind(s: &Stream) -> &'static str {
    if s.key & parse::ERR_FLAG != 0 {
        "error"
    } else if s.key & parse::RTR_FLAG != 0 {
        "remote"
    } else if s.fd_frames == s.count {
        "fd"
    } else if s.fd_frames > 0 {
        "classic+fd"
    } else {
        "data"
    }
}

/// Frames needed before an identifier counts as periodic.
const MIN_PERIODIC_FRAMES: u64 = 5;

/// The response-time analysis of an interface's periodic classic streams.
///
/// A stream is periodic when it has at least [`MIN_PERIODIC_FRAMES`] frames spread over at
/// least half of the interface's time span (so boot-time SDO and NMT bursts are not), and at
/// least 90 % of its periods lie within ±50 % of the median. Its period `T` is the median; its
/// release jitter `J` and its measured worst case come from the log as [`release`] describes:
/// against the cycle's SYNC for the messages the cycle expects, against the stream's own grid
/// for the others (SYNC included).
fn response_rows(
    streams: &[&Stream],
    rates: &Bitrates,
    cycle: Option<&crate::cycle::CycleReport>,
    span_ns: u64,
) -> (Vec<ResponseRow>, Option<f64>, Vec<String>) {
    let mut chosen = Vec::new();
    for s in streams {
        if s.key & parse::ERR_FLAG != 0
            || s.fd_frames > 0
            || s.count < MIN_PERIODIC_FRAMES
            || 2 * (s.last_ns - s.first_ns) < span_ns
        {
            continue;
        }
        let Some(period) = s.period.as_deref() else {
            continue;
        };
        let Some(median) = period.quantile(0.5).filter(|&m| m > 0) else {
            continue;
        };
        let (low, high) = (median / 2, median + median / 2);
        let within = period.count_between(low, high);
        if (within as f64) < 0.9 * period.count() as f64 {
            continue;
        }
        let observed = observed(s, cycle);
        chosen.push((*s, median, observed));
    }
    let messages: Vec<Message> = chosen
        .iter()
        .map(|&(s, period, observed)| Message {
            priority: rta::arbitration_key(
                s.key & parse::EFF_MASK,
                s.key & parse::EFF_FLAG != 0,
                s.key & parse::RTR_FLAG != 0,
            ),
            extended: s.key & parse::EFF_FLAG != 0,
            max_len: if s.key & parse::RTR_FLAG != 0 {
                0
            } else {
                s.max_len
            },
            period_ns: period as u64,
            jitter_ns: observed.jitter_ns,
            fd_data_bitrate: None,
            bits: None,
        })
        .collect();
    let bounds = rta::analyse(&messages, rates.nominal);
    let utilisation = (!messages.is_empty() && rates.nominal > 0).then(|| {
        messages
            .iter()
            .zip(&bounds)
            .map(|(m, b)| b.transmission_us * 1e3 / m.period_ns as f64)
            .sum()
    });
    let mut findings = Vec::new();
    let rows = chosen
        .iter()
        .zip(&messages)
        .zip(bounds)
        .map(|((&(s, period, observed), m), bound)| {
            let id = s.key & parse::EFF_MASK;
            let measured_within_bound = match (observed.measured_us, bound.response_us) {
                (Some(measured), Some(bound)) => Some(measured <= bound),
                _ => None,
            };
            if measured_within_bound == Some(false) {
                findings.push(format!(
                    "{}: measured worst case {:.1} µs ({}) exceeds the bound {:.1} µs: the bus \
                     held more than the analysis knows of",
                    format_id(id, m.extended),
                    observed.measured_us.unwrap_or(0.0),
                    observed.basis,
                    bound.response_us.unwrap_or(0.0)
                ));
            }
            ResponseRow {
                id,
                extended: m.extended,
                period_us: period as f64 * 1e-3,
                jitter_us: observed.jitter_ns as f64 * 1e-3,
                within_deadline: bound.schedulable,
                measured_within_bound,
                bound,
                deadline_us: period as f64 * 1e-3,
                measured_us: observed.measured_us,
                measured_basis: observed.basis,
            }
        })
        .collect();
    (rows, utilisation, findings)
}

/// What the log shows of one stream's releases.
#[derive(Debug, Clone, Copy)]
struct Observed {
    /// The latest release seen after the message's trigger or grid slot, ns.
    jitter_ns: u64,
    /// The measured worst response, µs.
    measured_us: Option<f64>,
    /// `sync-latency` or `grid`.
    basis: &'static str,
}

/// A message the cycle expects counts from its SYNC (its worst case the largest SYNC → frame
/// latency); any other (SYNC included) from its own grid.
fn observed(s: &Stream, cycle: Option<&crate::cycle::CycleReport>) -> Observed {
    if let Some(cycle) = cycle
        && s.key != cycle.sync_id
        && let Some(stream) = cycle.streams.iter().find(|t| t.id == s.key)
    {
        return Observed {
            jitter_ns: s.latest_sync_release_ns.unwrap_or(0),
            measured_us: stream.latency_us.map(|l| l.max),
            basis: "sync-latency",
        };
    }
    let figures = s.grid.figures();
    Observed {
        jitter_ns: figures.map_or(0, |(_, release)| release),
        measured_us: figures.map(|(response, _)| response as f64 * 1e-3),
        basis: "grid",
    }
}
