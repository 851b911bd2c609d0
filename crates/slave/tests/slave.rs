//! Behaviour of the whole slave, frame in, frames and events out.

use std::time::Duration;

use embedded_can::Frame;
use proptest::prelude::*;
use protocol::emcy::ErrorCode;
use protocol::frame::{TestFrame, classic, frame_cob_id};
use protocol::id::{CobId, NodeId};
use protocol::od::ObjectAddr;
use slave::heartbeat::ConsumerEntry;
use slave::od::MappingEntry;
use slave::pdo::{self, Direction, PdoParams};
use slave::{
    CommunicationConfig, Dictionary, Disposition, Entry, Event, Identity, NmtState, Reset, Slave,
    SlaveOutput, Value, insert_communication_objects,
};

const NODE: u8 = 2;
const MASTER: u8 = 127;
const POSITION: ObjectAddr = ObjectAddr::new(0x6004, 0);
const PRESET: ObjectAddr = ObjectAddr::new(0x6003, 0);
const COMMAND: ObjectAddr = ObjectAddr::new(0x2100, 0);

fn node(raw: u8) -> NodeId {
    NodeId::new(raw).unwrap()
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn frame(id: u16, data: &[u8]) -> TestFrame {
    classic(CobId::new(id).unwrap(), data)
}

fn dictionary() -> Dictionary {
    let mut od = Dictionary::new();
    insert_communication_objects(
        &mut od,
        &CommunicationConfig {
            node: node(NODE),
            identity: Identity {
                device_type: 0x0001_0196,
                vendor_id: 0x00AB_CDEF,
                product_code: 406,
                revision: 1,
                serial: 2,
                ..Identity::default()
            },
            heartbeat_period_ms: 100,
            consumers: Vec::new(),
            consumer_slots: 2,
        },
    );
    od.insert(POSITION, Entry::ro(Value::I32(0)).mappable())
        .insert(PRESET, Entry::rw(Value::I32(0)))
        .insert(
            COMMAND,
            Entry::rw(Value::I16(0)).mappable().range(-1000.0, 1000.0),
        );
    pdo::insert(
        &mut od,
        Direction::Transmit,
        1,
        PdoParams {
            cob_id: CobId::tpdo(1, node(NODE)).unwrap(),
            valid: true,
            transmission_type: 1,
            event_timer_ms: 0,
        },
        &[MappingEntry::new(POSITION, 32)],
    );
    pdo::insert(
        &mut od,
        Direction::Receive,
        1,
        PdoParams {
            cob_id: CobId::rpdo(1, node(NODE)).unwrap(),
            valid: true,
            transmission_type: 255,
            event_timer_ms: 30,
        },
        &[MappingEntry::new(COMMAND, 16)],
    );
    od
}

fn booted() -> Slave<Dictionary> {
    let mut slave = Slave::new(node(NODE), dictionary());
    let _: SlaveOutput<TestFrame> = slave.boot(ms(0));
    slave
}

fn operational() -> Slave<Dictionary> {
    let mut slave = booted();
    let out = slave.handle_frame(ms(1), &frame(0x000, &[0x01, 0x00]));
    assert_eq!(out.disposition, Disposition::Consumed);
    assert_eq!(slave.state(), NmtState::Operational);
    slave
}

fn raw(frames: &[TestFrame]) -> Vec<(u16, Vec<u8>)> {
    frames
        .iter()
        .map(|f| (frame_cob_id(f).unwrap().raw(), f.data().to_vec()))
        .collect()
}

fn sdo(slave: &mut Slave<Dictionary>, now: Duration, request: [u8; 8]) -> SlaveOutput<TestFrame> {
    slave.handle_frame(now, &frame(0x600 + u16::from(NODE), &request))
}

/// The one SDO response of an output, as bytes.
fn response(out: &SlaveOutput<TestFrame>) -> [u8; 8] {
    let frames = raw(&out.frames);
    assert_eq!(frames.len(), 1, "expected one response, got {frames:x?}");
    assert_eq!(frames[0].0, 0x580 + u16::from(NODE));
    frames[0].1.clone().try_into().unwrap()
}

fn abort_code(out: &SlaveOutput<TestFrame>) -> u32 {
    let r = response(out);
    assert_eq!(r[0], 0x80, "not an abort: {r:x?}");
    u32::from_le_bytes([r[4], r[5], r[6], r[7]])
}

fn download(index: u16, sub: u8, data: &[u8]) -> [u8; 8] {
    let n = 4 - data.len() as u8;
    let mut req = [
        0x23 | (n << 2),
        index as u8,
        (index >> 8) as u8,
        sub,
        0,
        0,
        0,
        0,
    ];
    req[4..4 + data.len()].copy_from_slice(data);
    req
}

fn upload(index: u16, sub: u8) -> [u8; 8] {
    [0x40, index as u8, (index >> 8) as u8, sub, 0, 0, 0, 0]
}

#[test]
fn boot_up_then_heartbeats() {
    let mut slave = Slave::new(node(NODE), dictionary());
    assert_eq!(slave.state(), NmtState::BootUp);
    let out: SlaveOutput<TestFrame> = slave.boot(ms(5));
    assert_eq!(raw(&out.frames), vec![(0x702, vec![0x00])]);
    assert_eq!(
        out.events[..],
        [Event::StateChanged {
            from: NmtState::BootUp,
            to: NmtState::PreOperational
        }]
    );
    assert_eq!(slave.next_deadline(), Some(ms(105)));
    let out: SlaveOutput<TestFrame> = slave.poll(ms(104));
    assert!(out.frames.is_empty());
    let out: SlaveOutput<TestFrame> = slave.poll(ms(105));
    assert_eq!(raw(&out.frames), vec![(0x702, vec![0x7F])]);
    assert_eq!(slave.next_deadline(), Some(ms(205)));
}

#[test]
fn poll_boots_a_node_that_was_not_booted() {
    let mut slave = Slave::new(node(NODE), dictionary());
    let out: SlaveOutput<TestFrame> = slave.poll(ms(0));
    assert_eq!(raw(&out.frames), vec![(0x702, vec![0x00])]);
    assert_eq!(slave.state(), NmtState::PreOperational);
}

#[test]
fn nmt_transitions() {
    let mut slave = booted();
    let cases: [(&[u8], NmtState); 7] = [
        (&[0x01, NODE], NmtState::Operational),
        (&[0x80, 0x00], NmtState::PreOperational),
        (&[0x02, NODE], NmtState::Stopped),
        (&[0x80, NODE], NmtState::PreOperational),
        (&[0x02, 0x00], NmtState::Stopped),
        (&[0x01, 0x00], NmtState::Operational),
        (&[0x02, NODE], NmtState::Stopped),
    ];
    for (data, state) in cases {
        let from = slave.state();
        let out = slave.handle_frame(ms(1), &frame(0x000, data));
        assert_eq!(slave.state(), state, "after {data:x?}");
        assert_eq!(out.events[..], [Event::StateChanged { from, to: state }]);
        assert!(out.frames.is_empty());
    }
    // Same state again: no event.
    let out = slave.handle_frame(ms(1), &frame(0x000, &[0x02, NODE]));
    assert!(out.events.is_empty());
    // Commands to another node are not ours.
    let out = slave.handle_frame(ms(1), &frame(0x000, &[0x01, 3]));
    assert_eq!(out.disposition, Disposition::NotMine);
    assert_eq!(slave.state(), NmtState::Stopped);
    // Unknown command, malformed frames: counted, state kept.
    let out = slave.handle_frame(ms(1), &frame(0x000, &[0x03, NODE]));
    assert!(out.events.is_empty());
    assert_eq!(slave.counters().unknown_nmt, 1);
    for data in [&[0x01][..], &[0x01, NODE, 0], &[0x01, 0x80]] {
        let out = slave.handle_frame(ms(1), &frame(0x000, data));
        assert_eq!(out.disposition, Disposition::Malformed);
    }
    assert_eq!(slave.counters().malformed, 3);
    assert_eq!(slave.state(), NmtState::Stopped);
}

#[test]
fn heartbeat_reports_the_current_state() {
    let mut slave = booted();
    slave.handle_frame(ms(10), &frame(0x000, &[0x02, 0x00]));
    let out: SlaveOutput<TestFrame> = slave.poll(ms(100));
    assert_eq!(raw(&out.frames), vec![(0x702, vec![0x04])]);
    slave.handle_frame(ms(110), &frame(0x000, &[0x01, 0x00]));
    let out: SlaveOutput<TestFrame> = slave.poll(ms(200));
    assert_eq!(raw(&out.frames), vec![(0x702, vec![0x05])]);
}

#[test]
fn reset_node_and_reset_communication() {
    let mut slave = operational();
    slave.od_mut().set(PRESET, Value::I32(77)).unwrap();
    assert_eq!(
        response(&sdo(&mut slave, ms(2), download(0x1017, 0, &[0xC8, 0x00])))[0],
        0x60
    );

    let out = slave.handle_frame(ms(3), &frame(0x000, &[0x82, NODE]));
    assert_eq!(raw(&out.frames), vec![(0x702, vec![0x00])]);
    assert_eq!(
        out.events[..],
        [
            Event::Reset(Reset::Communication),
            Event::StateChanged {
                from: NmtState::Operational,
                to: NmtState::PreOperational
            }
        ]
    );
    // Communication parameters are back, the application value is kept.
    assert_eq!(
        slave.od().get(ObjectAddr::new(0x1017, 0)),
        Some(Value::U16(100))
    );
    assert_eq!(slave.od().get(PRESET), Some(Value::I32(77)));
    assert_eq!(slave.next_deadline(), Some(ms(103)));

    let out = slave.handle_frame(ms(4), &frame(0x000, &[0x81, 0x00]));
    assert_eq!(raw(&out.frames), vec![(0x702, vec![0x00])]);
    // From pre-operational to pre-operational: the reset is the only event.
    assert_eq!(out.events[..], [Event::Reset(Reset::Application)]);
    assert_eq!(slave.od().get(PRESET), Some(Value::I32(0)));
    assert_eq!(slave.state(), NmtState::PreOperational);
}

#[test]
fn sdo_upload_and_download() {
    let mut slave = booted();
    let out = sdo(&mut slave, ms(1), upload(0x1000, 0));
    assert_eq!(
        response(&out),
        [0x43, 0x00, 0x10, 0x00, 0x96, 0x01, 0x01, 0x00]
    );
    let out = sdo(&mut slave, ms(1), upload(0x1018, 1));
    assert_eq!(
        response(&out),
        [0x43, 0x18, 0x10, 0x01, 0xEF, 0xCD, 0xAB, 0x00]
    );
    let out = sdo(&mut slave, ms(1), upload(0x1017, 0));
    assert_eq!(
        response(&out),
        [0x4B, 0x17, 0x10, 0x00, 0x64, 0x00, 0x00, 0x00]
    );
    // Download a new heartbeat period: acknowledged, event, timer restarted from now.
    let out = sdo(&mut slave, ms(50), download(0x1017, 0, &[0x32, 0x00]));
    assert_eq!(response(&out), [0x60, 0x17, 0x10, 0x00, 0, 0, 0, 0]);
    assert_eq!(out.events[..], [Event::Written(ObjectAddr::new(0x1017, 0))]);
    assert_eq!(slave.next_deadline(), Some(ms(100)));
    // Signed value, unsized expedited download (e = 1, s = 0).
    let out = sdo(
        &mut slave,
        ms(60),
        [0x22, 0x03, 0x60, 0x00, 0xFF, 0xFF, 0xFF, 0xFF],
    );
    assert_eq!(response(&out)[0], 0x60);
    assert_eq!(slave.od().get(PRESET), Some(Value::I32(-1)));
    assert_eq!(slave.counters().sdo_requests, 5);
    assert_eq!(slave.counters().sdo_aborts, 0);
}

/// The next deadline is kept between calls, and every call that may move a timer forgets it.
#[test]
fn the_next_deadline_follows_every_change() {
    let mut slave = booted();
    let first = slave.next_deadline();
    assert_eq!(slave.next_deadline(), first, "asked twice, the same");
    // From the device side: a new heartbeat period, taken over by `reconfigure`.
    slave
        .od_mut()
        .set(ObjectAddr::new(0x1017, 0), Value::U16(20))
        .unwrap();
    slave.reconfigure(ms(3));
    assert_eq!(slave.next_deadline(), Some(ms(23)));
    // A heartbeat sent by `poll` moves the producer's deadline on.
    let out: SlaveOutput<TestFrame> = slave.poll(ms(23));
    assert_eq!(out.frames.len(), 1);
    assert_eq!(slave.next_deadline(), Some(ms(43)));
    // Over SDO, through `handle_frame`.
    sdo(&mut slave, ms(30), download(0x1017, 0, &[0x0A, 0x00]));
    assert_eq!(slave.next_deadline(), Some(ms(40)));
}

#[test]
fn sdo_abort_codes() {
    let mut slave = booted();
    let cases: [([u8; 8], u32); 10] = [
        (upload(0x1234, 0), 0x0602_0000),
        (upload(0x1018, 9), 0x0609_0011),
        (download(0x1017, 0, &[1, 0, 0, 0]), 0x0607_0010),
        (download(0x1017, 0, &[1]), 0x0607_0010),
        (download(0x1000, 0, &[1, 0, 0, 0]), 0x0601_0002),
        (download(0x6004, 0, &[1, 0, 0, 0]), 0x0601_0002),
        (download(0x2100, 0, &[0xE9, 0x03]), 0x0609_0030),
        // Segmented download of a constant, a segment with no transfer in progress (the
        // abort names no object), block download.
        ([0x21, 0x00, 0x10, 0x00, 8, 0, 0, 0], 0x0601_0002),
        ([0x00, 0x00, 0x00, 0x00, 0, 0, 0, 0], 0x0504_0001),
        ([0xC6, 0x00, 0x10, 0x00, 0, 0, 0, 0], 0x0504_0001),
    ];
    for (request, code) in cases {
        let out = sdo(&mut slave, ms(1), request);
        assert_eq!(abort_code(&out), code, "request {request:x?}");
        let r = response(&out);
        assert_eq!(r[1..4], request[1..4], "abort names the object");
        assert!(out.events.is_empty());
    }
    assert_eq!(slave.counters().sdo_aborts, 10);
    assert_eq!(
        slave.od().get(ObjectAddr::new(0x1017, 0)),
        Some(Value::U16(100))
    );
    // Upload segment and block upload too.
    for request in [
        [0x60, 0, 0, 0, 0, 0, 0, 0],
        [0xA0, 0x00, 0x10, 0x00, 0, 0, 0, 0],
    ] {
        assert_eq!(abort_code(&sdo(&mut slave, ms(1), request)), 0x0504_0001);
    }
}

#[test]
fn sdo_malformed_requests() {
    let mut slave = booted();
    // Not 8 bytes: cannot be answered, counted.
    let out = slave.handle_frame(ms(1), &frame(0x602, &[0x40, 0x00, 0x10]));
    assert_eq!(out.disposition, Disposition::Malformed);
    assert!(out.frames.is_empty());
    // Reserved bits set in an upload request: aborted with "unknown command".
    let out = sdo(&mut slave, ms(1), [0x41, 0x00, 0x10, 0x00, 0, 0, 0, 0]);
    assert_eq!(abort_code(&out), 0x0504_0001);
    assert_eq!(slave.counters().malformed, 2);
    // A client abort gets no answer.
    let out = sdo(
        &mut slave,
        ms(1),
        [0x80, 0x00, 0x10, 0x00, 0, 0, 0x04, 0x05],
    );
    assert!(out.frames.is_empty());
    // Someone else's SDO traffic is not ours.
    let out = slave.handle_frame(ms(1), &frame(0x603, &upload(0x1000, 0)));
    assert_eq!(out.disposition, Disposition::NotMine);
    let out = slave.handle_frame(ms(1), &frame(0x582, &[0x43, 0, 0x10, 0, 0, 0, 0, 0]));
    assert_eq!(out.disposition, Disposition::NotMine);
}

#[test]
fn sdo_not_served_in_stopped() {
    let mut slave = booted();
    slave.handle_frame(ms(1), &frame(0x000, &[0x02, NODE]));
    let out = sdo(&mut slave, ms(2), upload(0x1000, 0));
    assert_eq!(out.disposition, Disposition::IgnoredInState);
    assert!(out.frames.is_empty());
    assert_eq!(slave.counters().ignored_in_state, 1);
}

#[test]
fn pdo_mapping_writable_only_in_pre_operational() {
    let mut slave = operational();
    let map = download(0x1A00, 0, &[0x00]);
    assert_eq!(abort_code(&sdo(&mut slave, ms(2), map)), 0x0800_0022);
    let map1 = download(0x1A00, 1, &[0x20, 0x00, 0x03, 0x60]);
    assert_eq!(abort_code(&sdo(&mut slave, ms(2), map1)), 0x0800_0022);
    slave.handle_frame(ms(3), &frame(0x000, &[0x80, NODE]));
    // Remap TPDO1 to the preset value: disable, change the entry, enable.
    for request in [
        download(0x1A00, 0, &[0x00]),
        download(0x1A00, 1, &[0x20, 0x00, 0x03, 0x60]),
    ] {
        assert_eq!(response(&sdo(&mut slave, ms(4), request))[0], 0x60);
    }
    // 0x6003 is not mappable.
    assert_eq!(
        abort_code(&sdo(&mut slave, ms(4), download(0x1A00, 0, &[0x01]))),
        0x0604_0041
    );
    // Two 32-bit objects and a third: 96 bits.
    for sub in 1..=3 {
        sdo(
            &mut slave,
            ms(4),
            download(0x1A00, sub, &[0x20, 0x00, 0x04, 0x60]),
        );
    }
    assert_eq!(
        abort_code(&sdo(&mut slave, ms(4), download(0x1A00, 0, &[0x03]))),
        0x0604_0042
    );
    assert_eq!(
        response(&sdo(&mut slave, ms(4), download(0x1A00, 0, &[0x02])))[0],
        0x60
    );
    slave.handle_frame(ms(5), &frame(0x000, &[0x01, NODE]));
    slave
        .od_mut()
        .set(POSITION, Value::I32(0x0102_0304))
        .unwrap();
    let tpdo: TestFrame = slave.tpdo_frame(1).unwrap();
    assert_eq!(tpdo.data(), &[4, 3, 2, 1, 4, 3, 2, 1]);
}

#[test]
fn sync_drives_tpdos_in_operational_only() {
    let mut slave = booted();
    let sync = frame(0x080, &[]);
    let out = slave.handle_frame(ms(10), &sync);
    assert_eq!(out.events[..], [Event::Sync { counter: None }]);
    assert!(slave.tpdo_frame::<TestFrame>(1).is_err());

    let mut slave = operational();
    slave.od_mut().set(POSITION, Value::I32(-2)).unwrap();
    let out = slave.handle_frame(ms(10), &frame(0x080, &[7]));
    assert_eq!(
        out.events[..],
        [Event::Sync { counter: Some(7) }, Event::TpdoDue(1)]
    );
    let tpdo: TestFrame = slave.tpdo_frame(1).unwrap();
    assert_eq!(raw(&[tpdo]), vec![(0x182, vec![0xFE, 0xFF, 0xFF, 0xFF])]);
    // Transmission type 3: every third SYNC.
    slave
        .od_mut()
        .set(ObjectAddr::new(0x1800, 2), Value::U8(3))
        .unwrap();
    let due: Vec<bool> = (0..6)
        .map(|_| {
            let out = slave.handle_frame(ms(20), &sync);
            out.events.contains(&Event::TpdoDue(1))
        })
        .collect();
    assert_eq!(due, vec![false, false, true, false, false, true]);
    // A SYNC counter out of range is malformed.
    let out = slave.handle_frame(ms(30), &frame(0x080, &[241]));
    assert_eq!(out.disposition, Disposition::Malformed);
    // Switched off (COB-ID bit 31): never due, cannot be built.
    slave
        .od_mut()
        .set(ObjectAddr::new(0x1800, 1), Value::U32(0xC000_0182))
        .unwrap();
    for _ in 0..3 {
        assert_eq!(slave.handle_frame(ms(40), &sync).events.len(), 1);
    }
    assert!(slave.tpdo_frame::<TestFrame>(1).is_err());
}

#[test]
fn event_timer_tpdo() {
    let mut slave = booted();
    // Switch TPDO1 to event-driven with a 50 ms timer over SDO (pre-operational).
    for request in [
        download(0x1800, 2, &[0xFE]),
        download(0x1800, 5, &[0x32, 0x00]),
    ] {
        assert_eq!(response(&sdo(&mut slave, ms(1), request))[0], 0x60);
    }
    // Nothing in pre-operational.
    let out: SlaveOutput<TestFrame> = slave.poll(ms(60));
    assert!(!out.events.contains(&Event::TpdoDue(1)));
    slave.handle_frame(ms(100), &frame(0x000, &[0x01, NODE]));
    // The heartbeat is due at 100 ms too; after it, the TPDO timer is next.
    let _: SlaveOutput<TestFrame> = slave.poll(ms(100));
    assert_eq!(slave.next_deadline(), Some(ms(150)));
    let mut due = Vec::new();
    for t in (100..=360).step_by(10) {
        let out: SlaveOutput<TestFrame> = slave.poll(ms(t));
        if out.events.contains(&Event::TpdoDue(1)) {
            due.push(t);
        }
    }
    assert_eq!(due, vec![150, 200, 250, 300, 350]);
    // SYNC no longer triggers it.
    let out = slave.handle_frame(ms(361), &frame(0x080, &[]));
    assert!(!out.events.contains(&Event::TpdoDue(1)));
}

#[test]
fn rpdo_reception_and_deadline() {
    let mut slave = booted();
    let rpdo = frame(0x202, &[0x2C, 0x01]);
    let out = slave.handle_frame(ms(1), &rpdo);
    assert_eq!(out.disposition, Disposition::IgnoredInState);

    let mut slave = operational();
    let out = slave.handle_frame(ms(10), &rpdo);
    assert_eq!(
        out.events[..],
        [Event::Rpdo {
            pdo: 1,
            written: [COMMAND].into_iter().collect()
        }]
    );
    assert_eq!(slave.od().get(COMMAND), Some(Value::I16(300)));
    assert_eq!(slave.next_deadline(), Some(ms(40)));
    let out = slave.handle_frame(ms(20), &frame(0x202, &[0x2C]));
    assert_eq!(out.disposition, Disposition::Malformed);
    assert!(matches!(
        out.events[..],
        [Event::RpdoRefused { pdo: 1, .. }]
    ));
    // Out of range: refused, value kept.
    let out = slave.handle_frame(ms(20), &frame(0x202, &[0xE9, 0x03]));
    assert!(matches!(
        out.events[..],
        [Event::RpdoRefused { pdo: 1, .. }]
    ));
    assert_eq!(slave.od().get(COMMAND), Some(Value::I16(300)));
    assert_eq!(slave.counters().rpdo_refused, 2);
    let out: SlaveOutput<TestFrame> = slave.poll(ms(40));
    assert!(out.events.is_empty());
    let out: SlaveOutput<TestFrame> = slave.poll(ms(41));
    assert_eq!(out.events[..], [Event::RpdoTimeout(1)]);
    let out: SlaveOutput<TestFrame> = slave.poll(ms(80));
    assert!(out.events.is_empty(), "reported once per gap");
    slave.handle_frame(ms(90), &rpdo);
    let out: SlaveOutput<TestFrame> = slave.poll(ms(121));
    assert_eq!(out.events[..], [Event::RpdoTimeout(1)]);
    // A new deadline written from the device side counts at once (the parameters are cached).
    slave
        .od_mut()
        .set(ObjectAddr::new(0x1400, 5), Value::U16(50))
        .unwrap();
    slave.handle_frame(ms(130), &rpdo);
    assert_eq!(slave.next_deadline(), Some(ms(180)));
}

#[test]
fn heartbeat_consumer_over_sdo() {
    let mut slave = booted();
    // 0x1016:01 = node 127, 350 ms.
    let entry = ConsumerEntry {
        node: node(MASTER),
        timeout_ms: 350,
    }
    .raw()
    .to_le_bytes();
    let out = sdo(&mut slave, ms(1), download(0x1016, 1, &entry));
    assert_eq!(response(&out)[0], 0x60);
    // The same node in a second entry is refused.
    let out = sdo(&mut slave, ms(1), download(0x1016, 2, &entry));
    assert_eq!(abort_code(&out), 0x0604_0043);
    assert_eq!(
        abort_code(&sdo(&mut slave, ms(1), download(0x1016, 3, &entry))),
        0x0609_0011
    );

    let hb = frame(0x77F, &[0x05]);
    let out = slave.handle_frame(ms(100), &hb);
    assert_eq!(out.disposition, Disposition::Consumed);
    assert!(out.events.is_empty());
    let out: SlaveOutput<TestFrame> = slave.poll(ms(450));
    assert!(!out.events.contains(&Event::HeartbeatLost(node(MASTER))));
    let out: SlaveOutput<TestFrame> = slave.poll(ms(451));
    assert!(out.events.contains(&Event::HeartbeatLost(node(MASTER))));
    assert!(slave.consumer().is_lost(node(MASTER)));
    let out = slave.handle_frame(ms(500), &hb);
    assert_eq!(
        out.events[..],
        [Event::HeartbeatRestored {
            node: node(MASTER),
            state: NmtState::Operational
        }]
    );
    let out = slave.handle_frame(ms(510), &frame(0x77F, &[0x00]));
    assert_eq!(out.events[..], [Event::RemoteBoot(node(MASTER))]);
    // Malformed heartbeat of a monitored node; unmonitored nodes are not ours.
    assert_eq!(
        slave
            .handle_frame(ms(520), &frame(0x77F, &[0x05, 0x00]))
            .disposition,
        Disposition::Malformed
    );
    assert_eq!(
        slave
            .handle_frame(ms(520), &frame(0x703, &[0x05]))
            .disposition,
        Disposition::NotMine
    );
}

#[test]
fn consumer_configured_at_power_on_and_reset() {
    let mut od = dictionary();
    od.set_default(ObjectAddr::new(0x1016, 1), Value::U32(0x007F_0064))
        .unwrap();
    let mut slave = Slave::new(node(NODE), od);
    let _: SlaveOutput<TestFrame> = slave.boot(ms(0));
    slave.handle_frame(ms(10), &frame(0x77F, &[0x05]));
    let out: SlaveOutput<TestFrame> = slave.poll(ms(111));
    assert!(out.events.contains(&Event::HeartbeatLost(node(MASTER))));
    // After a communication reset monitoring waits for the first heartbeat again.
    slave.handle_frame(ms(120), &frame(0x000, &[0x82, 0x00]));
    let out: SlaveOutput<TestFrame> = slave.poll(ms(5000));
    assert!(!out.events.contains(&Event::HeartbeatLost(node(MASTER))));
}

#[test]
fn emcy_frames_and_error_register() {
    let mut slave = operational();
    let emcy: TestFrame = slave.emcy(ErrorCode::HEARTBEAT, [1, 2, 3, 4, 5]).unwrap();
    let register = ErrorCode::HEARTBEAT.register_bits();
    assert_ne!(register, 0);
    assert_eq!(
        raw(&[emcy]),
        vec![(0x082, vec![0x30, 0x81, register, 1, 2, 3, 4, 5])]
    );
    assert_eq!(
        slave.od().get(ObjectAddr::new(0x1001, 0)),
        Some(Value::U8(register))
    );
    let clear: TestFrame = slave.emcy(ErrorCode::NO_ERROR, [0; 5]).unwrap();
    assert_eq!(clear.data(), &[0, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(
        slave.od().get(ObjectAddr::new(0x1001, 0)),
        Some(Value::U8(0))
    );
    slave.handle_frame(ms(2), &frame(0x000, &[0x02, NODE]));
    assert!(
        slave
            .emcy::<TestFrame>(ErrorCode::GENERIC, [0; 5])
            .is_none()
    );
}

#[test]
fn foreign_and_extended_frames_are_not_ours() {
    let mut slave = operational();
    for f in [
        frame(0x181, &[1, 2, 3, 4, 5, 6]),
        frame(0x201, &[1, 2, 3, 4, 5, 6]),
        frame(0x081, &[0; 8]),
        TestFrame::extended(0x602, &upload(0x1000, 0)).unwrap(),
    ] {
        let out = slave.handle_frame(ms(1), &f);
        assert_eq!(out.disposition, Disposition::NotMine);
        assert!(out.frames.is_empty() && out.events.is_empty());
    }
    assert_eq!(slave.counters().malformed, 0);
}

proptest! {
    #[test]
    fn arbitrary_frames_never_panic(
        id in 0u16..=0x7FF,
        data in proptest::collection::vec(any::<u8>(), 0..=8),
        steps in proptest::collection::vec((0u16..=0x7FF, proptest::collection::vec(any::<u8>(), 0..=8)), 0..20),
    ) {
        let mut slave = operational();
        let mut now = ms(1);
        slave.handle_frame(now, &frame(id, &data));
        for (id, data) in steps {
            now += ms(7);
            let out = slave.handle_frame(now, &frame(id, &data));
            for f in &out.frames {
                prop_assert!(f.data().len() <= 8);
            }
            let _: SlaveOutput<TestFrame> = slave.poll(now);
        }
    }
}
