//! `candump -l` log output.
//!
//! One line per frame: `(1700000000.123456) vcan0 123#DEADBEEF`. Identifiers are 3 hex digits
//! (11 bit) or 8 (29 bit), data upper-case hex without separators; remote frames are `123#R`
//! (`123#R5` when they request 5 bytes); CAN FD frames are `123##<flags><data>` with the flags
//! nibble BRS = 1, ESI = 2; error frames are the 8-digit class with `CAN_ERR_FLAG` and eight data
//! bytes. can-utils (`canplayer`, `log2asc`, `canbusload`-style tools) and `controller timing`
//! read this format.

use std::io::{self, Write};

use crate::frame::ERR_FLAG;
use crate::{ErrorFrame, Frame, Received, Timestamp};

/// Writes `candump -l` lines for one interface.
#[derive(Debug)]
pub struct CandumpWriter<W: Write> {
    out: W,
    iface: String,
}

impl<W: Write> CandumpWriter<W> {
    /// A writer that labels every line with interface `iface`.
    ///
    /// Wrap `out` in a `BufWriter` for files: every frame is one small write.
    pub fn new(out: W, iface: impl Into<String>) -> Self {
        CandumpWriter {
            out,
            iface: iface.into(),
        }
    }

    /// Writes one frame received at `timestamp`.
    ///
    /// # Errors
    ///
    /// The underlying writer's error.
    pub fn write_frame(&mut self, timestamp: Timestamp, frame: &Frame) -> io::Result<()> {
        writeln!(self.out, "({timestamp}) {} {frame}", self.iface)
    }

    /// Writes a received frame.
    ///
    /// # Errors
    ///
    /// The underlying writer's error.
    pub fn write(&mut self, received: &Received) -> io::Result<()> {
        self.write_frame(received.timestamp, &received.frame)
    }

    /// Writes an error frame the way candump logs it.
    ///
    /// # Errors
    ///
    /// The underlying writer's error.
    pub fn write_error_frame(
        &mut self,
        timestamp: Timestamp,
        error: &ErrorFrame,
    ) -> io::Result<()> {
        write!(
            self.out,
            "({timestamp}) {} {:08X}#",
            self.iface,
            (error.class & crate::EFF_MASK) | ERR_FLAG
        )?;
        for byte in error.data {
            write!(self.out, "{byte:02X}")?;
        }
        writeln!(self.out)
    }

    /// Flushes the underlying writer.
    ///
    /// # Errors
    ///
    /// The underlying writer's error.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// The underlying writer.
    pub fn get_mut(&mut self) -> &mut W {
        &mut self.out
    }

    /// Returns the underlying writer (not flushed).
    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use core::time::Duration;
    use embedded_can::{ExtendedId, Frame as _, StandardId};

    #[test]
    fn lines_match_candump_log_format() {
        let sid = |raw| StandardId::new(raw).unwrap();
        let ts = Timestamp::new(Duration::new(1_700_000_000, 123_456_000));
        let mut log = CandumpWriter::new(Vec::new(), "vcan0");
        log.write_frame(
            ts,
            &Frame::new(sid(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
        )
        .unwrap();
        log.write_frame(ts, &Frame::new(sid(0x080), &[]).unwrap())
            .unwrap();
        log.write(&Received {
            frame: Frame::new(ExtendedId::new(0x1ABC_DEF0).unwrap(), &[1, 2]).unwrap(),
            timestamp: Timestamp::new(Duration::new(5, 7_000)),
        })
        .unwrap();
        log.write_frame(ts, &Frame::new_remote(sid(0x701), 0).unwrap())
            .unwrap();
        log.write_frame(ts, &Frame::new_remote(sid(0x701), 1).unwrap())
            .unwrap();
        log.write_frame(ts, &Frame::fd(sid(0x101), &[0xAA; 12]).unwrap())
            .unwrap();
        log.write_error_frame(
            ts,
            &ErrorFrame {
                class: ErrorFrame::CONTROLLER,
                data: [0, 4, 0, 0, 0, 0, 0, 0],
            },
        )
        .unwrap();
        let text = String::from_utf8(log.into_inner()).unwrap();
        let expected = "\
(1700000000.123456) vcan0 123#DEADBEEF
(1700000000.123456) vcan0 080#
(5.000007) vcan0 1ABCDEF0#0102
(1700000000.123456) vcan0 701#R
(1700000000.123456) vcan0 701#R1
(1700000000.123456) vcan0 101##1AAAAAAAAAAAAAAAAAAAAAAAA
(1700000000.123456) vcan0 20000004#0004000000000000
";
        assert_eq!(text, expected);
    }
}
