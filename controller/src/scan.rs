//! Finding the CANopen nodes on a bus and reading what they are (pure).
//!
//! A [`Scanner`] first asks every node ID for its device type (0x1000) in one paced sweep —
//! an answer or an abort both mean a node is there, and so does a heartbeat or boot-up heard
//! meanwhile — and asks the silent ones once more. Then it reads, from every node it found and
//! in parallel across nodes (one transfer outstanding per node, as CiA 301 allows), its
//! identity (0x1018), name and versions (0x1008..0x100A, segmented where long), heartbeat
//! time, and the communication and mapping parameters of its PDOs. It never writes anything
//! and never starts a node. Frames and times go in and out as arguments.

use std::collections::BTreeMap;
use std::time::Duration;

use embedded_can::Frame;
use protocol::od::{self, Index, ObjectAddr, pdo_communication};
use protocol::sdo::AbortCode;
use protocol::sdo::client::{ClientTransfer, Step as SdoStep, TransferError};
use protocol::{CobId, NodeId};

/// How a scan is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanConfig {
    /// Time between two requests of the sweep: 127 requests in 25 ms at 200 µs, about a
    /// fifth of a 1 Mbit/s bus.
    pub spacing: Duration,
    /// How long an answer may take.
    pub timeout: Duration,
    /// How many sweeps ask a silent node ID.
    pub sweeps: u32,
    /// PDOs of each direction read from every node.
    pub pdos_per_direction: u16,
}

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig {
            spacing: Duration::from_micros(200),
            timeout: Duration::from_millis(100),
            sweeps: 2,
            pdos_per_direction: 4,
        }
    }
}

/// What a read returned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Read {
    Value(Vec<u8>),
    /// The node aborted the read.
    Abort(AbortCode),
    /// The node broke the protocol or did not answer in time.
    Failed(String),
}

impl Read {
    /// The value as an unsigned number of up to four bytes.
    pub fn as_u32(&self) -> Option<u32> {
        match self {
            Read::Value(b) => protocol::sdo::widen_u32(b),
            _ => None,
        }
    }

    /// The value as text (a VISIBLE_STRING), trailing NULs dropped.
    pub fn as_text(&self) -> Option<String> {
        match self {
            Read::Value(b) => Some(
                String::from_utf8_lossy(b)
                    .trim_end_matches('\0')
                    .to_string(),
            ),
            _ => None,
        }
    }
}

/// One node as the scan found it: every object read, by address.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct NodeReport {
    pub reads: BTreeMap<ObjectAddr, Read>,
}

impl NodeReport {
    /// What the read of `addr` returned, if it was read.
    pub fn get(&self, addr: ObjectAddr) -> Option<&Read> {
        self.reads.get(&addr)
    }

    /// A number read from `addr`.
    pub fn u32(&self, addr: ObjectAddr) -> Option<u32> {
        self.get(addr).and_then(Read::as_u32)
    }

    /// A text read from `addr`.
    pub fn text(&self, addr: ObjectAddr) -> Option<String> {
        self.get(addr).and_then(Read::as_text)
    }
}

/// The objects read from every node found, in order.
fn first_reads() -> Vec<ObjectAddr> {
    vec![
        od::IDENTITY_VENDOR_ID,
        od::IDENTITY_PRODUCT_CODE,
        od::IDENTITY_REVISION,
        od::IDENTITY_SERIAL,
        ObjectAddr::new(0x1008, 0),
        ObjectAddr::new(0x1009, 0),
        ObjectAddr::new(0x100A, 0),
        od::PRODUCER_HEARTBEAT_TIME.sub(0),
    ]
}

/// The parameters of PDO `number` in one direction: COB-ID, type, event timer, count.
fn pdo_reads(communication: Index, mapping: Index) -> [ObjectAddr; 4] {
    [
        communication.sub(pdo_communication::COB_ID),
        communication.sub(pdo_communication::TRANSMISSION_TYPE),
        communication.sub(pdo_communication::EVENT_TIMER),
        mapping.sub(0),
    ]
}

/// A node the scan works on.
#[derive(Debug, Clone)]
struct NodeWork {
    queue: Vec<ObjectAddr>,
    current: Option<(ClientTransfer, Duration)>,
    report: NodeReport,
}

/// A bus scan in progress.
#[derive(Debug, Clone)]
pub struct Scanner {
    config: ScanConfig,
    /// Node IDs still to ask in this sweep, and when the next request may go.
    sweep: Vec<NodeId>,
    /// Every node ID a sweep asks.
    asked: Vec<NodeId>,
    sweeps_done: u32,
    next_send: Duration,
    /// When the current sweep's last request went out.
    sweep_ended: Option<Duration>,
    found: BTreeMap<u8, NodeWork>,
}

fn all_nodes() -> Vec<NodeId> {
    (1..=127).rev().filter_map(NodeId::new).collect()
}

impl Scanner {
    /// A scan of every node ID that starts at `now`.
    pub fn new(config: ScanConfig, now: Duration) -> Scanner {
        Scanner {
            config,
            sweep: all_nodes(),
            asked: all_nodes(),
            sweeps_done: 0,
            next_send: now,
            sweep_ended: None,
            found: BTreeMap::new(),
        }
    }

    /// Ask only `nodes` (a scan of the configured nodes rather than of every node ID).
    pub fn restrict(&mut self, nodes: &[u8]) {
        self.sweep.retain(|n| nodes.contains(&n.get()));
        self.asked.retain(|n| nodes.contains(&n.get()));
    }

    /// The nodes found so far, by node ID.
    pub fn found(&self) -> impl Iterator<Item = (u8, &NodeReport)> {
        self.found.iter().map(|(n, w)| (*n, &w.report))
    }

    /// True once every sweep has ended and every node has been read.
    pub fn is_done(&self) -> bool {
        self.sweep.is_empty()
            && self.sweeps_done >= self.config.sweeps
            && self
                .found
                .values()
                .all(|w| w.queue.is_empty() && w.current.is_none())
    }

    /// When [`Scanner::poll`] has something to do next.
    pub fn next_deadline(&self) -> Option<Duration> {
        let mut next = None::<Duration>;
        let mut consider = |t: Duration| next = Some(next.map_or(t, |n: Duration| n.min(t)));
        if !self.sweep.is_empty() {
            consider(self.next_send);
        } else if let Some(ended) = self.sweep_ended {
            if self.sweeps_done < self.config.sweeps {
                consider(ended + self.config.timeout);
            }
        }
        for work in self.found.values() {
            if let Some((_, sent)) = &work.current {
                consider(*sent + self.config.timeout);
            }
        }
        next
    }

    /// Send what is due at `now`.
    pub fn poll<F: Frame>(&mut self, now: Duration) -> Vec<F> {
        let mut out = Vec::new();
        // The sweep: one device-type request per spacing.
        if self.sweep.is_empty() {
            if let Some(ended) = self.sweep_ended {
                if self.sweeps_done < self.config.sweeps && now >= ended + self.config.timeout {
                    self.sweep = self
                        .asked
                        .iter()
                        .copied()
                        .filter(|n| !self.found.contains_key(&n.get()))
                        .collect();
                    self.sweep_ended = None;
                    self.next_send = now;
                    if self.sweep.is_empty() {
                        // Every node ID already answered: nothing left to ask.
                        self.sweeps_done = self.config.sweeps;
                    }
                }
            }
        }
        while now >= self.next_send {
            let Some(node) = self.sweep.pop() else { break };
            let mut transfer = ClientTransfer::upload(node, od::DEVICE_TYPE.sub(0));
            out.push(protocol::frame::classic(
                transfer.request_cob_id(),
                &transfer.start(),
            ));
            self.next_send += self.config.spacing;
            if self.sweep.is_empty() {
                self.sweeps_done += 1;
                self.sweep_ended = Some(now);
            }
        }
        // Reads that timed out, and the next read of every idle node.
        for (&id, work) in self.found.iter_mut() {
            if let Some((transfer, sent)) = &mut work.current {
                if now >= *sent + self.config.timeout {
                    let addr = transfer.addr();
                    if let Some(abort) = transfer.abort(AbortCode::TIMEOUT) {
                        out.push(protocol::frame::classic(transfer.request_cob_id(), &abort));
                    }
                    work.report.reads.insert(
                        addr,
                        Read::Failed(format!(
                            "no answer within {} ms",
                            self.config.timeout.as_millis()
                        )),
                    );
                    work.current = None;
                }
            }
            if work.current.is_none() {
                if let Some(frame) = Self::start_next(id, work, now) {
                    out.push(frame);
                }
            }
        }
        out
    }

    fn start_next<F: Frame>(id: u8, work: &mut NodeWork, now: Duration) -> Option<F> {
        let node = NodeId::new(id)?;
        let addr = work.queue.pop()?;
        let mut transfer = ClientTransfer::upload(node, addr);
        let frame = protocol::frame::classic(transfer.request_cob_id(), &transfer.start());
        work.current = Some((transfer, now));
        Some(frame)
    }

    /// Take one received frame: SDO responses, heartbeats and boot-ups count.
    pub fn handle<F: Frame>(&mut self, now: Duration, frame: &F) -> Vec<F> {
        let Ok((cob, data)) = protocol::frame::cob_and_data(frame) else {
            return Vec::new();
        };
        let raw = cob.raw();
        let (base, node) = (raw & 0x780, (raw & 0x7F) as u8);
        if node == 0 {
            return Vec::new();
        }
        match base {
            0x700 => {
                self.discover(node);
                Vec::new()
            }
            0x580 => self.on_response(now, node, data),
            _ => Vec::new(),
        }
    }

    fn discover(&mut self, node: u8) -> &mut NodeWork {
        let pdos = self.config.pdos_per_direction;
        self.found.entry(node).or_insert_with(|| {
            let mut queue = first_reads();
            for n in 1..=pdos {
                if let (Some(c), Some(m)) = (Index::rpdo_communication(n), Index::rpdo_mapping(n)) {
                    queue.extend(pdo_reads(c, m));
                }
            }
            for n in 1..=pdos {
                if let (Some(c), Some(m)) = (Index::tpdo_communication(n), Index::tpdo_mapping(n)) {
                    queue.extend(pdo_reads(c, m));
                }
            }
            queue.reverse();
            NodeWork {
                queue,
                current: None,
                report: NodeReport::default(),
            }
        })
    }

    fn on_response<F: Frame>(&mut self, now: Duration, node: u8, data: &[u8]) -> Vec<F> {
        let known = self.found.contains_key(&node);
        let work = self.discover(node);
        // An initiate response or an abort names its object; a segment does not.
        let names = data.first().is_some_and(|c| c >> 5 != 0) && data.len() >= 4;
        let named = names.then(|| ObjectAddr::new(u16::from_le_bytes([data[1], data[2]]), data[3]));
        let sweep_answer = named == Some(od::DEVICE_TYPE.sub(0))
            && !work.report.reads.contains_key(&od::DEVICE_TYPE.sub(0))
            && work
                .current
                .as_ref()
                .is_none_or(|(t, _)| t.addr() != od::DEVICE_TYPE.sub(0));
        if !known || sweep_answer {
            // The answer to the sweep's device-type request (a value or an abort).
            let read = match data.first().map(|c| c >> 5) {
                Some(4) => Read::Abort(AbortCode(u32::from_le_bytes([
                    data.get(4).copied().unwrap_or(0),
                    data.get(5).copied().unwrap_or(0),
                    data.get(6).copied().unwrap_or(0),
                    data.get(7).copied().unwrap_or(0),
                ]))),
                _ => {
                    let mut t = ClientTransfer::upload(
                        NodeId::new(node).unwrap_or(NodeId::MIN),
                        od::DEVICE_TYPE.sub(0),
                    );
                    t.start();
                    match t.on_response(data) {
                        SdoStep::Done(Some(v)) => Read::Value(v),
                        other => Read::Failed(format!("{other:?}")),
                    }
                }
            };
            work.report.reads.insert(od::DEVICE_TYPE.sub(0), read);
            if work.current.is_some() {
                return Vec::new();
            }
            return Self::start_next(node, work, now).into_iter().collect();
        }
        let Some((transfer, _)) = work.current.as_mut() else {
            return Vec::new();
        };
        if named.is_some_and(|addr| addr != transfer.addr()) {
            // An answer to something this transfer did not ask (a late one, another client's).
            return Vec::new();
        }
        let addr = transfer.addr();
        let cob: CobId = transfer.request_cob_id();
        let mut out = Vec::new();
        match transfer.on_response(data) {
            SdoStep::Send(next) => {
                out.push(protocol::frame::classic(cob, &next));
                if let Some((_, sent)) = work.current.as_mut() {
                    *sent = now;
                }
                return out;
            }
            SdoStep::Done(value) => {
                work.report
                    .reads
                    .insert(addr, Read::Value(value.unwrap_or_default()));
            }
            SdoStep::Failed { error, abort } => {
                if let Some(abort) = abort {
                    out.push(protocol::frame::classic(cob, &abort));
                }
                let read = match error {
                    TransferError::Aborted(code) => Read::Abort(code),
                    other => Read::Failed(other.to_string()),
                };
                work.report.reads.insert(addr, read);
            }
        }
        work.current = None;
        // A PDO whose mapping count was read: its entries next.
        if let Some(count) = work.report.u32(addr).filter(|_| is_mapping_count(addr)) {
            for sub in (1..=count.min(8) as u8).rev() {
                work.queue.push(addr.index.sub(sub));
            }
        }
        out.extend(Self::start_next(node, work, now));
        out
    }
}

fn is_mapping_count(addr: ObjectAddr) -> bool {
    addr.sub == 0
        && ((0x1600..0x1800).contains(&addr.index.0) || (0x1A00..0x1C00).contains(&addr.index.0))
}

#[cfg(test)]
mod test {
    use protocol::frame::TestFrame;

    use super::*;

    /// Devices that answer every upload from a dictionary, after `delay`.
    struct Bus {
        nodes: BTreeMap<u8, BTreeMap<ObjectAddr, Vec<u8>>>,
    }

    impl Bus {
        fn answer(&self, frame: &TestFrame) -> Option<TestFrame> {
            let (cob, data) = protocol::frame::cob_and_data(frame).ok()?;
            let node = (cob.raw() - 0x600) as u8;
            let dict = self.nodes.get(&node)?;
            let server = NodeId::new(node)?;
            let addr = ObjectAddr::new(u16::from_le_bytes([data[1], data[2]]), data[3]);
            // An in-memory server: the slave crate's machine is not a dependency here, so a
            // small one stands in (expedited, and segmented upload).
            let reply = serve(dict, data, addr);
            Some(protocol::frame::classic(CobId::sdo_tx(server), &reply))
        }
    }

    fn serve(dict: &BTreeMap<ObjectAddr, Vec<u8>>, data: &[u8], addr: ObjectAddr) -> [u8; 8] {
        let mut out = [0u8; 8];
        out[1..4].copy_from_slice(&data[1..4]);
        let ccs = data[0] >> 5;
        match (ccs, dict.get(&addr)) {
            (2, Some(v)) if v.len() <= 4 => {
                out[0] = 0x43 | (((4 - v.len()) as u8) << 2);
                out[4..4 + v.len()].copy_from_slice(v);
            }
            (2, Some(v)) => {
                out[0] = 0x41;
                out[4..8].copy_from_slice(&(v.len() as u32).to_le_bytes());
            }
            (2, None) => {
                out[0] = 0x80;
                out[4..8].copy_from_slice(&AbortCode::OBJECT_DOES_NOT_EXIST.0.to_le_bytes());
            }
            _ => {
                out[0] = 0x80;
                out[4..8].copy_from_slice(&AbortCode::UNKNOWN_COMMAND.0.to_le_bytes());
            }
        }
        out
    }

    #[test]
    fn a_node_heard_before_its_sweep_answer_keeps_its_device_type() {
        let mut dict = BTreeMap::new();
        dict.insert(
            od::DEVICE_TYPE.sub(0),
            0x0001_0196u32.to_le_bytes().to_vec(),
        );
        let bus = Bus {
            nodes: BTreeMap::from([(2, dict)]),
        };
        let mut scanner = Scanner::new(ScanConfig::default(), Duration::ZERO);
        scanner.restrict(&[2]);
        let sweep: Vec<TestFrame> = scanner.poll(Duration::ZERO);
        // Its heartbeat arrives first: the node is known and its reads begin.
        let heartbeat = protocol::frame::classic::<TestFrame>(
            CobId::heartbeat(NodeId::new(2).unwrap()),
            &[0x7F],
        );
        let mut queue = scanner.handle(Duration::ZERO, &heartbeat);
        queue.extend(sweep);
        let mut now = Duration::ZERO;
        while !scanner.is_done() {
            while let Some(request) = queue.pop() {
                if let Some(answer) = bus.answer(&request) {
                    queue.extend(scanner.handle(now, &answer));
                }
            }
            now = scanner
                .next_deadline()
                .unwrap_or(now)
                .max(now + Duration::from_micros(1));
            queue.extend(scanner.poll::<TestFrame>(now));
            assert!(now < Duration::from_secs(2));
        }
        let (_, node) = scanner.found().next().unwrap();
        assert_eq!(node.u32(od::DEVICE_TYPE.sub(0)), Some(0x0001_0196));
    }

    #[test]
    fn a_sweep_finds_the_nodes_that_answer_and_reads_them() {
        let mut drive = BTreeMap::new();
        drive.insert(
            od::DEVICE_TYPE.sub(0),
            0x0002_0192u32.to_le_bytes().to_vec(),
        );
        drive.insert(od::IDENTITY_VENDOR_ID, 0x0E7Du32.to_le_bytes().to_vec());
        drive.insert(ObjectAddr::new(0x1A00, 0), vec![2]);
        drive.insert(
            ObjectAddr::new(0x1A00, 1),
            0x6041_0010u32.to_le_bytes().to_vec(),
        );
        drive.insert(
            ObjectAddr::new(0x1A00, 2),
            0x606C_0020u32.to_le_bytes().to_vec(),
        );
        let bus = Bus {
            nodes: BTreeMap::from([(1, drive), (5, BTreeMap::new())]),
        };
        let mut scanner = Scanner::new(ScanConfig::default(), Duration::ZERO);
        let mut now = Duration::ZERO;
        let mut queue: Vec<TestFrame> = Vec::new();
        let mut sent = 0;
        while !scanner.is_done() {
            queue.extend(scanner.poll::<TestFrame>(now));
            while let Some(request) = queue.pop() {
                sent += 1;
                if let Some(answer) = bus.answer(&request) {
                    queue.extend(scanner.handle(now, &answer));
                }
            }
            now = scanner
                .next_deadline()
                .unwrap_or(now)
                .max(now + Duration::from_micros(1));
            assert!(now < Duration::from_secs(2), "the scan does not end");
        }
        let found: Vec<u8> = scanner.found().map(|(n, _)| n).collect();
        assert_eq!(found, vec![1, 5]);
        let drive = scanner.found().find(|(n, _)| *n == 1).unwrap().1;
        assert_eq!(drive.u32(od::DEVICE_TYPE.sub(0)), Some(0x0002_0192));
        assert_eq!(drive.u32(od::IDENTITY_VENDOR_ID), Some(0x0E7D));
        assert_eq!(drive.u32(ObjectAddr::new(0x1A00, 2)), Some(0x606C_0020));
        assert_eq!(
            drive.get(ObjectAddr::new(0x1008, 0)),
            Some(&Read::Abort(AbortCode::OBJECT_DOES_NOT_EXIST))
        );
        // Two sweeps: 127 requests, then 125 for the silent IDs; the reads of two nodes besides.
        assert!(sent > 252, "{sent}");
        // 2 sweeps of 25 ms each and their timeouts: well under a second.
        assert!(now < Duration::from_millis(400), "{now:?}");
    }
}
