//! The whole emulator loop on the simulated buses, under tokio's paused clock.

use std::time::Duration;

use bus::{Bus, Frame};
use embedded_can::StandardId;
use emulator::TruthSource;
use emulator::testing::{SimRig, classic};
use encoder_emulator::EncoderReport;
use protocol::plant_link::PlantState;
use rig::{Config, EncoderRole, SensorFault};
use tokio::time::{Instant, sleep, sleep_until};

type Rig = SimRig<EncoderReport>;

/// Start the emulator on fresh buses, taking the truth from the plant link.
fn start(config: Config) -> Rig {
    SimRig::start(encoder_emulator::node(&config).unwrap(), TruthSource::Link)
}

/// Publish a plant state as the drive would.
async fn publish(rig: &mut Rig, state: PlantState) {
    // `PlantState::to_frame` goes through `embedded_can::Frame::new`, which `bus::Frame`
    // keeps to classic frames; the FD constructor carries the 64 bytes.
    let id = StandardId::from(protocol::plant_link::PLANT_STATE_ID);
    let frame = Frame::fd(id, &state.to_bytes()).unwrap();
    rig.plant_link.send(&frame).await.unwrap();
}

fn id_of(frame: &Frame) -> u32 {
    frame.raw_id()
}

fn i32_of(frame: &Frame) -> i32 {
    i32::from_le_bytes(frame.data().try_into().unwrap())
}

#[tokio::test(start_paused = true)]
async fn boots_answers_sync_and_stops_cleanly() {
    let mut rig = start(Config::default());
    // Boot-up messages of both nodes.
    rig.expect(Duration::from_millis(5), |f| {
        id_of(f) == 0x702 && f.data() == [0]
    })
    .await;
    rig.expect(Duration::from_millis(5), |f| {
        id_of(f) == 0x703 && f.data() == [0]
    })
    .await;
    // Power-on state, then moving at 0.05 m/s and 1 rad/s.
    publish(&mut rig, PlantState::default()).await;
    sleep(Duration::from_millis(2)).await;
    rig.master
        .send(&classic(0x000, &[0x01, 0x00]))
        .await
        .unwrap();

    let cycles = 50u32;
    let mut next_sync = Instant::now() + Duration::from_millis(10);
    let mut physics = Instant::now();
    let mut readings = Vec::new();
    for k in 1..=cycles {
        // The plant link at 1 kHz up to the SYNC.
        while physics + Duration::from_millis(1) <= next_sync {
            physics += Duration::from_millis(1);
            sleep_until(physics).await;
            let t = (physics - rig.start).as_secs_f64();
            publish(
                &mut rig,
                PlantState {
                    time_s: t,
                    position: [0.05 * t, 1.0 * t],
                    velocity: [0.05, 1.0],
                    ..PlantState::default()
                },
            )
            .await;
        }
        sleep_until(next_sync).await;
        let counter = (k % 240) as u8 + 1;
        rig.master.send(&classic(0x080, &[counter])).await.unwrap();
        let sync_at = Instant::now();
        let cart = rig
            .expect(Duration::from_millis(2), |f| id_of(f) == 0x182)
            .await;
        let pendulum = rig
            .expect(Duration::from_millis(2), |f| id_of(f) == 0x183)
            .await;
        // Both answers within a millisecond of the SYNC.
        assert!(cart.timestamp.saturating_since(pendulum.timestamp) < Duration::from_millis(1));
        readings.push((sync_at, i32_of(&cart.frame), i32_of(&pendulum.frame)));
        next_sync += Duration::from_millis(10);
    }
    // Counts follow the motion: 0.05 m/s = 5000 counts/s, 1 rad/s = 651.9 counts/s.
    let (t0, c0, p0) = readings[9];
    let (t1, c1, p1) = readings[cycles as usize - 1];
    let dt = (t1 - t0).as_secs_f64();
    let cart_rate = f64::from(c1 - c0) / dt;
    let pendulum_rate = f64::from(p1 - p0) / dt;
    assert!(
        (cart_rate - 5000.0).abs() < 30.0,
        "cart {cart_rate} counts/s"
    );
    assert!(
        (pendulum_rate - 4096.0 / std::f64::consts::TAU).abs() < 5.0,
        "pendulum {pendulum_rate} counts/s"
    );
    // Heartbeats kept coming, operational.
    rig.expect(Duration::from_millis(150), |f| {
        id_of(f) == 0x702 && f.data() == [0x05]
    })
    .await;

    let summary = rig.stop().await;
    assert_eq!(summary.report.nodes[0].tpdos_sent, u64::from(cycles));
    assert_eq!(summary.report.nodes[1].tpdos_sent, u64::from(cycles));
    assert_eq!(summary.report.counters.malformed, 0);
    assert!(summary.report.counters.plant_states >= u64::from(cycles) * 10);
    assert_eq!(summary.send_failures, 0);
}

#[tokio::test(start_paused = true)]
async fn sdo_preset_and_silent_fault_over_the_bus() {
    let mut config = Config::default();
    config.encoders.faults = vec![SensorFault::Silent {
        encoder: EncoderRole::Cart,
        at_s: 0.1,
        duration_s: 0.05,
    }];
    let mut rig = start(config);
    rig.expect(Duration::from_millis(5), |f| id_of(f) == 0x703)
        .await;
    publish(&mut rig, PlantState::default()).await;
    sleep(Duration::from_millis(1)).await;
    // Preset the cart encoder to 123456 counts while pre-operational.
    let mut request = [0x23, 0x03, 0x60, 0x00, 0, 0, 0, 0];
    request[4..].copy_from_slice(&123_456i32.to_le_bytes());
    rig.master.send(&classic(0x602, &request)).await.unwrap();
    let ack = rig
        .expect(Duration::from_millis(5), |f| id_of(f) == 0x582)
        .await;
    assert_eq!(ack.frame.data(), &[0x60, 0x03, 0x60, 0x00, 0, 0, 0, 0]);
    // A malformed SDO request is counted, not answered.
    rig.master
        .send(&classic(0x603, &[0x40, 0x00]))
        .await
        .unwrap();
    rig.master
        .send(&classic(0x000, &[0x01, 0x00]))
        .await
        .unwrap();

    let mut cart_answers = Vec::new();
    for k in 1..=20u64 {
        sleep_until(rig.start + Duration::from_millis(10 * k)).await;
        rig.master.send(&classic(0x080, &[])).await.unwrap();
        // The cart's 0x182 wins arbitration over 0x183; when it is silent 0x183 comes first.
        let first = rig
            .expect(Duration::from_millis(3), |f| {
                id_of(f) == 0x183 || id_of(f) == 0x182
            })
            .await;
        let mut value = (id_of(&first.frame) == 0x182).then(|| i32_of(&first.frame));
        if value.is_some() {
            rig.expect(Duration::from_millis(3), |f| id_of(f) == 0x183)
                .await;
        }
        cart_answers.push(value.take());
    }
    // SYNCs at 10..200 ms; silent in [100, 150) ms → SYNCs 10..=14 have no cart TPDO.
    let silent: Vec<u64> = cart_answers
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_none())
        .map(|(i, _)| i as u64 + 1)
        .collect();
    assert_eq!(silent, vec![10, 11, 12, 13, 14]);
    assert!(cart_answers.iter().flatten().all(|&v| v == 123_456));
    let summary = rig.stop().await;
    assert_eq!(summary.report.counters.malformed, 1);
    assert_eq!(summary.report.nodes[0].tpdos_suppressed, 5);
}

/// Publish the state of a cart at `x_m`, standing still by its velocity (so that only the
/// state's own instant places it), true at `at` on the plant link's clock.
async fn publish_at(rig: &mut Rig, at: bus::Timestamp, x_m: f64) {
    let state = PlantState {
        position: [x_m, 0.0],
        stamp_ns: at.as_nanos(),
        ..PlantState::default()
    };
    publish(rig, state).await;
}

#[tokio::test(start_paused = true)]
async fn a_drive_running_behind_is_waited_for_and_its_states_count_at_their_stamps() {
    let mut rig = start(Config::default());
    rig.expect(Duration::from_millis(5), |f| id_of(f) == 0x703)
        .await;
    let origin = Instant::now();
    let origin_stamp = rig.plant_link.now();
    let stamp = |at: Instant| origin_stamp + (at - origin);
    publish_at(&mut rig, origin_stamp, 0.0).await;
    rig.master
        .send(&classic(0x000, &[0x01, 0x00]))
        .await
        .unwrap();
    // A cart at 1 m/s: 1 mm (100 counts) per millisecond. Each cycle: the states of every
    // millisecond up to the SYNC at 10·k ms, of which those of the last `held` ms go out
    // only `after` ms past the SYNC, each with the instant it was true (a drive that stalled,
    // then replays its steps), or never.
    let cycles: [(u32, u32, Option<u32>); 5] = [
        (1, 0, None),
        (2, 2, Some(2)),
        (3, 4, None),
        (4, 0, None),
        (10, 0, None),
    ];
    let mut readings = Vec::new();
    for (k, held, after) in cycles {
        let sync_ms = 10 * k;
        let mut late = Vec::new();
        for ms in sync_ms
            .saturating_sub(9)
            .max(readings.len() as u32 * 10 + 1)..=sync_ms
        {
            if k == 10 && ms > 40 {
                break; // the drive vanished after 40 ms
            }
            let at = origin + Duration::from_millis(u64::from(ms));
            sleep_until(at).await;
            let x_m = f64::from(ms) * 1e-3;
            if ms + held > sync_ms {
                late.push((stamp(at), x_m));
            } else {
                publish_at(&mut rig, stamp(at), x_m).await;
            }
        }
        sleep_until(origin + Duration::from_millis(u64::from(sync_ms))).await;
        let sync_at = rig.master.now();
        rig.master.send(&classic(0x080, &[k as u8])).await.unwrap();
        if let Some(after) = after {
            sleep(Duration::from_millis(u64::from(after))).await;
            for (at, x_m) in late {
                publish_at(&mut rig, at, x_m).await;
            }
        }
        let cart = rig
            .expect(Duration::from_millis(30), |f| id_of(f) == 0x182)
            .await;
        let waited = cart.timestamp.saturating_since(sync_at);
        readings.push((k, i32_of(&cart.frame), waited.as_millis()));
        rig.expect(Duration::from_millis(30), |f| id_of(f) == 0x183)
            .await;
    }
    assert_eq!(
        readings,
        [
            // On time: the state of the SYNC's instant, at once.
            (1, 1000, 0),
            // Its last two states 2 ms late: waited for them, the state of 20 ms.
            (2, 2000, 2),
            // Its last four states never came: given up after a quarter of the 10 ms period
            // (2.5 ms, on tokio's whole-millisecond timer 3 ms), the state of 26 ms.
            (3, 2600, 3),
            (4, 4000, 0),
            // The drive gone for 60 ms: not waited for, the last state held.
            (10, 4000, 0),
        ]
    );
    let summary = rig.stop().await;
    assert_eq!(summary.link_waits_given_up, 1);
}
