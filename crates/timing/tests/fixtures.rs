//! The analyser on hand-made candump logs (tests/fixtures/), against answers worked by hand.
//!
//! The cycle fixtures share one timetable (Ts = 10 ms, SYNC at 1700000000.000000 + k·Ts with
//! counter k + 1; drive TPDO1 0x181 after 150 µs, TPDO2 0x281 after 270 µs, encoders 0x182 after
//! 400 µs and 0x183 after 520 µs, the command 0x201 after 900 µs) and a heartbeat 12 ms after
//! the last SYNC, so every cycle is closed; each fixture changes one thing.

use timing::cycle::{CycleReport, StreamReport};
use timing::{AnalysisConfig, Analyzer, TimeFormat, TimingReport};

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn analyse_with(name: &str, config: AnalysisConfig) -> TimingReport {
    let mut analyzer = Analyzer::new(config);
    analyzer.push_bytes(&fixture(name));
    analyzer.finish()
}

fn analyse(name: &str) -> TimingReport {
    analyse_with(name, AnalysisConfig::default())
}

fn cycle(report: &TimingReport) -> &CycleReport {
    &report.cycle.as_ref().expect("a control cycle").figures
}

fn stream(cycle: &CycleReport, id: u32) -> &StreamReport {
    cycle
        .streams
        .iter()
        .find(|s| s.id == id)
        .expect("a tracked stream")
}

fn latency_max(cycle: &CycleReport, id: u32) -> f64 {
    stream(cycle, id).latency_us.expect("latencies").max
}

#[test]
fn every_log_form() {
    let r = analyse("log_forms.log");
    assert_eq!(r.input.lines, 17);
    assert_eq!(r.input.frames, 13);
    assert_eq!((r.input.blank, r.input.annotations), (1, 1));
    assert_eq!(r.input.malformed, 1);
    let bad = &r.input.malformed_examples[0];
    assert_eq!((bad.line, bad.reason.as_str()), (15, "bad identifier"));
    assert_eq!(r.input.capture_loss.events, 1);
    assert_eq!(r.input.capture_loss.frames_dropped, 3);
    assert_eq!(r.input.capture_loss.examples[0].line, 13);

    let can0 = r.interfaces.iter().find(|i| i.name == "can0").unwrap();
    let vcan1 = r.interfaces.iter().find(|i| i.name == "vcan1").unwrap();
    assert_eq!((can0.frames, can0.error_frames, can0.fd_frames), (11, 1, 0));
    assert_eq!((vcan1.frames, vcan1.fd_frames), (2, 2));
    let kind = |iface: &timing::report::IfaceReport, id: u32, extended: bool, kind: &str| {
        iface
            .ids
            .iter()
            .find(|s| s.id == id && s.extended == extended && s.kind == kind)
            .map(|s| s.count)
    };
    assert_eq!(kind(can0, 0x123, false, "remote"), Some(2));
    assert_eq!(kind(can0, 0x1234_5678, true, "data"), Some(1));
    assert_eq!(kind(can0, 0x1FFF_FFFF, true, "data"), Some(1));
    assert_eq!(kind(can0, 0x4, true, "error"), Some(1));
    assert_eq!(kind(can0, 0x080, false, "data"), Some(2));
    assert_eq!(kind(vcan1, 0x123, false, "fd"), Some(2));
    let fd = vcan1.ids.iter().find(|s| s.id == 0x123).unwrap();
    assert_eq!((fd.min_len, fd.max_len, fd.bytes), (0, 12, 12));
    // Nine-digit fraction: 1700000000.000400123 (to the nanosecond in the parser's tests; an
    // f64 of epoch seconds resolves about 0.2 µs).
    let ext = can0.ids.iter().find(|s| s.id == 0x1234_5678).unwrap();
    assert!((ext.first_s - 1_700_000_000.0).abs() < 1e-3);
    // The remote frames' requested lengths: 0 and 5; no payload bytes.
    let remote = can0.ids.iter().find(|s| s.kind == "remote").unwrap();
    assert_eq!((remote.min_len, remote.max_len, remote.bytes), (0, 5, 0));
}

#[test]
fn every_text_form() {
    let r = analyse("text_forms.txt");
    assert_eq!(r.input.frames, 13);
    assert_eq!(r.input.annotations, 1, "the tab-indented error explanation");
    assert_eq!(r.input.malformed, 1);
    assert_eq!(r.input.malformed_examples[0].line, 14);
    assert_eq!(r.input.malformed_examples[0].reason, "bad data");
    let can0 = r.interfaces.iter().find(|i| i.name == "can0").unwrap();
    let vcan1 = r.interfaces.iter().find(|i| i.name == "vcan1").unwrap();
    assert_eq!((vcan1.frames, vcan1.fd_frames), (3, 3));
    let fd = vcan1.ids.iter().find(|s| s.id == 0x123).unwrap();
    assert_eq!((fd.min_len, fd.max_len), (2, 64));
    assert_eq!(can0.error_frames, 1);
    // SYNC at .000000, at 1700000000.001100 (the -tA date form) and .001300 (colour codes).
    let sync = can0.ids.iter().find(|s| s.id == 0x080).unwrap();
    assert_eq!(sync.count, 3);
    assert!((sync.last_s - 1_700_000_000.001_3).abs() < 1e-6);
    let remote = can0.ids.iter().find(|s| s.kind == "remote").unwrap();
    assert_eq!(remote.max_len, 5);
}

/// The same three cycles as a log, and as `candump -ta`, `-tz` and `-td` text: identical
/// latencies (exact, the offsets of the timetable) and cycle counts.
#[test]
fn text_forms_give_the_same_cycles() {
    for name in [
        "cycles.log",
        "text_absolute.txt",
        "text_zero.txt",
        "text_delta.txt",
    ] {
        let r = analyse(name);
        assert_eq!(r.input.malformed, 0, "{name}");
        let c = cycle(&r);
        assert_eq!(
            (c.syncs, c.lost_syncs, c.skipped_slots),
            (3, 0, 0),
            "{name}"
        );
        assert_eq!(c.jitter_us, Some(0.0), "{name}");
        for (id, latency) in [
            (0x181, 150.0),
            (0x281, 270.0),
            (0x182, 400.0),
            (0x183, 520.0),
        ] {
            let s = stream(c, id);
            assert_eq!(
                (s.cycles, s.received, s.missing),
                (3, 3, 0),
                "{name} {id:x}"
            );
            let l = s.latency_us.unwrap();
            assert_eq!((l.min, l.max), (latency, latency), "{name} {id:x}");
        }
        assert_eq!(latency_max(c, 0x201), 900.0, "{name}");
    }
    assert_eq!(analyse("text_delta.txt").input.timestamps, "delta");
    assert_eq!(analyse("text_zero.txt").input.timestamps, "absolute");
    // Forcing the wrong reading of the deltas breaks the timetable.
    let wrong = analyse_with(
        "text_delta.txt",
        AnalysisConfig {
            timestamps: TimeFormat::Absolute,
            ..AnalysisConfig::default()
        },
    );
    assert_ne!(latency_max(cycle(&wrong), 0x201), 900.0);
}

/// Counters 1, 2, 3, then 6, 7, 8 in slots 5..7: two SYNCs lost, two grid slots empty; the
/// SYNCs that came are on the grid (jitter 0); no frame is missing in any cycle that came.
#[test]
fn gap_in_the_sync_counter() {
    let r = analyse("sync_gap.log");
    let c = cycle(&r);
    assert_eq!((c.syncs, c.lost_syncs, c.skipped_slots), (6, 2, 2));
    assert_eq!(c.jitter_us, Some(0.0));
    let command = stream(c, 0x201);
    assert_eq!(
        (command.cycles, command.missing, command.gap_cycles),
        (6, 0, 0)
    );
    // Periods: four of 10 ms and one of 30 ms across the gap; mean 14 ms.
    let period = c.period_us.unwrap();
    assert_eq!(
        (period.count, period.min, period.max),
        (5, 10_000.0, 30_000.0)
    );
    assert!((period.mean - 14_000.0).abs() < 1e-6);
}

/// The command of cycle 3 comes after 2.5 ms: max 2500 µs, mean (4·900 + 2500)/5 = 1220 µs, and
/// the worst case is listed with its SYNC counter.
#[test]
fn late_command() {
    let r = analyse_with(
        "late_command.log",
        AnalysisConfig {
            latency_limit: Some(std::time::Duration::from_millis(2)),
            ..AnalysisConfig::default()
        },
    );
    let c = cycle(&r);
    let command = stream(c, 0x201);
    let l = command.latency_us.unwrap();
    assert_eq!((l.count, l.min, l.max), (5, 900.0, 2500.0));
    assert!((l.mean - 1220.0).abs() < 1e-9);
    assert_eq!(command.over_limit, Some(1));
    assert_eq!(command.worst[0].counter, Some(3));
    // Seconds since the epoch as f64 resolve to about 0.2 µs.
    assert!((command.worst[0].sync_s - 1_700_000_000.02).abs() < 1e-6);
    assert_eq!(command.missing, 0);
    // The command's period shows the late one: 10 + 1.6 ms, then 10 − 1.6 ms.
    let vcan0 = &r.interfaces[0];
    let period = vcan0
        .ids
        .iter()
        .find(|s| s.id == 0x201)
        .unwrap()
        .period_us
        .unwrap();
    assert_eq!((period.min, period.max), (8_400.0, 11_600.0));
}

/// 0x183 is silent in the cycle of counter 2: one deadline miss out of four cycles.
#[test]
fn missing_encoder_frame() {
    let r = analyse("missing_encoder.log");
    let c = cycle(&r);
    let encoder = stream(c, 0x183);
    assert_eq!(
        (encoder.cycles, encoder.received, encoder.missing),
        (4, 3, 1)
    );
    assert_eq!(encoder.missing_examples[0].counter, Some(2));
    assert_eq!(stream(c, 0x182).missing, 0);
    assert_eq!(stream(c, 0x201).missing, 0);
}

/// 0x183 of the cycle of counter 2, stamped 16 µs before SYNC 3, reached the log just after
/// it (two CPUs on vcan): analysed in timestamp order it is in its own cycle, and nothing is
/// missing or duplicated.
#[test]
fn frames_are_analysed_in_timestamp_order() {
    let r = analyse("reordered.log");
    assert_eq!(r.input.reordered, 1);
    let c = cycle(&r);
    let encoder = stream(c, 0x183);
    assert_eq!(
        (
            encoder.cycles,
            encoder.received,
            encoder.missing,
            encoder.duplicates
        ),
        (4, 4, 0, 0)
    );
    assert_eq!(analyse("missing_encoder.log").input.reordered, 0);
}

/// Two commands in the cycle of counter 1: one duplicate; the latency is the first one's.
#[test]
fn duplicate_commands() {
    let r = analyse("duplicate_command.log");
    let c = cycle(&r);
    let command = stream(c, 0x201);
    assert_eq!((command.duplicates, command.received), (1, 3));
    assert_eq!(command.latency_us.unwrap().max, 900.0);
    assert_eq!(
        r.interfaces[0]
            .ids
            .iter()
            .find(|s| s.id == 0x201)
            .unwrap()
            .count,
        4
    );
}

/// A DROPCOUNT line in the cycle of counter 2, where 0x183 is absent: capture loss is
/// reported, and the missing frame is not charged to the encoder.
#[test]
fn dropcount_is_capture_loss() {
    let r = analyse("dropcount.log");
    assert_eq!(r.input.capture_loss.events, 1);
    assert_eq!(r.input.capture_loss.frames_dropped, 1);
    assert_eq!(
        r.input.capture_loss.examples[0].iface.as_deref(),
        Some("vcan0")
    );
    assert_eq!(r.input.malformed, 0);
    let encoder = stream(cycle(&r), 0x183);
    assert_eq!((encoder.missing, encoder.gap_cycles), (0, 1));
    assert!(r.to_text().contains("CAPTURE LOSS: 1 frames dropped"));
}

/// `000#`, `7FF#` and `080#01` (bit counts worked in `load.rs`: none 47, 47, 55; worst case 55,
/// 55, 65; exact 53, 50, 59) over exactly one second at 1 Mbit/s.
#[test]
fn bus_load_of_hand_counted_frames() {
    let r = analyse("bits.log");
    let vcan0 = &r.interfaces[0];
    assert_eq!(vcan0.duration_s, 1.0);
    let bits: Vec<u64> = vcan0.load.iter().map(|m| m.bits).collect();
    assert_eq!(bits, [149, 175, 162]);
    let overall: Vec<f64> = vcan0.load.iter().map(|m| m.overall.unwrap()).collect();
    assert_eq!(overall, [149e-6, 175e-6, 162e-6]);
    let sync = vcan0.ids.iter().find(|s| s.id == 0x080).unwrap();
    assert_eq!(sync.load.exact, Some(59e-6));
    // At 125 kbit/s every bit takes 8 µs.
    let slow = analyse_with(
        "bits.log",
        AnalysisConfig {
            bitrate: 125_000,
            ..AnalysisConfig::default()
        },
    );
    assert!((slow.interfaces[0].load[2].overall.unwrap() - 162.0 * 8e-6).abs() < 1e-12);
}

/// Any chunking of the input gives the same report (lines straddle chunk boundaries).
#[test]
fn chunking_does_not_matter() {
    let bytes = fixture("late_command.log");
    let whole = analyse("late_command.log");
    for size in [1, 2, 7, 39, 64, 1000] {
        let mut analyzer = Analyzer::new(AnalysisConfig::default());
        for chunk in bytes.chunks(size) {
            analyzer.push_bytes(chunk);
        }
        let r = analyzer.finish();
        assert_eq!(r.input.lines, whole.input.lines, "chunks of {size}");
        assert_eq!(r.input.frames, whole.input.frames, "chunks of {size}");
        assert_eq!(latency_max(cycle(&r), 0x201), 2500.0, "chunks of {size}");
    }
}

/// The JSON form carries the same figures as the text.
#[test]
fn json_has_the_figures() {
    let r = analyse("late_command.log");
    let json: serde_json::Value = serde_json::to_value(&r).unwrap();
    assert_eq!(json["cycle"]["iface"], "vcan0");
    assert_eq!(json["cycle"]["syncs"], 5);
    let command = json["cycle"]["streams"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == 0x201)
        .unwrap();
    assert_eq!(command["role"], "command");
    assert_eq!(command["latency_us"]["max"], 2500.0);
    assert_eq!(json["interfaces"][0]["load"][2]["stuffing"], "exact");
    assert!(
        json["interfaces"][0]["response_times"]
            .as_array()
            .unwrap()
            .len()
            >= 6
    );
    let text = r.to_text();
    assert!(text.contains("2500.0"));
}

/// Only periodic traffic enters the response-time analysis: a burst of SDO responses at boot
/// (five frames 250 µs apart within a 1 s log) does not, the SYNC does. Its bound, by hand:
/// C = (34 + 8 + 13 + ⌊41/4⌋) · 1 µs = 65 µs; no other analysed message, so B = 0 and no
/// interference. The SYNCs end exactly on their 10 ms grid, but their counters take 0 to 2
/// stuff bits, so they start up to 2 µs apart against it: J = 2 µs; R = J + w + C = 67 µs.
#[test]
fn response_times_cover_periodic_traffic_only() {
    let mut log = String::new();
    for k in 0..5u64 {
        let t = 1_700_000_000_000_000 + 100 + k * 250;
        log += &format!(
            "({}.{:06}) vcan0 581#4317100064000000\n",
            t / 1_000_000,
            t % 1_000_000
        );
    }
    for k in 0..100u64 {
        let t = 1_700_000_000_002_000 + k * 10_000;
        log += &format!(
            "({}.{:06}) vcan0 080#{:02X}\n",
            t / 1_000_000,
            t % 1_000_000,
            k + 1
        );
    }
    let mut analyzer = Analyzer::new(AnalysisConfig::default());
    analyzer.push_bytes(log.as_bytes());
    let r = analyzer.finish();
    let rows = &r.interfaces[0].response_times;
    assert_eq!(rows.len(), 1, "{rows:?}");
    let sync = &rows[0];
    assert_eq!(
        (sync.id, sync.period_us, sync.jitter_us),
        (0x080, 10_000.0, 2.0)
    );
    assert_eq!(sync.bound.transmission_us, 65.0);
    assert_eq!(sync.bound.blocking_us, 0.0);
    assert_eq!(sync.bound.response_us, Some(67.0));
    assert!(sync.bound.schedulable);
    assert_eq!(sync.measured_within_bound, Some(true));
}

/// A heartbeat held up by frames outside the periodic set: 0x701 every 100 ms on an idle bus,
/// except once, when it comes right behind ten SDO responses and ends 1.28 ms later than on
/// its grid. The SDO burst is not periodic, so the analysis does not know of it: the
/// heartbeat's bound (SYNC's interference, its own transmission, no release jitter seen) is
/// far below the measured worst case — a finding, in the text and in the JSON, while the
/// bound's own verdict stays "within the deadline".
#[test]
fn a_bound_below_the_measured_worst_case_is_a_finding() {
    let base = 1_700_000_000_000_000u64;
    let mut frames: Vec<(u64, String)> = Vec::new();
    for k in 0..100u64 {
        frames.push((base + 2_000 + k * 10_000, "080#".to_owned()));
    }
    for k in 0..10u64 {
        let slot = base + k * 100_000;
        if k == 5 {
            for j in 1..=10 {
                frames.push((slot + 130 * j, "581#4317100064000000".to_owned()));
            }
            frames.push((slot + 1_340, "701#05".to_owned()));
        } else {
            frames.push((slot + 60, "701#05".to_owned()));
        }
    }
    frames.sort();
    let log: String = frames
        .iter()
        .map(|(t, f)| format!("({}.{:06}) vcan0 {f}\n", t / 1_000_000, t % 1_000_000))
        .collect();
    let mut analyzer = Analyzer::new(AnalysisConfig::default());
    analyzer.push_bytes(log.as_bytes());
    let r = analyzer.finish();
    let iface = &r.interfaces[0];
    let heartbeat = iface
        .response_times
        .iter()
        .find(|row| row.id == 0x701)
        .unwrap();
    assert_eq!(heartbeat.measured_basis, "grid");
    assert_eq!(heartbeat.jitter_us, 0.0);
    let bound = heartbeat.bound.response_us.unwrap();
    let measured = heartbeat.measured_us.unwrap();
    assert!(bound < 200.0, "{heartbeat:?}");
    // Its end 1280 µs late, plus its own transmission from the earliest start.
    assert!((1_320.0..1_340.0).contains(&measured), "{heartbeat:?}");
    assert!(heartbeat.within_deadline);
    assert_eq!(heartbeat.measured_within_bound, Some(false));
    let sync = iface
        .response_times
        .iter()
        .find(|row| row.id == 0x080)
        .unwrap();
    assert_eq!(sync.measured_within_bound, Some(true));
    assert_eq!(iface.findings.len(), 1, "{:?}", iface.findings);
    assert!(iface.findings[0].starts_with("701: measured worst case"));
    let text = r.to_text();
    assert!(text.contains("EXCEEDED"), "{text}");
    assert!(text.contains("FINDING: 701: measured worst case"), "{text}");
    let json: serde_json::Value = serde_json::to_value(&r).unwrap();
    assert_eq!(
        json["interfaces"][0]["findings"].as_array().unwrap().len(),
        1
    );
}
