//! A scripted SDO server for tests of clients: it holds one value, serves uploads of it
//! (expedited when it fits and nothing is to go wrong, segmented otherwise) and takes
//! downloads into it, and breaks the protocol exactly as its [`Fault`] says. Pure, like the client it tests: request payloads in,
//! response payloads out.
//!
//! Only for tests (the `scripted` feature, or this crate's own tests): it panics on a request
//! a client under test has no business sending.

use std::vec::Vec;

use super::{ClientCommand, LEN, SdoData, SegmentData, ServerCommand};
use crate::od::ObjectAddr;

/// How the scripted server breaks the protocol. Segments are counted from 0 from each
/// initiate request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// None: a well-behaved server.
    None,
    /// Answer segment `k` with the wrong toggle bit.
    FlipToggle(usize),
    /// Send segment `k` of an upload, not the last, with one byte less.
    ShortSegment(usize),
    /// Indicate this many bytes more than the value has (may be negative).
    WrongSize(i64),
    /// Answer the initiate request about another object (the one after it).
    OtherObject,
    /// Answer segment request `k` with an initiate download response.
    WrongCommand(usize),
    /// Never answer segment request `k`.
    Silent(usize),
}

/// A scripted server holding one value (see the module).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Scripted {
    value: Vec<u8>,
    fault: Fault,
    /// The object of the transfer in progress.
    addr: ObjectAddr,
    /// Bytes of the upload sent so far.
    sent: usize,
    /// Segments of this transfer answered so far.
    segment: usize,
    /// The toggle bit the next download segment must carry.
    toggle: bool,
    received: Vec<u8>,
}

impl Scripted {
    /// A server holding `value`, breaking the protocol as `fault` says.
    pub fn new(value: &[u8], fault: Fault) -> Scripted {
        Scripted {
            value: value.to_vec(),
            fault,
            addr: ObjectAddr::new(0, 0),
            sent: 0,
            segment: 0,
            toggle: false,
            received: Vec::new(),
        }
    }

    /// Return what the last download wrote.
    pub fn received(&self) -> &[u8] {
        &self.received
    }

    /// Return the segments of the transfer in progress (or the last) answered.
    pub fn segments(&self) -> usize {
        self.segment
    }

    /// Answer the request `payload`: the response payload, `None` where the server stays
    /// silent (as told, or to an abort).
    ///
    /// # Panics
    /// The request does not parse, or is one no client sends to this server (a block
    /// transfer, a download segment with the wrong toggle bit).
    pub fn answer(&mut self, payload: &[u8]) -> Option<[u8; LEN]> {
        let command = ClientCommand::from_bytes(payload).expect("a client's request parses");
        let k = self.segment;
        let response = match command {
            ClientCommand::InitiateUpload { addr } => {
                self.start(addr);
                let addr = self.answered_addr();
                match SdoData::from_slice(&self.value) {
                    Some(data) if self.fault == Fault::None => {
                        ServerCommand::ExpeditedUpload { addr, data }
                    }
                    _ => {
                        let delta = match self.fault {
                            Fault::WrongSize(d) => d,
                            _ => 0,
                        };
                        let size = (self.value.len() as i64 + delta).max(0) as u32;
                        ServerCommand::InitiateUpload {
                            addr,
                            size: Some(size),
                        }
                    }
                }
            }
            ClientCommand::ExpeditedDownload { addr, data } => {
                self.start(addr);
                self.received = data.as_bytes().to_vec();
                ServerCommand::InitiateDownload { addr }
            }
            ClientCommand::InitiateDownload { addr, .. } => {
                self.start(addr);
                ServerCommand::InitiateDownload { addr }
            }
            ClientCommand::Abort { .. } => return None,
            _ if self.fault == Fault::Silent(k) => return None,
            _ if self.fault == Fault::WrongCommand(k) => {
                self.segment += 1;
                ServerCommand::InitiateDownload { addr: self.addr }
            }
            ClientCommand::UploadSegment { toggle } => {
                self.segment += 1;
                let mut end = (self.sent + SegmentData::MAX).min(self.value.len());
                let last = end == self.value.len();
                if self.fault == Fault::ShortSegment(k) && !last {
                    end -= 1;
                }
                let data =
                    SegmentData::from_slice(&self.value[self.sent..end]).expect("at most 7 bytes");
                self.sent = end;
                ServerCommand::UploadSegment {
                    toggle: toggle ^ (self.fault == Fault::FlipToggle(k)),
                    data,
                    last,
                }
            }
            ClientCommand::DownloadSegment { toggle, data, .. } => {
                assert_eq!(toggle, self.toggle, "the client alternates the toggle");
                self.segment += 1;
                self.toggle = !self.toggle;
                self.received.extend_from_slice(data.as_bytes());
                ServerCommand::DownloadSegment {
                    toggle: toggle ^ (self.fault == Fault::FlipToggle(k)),
                }
            }
            other => panic!("no client sends {other:?} here"),
        };
        Some(response.to_bytes())
    }

    /// A new transfer of `addr`: the counts start again.
    fn start(&mut self, addr: ObjectAddr) {
        self.addr = addr;
        (self.sent, self.segment, self.toggle) = (0, 0, false);
        self.received.clear();
    }

    /// The object the initiate response names.
    fn answered_addr(&self) -> ObjectAddr {
        match self.fault {
            Fault::OtherObject => ObjectAddr::new(self.addr.index.0.wrapping_add(1), self.addr.sub),
            _ => self.addr,
        }
    }
}
