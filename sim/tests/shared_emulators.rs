//! Two rigs as the vcan suite's `rigs::` test runs them, in process on the simulated buses:
//! two controllers (`controller run --rig K`'s catalogue), one drive emulator and one encoder
//! emulator serving both rigs' nodes (`--rigs 2`), one plant link shared by both rigs' plant
//! states (IDs 0x010 and 0x011). Both balance on their own plant.

use std::collections::HashMap;
use std::time::Duration;

use bus::sim::{SimBus, SimConfig};
use controller::node::{self, RunOptions};
use controller::telemetry::Recorder;
use emulator::{Rigs, TruthSource, serve};
use protocol::plant_link::PlantState;
use tokio::sync::watch;

fn config(duration_s: f64) -> rig::Config {
    let mut c = rig::Config::default();
    c.scenario.duration_s = duration_s;
    c.apply_plant_defaults();
    c.sync_catalogue_timing().expect("timing");
    c.validate().expect("valid configuration");
    c
}

#[test]
fn two_controllers_balance_on_two_shared_emulator_processes() {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .start_paused(true)
        .build()
        .unwrap();
    runtime.block_on(async {
        let base = config(3.0);
        let control = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
        let plant_link = SimBus::new(SimConfig {
            tap_capacity: usize::MAX,
            ..SimConfig::ideal_fd("vcan1")
        });
        let mut plant_tap = plant_link.tap();
        let (stop_tx, stop_rx) = watch::channel(false);
        let stopped = |mut rx: watch::Receiver<bool>| async move {
            let _ = rx.wait_for(|s| *s).await;
        };
        let drives = Rigs::build(&base, 2, drive_emulator::node).unwrap();
        let encoders = Rigs::build(&base, 2, encoder_emulator::node).unwrap();
        let drive_task = tokio::spawn(serve(
            drives,
            control.port("drive-emulator"),
            plant_link.port("drive-emulator"),
            TruthSource::Link,
            stopped(stop_rx.clone()),
        ));
        let encoder_task = tokio::spawn(serve(
            encoders,
            control.port("encoder-emulator"),
            plant_link.port("encoder-emulator"),
            TruthSource::Link,
            stopped(stop_rx.clone()),
        ));
        let mut controllers = Vec::new();
        for k in 0..2u8 {
            // What `controller run --rig K` does to the configuration.
            let mut config = base.clone();
            config.catalogue = base.catalogue.rig_block(k).unwrap();
            let plan = controller::plan::plan(&config).unwrap();
            let port = control.port(format!("controller-{k}"));
            let options = RunOptions {
                duration: Some(Duration::from_secs_f64(config.scenario.duration_s)),
                ..RunOptions::default()
            };
            let stop = stopped(stop_rx.clone());
            controllers.push(tokio::spawn(async move {
                let mut recorder = Recorder::None;
                node::run(port, &config, plan, options, &mut recorder, stop).await
            }));
        }
        for (k, c) in controllers.into_iter().enumerate() {
            let report = c.await.unwrap().unwrap();
            assert_eq!(report.stop.name(), "requested", "rig {k}: {}", report.stop);
            assert!(report.cycles >= 250, "rig {k}: {} cycles", report.cycles);
            assert_eq!(report.late_cycles, 0, "rig {k}");
        }
        let _ = stop_tx.send(true);
        let drives = drive_task.await.unwrap().unwrap();
        let encoders = encoder_task.await.unwrap().unwrap();
        plant_link.shutdown();
        for (k, (drive, pair)) in drives.report.0.iter().zip(&encoders.report.0).enumerate() {
            // Other nodes' heartbeats are foreign traffic; nothing addressed to it went astray.
            assert_eq!(drive.counters.unexpected, 0, "rig {k}");
            assert_eq!(drive.counters.malformed, 0, "rig {k}");
            assert_eq!(pair.counters.plant_link_malformed, 0, "rig {k}");
            assert!(pair.counters.plant_states > 1000, "rig {k}: {pair}");
        }
        // Each rig's own plant on its own ID, upright once the loop has settled.
        let mut peak: HashMap<u32, f64> = HashMap::new();
        for r in plant_tap.take_all() {
            let state = PlantState::from_bytes(r.frame.data()).unwrap();
            if state.time_s > 1.0 {
                let angle = peak.entry(r.frame.raw_id()).or_insert(0.0);
                *angle = angle.max(state.position[1].abs().to_degrees());
            }
        }
        let mut ids: Vec<u32> = peak.keys().copied().collect();
        ids.sort_unstable();
        assert_eq!(ids, [0x010, 0x011]);
        for (id, angle) in &peak {
            assert!(*angle < 1.0, "plant {id:#05x}: peak {angle:.3}°");
        }
    });
}
