//! The encoders sample the drive's plant through the sampling hub: what they read does not
//! depend on which emulator the scheduler runs first, and equals what they read from the
//! plant link when the drive publishes first.

use std::time::Duration;

use bus::Bus;
use bus::sim::{SimBus, SimConfig, SimPort};
use emulator::testing::{classic, scripted_command};
use emulator::truth::SamplingHub;
use emulator::{TruthSource, serve};
use rig::Config;
use tokio::sync::watch;
use tokio::time::{Instant, sleep_until, timeout};

/// How the encoders get the truth, and whose control port comes first (the bus wakes its
/// receivers in port order, so that emulator runs first on a frame both receive).
#[derive(Debug, Clone, Copy)]
enum Wiring {
    Hub { drive_first: bool },
    PlantLink,
}

/// The encoders' TPDOs (cart, pendulum) of 40 cycles: boot, enable in cyclic synchronous
/// velocity, 0.1 m/s from the sixth cycle, an SDO read of the cart's position each cycle.
async fn readings(wiring: Wiring) -> Vec<(u32, Vec<u8>)> {
    let control = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
    let plant_link = SimBus::new(SimConfig::ideal_fd("vcan1"));
    let (drive_port, encoder_port) = match wiring {
        Wiring::Hub { drive_first: false } => {
            let encoders = control.port("encoders");
            (control.port("drive"), encoders)
        }
        _ => {
            let drive = control.port("drive");
            (drive, control.port("encoders"))
        }
    };
    let mut master: SimPort = control.port("controller");
    let hub = SamplingHub::new();
    let (drive_truth, encoder_truth) = match wiring {
        Wiring::Hub { .. } => (
            TruthSource::Serve(hub.serve()),
            TruthSource::Sample(hub.sampler()),
        ),
        Wiring::PlantLink => (TruthSource::Link, TruthSource::Link),
    };
    let (stop, stopped) = watch::channel(false);
    let until_stopped = |mut rx: watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let config = Config::default();
    let drive = tokio::spawn(serve(
        drive_emulator::node(&config).unwrap(),
        drive_port,
        plant_link.port("drive"),
        drive_truth,
        until_stopped(stopped.clone()),
    ));
    let encoders = tokio::spawn(serve(
        encoder_emulator::node(&config).unwrap(),
        encoder_port,
        plant_link.port("encoders"),
        encoder_truth,
        until_stopped(stopped.clone()),
    ));
    let start = Instant::now();
    master.send(&classic(0x000, &[0x01, 0x00])).await.unwrap();
    let mut seen = Vec::new();
    for k in 1..=40u32 {
        sleep_until(start + Duration::from_millis(10 * u64::from(k))).await;
        master.send(&classic(0x080, &[])).await.unwrap();
        let mut wanted = 2;
        while wanted > 0 {
            let rx = timeout(Duration::from_millis(5), master.recv())
                .await
                .expect("both encoder TPDOs")
                .unwrap();
            if matches!(rx.frame.raw_id(), 0x182 | 0x183) {
                seen.push((rx.frame.raw_id(), rx.frame.data().to_vec()));
                wanted -= 1;
            }
        }
        master.send(&scripted_command(k)).await.unwrap();
        if k % 10 == 1 {
            master.send(&classic(0x77F, &[0x05])).await.unwrap();
        }
        // Between SYNCs, an SDO read of 0x6004: the cart encoder samples on it too.
        sleep_until(start + Duration::from_millis(10 * u64::from(k) + 4)).await;
        master
            .send(&classic(0x602, &[0x40, 0x04, 0x60, 0x00, 0, 0, 0, 0]))
            .await
            .unwrap();
        loop {
            let rx = timeout(Duration::from_millis(5), master.recv())
                .await
                .expect("the SDO answer")
                .unwrap();
            if rx.frame.raw_id() == 0x582 {
                seen.push((0x582, rx.frame.data().to_vec()));
                break;
            }
        }
    }
    let _ = stop.send(true);
    drive.await.unwrap().unwrap();
    encoders.await.unwrap().unwrap();
    seen
}

#[tokio::test(start_paused = true)]
async fn the_encoders_read_the_same_whichever_emulator_runs_first() {
    let drive_first = readings(Wiring::Hub { drive_first: true }).await;
    let encoders_first = readings(Wiring::Hub { drive_first: false }).await;
    let plant_link = readings(Wiring::PlantLink).await;
    assert_eq!(drive_first.len(), 120);
    assert_eq!(drive_first, encoders_first);
    assert_eq!(drive_first, plant_link);
    // The cart moved: its last reading is well away from its first.
    let cart = |(id, data): &(u32, Vec<u8>)| {
        (*id == 0x182).then(|| i32::from_le_bytes(data[..4].try_into().unwrap()))
    };
    let counts: Vec<i32> = drive_first.iter().filter_map(cart).collect();
    let moved = counts.last().unwrap() - counts.first().unwrap();
    assert!(moved > 2000, "{moved} counts");
}
