//! Two rigs' encoders in one emulator ([`emulator::Rigs`]) on the simulated buses: each pair
//! answers its own rig's SYNC with its own rig's plant, read from its own plant-link ID.

use std::time::Duration;

use bus::{Bus, Frame};
use embedded_can::StandardId;
use emulator::testing::{SimRig, classic};
use emulator::{Rigs, RigsReport, TruthSource};
use encoder_emulator::EncoderReport;
use protocol::plant_link::{PlantState, plant_state_id};
use rig::Config;
use tokio::time::sleep_until;

type Rig = SimRig<RigsReport<EncoderReport>>;

fn id_of(frame: &Frame) -> u32 {
    frame.raw_id()
}

fn i32_of(frame: &Frame) -> i32 {
    i32::from_le_bytes(frame.data().try_into().unwrap())
}

/// Publish rig block `block`'s plant state as its drive would.
async fn publish(rig: &mut Rig, block: u8, state: PlantState) {
    let id = StandardId::from(plant_state_id(block).unwrap());
    let frame = Frame::fd(id, &state.to_bytes()).unwrap();
    rig.plant_link.send(&frame).await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn two_rigs_encoders_report_their_own_plant() {
    let node = Rigs::build(&Config::default(), 2, encoder_emulator::node).unwrap();
    let mut rig: Rig = SimRig::start(node, TruthSource::Link);
    // Rig 0: encoders 2 and 3, SYNC 0x080; rig 1: encoders 5 and 6, SYNC 0x07F.
    for boot in [0x702, 0x703, 0x705, 0x706] {
        rig.expect(Duration::from_millis(5), |f| id_of(f) == boot)
            .await;
    }
    // Both plants at rest at zero when the encoders first see them.
    for block in 0..2 {
        publish(&mut rig, block, PlantState::default()).await;
    }
    // Rig 1's SYNC COB-ID, as its master commissions it (the encoders power on with 0x080).
    for node in [5u16, 6] {
        rig.master
            .send(&classic(
                0x600 + node,
                &[0x23, 0x05, 0x10, 0x00, 0x7F, 0, 0, 0],
            ))
            .await
            .unwrap();
        let ack = rig
            .expect(Duration::from_millis(5), |f| {
                id_of(f) == 0x580 + u32::from(node)
            })
            .await;
        assert_eq!(ack.frame.data()[0], 0x60, "node {node}: 0x1005 written");
    }
    rig.master
        .send(&classic(0x000, &[0x01, 0x00]))
        .await
        .unwrap();
    // Rig 0 at x = 10 mm, φ = 0.1 rad; rig 1 at x = 50 mm, φ = −0.2 rad.
    let plants = [
        ([0.010, 0.1], 0x080, 0x182, 0x183),
        ([0.050, -0.2], 0x07F, 0x185, 0x186),
    ];
    let mut readings = [[0i32; 2]; 2];
    for k in 1..=5u64 {
        let sync_at = rig.start + Duration::from_millis(10 * k);
        sleep_until(sync_at - Duration::from_millis(1)).await;
        for (block, &(position, ..)) in plants.iter().enumerate() {
            let t = (sync_at - Duration::from_millis(1) - rig.start).as_secs_f64();
            let state = PlantState {
                time_s: t,
                position,
                ..PlantState::default()
            };
            publish(&mut rig, block as u8, state).await;
        }
        sleep_until(sync_at).await;
        for (r, &(_, sync, cart, pendulum)) in plants.iter().enumerate() {
            rig.master.send(&classic(sync, &[])).await.unwrap();
            let c = rig
                .expect(Duration::from_millis(3), |f| id_of(f) == cart)
                .await;
            let p = rig
                .expect(Duration::from_millis(3), |f| id_of(f) == pendulum)
                .await;
            readings[r] = [i32_of(&c.frame), i32_of(&p.frame)];
        }
    }
    // 10 µm per cart count, 4096 pendulum counts per revolution.
    let counts = |[x, phi]: [f64; 2]| {
        [
            (x / 10e-6).round() as i32,
            (phi * 4096.0 / std::f64::consts::TAU).round() as i32,
        ]
    };
    for (r, &(position, ..)) in plants.iter().enumerate() {
        let want = counts(position);
        for i in 0..2 {
            assert!(
                (readings[r][i] - want[i]).abs() <= 3,
                "rig {r} encoder {i}: {} counts, the plant is at {}",
                readings[r][i],
                want[i]
            );
        }
    }
    let summary = rig.stop().await;
    for (r, report) in summary.report.0.iter().enumerate() {
        assert_eq!(report.counters.plant_states, 6, "rig {r}");
        assert_eq!(report.counters.plant_link_malformed, 0, "rig {r}");
        assert_eq!(report.nodes[0].tpdos_sent, 5, "rig {r}");
        assert_eq!(report.nodes[1].tpdos_sent, 5, "rig {r}");
    }
}
