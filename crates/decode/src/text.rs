//! Events in words: one text line or one JSON object per frame.

use std::fmt::Write as _;
use std::io::{self, Write};

use protocol::cia402::{Command, Controlword, ModeOfOperation, State, Statusword};
use protocol::emcy::{ErrorCode, register};
use protocol::heartbeat::NmtState;
use protocol::nmt::NmtCommand;
use protocol::od::{self, ObjectAddr};
use serde_json::{Map, Value, json};
use timing::parse::{Direction, FrameKind};

use crate::names::ValueType;
use crate::sdo::{SdoStep, Side};
use crate::{Event, Message, SdoEvent, Signal, Time};

/// Write `time` as candump does, `(seconds.fraction)` with 6 digits (9 when the log has
/// nanoseconds); nothing for [`Time::None`].
pub(crate) fn write_time(out: &mut Vec<u8>, time: Time) {
    let ns = match time {
        Time::None => return,
        Time::Absolute(ns) | Time::Relative(ns) => ns,
    };
    let (seconds, fraction) = (ns / 1_000_000_000, ns % 1_000_000_000);
    out.push(b'(');
    // Epoch seconds have ten digits: the last eight of them at a fixed width.
    if seconds >= 100_000_000 {
        push_u64(out, seconds / 100_000_000);
        push_fixed::<8>(out, seconds % 100_000_000);
    } else {
        push_u64(out, seconds);
    }
    out.push(b'.');
    if fraction % 1000 == 0 {
        push_fixed::<6>(out, fraction / 1000);
    } else {
        push_fixed::<9>(out, fraction);
    }
    out.extend_from_slice(b") ");
}

/// The decimal digit pairs `00` to `99`, for formatting two digits per division.
const PAIRS: &[u8; 200] = b"\
0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// Write `n` in decimal at the end of `buf`, two digits per division; return where its
/// first digit is.
fn digits_into(buf: &mut [u8; 20], mut n: u64) -> usize {
    let mut i = buf.len();
    while n >= 100 {
        let pair = (n % 100) as usize * 2;
        n /= 100;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[pair..pair + 2]);
    }
    if n >= 10 {
        let pair = n as usize * 2;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[pair..pair + 2]);
    } else {
        i -= 1;
        buf[i] = b'0' + n as u8;
    }
    i
}

/// Append `n` in decimal (the hot path formats several numbers per frame; `write!` costs
/// several times more). One and two digits, the common case, take no loop and no copy of
/// variable length.
fn push_u64(out: &mut Vec<u8>, n: u64) {
    if n < 10 {
        out.push(b'0' + n as u8);
    } else if n < 100 {
        let pair = n as usize * 2;
        out.extend_from_slice(&[PAIRS[pair], PAIRS[pair + 1]]);
    } else {
        let mut buf = [0u8; 20];
        let start = digits_into(&mut buf, n);
        out.extend_from_slice(&buf[start..]);
    }
}

/// Append `n` (below `10^W`) as exactly `W` decimal digits, zero-padded: unrolled, one
/// fixed-size copy.
fn push_fixed<const W: usize>(out: &mut Vec<u8>, mut n: u64) {
    let mut buf = [b'0'; W];
    let mut i = W;
    while i >= 2 {
        let pair = (n % 100) as usize * 2;
        n /= 100;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[pair..pair + 2]);
    }
    if i == 1 {
        buf[0] = b'0' + (n % 10) as u8;
    }
    out.extend_from_slice(&buf);
}

/// Append `n` in decimal with at least `width` (at most 20) digits, zero-padded.
fn push_padded(out: &mut Vec<u8>, n: u64, width: usize) {
    let mut buf = [b'0'; 20];
    let start = digits_into(&mut buf, n).min(buf.len() - width);
    out.extend_from_slice(&buf[start..]);
}

/// Append the low `digits` (1..=8) hex digits of `n` (upper case).
fn push_hex(out: &mut Vec<u8>, n: u32, digits: u32) {
    // Left-aligned in a fixed-size buffer, copied whole and cut to length.
    let shifted = n.wrapping_shl(32 - 4 * digits);
    let mut buf = [0u8; 8];
    for (i, b) in buf.iter_mut().enumerate() {
        *b = HEX[((shifted >> (28 - 4 * i)) & 0xF) as usize];
    }
    let len = out.len();
    out.extend_from_slice(&buf);
    out.truncate(len + digits as usize);
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn push_hex_byte(out: &mut Vec<u8>, b: u8) {
    out.extend_from_slice(&[HEX[usize::from(b >> 4)], HEX[usize::from(b & 0xF)]]);
}

/// Append a 16-bit word as `0x` and four lower-case hex digits, as `{:#06x}` does.
fn push_word(out: &mut Vec<u8>, word: u16) {
    const LOWER: &[u8; 16] = b"0123456789abcdef";
    let nibble = |shift: u16| LOWER[usize::from((word >> shift) & 0xF)];
    out.extend_from_slice(&[b'0', b'x', nibble(12), nibble(8), nibble(4), nibble(0)]);
}

/// `x` rounded to the nearest integer, half away from zero, as [`f64::round`] does, for
/// finite `|x| < 9e18` (truncation is one instruction; `round` is a library call here).
fn round_to_i64(x: f64) -> i64 {
    let truncated = x as i64;
    // Exact: below 2^52 the fraction is representable, above it `x` is an integer.
    let fraction = x - truncated as f64;
    if fraction >= 0.5 {
        truncated + 1
    } else if fraction <= -0.5 {
        truncated - 1
    } else {
        truncated
    }
}

/// A value with 6 decimals, by integer arithmetic (the hot path prints one per PDO).
fn write_fixed6(out: &mut Vec<u8>, value: f64) {
    let scaled = value * 1e6;
    if !scaled.is_finite() || scaled.abs() >= 9e18 {
        let _ = write!(out, "{value}");
        return;
    }
    let scaled = round_to_i64(scaled);
    if scaled < 0 {
        out.push(b'-');
    }
    let magnitude = scaled.unsigned_abs();
    push_u64(out, magnitude / 1_000_000);
    out.push(b'.');
    push_fixed::<6>(out, magnitude % 1_000_000);
}

/// The name of an NMT command.
pub fn nmt_command_name(command: NmtCommand) -> String {
    match command {
        NmtCommand::Start => "start".into(),
        NmtCommand::Stop => "stop".into(),
        NmtCommand::EnterPreOperational => "enter pre-operational".into(),
        NmtCommand::ResetNode => "reset node".into(),
        NmtCommand::ResetCommunication => "reset communication".into(),
        NmtCommand::Unknown(raw) => format!("unknown command {raw:#04x}"),
    }
}

/// The name of an NMT state as a heartbeat reports it.
pub fn nmt_state_name(state: NmtState) -> String {
    match state {
        NmtState::BootUp => "boot-up".into(),
        NmtState::Stopped => "stopped".into(),
        NmtState::Operational => "operational".into(),
        NmtState::PreOperational => "pre-operational".into(),
        NmtState::Unknown(raw) => format!("unknown state {raw:#04x}"),
    }
}

/// The CiA 402 name of the command a controlword gives.
pub fn command_name(controlword: Controlword) -> &'static str {
    match controlword.command() {
        Command::Shutdown => "shutdown",
        Command::SwitchOn => "switch on",
        Command::EnableOperation => "enable operation",
        Command::DisableVoltage => "disable voltage",
        Command::QuickStop => "quick stop",
        Command::FaultReset => "fault reset",
    }
}

/// The CiA 402 state a statusword shows, or why none.
pub fn state_name(statusword: Statusword) -> String {
    match statusword.state() {
        Some(state) => state.to_string(),
        None => "no CiA 402 state".into(),
    }
}

/// The name of a mode of operation.
pub fn mode_name(raw: i8) -> String {
    let name = match ModeOfOperation::from(raw) {
        ModeOfOperation::NoMode => "no mode",
        ModeOfOperation::ProfilePosition => "profile position",
        ModeOfOperation::Velocity => "velocity",
        ModeOfOperation::ProfileVelocity => "profile velocity",
        ModeOfOperation::ProfileTorque => "profile torque",
        ModeOfOperation::Homing => "homing",
        ModeOfOperation::InterpolatedPosition => "interpolated position",
        ModeOfOperation::CyclicSynchronousPosition => "cyclic synchronous position",
        ModeOfOperation::CyclicSynchronousVelocity => "cyclic synchronous velocity",
        ModeOfOperation::CyclicSynchronousTorque => "cyclic synchronous torque",
        ModeOfOperation::VendorVoltage => "vendor voltage mode",
        ModeOfOperation::Unknown(_) => return format!("mode {raw}"),
    };
    format!("{name} ({raw})")
}

/// An EMCY error code: its own name, else its CiA 301 class.
pub fn error_code_name(code: ErrorCode) -> String {
    let named = code.to_string();
    if named.starts_with("error 0x") {
        format!("{:#06x} ({})", code.0, code.class())
    } else {
        named
    }
}

/// The bits set in an error register (0x1001).
pub fn register_bits(bits: u8) -> String {
    const NAMES: [(u8, &str); 7] = [
        (register::GENERIC, "generic"),
        (register::CURRENT, "current"),
        (register::VOLTAGE, "voltage"),
        (register::TEMPERATURE, "temperature"),
        (register::COMMUNICATION, "communication"),
        (register::DEVICE_PROFILE, "device profile"),
        (register::MANUFACTURER, "manufacturer"),
    ];
    let names: Vec<&str> = NAMES
        .iter()
        .filter(|(bit, _)| bits & bit != 0)
        .map(|(_, name)| *name)
        .collect();
    if bits == 0 {
        "0x00".into()
    } else if bits & 0x40 != 0 {
        format!("{bits:#04x} [{}, reserved bit 6]", names.join(", "))
    } else {
        format!("{bits:#04x} [{}]", names.join(", "))
    }
}

/// The error classes of an error frame (SocketCAN's `CAN_ERR_*` bits of the identifier).
fn error_classes(id: u32) -> String {
    const CLASSES: [&str; 10] = [
        "tx-timeout",
        "lost-arbitration",
        "controller-problem",
        "protocol-violation",
        "transceiver-status",
        "no-acknowledgement-on-tx",
        "bus-off",
        "bus-error",
        "restarted-after-bus-off",
        "error-counter-tx-rx",
    ];
    let names: Vec<&str> = CLASSES
        .iter()
        .enumerate()
        .filter(|(bit, _)| id & (1 << bit) != 0)
        .map(|(_, name)| *name)
        .collect();
    if names.is_empty() {
        format!("class {id:#x}")
    } else {
        names.join(", ")
    }
}

fn little_endian(data: &[u8]) -> u64 {
    data.iter()
        .take(8)
        .rev()
        .fold(0u64, |acc, &b| acc << 8 | u64::from(b))
}

/// A value in its type, with the CiA 402 meaning of the objects that have one.
pub fn format_value(addr: ObjectAddr, value_type: Option<ValueType>, data: &[u8]) -> String {
    let raw = little_endian(data);
    let index = addr.index;
    if index == od::CONTROLWORD && data.len() >= 2 {
        let cw = Controlword(raw as u16);
        return format!("{:#06x} ({})", cw.0, command_name(cw));
    }
    if index == od::STATUSWORD && data.len() >= 2 {
        let sw = Statusword(raw as u16);
        return format!("{:#06x} ({})", sw.0, state_name(sw));
    }
    if (index == od::MODES_OF_OPERATION || index == od::MODES_OF_OPERATION_DISPLAY)
        && !data.is_empty()
    {
        return mode_name(data[0] as i8);
    }
    if (index == od::ERROR_CODE && data.len() >= 2) || index.0 == 0x1003 && addr.sub > 0 {
        return error_code_name(ErrorCode(raw as u16));
    }
    if index == od::ERROR_REGISTER && !data.is_empty() {
        return register_bits(data[0]);
    }
    let mapping = (0x1600..=0x17FF).contains(&index.0) || (0x1A00..=0x1BFF).contains(&index.0);
    if mapping && addr.sub > 0 && data.len() == 4 {
        let entry = ObjectAddr::new((raw >> 16) as u16, (raw >> 8) as u8);
        return format!("{raw:#010x} ({entry}, {} bits)", raw & 0xFF);
    }
    match value_type {
        Some(ValueType::Boolean) => (if raw != 0 { "true" } else { "false" }).into(),
        Some(ValueType::Signed(bits)) if data.len() * 8 >= usize::from(bits) => {
            let shift = 64 - u32::from(bits);
            let value = ((raw << shift) as i64) >> shift;
            value.to_string()
        }
        Some(ValueType::Unsigned(bits)) if data.len() * 8 >= usize::from(bits) => {
            let mask = if bits >= 64 {
                u64::MAX
            } else {
                (1u64 << bits) - 1
            };
            let value = raw & mask;
            if value > 9 && index.0 < 0x2000 {
                format!("{value} ({value:#x})")
            } else {
                value.to_string()
            }
        }
        Some(ValueType::Real32) if data.len() == 4 => f32::from_bits(raw as u32).to_string(),
        Some(ValueType::Real64) if data.len() == 8 => f64::from_bits(raw).to_string(),
        Some(ValueType::Text) => {
            let end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
            format!("{:?}", String::from_utf8_lossy(&data[..end]))
        }
        _ => raw_value(data),
    }
}

/// Bytes whose type is unknown: a little-endian number when they could be one.
fn raw_value(data: &[u8]) -> String {
    match data.len() {
        1 | 2 | 4 => {
            let raw = little_endian(data);
            format!("{raw:#0width$x} ({raw})", width = 2 + 2 * data.len())
        }
        _ => {
            let mut text = String::new();
            for (i, b) in data.iter().enumerate() {
                let _ = write!(text, "{}{b:02X}", if i > 0 { " " } else { "" });
            }
            format!("{} bytes [{text}]", data.len())
        }
    }
}

fn object_label(sdo: &SdoEvent, addr: ObjectAddr) -> String {
    match &sdo.object {
        Some(info) => format!("{addr} {}", info.name),
        None => addr.to_string(),
    }
}

/// The meaning of one SDO frame.
pub fn sdo_text(sdo: &SdoEvent) -> String {
    let value_type = sdo.object.as_ref().map(|o| o.value_type);
    let label = |addr: ObjectAddr| object_label(sdo, addr);
    let some_label =
        |addr: Option<ObjectAddr>| addr.map_or_else(|| "(transfer not seen)".to_owned(), label);
    match &sdo.step {
        SdoStep::ReadRequest { addr } => format!("SDO read {}", label(*addr)),
        SdoStep::Write { addr, data } => format!(
            "SDO write {} = {}",
            label(*addr),
            format_value(*addr, value_type, data)
        ),
        SdoStep::WriteStart { addr, size } => match size {
            Some(size) => format!("SDO write {}: segmented, {size} bytes", label(*addr)),
            None => format!("SDO write {}: segmented", label(*addr)),
        },
        SdoStep::WriteDone { addr, .. } => format!("SDO write {}: done", label(*addr)),
        SdoStep::WriteReady { addr } => format!("SDO write {}: ready for segments", label(*addr)),
        SdoStep::WriteSegment { addr, bytes, last } => format!(
            "SDO write {}: segment of {bytes} bytes{}",
            some_label(*addr),
            if *last { ", last" } else { "" }
        ),
        SdoStep::WriteSegmentAck { addr, done } => match (addr, done) {
            (Some(addr), Some(data)) => format!(
                "SDO write {} = {}: done",
                label(*addr),
                format_value(*addr, value_type, data)
            ),
            _ => format!("SDO write {}: segment received", some_label(*addr)),
        },
        SdoStep::ReadDone { addr, data } => format!(
            "SDO read {} = {}",
            label(*addr),
            format_value(*addr, value_type, data)
        ),
        SdoStep::ReadStart { addr, size } => match size {
            Some(size) => format!("SDO read {}: segmented, {size} bytes", label(*addr)),
            None => format!("SDO read {}: segmented", label(*addr)),
        },
        SdoStep::ReadSegmentRequest { addr } => {
            format!("SDO read {}: next segment", some_label(*addr))
        }
        SdoStep::ReadSegment { addr, bytes, done } => match (addr, done) {
            (Some(addr), Some(data)) => format!(
                "SDO read {} = {}",
                label(*addr),
                format_value(*addr, value_type, data)
            ),
            _ => format!("SDO read {}: segment of {bytes} bytes", some_label(*addr)),
        },
        SdoStep::Abort { addr, code, side } => format!(
            "SDO abort by the {} on {}: {}",
            match side {
                Side::Request => "client",
                Side::Response => "server",
            },
            label(*addr),
            match code.description() {
                Some(text) => format!("{text} ({:#010x})", code.0),
                None => format!("{:#010x} (not a CiA 301 abort code)", code.0),
            }
        ),
        SdoStep::Block { side } => format!(
            "SDO block transfer {} (not reassembled)",
            match side {
                Side::Request => "request",
                Side::Response => "response",
            }
        ),
        SdoStep::Invalid { command, .. } => {
            format!("SDO command {command:#04x} not valid in this direction")
        }
        SdoStep::Empty { .. } => "SDO frame without data".into(),
    }
}

fn write_signal(out: &mut Vec<u8>, signal: &Signal) {
    out.extend_from_slice(signal.name.as_bytes());
    out.push(b' ');
    write_fixed6(out, signal.value);
    out.push(b' ');
    out.extend_from_slice(signal.unit.as_bytes());
}

fn write_node(out: &mut Vec<u8>, node: Option<u8>) {
    if let Some(node) = node {
        out.extend_from_slice(b"node ");
        push_u64(out, u64::from(node));
        out.push(b' ');
    }
}

/// The meaning of an event, without time and frame.
pub fn write_meaning(out: &mut Vec<u8>, event: &Event) {
    match &event.message {
        Message::Nmt { command, target } => {
            let _ = write!(out, "NMT {} → ", nmt_command_name(*command));
            let _ = match target {
                0 => write!(out, "all nodes"),
                n => write!(out, "node {n}"),
            };
        }
        Message::Sync { counter } => {
            out.extend_from_slice(b"SYNC");
            if let Some(c) = counter {
                out.extend_from_slice(b" counter ");
                push_u64(out, u64::from(*c));
            }
        }
        Message::Emcy {
            code,
            register,
            vendor,
        } => {
            write_node(out, event.node);
            let _ = write!(
                out,
                "EMCY {}, error register {}",
                error_code_name(*code),
                register_bits(*register)
            );
            if vendor.iter().any(|&b| b != 0) {
                out.extend_from_slice(b", vendor");
                for b in vendor {
                    out.push(b' ');
                    push_hex_byte(out, *b);
                }
            }
        }
        Message::Heartbeat { state } => {
            write_node(out, event.node);
            let _ = match state {
                NmtState::BootUp => write!(out, "boot-up"),
                state => write!(out, "heartbeat: {}", nmt_state_name(*state)),
            };
        }
        Message::Sdo(sdo) => {
            write_node(out, event.node);
            out.extend_from_slice(sdo_text(sdo).as_bytes());
        }
        Message::DriveStatus { statusword, signal } => {
            write_node(out, event.node);
            out.extend_from_slice(b"drive TPDO1: statusword ");
            push_word(out, statusword.0);
            out.extend_from_slice(b" (");
            out.extend_from_slice(match statusword.state() {
                Some(state) => state_str(state).as_bytes(),
                None => b"no CiA 402 state",
            });
            out.extend_from_slice(b"), ");
            write_signal(out, signal);
        }
        Message::DriveCommand {
            controlword,
            signal,
        } => {
            write_node(out, event.node);
            out.extend_from_slice(b"drive RPDO1: controlword ");
            push_word(out, controlword.0);
            out.extend_from_slice(b" (");
            out.extend_from_slice(command_name(*controlword).as_bytes());
            if controlword.halt() {
                out.extend_from_slice(b", halt");
            }
            out.extend_from_slice(b"), ");
            write_signal(out, signal);
        }
        Message::Pdo { what, signal } => {
            write_node(out, event.node);
            out.extend_from_slice(what.as_bytes());
            out.extend_from_slice(b": ");
            write_signal(out, signal);
        }
        Message::OtherPdo { tpdo, number } => {
            write_node(out, event.node);
            let _ = write!(
                out,
                "{}{number} (not in the catalogue)",
                if *tpdo { "TPDO" } else { "RPDO" }
            );
        }
        Message::Malformed { error } => {
            write_node(out, event.node);
            let _ = write!(out, "not a valid catalogue frame: {error}");
        }
        Message::ErrorFrame => {
            let _ = write!(out, "error frame: {}", error_classes(event.frame.id));
        }
        Message::Remote => {
            write_node(out, event.node);
            out.extend_from_slice(b"remote request");
        }
        Message::Unknown => out.extend_from_slice(b"not described"),
    }
}

/// A CiA 402 state's name, as its `Display` writes it, without formatting machinery.
fn state_str(state: State) -> &'static str {
    match state {
        State::NotReadyToSwitchOn => "not ready to switch on",
        State::SwitchOnDisabled => "switch on disabled",
        State::ReadyToSwitchOn => "ready to switch on",
        State::SwitchedOn => "switched on",
        State::OperationEnabled => "operation enabled",
        State::QuickStopActive => "quick stop active",
        State::FaultReactionActive => "fault reaction active",
        State::Fault => "fault",
    }
}

/// Append one text line for `event`: time (when the log has one), interface, identifier,
/// length and bytes as candump shows them, then the meaning.
pub fn write_text(out: &mut Vec<u8>, event: &Event) {
    write_time(out, event.time);
    out.extend_from_slice(event.iface.as_bytes());
    out.extend_from_slice(b"  ");
    let frame = &event.frame;
    let id = frame.key() & !(timing::parse::RTR_FLAG | timing::parse::EFF_FLAG);
    let id = if frame.kind == FrameKind::Error {
        id | timing::parse::ERR_FLAG
    } else {
        id
    };
    push_hex(out, id, if frame.extended { 8 } else { 3 });
    if let Some(direction) = event.direction {
        out.extend_from_slice(match direction {
            Direction::Received => b" RX",
            Direction::Transmitted => b" TX",
        });
    }
    out.extend_from_slice(b"  [");
    if frame.kind == FrameKind::Fd {
        push_padded(out, u64::from(frame.len), 2);
    } else {
        push_u64(out, u64::from(frame.len));
    }
    out.extend_from_slice(b"] ");
    let width = out.len() + 3 * 8;
    if frame.kind == FrameKind::Remote {
        out.extend_from_slice(b"remote");
    } else {
        let payload = frame.payload();
        let mut bytes = [b' '; 3 * 64];
        for (cell, b) in bytes.chunks_exact_mut(3).zip(payload) {
            cell[1] = HEX[usize::from(b >> 4)];
            cell[2] = HEX[usize::from(b & 0xF)];
        }
        // A classic payload and its padding are the first 24 bytes: one fixed-size copy.
        match payload.len() {
            0..=8 => out.extend_from_slice(&bytes[..3 * 8]),
            n => out.extend_from_slice(&bytes[..3 * n]),
        }
    }
    if out.len() < width {
        out.resize(width, b' ');
    }
    out.extend_from_slice(b"   ");
    write_meaning(out, event);
    out.push(b'\n');
}

fn time_json(time: Time) -> (Value, Value) {
    match time {
        Time::None => (Value::Null, Value::Null),
        Time::Absolute(ns) => (json!(ns as f64 * 1e-9), json!("absolute")),
        Time::Relative(ns) => (json!(ns as f64 * 1e-9), json!("relative")),
    }
}

fn signal_json(map: &mut Map<String, Value>, signal: &Signal) {
    map.insert(
        signal.name.replace(' ', "_") + "_" + &signal.unit.replace('/', "_per_"),
        json!(signal.value),
    );
    map.insert(signal.name.replace(' ', "_") + "_raw", json!(signal.raw));
}

/// Write one JSON object (one line) for `event`.
///
/// # Errors
/// Those of `out`.
pub fn write_json(out: &mut impl Write, event: &Event) -> io::Result<()> {
    let mut map = Map::new();
    let (t, t_kind) = time_json(event.time);
    map.insert("line".into(), json!(event.line));
    map.insert("t_s".into(), t);
    map.insert("time".into(), t_kind);
    map.insert("iface".into(), json!(event.iface.to_string_lossy()));
    let frame = &event.frame;
    map.insert(
        "id".into(),
        json!(if frame.extended {
            format!("{:08X}", frame.id)
        } else {
            format!("{:03X}", frame.id)
        }),
    );
    let mut data = String::new();
    for b in frame.payload() {
        let _ = write!(data, "{b:02X}");
    }
    map.insert("data".into(), json!(data));
    if let Some(direction) = event.direction {
        map.insert(
            "direction".into(),
            json!(match direction {
                Direction::Received => "rx",
                Direction::Transmitted => "tx",
            }),
        );
    }
    map.insert("node".into(), json!(event.node));
    let kind = match &event.message {
        Message::Nmt { command, target } => {
            map.insert("command".into(), json!(nmt_command_name(*command)));
            map.insert("target".into(), json!(target));
            "nmt"
        }
        Message::Sync { counter } => {
            map.insert("counter".into(), json!(counter));
            "sync"
        }
        Message::Emcy { code, register, .. } => {
            map.insert("error_code".into(), json!(format!("{:#06x}", code.0)));
            map.insert("error".into(), json!(error_code_name(*code)));
            map.insert("error_register".into(), json!(register));
            "emcy"
        }
        Message::Heartbeat { state } => {
            map.insert("state".into(), json!(nmt_state_name(*state)));
            if *state == NmtState::BootUp {
                "boot-up"
            } else {
                "heartbeat"
            }
        }
        Message::Sdo(sdo) => {
            if let Some(object) = &sdo.object {
                map.insert("object".into(), json!(object.name));
            }
            "sdo"
        }
        Message::DriveStatus { statusword, signal } => {
            map.insert("statusword".into(), json!(statusword.0));
            map.insert(
                "state".into(),
                json!(statusword.state().map(|s: State| s.to_string())),
            );
            signal_json(&mut map, signal);
            "drive-status"
        }
        Message::DriveCommand {
            controlword,
            signal,
        } => {
            map.insert("controlword".into(), json!(controlword.0));
            map.insert("command".into(), json!(command_name(*controlword)));
            signal_json(&mut map, signal);
            "drive-command"
        }
        Message::Pdo { what, signal } => {
            map.insert("pdo".into(), json!(what));
            signal_json(&mut map, signal);
            "pdo"
        }
        Message::OtherPdo { .. } => "other-pdo",
        Message::Malformed { .. } => "malformed",
        Message::ErrorFrame => "error-frame",
        Message::Remote => "remote",
        Message::Unknown => "unknown",
    };
    map.insert("kind".into(), json!(kind));
    let mut meaning = Vec::new();
    write_meaning(&mut meaning, event);
    map.insert(
        "text".into(),
        json!(String::from_utf8_lossy(&meaning).into_owned()),
    );
    serde_json::to_writer(&mut *out, &Value::Object(map))?;
    out.write_all(b"\n")
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn rounding_and_digits_agree_with_std() {
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut values = vec![
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4503599627370495.5,
            4503599627370497.0,
            8.9e18,
            -8.9e18,
            0.0,
            -0.0,
        ];
        for _ in 0..10_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let raw = x as u32 as i32;
            values.push(f64::from(raw) * 1e-6 * 1e6);
            values.push(f64::from(raw) * (std::f64::consts::TAU / 4096.0) * 1e6);
            values.push(f64::from(raw >> (x >> 59)) + 0.5);
        }
        for v in values {
            assert_eq!(round_to_i64(v), v.round() as i64, "{v:e}");
            let mut out = Vec::new();
            write_fixed6(&mut out, v * 1e-6);
            let rounded = (v * 1e-6 * 1e6).round() as i64;
            let sign = if rounded < 0 { "-" } else { "" };
            let m = rounded.unsigned_abs();
            let expected = format!("{sign}{}.{:06}", m / 1_000_000, m % 1_000_000);
            assert_eq!(String::from_utf8(out).unwrap(), expected);
        }
        for n in [
            0,
            9,
            10,
            99,
            100,
            12_345,
            99_999_999,
            100_000_000,
            1_700_000_000,
            u64::MAX,
        ] {
            let mut out = Vec::new();
            push_u64(&mut out, n);
            push_padded(&mut out, n, 6);
            push_padded(&mut out, n, 9);
            push_fixed::<6>(&mut out, n % 1_000_000);
            push_fixed::<9>(&mut out, n % 1_000_000_000);
            assert_eq!(
                String::from_utf8(out).unwrap(),
                format!(
                    "{n}{n:06}{n:09}{:06}{:09}",
                    n % 1_000_000,
                    n % 1_000_000_000
                )
            );
        }
    }

    #[test]
    fn fixed_point_and_values() {
        let mut out = Vec::new();
        write_fixed6(&mut out, -0.0123456);
        out.push(b' ');
        write_fixed6(&mut out, 12.5);
        assert_eq!(out, b"-0.012346 12.500000");
        assert_eq!(
            format_value(od::MODES_OF_OPERATION.var(), None, &[9]),
            "cyclic synchronous velocity (9)"
        );
        assert_eq!(
            format_value(od::CONTROLWORD.var(), None, &[0x80, 0]),
            "0x0080 (fault reset)"
        );
        assert_eq!(
            format_value(
                ObjectAddr::new(0x1A00, 1),
                Some(ValueType::Unsigned(32)),
                &[0x10, 0, 0x41, 0x60]
            ),
            "0x60410010 (0x6041:00, 16 bits)"
        );
        assert_eq!(
            format_value(
                ObjectAddr::new(0x2000, 0),
                Some(ValueType::Signed(16)),
                &[0xFE, 0xFF]
            ),
            "-2"
        );
        assert_eq!(
            format_value(ObjectAddr::new(0x2000, 0), None, &[0x0A, 0x02, 0, 0]),
            "0x0000020a (522)"
        );
        assert_eq!(
            error_code_name(ErrorCode(0x2311)),
            "0x2311 (current, device output side)"
        );
        assert_eq!(error_code_name(ErrorCode(0x8110)), "CAN overrun (0x8110)");
        assert_eq!(register_bits(0x11), "0x11 [generic, communication]");
        assert_eq!(register_bits(0), "0x00");
        let mut out = Vec::new();
        push_padded(&mut out, 42, 6);
        push_word(&mut out, 0x0A3F);
        push_hex(&mut out, 0x1FF, 3);
        assert_eq!(out, b"0000420x0a3f1FF");
        for state in [
            State::NotReadyToSwitchOn,
            State::SwitchOnDisabled,
            State::ReadyToSwitchOn,
            State::SwitchedOn,
            State::OperationEnabled,
            State::QuickStopActive,
            State::FaultReactionActive,
            State::Fault,
        ] {
            assert_eq!(state_str(state), state.to_string());
        }
    }
}
