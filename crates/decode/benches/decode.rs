//! Decode a generated 1 M-line candump log to /dev/null, next to a bare parse of the same text
//! in the same run; prints lines per second of both.
//!
//! `cargo bench -p decode --bench decode [-- LINES]` (default 1,000,000 lines).

use std::hint::black_box;
use std::io::Write;
use std::time::Instant;

use decode::{Decoder, Options};

/// The rig's control loop every 10 ms (SYNC, drive TPDO1 and TPDO2, both encoders, the
/// command) and three heartbeats every 100 ms.
fn generate(lines: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(lines * 40);
    let mut cycle = 0u64;
    let mut written = 0;
    while written < lines {
        let t_us = 1_700_000_000_000_000 + cycle * 10_000;
        let p = (cycle * 37) as u32;
        let mut frames = vec![
            (0, format!("080#{:02X}", cycle % 240 + 1)),
            (110, format!("181#3702{:08X}", p.swap_bytes())),
            (250, format!("281#{:08X}", p.wrapping_mul(3))),
            (380, format!("182#{:08X}", p.wrapping_mul(7))),
            (470, format!("183#{:08X}", p.wrapping_mul(11))),
            (900, format!("201#0F00{:08X}", p.wrapping_mul(13))),
        ];
        if cycle % 10 == 5 {
            for node in 1..=3u64 {
                frames.push((2000 + node * 150, format!("70{node}#05")));
            }
        }
        for (dt, frame) in frames {
            if written == lines {
                break;
            }
            let t = t_us + dt;
            let _ = writeln!(
                out,
                "({}.{:06}) vcan0 {frame}",
                t / 1_000_000,
                t % 1_000_000
            );
            written += 1;
        }
        cycle += 1;
    }
    out
}

fn best_of<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..runs {
        let start = Instant::now();
        let value = f();
        best = best.min(start.elapsed().as_secs_f64());
        last = Some(value);
    }
    (best, last.expect("at least one run"))
}

fn main() {
    let lines: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let text = generate(lines);
    let runs = 5;
    let (parse_s, frames) = best_of(runs, || {
        let mut record = timing::Record::default();
        let mut frames = 0u64;
        for line in text.split(|&b| b == b'\n') {
            if let Ok(timing::Parsed::Frame) = timing::parse_into(line, &mut record) {
                frames += u64::from(black_box(&record).frame.len > 0);
            }
        }
        frames
    });
    let (decode_s, (decoded, written)) = best_of(runs, || {
        let mut sink = std::fs::File::create("/dev/null").expect("open /dev/null");
        let mut decoder = Decoder::new(Options::default());
        let mut buffer = Vec::with_capacity(128 * 1024);
        let mut written = 0usize;
        for chunk in text.chunks(256 * 1024) {
            decoder.push_bytes(chunk, |event| {
                decode::write_text(&mut buffer, event);
                if buffer.len() >= 64 * 1024 {
                    written += buffer.len();
                    sink.write_all(&buffer).expect("write /dev/null");
                    buffer.clear();
                }
            });
        }
        let frames = decoder
            .finish(|event| decode::write_text(&mut buffer, event))
            .frames;
        written += buffer.len();
        sink.write_all(&buffer).expect("write /dev/null");
        (frames, written)
    });
    black_box(frames);
    assert_eq!(decoded as usize, lines);
    println!(
        "generated log: {lines} lines, {:.1} MB; decoded text {:.1} MB",
        text.len() as f64 / 1e6,
        written as f64 / 1e6
    );
    println!(
        "parse only: {parse_s:.3} s, {:.2} M lines/s",
        lines as f64 / parse_s / 1e6
    );
    println!(
        "decode to /dev/null: {decode_s:.3} s, {:.2} M lines/s",
        lines as f64 / decode_s / 1e6
    );
}
