//! `controller decode`: what every frame of a candump log means, in CANopen terms.
//!
//! Reads a log in any form candump writes or people paste (a file, `-` for standard input,
//! gzip-compressed or not), streams it through [`decode::Decoder`] and prints one line (or one
//! JSON object) per frame, or with `--changes` only what changed per node. The counts of what
//! was not a frame go to standard error, with the first malformed lines by number.

use std::io::{self, Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::anyhow;
use decode::{Changes, Decoder, Dictionaries, Event, Options, Stats};

use super::Failure;

/// Arguments of `controller decode`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// candump log in any form (`-l`/`-L`, console output with or without `-t`, `-x`, `-e`,
    /// line-numbered); `-` reads standard input; gzip-compressed input is recognised.
    #[arg(value_name = "LOG")]
    pub log: PathBuf,
    /// Rig configuration (TOML): node IDs, PDO COB-IDs, mappings and scaling come from it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Device description (EDS or DCF) of a node, for object names and types: `NODE=FILE`
    /// (repeatable).
    #[arg(long, value_name = "NODE=FILE", value_parser = parse_eds_arg)]
    pub eds: Vec<(u8, PathBuf)>,
    /// Only frames of this node (1..=127), and NMT commands to it or to all nodes.
    #[arg(long, value_parser = parse_node)]
    pub node: Option<u8>,
    /// Print only what changed per node: NMT state, CiA 402 state, mode of operation, faults
    /// and fault resets.
    #[arg(long)]
    pub changes: bool,
    /// One JSON object per line.
    #[arg(long)]
    pub json: bool,
}

/// A node ID 1..=127.
///
/// # Errors
/// A message naming the text.
pub fn parse_node(text: &str) -> Result<u8, String> {
    match text.trim().parse::<u8>() {
        Ok(n) if (1..=127).contains(&n) => Ok(n),
        _ => Err(format!("{text:?}: expected a node ID 1..=127")),
    }
}

/// `NODE=FILE`.
///
/// # Errors
/// A message naming the text.
pub fn parse_eds_arg(text: &str) -> Result<(u8, PathBuf), String> {
    let Some((node, file)) = text.split_once('=') else {
        return Err(format!("{text:?}: expected NODE=FILE, e.g. 1=drive.eds"));
    };
    if file.is_empty() {
        return Err(format!("{text:?}: expected NODE=FILE, e.g. 1=drive.eds"));
    }
    Ok((parse_node(node)?, PathBuf::from(file)))
}

/// Output flushed in pieces of this size.
const FLUSH_BYTES: usize = 64 * 1024;

struct Output<'a> {
    out: io::StdoutLock<'a>,
    buffer: Vec<u8>,
    json: bool,
    changes: Option<Changes>,
    /// Set once standard output is closed (e.g. `| head`): decoding goes on to count.
    closed: bool,
}

impl Output<'_> {
    fn event(&mut self, event: &Event) {
        if self.closed {
            return;
        }
        match &mut self.changes {
            Some(changes) => {
                let (buffer, json) = (&mut self.buffer, self.json);
                changes.observe(event, |change| {
                    if json {
                        let _ = decode::write_change_json(buffer, &change);
                    } else {
                        decode::write_change(buffer, &change);
                    }
                });
            }
            None if self.json => {
                let _ = decode::write_json(&mut self.buffer, event);
            }
            None => decode::write_text(&mut self.buffer, event),
        }
        if self.buffer.len() >= FLUSH_BYTES {
            self.flush();
        }
    }

    fn flush(&mut self) {
        if !self.closed && self.out.write_all(&self.buffer).is_err() {
            self.closed = true;
        }
        self.buffer.clear();
    }
}

fn summary(stats: &Stats) -> String {
    let mut text = format!("{} lines, {} frames decoded", stats.lines, stats.frames);
    let skipped = [
        (stats.filtered, "of other nodes"),
        (stats.blank, "blank"),
        (stats.annotations, "comments/annotations"),
        (stats.notices, "candump notices"),
        (stats.elisions, "elisions (...)"),
        (stats.drop_counts, "DROPCOUNT"),
        (stats.malformed, "malformed"),
    ];
    let parts: Vec<String> = skipped
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
    if !parts.is_empty() {
        text += &format!("; skipped: {}", parts.join(", "));
    }
    for m in &stats.malformed_examples {
        text += &format!("\n  line {}: {}: {}", m.line, m.reason, m.text);
    }
    if stats.malformed > stats.malformed_examples.len() as u64 {
        text += &format!(
            "\n  ... {} more malformed lines",
            stats.malformed - stats.malformed_examples.len() as u64
        );
    }
    text
}

/// Run `controller decode`.
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    let rig = super::load_config(args.config.as_deref())?;
    let mut dictionaries = Dictionaries::new(&rig.catalogue);
    for (node, path) in &args.eds {
        let description = eds::Eds::from_path(path)
            .map_err(|e| Failure::usage(anyhow!("--eds {node}={}: {e}", path.display())))?;
        dictionaries.add_description(*node, description);
    }
    let mut decoder = Decoder::new(Options {
        catalogue: rig.catalogue,
        dictionaries: Some(dictionaries),
        node: args.node,
    });
    let mut input = super::timing::open_input(&args.log)?;
    let stdout = io::stdout();
    let mut output = Output {
        out: stdout.lock(),
        buffer: Vec::with_capacity(2 * FLUSH_BYTES),
        json: args.json,
        changes: args.changes.then(Changes::default),
        closed: false,
    };
    let mut chunk = vec![0u8; 256 * 1024];
    let mut read_error = None;
    loop {
        match input.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => decoder.push_bytes(&chunk[..n], |event| output.event(event)),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => {
                read_error = Some(e);
                break;
            }
        }
    }
    let stats = decoder.finish(|event| output.event(event)).clone();
    output.flush();
    if !output.closed {
        let _ = output.out.flush();
    }
    eprintln!("controller decode: {}", summary(&stats));
    if let Some(e) = read_error {
        return Err(Failure::runtime(anyhow!(
            "{}: input ends after line {}: {e}",
            args.log.display(),
            stats.lines
        )));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn arguments() {
        assert_eq!(parse_node("5"), Ok(5));
        assert!(parse_node("0").unwrap_err().contains("\"0\""));
        assert!(parse_node("128").is_err());
        assert_eq!(
            parse_eds_arg("1=drive.eds"),
            Ok((1, PathBuf::from("drive.eds")))
        );
        assert!(
            parse_eds_arg("drive.eds")
                .unwrap_err()
                .contains("NODE=FILE")
        );
        assert!(parse_eds_arg("200=x.eds").unwrap_err().contains("\"200\""));
    }
}
