//! The whole drive loop on the simulated buses, under tokio's paused clock: the test plays
//! the controller on the control bus and watches the ground truth on the plant link.

use std::time::Duration;

use bus::sim::{SimBus, SimConfig};
use bus::{Bus, Frame};
use drive_emulator::DriveReport;
use emulator::testing::{SimRig, classic, scripted_command};
use emulator::truth::SamplingHub;
use emulator::{TruthSource, serve};
use protocol::cia402::State;
use protocol::plant_link::PlantState;
use rig::Config;
use tokio::sync::oneshot;
use tokio::time::{Instant, sleep_until};

fn id_of(frame: &Frame) -> u32 {
    frame.raw_id()
}

type Rig = SimRig<DriveReport>;

/// Start the drive on fresh buses; `served` has it step on demand for a sampling hub, as in the
/// simulated rig, instead of on its physics timer.
fn start(config: Config, served: bool) -> Rig {
    let source = if served {
        TruthSource::Serve(SamplingHub::new().serve())
    } else {
        TruthSource::Link
    };
    SimRig::start(drive_emulator::node(&config).unwrap(), source)
}

/// What the test does with the drive beyond the shared rig.
trait Drive {
    /// Drain the plant link; the latest state.
    fn latest_truth(&mut self) -> Option<PlantState>;
    async fn cycle(&mut self, k: u32, controlword: u16, target: i32) -> (u16, i32);
}

impl Drive for Rig {
    fn latest_truth(&mut self) -> Option<PlantState> {
        let mut latest = None;
        while let Some(Ok(rx)) = self.plant_link.try_recv() {
            latest = Some(PlantState::from_frame(&rx.frame).expect("a valid plant state"));
        }
        latest
    }

    async fn cycle(&mut self, k: u32, controlword: u16, target: i32) -> (u16, i32) {
        sleep_until(self.start + Duration::from_millis(10 * u64::from(k))).await;
        self.send(0x080, &[(k % 240 + 1) as u8]).await;
        let tpdo1 = self
            .expect(Duration::from_millis(5), |f| id_of(f) == 0x181)
            .await;
        let d = tpdo1.frame.data();
        let statusword = u16::from_le_bytes([d[0], d[1]]);
        let velocity = i32::from_le_bytes([d[2], d[3], d[4], d[5]]);
        let mut rpdo = controlword.to_le_bytes().to_vec();
        rpdo.extend_from_slice(&target.to_le_bytes());
        self.send(0x201, &rpdo).await;
        if k % 10 == 1 {
            self.send(0x77F, &[0x05]).await;
        }
        (statusword, velocity)
    }
}

async fn boot_and_enable(rig: &mut Rig) -> u32 {
    let boot = rig
        .expect(Duration::from_millis(5), |f| id_of(f) == 0x701)
        .await;
    assert_eq!(boot.frame.data(), &[0x00], "boot-up message");
    // As our master does: the RPDO deadline (30 ms) and our heartbeat in the consumer (node
    // 127, 350 ms), which the drive ships without.
    for request in [
        [0x2B, 0x00, 0x14, 0x05, 30, 0, 0, 0],
        [0x23, 0x16, 0x10, 0x01, 0x5E, 0x01, 0x7F, 0x00],
    ] {
        rig.send(0x601, &request).await;
        let answer = rig
            .expect(Duration::from_millis(5), |f| id_of(f) == 0x581)
            .await;
        assert_eq!(answer.frame.data()[0], 0x60, "{request:02x?} acknowledged");
    }
    rig.send(0x000, &[0x01, 0x01]).await;
    let mut k = 1;
    for cw in [0x0006, 0x0007, 0x000F] {
        rig.cycle(k, cw, 0).await;
        k += 1;
    }
    let (statusword, _) = rig.cycle(k, 0x000F, 0).await;
    assert_eq!(
        statusword & 0x6F,
        0x27,
        "operation enabled: {statusword:#06x}"
    );
    k + 1
}

#[tokio::test(start_paused = true)]
async fn boots_enables_and_follows_commands_on_the_sim_bus() {
    for served in [false, true] {
        let mut rig = start(Config::default(), served);
        let mut k = boot_and_enable(&mut rig).await;
        // CSV at 0.2 m/s for half a second.
        let mut velocity = 0;
        for _ in 0..50 {
            (_, velocity) = rig.cycle(k, 0x000F, 200_000).await;
            k += 1;
        }
        assert!(
            (velocity - 200_000).abs() < 10,
            "velocity actual {velocity} µm/s"
        );
        let truth = rig.latest_truth().expect("ground truth");
        assert!((truth.velocity[0] - 0.2).abs() < 1e-4, "{truth:?}");
        assert!(
            truth.position[0] > 0.08 && truth.position[0] < 0.11,
            "{truth:?}"
        );
        let summary = rig.stop().await;
        assert_eq!(
            summary.report.final_state,
            State::SwitchOnDisabled,
            "stopped at exit"
        );
        // The plant link carries one state per physics step (1 kHz), and nothing was refused.
        let expected = summary.report.physics_steps + 1;
        assert_eq!(summary.plant_states_sent, expected);
        assert_eq!(summary.plant_send_failures + summary.send_failures, 0);
        assert_eq!(summary.report.counters.malformed, 0);
        assert_eq!(summary.report.counters.unexpected, 0);
        assert!(
            summary.report.physics_steps >= 540,
            "{}",
            summary.report.physics_steps
        );
    }
}

#[tokio::test(start_paused = true)]
async fn heartbeats_flow_and_the_last_one_reports_stopped() {
    let mut rig = start(Config::default(), false);
    rig.expect(Duration::from_millis(5), |f| id_of(f) == 0x701)
        .await;
    let first = rig
        .expect(Duration::from_millis(150), |f| id_of(f) == 0x701)
        .await;
    assert_eq!(first.frame.data(), &[0x7F], "pre-operational");
    let second = rig
        .expect(Duration::from_millis(150), |f| id_of(f) == 0x701)
        .await;
    let period = second.timestamp.saturating_since(first.timestamp);
    assert!(
        (period.as_secs_f64() - 0.1).abs() < 1e-3,
        "heartbeat period {period:?}"
    );
    rig.request_stop();
    let last = rig
        .expect(Duration::from_millis(50), |f| id_of(f) == 0x701)
        .await;
    assert_eq!(
        last.frame.data(),
        &[0x04],
        "the last heartbeat says stopped"
    );
}

#[tokio::test(start_paused = true)]
async fn silent_controller_gets_emcy_8250_then_8130() {
    let mut rig = start(Config::default(), true);
    let k = boot_and_enable(&mut rig).await;
    // The controller goes silent after cycle k: no commands, no heartbeats.
    let silent_from = rig.start + Duration::from_millis(10 * u64::from(k - 1));
    let rpdo_emcy = rig
        .expect(Duration::from_millis(100), |f| id_of(f) == 0x081)
        .await;
    let d = rpdo_emcy.frame.data();
    assert_eq!(u16::from_le_bytes([d[0], d[1]]), 0x8250, "RPDO timeout");
    let heartbeat_emcy = rig
        .expect(Duration::from_millis(600), |f| id_of(f) == 0x081)
        .await;
    let d = heartbeat_emcy.frame.data();
    assert_eq!(u16::from_le_bytes([d[0], d[1]]), 0x8130, "heartbeat lost");
    let after = Instant::now().saturating_duration_since(silent_from);
    assert!(after < Duration::from_millis(600), "{after:?}");
    let summary = rig.stop().await;
    assert_eq!(summary.report.counters.rpdo_timeouts, 1);
    assert_eq!(summary.report.counters.heartbeat_losses, 1);
    assert_eq!(summary.report.final_state, State::SwitchOnDisabled);
}

#[tokio::test(start_paused = true)]
async fn sdo_answers_on_the_sim_bus() {
    let mut rig = start(Config::default(), false);
    rig.expect(Duration::from_millis(5), |f| id_of(f) == 0x701)
        .await;
    // Upload 0x1000 device type.
    rig.send(0x601, &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]).await;
    let answer = rig
        .expect(Duration::from_millis(5), |f| id_of(f) == 0x581)
        .await;
    assert_eq!(
        answer.frame.data(),
        &[0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]
    );
    // Unknown object: abort 0x0602_0000.
    rig.send(0x601, &[0x40, 0xFF, 0x2F, 0x00, 0, 0, 0, 0]).await;
    let answer = rig
        .expect(Duration::from_millis(5), |f| id_of(f) == 0x581)
        .await;
    assert_eq!(
        answer.frame.data(),
        &[0x80, 0xFF, 0x2F, 0x00, 0x00, 0x00, 0x02, 0x06]
    );
    rig.stop().await;
}

/// The plant link of a drive commanded like the controller does it: boot, enable in cyclic
/// synchronous velocity, 0.1 m/s from the sixth cycle, 600 ms in all.
async fn truth_of_a_scripted_run(served: bool) -> Vec<(bus::Timestamp, PlantState)> {
    let control = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
    let plant_link = SimBus::new(SimConfig::ideal_fd("vcan1"));
    let mut master = control.port("controller");
    let mut tap = plant_link.tap();
    let (stop, stopped) = oneshot::channel::<()>();
    // Kept for the whole run: the served drive steps only when called.
    let hub = SamplingHub::new();
    let source = if served {
        TruthSource::Serve(hub.serve())
    } else {
        TruthSource::Link
    };
    let drive = tokio::spawn(serve(
        drive_emulator::node(&Config::default()).unwrap(),
        control.port("drive"),
        plant_link.port("drive"),
        source,
        async {
            let _ = stopped.await;
        },
    ));
    let start = Instant::now();
    master.send(&classic(0x000, &[0x01, 0x00])).await.unwrap();
    for k in 1..=60u32 {
        sleep_until(start + Duration::from_millis(10 * u64::from(k))).await;
        master
            .send(&classic(0x080, &[(k % 240) as u8]))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_micros(300)).await;
        master.send(&scripted_command(k)).await.unwrap();
        if k % 10 == 1 {
            master.send(&classic(0x77F, &[0x05])).await.unwrap();
        }
    }
    let _ = stop.send(());
    let summary = drive.await.unwrap().unwrap();
    assert_eq!(summary.plant_send_failures, 0);
    assert_eq!(summary.plant_states_sent, summary.report.physics_steps + 1);
    let mut truth = Vec::new();
    while let Some(record) = tap.try_recv() {
        truth.push((
            record.timestamp,
            PlantState::from_frame(&record.frame).unwrap(),
        ));
    }
    truth
}

#[tokio::test(start_paused = true)]
async fn stepping_on_demand_publishes_the_same_truth_as_the_physics_timer() {
    let served = truth_of_a_scripted_run(true).await;
    let timed = truth_of_a_scripted_run(false).await;
    assert_eq!(served, timed);
    // One state per step, each stamped with the end of its step, then the last words.
    let epoch = SimConfig::default().epoch;
    let steps = &served[..served.len() - 1];
    assert!(steps.len() >= 600, "{}", steps.len());
    for (k, (stamp, state)) in (1u64..).zip(steps) {
        assert_eq!(stamp.since_epoch(), epoch + Duration::from_millis(k));
        assert!((state.time_s - k as f64 * 1e-3).abs() < 1e-12, "{state:?}");
    }
    let moved = steps.last().unwrap().1.position[0];
    assert!(moved > 0.03 && moved < 0.06, "cart at {moved} m");
}
