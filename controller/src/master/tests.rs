//! The master at millisecond scale: frames and times in, the frames it sends and its reports
//! out. Nodes are played by hand: boot-ups, SDO answers, TPDOs.

use std::time::Duration;

use bus::Frame;
use protocol::NodeId;
use protocol::catalogue::Message;
use protocol::cia402::{Controlword, State, Statusword};
use protocol::emcy::{EmcyRepr, ErrorCode};
use protocol::heartbeat::{HeartbeatRepr, NmtState};
use protocol::nmt::{NmtCommand, NmtRepr};
use protocol::od::{self, ObjectAddr};
use protocol::sdo::scripted::{Fault, Scripted};
use protocol::sdo::{AbortCode, ClientCommand, SdoData, SdoRequest, SdoResponse, ServerCommand};

use super::boot::{Boot, BootStep, Expectations, Job, Task};
use super::configure::Configure;
use super::sdo::{SDO_ATTEMPTS, SdoClient, Transfer};
use super::{Action, Master, MasterError, Report, RunOptions};
use crate::control::supervisor::StopCause;
use crate::telemetry::{Phase, Row};

const DRIVE: u8 = 1;
const CART: u8 = 2;
const PENDULUM: u8 = 3;

fn id(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// The master and everything it did.
struct Bench {
    config: rig::Config,
    master: Master<Frame>,
    t: Duration,
    sent: Vec<(Duration, Message)>,
    /// The frames sent, as sent (a segment's data is not in its message).
    frames: Vec<(Duration, Frame)>,
    rows: Vec<Row>,
    end: Option<Result<Report, MasterError>>,
    end_at: Option<Duration>,
    /// What the nodes were given over SDO.
    written: std::collections::BTreeMap<(u8, ObjectAddr), SdoData>,
}

impl Bench {
    fn new(change: impl FnOnce(&mut rig::Config, &mut RunOptions)) -> Bench {
        let mut config = rig::Config::default();
        let mut options = RunOptions::default();
        change(&mut config, &mut options);
        let plan = crate::plan::plan(&config).unwrap();
        let master = Master::new(&config, plan, options, "test0");
        Bench {
            config,
            master,
            t: Duration::ZERO,
            sent: Vec::new(),
            frames: Vec::new(),
            rows: Vec::new(),
            end: None,
            end_at: None,
            written: std::collections::BTreeMap::new(),
        }
    }

    fn take(&mut self, actions: Vec<Action<Frame>>) {
        for a in actions {
            match a {
                Action::Send(f) => {
                    let m = self.config.catalogue.classify(&f);
                    self.sent.push((self.t, m));
                    self.frames.push((self.t, f));
                }
                Action::Record(row) => self.rows.push(row),
                Action::Log(..) => {}
                Action::End(result) => {
                    assert!(self.end.is_none(), "the run ended twice");
                    self.end = Some(result);
                    self.end_at = Some(self.t);
                }
            }
        }
    }

    /// Receive `frame` at the current time.
    fn rx(&mut self, frame: Frame) {
        let actions: Vec<_> = self.master.handle(self.t, &frame).collect();
        self.take(actions);
    }

    fn rx_message(&mut self, message: Message) {
        let frame = match message {
            Message::SdoResponse { node, response } => response.to_frame(node),
            other => self.config.catalogue.encode(&other).unwrap(),
        };
        self.rx(frame);
    }

    /// Let time run to `t`, polling at every deadline on the way.
    fn run_to(&mut self, t: Duration) {
        while let Some(d) = self.master.next_deadline().filter(|&d| d <= t) {
            self.t = self.t.max(d);
            let actions: Vec<_> = self.master.poll(self.t).collect();
            self.take(actions);
        }
        self.t = self.t.max(t);
    }

    fn after(&mut self, dt: Duration) {
        let t = self.t + dt;
        self.run_to(t);
    }

    /// Node `node` boots: whatever it was given is gone.
    fn boot_up(&mut self, node: u8) {
        self.written.retain(|(n, _), _| *n != node);
        self.rx(HeartbeatRepr {
            node: id(node),
            state: NmtState::BootUp,
        }
        .to_frame());
    }

    fn heartbeat(&mut self, node: u8, state: NmtState) {
        self.rx(HeartbeatRepr {
            node: id(node),
            state,
        }
        .to_frame());
    }

    /// The SDO requests sent so far, in order.
    fn sdo_requests(&self) -> Vec<(u8, SdoRequest)> {
        self.sent
            .iter()
            .filter_map(|(_, m)| match m {
                Message::SdoRequest { node, request } => Some((node.get(), *request)),
                _ => None,
            })
            .collect()
    }

    fn last_request(&self) -> (u8, SdoRequest) {
        *self.sdo_requests().last().expect("an SDO request")
    }

    /// Answer the last SDO request as a server that accepts everything: a read gives what was
    /// written to the object, or `read` for an object never written.
    fn answer(&mut self, read: u32) {
        let (node, request) = self.last_request();
        let response = match request {
            SdoRequest::Download { addr, data } => {
                self.written.insert((node, addr), data);
                SdoResponse::DownloadAck { addr }
            }
            SdoRequest::Upload { addr } => SdoResponse::Upload {
                addr,
                data: self
                    .written
                    .get(&(node, addr))
                    .copied()
                    .unwrap_or(SdoData::u32(read)),
            },
            other => panic!("unexpected request {other:?}"),
        };
        self.rx_message(Message::SdoResponse {
            node: id(node),
            response,
        });
    }

    fn abort(&mut self, code: AbortCode) {
        let (node, request) = self.last_request();
        self.rx_message(Message::SdoResponse {
            node: id(node),
            response: SdoResponse::Abort {
                addr: request.addr(),
                code,
            },
        });
    }

    /// Every node boots at 0; every SDO request is answered at once.
    fn boot(&mut self) {
        for n in [DRIVE, CART, PENDULUM] {
            self.boot_up(n);
        }
        while !self.master.is_running() {
            assert!(self.end.is_none(), "boot failed: {:?}", self.end);
            self.answer(0);
        }
    }

    fn nmt(&self) -> Vec<(Duration, NmtCommand, u8)> {
        self.sent
            .iter()
            .filter_map(|(t, m)| match m {
                Message::Nmt(NmtRepr {
                    command,
                    target: Some(n),
                }) => Some((*t, *command, n.get())),
                _ => None,
            })
            .collect()
    }

    fn commands(&self) -> Vec<(Duration, Controlword, i32)> {
        self.sent
            .iter()
            .filter_map(|(t, m)| match m {
                Message::DriveCommand {
                    controlword,
                    target,
                } => Some((*t, *controlword, *target)),
                _ => None,
            })
            .collect()
    }

    fn syncs(&self) -> Vec<Duration> {
        self.sent
            .iter()
            .filter_map(|(t, m)| matches!(m, Message::Sync(_)).then_some(*t))
            .collect()
    }

    fn drive_status(&mut self, state: State, velocity: i32) {
        self.rx_message(Message::DriveStatus {
            statusword: Statusword::for_state(state),
            velocity_actual: velocity,
        });
    }

    /// Both encoders at position 0 and angle `angle_rad`.
    fn encoders(&mut self, position: f64, angle_rad: f64) {
        let s = self.config.catalogue.scaling;
        let cart = s.cart_encoder.floor_counts(position) as i32;
        let pendulum = s.pendulum_encoder.floor_counts(angle_rad) as i32;
        self.rx_message(Message::CartEncoder { position: cart });
        self.rx_message(Message::PendulumEncoder { position: pendulum });
    }

    /// One cycle of a healthy rig: SYNC, then the drive in `state` and both encoders 1 ms later.
    fn cycle(&mut self, state: State, position: f64, angle_rad: f64) {
        let next_sync = self.master.next_deadline().unwrap();
        self.run_to(next_sync);
        self.after(ms(1));
        self.drive_status(state, 0);
        self.encoders(position, angle_rad);
        // The heartbeats of the nodes every 100 ms.
        if self.t.as_millis() % 100 < 10 {
            for n in [DRIVE, CART, PENDULUM] {
                self.heartbeat(n, NmtState::Operational);
            }
        }
    }

    /// Boot, then enable the drive and balance for a few cycles.
    fn balancing(&mut self) {
        self.boot();
        for _ in 0..5 {
            if self
                .rows
                .last()
                .is_some_and(|r| r.phase == Phase::Balancing)
            {
                return;
            }
            self.cycle(State::OperationEnabled, 0.0, 0.0);
        }
        assert_eq!(self.rows.last().map(|r| r.phase), Some(Phase::Balancing));
    }

    /// Cycles of `state` until the run ends (at most `limit`); the report.
    fn until_end(&mut self, state: State, angle_rad: f64, limit: usize) -> Report {
        for _ in 0..limit {
            if self.end.is_some() {
                break;
            }
            self.cycle(state, 0.0, angle_rad);
        }
        match self.end.take() {
            Some(Ok(report)) => report,
            other => panic!("no report: {other:?}"),
        }
    }

    fn error(&mut self) -> String {
        match self.end.take() {
            Some(Err(e)) => e.to_string(),
            other => panic!("no boot failure: {other:?}"),
        }
    }
}

#[test]
fn a_silent_node_is_reset_every_two_heartbeat_periods_then_no_boot() {
    let mut b = Bench::new(|_, _| {});
    b.boot_up(DRIVE);
    b.boot_up(CART);
    b.run_to(ms(4999));
    let resets: Vec<_> = b.nmt();
    assert_eq!(resets.len(), 24);
    assert_eq!(
        resets[0],
        (ms(200), NmtCommand::ResetCommunication, PENDULUM)
    );
    assert_eq!(resets[1].0, ms(400));
    assert!(b.end.is_none());
    b.run_to(ms(5000));
    assert_eq!(
        b.error(),
        "node 3: await node: no boot-up or heartbeat within 5000 ms"
    );
    assert!(b.sdo_requests().is_empty());
}

#[test]
fn configuration_follows_the_boot_steps_and_starts_every_node() {
    let mut b = Bench::new(|_, _| {});
    b.boot();
    let requests = b.sdo_requests();
    // Node after node: the cart encoder, the pendulum encoder, the drive last.
    let mut order: Vec<u8> = requests.iter().map(|(n, _)| *n).collect();
    order.dedup();
    assert_eq!(order, [CART, PENDULUM, DRIVE]);
    // Every write is read back after it.
    for (i, (node, r)) in requests.iter().enumerate() {
        if let SdoRequest::Download { addr, .. } = r {
            assert!(
                requests[i + 1..]
                    .iter()
                    .any(|(n, later)| n == node && *later == SdoRequest::Upload { addr: *addr })
                    || addr.index == od::PRESET_VALUE,
                "node {node}: {addr:?} written and never read back"
            );
        }
    }
    let writes = |node: u8| -> Vec<(u16, u8)> {
        requests
            .iter()
            .filter(|(n, r)| *n == node && matches!(r, SdoRequest::Download { .. }))
            .map(|(_, r)| (r.addr().index.0, r.addr().sub))
            .collect()
    };
    // The drive's RPDO1 in CiA 301's order: invalid, count 0, entries, count, type, deadline,
    // valid.
    let rpdo1: Vec<(u16, u8)> = writes(DRIVE)
        .into_iter()
        .filter(|(i, _)| *i == 0x1400 || *i == 0x1600)
        .collect();
    assert_eq!(
        rpdo1,
        [
            (0x1400, 1),
            (0x1600, 0),
            (0x1600, 1),
            (0x1600, 2),
            (0x1600, 0),
            (0x1400, 2),
            (0x1400, 5),
            (0x1400, 1)
        ]
    );
    // The encoders' preset, and the drive's consumer heartbeat last of all its writes.
    assert_eq!(writes(CART).last(), Some(&(0x6003, 0)));
    assert_eq!(writes(DRIVE).last(), Some(&(0x1016, 1)));
    let consumer = requests
        .iter()
        .rev()
        .find_map(|(n, r)| match r {
            SdoRequest::Download { addr, data } if *n == DRIVE && addr.index.0 == 0x1016 => {
                Some(*data)
            }
            _ => None,
        })
        .unwrap();
    assert_eq!(consumer, SdoData::u32((127 << 16) | 350));
    // Our heartbeat goes out before the first SDO request.
    assert!(matches!(b.sent[0].1, Message::Heartbeat(h) if h.node.get() == 127));
    let starts: Vec<_> = b.nmt().iter().map(|(_, c, n)| (*c, *n)).collect();
    assert_eq!(
        starts,
        [
            (NmtCommand::Start, CART),
            (NmtCommand::Start, PENDULUM),
            (NmtCommand::Start, DRIVE)
        ]
    );
}

#[test]
fn an_sdo_abort_fails_the_boot_naming_node_step_and_object() {
    let mut b = Bench::new(|_, _| {});
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    b.answer(0);
    b.abort(AbortCode::OBJECT_DOES_NOT_EXIST);
    assert_eq!(
        b.error(),
        "node 2: configure: writing 0x80 to 0x1005:00 (SYNC COB-ID) was refused: abort 0x06020000 \
         (object does not exist)"
    );
    assert!(b.nmt().is_empty());
}

#[test]
fn an_unanswered_sdo_is_tried_three_times_then_fails_the_boot() {
    let mut b = Bench::new(|_, _| {});
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    b.run_to(ms(599));
    let times: Vec<_> = b
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, Message::SdoRequest { .. }))
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(times, [ms(0), ms(200), ms(400)]);
    assert_eq!(b.sdo_requests()[0], b.sdo_requests()[2]);
    assert!(b.end.is_none());
    b.run_to(ms(600));
    assert_eq!(
        b.error(),
        "node 2: configure: SDO upload of 0x1005:00: no answer within 200 ms (3 tries)"
    );
}

#[test]
fn a_retried_sdo_that_is_answered_goes_on() {
    let mut b = Bench::new(|_, _| {});
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    b.run_to(ms(450));
    b.answer(0);
    assert!(b.end.is_none());
    // Three tries of the first read, then the write its answer called for.
    assert_eq!(b.sdo_requests().len(), 4);
    assert_eq!(b.last_request().1.addr(), od::COB_ID_SYNC.sub(0));
    assert!(matches!(b.last_request().1, SdoRequest::Download { .. }));
    // Our heartbeat kept going while waiting.
    let heartbeats = b
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, Message::Heartbeat(_)))
        .count();
    assert_eq!(heartbeats, 5);
}

#[test]
fn the_identity_is_checked_only_when_expected() {
    let mut b = Bench::new(|c, _| {
        c.devices.cart_encoder.device_type = Some(0x0001_0196);
        c.devices.cart_encoder.vendor_id = Some(0x0E7D);
    });
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    assert_eq!(
        b.last_request(),
        (
            CART,
            SdoRequest::Upload {
                addr: od::DEVICE_TYPE.sub(0)
            }
        )
    );
    b.answer(0x0001_0196);
    assert_eq!(
        b.last_request(),
        (
            CART,
            SdoRequest::Upload {
                addr: od::IDENTITY_VENDOR_ID
            }
        )
    );
    b.answer(0x1234);
    assert_eq!(
        b.error(),
        "node 2: check identity: vendor 0x1234, expected 0x0E7D"
    );
}

#[test]
fn a_wrong_device_type_fails_its_step() {
    let mut b = Bench::new(|c, _| c.devices.drive.device_type = Some(0x0002_0192));
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    // The encoders' configuration first, then the drive's check.
    while b.last_request().0 != DRIVE {
        b.answer(0);
    }
    assert_eq!(b.last_request().0, DRIVE);
    b.answer(0x0001_0196);
    assert_eq!(
        b.error(),
        "node 1: check device type: device type 0x10196, expected 0x20192"
    );
}

#[test]
fn frames_received_during_configuration_are_handled_at_once() {
    let mut b = Bench::new(|_, _| {});
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    b.answer(0);
    let before = b.sdo_requests().len();
    // A heartbeat, a TPDO, an emergency, an SDO answer nobody asked for, garbage.
    b.heartbeat(DRIVE, NmtState::PreOperational);
    b.encoders(0.0, 0.0);
    b.rx_message(Message::Emcy {
        node: id(DRIVE),
        emcy: EmcyRepr {
            code: ErrorCode(0x8130),
            register: 0x11,
            vendor: [0; 5],
        },
    });
    b.rx_message(Message::SdoResponse {
        node: id(DRIVE),
        response: SdoResponse::DownloadAck {
            addr: ObjectAddr::new(0x2000, 0),
        },
    });
    b.rx(Frame::from_raw(0x7FF, false, &[1, 2]).unwrap());
    assert_eq!(
        b.sdo_requests().len(),
        before,
        "nothing answered the request"
    );
    assert!(b.end.is_none());
    b.answer(0);
    assert_eq!(b.sdo_requests().len(), before + 1);
    assert_eq!(b.master.rx().unknown, 1);
    // 3 boot-ups, 2 answers, a heartbeat, 2 TPDOs, the emergency, the stray answer, garbage.
    assert_eq!(b.master.rx().frames, 3 + 2 + 1 + 2 + 1 + 1 + 1);
}

#[test]
fn a_node_that_reboots_during_the_boot_is_configured_again_from_its_first_step() {
    let mut b = Bench::new(|_, _| {});
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    while b.last_request().0 != PENDULUM {
        b.answer(0);
    }
    let cart_before = b.sdo_requests().iter().filter(|(n, _)| *n == CART).count();
    b.boot_up(CART);
    // From its first setting again: the SYNC COB-ID read.
    assert_eq!(
        b.last_request(),
        (
            CART,
            SdoRequest::Upload {
                addr: od::COB_ID_SYNC.sub(0)
            }
        )
    );
    while !b.master.is_running() {
        b.answer(0);
    }
    let cart_after = b.sdo_requests().iter().filter(|(n, _)| *n == CART).count();
    assert_eq!(
        cart_after,
        2 * cart_before,
        "the cart's conversation twice, in full"
    );
    assert_eq!(
        b.written.get(&(CART, od::COB_ID_SYNC.sub(0))),
        Some(&SdoData::u32(0x80))
    );
}

#[test]
fn sync_runs_on_the_absolute_grid_and_the_command_follows_both_encoders() {
    let mut b = Bench::new(|_, _| {});
    b.boot();
    let t0 = b.t;
    b.run_to(t0 + ms(10));
    assert_eq!(b.syncs(), [t0 + ms(10)]);
    assert!(b.commands().is_empty());
    b.after(ms(1));
    b.drive_status(State::SwitchOnDisabled, 0);
    b.rx_message(Message::CartEncoder { position: 0 });
    assert!(b.commands().is_empty(), "one encoder is not enough");
    b.rx_message(Message::PendulumEncoder { position: 0 });
    assert_eq!(b.commands(), [(t0 + ms(11), Controlword::shutdown(), 0)]);
    assert_eq!(b.rows[0].latency_us, 1000);
    assert_eq!(b.rows[0].phase, Phase::Enabling);
    // A cycle without the pendulum encoder computes at the deadline, half a period on.
    b.run_to(t0 + ms(21));
    b.rx_message(Message::CartEncoder { position: 0 });
    b.run_to(t0 + ms(24));
    assert_eq!(b.commands().len(), 1);
    b.run_to(t0 + ms(25));
    assert_eq!(b.commands().len(), 2);
    assert_eq!(b.commands()[1].0, t0 + ms(25));
    b.run_to(t0 + ms(40));
    assert_eq!(
        b.syncs(),
        [t0 + ms(10), t0 + ms(20), t0 + ms(30), t0 + ms(40)]
    );
}

#[test]
fn balancing_starts_once_the_drive_is_enabled_and_both_encoders_reported() {
    let mut b = Bench::new(|_, _| {});
    b.boot();
    b.cycle(State::ReadyToSwitchOn, 0.0, 0.0);
    b.cycle(State::SwitchedOn, 0.0, 0.0);
    assert_eq!(b.commands()[1].1, Controlword::enable_operation());
    b.run_to(b.master.next_deadline().unwrap());
    b.after(ms(1));
    b.drive_status(State::OperationEnabled, 0);
    b.rx_message(Message::CartEncoder { position: 0 });
    b.run_to(b.master.next_deadline().unwrap());
    // The pendulum encoder never reported: still enabling.
    assert_eq!(b.rows.last().unwrap().phase, Phase::Enabling);
    b.cycle(State::OperationEnabled, 0.0, 0.0);
    b.cycle(State::OperationEnabled, 0.0, 0.0);
    assert_eq!(b.rows.last().unwrap().phase, Phase::Balancing);
}

#[test]
fn frames_received_without_the_timers_compute_the_command_at_the_next_poll() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    let commands = b.commands().len();
    b.run_to(b.master.next_deadline().unwrap());
    b.after(ms(1));
    let s = b.config.catalogue.scaling;
    let frames = [
        Message::CartEncoder {
            position: s.cart_encoder.floor_counts(0.0) as i32,
        },
        Message::PendulumEncoder {
            position: s.pendulum_encoder.floor_counts(0.01) as i32,
        },
    ]
    .map(|m| b.config.catalogue.encode(&m).unwrap());
    for frame in &frames {
        let actions: Vec<_> = b.master.receive(b.t, frame).collect();
        b.take(actions);
    }
    // Both encoders are in, but the command waits for the timers.
    assert_eq!(b.commands().len(), commands);
    let actions: Vec<_> = b.master.poll(b.t).collect();
    b.take(actions);
    assert_eq!(b.commands().len(), commands + 1);
    assert_eq!(b.commands().last().unwrap().0, b.t);
}

#[test]
fn an_encoder_still_pre_operational_while_enabling_is_started_again() {
    let mut b = Bench::new(|_, _| {});
    b.boot();
    b.heartbeat(PENDULUM, NmtState::PreOperational);
    assert_eq!(
        b.nmt().last().map(|(_, c, n)| (*c, *n)),
        Some((NmtCommand::Start, PENDULUM))
    );
}

#[test]
fn a_requested_stop_quick_stops_until_the_drive_is_at_rest() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    let actions: Vec<_> = b.master.request_stop(b.t).collect();
    b.take(actions);
    let report = b.until_end(State::SwitchOnDisabled, 0.0, 100);
    assert_eq!(report.stop, StopCause::Requested);
    assert_eq!(b.commands().last().unwrap().1, Controlword::quick_stop());
    assert_eq!(b.rows.last().unwrap().phase, Phase::Stopped);
}

#[test]
fn the_duration_ends_the_run_as_requested() {
    let mut b = Bench::new(|_, o| o.duration = Some(ms(50)));
    b.balancing();
    let started = b.master.next_deadline().unwrap();
    let report = b.until_end(State::OperationEnabled, 0.0, 200);
    assert_eq!(report.stop, StopCause::Requested);
    // The drive never comes to rest here: the linger (0.5 s) ends it.
    assert!(b.t > started + ms(500), "{:?}", b.t);
    assert!(b.t < started + ms(600), "{:?}", b.t);
}

#[test]
fn a_lost_drive_heartbeat_ends_the_run_at_once() {
    let mut b = Bench::new(|_, _| {});
    b.boot();
    // Only the encoders keep their heartbeat.
    for t in (0..=500).step_by(100) {
        b.run_to(ms(t));
        if b.end.is_some() {
            break;
        }
        b.heartbeat(CART, NmtState::Operational);
        b.heartbeat(PENDULUM, NmtState::Operational);
    }
    let Some(Ok(report)) = b.end.take() else {
        panic!("no report")
    };
    assert_eq!(report.stop, StopCause::HeartbeatLost { node: DRIVE });
    // The boot-up at 0 was its last sign of life: lost once 350 ms are over.
    assert_eq!(b.end_at, Some(ms(360)));
}

#[test]
fn a_stale_encoder_stops_the_loop() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    for _ in 0..10 {
        b.run_to(b.master.next_deadline().unwrap());
        b.after(ms(1));
        b.drive_status(State::OperationEnabled, 0);
        b.rx_message(Message::CartEncoder { position: 0 });
        if b.master.stop_cause().is_some() {
            break;
        }
        b.run_to(b.master.next_deadline().unwrap());
    }
    assert_eq!(
        b.master.stop_cause(),
        Some(StopCause::StaleEncoder {
            node: PENDULUM,
            cycles: 3
        })
    );
}

#[test]
fn the_angle_limit_stops_the_loop() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    let report = b.until_end(State::OperationEnabled, 40f64.to_radians(), 100);
    assert!(
        matches!(report.stop, StopCause::AngleLimit { limit_deg, .. } if limit_deg == 30.0),
        "{:?}",
        report.stop
    );
}

#[test]
fn the_soft_limit_stops_the_loop() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    for _ in 0..20 {
        b.cycle(State::OperationEnabled, 0.5, 0.0);
    }
    assert!(
        matches!(b.master.stop_cause(), Some(StopCause::TravelLimit { .. })),
        "{:?}",
        b.master.stop_cause()
    );
}

#[test]
fn an_emergency_stops_the_loop() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    b.rx_message(Message::Emcy {
        node: id(DRIVE),
        emcy: EmcyRepr {
            code: ErrorCode(0x8250),
            register: 0x11,
            vendor: [0; 5],
        },
    });
    assert_eq!(
        b.master.stop_cause(),
        Some(StopCause::Emergency {
            node: DRIVE,
            code: 0x8250
        })
    );
}

#[test]
fn a_drive_fault_stops_the_loop_and_ends_when_it_is_at_rest() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    let report = b.until_end(State::Fault, 0.0, 10);
    assert_eq!(report.stop, StopCause::DriveFault { statusword: 0x0008 });
}

#[test]
fn a_bus_failure_stops_safely_and_a_closed_bus_ends_at_once() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    let actions: Vec<_> = b.master.recv_failed(b.t, bus::Error::BusOff).collect();
    b.take(actions);
    assert!(matches!(
        b.master.stop_cause(),
        Some(StopCause::BusFailure { .. })
    ));
    assert!(b.end.is_none(), "a bus-off lingers");
    let actions: Vec<_> = b.master.send_failed(b.t, bus::Error::Closed).collect();
    b.take(actions);
    let Some(Ok(report)) = b.end.take() else {
        panic!("no report")
    };
    assert!(matches!(report.stop, StopCause::BusFailure { .. }));
    assert_eq!(b.master.next_deadline(), None);
}

#[test]
fn a_bus_failure_during_the_boot_is_a_boot_failure() {
    let mut b = Bench::new(|_, _| {});
    let actions: Vec<_> = b.master.recv_failed(b.t, bus::Error::Closed).collect();
    b.take(actions);
    assert!(b.error().starts_with("bus test0: "));
}

#[test]
fn an_enable_timeout_quick_stops_the_drive_and_is_a_stop_cause() {
    let mut b = Bench::new(|c, _| c.timing.enable_timeout_ms = 100);
    b.boot();
    let started = b.t;
    let report = b.until_end(State::ReadyToSwitchOn, 0.0, 200);
    assert_eq!(
        report.stop,
        StopCause::EnableTimeout {
            node: DRIVE,
            timeout_ms: 100,
            state: Some(State::ReadyToSwitchOn)
        }
    );
    assert_eq!(b.commands().last().unwrap().1, Controlword::quick_stop());
    assert!(b.t < started + ms(200), "ended at {:?}", b.t);
}

#[test]
fn a_reboot_while_balancing_stops_the_loop_without_re_enable() {
    let mut b = Bench::new(|_, _| {});
    b.balancing();
    b.boot_up(DRIVE);
    assert_eq!(
        b.master.stop_cause(),
        Some(StopCause::NodeRebooted { node: DRIVE })
    );
}

#[test]
fn a_reboot_while_enabling_stops_the_loop_without_re_enable() {
    let mut b = Bench::new(|_, _| {});
    b.boot();
    b.cycle(State::ReadyToSwitchOn, 0.0, 0.0);
    b.boot_up(CART);
    assert_eq!(
        b.master.stop_cause(),
        Some(StopCause::NodeRebooted { node: CART })
    );
}

#[test]
fn a_rebooted_drive_is_configured_and_enabled_again_with_re_enable() {
    let mut b = Bench::new(|c, _| c.controller.re_enable = true);
    b.balancing();
    let requests = b.sdo_requests().len();
    b.boot_up(DRIVE);
    assert_eq!(b.master.stop_cause(), None);
    assert_eq!(b.sdo_requests().len(), requests + 1);
    assert_eq!(
        b.last_request(),
        (
            DRIVE,
            SdoRequest::Upload {
                addr: od::COB_ID_SYNC.sub(0)
            }
        )
    );
    // The loop goes on meanwhile, enabling again.
    b.cycle(State::SwitchOnDisabled, 0.0, 0.0);
    assert_eq!(b.rows.last().unwrap().phase, Phase::Enabling);
    let starts = b.nmt().len();
    // Pre-operational while it is configured: not started before its configuration is done.
    b.heartbeat(DRIVE, NmtState::PreOperational);
    let mut answers = 0;
    while b.nmt().len() == starts {
        b.answer(0);
        answers += 1;
        assert!(answers < 500, "the drive's configuration does not end");
    }
    assert_eq!(b.sdo_requests().len(), requests + answers);
    assert_eq!(
        b.last_request().1.addr(),
        od::CONSUMER_HEARTBEAT_TIME.sub(1)
    );
    assert_eq!(
        b.nmt()[starts..]
            .iter()
            .map(|(_, c, n)| (*c, *n))
            .collect::<Vec<_>>(),
        [(NmtCommand::Start, DRIVE)]
    );
    b.cycle(State::OperationEnabled, 0.0, 0.0);
    b.cycle(State::OperationEnabled, 0.0, 0.0);
    assert_eq!(b.rows.last().unwrap().phase, Phase::Balancing);
    assert_eq!(b.master.stop_cause(), None);
}

#[test]
fn a_rebooted_drive_that_refuses_its_configuration_stops_the_loop() {
    let mut b = Bench::new(|c, _| c.controller.re_enable = true);
    b.balancing();
    b.boot_up(DRIVE);
    b.abort(AbortCode::OBJECT_DOES_NOT_EXIST);
    assert_eq!(
        b.master.stop_cause(),
        Some(StopCause::NodeRebooted { node: DRIVE })
    );
}

#[test]
fn the_dry_run_never_enables_the_drive() {
    let mut b = Bench::new(|_, o| o.dry_run = true);
    b.boot();
    for _ in 0..5 {
        b.cycle(State::SwitchedOn, 0.0, 0.05);
    }
    assert_eq!(b.rows.last().unwrap().phase, Phase::Balancing);
    assert!(
        b.commands()
            .iter()
            .all(|(_, cw, target)| *cw != Controlword::enable_operation() && *target == 0),
        "{:?}",
        b.commands()
    );
}

/// A scripted SDO server for one object of one node.
struct Peer {
    node: u8,
    addr: ObjectAddr,
    server: Scripted,
}

impl Peer {
    fn new(node: u8, addr: ObjectAddr, value: &[u8], fault: Fault) -> Peer {
        Peer {
            node,
            addr,
            server: Scripted::new(value, fault),
        }
    }
}

impl Bench {
    /// The boot's own steps, then `jobs`.
    fn with_jobs(mut self, jobs: Vec<Job>) -> Bench {
        let plan = crate::plan::plan(&self.config).unwrap();
        let mut tasks = super::boot::tasks(
            &self.config,
            &plan,
            &Expectations::of(&self.config.devices),
            &RunOptions::default().devices,
        );
        tasks.extend(jobs.into_iter().map(Task::Check));
        let timing = &self.config.timing;
        self.master.stage = super::Stage::Boot(Boot::new(
            tasks,
            timing.boot_timeout_ms,
            ms(2 * u64::from(timing.heartbeat_period_ms)),
        ));
        self
    }

    /// The last SDO request's server and payload, as sent.
    fn last_payload(&self) -> (u8, Vec<u8>) {
        self.frames
            .iter()
            .rev()
            .find_map(|(_, f)| {
                let raw = embedded_can::Frame::id(f);
                let embedded_can::Id::Standard(id) = raw else {
                    return None;
                };
                let id = id.as_raw();
                (0x601..=0x67F)
                    .contains(&id)
                    .then(|| ((id - 0x600) as u8, embedded_can::Frame::data(f).to_vec()))
            })
            .expect("an SDO request")
    }

    /// Boot every node, answering the boot's own requests at once, up to the first request
    /// to `peer`'s object.
    fn boot_to(&mut self, peer: &Peer) {
        for n in [DRIVE, CART, PENDULUM] {
            self.boot_up(n);
        }
        while self.last_request().1.addr() != peer.addr {
            assert!(self.end.is_none(), "boot failed: {:?}", self.end);
            self.answer(0);
        }
    }

    /// Let `peer` answer the requests for its object until it stays silent, the transfer
    /// ends or the boot moves on.
    fn serve(&mut self, peer: &mut Peer) {
        for _ in 0..100 {
            let (node, payload) = self.last_payload();
            let command = ClientCommand::from_bytes(&payload).unwrap();
            let other = command.addr().is_some_and(|a| a != peer.addr);
            if self.end.is_some() || node != peer.node || other {
                return;
            }
            let Some(response) = peer.server.answer(&payload) else {
                return;
            };
            let before = self.frames.len();
            self.rx(sdo_response(peer.node, response));
            let requested = self.frames[before..]
                .iter()
                .any(|(_, f)| ClientCommand::from_frame(f).is_ok());
            if !requested {
                return;
            }
        }
        panic!("the transfer does not end");
    }
}

/// The response frame of `node` carrying `payload`.
fn sdo_response(node: u8, payload: [u8; 8]) -> Frame {
    protocol::frame::classic(protocol::CobId::sdo_tx(id(node)), &payload)
}

const NAME: ObjectAddr = ObjectAddr::new(0x1008, 0);
const LONG_NAME: &[u8] = b"cart encoder, emulated";

fn name_read() -> Job {
    Job {
        step: BootStep::CheckIdentity,
        transfer: Transfer::read(id(CART), NAME),
    }
}

/// The commands of the SDO requests sent to `node` from `from` on.
fn commands(b: &Bench, node: u8, from: usize) -> Vec<ClientCommand> {
    b.frames[from..]
        .iter()
        .filter_map(|(_, f)| ClientCommand::from_frame(f).ok())
        .filter(|(n, _)| n.get() == node)
        .map(|(_, c)| c)
        .collect()
}

#[test]
fn a_segmented_upload_and_download_run_through_the_boot() {
    let device = ObjectAddr::new(0x2000, 0);
    let written = b"a value of eleven bytes".to_vec();
    let mut b = Bench::new(|_, _| {}).with_jobs(vec![
        name_read(),
        Job {
            step: BootStep::Configure,
            transfer: Transfer::write(id(CART), device, written.clone()),
        },
    ]);
    let mut name = Peer::new(CART, NAME, LONG_NAME, Fault::None);
    b.boot_to(&name);
    let from = b.frames.len() - 1;
    b.serve(&mut name);
    let segments = LONG_NAME.len().div_ceil(7);
    let upload = commands(&b, CART, from);
    assert_eq!(upload.len(), 1 + segments + 1, "{upload:?}");
    assert_eq!(upload[0], ClientCommand::InitiateUpload { addr: NAME });
    for (k, c) in upload[1..=segments].iter().enumerate() {
        assert_eq!(*c, ClientCommand::UploadSegment { toggle: k % 2 == 1 });
    }
    // The name read, the boot went on to the next job: the download, segmented.
    let ClientCommand::InitiateDownload { addr, size } = upload[segments + 1] else {
        panic!("not a segmented download: {:?}", upload[segments + 1]);
    };
    assert_eq!((addr, size), (device, Some(written.len() as u32)));
    let mut store = Peer::new(CART, device, &written, Fault::None);
    b.serve(&mut store);
    assert_eq!(store.server.received(), written);
    assert_eq!(store.server.segments(), written.len().div_ceil(7));
    assert!(b.end.is_none(), "{:?}", b.end);
    assert!(
        b.master.is_running(),
        "every node started after the last job"
    );
}

#[test]
fn an_expedited_value_still_goes_in_one_frame() {
    let mut b = Bench::new(|_, _| {}).with_jobs(vec![Job {
        step: BootStep::Configure,
        transfer: Transfer::write(id(CART), NAME, vec![1, 2, 3, 4]),
    }]);
    for n in [DRIVE, CART, PENDULUM] {
        b.boot_up(n);
    }
    while b.last_request().1.addr() != NAME {
        b.answer(0);
    }
    assert_eq!(
        b.last_payload(),
        (CART, vec![0x23, 0x08, 0x10, 0, 1, 2, 3, 4])
    );
    b.answer(0);
    assert!(b.master.is_running());
}

/// Run the name read against a peer with `fault`: the boot's error and the commands sent.
fn broken_name_read(fault: Fault) -> (String, Vec<ClientCommand>) {
    let mut b = Bench::new(|_, _| {}).with_jobs(vec![name_read()]);
    let mut peer = Peer::new(CART, NAME, LONG_NAME, fault);
    b.boot_to(&peer);
    let from = b.frames.len() - 1;
    b.serve(&mut peer);
    for _ in 0..SDO_ATTEMPTS {
        b.after(ms(200));
        b.serve(&mut peer);
    }
    assert!(b.nmt().iter().all(|(_, c, _)| *c != NmtCommand::Start));
    (b.error(), commands(&b, CART, from))
}

#[test]
fn a_peer_that_breaks_the_toggle_fails_the_boot_with_an_abort() {
    let (error, sent) = broken_name_read(Fault::FlipToggle(1));
    assert_eq!(
        error,
        "node 2: check identity: SDO upload of 0x1008:00: segment toggle bit 0: expected 1 \
         (the client aborted with 0x05030000)"
    );
    assert_eq!(
        sent.last(),
        Some(&ClientCommand::Abort {
            addr: NAME,
            code: AbortCode::TOGGLE_BIT
        })
    );
    assert_eq!(
        sent.len(),
        1 + 2 + 1,
        "initiate, two segments, abort: {sent:?}"
    );
}

#[test]
fn a_short_segment_fails_the_boot_with_an_abort() {
    let (error, sent) = broken_name_read(Fault::ShortSegment(0));
    assert_eq!(
        error,
        "node 2: check identity: SDO upload of 0x1008:00: segment of 6 bytes before the last: \
         expected 7 (the client aborted with 0x06070010)"
    );
    assert_eq!(
        sent.last(),
        Some(&ClientCommand::Abort {
            addr: NAME,
            code: AbortCode::LENGTH_MISMATCH
        })
    );
}

#[test]
fn a_peer_silent_mid_transfer_is_tried_again_from_the_initiate_then_aborted() {
    let (error, sent) = broken_name_read(Fault::Silent(2));
    assert_eq!(
        error,
        "node 2: check identity: SDO upload of 0x1008:00: no answer within 200 ms (3 tries)"
    );
    let initiates = sent
        .iter()
        .filter(|c| **c == ClientCommand::InitiateUpload { addr: NAME })
        .count();
    assert_eq!(initiates, SDO_ATTEMPTS as usize, "{sent:?}");
    // Each try: initiate, segments 0, 1 and the unanswered 2; then the abort.
    assert_eq!(sent.len(), 3 * 4 + 1, "{sent:?}");
    assert_eq!(
        sent.last(),
        Some(&ClientCommand::Abort {
            addr: NAME,
            code: AbortCode::TIMEOUT
        })
    );
}

#[test]
fn each_segment_has_its_own_timeout() {
    let mut b = Bench::new(|_, _| {}).with_jobs(vec![name_read()]);
    let mut peer = Peer::new(CART, NAME, LONG_NAME, Fault::None);
    b.boot_to(&peer);
    let from = b.frames.len() - 1;
    // Every answer comes 150 ms after its request: the whole upload takes longer than one
    // timeout (200 ms), no single answer does.
    loop {
        let (node, payload) = b.last_payload();
        if node != CART || b.master.is_running() {
            break;
        }
        b.after(ms(150));
        let response = peer.server.answer(&payload).unwrap();
        b.rx(sdo_response(CART, response));
    }
    assert!(b.end.is_none(), "{:?}", b.end);
    assert!(b.master.is_running());
    let sent = commands(&b, CART, from);
    assert_eq!(
        sent.len(),
        1 + LONG_NAME.len().div_ceil(7),
        "no retries: {sent:?}"
    );
}

/// Run `step` against a device that holds `held` (zero where nothing is held) and keeps what
/// is written: the commands sent, and the tally.
fn converse(
    step: &mut Configure,
    held: &mut std::collections::BTreeMap<ObjectAddr, Vec<u8>>,
) -> (Vec<ClientCommand>, crate::commission::Tally) {
    let mut sdo = SdoClient::new(ms(100));
    let mut frames: Vec<Frame> = Vec::new();
    let mut sent = Vec::new();
    let mut ended = step.start(Duration::ZERO, &mut sdo, &mut frames);
    while ended.is_none() {
        assert_eq!(frames.len(), 1, "one request at a time");
        let (node, command) = ClientCommand::from_frame(&frames.pop().unwrap()).unwrap();
        sent.push(command);
        let response = match command {
            ClientCommand::InitiateUpload { addr } => {
                let value = held.get(&addr).cloned().unwrap_or(vec![0; 4]);
                ServerCommand::ExpeditedUpload {
                    addr,
                    data: SdoData::from_slice(&value).unwrap(),
                }
            }
            ClientCommand::ExpeditedDownload { addr, data } => {
                held.insert(addr, data.as_bytes().to_vec());
                ServerCommand::InitiateDownload { addr }
            }
            other => panic!("unexpected request {other:?}"),
        };
        let done = sdo
            .on_response(Duration::ZERO, node, &response.to_bytes(), &mut frames)
            .unwrap();
        ended = step.on_done(Duration::ZERO, &done, &mut sdo, &mut frames);
    }
    (sent, ended.unwrap().unwrap())
}

#[test]
fn a_preview_reads_the_node_and_keeps_the_writes_the_configuration_makes() {
    let config = rig::Config::default();
    let plan = crate::plan::plan(&config).unwrap();
    let [drive, ..] = super::boot::plans(&config, &plan, &RunOptions::default().devices);
    let mut factory = std::collections::BTreeMap::new();
    let mut preview = Configure::preview(drive.clone(), 0);
    let (previewed, tally) = {
        let mut held = factory.clone();
        let (sent, tally) = converse(&mut preview, &mut held);
        assert_eq!(held, factory, "a preview writes nothing");
        (sent, tally)
    };
    assert!(
        previewed
            .iter()
            .all(|c| matches!(c, ClientCommand::InitiateUpload { .. })),
        "{previewed:?}"
    );
    // The configuration itself, against the same device: the same conversation, its writes
    // sent; the preview's writes are its downloads, the last value of each object.
    let (configured, configured_tally) = converse(&mut Configure::new(drive, 0), &mut factory);
    assert_eq!(tally, configured_tally);
    let mut downloads: Vec<(ObjectAddr, SdoData)> = Vec::new();
    for c in &configured {
        if let ClientCommand::ExpeditedDownload { addr, data } = *c {
            downloads.retain(|(a, _)| *a != addr);
            downloads.push((addr, data));
        }
    }
    assert!(!downloads.is_empty());
    assert_eq!(preview.writes(), downloads);
    // Every read the preview sent, the configuration sent too, in the same order.
    let reads = |sent: &[ClientCommand]| -> Vec<ObjectAddr> {
        sent.iter()
            .filter_map(|c| match c {
                ClientCommand::InitiateUpload { addr } => Some(*addr),
                _ => None,
            })
            .collect()
    };
    let configured_reads = reads(&configured);
    let mut rest = configured_reads.iter();
    assert!(reads(&previewed).iter().all(|r| rest.any(|c| c == r)));
}
