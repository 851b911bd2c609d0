//! Per-cycle telemetry: one CSV row per control cycle.
//!
//! The loop hands rows to a [`Recorder`] that never blocks it: rows go through an unbounded
//! channel to a writer thread (so a slow disk delays the file, never the loop, and no row is
//! lost), or into memory for the simulation.

use std::fmt::Write as _;
use std::io::{self, Write};
use std::sync::mpsc;
use std::thread;

/// What the loop was doing in a cycle (a column of every row).
pub use crate::control::step::Phase;

use bus::Timestamp;

use crate::control::law::MpcMark;

/// One control cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Loop time of the cycle's SYNC, in s (0 = the first SYNC).
    pub time_s: f64,
    /// SYNC counter sent (1..=240).
    pub sync_counter: u8,
    /// Raw position counts of the cart (arm) encoder and the pendulum encoder.
    pub counts: [i64; 2],
    /// Estimated state in SI units (plant order).
    pub estimate: Vec<f64>,
    /// Position reference.
    pub reference: f64,
    /// Command after saturation (volt-equivalent or volts).
    pub u: f64,
    /// The command was clamped at ±U_max.
    pub saturated: bool,
    /// How the predictive law came to the command (None: the law is the state feedback, and
    /// the row has no `mpc` columns).
    pub mpc: Option<MpcMark>,
    /// SYNC → command RPDO latency measured by the controller, in µs.
    pub latency_us: u32,
    /// What the loop was doing.
    pub phase: Phase,
}

/// The CSV header for a plant whose states are `state_names`; `mpc` adds the predictive law's
/// columns (`mpc`: solved, capped or failed — the last two ran the LQR command — or `-` when
/// the law did not run; `mpc_iterations`).
pub fn header(state_names: &[String], mpc: bool) -> String {
    let mut h = String::from("time_s,sync_counter,counts_position,counts_angle");
    for name in state_names {
        let _ = write!(h, ",est_{name}");
    }
    h.push_str(",reference,u,saturated,latency_us,phase");
    if mpc {
        h.push_str(",mpc,mpc_iterations");
    }
    h
}

impl Row {
    /// The row as one CSV line (no newline).
    pub fn to_csv(&self) -> String {
        let mut line = format!(
            "{:.6},{},{},{}",
            self.time_s, self.sync_counter, self.counts[0], self.counts[1]
        );
        for v in &self.estimate {
            let _ = write!(line, ",{v:.9}");
        }
        let _ = write!(
            line,
            ",{:.6},{:.6},{},{},{}",
            self.reference,
            self.u,
            u8::from(self.saturated),
            self.latency_us,
            self.phase.name()
        );
        if let Some(mark) = self.mpc {
            let _ = write!(line, ",{},{}", mark.name(), mark.iterations());
        }
        line
    }
}

/// How often the predictive law solved, hit its cap or failed over a run, and its iterations.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct MpcCounts {
    /// Cycles the law ran.
    pub cycles: usize,
    pub solved: usize,
    /// Cycles that ran the LQR command: the cap was reached, or the solver failed.
    pub capped: usize,
    pub failed: usize,
    /// Iterations per cycle: median, 99th percentile, largest.
    pub iterations_p50: u32,
    pub iterations_p99: u32,
    pub iterations_max: u32,
    /// Wall-clock time of the cycles that ran the law, as the node's shell measured it (None:
    /// not measured, e.g. counts from rows alone).
    pub compute: Option<ComputeTimes>,
}

impl MpcCounts {
    /// The counts of `rows` (None: the law was not predictive).
    pub fn of(rows: &[Row]) -> Option<MpcCounts> {
        let mut tally = MpcTally::default();
        for row in rows {
            tally.add(row.mpc);
        }
        tally.counts()
    }
}

/// [`MpcCounts`] gathered a row at a time, as the loop records them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MpcTally {
    counts: Option<MpcCounts>,
    /// How many cycles took each number of iterations.
    iterations: Vec<u64>,
}

impl MpcTally {
    /// Count one row's mark (`None`: the law was not predictive).
    pub fn add(&mut self, mark: Option<MpcMark>) {
        let Some(mark) = mark else {
            return;
        };
        let counts = self.counts.get_or_insert_with(MpcCounts::default);
        match mark {
            MpcMark::Idle => return,
            MpcMark::Solved { .. } => counts.solved += 1,
            MpcMark::Capped { .. } => counts.capped += 1,
            MpcMark::Failed { .. } => counts.failed += 1,
        }
        counts.cycles += 1;
        let i = mark.iterations() as usize;
        if self.iterations.len() <= i {
            self.iterations.resize(i + 1, 0);
        }
        self.iterations[i] += 1;
    }

    /// The counts so far, with the iterations' median, 99th percentile and largest (None:
    /// no row of a predictive law).
    pub fn counts(&self) -> Option<MpcCounts> {
        let mut counts = self.counts.clone()?;
        counts.iterations_p50 = histogram_quantile(&self.iterations, 0.5) as u32;
        counts.iterations_p99 = histogram_quantile(&self.iterations, 0.99) as u32;
        counts.iterations_max = self.iterations.iter().rposition(|&n| n > 0).unwrap_or(0) as u32;
        Some(counts)
    }
}

/// The element at round((n − 1)·q) of the sorted values a histogram counts (`counts[v]` of
/// value v); 0 for an empty one.
fn histogram_quantile(counts: &[u64], q: f64) -> usize {
    let total: u64 = counts.iter().sum();
    if total == 0 {
        return 0;
    }
    let index = ((total as f64 - 1.0) * q).round() as u64;
    let mut seen = 0;
    for (value, &n) in counts.iter().enumerate() {
        seen += n;
        if seen > index {
            return value;
        }
    }
    0
}

/// Wall-clock time per cycle of the predictive law's cycles, against the compute budget.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ComputeTimes {
    /// Cycles timed.
    pub cycles: u64,
    /// Median, 99th percentile and largest, in µs.
    pub p50_us: u64,
    pub p99_us: u64,
    pub max_us: u64,
    /// Half the sample period, in µs.
    pub budget_us: u64,
    /// Cycles over the budget.
    pub over_budget: u64,
}

impl std::fmt::Display for ComputeTimes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "solve time per cycle (wall clock, {} cycles) p50 {} µs, p99 {} µs, max {} µs; \
             budget {} µs (half Ts), {} over",
            self.cycles, self.p50_us, self.p99_us, self.max_us, self.budget_us, self.over_budget
        )
    }
}

/// The loop's reaction to the frame that completed a cycle, on the bus's clock (the wall clock
/// on SocketCAN): from the frame's receive timestamp to its command handed to the bus, and the
/// three parts of that, each with its own quantiles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReactionTimes {
    /// Receive timestamp → command sent.
    pub total: ComputeTimes,
    /// Receive timestamp → the shell holds the frame: the wake-up, the runtime, the read.
    pub waiting: ComputeTimes,
    /// The master's call: estimator, law, supervision, the telemetry row.
    pub master: ComputeTimes,
    /// Handing the command to the bus.
    pub send: ComputeTimes,
}

impl std::fmt::Display for ReactionTimes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let part = |t: &ComputeTimes| format!("p50 {} µs, p99 {} µs", t.p50_us, t.p99_us);
        write!(
            f,
            "reaction (receive timestamp → command sent, {} cycles) p50 {} µs, p99 {} µs, max {} µs; \
             waiting {}; master {}; send {}",
            self.total.cycles,
            self.total.p50_us,
            self.total.p99_us,
            self.total.max_us,
            part(&self.waiting),
            part(&self.master),
            part(&self.send)
        )
    }
}

/// [`ReactionTimes`] gathered a cycle at a time (no budget: none is over).
#[derive(Debug, Clone)]
pub struct ReactionTally {
    total: ComputeTally,
    waiting: ComputeTally,
    master: ComputeTally,
    send: ComputeTally,
}

impl Default for ReactionTally {
    fn default() -> Self {
        let tally = || ComputeTally::new(u64::MAX);
        ReactionTally {
            total: tally(),
            waiting: tally(),
            master: tally(),
            send: tally(),
        }
    }
}

impl ReactionTally {
    /// Count one cycle: the frame's receive timestamp, when the shell held it, when the master
    /// returned and when the command was sent (a clock that went back counts 0).
    pub fn add(
        &mut self,
        received: Timestamp,
        held: Timestamp,
        computed: Timestamp,
        sent: Timestamp,
    ) {
        let us = |later: Timestamp, earlier: Timestamp| {
            later
                .saturating_since(earlier)
                .as_micros()
                .min(u128::from(u64::MAX)) as u64
        };
        self.total.add(us(sent, received));
        self.waiting.add(us(held, received));
        self.master.add(us(computed, held));
        self.send.add(us(sent, computed));
    }

    /// The times so far (None: no cycle counted).
    pub fn times(&self) -> Option<ReactionTimes> {
        Some(ReactionTimes {
            total: self.total.times()?,
            waiting: self.waiting.times()?,
            master: self.master.times()?,
            send: self.send.times()?,
        })
    }
}

/// [`ComputeTimes`] gathered a cycle at a time: a histogram of whole microseconds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ComputeTally {
    /// Cycles per whole µs, up to [`ComputeTally::RANGE_US`] (longer ones in the last).
    micros: Vec<u64>,
    largest_us: u64,
    over_budget: u64,
    budget_us: u64,
}

impl ComputeTally {
    /// Longest time the histogram resolves, in µs (the largest is kept exactly).
    pub const RANGE_US: u64 = 1_000_000;

    /// A tally against the budget `budget_us`.
    pub fn new(budget_us: u64) -> Self {
        ComputeTally {
            budget_us,
            ..ComputeTally::default()
        }
    }

    /// Count one cycle that took `elapsed_us`.
    pub fn add(&mut self, elapsed_us: u64) {
        let bucket = elapsed_us.min(Self::RANGE_US) as usize;
        if self.micros.len() <= bucket {
            self.micros.resize(bucket + 1, 0);
        }
        self.micros[bucket] += 1;
        self.largest_us = self.largest_us.max(elapsed_us);
        if elapsed_us > self.budget_us {
            self.over_budget += 1;
        }
    }

    /// The times so far (None: no cycle timed).
    pub fn times(&self) -> Option<ComputeTimes> {
        let cycles: u64 = self.micros.iter().sum();
        (cycles > 0).then(|| ComputeTimes {
            cycles,
            p50_us: histogram_quantile(&self.micros, 0.5) as u64,
            p99_us: histogram_quantile(&self.micros, 0.99) as u64,
            max_us: self.largest_us,
            budget_us: self.budget_us,
            over_budget: self.over_budget,
        })
    }
}

impl std::fmt::Display for MpcCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "mpc                 {} cycles: {} solved, {} capped and {} failed (LQR command); \
             iterations p50 {} p99 {} max {}",
            self.cycles,
            self.solved,
            self.capped,
            self.failed,
            self.iterations_p50,
            self.iterations_p99,
            self.iterations_max
        )?;
        if let Some(times) = &self.compute {
            write!(f, "; {times}")?;
        }
        Ok(())
    }
}

/// Where the loop's rows go.
#[derive(Debug)]
pub enum Recorder {
    /// Kept in memory (simulation, tests).
    Memory(Vec<Row>),
    /// Sent to a writer thread.
    File(FileRecorder),
    /// Dropped.
    None,
}

impl Recorder {
    /// Record one row without blocking.
    pub fn record(&mut self, row: Row) {
        match self {
            Recorder::Memory(rows) => rows.push(row),
            Recorder::File(f) => f.record(row),
            Recorder::None => {}
        }
    }

    /// Finish: flush the file, hand back in-memory rows.
    ///
    /// # Errors
    /// The writer thread's I/O error, if any.
    pub fn finish(self) -> io::Result<Vec<Row>> {
        match self {
            Recorder::Memory(rows) => Ok(rows),
            Recorder::File(f) => f.finish().map(|()| Vec::new()),
            Recorder::None => Ok(Vec::new()),
        }
    }
}

/// A CSV file written by its own thread.
#[derive(Debug)]
pub struct FileRecorder {
    tx: Option<mpsc::Sender<Row>>,
    writer: Option<thread::JoinHandle<io::Result<()>>>,
}

impl FileRecorder {
    /// Start writing `header` and then every recorded row to `out`.
    pub fn start<W: Write + Send + 'static>(mut out: W, header: String) -> Self {
        let (tx, rx) = mpsc::channel::<Row>();
        let writer = thread::spawn(move || -> io::Result<()> {
            writeln!(out, "{header}")?;
            for row in rx {
                writeln!(out, "{}", row.to_csv())?;
            }
            out.flush()
        });
        FileRecorder {
            tx: Some(tx),
            writer: Some(writer),
        }
    }

    fn record(&mut self, row: Row) {
        if let Some(tx) = &self.tx {
            // The writer only goes away after an I/O error, reported by `finish`.
            let _ = tx.send(row);
        }
    }

    fn finish(mut self) -> io::Result<()> {
        self.tx.take();
        match self.writer.take().map(thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(io::Error::other("telemetry writer panicked")),
            None => Ok(()),
        }
    }
}

/// Write rows as CSV to `out` (header first).
///
/// # Errors
/// Any I/O error of `out`.
pub fn write_csv<W: Write>(mut out: W, state_names: &[String], rows: &[Row]) -> io::Result<()> {
    let mpc = rows.first().is_some_and(|r| r.mpc.is_some());
    writeln!(out, "{}", header(state_names, mpc))?;
    for row in rows {
        writeln!(out, "{}", row.to_csv())?;
    }
    out.flush()
}

#[cfg(test)]
mod test {

    #[test]
    fn compute_times_are_the_sorted_quantiles_in_whole_microseconds() {
        let mut tally = ComputeTally::new(50);
        assert_eq!(tally.times(), None);
        // 1..=100 µs scrambled, and one beyond the histogram's range.
        for k in 0..100u64 {
            tally.add((k * 37) % 100 + 1);
        }
        tally.add(ComputeTally::RANGE_US + 7);
        let t = tally.times().unwrap();
        // 101 values at round(100·q): the 51st and the 100th; the largest exactly.
        assert_eq!(
            (t.cycles, t.p50_us, t.p99_us, t.max_us),
            (101, 51, 100, ComputeTally::RANGE_US + 7)
        );
        // 51..=100 and the long one are over 50 µs.
        assert_eq!((t.budget_us, t.over_budget), (50, 51));
        assert_eq!(
            t.to_string(),
            "solve time per cycle (wall clock, 101 cycles) p50 51 µs, p99 100 µs, \
             max 1000007 µs; budget 50 µs (half Ts), 51 over"
        );
    }

    #[test]
    fn the_tally_counts_each_outcome_and_takes_the_sorted_iterations_quantiles() {
        let mut tally = MpcTally::default();
        assert_eq!(tally.counts(), None);
        tally.add(None);
        assert_eq!(tally.counts(), None);
        // Iterations 1..=100 in a scrambled order, every tenth capped, every 25th failed.
        for k in 0..100u32 {
            let iterations = (k * 37) % 100 + 1;
            tally.add(Some(match k {
                _ if k % 25 == 0 => MpcMark::Failed { iterations },
                _ if k % 10 == 0 => MpcMark::Capped { iterations },
                _ => MpcMark::Solved { iterations },
            }));
        }
        tally.add(Some(MpcMark::Idle));
        let c = tally.counts().unwrap();
        assert_eq!((c.cycles, c.solved, c.capped, c.failed), (100, 88, 8, 4));
        // The sorted list 1..=100 at round(99·q): the 51st and the 99th, and the largest.
        assert_eq!(
            (c.iterations_p50, c.iterations_p99, c.iterations_max),
            (51, 99, 100)
        );
    }
    use super::*;

    fn row(t: f64) -> Row {
        Row {
            time_s: t,
            sync_counter: 7,
            counts: [-12, 4095],
            estimate: vec![0.001, 0.0, -0.5, 0.25],
            reference: 0.1,
            u: -10.0,
            saturated: true,
            mpc: None,
            latency_us: 812,
            phase: Phase::Balancing,
        }
    }

    #[test]
    fn csv_row_has_one_field_per_header_column() {
        let names: Vec<String> = ["x", "dx", "phi", "dphi"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let h = header(&names, false);
        let line = row(0.01).to_csv();
        assert_eq!(h.split(',').count(), line.split(',').count());
        assert_eq!(
            line,
            "0.010000,7,-12,4095,0.001000000,0.000000000,-0.500000000,0.250000000,0.100000,-10.000000,1,812,balancing"
        );
    }

    #[test]
    fn file_recorder_writes_every_row() {
        let path = std::env::temp_dir().join(format!("telemetry-test-{}.csv", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let mut rec = Recorder::File(FileRecorder::start(io::BufWriter::new(file), "h".into()));
        for i in 0..1000 {
            rec.record(row(i as f64 * 0.01));
        }
        rec.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(text.lines().count(), 1001);
        assert!(text.lines().last().unwrap().starts_with("9.990000,"));
    }
}
