//! Timing analysis of a CANopen control loop from candump logs.
//!
//! The crate owns the candump line parser ([`parse`]), the streaming analysis ([`Analyzer`]):
//! per-identifier periods, the control cycle keyed by SYNC ([`cycle`]), bus load in the three
//! stuffing modes of can-utils' `canbusload` ([`load`]), the releases a log shows
//! ([`release`]), the hop latency across a CAN gateway from a log of both sides ([`hop`]), the
//! worst-case response-time analysis of Davis, Burns, Bril and Lukkien ([`rta`]), and the
//! [`TimingReport`] with its text and JSON forms.
//!
//! It never reads a clock and never does I/O: the caller hands it bytes, lines or frames, in
//! any chunking, and gets a report back. Memory stays bounded whatever the log's length:
//! quantiles come from HDR histograms, examples and plot series are capped.
//!
//! ```
//! use timing::{AnalysisConfig, Analyzer};
//!
//! let mut analyzer = Analyzer::new(AnalysisConfig::default());
//! analyzer.push_bytes(b"(1700000000.000000) vcan0 080#01\n(1700000000.000900) vcan0 201#0F00000000\n");
//! let report = analyzer.finish();
//! assert_eq!(report.input.frames, 2);
//! ```

pub mod analysis;
pub mod cycle;
pub mod hop;
pub mod load;
pub mod parse;
pub mod release;
pub mod report;
pub mod rta;
pub mod stats;

pub use analysis::{AnalysisConfig, Analyzer, TimeFormat};
pub use cycle::{CycleSpec, Role};
pub use parse::{CanFrame, FrameKind, Line, ParseError, Parsed, Record, parse_into, parse_line};
pub use report::TimingReport;
