//! The loop at the floor: the controller's reaction (the receive timestamp of a cycle's last
//! encoder frame to its command on the bus) and its SYNC timing, against a minimal loop on a
//! blocking raw socket doing the same decode, multiply and encode (`floor-loop`), alternating
//! in one run on the same emulators. Then the loop's own real-time scheduling
//! (`controller run --realtime`) against none, each beside a CPU hog per CPU. A benchmark: it
//! prints the figures and judges only that each loop ran; the ratios move with the host's load.

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use vcan_tests::candump::Log;
use vcan_tests::canopen::{DriveStatus, SYNC};
use vcan_tests::env::{program, tool};
use vcan_tests::process::run_ok;
use vcan_tests::rig::{self, CONTROLLER, Rig, RigSpec};

use crate::util::quantiles;

/// How long each loop runs per round.
const RUN: Duration = Duration::from_secs(15);
const ROUNDS: usize = 2;

/// The loops measured, by name.
const CONTROLLER_LOOP: &str = "controller";
const FLOOR_LOOP: &str = "floor-loop";
const LOADED: &str = "controller, normal scheduling, CPU hogs";
const LOADED_REALTIME: &str = "controller --realtime 20, CPU hogs";

/// A busy process per CPU at normal scheduling: a loaded host, where the loop's scheduling
/// class decides when it runs. Killed when dropped.
struct Hogs(Vec<Child>);

impl Hogs {
    fn start() -> Hogs {
        let cpus = std::thread::available_parallelism().map_or(2, |n| n.get());
        Hogs(
            (0..cpus)
                .map(|_| {
                    Command::new(tool("yes"))
                        .stdout(Stdio::null())
                        .spawn()
                        .expect("start `yes`")
                })
                .collect(),
        )
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        for hog in &mut self.0 {
            let _ = hog.kill();
            let _ = hog.wait();
        }
    }
}

/// Start a controller with `start`, wait for its drive to be enabled, let it run [`RUN`] and
/// stop it: the window it balanced in.
fn controller_window(rig: &mut Rig, start: impl FnOnce(&mut Rig)) -> (Duration, Duration) {
    let nodes = rig.spec.nodes;
    let started = rig::wall_now();
    start(rig);
    // This start's enabling (the log still holds the earlier ones').
    let enabled_since = |log: &Log| {
        log.with_id(nodes.drive_tpdo1())
            .filter(|r| r.time > started)
            .find(|r| DriveStatus::decode(r).is_some_and(|s| s.operation_enabled()))
            .map(|r| r.time)
    };
    let log = rig.wait_for(rig::BOOT_TIMEOUT, "operation enabled", |log| {
        enabled_since(log).is_some()
    });
    let from = enabled_since(&log).expect("operation enabled");
    // A benchmark: a controller that safe-stops in a guest stall ends its window early, and
    // the cycles it ran still count.
    rig.hold(RUN, &[]);
    let to = rig::wall_now();
    let controller = rig.proc(CONTROLLER);
    controller.stop(Duration::from_secs(10));
    for line in controller.stderr_text().lines() {
        if line.contains("real-time") || line.starts_with("controller: stopped") {
            eprintln!("[reaction]   {line}");
        }
    }
    (from, to)
}

/// A fresh plant, upright: the pendulum fell when the last loop stopped.
fn restart_emulators(rig: &mut Rig) {
    rig.start_drive();
    rig.start_encoders();
    std::thread::sleep(Duration::from_millis(500));
}

/// Per-cycle figures of one window of the log, µs.
#[derive(Debug, Default)]
struct Figures {
    reaction: Vec<f64>,
    sync_error: Vec<f64>,
}

/// Cycles in `[from, to)`: the reaction from the later of the two encoder frames after each
/// SYNC to the first command after it (before the next SYNC), and each SYNC interval's
/// distance from the period.
fn figures(log: &Log, nodes: &vcan_tests::canopen::Nodes, from: Duration, to: Duration) -> Figures {
    let window: Vec<_> = log
        .records
        .iter()
        .filter(|r| r.time >= from && r.time < to)
        .collect();
    let syncs: Vec<usize> = (0..window.len())
        .filter(|&i| window[i].id as u16 == SYNC)
        .collect();
    let mut out = Figures::default();
    let ts = 10_000.0;
    for pair in syncs.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        // In f64: a frame stamped before the one logged ahead of it must not panic.
        let us = |later: Duration, earlier: Duration| {
            (later.as_secs_f64() - earlier.as_secs_f64()) * 1e6
        };
        out.sync_error
            .push((us(window[b].time, window[a].time) - ts).abs());
        let cycle = &window[a + 1..b];
        let last_encoder = nodes
            .encoder_tpdos()
            .map(|id| cycle.iter().position(|r| r.id as u16 == id));
        let [Some(c), Some(p)] = last_encoder else {
            continue;
        };
        let last = c.max(p);
        if let Some(command) = cycle[last..]
            .iter()
            .find(|r| r.id as u16 == nodes.drive_rpdo1())
        {
            out.reaction.push(us(command.time, cycle[last].time));
        }
    }
    out
}

vcan_test!(
    the_controllers_reaction_against_a_minimal_blocking_loop,
    |dir| {
        let mut rig = Rig::new(dir, RigSpec::default());
        rig.start_drive();
        rig.start_encoders();
        let nodes = rig.spec.nodes;
        // (loop, round, window, whether it must have run the whole window)
        let mut windows = Vec::new();
        for round in 0..ROUNDS {
            if round > 0 {
                restart_emulators(&mut rig);
            }
            let (from, to) = controller_window(&mut rig, Rig::start_controller);
            windows.push((CONTROLLER_LOOP, round, from, to, true));

            std::thread::sleep(Duration::from_millis(500));
            let mut floor = program("floor-loop");
            floor.args(["--iface", &rig.spec.control, "--seconds"]);
            floor.arg(RUN.as_secs_f64().to_string());
            let from = rig::wall_now() + Duration::from_millis(500);
            let out = run_ok(floor, RUN + Duration::from_secs(30));
            let to = rig::wall_now();
            eprintln!("[reaction] round {round}: {}", out.trim());
            windows.push((FLOOR_LOOP, round, from, to, true));
        }
        // The loop's own real-time scheduling against none, on a loaded host. Without it the
        // loop may safe-stop: its cycles until then count, and nothing is judged.
        for (name, args) in [
            (LOADED, &[][..]),
            (LOADED_REALTIME, &["--realtime", "20"][..]),
        ] {
            restart_emulators(&mut rig);
            let hogs = Hogs::start();
            let (from, to) =
                controller_window(&mut rig, |rig| rig.start_controller_unprioritised(args));
            drop(hogs);
            windows.push((name, 0, from, to, name == LOADED_REALTIME));
        }
        let recording = rig.stop();
        let mut by_loop: std::collections::BTreeMap<&str, Figures> = Default::default();
        for (name, round, from, to, must_run) in windows {
            let f = figures(&recording.control, &nodes, from, to);
            eprintln!(
                "[reaction] round {round} {name}: {} cycles with a reaction, {} SYNC intervals",
                f.reaction.len(),
                f.sync_error.len()
            );
            assert!(
                !must_run || f.reaction.len() > 100,
                "{name} round {round}: only {} cycles measured",
                f.reaction.len()
            );
            let all = by_loop.entry(name).or_default();
            all.reaction.extend(f.reaction);
            all.sync_error.extend(f.sync_error);
        }
        let mut rows = std::collections::BTreeMap::new();
        for (name, f) in &mut by_loop {
            if f.reaction.is_empty() {
                eprintln!("[reaction] {name}: no cycle measured");
                continue;
            }
            let reaction = quantiles(&mut f.reaction);
            let sync = quantiles(&mut f.sync_error);
            eprintln!(
                "[reaction] {name}: reaction p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; \
                 SYNC interval error p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
                reaction.0, reaction.1, reaction.2, sync.0, sync.1, sync.2
            );
            rows.insert(*name, reaction);
        }
        for (over, under) in [(CONTROLLER_LOOP, FLOOR_LOOP), (LOADED, LOADED_REALTIME)] {
            if let (Some(a), Some(b)) = (rows.get(over), rows.get(under)) {
                eprintln!(
                    "[reaction] {over} / {under}: p50 {:.2}×, p99 {:.2}×",
                    a.0 / b.0,
                    a.1 / b.1
                );
            }
        }
    }
);
