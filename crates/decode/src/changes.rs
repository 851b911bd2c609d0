//! What changed per node, from the decoded frames: NMT state, CiA 402 state, mode of
//! operation, faults (EMCY) and fault resets (the rising edge of controlword bit 7).

use std::collections::HashMap;
use std::io::Write as _;

use protocol::cia402::{Controlword, State, Statusword, controlword};
use protocol::emcy::ErrorCode;
use protocol::heartbeat::NmtState;
use protocol::od;

use crate::sdo::SdoStep;
use crate::text::{error_code_name, mode_name, nmt_state_name, register_bits, write_time};
use crate::{Event, Message, Time};

/// One change of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChangeKind {
    /// The NMT state a heartbeat (or boot-up) reports.
    Nmt {
        from: Option<NmtState>,
        to: NmtState,
    },
    /// The CiA 402 state a statusword shows.
    Cia402 { from: Option<State>, to: State },
    /// The mode of operation written (0x6060, acknowledged) or read (0x6060, 0x6061).
    Mode { from: Option<i8>, to: i8 },
    /// An emergency with an error code.
    Fault { code: ErrorCode, register: u8 },
    /// An emergency with code 0x0000: the errors are gone.
    ErrorReset,
    /// A controlword with a rising edge of bit 7.
    FaultReset { controlword: u16 },
}

/// A change, where and when it was seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Change {
    /// 1-based line of the frame.
    pub line: u64,
    /// When, as the log says.
    pub time: Time,
    /// The node.
    pub node: u8,
    /// What changed.
    pub kind: ChangeKind,
}

#[derive(Debug, Clone, Copy, Default)]
struct NodeState {
    nmt: Option<NmtState>,
    cia402: Option<State>,
    mode: Option<i8>,
    controlword: Option<u16>,
}

/// Follows every node's state through the events.
#[derive(Debug, Clone, Default)]
pub struct Changes {
    nodes: HashMap<u8, NodeState>,
}

impl Changes {
    /// Read one event; `change` gets what it changed.
    pub fn observe(&mut self, event: &Event, mut change: impl FnMut(Change)) {
        let Some(node) = event.node else {
            return;
        };
        let mut emit = |kind| {
            change(Change {
                line: event.line,
                time: event.time,
                node,
                kind,
            })
        };
        let state = self.nodes.entry(node).or_default();
        match &event.message {
            Message::Heartbeat { state: to }
                if state.nmt != Some(*to) || *to == NmtState::BootUp =>
            {
                emit(ChangeKind::Nmt {
                    from: state.nmt,
                    to: *to,
                });
                state.nmt = Some(*to);
            }
            Message::Emcy { code, register, .. } => {
                if *code == ErrorCode::NO_ERROR {
                    emit(ChangeKind::ErrorReset);
                } else {
                    emit(ChangeKind::Fault {
                        code: *code,
                        register: *register,
                    });
                }
            }
            Message::DriveStatus { statusword, .. } => status(state, *statusword, &mut emit),
            Message::DriveCommand { controlword, .. } => command(state, *controlword, &mut emit),
            Message::Sdo(sdo) => {
                let (addr, data) = match &sdo.step {
                    SdoStep::WriteDone {
                        addr,
                        data: Some(data),
                    } => (*addr, data),
                    SdoStep::WriteSegmentAck {
                        addr: Some(addr),
                        done: Some(data),
                    } => (*addr, data),
                    SdoStep::ReadDone { addr, data } => (*addr, data),
                    SdoStep::ReadSegment {
                        addr: Some(addr),
                        done: Some(data),
                        ..
                    } => (*addr, data),
                    _ => return,
                };
                let written = matches!(
                    sdo.step,
                    SdoStep::WriteDone { .. } | SdoStep::WriteSegmentAck { .. }
                );
                let word = data.get(..2).map(|b| u16::from_le_bytes([b[0], b[1]]));
                match addr.index {
                    od::MODES_OF_OPERATION | od::MODES_OF_OPERATION_DISPLAY => {
                        // A write of 0x6060 is a request; the display says what the drive does.
                        if let Some(&raw) = data.first() {
                            let to = raw as i8;
                            if state.mode != Some(to) {
                                emit(ChangeKind::Mode {
                                    from: state.mode,
                                    to,
                                });
                                state.mode = Some(to);
                            }
                        }
                    }
                    od::STATUSWORD if !written => {
                        if let Some(word) = word {
                            status(state, Statusword(word), &mut emit);
                        }
                    }
                    od::CONTROLWORD if written => {
                        if let Some(word) = word {
                            command(state, Controlword(word), &mut emit);
                        }
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }
}

fn status(state: &mut NodeState, statusword: Statusword, emit: &mut impl FnMut(ChangeKind)) {
    if let Some(to) = statusword.state() {
        if state.cia402 != Some(to) {
            emit(ChangeKind::Cia402 {
                from: state.cia402,
                to,
            });
            state.cia402 = Some(to);
        }
    }
}

fn command(state: &mut NodeState, cw: Controlword, emit: &mut impl FnMut(ChangeKind)) {
    let rising = cw.0 & controlword::FAULT_RESET != 0
        && state
            .controlword
            .is_none_or(|before| before & controlword::FAULT_RESET == 0);
    if rising {
        emit(ChangeKind::FaultReset { controlword: cw.0 });
    }
    state.controlword = Some(cw.0);
}

/// The change in words, without time and node.
pub fn change_text(kind: &ChangeKind) -> String {
    let from = |from: Option<String>| from.map_or(String::new(), |f| format!("{f} → "));
    match kind {
        ChangeKind::Nmt { from: f, to } => {
            format!("NMT {}{}", from(f.map(nmt_state_name)), nmt_state_name(*to))
        }
        ChangeKind::Cia402 { from: f, to } => {
            format!("CiA 402 {}{to}", from(f.map(|s| s.to_string())))
        }
        ChangeKind::Mode { from: f, to } => format!(
            "mode of operation {}{}",
            from(f.map(mode_name)),
            mode_name(*to)
        ),
        ChangeKind::Fault { code, register } => format!(
            "fault: EMCY {}, error register {}",
            error_code_name(*code),
            register_bits(*register)
        ),
        ChangeKind::ErrorReset => "errors cleared: EMCY 0x0000".into(),
        ChangeKind::FaultReset { controlword } => {
            format!("fault reset: controlword {controlword:#06x}")
        }
    }
}

/// Append one text line for `change`: time (when the log has one), node, what changed.
pub fn write_change(out: &mut Vec<u8>, change: &Change) {
    write_time(out, change.time);
    let _ = writeln!(out, "node {}: {}", change.node, change_text(&change.kind));
}

/// Write one JSON object (one line) for `change`.
///
/// # Errors
/// Those of `out`.
pub fn write_change_json(out: &mut impl std::io::Write, change: &Change) -> std::io::Result<()> {
    let t = match change.time {
        Time::None => serde_json::Value::Null,
        Time::Absolute(ns) | Time::Relative(ns) => serde_json::json!(ns as f64 * 1e-9),
    };
    let kind = match change.kind {
        ChangeKind::Nmt { .. } => "nmt",
        ChangeKind::Cia402 { .. } => "cia402",
        ChangeKind::Mode { .. } => "mode",
        ChangeKind::Fault { .. } => "fault",
        ChangeKind::ErrorReset => "error-reset",
        ChangeKind::FaultReset { .. } => "fault-reset",
    };
    let value = serde_json::json!({
        "line": change.line,
        "t_s": t,
        "node": change.node,
        "kind": kind,
        "text": change_text(&change.kind),
    });
    serde_json::to_writer(&mut *out, &value)?;
    out.write_all(b"\n")
}
