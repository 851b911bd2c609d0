//! The drive node driven frame by frame: CiA 402 transitions, modes, supervision, SDO aborts.

use std::time::Duration;

use embedded_can::{Frame as _, StandardId};
use protocol::cia402::{Command, Controlword, QuickStopOption, State};
use protocol::frame::TestFrame;
use protocol::heartbeat::NmtState;

use super::*;

const NMT: u16 = 0x000;
const SYNC: u16 = 0x080;
const EMCY: u16 = 0x081;
const TPDO1: u16 = 0x181;
const TPDO2: u16 = 0x281;
const RPDO1: u16 = 0x201;
const SDO_RX: u16 = 0x601;
const SDO_TX: u16 = 0x581;
const HEARTBEAT: u16 = 0x701;
const MASTER_HEARTBEAT: u16 = 0x77F;

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

// The node's calls, each into a fresh output.
fn boot(node: &mut DriveNode, now: Duration) -> NodeOutput<TestFrame> {
    let mut out = NodeOutput::default();
    node.boot(now, &mut out);
    out
}

fn handle_frame(node: &mut DriveNode, now: Duration, frame: &TestFrame) -> NodeOutput<TestFrame> {
    let mut out = NodeOutput::default();
    node.handle_frame(now, frame, &mut out);
    out
}

fn poll(node: &mut DriveNode, now: Duration) -> NodeOutput<TestFrame> {
    let mut out = NodeOutput::default();
    node.poll(now, &mut out);
    out
}

fn shutdown(node: &mut DriveNode, now: Duration) -> NodeOutput<TestFrame> {
    let mut out = NodeOutput::default();
    node.shutdown(now, &mut out);
    out
}

fn frame(id: u16, data: &[u8]) -> TestFrame {
    TestFrame::new(StandardId::new(id).unwrap(), data).unwrap()
}

fn id_of(f: &TestFrame) -> u16 {
    match f.id() {
        embedded_can::Id::Standard(id) => id.as_raw(),
        embedded_can::Id::Extended(_) => u16::MAX,
    }
}

/// A drive on a bench: the test plays the controller, frame by frame.
struct Bench {
    node: DriveNode,
    now: Duration,
    /// Every control-bus frame the drive sent, with the time.
    sent: Vec<(Duration, TestFrame)>,
    /// Every plant state the drive published.
    plant_link: Vec<PlantState>,
    sync_counter: u8,
}

impl Bench {
    fn new(config: &rig::Config) -> Bench {
        let mut bench = Bench {
            node: DriveNode::new(config),
            now: Duration::ZERO,
            sent: Vec::new(),
            plant_link: Vec::new(),
            sync_counter: 0,
        };
        let out = boot(&mut bench.node, Duration::ZERO);
        bench.collect(out);
        bench
    }

    fn cart() -> Bench {
        Bench::new(&rig::Config::default())
    }

    fn collect(&mut self, out: NodeOutput<TestFrame>) -> Vec<TestFrame> {
        self.sent.extend(out.control.iter().map(|f| (self.now, *f)));
        self.plant_link
            .extend(out.plant_link.into_iter().map(|(_, state, _)| state));
        out.control
    }

    /// Deliver a frame now; the drive's immediate answer.
    fn send(&mut self, id: u16, data: &[u8]) -> Vec<TestFrame> {
        let out = handle_frame(&mut self.node, self.now, &frame(id, data));
        self.collect(out)
    }

    /// Let time pass to `t`, polling at every deadline the node asks for.
    fn run_until(&mut self, t: Duration) {
        loop {
            let deadline = self.node.next_deadline().expect("stepping on the timer");
            if deadline > t {
                break;
            }
            self.now = deadline.max(self.now);
            let out = poll(&mut self.node, self.now);
            self.collect(out);
        }
        self.now = t;
        let out = poll(&mut self.node, t);
        self.collect(out);
    }

    fn run_for(&mut self, d: Duration) {
        self.run_until(self.now + d);
    }

    fn sent_since(&self, t: Duration, id: u16) -> Vec<TestFrame> {
        self.sent
            .iter()
            .filter(|(at, f)| *at >= t && id_of(f) == id)
            .map(|(_, f)| *f)
            .collect()
    }

    fn start(&mut self) {
        self.send(NMT, &[0x01, 0x01]);
        assert_eq!(self.node.nmt_state(), NmtState::Operational);
    }

    fn rpdo(&mut self, cw: u16, target: i32) -> Vec<TestFrame> {
        let mut data = cw.to_le_bytes().to_vec();
        data.extend_from_slice(&target.to_le_bytes());
        self.send(RPDO1, &data)
    }

    fn controlword(&mut self, cw: Controlword) {
        self.rpdo(cw.0, 0);
    }

    fn sync(&mut self) -> Vec<TestFrame> {
        self.sync_counter = self.sync_counter % 240 + 1;
        let counter = self.sync_counter;
        self.send(SYNC, &[counter])
    }

    /// NMT start, then shutdown → switch on → enable operation, target 0.
    fn enable(&mut self) {
        self.start();
        self.controlword(Controlword::shutdown());
        self.controlword(Controlword::switch_on());
        self.controlword(Controlword::enable_operation());
        assert_eq!(self.node.state(), State::OperationEnabled);
    }

    /// One control period: SYNC, the command, 10 ms.
    fn cycle(&mut self, target: i32) {
        self.cycle_with(0x000F, target);
    }

    /// One control period with a given controlword.
    fn cycle_with(&mut self, cw: u16, target: i32) {
        self.sync();
        self.rpdo(cw, target);
        self.run_for(ms(10));
    }

    fn sdo(&mut self, request: [u8; 8]) -> [u8; 8] {
        let answers = self.send(SDO_RX, &request);
        let answer = answers
            .iter()
            .find(|f| id_of(f) == SDO_TX)
            .expect("an SDO answer");
        answer.data().try_into().unwrap()
    }

    fn sdo_write(&mut self, index: u16, sub: u8, bytes: &[u8]) -> [u8; 8] {
        let n = bytes.len() as u8;
        let mut request = [0u8; 8];
        request[0] = 0x23 | ((4 - n) << 2);
        request[1..3].copy_from_slice(&index.to_le_bytes());
        request[3] = sub;
        request[4..4 + bytes.len()].copy_from_slice(bytes);
        self.sdo(request)
    }

    fn sdo_read(&mut self, index: u16, sub: u8) -> [u8; 8] {
        let mut request = [0u8; 8];
        request[0] = 0x40;
        request[1..3].copy_from_slice(&index.to_le_bytes());
        request[3] = sub;
        self.sdo(request)
    }

    fn statusword(&self) -> u16 {
        self.node.od().get_i64(od::STATUSWORD.var()).unwrap() as u16
    }

    fn last(&self) -> PlantState {
        *self.plant_link.last().unwrap()
    }
}

fn abort_code(answer: [u8; 8]) -> Option<u32> {
    (answer[0] == 0x80).then(|| u32::from_le_bytes(answer[4..8].try_into().unwrap()))
}

fn emcy_code(f: &TestFrame) -> u16 {
    u16::from_le_bytes([f.data()[0], f.data()[1]])
}

#[test]
fn boots_into_pre_operational_and_switch_on_disabled() {
    let mut bench = Bench::cart();
    assert_eq!(bench.sent.len(), 1);
    assert_eq!(id_of(&bench.sent[0].1), HEARTBEAT);
    assert_eq!(bench.sent[0].1.data(), &[0x00], "boot-up message");
    assert_eq!(bench.node.nmt_state(), NmtState::PreOperational);
    assert_eq!(bench.node.state(), State::SwitchOnDisabled);
    assert_eq!(bench.statusword() & 0x4F, 0x40);
    bench.run_until(ms(1000));
    let beats = bench.sent_since(ms(1), HEARTBEAT);
    assert_eq!(beats.len(), 10, "a heartbeat every 100 ms");
    assert!(beats.iter().all(|f| f.data() == [0x7F]));
    // Published ground truth at the physics rate, held at the initial state.
    assert_eq!(bench.plant_link.len(), 1000);
    assert!((bench.last().time_s - 1.0).abs() < 1e-12);
    assert_eq!(bench.last().position, [0.0, 0.0]);
}

/// Drive a fresh node into `state` with real frames.
fn bench_in(state: State) -> Bench {
    let mut bench = Bench::cart();
    bench.start();
    let path: &[Controlword] = match state {
        State::SwitchOnDisabled => &[],
        State::ReadyToSwitchOn => &[Controlword::shutdown()],
        State::SwitchedOn => &[Controlword::shutdown(), Controlword::switch_on()],
        State::OperationEnabled | State::QuickStopActive => &[
            Controlword::shutdown(),
            Controlword::switch_on(),
            Controlword::enable_operation(),
        ],
        State::Fault => &[],
        other => panic!("not reachable from the bus: {other:?}"),
    };
    for cw in path {
        bench.controlword(*cw);
    }
    if state == State::QuickStopActive {
        bench.controlword(Controlword::quick_stop());
    }
    if state == State::Fault {
        // The master enters itself as consumed (0x1016 is empty at power-on); its heartbeat
        // appears, then stops.
        let consumer = 127u32 << 16 | 350;
        assert_eq!(bench.sdo_write(0x1016, 1, &consumer.to_le_bytes())[0], 0x60);
        bench.send(MASTER_HEARTBEAT, &[0x05]);
        bench.run_for(ms(400));
        // Acknowledge with a controlword whose bit 7 is low, so that the next reset is an edge.
        bench.controlword(Controlword::disable_voltage());
    }
    assert_eq!(bench.node.state(), state);
    bench
}

#[test]
fn every_transition_through_the_node_follows_the_cia402_table() {
    let reachable = [
        State::SwitchOnDisabled,
        State::ReadyToSwitchOn,
        State::SwitchedOn,
        State::OperationEnabled,
        State::QuickStopActive,
        State::Fault,
    ];
    let commands = [
        Command::Shutdown,
        Command::SwitchOn,
        Command::EnableOperation,
        Command::DisableVoltage,
        Command::QuickStop,
        Command::FaultReset,
    ];
    let mut allowed = 0;
    let mut refused = 0;
    for from in reachable {
        for command in commands {
            let mut bench = bench_in(from);
            bench.controlword(Controlword::for_command(command));
            let expected = from
                .on_command(command, QuickStopOption::default())
                .map_or(from, |t| t.to);
            assert_eq!(
                bench.node.state(),
                expected,
                "{from:?} + {command:?} through the node"
            );
            // The statusword shows the state.
            let sw = protocol::cia402::Statusword(bench.statusword());
            assert_eq!(sw.state(), Some(expected), "statusword {:#06x}", sw.0);
            if expected == from {
                refused += 1;
            } else {
                allowed += 1;
            }
        }
    }
    // Transitions 2..=12 and 15 from these six states; 3 and 7 and 10 each have two commands.
    assert_eq!((allowed, refused), (15, 21));
}

#[test]
fn fault_reset_acts_on_the_rising_edge_only() {
    let mut bench = bench_in(State::Fault);
    bench.controlword(Controlword(0x0080));
    assert_eq!(bench.node.state(), State::SwitchOnDisabled);
    // An error-reset EMCY (code 0) announced the cleared fault.
    let emcys = bench.sent_since(Duration::ZERO, EMCY);
    assert_eq!(emcy_code(emcys.last().unwrap()), 0x0000);
    // Bit 7 held high: no further command is decoded, not even the shutdown bits.
    bench.controlword(Controlword(0x0086));
    assert_eq!(bench.node.state(), State::SwitchOnDisabled);
    bench.controlword(Controlword::shutdown());
    assert_eq!(bench.node.state(), State::ReadyToSwitchOn);
}

#[test]
fn statusword_and_velocity_go_out_on_every_sync() {
    let mut bench = Bench::cart();
    // Pre-operational: SYNC, but no PDOs.
    assert!(bench.sync().is_empty());
    bench.enable();
    let answer = bench.sync();
    let ids: Vec<u16> = answer.iter().map(id_of).collect();
    assert_eq!(ids, vec![TPDO1, TPDO2]);
    let tpdo1 = answer[0].data();
    assert_eq!(tpdo1.len(), 6);
    let sw = u16::from_le_bytes([tpdo1[0], tpdo1[1]]);
    // Operation enabled 0x27, voltage enabled (bit 4), remote (bit 9), target reached (bit 10).
    assert_eq!(sw, 0x0637, "{sw:#06x}");
    assert_eq!(answer[1].data(), &[0, 0, 0, 0]);
}

#[test]
fn csv_applies_the_target_at_the_next_sync() {
    let mut bench = Bench::cart();
    bench.enable();
    bench.rpdo(0x000F, 200_000); // 0.2 m/s
    bench.run_for(ms(9));
    assert_eq!(bench.node.demand(), 0.0, "CSV waits for the SYNC");
    assert_eq!(bench.last().position[0], 0.0);
    bench.sync();
    bench.run_for(ms(1));
    assert!((bench.node.demand() - 0.2).abs() < 1e-12);
    bench.run_for(ms(9));
    for _ in 0..20 {
        bench.cycle(200_000);
    }
    // The servo has followed: v = 0.2·(1 − e^(−t/T)), T = 10 ms.
    let v = bench.last().velocity[0];
    assert!((v - 0.2).abs() < 1e-6, "{v}");
    // Velocity actual is in µm/s.
    let tpdo1 = bench.sync()[0];
    let velocity = i32::from_le_bytes(tpdo1.data()[2..6].try_into().unwrap());
    assert!((velocity - 200_000).abs() <= 1, "{velocity}");
}

#[test]
fn profile_velocity_ramps_on_receipt() {
    let mut config = rig::Config::default();
    config.drive.mode = rig::DriveMode::ProfileVelocity;
    config.drive.profile_accel_m_s2 = 2.0;
    let mut bench = Bench::new(&config);
    bench.enable();
    // 0.1 m/s at 2 m/s²: 50 ms of ramp, applied on receipt (no SYNC needed).
    for _ in 0..2 {
        bench.rpdo(0x000F, 100_000);
        bench.run_for(ms(10));
    }
    assert!(
        (bench.node.demand() - 0.04).abs() < 1e-9,
        "{}",
        bench.node.demand()
    );
    assert_eq!(
        bench.statusword() & 0x0400,
        0,
        "target not reached while ramping"
    );
    for _ in 0..4 {
        bench.rpdo(0x000F, 100_000);
        bench.run_for(ms(10));
    }
    assert!((bench.node.demand() - 0.1).abs() < 1e-12);
    assert_ne!(bench.statusword() & 0x0400, 0, "target reached");
    // Halt (bit 8) decelerates to zero on the profile deceleration.
    for _ in 0..2 {
        bench.rpdo(0x010F, 100_000);
        bench.run_for(ms(10));
    }
    bench.rpdo(0x010F, 100_000);
    bench.run_for(ms(5));
    assert!(
        (bench.node.demand() - 0.05).abs() < 1e-9,
        "{}",
        bench.node.demand()
    );
}

#[test]
fn a_target_written_before_enable_is_honoured() {
    let mut config = rig::Config::default();
    config.drive.mode = rig::DriveMode::ProfileVelocity;
    // Target 0 written before enabling: no lurch.
    let mut bench = Bench::new(&config);
    bench.start();
    bench.rpdo(0x0006, 300_000);
    bench.rpdo(0x0007, 0);
    bench.rpdo(0x000F, 0);
    bench.run_for(ms(100));
    assert_eq!(bench.node.demand(), 0.0);
    assert_eq!(bench.last().velocity[0], 0.0, "no lurch");
    // A non-zero target written before enabling is the one the drive goes to.
    let mut bench = Bench::new(&config);
    bench.start();
    let sdo = bench.sdo_write(0x60FF, 0, &50_000i32.to_le_bytes());
    assert_eq!(sdo[0], 0x60);
    bench.controlword(Controlword::shutdown());
    bench.controlword(Controlword::switch_on());
    bench.send(RPDO1, &[0x0F, 0x00, 0x50, 0xC3, 0x00, 0x00]); // 50 000 µm/s again
    bench.run_for(ms(20));
    assert!((bench.node.demand() - 0.05).abs() < 1e-12);
}

#[test]
fn rpdo_deadline_miss_sends_emcy_and_quick_stops() {
    let mut config = rig::Config::default();
    config.drive.mode = rig::DriveMode::ProfileVelocity;
    let mut bench = Bench::new(&config);
    // The drive ships with monitoring off: the master sets the deadline, as ours does.
    assert_eq!(bench.sdo_write(0x1400, 5, &30u16.to_le_bytes())[0], 0x60);
    bench.enable();
    bench.rpdo(0x000F, 500_000);
    bench.run_for(ms(25));
    assert_eq!(bench.node.state(), State::OperationEnabled);
    let before = bench.now;
    bench.run_for(ms(10)); // 35 ms after the last RPDO: the 30 ms deadline has passed
    let emcys = bench.sent_since(before, EMCY);
    assert_eq!(emcys.len(), 1);
    assert_eq!(emcy_code(&emcys[0]), 0x8250);
    assert_eq!(
        emcys[0].data()[2],
        0x11,
        "error register: generic + communication"
    );
    assert_eq!(bench.node.state(), State::QuickStopActive);
    assert_eq!(bench.node.counters().rpdo_timeouts, 1);
    // 0.5 m/s at 20 m/s² is 25 ms of braking, then 50 ms of standstill: Switch on disabled.
    bench.run_for(ms(20));
    assert_eq!(bench.node.state(), State::QuickStopActive);
    bench.run_for(ms(70));
    assert_eq!(bench.node.state(), State::SwitchOnDisabled);
    assert!(bench.last().velocity[0].abs() < 1e-3);
    // Until commanded again nothing more happens: one EMCY only.
    bench.run_for(ms(500));
    assert_eq!(bench.sent_since(before, EMCY).len(), 1);
}

#[test]
fn quick_stop_brakes_on_0x6085() {
    let mut config = rig::Config::default();
    config.drive.mode = rig::DriveMode::ProfileVelocity;
    let mut bench = Bench::new(&config);
    bench.enable();
    // 0x6085 = 5 m/s² (5e6 µm/s²).
    assert_eq!(
        bench.sdo_write(0x6085, 0, &5_000_000u32.to_le_bytes())[0],
        0x60
    );
    for _ in 0..5 {
        bench.cycle(1_000_000);
    }
    assert!((bench.node.demand() - 1.0).abs() < 1e-12);
    bench.rpdo(0x0002, 1_000_000);
    assert_eq!(bench.node.state(), State::QuickStopActive);
    bench.run_for(ms(100));
    assert!(
        (bench.node.demand() - 0.5).abs() < 1e-9,
        "{}",
        bench.node.demand()
    );
    bench.run_for(ms(100));
    assert_eq!(bench.node.demand(), 0.0);
    bench.run_for(ms(60));
    assert_eq!(
        bench.node.state(),
        State::SwitchOnDisabled,
        "option 2 ends there"
    );
}

#[test]
fn quick_stop_option_6_stays_and_re_enables() {
    let mut bench = Bench::cart();
    bench.start();
    assert_eq!(bench.sdo_write(0x605A, 0, &6i16.to_le_bytes())[0], 0x60);
    bench.controlword(Controlword::shutdown());
    bench.controlword(Controlword::switch_on());
    bench.controlword(Controlword::enable_operation());
    bench.controlword(Controlword::quick_stop());
    bench.run_for(ms(200));
    assert_eq!(bench.node.state(), State::QuickStopActive);
    bench.controlword(Controlword::enable_operation());
    assert_eq!(bench.node.state(), State::OperationEnabled, "transition 16");
}

#[test]
fn lost_controller_heartbeat_faults_with_emcy_8130() {
    let mut bench = Bench::cart();
    // No consumer at power-on: the master enters itself, as ours does.
    let consumer = 127u32 << 16 | 350;
    assert_eq!(bench.sdo_write(0x1016, 1, &consumer.to_le_bytes())[0], 0x60);
    bench.enable();
    for k in 0..5 {
        bench.send(MASTER_HEARTBEAT, &[0x05]);
        bench.cycle(0);
        assert_eq!(bench.node.state(), State::OperationEnabled, "cycle {k}");
    }
    let before = bench.now;
    // Commands go on, heartbeats stop: 350 ms later the controller counts as lost.
    for _ in 0..40 {
        bench.cycle(0);
    }
    let emcys = bench.sent_since(before, EMCY);
    assert_eq!(emcys.len(), 1);
    assert_eq!(emcy_code(&emcys[0]), 0x8130);
    assert_eq!(bench.node.state(), State::Fault);
    assert_eq!(bench.node.counters().heartbeat_losses, 1);
    assert_ne!(bench.last().flags & protocol::plant_link::flags::FAULT, 0);
    // 0x603F holds the code; 0x1001 the register.
    let answer = bench.sdo_read(0x603F, 0);
    assert_eq!(&answer[4..6], &[0x30, 0x81]);
    let answer = bench.sdo_read(0x1001, 0);
    assert_eq!(answer[4], 0x11);
}

#[test]
fn rail_limit_faults_with_emcy_ff00_and_stops() {
    let mut bench = Bench::cart();
    bench.enable();
    let mut faulted_at = None;
    for k in 0..200 {
        bench.cycle(1_000_000); // 1 m/s towards the +0.5 m limit switch
        if bench.node.state() != State::OperationEnabled {
            faulted_at = Some(k);
            break;
        }
    }
    let k = faulted_at.expect("the limit switch trips");
    assert!((48..=53).contains(&k), "tripped in cycle {k}");
    let emcys = bench.sent_since(Duration::ZERO, EMCY);
    assert_eq!(emcys.len(), 1);
    assert_eq!(emcy_code(&emcys[0]), 0xFF00);
    assert_eq!(bench.node.counters().travel_limit_faults, 1);
    assert_ne!(
        bench.last().flags & protocol::plant_link::flags::TRAVEL_LIMIT,
        0
    );
    bench.run_for(ms(200));
    assert_eq!(bench.node.state(), State::Fault);
    let x = bench.last().position[0];
    assert!(
        x > 0.5 && x < 0.55,
        "stopped past the switch, before the end stop: {x}"
    );
    assert!(bench.last().velocity[0].abs() < 1e-3);
    // Reset and enable again: motion back inside is allowed, further out is blocked.
    bench.controlword(Controlword(0x0080));
    bench.controlword(Controlword::shutdown());
    bench.controlword(Controlword::switch_on());
    bench.controlword(Controlword::enable_operation());
    bench.sync();
    bench.rpdo(0x000F, 500_000);
    bench.sync();
    bench.run_for(ms(5));
    assert_eq!(bench.node.demand(), 0.0, "blocked outwards");
    bench.rpdo(0x000F, -500_000);
    bench.sync();
    bench.run_for(ms(5));
    assert!((bench.node.demand() + 0.5).abs() < 1e-12, "free inwards");
}

#[test]
fn sdo_aborts_name_the_standard_codes() {
    let mut bench = Bench::cart();
    // Unknown object.
    assert_eq!(abort_code(bench.sdo_read(0x2FFF, 0)), Some(0x0602_0000));
    // Unknown sub-index of an existing object.
    assert_eq!(abort_code(bench.sdo_read(0x1018, 9)), Some(0x0609_0011));
    // Wrong size: the controlword is 16 bits.
    assert_eq!(
        abort_code(bench.sdo_write(0x6040, 0, &[0x0F, 0, 0, 0])),
        Some(0x0607_0010)
    );
    // Read-only objects.
    assert_eq!(
        abort_code(bench.sdo_write(0x6041, 0, &[0, 0])),
        Some(0x0601_0002)
    );
    assert_eq!(
        abort_code(bench.sdo_write(0x1000, 0, &[0, 0, 0, 0])),
        Some(0x0601_0002)
    );
    // An unsupported mode of operation (profile position) is out of range.
    assert_eq!(
        abort_code(bench.sdo_write(0x6060, 0, &[1])),
        Some(0x0609_0030)
    );
    // A servo time constant of 0 is out of range.
    assert_eq!(
        abort_code(bench.sdo_write(0x2000, 0, &0.0f32.to_le_bytes())),
        Some(0x0609_0030)
    );
    // PDO mapping: writable in pre-operational, not in operational.
    assert_eq!(bench.sdo_write(0x1A01, 0, &[0])[0], 0x60);
    assert_eq!(bench.sdo_write(0x1A01, 0, &[1])[0], 0x60);
    bench.start();
    assert_eq!(
        abort_code(bench.sdo_write(0x1A01, 0, &[0])),
        Some(0x0800_0022)
    );
    // Reads of what a master checks at start-up.
    assert_eq!(
        &bench.sdo_read(0x1000, 0)[4..8],
        &0x0002_0192u32.to_le_bytes()
    );
    assert_eq!(&bench.sdo_read(0x6502, 0)[4..8], &0x0104u32.to_le_bytes());
    assert_eq!(bench.sdo_read(0x6061, 0)[4], 9);
    assert!(bench.node.counters().sdo_aborts >= 8);
}

#[test]
fn mode_change_over_sdo_is_displayed() {
    let mut bench = Bench::cart();
    assert_eq!(bench.sdo_write(0x6060, 0, &[3])[0], 0x60);
    assert_eq!(
        bench.node.mode(),
        protocol::cia402::ModeOfOperation::ProfileVelocity
    );
    assert_eq!(bench.sdo_read(0x6061, 0)[4], 3);
}

#[test]
fn vendor_servo_objects_change_the_plant() {
    let mut bench = Bench::cart();
    // The servo is 30 % stronger than nominal.
    assert_eq!(bench.sdo_write(0x2001, 0, &1.3f32.to_le_bytes())[0], 0x60);
    bench.enable();
    for _ in 0..20 {
        bench.cycle(100_000);
    }
    let v = bench.last().velocity[0];
    assert!((v - 0.13).abs() < 1e-6, "{v}");
}

#[test]
fn the_truth_sets_the_servo_and_the_motor_direction() {
    let config = rig::Config::from_toml_str(
        "[truth]\ndrive_direction = -1\n[truth.cart]\nservo_time_constant_s = 0.025\nservo_gain = 0.8\n",
    )
    .unwrap();
    let mut bench = Bench::new(&config);
    // The vendor servo objects start at the truth (the gain as a factor over the model's).
    let f32_of = |answer: [u8; 8]| f32::from_le_bytes(answer[4..8].try_into().unwrap());
    assert_eq!(f32_of(bench.sdo_read(0x2000, 0)), 0.025);
    assert_eq!(f32_of(bench.sdo_read(0x2001, 0)), 0.8);
    bench.enable();
    bench.rpdo(0x000F, 100_000); // 0.1 m/s, applied at the next SYNC
    bench.sync();
    bench.run_for(ms(25));
    // One time constant after the step: 1 − 1/e of the true gain's 0.08 m/s, towards −x.
    let v = bench.last().velocity[0];
    let want = -0.08 * (1.0 - (-1.0f64).exp());
    assert!((v - want).abs() < 1e-6 * 0.08, "{v} vs {want}");
    for _ in 0..30 {
        bench.cycle(100_000);
    }
    let truth = bench.last();
    assert!((truth.velocity[0] + 0.08).abs() < 1e-6, "{truth:?}");
    assert!(truth.position[0] < -0.02, "{truth:?}");
    // The drive's own encoder counts the motor's way: velocity and position actual are positive.
    let answer = bench.sync();
    let velocity = i32::from_le_bytes(answer[0].data()[2..6].try_into().unwrap());
    let position = i32::from_le_bytes(answer[1].data()[0..4].try_into().unwrap());
    assert!((velocity - 80_000).abs() <= 1, "{velocity}");
    let want = (-truth.position[0] * 1e6).round() as i32;
    assert!((position - want).abs() <= 1, "{position} vs {want}");
}

#[test]
fn pendulum_is_held_until_enabled_and_kicks_count_from_release() {
    let mut config = rig::Config::default();
    config.scenario.initial_angle_deg = 3.0;
    config.scenario.kicks = vec![rig::Kick {
        at_s: 0.05,
        delta_rad_s: 0.5,
    }];
    let mut bench = Bench::new(&config);
    bench.run_until(ms(300));
    let held = bench.last();
    assert!((held.position[1] - 3f64.to_radians()).abs() < 1e-15);
    assert_eq!(held.velocity[1], 0.0);
    bench.enable();
    let released_at = bench.now;
    bench.cycle(0);
    let falling = bench.last();
    assert!(falling.position[1] > held.position[1], "released");
    // The kick 50 ms after release: the angular velocity jumps by 0.5 rad/s in one step.
    let jump = bench
        .plant_link
        .windows(2)
        .map(|w| (w[1].time_s, w[1].velocity[1] - w[0].velocity[1]))
        .find(|(_, dv)| *dv > 0.4);
    bench.run_for(ms(100));
    let jump = jump.or_else(|| {
        bench
            .plant_link
            .windows(2)
            .map(|w| (w[1].time_s, w[1].velocity[1] - w[0].velocity[1]))
            .find(|(_, dv)| *dv > 0.4)
    });
    let (t, _) = jump.expect("a kick");
    let after_release = t - released_at.as_secs_f64();
    assert!(
        (after_release - 0.051).abs() < 1.5e-3,
        "kick {after_release} s after release"
    );
}

#[test]
fn trajectory_does_not_depend_on_when_the_node_is_polled() {
    // Two identical drives get the same frames at the same times; one is polled at every
    // deadline, the other only when frames arrive (a loop that woke up late every time).
    let config = rig::Config::default();
    let mut regular = Bench::new(&config);
    let mut late = DriveNode::new(&config);
    let states = |out: NodeOutput<TestFrame>| out.plant_link.into_iter().map(|(_, state, _)| state);
    let mut late_plant: Vec<PlantState> = states(boot(&mut late, Duration::ZERO)).collect();
    let script: Vec<(u64, u16, Vec<u8>)> = {
        let mut s = vec![(5, NMT, vec![0x01, 0x01])];
        s.push((6, RPDO1, vec![0x06, 0, 0, 0, 0, 0]));
        s.push((7, RPDO1, vec![0x07, 0, 0, 0, 0, 0]));
        s.push((8, RPDO1, vec![0x0F, 0, 0, 0, 0, 0]));
        for k in 1..50u64 {
            s.push((10 * k, SYNC, vec![k as u8]));
            let target = ((k as i32 % 7) - 3) * 50_000;
            let mut cmd = vec![0x0F, 0];
            cmd.extend_from_slice(&target.to_le_bytes());
            s.push((10 * k + 3, RPDO1, cmd));
        }
        s
    };
    for (t, id, data) in &script {
        regular.run_until(ms(*t));
        regular.send(*id, data);
        let out = handle_frame(&mut late, ms(*t), &frame(*id, data));
        late_plant.extend(states(out));
    }
    regular.run_until(ms(600));
    late_plant.extend(states(poll(&mut late, ms(600))));
    assert_eq!(regular.plant_link.len(), 600);
    assert_eq!(late_plant.len(), 600);
    let first_difference = regular
        .plant_link
        .iter()
        .zip(&late_plant)
        .position(|(a, b)| a != b);
    assert_eq!(
        first_difference,
        None,
        "{:?}",
        first_difference.map(|i| (regular.plant_link[i], late_plant[i]))
    );
    assert!(regular.last().position[0].abs() > 1e-4, "the cart moved");
}

#[test]
fn plant_states_are_published_every_nth_step_on_the_same_trajectory() {
    let every_step = rig::Config::default();
    let mut fifth = rig::Config::default();
    fifth.drive.plant_state_every = 5;
    let mut all = DriveNode::new(&every_step);
    let mut some = DriveNode::new(&fifth);
    let mut published_all = Vec::new();
    let mut published_some = Vec::new();
    let _ = boot(&mut all, Duration::ZERO);
    let _ = boot(&mut some, Duration::ZERO);
    // The decimated drive wakes at its own deadlines only: every fifth step, or a timer.
    let mut wake_ups = 0;
    while some.next_deadline().unwrap() <= ms(200) {
        let t = some.next_deadline().unwrap();
        published_some.extend(poll(&mut some, t).plant_link);
        wake_ups += 1;
    }
    while all.next_deadline().unwrap() <= ms(200) {
        let t = all.next_deadline().unwrap();
        published_all.extend(poll(&mut all, t).plant_link);
    }
    assert_eq!(published_all.len(), 200);
    assert_eq!(published_some.len(), 40);
    assert!(
        wake_ups <= 40 + 2,
        "{wake_ups} wake-ups for 40 states (+ heartbeats)"
    );
    for (at, state, _) in &published_some {
        assert_eq!(
            at.as_nanos() % 5_000_000,
            0,
            "stamped at a fifth step: {at:?}"
        );
        let k = usize::try_from(at.as_millis()).unwrap() - 1;
        assert_eq!(
            published_all[k],
            (*at, *state, 0),
            "the same state as step {k}"
        );
    }
}

#[test]
fn malformed_and_unexpected_frames_are_counted_and_ignored() {
    let mut bench = Bench::cart();
    bench.enable();
    // A short RPDO is refused whole, with one EMCY 0x8210 for a run of them.
    let before = bench.now;
    bench.send(RPDO1, &[0x0F, 0x00, 0x01]);
    bench.send(RPDO1, &[0x0F]);
    let emcys = bench.sent_since(before, EMCY);
    assert_eq!(emcys.len(), 1);
    assert_eq!(emcy_code(&emcys[0]), 0x8210);
    bench.rpdo(0x000F, 0);
    bench.send(RPDO1, &[0x0F]);
    assert_eq!(
        bench.sent_since(before, EMCY).len(),
        2,
        "again after a good one"
    );
    // A too-short SDO request, an unknown NMT command, a remote frame and an unmapped RPDO2.
    bench.send(SDO_RX, &[0x40, 0x00]);
    bench.send(NMT, &[0x99, 0x01]);
    let remote = TestFrame::new_remote(StandardId::new(0x181).unwrap(), 6).unwrap();
    handle_frame(&mut bench.node, bench.now, &remote);
    bench.send(0x301, &[1, 2, 3, 4]);
    let extended = TestFrame::extended(0x1234_5678, &[1]).unwrap();
    handle_frame(&mut bench.node, bench.now, &extended);
    // Other nodes' traffic.
    bench.send(0x182, &[1, 0, 0, 0]);
    bench.send(0x702, &[0x05]);
    let c = bench.node.counters();
    assert_eq!(c.rpdo_refused, 3);
    assert_eq!(c.malformed, 1, "{c:?}");
    assert_eq!(c.unknown_nmt, 1, "{c:?}");
    assert_eq!(c.unexpected, 3, "{c:?}");
    assert_eq!(c.foreign, 2, "{c:?}");
    assert_eq!(bench.node.state(), State::OperationEnabled);
}

#[test]
fn nmt_reset_node_boots_again_with_the_drive_disabled() {
    let mut bench = Bench::cart();
    bench.enable();
    let before = bench.now;
    bench.send(NMT, &[0x81, 0x01]);
    let boot = bench.sent_since(before, HEARTBEAT);
    assert_eq!(boot.last().unwrap().data(), &[0x00]);
    assert_eq!(bench.node.nmt_state(), NmtState::PreOperational);
    assert_eq!(bench.node.state(), State::SwitchOnDisabled);
}

/// The process values are kept while nothing they follow from changes; a reset, which puts
/// the dictionary back to its defaults, writes them again even then.
#[test]
fn process_values_are_written_again_after_a_reset_that_changes_nothing_else() {
    let mut bench = Bench::cart();
    bench.enable();
    bench.send(NMT, &[0x81, 0x01]);
    let statusword = bench.statusword();
    assert_ne!(statusword, 0, "switch on disabled has bits set");
    // The same reset again at the same instant: the node's state is as it was.
    bench.send(NMT, &[0x81, 0x01]);
    assert_eq!(bench.statusword(), statusword);
    assert_eq!(
        u16::from_le_bytes(bench.sdo_read(0x6041, 0)[4..6].try_into().unwrap()),
        statusword
    );
}

#[test]
fn nmt_stop_quick_stops_the_axis() {
    let mut config = rig::Config::default();
    config.drive.mode = rig::DriveMode::ProfileVelocity;
    let mut bench = Bench::new(&config);
    bench.enable();
    bench.rpdo(0x000F, 200_000);
    bench.run_for(ms(20));
    bench.send(NMT, &[0x02, 0x00]);
    assert_eq!(bench.node.nmt_state(), NmtState::Stopped);
    assert_eq!(bench.node.state(), State::QuickStopActive);
    bench.run_for(ms(200));
    assert_eq!(bench.node.state(), State::SwitchOnDisabled);
}

#[test]
fn rotary_drive_applies_the_voltage_on_receipt() {
    let mut config = rig::Config::default();
    config.plant.kind = rig::PlantKind::Rotary;
    config.drive.mode = rig::DriveMode::Voltage;
    config.apply_plant_defaults();
    config.plant.rotary.breakaway_voltage_v = 1.83;
    config.scenario.initial_angle_deg = 180.0;
    let mut bench = Bench::new(&config);
    bench.enable();
    // 1.5 V: below the breakaway voltage the arm stays put.
    for _ in 0..20 {
        bench.sync();
        bench.rpdo(0x000F, 1_500);
        bench.run_for(ms(10));
    }
    assert!((bench.node.input() - 1.5).abs() < 1e-12);
    assert_eq!(bench.last().position[0], 0.0);
    assert_ne!(bench.last().flags & protocol::plant_link::flags::ROTARY, 0);
    // 3 V moves it; voltage actual reads back in mV.
    for _ in 0..20 {
        bench.sync();
        bench.rpdo(0x000F, 3_000);
        bench.run_for(ms(10));
    }
    assert!(bench.last().position[0] > 0.05, "{:?}", bench.last());
    assert_eq!(&bench.sdo_read(0x2011, 0)[4..8], &3_000i32.to_le_bytes());
    // Beyond the 10 V limit the command saturates (statusword bit 11).
    bench.rpdo(0x000F, 24_000);
    bench.run_for(ms(2));
    assert_eq!(bench.node.input(), 10.0, "the amplifier clips at its limit");
    assert_ne!(bench.statusword() & 0x0800, 0);
}

#[test]
fn shutdown_stops_the_axis_and_says_so() {
    let mut bench = Bench::cart();
    bench.enable();
    bench.cycle(100_000);
    let out = shutdown(&mut bench.node, bench.now + ms(1));
    assert_eq!(bench.node.state(), State::SwitchOnDisabled);
    let last = out.control.last().unwrap();
    assert_eq!(id_of(last), HEARTBEAT);
    assert_eq!(last.data(), &[0x04]);
    assert_eq!(out.plant_link.last().unwrap().1.command, 0.0);
}

mod properties {
    use proptest::prelude::*;

    use super::*;

    /// Identifiers the drive reacts to, and a few it must ignore.
    fn interesting_id() -> impl Strategy<Value = u16> {
        prop_oneof![
            Just(NMT),
            Just(SYNC),
            Just(RPDO1),
            Just(SDO_RX),
            Just(MASTER_HEARTBEAT),
            Just(0x301u16),
            Just(0x77Eu16),
            0u16..=0x7FF,
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn arbitrary_frames_never_panic(
            frames in proptest::collection::vec(
                (0u64..5, interesting_id(), proptest::collection::vec(any::<u8>(), 0..=8)),
                1..60,
            )
        ) {
            let mut bench = Bench::cart();
            bench.enable();
            for (dt_ms, id, data) in frames {
                bench.run_for(ms(dt_ms));
                bench.send(id, &data);
                let sw = protocol::cia402::Statusword(bench.statusword());
                prop_assert_eq!(sw.state(), Some(bench.node.state()));
                let s = bench.node.simulator().plant().state();
                prop_assert!(s.iter().all(|v| v.is_finite()), "{:?}", s);
            }
            bench.run_for(ms(100));
        }
    }
}

#[test]
fn ships_without_rpdo_deadline_or_heartbeat_consumer() {
    // A master that enables the drive in profile velocity mode and sets 0x60FF by SDO, with
    // no RPDO stream and no heartbeat: the drive stays enabled, as a real one does.
    let mut config = rig::Config::default();
    config.drive.mode = rig::DriveMode::ProfileVelocity;
    let mut bench = Bench::new(&config);
    bench.start();
    for cw in [0x0006u16, 0x0007, 0x000F] {
        assert_eq!(bench.sdo_write(0x6040, 0, &cw.to_le_bytes())[0], 0x60);
    }
    assert_eq!(
        bench.sdo_write(0x60FF, 0, &10_000i32.to_le_bytes())[0],
        0x60
    );
    let before = bench.now;
    bench.run_for(ms(1000));
    assert!(bench.sent_since(before, EMCY).is_empty());
    assert_eq!(bench.node.state(), State::OperationEnabled);
    assert!((bench.node.demand() - 0.01).abs() < 1e-12);
}

/// Read an object with the segmented-capable client machine.
fn upload(bench: &mut Bench, index: u16) -> Vec<u8> {
    use protocol::sdo::client::{ClientTransfer, Step};
    let drive = protocol::NodeId::new(1).unwrap();
    let mut transfer = ClientTransfer::upload(drive, protocol::od::ObjectAddr::new(index, 0));
    let mut request = transfer.start();
    loop {
        let response = bench.sdo(request);
        match transfer.on_response(&response) {
            Step::Send(next) => request = next,
            Step::Done(Some(value)) => return value,
            other => panic!("{index:#06x}: {other:?}"),
        }
    }
}

#[test]
fn device_strings_read_back_by_segmented_upload() {
    let mut bench = Bench::cart();
    assert_eq!(upload(&mut bench, 0x1008), b"pendulum-can drive emulator");
    assert_eq!(upload(&mut bench, 0x1009), b"emulated rev 1");
    assert_eq!(
        upload(&mut bench, 0x100A),
        concat!("pendulum-can ", env!("CARGO_PKG_VERSION")).as_bytes()
    );
    // An expedited request for a longer string is answered with a segmented upload.
    assert_eq!(
        bench.sdo_read(0x1008, 0),
        [0x41, 0x08, 0x10, 0x00, 27, 0, 0, 0]
    );
}

#[test]
fn vendor_factory_sends_the_statusword_on_change_and_the_actuals_on_a_timer() {
    let mut config = rig::Config::default();
    config.drive.factory = rig::DriveFactory::Vendor;
    config.drive.mode = rig::DriveMode::ProfileVelocity;
    let mut bench = Bench::new(&config);
    bench.run_for(ms(1));
    let before = bench.now;
    bench.run_for(ms(500));
    assert!(
        bench.sent_since(before, HEARTBEAT).is_empty(),
        "0x1017 = 0: the boot-up message only"
    );
    bench.start();
    let started = bench.now;
    // Entering operational sends the statusword once; nothing changes, nothing more.
    bench.run_for(ms(100));
    assert_eq!(bench.sent_since(started, TPDO1).len(), 1);
    assert_eq!(bench.sent_since(started, TPDO1)[0].data(), &[0x40, 0x02]);
    // TPDO2 every 10 ms, position and velocity actual; SYNC sends nothing.
    let tpdo2 = bench.sent_since(started, TPDO2);
    assert!((9..=11).contains(&tpdo2.len()), "{}", tpdo2.len());
    assert_eq!(tpdo2[0].data().len(), 8);
    assert!(bench.sync().is_empty());
    // Controlword alone in RPDO1: each state change is one statusword frame.
    let commanded = bench.now;
    for cw in [0x0006u16, 0x0007, 0x000F] {
        let answer = bench.send(RPDO1, &cw.to_le_bytes());
        assert_eq!(answer.len(), 1, "{cw:#06x}");
        assert_eq!(id_of(&answer[0]), TPDO1);
    }
    assert_eq!(bench.node.state(), State::OperationEnabled);
    assert_eq!(bench.sent_since(commanded, TPDO1).len(), 3);
    // The target in RPDO2.
    bench.send(0x301, &20_000i32.to_le_bytes());
    bench.run_for(ms(20));
    assert!((bench.node.demand() - 0.02).abs() < 1e-12);
}

#[test]
fn decimated_states_come_out_just_before_each_sync_with_the_servo_acceleration() {
    let mut config = rig::Config::default();
    config.drive.plant_state_every = 10;
    let cart = config.plant.cart;
    let mut bench = Bench::new(&config);
    bench.enable();
    // SYNCs 3.7 ms off the drive's own 10 ms grid; the command reverses at every one.
    bench.run_until(Duration::from_micros(3_700));
    let mut published = Vec::new();
    for k in 0..20 {
        let sync_at = bench.now;
        bench.sync();
        bench.rpdo(0x000F, if k % 2 == 0 { 50_000 } else { -50_000 });
        let from = bench.plant_link.len();
        bench.run_for(ms(10));
        published.extend(bench.plant_link[from..].iter().map(|s| (sync_at, *s)));
    }
    // From the first SYNC on, one state per period, 2 whole steps before the step the next
    // SYNC falls in (2.7 ms before it here).
    assert_eq!(published.len(), 20, "{published:?}");
    let mut accelerating = 0;
    for (sync_at, state) in &published {
        let before_next_sync = sync_at.as_secs_f64() + 10e-3 - state.time_s;
        assert!(
            (2.0e-3..3.0e-3).contains(&before_next_sync),
            "state at {:.4} s, next SYNC at {:.4} s",
            state.time_s,
            sync_at.as_secs_f64() + 10e-3
        );
        // The servo's acceleration under the command it was following: (K·u − v)/T.
        let servo = (cart.servo_gain * f64::from(state.command) - state.velocity[0])
            / cart.servo_time_constant_s;
        let published = f64::from(state.acceleration[0]);
        assert!(
            (published - servo).abs() <= 1e-4 * servo.abs().max(1.0),
            "published {published} m/s², servo {servo} m/s²"
        );
        // The first period still holds the command 0: CSV applies a target at the next SYNC.
        if state.command != 0.0 {
            assert!(
                servo.abs() > 1.0,
                "the servo is still accelerating: {state:?}"
            );
            accelerating += 1;
        }
    }
    assert_eq!(accelerating, 19);
}
