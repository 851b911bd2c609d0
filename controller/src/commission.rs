//! Commissioning: what the master writes into every node at boot so that a device as it leaves
//! the factory speaks the rig's catalogue (pure).
//!
//! [`plan`] turns the configuration into one [`NodePlan`] per node: a list of [`Setting`]s —
//! single objects (SYNC COB-ID, heartbeat times, mode of operation, …), the PDOs the catalogue
//! uses with their communication and mapping parameters, and the PDOs it does not use, to be
//! disabled. [`Commissioning`] runs one node's plan as a conversation of SDO transfers: it
//! reads what the node holds, writes only what differs (devices wear their memory, and some
//! refuse PDO writes outside pre-operational), re-maps a PDO in the order CiA 301 prescribes
//! (COB-ID invalid, mapping count 0, the entries, the count, the transmission parameters,
//! COB-ID valid), and reads every written value back. The caller moves the transfers over the
//! bus; nothing here reads a clock or does I/O.

use std::fmt;

use protocol::catalogue::{Catalogue, PdoSettings};
use protocol::od::{self, Index, ObjectAddr, pdo_communication};
use protocol::pdo::{MappingEntry, PdoCobIdEntry};
use protocol::sdo::{AbortCode, SdoData, widen_u32};
use protocol::{CobId, NodeId};

/// Which way a PDO goes, seen from the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// The device receives it (RPDO, 0x1400.. / 0x1600..).
    Receive,
    /// The device sends it (TPDO, 0x1800.. / 0x1A00..).
    Transmit,
}

impl Direction {
    /// The communication parameter record of PDO `number` (1-based).
    pub fn communication(self, number: u16) -> Option<Index> {
        match self {
            Direction::Receive => Index::rpdo_communication(number),
            Direction::Transmit => Index::tpdo_communication(number),
        }
    }

    /// The mapping parameter record of PDO `number` (1-based).
    pub fn mapping(self, number: u16) -> Option<Index> {
        match self {
            Direction::Receive => Index::rpdo_mapping(number),
            Direction::Transmit => Index::tpdo_mapping(number),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Direction::Receive => "RPDO",
            Direction::Transmit => "TPDO",
        }
    }
}

/// One PDO as the catalogue wants it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PdoPlan {
    pub direction: Direction,
    /// 1-based PDO number (RPDO1 = 1).
    pub number: u16,
    pub cob_id: CobId,
    pub transmission_type: u8,
    /// Inhibit time in multiples of 100 µs (TPDO only; 0 = none).
    pub inhibit_time_100us: u16,
    /// Event timer in ms: a TPDO's period, an RPDO's deadline (0 = off).
    pub event_timer_ms: u16,
    pub entries: Vec<MappingEntry>,
}

impl PdoPlan {
    fn from_settings(
        direction: Direction,
        number: u16,
        default_cob: CobId,
        settings: &PdoSettings,
    ) -> PdoPlan {
        PdoPlan {
            direction,
            number,
            cob_id: settings.cob_id.unwrap_or(default_cob),
            transmission_type: settings.transmission_type,
            inhibit_time_100us: 0,
            event_timer_ms: settings.event_timer_ms,
            entries: settings.mapping.entries().to_vec(),
        }
    }

    fn communication(&self) -> Index {
        // Numbers come from the catalogue's fixed PDOs (1 or 2): always in range.
        self.direction
            .communication(self.number)
            .unwrap_or(od::RPDO1_COMMUNICATION)
    }

    fn mapping(&self) -> Index {
        self.direction
            .mapping(self.number)
            .unwrap_or(od::RPDO1_MAPPING)
    }
}

/// One thing a node must hold once it is commissioned.
#[derive(Debug, Clone, PartialEq)]
pub enum Setting {
    /// An object that must hold `value`.
    Value {
        addr: ObjectAddr,
        value: SdoData,
        /// What the object is, for messages.
        name: &'static str,
    },
    /// A PDO the catalogue uses.
    Pdo(PdoPlan),
    /// A PDO the catalogue does not use: disabled where the device has it.
    Disable { direction: Direction, number: u16 },
    /// An object written every time, whatever it reads (a preset that sets the position).
    Command {
        addr: ObjectAddr,
        value: SdoData,
        name: &'static str,
    },
}

/// Everything one node is commissioned with, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct NodePlan {
    pub node: NodeId,
    pub settings: Vec<Setting>,
}

/// What a configuration expects of the rig beyond the catalogue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// Producer heartbeat time of every node, ms.
    pub heartbeat_period_ms: u16,
    /// The drive's consumer heartbeat time for the master, ms.
    pub heartbeat_timeout_ms: u16,
    /// The drive's RPDO deadline (0x1400:05), ms.
    pub rpdo_deadline_ms: u16,
    /// Mode of operation (0x6060).
    pub mode: i8,
    /// The object the drive's RPDO maps as its target (0x60FF or 0x2010), set to 0.
    pub target: ObjectAddr,
    /// Preset values of the cart and pendulum encoders (0x6003).
    pub preset_counts: [i32; 2],
    /// How many RPDOs and TPDOs the drive, the cart encoder and the pendulum encoder have, for
    /// disabling the unused ones (CiA 301's predefined connection set has 4 of each).
    pub pdo_counts: [(u16, u16); 3],
}

/// The plans of the drive and the two encoders, in the order they are commissioned.
pub fn plan(catalogue: &Catalogue, targets: &Targets) -> [NodePlan; 3] {
    let nodes = &catalogue.nodes;
    let sync = Setting::Value {
        addr: od::COB_ID_SYNC.sub(0),
        value: SdoData::u32(u32::from(catalogue.sync.cob_id.raw())),
        name: "SYNC COB-ID",
    };
    let producer = Setting::Value {
        addr: od::PRODUCER_HEARTBEAT_TIME.sub(0),
        value: SdoData::u16(targets.heartbeat_period_ms),
        name: "producer heartbeat time",
    };
    let mut drive_rpdo1 = PdoPlan::from_settings(
        Direction::Receive,
        1,
        predefined(CobId::rpdo(1, nodes.drive)),
        &catalogue.drive_rpdo1,
    );
    drive_rpdo1.event_timer_ms = targets.rpdo_deadline_ms;
    let used = [
        drive_rpdo1,
        PdoPlan::from_settings(
            Direction::Transmit,
            1,
            predefined(CobId::tpdo(1, nodes.drive)),
            &catalogue.drive_tpdo1,
        ),
        PdoPlan::from_settings(
            Direction::Transmit,
            2,
            predefined(CobId::tpdo(2, nodes.drive)),
            &catalogue.drive_tpdo2,
        ),
    ];
    let mut drive = vec![sync.clone(), producer.clone()];
    drive.extend(pdo_settings(&used, targets.pdo_counts[0]));
    drive.extend([
        Setting::Value {
            addr: od::MODES_OF_OPERATION.sub(0),
            value: SdoData::i8(targets.mode),
            name: "mode of operation",
        },
        Setting::Value {
            addr: targets.target,
            value: SdoData::i32(0),
            name: "target",
        },
        // Last: from here on the drive watches the master.
        Setting::Value {
            addr: od::CONSUMER_HEARTBEAT_TIME.sub(1),
            value: SdoData::u32(
                u32::from(nodes.master.get()) << 16 | u32::from(targets.heartbeat_timeout_ms),
            ),
            name: "consumer heartbeat time",
        },
    ]);
    let encoder = |node: NodeId, settings: &PdoSettings, preset: i32, counts: (u16, u16)| {
        let tpdo = PdoPlan::from_settings(
            Direction::Transmit,
            1,
            predefined(CobId::tpdo(1, node)),
            settings,
        );
        let mut list = vec![sync.clone(), producer.clone()];
        list.extend(pdo_settings(&[tpdo], counts));
        list.push(Setting::Command {
            addr: od::PRESET_VALUE.sub(0),
            value: SdoData::i32(preset),
            name: "preset value",
        });
        NodePlan {
            node,
            settings: list,
        }
    };
    [
        NodePlan {
            node: nodes.drive,
            settings: drive,
        },
        encoder(
            nodes.cart_encoder,
            &catalogue.cart_encoder_tpdo1,
            targets.preset_counts[0],
            targets.pdo_counts[1],
        ),
        encoder(
            nodes.pendulum_encoder,
            &catalogue.pendulum_encoder_tpdo1,
            targets.preset_counts[1],
            targets.pdo_counts[2],
        ),
    ]
}

/// The predefined connection set's COB-ID of PDO 1 or 2 (always defined for them).
fn predefined(cob: Option<CobId>) -> CobId {
    cob.expect("PDOs 1..=4 are in the predefined connection set")
}

/// The used PDOs, and every other PDO number up to the device's `(receive, transmit)` counts
/// disabled.
fn pdo_settings(used: &[PdoPlan], (receive, transmit): (u16, u16)) -> Vec<Setting> {
    let mut out = Vec::new();
    for (direction, count) in [
        (Direction::Receive, receive),
        (Direction::Transmit, transmit),
    ] {
        for number in 1..=count {
            match used
                .iter()
                .find(|p| p.direction == direction && p.number == number)
            {
                Some(p) => out.push(Setting::Pdo(p.clone())),
                None => out.push(Setting::Disable { direction, number }),
            }
        }
    }
    out
}

/// One SDO transfer the conversation needs next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transfer {
    Upload(ObjectAddr),
    Download(ObjectAddr, SdoData),
}

impl Transfer {
    /// The object the transfer is about.
    pub fn addr(&self) -> ObjectAddr {
        match *self {
            Transfer::Upload(addr) | Transfer::Download(addr, _) => addr,
        }
    }
}

/// How a transfer ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// An upload's data, of any length.
    Data(Vec<u8>),
    /// A download was confirmed.
    Written,
    /// The server aborted it.
    Abort(AbortCode),
}

/// What [`Commissioning::next`] asks of the caller.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Run this transfer and pass its [`Reply`] to the next call.
    Transfer(Transfer),
    /// The node holds its plan.
    Done(Tally),
    /// The node refused or does not hold what the plan needs.
    Failed(CommissionError),
}

/// What a commissioning did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tally {
    /// Transfers run (uploads and downloads).
    pub transfers: u32,
    /// Objects written.
    pub writes: u32,
    /// Settings that already held (nothing written).
    pub unchanged: u32,
    /// Unused PDOs disabled, and unused PDOs the device does not have.
    pub disabled: u32,
    pub absent: u32,
}

/// A node that could not be commissioned, naming the object and the value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CommissionError {
    /// A write was refused.
    Refused {
        addr: ObjectAddr,
        what: String,
        value: String,
        code: u32,
        meaning: &'static str,
    },
    /// A read was refused where the plan needs the value.
    Unreadable {
        addr: ObjectAddr,
        what: String,
        code: u32,
        meaning: &'static str,
    },
    /// A written value did not read back.
    NotKept {
        addr: ObjectAddr,
        what: String,
        want: String,
        got: String,
    },
}

impl fmt::Display for CommissionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let at = |a: &ObjectAddr| format!("0x{:04X}:{:02X}", a.index.0, a.sub);
        match self {
            CommissionError::Refused {
                addr,
                what,
                value,
                code,
                meaning,
            } => write!(
                f,
                "writing {value} to {} ({what}) was refused: abort 0x{code:08X} ({meaning})",
                at(addr)
            ),
            CommissionError::Unreadable {
                addr,
                what,
                code,
                meaning,
            } => write!(
                f,
                "reading {} ({what}) was refused: abort 0x{code:08X} ({meaning})",
                at(addr)
            ),
            CommissionError::NotKept {
                addr,
                what,
                want,
                got,
            } => write!(
                f,
                "{} ({what}) reads back {got} after writing {want}",
                at(addr)
            ),
        }
    }
}

impl std::error::Error for CommissionError {}

fn meaning(code: AbortCode) -> &'static str {
    code.description().unwrap_or("unknown abort code")
}

/// Whether an abort says the object or sub-index is not there at all.
fn is_absent(code: AbortCode) -> bool {
    code == AbortCode::OBJECT_DOES_NOT_EXIST || code == AbortCode::SUBINDEX_DOES_NOT_EXIST
}

/// One node's plan as a conversation of SDO transfers.
///
/// Every write is read back, but for a [`Setting::Command`] (its value is an action, not a
/// state).
#[derive(Debug, Clone)]
pub struct Commissioning {
    settings: Vec<Setting>,
    /// The setting being worked on.
    current: usize,
    stage: Stage,
    tally: Tally,
    /// The transfer whose reply the next call brings.
    pending: Option<Transfer>,
}

/// Where the conversation is within one setting.
#[derive(Debug, Clone)]
enum Stage {
    /// Nothing asked yet for the current setting.
    Start,
    /// A single value: read, written, read back.
    ValueRead,
    ValueWrite,
    ValueVerify,
    /// A PDO: its current parameters are read one by one into `held`, then compared.
    PdoRead {
        reads: Vec<ObjectAddr>,
        held: Vec<Option<u32>>,
    },
    /// The writes of a re-mapping, one by one, then the reads that verify them.
    PdoWrite {
        writes: Vec<(ObjectAddr, SdoData)>,
        next: usize,
    },
    PdoVerify {
        checks: Vec<(ObjectAddr, SdoData)>,
        next: usize,
    },
    /// An unused PDO: its COB-ID read, then written with the invalid bit.
    DisableRead,
    DisableWrite,
    DisableVerify,
}

impl Commissioning {
    /// A conversation that will bring a node to `plan`.
    pub fn new(plan: &NodePlan) -> Commissioning {
        Commissioning {
            settings: plan.settings.clone(),
            current: 0,
            stage: Stage::Start,
            tally: Tally::default(),
            pending: None,
        }
    }

    /// The next transfer, given the reply to the previous one (`None` on the first call).
    pub fn next(&mut self, reply: Option<Reply>) -> Next {
        let mut reply = reply;
        loop {
            let Some(setting) = self.settings.get(self.current).cloned() else {
                return Next::Done(self.tally);
            };
            let step = match &setting {
                Setting::Value { addr, value, name } => {
                    self.value_step(*addr, *value, name, reply.take())
                }
                Setting::Pdo(pdo) => self.pdo_step(pdo, reply.take()),
                Setting::Disable { direction, number } => {
                    self.disable_step(*direction, *number, reply.take())
                }
                Setting::Command { addr, value, name } => {
                    self.command_step(*addr, *value, name, reply.take())
                }
            };
            match step {
                Step::Ask(transfer) => {
                    self.tally.transfers += 1;
                    if matches!(transfer, Transfer::Download(..)) {
                        self.tally.writes += 1;
                    }
                    self.pending = Some(transfer);
                    return Next::Transfer(transfer);
                }
                Step::Settled => {
                    self.current += 1;
                    self.stage = Stage::Start;
                }
                Step::Fail(error) => return Next::Failed(error),
            }
        }
    }

    fn value_step(
        &mut self,
        addr: ObjectAddr,
        value: SdoData,
        name: &str,
        reply: Option<Reply>,
    ) -> Step {
        match (&self.stage, reply) {
            (Stage::Start, _) => {
                self.stage = Stage::ValueRead;
                Step::Ask(Transfer::Upload(addr))
            }
            (Stage::ValueRead, Some(Reply::Data(held))) if same(&held, value) => {
                self.tally.unchanged += 1;
                Step::Settled
            }
            // A different value, or one that cannot be read (write-only): write it.
            (Stage::ValueRead, Some(Reply::Data(_) | Reply::Abort(AbortCode::WRITE_ONLY))) => {
                self.stage = Stage::ValueWrite;
                Step::Ask(Transfer::Download(addr, value))
            }
            (Stage::ValueRead, Some(Reply::Abort(code))) => {
                Step::Fail(unreadable(addr, name, code))
            }
            (Stage::ValueWrite, Some(Reply::Written)) => {
                self.stage = Stage::ValueVerify;
                Step::Ask(Transfer::Upload(addr))
            }
            (Stage::ValueWrite, Some(Reply::Abort(code))) => {
                Step::Fail(refused(addr, name, value, code))
            }
            (Stage::ValueVerify, Some(Reply::Data(held))) if same(&held, value) => Step::Settled,
            (Stage::ValueVerify, Some(Reply::Abort(AbortCode::WRITE_ONLY))) => Step::Settled,
            (Stage::ValueVerify, Some(Reply::Data(held))) => Step::Fail(CommissionError::NotKept {
                addr,
                what: name.to_string(),
                want: show(value.as_bytes()),
                got: show(&held),
            }),
            (Stage::ValueVerify, Some(Reply::Abort(code))) => {
                Step::Fail(unreadable(addr, name, code))
            }
            (_, reply) => Step::Fail(self.out_of_turn(addr, name, reply)),
        }
    }

    fn pdo_step(&mut self, pdo: &PdoPlan, reply: Option<Reply>) -> Step {
        let comm = pdo.communication();
        let map = pdo.mapping();
        let what = format!("{}{}", pdo.direction.name(), pdo.number);
        let wanted = wanted_pdo(pdo);
        match &mut self.stage {
            Stage::Start => {
                let reads: Vec<ObjectAddr> = wanted.iter().map(|(a, _)| *a).collect();
                let first = reads[0];
                self.stage = Stage::PdoRead {
                    held: Vec::with_capacity(reads.len()),
                    reads,
                };
                Step::Ask(Transfer::Upload(first))
            }
            Stage::PdoRead { reads, held } => {
                let addr = reads[held.len()];
                match reply {
                    Some(Reply::Data(data)) => held.push(widen_u32(&data)),
                    // A sub-index the device lacks (an RPDO without inhibit time) holds 0.
                    Some(Reply::Abort(code)) if is_absent(code) && addr.sub != 1 => held.push(None),
                    Some(Reply::Abort(code)) => return Step::Fail(unreadable(addr, &what, code)),
                    other => return Step::Fail(self.out_of_turn(addr, &what, other)),
                }
                if held.len() < reads.len() {
                    return Step::Ask(Transfer::Upload(reads[held.len()]));
                }
                let matches =
                    wanted
                        .iter()
                        .zip(held.iter())
                        .all(|((addr, value), held)| match held {
                            Some(h) => {
                                widen_u32(value.as_bytes()) == Some(*h)
                                    || ignored_bits(*addr, *h, *value)
                            }
                            None => widen_u32(value.as_bytes()) == Some(0),
                        });
                if matches {
                    self.tally.unchanged += 1;
                    return Step::Settled;
                }
                let absent: Vec<ObjectAddr> = reads
                    .iter()
                    .zip(held.iter())
                    .filter(|(_, h)| h.is_none())
                    .map(|(a, _)| *a)
                    .collect();
                let writes = remap_writes(pdo, comm, map, &absent);
                let first = writes[0];
                self.stage = Stage::PdoWrite { writes, next: 1 };
                Step::Ask(Transfer::Download(first.0, first.1))
            }
            Stage::PdoWrite { writes, next } => {
                let (addr, value) = writes[*next - 1];
                match reply {
                    Some(Reply::Written) => {}
                    Some(Reply::Abort(code)) => {
                        return Step::Fail(refused(addr, &what, value, code));
                    }
                    other => return Step::Fail(self.out_of_turn(addr, &what, other)),
                }
                if *next < writes.len() {
                    let (a, v) = writes[*next];
                    *next += 1;
                    return Step::Ask(Transfer::Download(a, v));
                }
                // Read back what was written, the last COB-ID write standing for the first.
                let mut checks: Vec<(ObjectAddr, SdoData)> = Vec::new();
                for &(a, v) in writes.iter().rev() {
                    if !checks.iter().any(|(c, _)| *c == a) {
                        checks.push((a, v));
                    }
                }
                checks.reverse();
                let first = checks[0].0;
                self.stage = Stage::PdoVerify { checks, next: 1 };
                Step::Ask(Transfer::Upload(first))
            }
            Stage::PdoVerify { checks, next } => {
                let (addr, value) = checks[*next - 1];
                match reply {
                    Some(Reply::Data(held))
                        if same(&held, value)
                            || widen_u32(&held).is_some_and(|h| ignored_bits(addr, h, value)) => {}
                    Some(Reply::Data(held)) => {
                        return Step::Fail(CommissionError::NotKept {
                            addr,
                            what,
                            want: show(value.as_bytes()),
                            got: show(&held),
                        });
                    }
                    Some(Reply::Abort(code)) => return Step::Fail(unreadable(addr, &what, code)),
                    other => return Step::Fail(self.out_of_turn(addr, &what, other)),
                }
                if *next < checks.len() {
                    let a = checks[*next].0;
                    *next += 1;
                    return Step::Ask(Transfer::Upload(a));
                }
                Step::Settled
            }
            _ => Step::Fail(self.out_of_turn(comm.sub(1), &what, reply)),
        }
    }

    fn disable_step(&mut self, direction: Direction, number: u16, reply: Option<Reply>) -> Step {
        let Some(comm) = direction.communication(number) else {
            return Step::Settled;
        };
        let addr = comm.sub(pdo_communication::COB_ID);
        let what = format!("unused {}{}", direction.name(), number);
        match (&self.stage, reply) {
            (Stage::Start, _) => {
                self.stage = Stage::DisableRead;
                Step::Ask(Transfer::Upload(addr))
            }
            (Stage::DisableRead, Some(Reply::Abort(code))) if is_absent(code) => {
                self.tally.absent += 1;
                Step::Settled
            }
            (Stage::DisableRead, Some(Reply::Abort(code))) => {
                Step::Fail(unreadable(addr, &what, code))
            }
            (Stage::DisableRead, Some(Reply::Data(data))) => match widen_u32(&data) {
                Some(raw) if !PdoCobIdEntry(raw).is_valid() => {
                    self.tally.unchanged += 1;
                    Step::Settled
                }
                Some(raw) => {
                    self.stage = Stage::DisableWrite;
                    Step::Ask(Transfer::Download(
                        addr,
                        SdoData::u32(raw | PdoCobIdEntry::NOT_VALID),
                    ))
                }
                None => Step::Fail(CommissionError::NotKept {
                    addr,
                    what,
                    want: "a 32-bit COB-ID".into(),
                    got: show(&data),
                }),
            },
            (Stage::DisableWrite, Some(Reply::Written)) => {
                self.stage = Stage::DisableVerify;
                Step::Ask(Transfer::Upload(addr))
            }
            (Stage::DisableVerify, Some(Reply::Data(data))) => match widen_u32(&data) {
                Some(raw) if !PdoCobIdEntry(raw).is_valid() => {
                    self.tally.disabled += 1;
                    Step::Settled
                }
                _ => Step::Fail(CommissionError::NotKept {
                    addr,
                    what,
                    want: "the invalid bit (31) set".into(),
                    got: show(&data),
                }),
            },
            (Stage::DisableVerify, Some(Reply::Abort(code))) => {
                Step::Fail(unreadable(addr, &what, code))
            }
            (Stage::DisableWrite, Some(Reply::Abort(code))) => {
                Step::Fail(CommissionError::Refused {
                    addr,
                    what,
                    value: "the invalid bit".into(),
                    code: code.0,
                    meaning: meaning(code),
                })
            }
            (_, reply) => Step::Fail(self.out_of_turn(addr, &what, reply)),
        }
    }

    fn command_step(
        &mut self,
        addr: ObjectAddr,
        value: SdoData,
        name: &str,
        reply: Option<Reply>,
    ) -> Step {
        match (&self.stage, reply) {
            (Stage::Start, _) => {
                self.stage = Stage::ValueWrite;
                Step::Ask(Transfer::Download(addr, value))
            }
            (Stage::ValueWrite, Some(Reply::Written)) => Step::Settled,
            (Stage::ValueWrite, Some(Reply::Abort(code))) => {
                Step::Fail(refused(addr, name, value, code))
            }
            (_, reply) => Step::Fail(self.out_of_turn(addr, name, reply)),
        }
    }

    /// A reply that does not fit the transfer asked for: the caller broke the contract.
    fn out_of_turn(&self, addr: ObjectAddr, what: &str, reply: Option<Reply>) -> CommissionError {
        CommissionError::NotKept {
            addr,
            what: what.to_string(),
            want: format!("the reply to {:?}", self.pending),
            got: format!("{reply:?}"),
        }
    }
}

enum Step {
    Ask(Transfer),
    Settled,
    Fail(CommissionError),
}

/// The objects of a PDO and the values the plan wants in them, in reading order.
fn wanted_pdo(pdo: &PdoPlan) -> Vec<(ObjectAddr, SdoData)> {
    let comm = pdo.communication();
    let map = pdo.mapping();
    let mut out = vec![
        (
            comm.sub(pdo_communication::COB_ID),
            SdoData::u32(PdoCobIdEntry::valid(pdo.cob_id).0),
        ),
        (
            comm.sub(pdo_communication::TRANSMISSION_TYPE),
            SdoData::u8(pdo.transmission_type),
        ),
    ];
    if pdo.direction == Direction::Transmit {
        out.push((
            comm.sub(pdo_communication::INHIBIT_TIME),
            SdoData::u16(pdo.inhibit_time_100us),
        ));
    }
    out.push((
        comm.sub(pdo_communication::EVENT_TIMER),
        SdoData::u16(pdo.event_timer_ms),
    ));
    out.push((map.sub(0), SdoData::u8(pdo.entries.len() as u8)));
    for (i, e) in pdo.entries.iter().enumerate() {
        out.push((map.sub(i as u8 + 1), SdoData::u32(e.0)));
    }
    out
}

/// The CiA 301 re-mapping sequence of `pdo`, leaving out sub-indices the device lacks: COB-ID
/// invalid, count 0, the entries, the count, the transmission parameters, COB-ID valid — the
/// objects of [`wanted_pdo`] reordered.
fn remap_writes(
    pdo: &PdoPlan,
    comm: Index,
    map: Index,
    absent: &[ObjectAddr],
) -> Vec<(ObjectAddr, SdoData)> {
    let wanted = wanted_pdo(pdo);
    let cob = comm.sub(pdo_communication::COB_ID);
    let (mapping, parameters): (Vec<_>, Vec<_>) = wanted
        .iter()
        .copied()
        .filter(|(a, _)| *a != cob)
        .partition(|(a, _)| a.index == map);
    let (count, entries) = mapping.split_at(1);
    let mut w = vec![
        (cob, SdoData::u32(PdoCobIdEntry::disabled(pdo.cob_id).0)),
        (map.sub(0), SdoData::u8(0)),
    ];
    w.extend_from_slice(entries);
    w.extend_from_slice(count);
    w.extend(parameters);
    w.push(wanted[0]);
    w.retain(|(a, _)| !absent.contains(a));
    w
}

/// Whether a held COB-ID differs from the wanted one only in the RTR bit, which devices set as
/// they please (bit 30 "no RTR allowed" is fixed on many).
fn ignored_bits(addr: ObjectAddr, held: u32, wanted: SdoData) -> bool {
    addr.sub == pdo_communication::COB_ID
        && (0x1400..0x1C00).contains(&addr.index.0)
        && widen_u32(wanted.as_bytes()).is_some_and(|w| (w ^ held) & !PdoCobIdEntry::NO_RTR == 0)
}

/// Two SDO values hold the same number (a device may answer in a wider type, or without a size).
fn same(held: &[u8], wanted: SdoData) -> bool {
    held == wanted.as_bytes()
        || (widen_u32(held).is_some() && widen_u32(held) == widen_u32(wanted.as_bytes()))
}

/// Show a value as a number when it is one of 1..=4 bytes, as its bytes otherwise.
pub fn show(value: &[u8]) -> String {
    match widen_u32(value) {
        Some(v) => format!("0x{v:X}"),
        None => format!("{value:02X?}"),
    }
}

fn refused(addr: ObjectAddr, what: &str, value: SdoData, code: AbortCode) -> CommissionError {
    CommissionError::Refused {
        addr,
        what: what.to_string(),
        value: show(value.as_bytes()),
        code: code.0,
        meaning: meaning(code),
    }
}

fn unreadable(addr: ObjectAddr, what: &str, code: AbortCode) -> CommissionError {
    CommissionError::Unreadable {
        addr,
        what: what.to_string(),
        code: code.0,
        meaning: meaning(code),
    }
}

#[cfg(test)]
mod test;
