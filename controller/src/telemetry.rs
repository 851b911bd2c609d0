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
    /// SYNC → command RPDO latency measured by the controller, in µs.
    pub latency_us: u32,
    /// What the loop was doing.
    pub phase: Phase,
}

/// The CSV header for a plant whose states are `state_names`.
pub fn header(state_names: &[String]) -> String {
    let mut h = String::from("time_s,sync_counter,counts_position,counts_angle");
    for name in state_names {
        let _ = write!(h, ",est_{name}");
    }
    h.push_str(",reference,u,saturated,latency_us,phase");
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
        line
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
    writeln!(out, "{}", header(state_names))?;
    for row in rows {
        writeln!(out, "{}", row.to_csv())?;
    }
    out.flush()
}

#[cfg(test)]
mod test {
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
        let h = header(&names);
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
