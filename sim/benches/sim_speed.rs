//! Speed of `controller sim`: simulated seconds per wall-clock second and per CPU
//! second, for the default scenario (document 000: 10 s, +0.1 m step at 3 s) with the bus model
//! on.
//!
//! `cargo bench -p sim --bench sim_speed [-- RUNS [DURATION_S]]` (defaults: 5 runs of the
//! default 10 s). CPU time is the thread's own (`CLOCK_THREAD_CPUTIME_ID`): `controller sim`
//! runs every node on one current-thread runtime in the calling thread, so on a shared, loaded
//! machine the CPU figure is the stable one and the wall-clock figure the one a user sees.

use std::time::{Duration, Instant};

use controller::control::supervisor::StopCause;
use sim::{SimOptions, run};

/// CPU time this thread has used so far.
fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant the kernel knows.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

fn main() {
    // `cargo bench` passes `--bench`; take the plain numbers only.
    let numbers: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|arg| arg.parse().ok())
        .collect();
    let runs = numbers.first().map_or(5, |&n| (n as usize).max(1));
    let mut config = rig::Config::default();
    if let Some(&duration_s) = numbers.get(1) {
        config.scenario.duration_s = duration_s;
    }
    // The default scenario, then the same with the plant link publishing every tenth physics
    // step (the controller's telemetry is the same, bit for bit: `closed_loop.rs`), measured in
    // the same run so that the ratio holds on a loaded machine.
    let mut decimated = config.clone();
    decimated.drive.plant_state_every = 10;
    for (label, config) in [
        ("default scenario", &config),
        ("plant_state_every = 10", &decimated),
    ] {
        measure(label, config, runs);
    }
}

// Not inlined, so that a profiler can dump its counts at each call and split the two
// measurements.
#[inline(never)]
fn measure(label: &str, config: &rig::Config, runs: usize) {
    let options = SimOptions::default();
    let mut per_wall = Vec::with_capacity(runs);
    let mut per_cpu = Vec::with_capacity(runs);
    for i in 0..runs {
        let (wall, cpu) = (Instant::now(), thread_cpu_time());
        let outcome = run(config, &options).expect("the default scenario runs");
        let (wall, cpu) = (wall.elapsed(), thread_cpu_time() - cpu);
        assert!(
            matches!(outcome.stop, StopCause::Requested),
            "the default scenario must run to its end, stopped by {:?}",
            outcome.stop
        );
        let simulated = outcome.elapsed.as_secs_f64();
        let (w, c) = (
            simulated / wall.as_secs_f64(),
            simulated / cpu.as_secs_f64(),
        );
        println!(
            "{label}, run {}: {simulated:.3} s simulated ({} cycles, {} plant states, {} control \
             frames) in {:.1} ms wall, {:.1} ms CPU: {w:.0}x wall, {c:.0}x CPU",
            i + 1,
            outcome.cycles,
            outcome.truth.len(),
            outcome.control_frames.len(),
            wall.as_secs_f64() * 1e3,
            cpu.as_secs_f64() * 1e3,
        );
        per_wall.push(w);
        per_cpu.push(c);
    }
    let best = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
    println!(
        "controller sim, {label} ({} s, bus model on): median {:.0}x real time per \
         wall-clock second (best {:.0}x), median {:.0}x per CPU second (best {:.0}x), {runs} runs",
        config.scenario.duration_s,
        median(&mut per_wall.clone()),
        best(&per_wall),
        median(&mut per_cpu.clone()),
        best(&per_cpu),
    );
}
