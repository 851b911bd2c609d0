//! SDO transfers as a passive observer sees them: requests from the client (0x600 + node) and
//! responses from the server (0x580 + node), expedited and segmented, put back together.
//!
//! An observer is neither client nor server: it never answers, it must follow both directions,
//! and it must survive a log that starts in the middle of a transfer or drops a frame. So it
//! keeps one small state per server node and reads the command bytes itself (a frame shorter
//! than 8 bytes, as some devices send, reads its missing bytes as zero).

use protocol::od::ObjectAddr;
use protocol::sdo::AbortCode;

/// Longest segmented value kept; the rest of a longer transfer is counted, not stored.
pub const MAX_VALUE: usize = 4096;

/// Which way a frame went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Client → server (0x600 + node).
    Request,
    /// Server → client (0x580 + node).
    Response,
}

/// What one SDO frame means.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SdoStep {
    /// Request to read `addr`.
    ReadRequest { addr: ObjectAddr },
    /// Request to write `data` (expedited) to `addr`.
    Write { addr: ObjectAddr, data: Vec<u8> },
    /// Request to start a segmented write of `size` bytes (if indicated) to `addr`.
    WriteStart { addr: ObjectAddr, size: Option<u32> },
    /// The server accepts the write of `addr`; `data` is the value written, when the observer
    /// saw the request.
    WriteDone {
        addr: ObjectAddr,
        data: Option<Vec<u8>>,
    },
    /// The server is ready for the segments of `addr`.
    WriteReady { addr: ObjectAddr },
    /// A download segment; `done` is the whole value after the last one.
    WriteSegment {
        addr: Option<ObjectAddr>,
        bytes: u8,
        last: bool,
    },
    /// The server acknowledges a segment; after the last, the whole value written.
    WriteSegmentAck {
        addr: Option<ObjectAddr>,
        done: Option<Vec<u8>>,
    },
    /// The value of `addr` read (expedited).
    ReadDone { addr: ObjectAddr, data: Vec<u8> },
    /// The server starts a segmented read of `size` bytes (if indicated) of `addr`.
    ReadStart { addr: ObjectAddr, size: Option<u32> },
    /// The client asks for the next segment.
    ReadSegmentRequest { addr: Option<ObjectAddr> },
    /// An upload segment; after the last, the whole value read.
    ReadSegment {
        addr: Option<ObjectAddr>,
        bytes: u8,
        done: Option<Vec<u8>>,
    },
    /// Either side aborted the transfer of `addr`.
    Abort {
        addr: ObjectAddr,
        code: AbortCode,
        side: Side,
    },
    /// A block transfer frame (not reassembled).
    Block { side: Side },
    /// A command specifier that means nothing on this side.
    Invalid { side: Side, command: u8 },
    /// An empty frame.
    Empty { side: Side },
}

#[derive(Debug, Clone, Default)]
enum Pending {
    #[default]
    Idle,
    Read {
        addr: ObjectAddr,
    },
    Write {
        addr: ObjectAddr,
        data: Vec<u8>,
    },
    SegmentedWrite {
        addr: ObjectAddr,
        data: Vec<u8>,
        complete: bool,
    },
    SegmentedRead {
        addr: ObjectAddr,
        data: Vec<u8>,
    },
}

/// The transfers of one SDO server, as seen on the bus.
#[derive(Debug, Clone, Default)]
pub struct SdoObserver {
    pending: Pending,
}

fn byte(data: &[u8], i: usize) -> u8 {
    data.get(i).copied().unwrap_or(0)
}

fn addr_of(data: &[u8]) -> ObjectAddr {
    ObjectAddr::new(
        u16::from_le_bytes([byte(data, 1), byte(data, 2)]),
        byte(data, 3),
    )
}

fn u32_at(data: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([
        byte(data, at),
        byte(data, at + 1),
        byte(data, at + 2),
        byte(data, at + 3),
    ])
}

/// Bytes 4.. of an expedited initiate frame: `4 − n` bytes when the size is indicated, else 4.
fn expedited(data: &[u8], command: u8) -> Vec<u8> {
    let len = if command & 0x01 != 0 {
        4 - usize::from((command >> 2) & 0x03)
    } else {
        4
    };
    let end = (4 + len).min(data.len().max(4));
    data.get(4..end).map(<[u8]>::to_vec).unwrap_or_default()
}

/// Bytes 1..8 − n of a segment frame (n = bits 3..1 of the command).
fn segment(data: &[u8], command: u8) -> &[u8] {
    let unused = usize::from((command >> 1) & 0x07);
    let end = (8 - unused).min(data.len());
    data.get(1..end).unwrap_or(&[])
}

fn append(buffer: &mut Vec<u8>, bytes: &[u8]) {
    let room = MAX_VALUE.saturating_sub(buffer.len());
    buffer.extend_from_slice(&bytes[..bytes.len().min(room)]);
}

impl SdoObserver {
    /// Read one frame of this server's SDO channel.
    pub fn observe(&mut self, side: Side, data: &[u8]) -> SdoStep {
        let Some(&command) = data.first() else {
            return SdoStep::Empty { side };
        };
        let specifier = command >> 5;
        if specifier == 4 {
            self.pending = Pending::Idle;
            return SdoStep::Abort {
                addr: addr_of(data),
                code: AbortCode(u32_at(data, 4)),
                side,
            };
        }
        match side {
            Side::Request => self.request(specifier, command, data),
            Side::Response => self.response(specifier, command, data),
        }
    }

    fn current_addr(&self) -> Option<ObjectAddr> {
        match &self.pending {
            Pending::Idle => None,
            Pending::Read { addr }
            | Pending::Write { addr, .. }
            | Pending::SegmentedWrite { addr, .. }
            | Pending::SegmentedRead { addr, .. } => Some(*addr),
        }
    }

    fn request(&mut self, specifier: u8, command: u8, data: &[u8]) -> SdoStep {
        match specifier {
            // Initiate download.
            1 => {
                let addr = addr_of(data);
                if command & 0x02 != 0 {
                    let value = expedited(data, command);
                    self.pending = Pending::Write {
                        addr,
                        data: value.clone(),
                    };
                    SdoStep::Write { addr, data: value }
                } else {
                    self.pending = Pending::SegmentedWrite {
                        addr,
                        data: Vec::new(),
                        complete: false,
                    };
                    let size = (command & 0x01 != 0).then(|| u32_at(data, 4));
                    SdoStep::WriteStart { addr, size }
                }
            }
            // Download segment.
            0 => {
                let bytes = segment(data, command);
                let last = command & 0x01 != 0;
                let addr = self.current_addr();
                if let Pending::SegmentedWrite {
                    data: buffer,
                    complete,
                    ..
                } = &mut self.pending
                {
                    append(buffer, bytes);
                    *complete = last;
                }
                SdoStep::WriteSegment {
                    addr,
                    // At most 7.
                    bytes: bytes.len() as u8,
                    last,
                }
            }
            // Initiate upload.
            2 => {
                let addr = addr_of(data);
                self.pending = Pending::Read { addr };
                SdoStep::ReadRequest { addr }
            }
            // Upload segment request.
            3 => SdoStep::ReadSegmentRequest {
                addr: self.current_addr(),
            },
            5 | 6 => SdoStep::Block {
                side: Side::Request,
            },
            _ => SdoStep::Invalid {
                side: Side::Request,
                command,
            },
        }
    }

    fn response(&mut self, specifier: u8, command: u8, data: &[u8]) -> SdoStep {
        match specifier {
            // Initiate download response.
            3 => {
                let addr = addr_of(data);
                match std::mem::take(&mut self.pending) {
                    Pending::Write {
                        addr: written,
                        data,
                    } if written == addr => SdoStep::WriteDone {
                        addr,
                        data: Some(data),
                    },
                    Pending::SegmentedWrite {
                        addr: written,
                        data,
                        complete,
                    } if written == addr => {
                        self.pending = Pending::SegmentedWrite {
                            addr,
                            data,
                            complete,
                        };
                        SdoStep::WriteReady { addr }
                    }
                    _ => SdoStep::WriteDone { addr, data: None },
                }
            }
            // Download segment response.
            1 => {
                let addr = self.current_addr();
                let done = match &self.pending {
                    Pending::SegmentedWrite {
                        data,
                        complete: true,
                        ..
                    } => Some(data.clone()),
                    _ => None,
                };
                if done.is_some() {
                    self.pending = Pending::Idle;
                }
                SdoStep::WriteSegmentAck { addr, done }
            }
            // Initiate upload response.
            2 => {
                let addr = addr_of(data);
                if command & 0x02 != 0 {
                    self.pending = Pending::Idle;
                    SdoStep::ReadDone {
                        addr,
                        data: expedited(data, command),
                    }
                } else {
                    self.pending = Pending::SegmentedRead {
                        addr,
                        data: Vec::new(),
                    };
                    let size = (command & 0x01 != 0).then(|| u32_at(data, 4));
                    SdoStep::ReadStart { addr, size }
                }
            }
            // Upload segment response.
            0 => {
                let bytes = segment(data, command);
                let last = command & 0x01 != 0;
                let addr = self.current_addr();
                let mut done = None;
                if let Pending::SegmentedRead { data: buffer, .. } = &mut self.pending {
                    append(buffer, bytes);
                    if last {
                        done = Some(std::mem::take(buffer));
                        self.pending = Pending::Idle;
                    }
                }
                SdoStep::ReadSegment {
                    addr,
                    // At most 7.
                    bytes: bytes.len() as u8,
                    done,
                }
            }
            5 | 6 => SdoStep::Block {
                side: Side::Response,
            },
            _ => SdoStep::Invalid {
                side: Side::Response,
                command,
            },
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn expedited_write_and_read() {
        let mut o = SdoObserver::default();
        let addr = ObjectAddr::new(0x6060, 0);
        assert_eq!(
            o.observe(Side::Request, &[0x2F, 0x60, 0x60, 0x00, 0x09, 0, 0, 0]),
            SdoStep::Write {
                addr,
                data: vec![9]
            }
        );
        assert_eq!(
            o.observe(Side::Response, &[0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]),
            SdoStep::WriteDone {
                addr,
                data: Some(vec![9])
            }
        );
        // A short upload request and an unsized expedited answer.
        let addr = ObjectAddr::new(0x1400, 1);
        assert_eq!(
            o.observe(Side::Request, &[0x40, 0x00, 0x14, 0x01]),
            SdoStep::ReadRequest { addr }
        );
        assert_eq!(
            o.observe(Side::Response, &[0x43, 0x00, 0x14, 0x01, 0x0A, 0x02, 0, 0]),
            SdoStep::ReadDone {
                addr,
                data: vec![0x0A, 0x02, 0, 0]
            }
        );
        // A five-byte download of one byte.
        assert_eq!(
            o.observe(Side::Request, &[0x2F, 0x00, 0x18, 0x02, 0xFE]),
            SdoStep::Write {
                addr: ObjectAddr::new(0x1800, 2),
                data: vec![0xFE]
            }
        );
    }

    #[test]
    fn segmented_read_reassembled() {
        let mut o = SdoObserver::default();
        let addr = ObjectAddr::new(0x1008, 0);
        o.observe(Side::Request, &[0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0]);
        assert_eq!(
            o.observe(Side::Response, &[0x41, 0x08, 0x10, 0x00, 10, 0, 0, 0]),
            SdoStep::ReadStart {
                addr,
                size: Some(10)
            }
        );
        o.observe(Side::Request, &[0x60, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            o.observe(
                Side::Response,
                &[0x00, b'p', b'e', b'n', b'd', b'u', b'l', b'u']
            ),
            SdoStep::ReadSegment {
                addr: Some(addr),
                bytes: 7,
                done: None
            }
        );
        o.observe(Side::Request, &[0x70, 0, 0, 0, 0, 0, 0, 0]);
        // Toggle 1, 4 bytes unused (n = 4), last.
        assert_eq!(
            o.observe(Side::Response, &[0x19, b'm', b'-', b'1', 0, 0, 0, 0]),
            SdoStep::ReadSegment {
                addr: Some(addr),
                bytes: 3,
                done: Some(b"pendulum-1".to_vec())
            }
        );
    }

    #[test]
    fn segmented_write_and_abort() {
        let mut o = SdoObserver::default();
        let addr = ObjectAddr::new(0x2100, 0);
        assert_eq!(
            o.observe(Side::Request, &[0x21, 0x00, 0x21, 0x00, 9, 0, 0, 0]),
            SdoStep::WriteStart {
                addr,
                size: Some(9)
            }
        );
        assert_eq!(
            o.observe(Side::Response, &[0x60, 0x00, 0x21, 0x00, 0, 0, 0, 0]),
            SdoStep::WriteReady { addr }
        );
        o.observe(Side::Request, &[0x00, 1, 2, 3, 4, 5, 6, 7]);
        o.observe(Side::Response, &[0x20, 0, 0, 0, 0, 0, 0, 0]);
        // Toggle 1, n = 5, last: two bytes.
        o.observe(Side::Request, &[0x1B, 8, 9, 0, 0, 0, 0, 0]);
        assert_eq!(
            o.observe(Side::Response, &[0x30, 0, 0, 0, 0, 0, 0, 0]),
            SdoStep::WriteSegmentAck {
                addr: Some(addr),
                done: Some(vec![1, 2, 3, 4, 5, 6, 7, 8, 9])
            }
        );
        assert_eq!(
            o.observe(
                Side::Response,
                &[0x80, 0x00, 0x1A, 0x01, 0x00, 0x00, 0x02, 0x06]
            ),
            SdoStep::Abort {
                addr: ObjectAddr::new(0x1A00, 1),
                code: AbortCode::OBJECT_DOES_NOT_EXIST,
                side: Side::Response
            }
        );
        assert_eq!(
            o.observe(Side::Request, &[]),
            SdoStep::Empty {
                side: Side::Request
            }
        );
    }
}
