//! The decoder on a hand-written log of a drive that faults while it is enabled, in every form
//! candump writes or people paste, and on bad input.

use decode::{Change, Changes, Decoder, Event, Options, Time, change_text};

fn fixture(name: &str) -> String {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The `-l` record `(t) iface ID#DATA` as its time, interface, identifier and data bytes.
fn fields(line: &str) -> Option<(&str, &str, &str, Vec<String>)> {
    let (time, rest) = line.strip_prefix('(')?.split_once(") ")?;
    let (iface, frame) = rest.split_once(' ')?;
    let (id, data) = frame.split_once('#')?;
    let bytes = (0..data.len() / 2)
        .map(|i| data[2 * i..2 * i + 2].to_owned())
        .collect();
    Some((time, iface, id, bytes))
}

/// Rewrite every record of a `-l` log with `form`; other lines stay as they are.
fn derive(log: &str, form: impl Fn(usize, &str, &str, &str, &[String]) -> String) -> String {
    log.lines()
        .enumerate()
        .map(|(n, line)| match fields(line) {
            Some((time, iface, id, bytes)) => form(n + 1, time, iface, id, &bytes),
            None => line.to_owned(),
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

fn console(iface: &str, id: &str, bytes: &[String]) -> String {
    format!("  {iface}  {id}   [{}]  {}", bytes.len(), bytes.join(" "))
}

/// Every form of the fixture: name, text, whether it has timestamps.
fn forms() -> Vec<(&'static str, String, bool)> {
    let log = fixture("enable_fault.log");
    vec![
        ("log", log.clone(), true),
        (
            "console -ta",
            derive(&log, |_, t, i, id, b| {
                format!(" ({t}){}", console(i, id, b))
            }),
            true,
        ),
        (
            "console",
            derive(&log, |_, _, i, id, b| console(i, id, b)),
            false,
        ),
        (
            "console -x",
            derive(&log, |_, _, i, id, b| {
                format!("  {i}  RX - -  {id}   [{}]  {}", b.len(), b.join(" "))
            }),
            false,
        ),
        (
            "line-numbered log",
            derive(&log, |n, t, i, id, b| {
                format!("{n} ({t}) {i} {id}#{}", b.concat())
            }),
            true,
        ),
        (
            "line-numbered console with elisions",
            derive(&log, |n, _, i, id, b| {
                let line = format!("{n}: {}", console(i, id, b));
                if n == 9 { format!("...\n{line}") } else { line }
            }),
            false,
        ),
    ]
}

fn decode_all(text: &str, chunk: usize) -> (Vec<Event>, decode::Stats) {
    let mut decoder = Decoder::new(Options::default());
    let mut events = Vec::new();
    for piece in text.as_bytes().chunks(chunk) {
        decoder.push_bytes(piece, |e| events.push(e.clone()));
    }
    let stats = decoder.finish(|e| events.push(e.clone())).clone();
    (events, stats)
}

fn changes_of(events: &[Event]) -> Vec<Change> {
    let mut changes = Changes::default();
    let mut out = Vec::new();
    for e in events {
        changes.observe(e, |c| out.push(c));
    }
    out
}

const EXPECTED: [&str; 16] = [
    "node 1: NMT boot-up",
    "node 2: NMT boot-up",
    "node 3: NMT boot-up",
    "node 1: mode of operation cyclic synchronous velocity (9)",
    "node 1: NMT boot-up → operational",
    "node 1: CiA 402 switch on disabled",
    "node 1: CiA 402 switch on disabled → ready to switch on",
    "node 1: CiA 402 ready to switch on → switched on",
    "node 1: fault: EMCY over-current (0x2310), error register 0x03 [generic, current]",
    "node 1: CiA 402 switched on → fault",
    "node 1: fault reset: controlword 0x0080",
    "node 1: errors cleared: EMCY 0x0000",
    "node 1: CiA 402 fault → switch on disabled",
    "node 1: CiA 402 switch on disabled → ready to switch on",
    "node 1: CiA 402 ready to switch on → switched on",
    "node 1: CiA 402 switched on → operation enabled",
];

/// Times of the changes, in µs after 1700000000 s.
const EXPECTED_US: [u64; 16] = [
    0, 1_000, 2_000, 10_500, 100_000, 110_150, 120_150, 130_150, 131_200, 140_150, 150_900,
    151_000, 160_150, 170_150, 180_150, 190_150,
];

#[test]
fn enable_fault_reset_enable_from_every_form() {
    for (name, text, timed) in forms() {
        for chunk in [7, 4096] {
            let (events, stats) = decode_all(&text, chunk);
            assert_eq!(stats.malformed, 0, "{name}: {:?}", stats.malformed_examples);
            assert_eq!(stats.frames, 36, "{name}");
            let changes = changes_of(&events);
            let texts: Vec<String> = changes
                .iter()
                .map(|c| format!("node {}: {}", c.node, change_text(&c.kind)))
                .collect();
            assert_eq!(texts, EXPECTED, "{name}");
            let times: Vec<Time> = changes.iter().map(|c| c.time).collect();
            let expected: Vec<Time> = if timed {
                EXPECTED_US
                    .iter()
                    .map(|us| Time::Absolute(1_700_000_000_000_000_000 + us * 1000))
                    .collect()
            } else {
                vec![Time::None; EXPECTED.len()]
            };
            assert_eq!(times, expected, "{name}");
        }
    }
}

#[test]
fn frames_in_words() {
    let (events, _) = decode_all(&fixture("enable_fault.log"), 4096);
    let mut text = Vec::new();
    for e in &events {
        decode::write_text(&mut text, e);
    }
    let text = String::from_utf8(text).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[3],
        "(1700000000.010000) can0  601  [8]  2F 60 60 00 09 00 00 00   node 1 SDO write 0x6060:00 Modes of operation = cyclic synchronous velocity (9)"
    );
    assert_eq!(
        lines[4],
        "(1700000000.010500) can0  581  [8]  60 60 60 00 00 00 00 00   node 1 SDO write 0x6060:00 Modes of operation: done"
    );
    assert_eq!(
        lines[5],
        "(1700000000.020000) can0  000  [2]  01 00                     NMT start → all nodes"
    );
    assert_eq!(
        lines[16],
        "(1700000000.131200) can0  081  [8]  10 23 03 00 00 00 00 00   node 1 EMCY over-current (0x2310), error register 0x03 [generic, current]"
    );
    assert_eq!(
        lines[34],
        "(1700000000.190150) can0  181  [6]  37 02 10 27 00 00         node 1 drive TPDO1: statusword 0x0237 (operation enabled), velocity actual 0.010000 m/s"
    );
    assert_eq!(
        lines[35],
        "(1700000000.190900) can0  201  [6]  0F 00 10 27 00 00         node 1 drive RPDO1: controlword 0x000f (enable operation), target 0.010000 m/s"
    );
    let mut json = Vec::new();
    decode::write_json(&mut json, &events[34]).unwrap();
    let value: serde_json::Value = serde_json::from_slice(&json).unwrap();
    assert_eq!(value["kind"], "drive-status");
    assert_eq!(value["state"], "operation enabled");
    assert_eq!(value["velocity_actual_m_per_s"], 0.01);
    assert_eq!(value["node"], 1);
    assert_eq!(value["line"], 36);
}

#[test]
fn node_filter() {
    let mut decoder = Decoder::new(Options {
        node: Some(2),
        ..Options::default()
    });
    let mut events = Vec::new();
    decoder.push_bytes(fixture("enable_fault.log").as_bytes(), |e| {
        events.push(e.clone())
    });
    let stats = decoder.finish(|e| events.push(e.clone()));
    // The boot-up of node 2, the NMT command to all nodes and the nine SYNCs.
    assert_eq!(stats.frames, 11);
    assert_eq!(stats.filtered, 25);
    assert!(events.iter().all(|e| e.node.is_none_or(|n| n == 2)));
}

#[test]
fn bad_input_is_counted_with_line_numbers() {
    let mut text = b"(1700000000.000000) can0 701#05\n".to_vec();
    // Binary garbage, a multi-megabyte line, then a mixed-form log.
    text.extend((0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8 | 0x80));
    text.push(b'\n');
    text.extend(std::iter::repeat_n(b'7', 5_000_000));
    text.extend_from_slice(
        b"\n  can0  702   [1]  05\n3 (1.000000) can0 703#05\nvcan0 123 nonsense\n",
    );
    for chunk in [1000, 64 * 1024] {
        let mut decoder = Decoder::new(Options::default());
        let mut nodes = Vec::new();
        for piece in text.chunks(chunk) {
            decoder.push_bytes(piece, |e| nodes.push(e.node));
        }
        let stats = decoder.finish(|e| nodes.push(e.node));
        assert_eq!(nodes, [Some(1), Some(2), Some(3)]);
        assert_eq!(stats.lines, 6);
        assert_eq!(stats.malformed, 3);
        let lines: Vec<u64> = stats.malformed_examples.iter().map(|m| m.line).collect();
        assert_eq!(lines, [2, 3, 6]);
        assert_eq!(
            stats.malformed_examples[1].reason,
            timing::ParseError::TooLong
        );
    }
}

proptest::proptest! {
    /// Any bytes, in any chunking: no panic, every line counted once.
    #[test]
    fn never_panics(data in proptest::collection::vec(proptest::num::u8::ANY, 0..2000), chunk in 1usize..300) {
        let mut decoder = Decoder::new(Options::default());
        let mut frames = 0u64;
        for piece in data.chunks(chunk) {
            decoder.push_bytes(piece, |_| frames += 1);
        }
        let stats = decoder.finish(|_| frames += 1);
        let newlines = data.iter().filter(|&&b| b == b'\n').count() as u64;
        let last = u64::from(!data.is_empty() && data.last() != Some(&b'\n'));
        proptest::prop_assert_eq!(stats.lines, newlines + last);
        proptest::prop_assert_eq!(stats.frames, frames);
        proptest::prop_assert!(stats.malformed_examples.len() <= decode::EXAMPLES);
    }

    /// Random SDO and PDO traffic decodes without panicking.
    #[test]
    fn random_canopen_frames(frames in proptest::collection::vec((0u16..0x800, proptest::collection::vec(proptest::num::u8::ANY, 0..=8)), 0..200)) {
        let mut text = String::new();
        for (id, data) in &frames {
            let hex: String = data.iter().map(|b| format!("{b:02X}")).collect();
            text += &format!("(1700000000.000000) can0 {id:03X}#{hex}\n");
        }
        let (events, stats) = decode_all(&text, 97);
        proptest::prop_assert_eq!(stats.malformed, 0);
        proptest::prop_assert_eq!(events.len(), frames.len());
        let mut out = Vec::new();
        for e in &events {
            decode::write_text(&mut out, e);
            decode::write_json(&mut out, e).unwrap();
        }
        changes_of(&events);
    }
}
