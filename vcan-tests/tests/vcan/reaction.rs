//! The loop at the floor: the controller's reaction (the receive timestamp of a cycle's last
//! encoder frame to its command on the bus) and its SYNC timing, against a minimal loop on a
//! blocking raw socket doing the same decode, multiply and encode (`floor-loop`), alternating
//! in one run on the same emulators. Then the loop's own real-time scheduling
//! (`controller run --realtime`) against none, each beside a CPU hog per CPU. For each loop it
//! also prints what the kernel counted for the process per cycle: CPU time and context switches
//! (a loop wakes once per switch). A benchmark: it prints the figures and judges only that each
//! loop ran; the ratios move with the host's load.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use vcan_tests::candump::Log;
use vcan_tests::canopen::{DriveStatus, SYNC};
use vcan_tests::env::{program, tool};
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

/// What the kernel counts for a process, summed over its threads: time on a CPU and context
/// switches (each wake-up from a blocking wait is one).
#[derive(Debug, Clone, Copy, Default)]
struct Usage {
    cpu: Duration,
    switches: u64,
}

impl Usage {
    /// From `/proc/PID/task/*/{schedstat,status}` (None: not readable, the process gone).
    fn of(pid: u32) -> Option<Usage> {
        let mut usage = Usage::default();
        for task in std::fs::read_dir(format!("/proc/{pid}/task")).ok()? {
            let path = task.ok()?.path();
            let schedstat = std::fs::read_to_string(path.join("schedstat")).ok()?;
            let ns: u64 = schedstat.split_whitespace().next()?.parse().ok()?;
            usage.cpu += Duration::from_nanos(ns);
            let status = std::fs::read_to_string(path.join("status")).ok()?;
            for line in status.lines() {
                if let Some(n) = line
                    .strip_prefix("voluntary_ctxt_switches:")
                    .or_else(|| line.strip_prefix("nonvoluntary_ctxt_switches:"))
                {
                    usage.switches += n.trim().parse::<u64>().ok()?;
                }
            }
        }
        Some(usage)
    }
}

/// A process's use between two samples, per cycle of the loop (period `ts`): (CPU µs,
/// switches).
fn per_cycle(
    ts: Duration,
    from: Option<(Usage, Instant)>,
    to: Option<(Usage, Instant)>,
) -> Option<(f64, f64)> {
    let ((a, t0), (b, t1)) = (from?, to?);
    let cycles = (t1 - t0).as_secs_f64() / ts.as_secs_f64();
    (cycles >= 100.0).then(|| {
        (
            (b.cpu.saturating_sub(a.cpu)).as_secs_f64() * 1e6 / cycles,
            b.switches.saturating_sub(a.switches) as f64 / cycles,
        )
    })
}

fn sample(pid: u32) -> Option<(Usage, Instant)> {
    Usage::of(pid).map(|u| (u, Instant::now()))
}

/// Start a controller with `start`, wait for its drive to be enabled, let it run [`RUN`] and
/// stop it: the window it balanced in, and its use of the CPU per cycle meanwhile.
fn controller_window(
    rig: &mut Rig,
    start: impl FnOnce(&mut Rig),
) -> (Duration, Duration, Option<(f64, f64)>) {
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
    let pid = rig.proc(CONTROLLER).pid();
    let first = sample(pid);
    // A benchmark: a controller that safe-stops in a guest stall ends its window early, and
    // the cycles it ran still count.
    rig.hold(RUN, &[]);
    let last = sample(pid);
    let to = rig::wall_now();
    let controller = rig.proc(CONTROLLER);
    controller.stop(Duration::from_secs(10));
    for line in controller.stderr_text().lines() {
        if line.contains("real-time")
            || line.starts_with("controller: stopped")
            || line.starts_with("controller: reaction")
        {
            eprintln!("[reaction]   {line}");
        }
    }
    (from, to, per_cycle(rig.timing().ts, first, last))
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
fn figures(
    log: &Log,
    nodes: &vcan_tests::canopen::Nodes,
    ts: Duration,
    from: Duration,
    to: Duration,
) -> Figures {
    let window: Vec<_> = log
        .records
        .iter()
        .filter(|r| r.time >= from && r.time < to)
        .collect();
    let syncs: Vec<usize> = (0..window.len())
        .filter(|&i| window[i].id as u16 == SYNC)
        .collect();
    let mut out = Figures::default();
    let ts = ts.as_secs_f64() * 1e6;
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

/// Run the floor loop to its end; its output, and its use of the CPU per cycle over all but
/// its first and last second.
fn floor_run(ts: Duration, mut floor: Command) -> (String, Option<(f64, f64)>) {
    let mut child = floor
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .expect("start floor-loop");
    std::thread::sleep(Duration::from_secs(1));
    let first = sample(child.id());
    std::thread::sleep(RUN - Duration::from_secs(2));
    let last = sample(child.id());
    let deadline = Instant::now() + Duration::from_secs(30);
    while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let output = child.wait_with_output().expect("floor-loop's output");
    assert!(
        output.status.success(),
        "floor-loop failed: {:?}",
        output.status
    );
    (
        String::from_utf8_lossy(&output.stdout).into_owned(),
        per_cycle(ts, first, last),
    )
}

vcan_test!(
    the_controllers_reaction_against_a_minimal_blocking_loop,
    |dir| {
        let mut rig = Rig::new(dir, RigSpec::default());
        rig.start_drive();
        rig.start_encoders();
        let nodes = rig.spec.nodes;
        let ts = rig.timing().ts;
        // (loop, round, window, whether it must have run the whole window)
        let mut windows = Vec::new();
        for round in 0..ROUNDS {
            if round > 0 {
                restart_emulators(&mut rig);
            }
            let (from, to, usage) = controller_window(&mut rig, Rig::start_controller);
            windows.push((CONTROLLER_LOOP, round, from, to, true, usage));

            std::thread::sleep(Duration::from_millis(500));
            let mut floor = program("floor-loop");
            floor.args(["--iface", &rig.spec.control, "--seconds"]);
            floor.arg(RUN.as_secs_f64().to_string());
            floor.args(["--period-ms", &ts.as_millis().to_string()]);
            let from = rig::wall_now() + Duration::from_millis(500);
            let (out, usage) = floor_run(ts, floor);
            let to = rig::wall_now();
            eprintln!("[reaction] round {round}: {}", out.trim());
            windows.push((FLOOR_LOOP, round, from, to, true, usage));
        }
        // The loop's own real-time scheduling against none, on a loaded host. Without it the
        // loop may safe-stop: its cycles until then count, and nothing is judged.
        for (name, args) in [
            (LOADED, &[][..]),
            (LOADED_REALTIME, &["--realtime", "20"][..]),
        ] {
            restart_emulators(&mut rig);
            let hogs = Hogs::start();
            let (from, to, usage) =
                controller_window(&mut rig, |rig| rig.start_controller_unprioritised(args));
            drop(hogs);
            windows.push((name, 0, from, to, name == LOADED_REALTIME, usage));
        }
        let recording = rig.stop();
        let mut by_loop: std::collections::BTreeMap<&str, Figures> = Default::default();
        for (name, round, from, to, must_run, usage) in windows {
            let f = figures(&recording.control, &nodes, ts, from, to);
            eprintln!(
                "[reaction] round {round} {name}: {} cycles with a reaction, {} SYNC intervals; \
                 per cycle: {}",
                f.reaction.len(),
                f.sync_error.len(),
                usage.map_or(
                    "CPU and context switches not readable".into(),
                    |(cpu, switches)| {
                        format!("CPU {cpu:.0} µs, {switches:.1} context switches")
                    }
                )
            );
            assert!(
                !must_run || f.reaction.len() as f64 > 0.1 * RUN.as_secs_f64() / ts.as_secs_f64(),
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
