//! Arbitrary bytes and arbitrary damage to a valid file end in a description or an error, never a panic.

use eds::Eds;
use proptest::prelude::*;

const FIXTURE: &[u8] = include_bytes!("fixtures/vendor-drive.eds");

fn lines() -> Vec<&'static [u8]> {
    FIXTURE.split(|&b| b == b'\n').collect()
}

/// Read `bytes` and check that an error names a line inside the text.
fn read(bytes: &[u8]) {
    match Eds::parse_bytes(bytes) {
        Ok(eds) => {
            for entry in eds.entries() {
                let _ = entry.value_for_node(127);
                let _ = entry.may_map_to_rpdo();
            }
            let _ = eds.warnings().iter().map(ToString::to_string).count();
        }
        Err(e) => {
            let line_count = bytes.iter().filter(|&&b| b == b'\n').count() + 1;
            if let Some(line) = e.line() {
                assert!(
                    (1..=line_count).contains(&line),
                    "{e} (of {line_count} lines)"
                );
                assert!(e.to_string().starts_with(&format!("line {line}: ")), "{e}");
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        read(&bytes);
    }

    #[test]
    fn arbitrary_ini_like_text(text in "([\\[\\]=;$+x0-9a-fA-FsubNODEID \t\r\n]|ParameterName|ObjectType|SubNumber|DataType|AccessType|DefaultValue|CompactSubObj){0,200}") {
        let _ = Eds::parse(&text);
    }

    #[test]
    fn truncation_at_any_byte(cut in 0..FIXTURE.len()) {
        read(&FIXTURE[..cut]);
    }

    #[test]
    fn byte_replaced(at in 0..FIXTURE.len(), byte in any::<u8>()) {
        let mut bytes = FIXTURE.to_vec();
        bytes[at] = byte;
        read(&bytes);
    }

    #[test]
    fn lines_deleted_or_duplicated(edits in proptest::collection::vec((0usize..400, any::<bool>()), 1..8)) {
        let mut lines = lines();
        for (at, duplicate) in edits {
            let at = at % lines.len();
            if duplicate {
                let line = lines[at];
                lines.insert(at, line);
            } else if lines.len() > 1 {
                lines.remove(at);
            }
        }
        read(&lines.join(&b'\n'));
    }
}

#[test]
fn every_single_line_deletion_reads_or_fails_cleanly() {
    let lines = lines();
    for skip in 0..lines.len() {
        let text: Vec<&[u8]> = lines
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != skip)
            .map(|(_, l)| *l)
            .collect();
        read(&text.join(&b'\n'));
    }
}
