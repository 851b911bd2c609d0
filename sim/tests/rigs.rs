//! Several rigs on one simulated bus (`controller sim --rigs N`): every rig balances on its own
//! node IDs and COB-IDs, and every cycle of every rig meets its deadline.

use bus::Frame;
use sim::rigs;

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

    // The response-time analysis bounds every class's simulated worst case (from the SYNC
    // grid point), pessimistic by the worst-case stuff bits and one blocking frame.
    let classes: Vec<_> = out.analysis.iter().map(|c| c.class).collect();
    assert_eq!(classes, rigs::Class::REPORTED);
    for c in &out.analysis {
        let (bound, simulated) = (c.predicted_us.unwrap(), c.simulated_us.unwrap());
        assert!(bound >= simulated, "{c:?}");
        if c.class != rigs::Class::Sync {
            assert!(c.pessimism().unwrap() < 0.25, "{c:?}");
        }
    }
}

#[test]
fn too_many_rigs_is_a_clear_error() {
    let error = rigs::run(&config(1.0), 32, None).unwrap_err().to_string();
    assert!(error.contains("--rigs 32: expected 1..=31"), "{error}");
}

/// Thirty-one rigs (every rig block the node IDs allow) on CAN FD with a 5 Mbit/s data phase,
/// 2 s: every frame on the wire is an FD frame with BRS, every rig meets its deadline in every
/// cycle and balances. On classical CAN at 1 Mbit/s the largest N is 17.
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
