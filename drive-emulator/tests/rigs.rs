//! Two rigs' drives in one emulator ([`emulator::Rigs`]) on the simulated buses: each follows
//! its own rig's commands and publishes its own plant on its own plant-link ID.

use std::collections::HashMap;
use std::time::Duration;

use bus::Frame;
use drive_emulator::DriveReport;
use emulator::testing::SimRig;
use emulator::{Rigs, RigsReport, TruthSource};
use protocol::plant_link::{PlantState, plant_state_id};
use rig::Config;
use tokio::time::sleep_until;

type Rig = SimRig<RigsReport<DriveReport>>;

fn id_of(frame: &Frame) -> u32 {
    frame.raw_id()
}

/// The statusword and velocity of a drive TPDO1.
fn tpdo1(frame: &Frame) -> (u16, i32) {
    let d = frame.data();
    (
        u16::from_le_bytes([d[0], d[1]]),
        i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
    )
}

/// The latest plant state of each plant-link ID on the link.
fn latest_truth(rig: &mut Rig) -> HashMap<u32, PlantState> {
    let mut latest = HashMap::new();
    while let Some(Ok(rx)) = rig.plant_link.try_recv() {
        // The state reads as block 0's once its ID is put aside.
        let own = embedded_can::StandardId::from(protocol::plant_link::PLANT_STATE_ID);
        let as_block_0 = Frame::fd(own, rx.frame.data()).unwrap();
        let state = PlantState::from_frame(&as_block_0).expect("a valid plant state");
        latest.insert(id_of(&rx.frame), state);
    }
    latest
}

#[tokio::test(start_paused = true)]
async fn two_rigs_drives_follow_their_own_commands() {
    let node = Rigs::build(&Config::default(), 2, drive_emulator::node).unwrap();
    let mut rig: Rig = SimRig::start(node, TruthSource::Link);
    // Rig 0: drive 1, SYNC 0x080; rig 1: drive 4, SYNC 0x07F.
    for boot in [0x701, 0x704] {
        rig.expect(Duration::from_millis(5), |f| id_of(f) == boot)
            .await;
    }
    // Rig 1's SYNC COB-ID, as its master commissions it (the drive powers on with 0x080).
    rig.send(0x604, &[0x23, 0x05, 0x10, 0x00, 0x7F, 0x00, 0x00, 0x00])
        .await;
    let ack = rig
        .expect(Duration::from_millis(5), |f| id_of(f) == 0x584)
        .await;
    assert_eq!(ack.frame.data()[0], 0x60, "0x1005 written");
    rig.send(0x000, &[0x01, 0x00]).await;
    // Rig 0 at +0.2 m/s, rig 1 at −0.1 m/s, after the CiA 402 enable sequence.
    let rigs = [
        (0x080, 0x181, 0x201, 200_000i32),
        (0x07F, 0x184, 0x204, -100_000),
    ];
    let mut velocities = [0i32; 2];
    let mut statuswords = [0u16; 2];
    for k in 1..=60u32 {
        sleep_until(rig.start + Duration::from_millis(10 * u64::from(k))).await;
        let controlword: u16 = match k {
            1 => 0x06,
            2 => 0x07,
            _ => 0x0F,
        };
        for (r, &(sync, tpdo, rpdo, target)) in rigs.iter().enumerate() {
            rig.send(sync, &[]).await;
            let answer = rig
                .expect(Duration::from_millis(5), |f| id_of(f) == tpdo)
                .await;
            (statuswords[r], velocities[r]) = tpdo1(&answer.frame);
            let target = if k > 5 { target } else { 0 };
            let mut data = controlword.to_le_bytes().to_vec();
            data.extend_from_slice(&target.to_le_bytes());
            rig.send(rpdo, &data).await;
        }
    }
    for (r, &(_, _, _, target)) in rigs.iter().enumerate() {
        assert_eq!(statuswords[r] & 0x6F, 0x27, "rig {r} operation enabled");
        assert!(
            (velocities[r] - target).abs() < 10,
            "rig {r}: velocity actual {} µm/s, commanded {target}",
            velocities[r]
        );
    }
    let truth = latest_truth(&mut rig);
    let ids: Vec<u32> = (0..2)
        .map(|b| u32::from(plant_state_id(b).unwrap().raw()))
        .collect();
    assert_eq!(ids, [0x010, 0x011]);
    assert_eq!(truth.len(), 2, "one plant per rig: {truth:?}");
    assert!((truth[&0x010].velocity[0] - 0.2).abs() < 1e-4, "{truth:?}");
    assert!((truth[&0x011].velocity[0] + 0.1).abs() < 1e-4, "{truth:?}");
    let summary = rig.stop().await;
    let reports = &summary.report.0;
    assert_eq!(reports.len(), 2);
    for (r, report) in reports.iter().enumerate() {
        assert_eq!(report.counters.malformed, 0, "rig {r}");
        assert_eq!(report.counters.unexpected, 0, "rig {r}");
        // Each drive saw only what its own receive filters pass.
        assert_eq!(report.counters.foreign, 0, "rig {r}");
        assert!(
            report.physics_steps >= 590,
            "rig {r}: {}",
            report.physics_steps
        );
    }
}
