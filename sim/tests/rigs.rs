//! Several rigs on one simulated bus (`controller sim --rigs N`): every rig balances on its own
//! node IDs and COB-IDs, and every cycle of every rig meets its deadline.
//!
//! And two rigs as the vcan suite's `rigs::` test runs them, in process on the simulated buses:
//! two controllers (`controller run --rig K`'s catalogue), one drive emulator and one encoder
//! emulator serving both rigs' nodes (`--rigs 2`), one plant link shared by both rigs' plant
//! states (IDs 0x010 and 0x011). Both balance on their own plant.

use bus::Frame;
use bus::sim::{SimBus, SimConfig};
use controller::node::{self, RunOptions};
use controller::telemetry::Recorder;
use emulator::{Rigs, TruthSource, serve};
use protocol::plant_link::PlantState;
use sim::rigs;
use std::collections::HashMap;
use std::time::Duration;

use tokio::sync::watch;

fn config(duration_s: f64) -> rig::Config {
    let mut c = rig::Config::default();
    c.scenario.duration_s = duration_s;
    c.apply_plant_defaults();
    c.sync_catalogue_timing().expect("timing");
    c.validate().expect("valid configuration");
    c
}

/// Three rigs, 5 s: each stops because the run ended, balanced (the true pendulum within 1° of
/// upright once settled), and met the deadline in every cycle. Their SYNCs go out together, so
/// every cycle carries the bus's worst case: rig 2's encoder frames wait behind rig 0's and
/// rig 1's TPDO1s, its command behind theirs.
#[test]
fn three_rigs_balance_on_one_bus() {
    let out = rigs::run(&config(5.0), 3, None).expect("three rigs run");
    assert_eq!(out.rigs.len(), 3);
    for r in &out.rigs {
        assert_eq!(r.stop, "requested", "rig {}: {r:?}", r.rig);
        assert!(!r.fault);
        assert!(r.cycles >= 500, "rig {}: {} cycles", r.rig, r.cycles);
        assert!(r.timing.deadline_met(), "rig {}: {:?}", r.rig, r.timing);
        assert!(r.summary.samples > 400, "rig {}: {:?}", r.rig, r.summary);
        assert!(
            r.summary.max_abs_angle_deg < 1.0,
            "rig {}: {:?}",
            r.rig,
            r.summary
        );
    }
    let ids: Vec<u16> = out.rigs.iter().map(|r| r.sync_id).collect();
    assert_eq!(ids, [0x080, 0x07F, 0x07E]);
    // Each rig's command on its drive's RPDO1 (drive node 1, 4, 7).
    for command in [0x201u32, 0x204, 0x207] {
        assert!(
            out.control_frames
                .iter()
                .any(|r| Frame::raw_id(&r.frame) == command),
            "no command on {command:03X}"
        );
    }
    // Arbitration in rig order within a band (latencies from each rig's own SYNC; the SYNCs
    // themselves go in the other order, 0x07E first): rig 2's encoders and command come last.
    let encoder = |k: usize| out.rigs[k].timing.encoder_us.unwrap();
    let command = |k: usize| out.rigs[k].timing.command_us.unwrap();
    assert!(encoder(0) < encoder(1) && encoder(1) < encoder(2));
    assert!(command(0) < command(1) && command(1) < command(2));

    assert_tight_analysis(&out);
}

/// The response-time analysis for the frames as sent bounds every class's simulated worst case
/// (from the SYNC grid point) and is within 10 % of it, the bus shown idle at the critical
/// instants; the a-priori bound (worst-case stuffing, blocking) is above both.
fn assert_tight_analysis(out: &rigs::RigsOutcome) {
    assert!(
        out.analysis_from_idle,
        "the bus not shown idle at the cycle's start"
    );
    let classes: Vec<_> = out.analysis.iter().map(|c| c.class).collect();
    assert_eq!(classes, rigs::Class::REPORTED);
    for c in &out.analysis {
        let (bound, simulated) = (c.predicted_us.unwrap(), c.simulated_us.unwrap());
        assert!(bound >= simulated, "{c:?}");
        assert!(c.pessimism().unwrap() < 0.10, "{c:?}");
        assert!(c.a_priori_us.unwrap() >= bound, "{c:?}");
    }
}

/// Fifteen rigs, 3 s: the heartbeats spread over their period (rig k's in cycle k, 1 ms
/// before its SYNC) never hold a node's loop frames in its FIFO, every rig balances, and the
/// analysis is within 10 % above the simulation (with the 4·N heartbeats at one instant the
/// simulation went up to 8.6 ms over a SYNC bound of 1.1 ms).
#[test]
fn fifteen_rigs_keep_the_bound() {
    let out = rigs::run(&config(3.0), 15, None).expect("15 rigs run");
    for r in &out.rigs {
        assert_eq!(r.stop, "requested", "rig {}: {r:?}", r.rig);
        assert!(r.timing.deadline_met(), "rig {}: {:?}", r.rig, r.timing);
    }
    assert_tight_analysis(&out);
}

/// Heartbeat phases: rig k beats in cycle k of the rigs' 1 s period, 1 ms before that cycle's
/// SYNC grid point at (j + ½)·Ts: 14 ms, 24 ms, …; rig 100 would share rig 0's cycle.
#[test]
fn rigs_take_turns_for_their_heartbeats() {
    let base = config(1.0);
    let phase = |k| {
        rigs::rig_config(&base, k)
            .unwrap()
            .catalogue
            .heartbeat
            .phase_ms
    };
    assert_eq!(phase(0), Some(14));
    assert_eq!(phase(1), Some(24));
    assert_eq!(phase(30), Some(314));
    let c = rigs::rig_config(&base, 2).unwrap();
    assert_eq!(c.catalogue.heartbeat.period_ms, 1000);
    assert_eq!(c.timing.heartbeat_period_ms, 1000);
    assert_eq!(rigs::heartbeat_phase_ms(&c.catalogue, 100), Some(14));
}

#[test]
fn too_many_rigs_is_a_clear_error() {
    let error = rigs::run(&config(1.0), 32, None).unwrap_err().to_string();
    assert!(error.contains("--rigs 32: expected 1..=31"), "{error}");
}

/// Thirty-one rigs (every rig block the node IDs allow) on CAN FD with a 5 Mbit/s data phase,
/// 2 s: every frame on the wire is an FD frame with BRS, every rig meets its deadline in every
/// cycle and balances. On classical CAN at 1 Mbit/s the largest N is 18.
#[test]
fn thirty_one_rigs_meet_the_deadline_on_can_fd() {
    let out = rigs::run(&config(2.0), 31, Some(5_000_000)).expect("31 rigs run");
    assert_eq!(out.rigs.len(), 31);
    for r in &out.rigs {
        assert_eq!(r.stop, "requested", "rig {}: {r:?}", r.rig);
        assert!(r.timing.deadline_met(), "rig {}: {:?}", r.rig, r.timing);
        assert!(
            r.summary.max_abs_angle_deg < 1.0,
            "rig {}: {:?}",
            r.rig,
            r.summary
        );
    }
    assert!(
        out.control_frames
            .iter()
            .filter(|r| !r.frame.is_remote())
            .all(|r| r.frame.is_fd() && r.frame.brs()),
        "a classic frame on the FD bus"
    );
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
