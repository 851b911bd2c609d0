//! Parse + analyse a generated candump log next to socketcan's `dump::Reader` doing a bare parse
//! of the same file, in the same run; prints lines per second of both.
//!
//! `cargo bench -p timing --bench parse [-- LINES]` (default 1,000,000 lines).

use std::fs::File;
use std::hint::black_box;
use std::io::{BufWriter, Read, Write};
use std::path::PathBuf;
use std::time::Instant;

use timing::{AnalysisConfig, Analyzer};

/// A control loop as the rig runs it: SYNC, the drive's two TPDOs, the two encoder TPDOs and
/// the command every 10 ms, three heartbeats every 100 ms, microseconds of jitter.
fn generate(path: &PathBuf, lines: usize) -> std::io::Result<()> {
    let mut out = BufWriter::new(File::create(path)?);
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut jitter = move |max_us: u64| {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed % max_us
    };
    let start_us = 1_700_000_000_000_000u64;
    let mut written = 0;
    let mut cycle = 0u64;
    while written < lines {
        let sync_us = start_us + cycle * 10_000 + jitter(40);
        let counter = cycle % 240 + 1;
        let position = (cycle * 37) as u32;
        let mut frames = vec![
            (sync_us, format!("080#{counter:02X}")),
            (
                sync_us + 110 + jitter(30),
                format!("181#3706{:08X}", position.swap_bytes()),
            ),
            (
                sync_us + 250 + jitter(30),
                format!("281#{:08X}", position.wrapping_mul(3)),
            ),
            (
                sync_us + 380 + jitter(60),
                format!("182#{:08X}", position.wrapping_mul(7)),
            ),
            (
                sync_us + 470 + jitter(60),
                format!("183#{:08X}", position.wrapping_mul(11)),
            ),
            (
                sync_us + 900 + jitter(300),
                format!("201#0F00{:08X}", position.wrapping_mul(13)),
            ),
        ];
        if cycle % 10 == 5 {
            for node in 1..=3 {
                frames.push((sync_us + 2000 + node * 150, format!("70{node}#05")));
            }
        }
        for (t_us, frame) in frames {
            if written == lines {
                break;
            }
            writeln!(
                out,
                "({}.{:06}) vcan0 {frame}",
                t_us / 1_000_000,
                t_us % 1_000_000
            )?;
            written += 1;
        }
        cycle += 1;
    }
    out.flush()
}

fn analyse(path: &PathBuf) -> (u64, timing::TimingReport) {
    let mut file = File::open(path).expect("open the generated log");
    let mut analyzer = Analyzer::new(AnalysisConfig::default());
    let mut buffer = vec![0u8; 256 * 1024];
    loop {
        let n = file.read(&mut buffer).expect("read the generated log");
        if n == 0 {
            break;
        }
        analyzer.push_bytes(&buffer[..n]);
    }
    let report = analyzer.finish();
    (report.input.lines, report)
}

fn socketcan_bare(path: &PathBuf) -> u64 {
    let reader = socketcan::dump::Reader::from_file(path).expect("open the generated log");
    let mut records = 0;
    for record in reader {
        black_box(record.expect("socketcan parses the generated log"));
        records += 1;
    }
    records
}

/// CPU time of this thread, in s: steadier than wall time on a shared machine.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant Linux defines.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Best of `runs`: (wall s, CPU s, value).
fn best_of<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut best = f64::INFINITY;
    let mut best_cpu = f64::INFINITY;
    let mut last = None;
    for _ in 0..runs {
        let start = Instant::now();
        let cpu = thread_cpu_s();
        let value = f();
        best_cpu = best_cpu.min(thread_cpu_s() - cpu);
        best = best.min(start.elapsed().as_secs_f64());
        last = Some(value);
    }
    (best, best_cpu, last.expect("at least one run"))
}

fn main() {
    let lines: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let path = std::env::temp_dir().join(format!("timing-bench-{}.log", std::process::id()));
    generate(&path, lines).expect("write the generated log");
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);

    let runs = 5;
    let (ours_s, ours_cpu, (ours_lines, report)) = best_of(runs, || analyse(&path));
    let (theirs_s, theirs_cpu, theirs_lines) = best_of(runs, || socketcan_bare(&path));
    if std::env::var_os("TIMING_BENCH_DETAIL").is_some() {
        let text = std::fs::read(&path).expect("read the generated log");
        let per_line = |s: f64| s / lines as f64 * 1e9;
        let (_, split_cpu, n) = best_of(runs, || text.split(|&b| b == b'\n').count());
        black_box(n);
        let (_, parse_cpu, frames) = best_of(runs, || {
            let mut record = timing::Record::default();
            let mut frames = 0u64;
            for line in text.split(|&b| b == b'\n') {
                if let Ok(timing::Parsed::Frame) = timing::parse_into(line, &mut record) {
                    frames += u64::from(black_box(&record).frame.len);
                }
            }
            frames
        });
        black_box(frames);
        let mut all = Vec::new();
        for line in text.split(|&b| b == b'\n') {
            if let Ok(timing::Line::Frame(r)) = timing::parse_line(line) {
                all.push(r.frame);
            }
        }
        let counter = timing::load::BitCounter::new();
        let (_, bits_cpu, sum) = best_of(runs, || {
            all.iter()
                .map(|f| counter.bits(f).map_or(0, |b| b.nominal[2]))
                .sum::<u32>()
        });
        black_box(sum);
        println!(
            "detail (CPU ns per line): split {:.0}, split + parse {:.0}, bits {:.0}, full {:.0}",
            per_line(split_cpu),
            per_line(parse_cpu),
            per_line(bits_cpu),
            per_line(ours_cpu)
        );
    }
    let _ = std::fs::remove_file(&path);

    assert_eq!(ours_lines as usize, lines);
    assert_eq!(theirs_lines as usize, lines);
    assert_eq!(report.input.malformed, 0);
    println!("generated log: {lines} lines, {:.1} MB", bytes as f64 / 1e6);
    println!(
        "timing (parse + full analysis): wall {ours_s:.3} s, {:.2} M lines/s; CPU {ours_cpu:.3} s, {:.2} M lines/s",
        lines as f64 / ours_s / 1e6,
        lines as f64 / ours_cpu / 1e6
    );
    println!(
        "socketcan dump::Reader (bare parse): wall {theirs_s:.3} s, {:.2} M lines/s; CPU {theirs_cpu:.3} s, {:.2} M lines/s",
        lines as f64 / theirs_s / 1e6,
        lines as f64 / theirs_cpu / 1e6
    );
    println!(
        "ratio: wall {:.2}x, CPU {:.2}x (target >= 2x)",
        theirs_s / ours_s,
        theirs_cpu / ours_cpu
    );
    if let Some(cycle) = &report.cycle {
        let c = &cycle.figures;
        println!(
            "check: {} SYNCs, {} lost, command latency max {:?} us",
            c.syncs,
            c.lost_syncs,
            c.streams
                .iter()
                .find(|s| s.id == 0x201)
                .and_then(|s| s.latency_us.map(|l| l.max))
        );
    }
}
