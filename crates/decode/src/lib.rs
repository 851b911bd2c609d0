//! A CANopen reading of candump logs, in words: what each frame means on the rig's bus.
//!
//! The crate owns the meaning: NMT commands and their target, boot-up and heartbeat states,
//! SYNC counters, EMCY codes with their CiA 301 / CiA 402 names and error-register bits, SDO
//! transfers put back together from both directions ([`sdo`]) with the object's name and its
//! value in its type ([`names`]), the catalogue's PDOs as signals in SI units, controlword
//! commands and statusword states by their CiA 402 names, and the per-node changes
//! ([`changes`]). Frames are classified by the same [`Catalogue::classify`] the controller uses
//! on the live bus; lines are read by the one candump parser of the `timing` crate.
//!
//! It never reads a clock and never does I/O (device descriptions come in parsed): the caller
//! hands it bytes or records and gets [`Event`]s back, one per frame. Bad input never panics:
//! a line that is not a record is counted in [`Stats`], with its line number.

pub mod changes;
pub mod names;
pub mod sdo;
mod text;

use protocol::catalogue::{Catalogue, EncoderScaling, Message as Classified};
use protocol::cia402::{Controlword, Statusword};
use protocol::emcy::ErrorCode;
use protocol::heartbeat::NmtState;
use protocol::id::{CobId, FunctionCode};
use protocol::nmt::NmtCommand;
use timing::parse::{self, CanFrame, Direction, FrameKind, Iface, LineSplitter, Parsed, Record};

pub use changes::{Change, ChangeKind, Changes, change_text, write_change, write_change_json};
pub use names::{Dictionaries, ObjectInfo, ValueType};
pub use sdo::{SdoObserver, SdoStep, Side};
pub use text::{write_json, write_text};

/// When a frame was logged, as the log says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Time {
    /// The log has no timestamps.
    None,
    /// Wall-clock nanoseconds since the epoch (`-l`, `-L`, `-ta`, `-tA`).
    Absolute(u64),
    /// A small text-form time (`-td` delta or `-tz` since start), in ns, as written.
    Relative(u64),
}

/// A signal of a catalogue PDO, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Signal {
    /// Name (`velocity actual`).
    pub name: &'static str,
    /// Value in `unit`.
    pub value: f64,
    /// SI unit (`m/s`, `rad`, `V`).
    pub unit: &'static str,
    /// The value on the wire.
    pub raw: i32,
}

/// What a frame means.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// NMT command to `target` (0: all nodes).
    Nmt { command: NmtCommand, target: u8 },
    /// SYNC, with its counter if it has one.
    Sync { counter: Option<u8> },
    /// An emergency.
    Emcy {
        code: ErrorCode,
        register: u8,
        vendor: [u8; 5],
    },
    /// A boot-up message or a heartbeat with the producer's NMT state.
    Heartbeat { state: NmtState },
    /// One frame of an SDO transfer.
    Sdo(Box<SdoEvent>),
    /// The drive's status PDO: statusword and one signal.
    DriveStatus {
        statusword: Statusword,
        signal: Signal,
    },
    /// The drive's command PDO: controlword and the target.
    DriveCommand {
        controlword: Controlword,
        signal: Signal,
    },
    /// A catalogue PDO with one signal (drive position, encoder positions).
    Pdo { what: &'static str, signal: Signal },
    /// A PDO of the predefined connection set the catalogue does not describe: raw bytes.
    OtherPdo { tpdo: bool, number: u8 },
    /// A frame on a catalogue COB-ID that does not decode (wrong length, remote frame).
    Malformed { error: protocol::error::Error },
    /// An error frame of the logging controller.
    ErrorFrame,
    /// A remote frame no one describes.
    Remote,
    /// Nothing describes this identifier: raw bytes.
    Unknown,
}

/// One frame of an SDO transfer, with the object's description.
#[derive(Debug, Clone, PartialEq)]
pub struct SdoEvent {
    /// Which way the frame went.
    pub side: Side,
    /// What it does.
    pub step: SdoStep,
    /// The object's name and type, when something describes it.
    pub object: Option<ObjectInfo>,
}

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// 1-based line in the log.
    pub line: u64,
    /// When.
    pub time: Time,
    /// Where.
    pub iface: Iface,
    /// The frame.
    pub frame: CanFrame,
    /// `candump -x` direction, if logged.
    pub direction: Option<Direction>,
    /// The node the frame is from or about, if any.
    pub node: Option<u8>,
    /// What it means.
    pub message: Message,
}

/// Why a line was not decoded, with its number.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// 1-based line.
    pub line: u64,
    /// Why.
    pub reason: parse::ParseError,
    /// The line's first bytes.
    pub text: String,
}

/// Lines read and what they were.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    pub lines: u64,
    /// Frames decoded (of the node asked for, if one was).
    pub frames: u64,
    /// Frames of other nodes than the one asked for.
    pub filtered: u64,
    pub blank: u64,
    /// Comments and `candump -e` explanations.
    pub annotations: u64,
    /// `...` lines.
    pub elisions: u64,
    /// candump notices.
    pub notices: u64,
    /// `DROPCOUNT` lines (capture loss).
    pub drop_counts: u64,
    pub malformed: u64,
    /// The first [`EXAMPLES`] malformed lines.
    pub malformed_examples: Vec<Skipped>,
}

/// Malformed lines quoted in [`Stats`] (all are counted).
pub const EXAMPLES: usize = 20;

/// What the decoder knows about the bus.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// The message catalogue (COB-IDs, mappings, scaling).
    pub catalogue: Catalogue,
    /// Object names and types.
    pub dictionaries: Option<Dictionaries>,
    /// Decode only frames of this node (and NMT commands to it or to all).
    pub node: Option<u8>,
}

/// Turns candump text or records into [`Event`]s.
#[derive(Debug)]
pub struct Decoder {
    meaning: Meaning,
    lines: LineSplitter,
    line_no: u64,
    stats: Stats,
    /// The record each line is parsed into (kept: the parser only writes what a line sets).
    record: Record,
    /// The event each frame is decoded into, handed on by reference.
    event: Event,
}

/// What the decoder knows about the bus and the transfers under way: everything that gives
/// a record its meaning.
#[derive(Debug)]
struct Meaning {
    catalogue: Catalogue,
    dictionaries: Dictionaries,
    node: Option<u8>,
    sdo: Vec<SdoObserver>,
    units: Units,
}

/// SI units of the catalogue's signals.
#[derive(Debug, Clone, Copy)]
struct Units {
    drive_position: &'static str,
    drive_velocity: &'static str,
    drive_target: &'static str,
    cart_encoder: &'static str,
    pendulum_encoder: &'static str,
}

fn encoder_unit(scaling: EncoderScaling) -> &'static str {
    match scaling {
        EncoderScaling::Linear { .. } => "m",
        EncoderScaling::Rotary { .. } => "rad",
    }
}

impl Decoder {
    /// A decoder for a bus described by `options`.
    pub fn new(options: Options) -> Self {
        let catalogue = options.catalogue;
        // The drive moves what the first encoder measures: a cart (m) or an arm (rad).
        let linear = matches!(
            catalogue.scaling.cart_encoder,
            EncoderScaling::Linear { .. }
        );
        let target_is_voltage =
            catalogue.drive_target_object() == Some(protocol::od::TARGET_VOLTAGE.var());
        let units = Units {
            drive_position: if linear { "m" } else { "rad" },
            drive_velocity: if linear { "m/s" } else { "rad/s" },
            drive_target: match (target_is_voltage, linear) {
                (true, _) => "V",
                (false, true) => "m/s",
                (false, false) => "rad/s",
            },
            cart_encoder: encoder_unit(catalogue.scaling.cart_encoder),
            pendulum_encoder: encoder_unit(catalogue.scaling.pendulum_encoder),
        };
        Decoder {
            meaning: Meaning {
                dictionaries: options
                    .dictionaries
                    .unwrap_or_else(|| Dictionaries::new(&catalogue)),
                catalogue,
                node: options.node,
                sdo: vec![SdoObserver::default(); 128],
                units,
            },
            lines: LineSplitter::default(),
            line_no: 0,
            stats: Stats::default(),
            record: Record::default(),
            event: Event {
                line: 0,
                time: Time::None,
                iface: Iface::default(),
                frame: CanFrame::empty(),
                direction: None,
                node: None,
                message: Message::Unknown,
            },
        }
    }

    /// Feed a chunk of the log (any chunking); `event` gets each decoded frame.
    pub fn push_bytes(&mut self, chunk: &[u8], mut event: impl FnMut(&Event)) {
        let mut lines = std::mem::take(&mut self.lines);
        lines.push(chunk, |line, too_long| {
            if self.split_line(line, too_long) {
                event(&self.event);
            }
        });
        self.lines = lines;
    }

    /// End the input (a last line without newline is read) and return the counts.
    pub fn finish(&mut self, mut event: impl FnMut(&Event)) -> &Stats {
        let mut lines = std::mem::take(&mut self.lines);
        lines.finish(|line, too_long| {
            if self.split_line(line, too_long) {
                event(&self.event);
            }
        });
        &self.stats
    }

    /// The counts so far.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Read one line as the splitter hands it on; true if it decoded into `self.event`.
    #[inline]
    fn split_line(&mut self, line: &[u8], too_long: bool) -> bool {
        if too_long {
            self.line_no += 1;
            self.stats.lines += 1;
            self.malformed(parse::ParseError::TooLong, line);
            false
        } else {
            self.read_line(line)
        }
    }

    /// Read one line (without its newline).
    pub fn push_line(&mut self, line: &[u8]) -> Option<Event> {
        self.read_line(line).then(|| self.event.clone())
    }

    /// Read one line into `self.event`; true if it is a frame to hand on.
    #[inline]
    fn read_line(&mut self, line: &[u8]) -> bool {
        self.line_no += 1;
        self.stats.lines += 1;
        match parse::parse_into(line, &mut self.record) {
            Ok(Parsed::Frame) => {
                return self.meaning.decode(
                    self.line_no,
                    &self.record,
                    &mut self.stats,
                    &mut self.event,
                );
            }
            Ok(Parsed::Blank) => self.stats.blank += 1,
            Ok(Parsed::Annotation) => self.stats.annotations += 1,
            Ok(Parsed::Elision) => self.stats.elisions += 1,
            Ok(Parsed::Notice) => self.stats.notices += 1,
            Ok(Parsed::DropCount(_)) => self.stats.drop_counts += 1,
            Err(error) => self.malformed(error, line),
        }
        false
    }

    fn malformed(&mut self, reason: parse::ParseError, line: &[u8]) {
        self.stats.malformed += 1;
        if self.stats.malformed_examples.len() < EXAMPLES {
            let text = String::from_utf8_lossy(&line[..line.len().min(120)]);
            self.stats.malformed_examples.push(Skipped {
                line: self.line_no,
                reason,
                text: text.trim_end().to_owned(),
            });
        }
    }

    /// Decode one record read from line `line`; `None` if it is of another node than the one
    /// asked for.
    pub fn decode(&mut self, line: u64, record: &Record) -> Option<Event> {
        self.meaning
            .decode(line, record, &mut self.stats, &mut self.event)
            .then(|| self.event.clone())
    }
}

impl Meaning {
    /// Decode one record read from line `line` into `event`; false (and `event` unspecified)
    /// if it is of another node than the one asked for.
    #[inline]
    fn decode(&mut self, line: u64, record: &Record, stats: &mut Stats, event: &mut Event) -> bool {
        let frame = &record.frame;
        let (node, message) = self.classify(frame);
        if let Some(wanted) = self.node {
            let about = match message {
                Message::Nmt { target, .. } => target == 0 || target == wanted,
                Message::Sync { .. } => true,
                _ => node == Some(wanted),
            };
            if !about {
                stats.filtered += 1;
                return false;
            }
        }
        stats.frames += 1;
        event.line = line;
        event.time = match record.time_kind {
            parse::TimeKind::Absolute => Time::Absolute(record.time_ns),
            parse::TimeKind::Relative => Time::Relative(record.time_ns),
            parse::TimeKind::None => Time::None,
        };
        event.iface = record.iface;
        event.frame = *frame;
        event.direction = record.direction;
        event.node = node;
        event.message = message;
        true
    }

    fn classify(&mut self, frame: &CanFrame) -> (Option<u8>, Message) {
        match frame.kind {
            FrameKind::Error => return (None, Message::ErrorFrame),
            FrameKind::Fd if frame.len > 8 => return (None, Message::Unknown),
            _ => {}
        }
        let cob = (!frame.extended)
            .then(|| CobId::new(frame.id as u16))
            .flatten();
        let (function, node) = match cob {
            Some(cob) => cob.function(),
            None => return (None, Message::Unknown),
        };
        let node = node.map(|n| n.get());
        let s = &self.catalogue.scaling;
        let signal = |name, raw: i32, per_unit: f64, unit| Signal {
            name,
            value: f64::from(raw) * per_unit,
            unit,
            raw,
        };
        let drive = Some(self.catalogue.nodes.drive.get());
        let message = match self.catalogue.classify(frame) {
            Classified::Nmt(nmt) => Message::Nmt {
                command: nmt.command,
                target: nmt.target.map_or(0, |n| n.get()),
            },
            Classified::Sync(sync) => Message::Sync {
                counter: sync.counter,
            },
            Classified::Emcy { emcy, .. } => Message::Emcy {
                code: emcy.code,
                register: emcy.register,
                vendor: emcy.vendor,
            },
            Classified::Heartbeat(hb) => Message::Heartbeat { state: hb.state },
            Classified::DriveStatus {
                statusword,
                velocity_actual,
            } => {
                return (
                    drive,
                    Message::DriveStatus {
                        statusword,
                        signal: signal(
                            "velocity actual",
                            velocity_actual,
                            s.drive_velocity_per_unit,
                            self.units.drive_velocity,
                        ),
                    },
                );
            }
            Classified::DrivePosition { position_actual } => {
                return (
                    drive,
                    Message::Pdo {
                        what: "drive TPDO2",
                        signal: signal(
                            "position actual",
                            position_actual,
                            s.drive_position_per_unit,
                            self.units.drive_position,
                        ),
                    },
                );
            }
            Classified::CartEncoder { position } => {
                return (
                    Some(self.catalogue.nodes.cart_encoder.get()),
                    Message::Pdo {
                        what: "cart encoder TPDO1",
                        signal: signal(
                            "position",
                            position,
                            s.cart_encoder.si_per_count(),
                            self.units.cart_encoder,
                        ),
                    },
                );
            }
            Classified::PendulumEncoder { position } => {
                return (
                    Some(self.catalogue.nodes.pendulum_encoder.get()),
                    Message::Pdo {
                        what: "pendulum encoder TPDO1",
                        signal: signal(
                            "position",
                            position,
                            s.pendulum_encoder.si_per_count(),
                            self.units.pendulum_encoder,
                        ),
                    },
                );
            }
            Classified::DriveCommand {
                controlword,
                target,
            } => {
                return (
                    drive,
                    Message::DriveCommand {
                        controlword,
                        signal: signal(
                            "target",
                            target,
                            s.drive_target_per_unit,
                            self.units.drive_target,
                        ),
                    },
                );
            }
            // SDO frames are read by the observer (both directions, short frames, segments).
            Classified::SdoRequest { .. } | Classified::SdoResponse { .. } => {
                self.sdo(function, node, frame)
            }
            Classified::Malformed { .. }
                if matches!(function, FunctionCode::SdoRx | FunctionCode::SdoTx)
                    && frame.kind != FrameKind::Remote =>
            {
                self.sdo(function, node, frame)
            }
            Classified::Malformed { error, .. } => Message::Malformed { error },
            Classified::Unknown { .. } => match function {
                _ if frame.kind == FrameKind::Remote => Message::Remote,
                FunctionCode::Tpdo(number) => Message::OtherPdo { tpdo: true, number },
                FunctionCode::Rpdo(number) => Message::OtherPdo {
                    tpdo: false,
                    number,
                },
                _ => Message::Unknown,
            },
        };
        let node = match message {
            Message::Nmt { target, .. } => (target != 0).then_some(target),
            Message::Sync { .. } => None,
            _ => node,
        };
        (node, message)
    }

    fn sdo(&mut self, function: FunctionCode, node: Option<u8>, frame: &CanFrame) -> Message {
        let Some(node) = node else {
            return Message::Unknown;
        };
        let side = if function == FunctionCode::SdoRx {
            Side::Request
        } else {
            Side::Response
        };
        let step = self.sdo[usize::from(node)].observe(side, frame.payload());
        let addr = match &step {
            SdoStep::ReadRequest { addr }
            | SdoStep::Write { addr, .. }
            | SdoStep::WriteStart { addr, .. }
            | SdoStep::WriteDone { addr, .. }
            | SdoStep::WriteReady { addr }
            | SdoStep::ReadDone { addr, .. }
            | SdoStep::ReadStart { addr, .. }
            | SdoStep::Abort { addr, .. } => Some(*addr),
            SdoStep::WriteSegment { addr, .. }
            | SdoStep::WriteSegmentAck { addr, .. }
            | SdoStep::ReadSegmentRequest { addr }
            | SdoStep::ReadSegment { addr, .. } => *addr,
            SdoStep::Block { .. } | SdoStep::Invalid { .. } | SdoStep::Empty { .. } => None,
        };
        let object = addr.and_then(|addr| self.dictionaries.lookup(node, addr));
        Message::Sdo(Box::new(SdoEvent { side, step, object }))
    }
}
