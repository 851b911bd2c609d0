//! The SDO client's side of one transfer, as a pure state machine.
//!
//! [`ClientTransfer`] reads ([`ClientTransfer::upload`]) or writes
//! ([`ClientTransfer::download`]) one object of one server: expedited for a value of 1..=4
//! bytes, segmented otherwise (with the size indicated). It turns each response payload into
//! the next request, the value, or the failure with the abort the client must send.
//!
//! It lives in the wire crate, beside the commands it speaks, because it needs nothing but
//! them: no dictionary, no bus, no clock. Any master (the controller's, a probe, a test
//! harness) drives it the same way. It never reads a clock: the caller owns the SDO timeout
//! and calls [`ClientTransfer::abort`] with [`AbortCode::TIMEOUT`] when it expires. It never
//! panics on a response, whatever its bytes.

use std::vec::Vec;

use core::fmt;

use super::{AbortCode, ClientCommand, LEN, SdoData, SegmentData, ServerCommand};
use crate::error::Error;
use crate::id::{CobId, NodeId};
use crate::od::ObjectAddr;

/// How a server broke the protocol, or why the transfer ended without a value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransferError {
    /// The server aborted the transfer with this code.
    Aborted(AbortCode),
    /// A segment response carried the wrong toggle bit.
    Toggle {
        /// The toggle bit the client expected.
        expected: bool,
    },
    /// A segment that is not the last carried fewer than 7 bytes.
    ShortSegment {
        /// The bytes it carried.
        bytes: usize,
    },
    /// The bytes received do not match the size the server indicated.
    SizeMismatch {
        /// The size the server indicated, bytes.
        indicated: u32,
        /// The bytes received (so far, if more than indicated), bytes.
        received: usize,
    },
    /// A response of a command the client does not expect at this step.
    UnexpectedCommand {
        /// The server command specifier received (bits 7..5 of byte 0).
        scs: u8,
    },
    /// A response about another object than the one transferred.
    OtherObject {
        /// The object transferred.
        expected: ObjectAddr,
        /// The object the response names.
        received: ObjectAddr,
    },
    /// A response that does not decode.
    Malformed(Error),
    /// The caller aborted the transfer with this code (e.g. its SDO timeout expired).
    AbortedByClient(AbortCode),
    /// The transfer already ended: a response after [`Step::Done`] or [`Step::Failed`].
    Finished,
}

impl TransferError {
    /// The abort code CiA 301 has the client send for this error; `None` where no abort goes
    /// out (the server aborted, or the transfer already ended).
    pub const fn abort_code(self) -> Option<AbortCode> {
        match self {
            TransferError::Aborted(_) | TransferError::Finished => None,
            TransferError::AbortedByClient(code) => Some(code),
            TransferError::Toggle { .. } => Some(AbortCode::TOGGLE_BIT),
            TransferError::ShortSegment { .. } | TransferError::SizeMismatch { .. } => {
                Some(AbortCode::LENGTH_MISMATCH)
            }
            TransferError::UnexpectedCommand { .. } | TransferError::Malformed(_) => {
                Some(AbortCode::UNKNOWN_COMMAND)
            }
            TransferError::OtherObject { .. } => Some(AbortCode::GENERAL),
        }
    }
}

impl fmt::Display for TransferError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            TransferError::Aborted(code) => write!(f, "server aborted: {code}"),
            TransferError::Toggle { expected } => write!(
                f,
                "segment toggle bit {}: expected {}",
                u8::from(!expected),
                u8::from(expected)
            ),
            TransferError::ShortSegment { bytes } => {
                write!(f, "segment of {bytes} bytes before the last: expected 7")
            }
            TransferError::SizeMismatch {
                indicated,
                received,
            } => write!(
                f,
                "{received} bytes received: the server indicated {indicated}"
            ),
            TransferError::UnexpectedCommand { scs } => {
                write!(
                    f,
                    "server command specifier {scs} not expected at this step"
                )
            }
            TransferError::OtherObject { expected, received } => {
                write!(f, "response for {received}: expected {expected}")
            }
            TransferError::Malformed(e) => write!(f, "malformed SDO response: {e}"),
            TransferError::AbortedByClient(code) => write!(f, "client aborted: {code}"),
            TransferError::Finished => f.write_str("response after the transfer ended"),
        }
    }
}

impl core::error::Error for TransferError {}

/// What the client does after a response.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    /// Send this request payload to the server and wait for its response.
    Send([u8; LEN]),
    /// The transfer succeeded: the value read (upload), or `None` (download).
    Done(Option<Vec<u8>>),
    /// The transfer failed.
    Failed {
        /// Why.
        error: TransferError,
        /// The abort payload to send to the server, where CiA 301 has the client send one.
        abort: Option<[u8; LEN]>,
    },
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Phase {
    /// [`ClientTransfer::start`] not called yet.
    Idle,
    /// Waiting for the initiate response.
    Initiating,
    /// Waiting for the response to the segment with this toggle bit.
    Segment { toggle: bool },
    /// Done or failed.
    Finished,
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Direction {
    Upload {
        received: Vec<u8>,
        /// The size the server indicated.
        size: Option<u32>,
    },
    Download {
        data: Vec<u8>,
        /// The bytes sent in segments so far.
        sent: usize,
    },
}

/// One SDO upload or download, from the client's side. Pure: payloads in, payloads out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClientTransfer {
    server: NodeId,
    addr: ObjectAddr,
    direction: Direction,
    phase: Phase,
    /// The last request sent.
    last: [u8; LEN],
}

impl ClientTransfer {
    /// Read `addr` of `server`.
    pub fn upload(server: NodeId, addr: ObjectAddr) -> ClientTransfer {
        ClientTransfer::new(
            server,
            addr,
            Direction::Upload {
                received: Vec::new(),
                size: None,
            },
        )
    }

    /// Write `data` into `addr` of `server`: expedited for 1..=4 bytes, segmented otherwise.
    pub fn download(server: NodeId, addr: ObjectAddr, data: Vec<u8>) -> ClientTransfer {
        ClientTransfer::new(server, addr, Direction::Download { data, sent: 0 })
    }

    fn new(server: NodeId, addr: ObjectAddr, direction: Direction) -> ClientTransfer {
        ClientTransfer {
            server,
            addr,
            direction,
            phase: Phase::Idle,
            last: [0; LEN],
        }
    }

    /// Return the server.
    pub fn server(&self) -> NodeId {
        self.server
    }

    /// Return the object transferred.
    pub fn addr(&self) -> ObjectAddr {
        self.addr
    }

    /// Return the COB-ID the requests go out on (0x600 + server).
    pub fn request_cob_id(&self) -> CobId {
        CobId::sdo_rx(self.server)
    }

    /// Return the COB-ID the responses come in on (0x580 + server).
    pub fn response_cob_id(&self) -> CobId {
        CobId::sdo_tx(self.server)
    }

    /// True once the transfer succeeded or failed.
    pub fn is_finished(&self) -> bool {
        self.phase == Phase::Finished
    }

    /// Return the initiate request payload; the transfer then waits for its response.
    pub fn start(&mut self) -> [u8; LEN] {
        let addr = self.addr;
        let command = match &self.direction {
            Direction::Upload { .. } => ClientCommand::InitiateUpload { addr },
            Direction::Download { data, .. } => match SdoData::from_slice(data) {
                Some(data) => ClientCommand::ExpeditedDownload { addr, data },
                None => ClientCommand::InitiateDownload {
                    addr,
                    size: Some(u32::try_from(data.len()).unwrap_or(u32::MAX)),
                },
            },
        };
        self.phase = Phase::Initiating;
        self.send(command)
    }

    /// Return the initiate request again, for a caller that retries after a lost frame;
    /// `None` past the initiate step, where a repeated segment would break the toggle.
    pub fn retry(&self) -> Option<[u8; LEN]> {
        (self.phase == Phase::Initiating).then_some(self.last)
    }

    /// End the transfer from the client's side (e.g. its timeout expired): the abort payload
    /// to send, `None` if the transfer already ended or never started.
    pub fn abort(&mut self, code: AbortCode) -> Option<[u8; LEN]> {
        if matches!(self.phase, Phase::Idle | Phase::Finished) {
            return None;
        }
        self.phase = Phase::Finished;
        Some(self.abort_payload(code))
    }

    fn abort_payload(&self, code: AbortCode) -> [u8; LEN] {
        ClientCommand::Abort {
            addr: self.addr,
            code,
        }
        .to_bytes()
    }

    fn send(&mut self, command: ClientCommand) -> [u8; LEN] {
        self.last = command.to_bytes();
        self.last
    }

    fn fail(&mut self, error: TransferError) -> Step {
        let abort = match self.phase {
            Phase::Finished => None,
            _ => error.abort_code().map(|code| self.abort_payload(code)),
        };
        self.phase = Phase::Finished;
        Step::Failed { error, abort }
    }

    fn done(&mut self, value: Option<Vec<u8>>) -> Step {
        self.phase = Phase::Finished;
        Step::Done(value)
    }

    /// Whether `payload` can be an answer to this transfer at its current step. It cannot when
    /// it names another object, or when it is an initiate response this step does not wait
    /// for (an upload's while downloading, any once the segments flow): a late answer to an
    /// earlier transfer, which a client ignores rather than aborting the transfer it has now.
    /// Everything else (segments, aborts of this object, what does not decode) is this
    /// transfer's, for [`ClientTransfer::on_response`] to judge.
    pub fn awaits(&self, payload: &[u8]) -> bool {
        let Ok(response) = ServerCommand::from_bytes(payload) else {
            return true;
        };
        if response.addr().is_some_and(|addr| addr != self.addr) {
            return false;
        }
        let initiating = matches!(self.phase, Phase::Initiating);
        match response {
            ServerCommand::ExpeditedUpload { .. } | ServerCommand::InitiateUpload { .. } => {
                initiating && self.uploads()
            }
            ServerCommand::InitiateDownload { .. } => initiating && !self.uploads(),
            _ => true,
        }
    }

    /// Take the server's response payload: the next request, the result, or the failure.
    pub fn on_response(&mut self, payload: &[u8]) -> Step {
        if matches!(self.phase, Phase::Idle | Phase::Finished) {
            return self.fail(TransferError::Finished);
        }
        let response = match ServerCommand::from_bytes(payload) {
            Ok(response) => response,
            Err(e) => return self.fail(TransferError::Malformed(e)),
        };
        if let Some(received) = response.addr() {
            if received != self.addr {
                return self.fail(TransferError::OtherObject {
                    expected: self.addr,
                    received,
                });
            }
        }
        if let ServerCommand::Abort { code, .. } = response {
            self.phase = Phase::Finished;
            return Step::Failed {
                error: TransferError::Aborted(code),
                abort: None,
            };
        }
        match (&self.phase, response) {
            (Phase::Initiating, ServerCommand::ExpeditedUpload { data, .. }) if self.uploads() => {
                self.done(Some(data.as_bytes().to_vec()))
            }
            (Phase::Initiating, ServerCommand::InitiateUpload { size, .. }) if self.uploads() => {
                if let Direction::Upload { size: s, .. } = &mut self.direction {
                    *s = size;
                }
                self.next_upload_request(false)
            }
            (Phase::Initiating, ServerCommand::InitiateDownload { .. }) if !self.uploads() => {
                self.next_download_segment(false)
            }
            (
                &Phase::Segment { toggle },
                ServerCommand::UploadSegment {
                    toggle: t,
                    data,
                    last,
                },
            ) if self.uploads() => {
                if t != toggle {
                    return self.fail(TransferError::Toggle { expected: toggle });
                }
                self.on_upload_segment(toggle, data, last)
            }
            (&Phase::Segment { toggle }, ServerCommand::DownloadSegment { toggle: t })
                if !self.uploads() =>
            {
                if t != toggle {
                    return self.fail(TransferError::Toggle { expected: toggle });
                }
                match &self.direction {
                    Direction::Download { data, sent } if *sent >= data.len() => self.done(None),
                    _ => self.next_download_segment(!toggle),
                }
            }
            _ => {
                let scs = payload.first().map_or(0, |b| b >> 5);
                self.fail(TransferError::UnexpectedCommand { scs })
            }
        }
    }

    fn uploads(&self) -> bool {
        matches!(self.direction, Direction::Upload { .. })
    }

    fn next_upload_request(&mut self, toggle: bool) -> Step {
        self.phase = Phase::Segment { toggle };
        Step::Send(self.send(ClientCommand::UploadSegment { toggle }))
    }

    fn on_upload_segment(&mut self, toggle: bool, data: SegmentData, last: bool) -> Step {
        let Direction::Upload { received, size } = &mut self.direction else {
            return self.fail(TransferError::UnexpectedCommand { scs: 0 });
        };
        received.extend_from_slice(data.as_bytes());
        let (count, size) = (received.len(), *size);
        let over = size.is_some_and(|s| count as u64 > u64::from(s));
        let under = last && size.is_some_and(|s| (count as u64) < u64::from(s));
        if over || under {
            return self.fail(TransferError::SizeMismatch {
                indicated: size.unwrap_or(0),
                received: count,
            });
        }
        if last {
            let value = std::mem::take(received);
            return self.done(Some(value));
        }
        if data.len() < SegmentData::MAX {
            return self.fail(TransferError::ShortSegment { bytes: data.len() });
        }
        self.next_upload_request(!toggle)
    }

    fn next_download_segment(&mut self, toggle: bool) -> Step {
        let Direction::Download { data, sent } = &mut self.direction else {
            return self.fail(TransferError::UnexpectedCommand { scs: 0 });
        };
        if SdoData::from_slice(data).is_some() {
            // The expedited download was acknowledged.
            return self.done(None);
        }
        let (segment, last) = SegmentData::next_of(data, sent);
        self.phase = Phase::Segment { toggle };
        Step::Send(self.send(ClientCommand::DownloadSegment {
            toggle,
            data: segment,
            last,
        }))
    }
}

#[cfg(test)]
mod test {
    use super::super::scripted::{Fault, Scripted};
    use super::*;
    use proptest::prelude::*;
    use std::vec;

    const NAME: ObjectAddr = ObjectAddr::new(0x1008, 0);

    fn server() -> NodeId {
        NodeId::new(1).unwrap()
    }

    /// Run a transfer against the scripted server: the last step, or `None` if it went silent.
    fn run(transfer: &mut ClientTransfer, server: &mut Scripted) -> Option<Step> {
        let mut request = transfer.start();
        for _ in 0..100 {
            let response = server.answer(&request)?;
            match transfer.on_response(&response) {
                Step::Send(next) => request = next,
                end => return Some(end),
            }
        }
        panic!("transfer did not end");
    }

    fn abort_code(payload: &[u8; LEN]) -> AbortCode {
        match ClientCommand::from_bytes(payload) {
            Ok(ClientCommand::Abort { addr, code }) => {
                assert_eq!(addr, NAME);
                code
            }
            other => panic!("not an abort: {other:?}"),
        }
    }

    fn failed(step: Option<Step>) -> (TransferError, Option<AbortCode>) {
        match step {
            Some(Step::Failed { error, abort }) => (error, abort.as_ref().map(abort_code)),
            other => panic!("expected a failure, got {other:?}"),
        }
    }

    #[test]
    fn expedited_and_segmented_requests() {
        let mut up = ClientTransfer::upload(server(), NAME);
        assert_eq!(up.start(), [0x40, 0x08, 0x10, 0, 0, 0, 0, 0]);
        assert_eq!(up.retry(), Some([0x40, 0x08, 0x10, 0, 0, 0, 0, 0]));
        assert_eq!(
            up.on_response(&[0x41, 0x08, 0x10, 0, 9, 0, 0, 0]),
            Step::Send([0x60, 0, 0, 0, 0, 0, 0, 0])
        );
        assert_eq!(up.retry(), None);
        assert_eq!(
            up.on_response(&[0x00, b'e', b'm', b'u', b'l', b'a', b't', b'e']),
            Step::Send([0x70, 0, 0, 0, 0, 0, 0, 0])
        );
        assert_eq!(
            up.on_response(&[0x1B, b'd', b'!', 0, 0, 0, 0, 0]),
            Step::Done(Some(b"emulated!".to_vec()))
        );
        assert!(up.is_finished());
        assert_eq!(
            up.on_response(&[0x1B, b'd', b'!', 0, 0, 0, 0, 0]),
            Step::Failed {
                error: TransferError::Finished,
                abort: None
            }
        );
        let mut down = ClientTransfer::download(server(), NAME, vec![1, 2]);
        assert_eq!(down.start(), [0x2B, 0x08, 0x10, 0, 1, 2, 0, 0]);
        assert_eq!(
            down.on_response(&[0x60, 0x08, 0x10, 0, 0, 0, 0, 0]),
            Step::Done(None)
        );
        let mut down = ClientTransfer::download(server(), NAME, b"12345".to_vec());
        assert_eq!(down.start(), [0x21, 0x08, 0x10, 0, 5, 0, 0, 0]);
        assert_eq!(
            down.on_response(&[0x60, 0x08, 0x10, 0, 0, 0, 0, 0]),
            Step::Send([0x05, b'1', b'2', b'3', b'4', b'5', 0, 0])
        );
        assert_eq!(
            down.on_response(&[0x20, 0, 0, 0, 0, 0, 0, 0]),
            Step::Done(None)
        );
        assert_eq!(down.request_cob_id().raw(), 0x601);
        assert_eq!(down.response_cob_id().raw(), 0x581);
    }

    #[test]
    fn an_empty_value_goes_segmented() {
        let mut down = ClientTransfer::download(server(), NAME, Vec::new());
        assert_eq!(down.start(), [0x21, 0x08, 0x10, 0, 0, 0, 0, 0]);
        assert_eq!(
            down.on_response(&[0x60, 0x08, 0x10, 0, 0, 0, 0, 0]),
            Step::Send([0x0F, 0, 0, 0, 0, 0, 0, 0])
        );
        assert_eq!(
            down.on_response(&[0x20, 0, 0, 0, 0, 0, 0, 0]),
            Step::Done(None)
        );
    }

    #[test]
    fn late_answers_to_earlier_transfers_are_not_awaited() {
        const SYNC_COB: ObjectAddr = ObjectAddr::new(0x1005, 0);
        // 0x1005:00 = 0x80 read (expedited upload response), and written (download response).
        let read_answer = [0x4F, 0x05, 0x10, 0, 0x80, 0, 0, 0];
        let write_answer = [0x60, 0x05, 0x10, 0, 0, 0, 0, 0];
        let abort = [0x80, 0x05, 0x10, 0, 0x00, 0x00, 0x02, 0x06];
        // A read's duplicate answer while the same object is written: not this transfer's.
        let mut down = ClientTransfer::download(server(), SYNC_COB, vec![0x80, 0, 0, 0]);
        down.start();
        assert!(!down.awaits(&read_answer));
        assert!(down.awaits(&write_answer));
        assert!(down.awaits(&abort));
        assert!(
            !down.awaits(&[0x60, 0x08, 0x10, 0, 0, 0, 0, 0]),
            "another object"
        );
        assert_eq!(down.on_response(&write_answer), Step::Done(None));
        // A write's late answer while reading; then, once the segments flow, any initiate
        // response.
        let mut up = ClientTransfer::upload(server(), NAME);
        up.start();
        assert!(!up.awaits(&[0x60, 0x08, 0x10, 0, 0, 0, 0, 0]));
        let initiate = [0x41, 0x08, 0x10, 0, 10, 0, 0, 0];
        assert!(up.awaits(&initiate));
        assert!(matches!(up.on_response(&initiate), Step::Send(_)));
        assert!(!up.awaits(&initiate), "a duplicate initiate response");
        assert!(up.awaits(&[0x00, b'p', b'e', b'n', b'd', b'u', b'l', b'u']));
        // What does not decode is judged by the transfer.
        assert!(up.awaits(&[0x43, 0x08]));
    }

    #[test]
    fn server_aborts_and_client_timeouts() {
        let mut up = ClientTransfer::upload(server(), NAME);
        assert_eq!(up.abort(AbortCode::TIMEOUT), None, "not started");
        up.start();
        assert_eq!(
            up.on_response(&[0x80, 0x08, 0x10, 0, 0x00, 0x00, 0x02, 0x06]),
            Step::Failed {
                error: TransferError::Aborted(AbortCode::OBJECT_DOES_NOT_EXIST),
                abort: None
            }
        );
        let mut up = ClientTransfer::upload(server(), NAME);
        up.start();
        let abort = up.abort(AbortCode::TIMEOUT).unwrap();
        assert_eq!(abort, [0x80, 0x08, 0x10, 0, 0x00, 0x00, 0x04, 0x05]);
        assert_eq!(up.abort(AbortCode::TIMEOUT), None, "already ended");
        // Malformed: wrong length, then reserved bits.
        let mut up = ClientTransfer::upload(server(), NAME);
        up.start();
        let (error, abort) = failed(Some(up.on_response(&[0x43, 0x08])));
        assert_eq!(
            error,
            TransferError::Malformed(Error::WrongLength {
                expected: 8,
                actual: 2
            })
        );
        assert_eq!(abort, Some(AbortCode::UNKNOWN_COMMAND));
        assert_eq!(
            TransferError::Toggle { expected: true }.to_string(),
            "segment toggle bit 0: expected 1"
        );
    }

    #[test]
    fn the_wrong_command_for_the_step_fails() {
        let mut down = ClientTransfer::download(server(), NAME, vec![1]);
        down.start();
        let (error, abort) = failed(Some(down.on_response(&[0x4F, 0x08, 0x10, 0, 1, 0, 0, 0])));
        assert_eq!(error, TransferError::UnexpectedCommand { scs: 2 });
        assert_eq!(abort, Some(AbortCode::UNKNOWN_COMMAND));
    }

    fn value(len: usize) -> Vec<u8> {
        (0..len).map(|i| (i * 7 + 3) as u8).collect()
    }

    proptest! {
        #[test]
        fn transfers_with_a_well_behaved_server(len in 0usize..=300) {
            let value = value(len);
            let mut scripted = Scripted::new(&value, Fault::None);
            let mut up = ClientTransfer::upload(server(), NAME);
            prop_assert_eq!(run(&mut up, &mut scripted), Some(Step::Done(Some(value.clone()))));
            let mut scripted = Scripted::new(&[], Fault::None);
            let mut down = ClientTransfer::download(server(), NAME, value.clone());
            prop_assert_eq!(run(&mut down, &mut scripted), Some(Step::Done(None)));
            prop_assert_eq!(scripted.received(), &value[..]);
        }

        #[test]
        fn a_flipped_toggle_aborts_with_0x05030000(len in 5usize..=300, k in 0usize..50) {
            let segments = len.div_ceil(7);
            let k = k % segments;
            let value = value(len);
            let mut scripted = Scripted::new(&value, Fault::FlipToggle(k));
            let mut up = ClientTransfer::upload(server(), NAME);
            let (error, abort) = failed(run(&mut up, &mut scripted));
            prop_assert_eq!(error, TransferError::Toggle { expected: k % 2 == 1 });
            prop_assert_eq!(abort, Some(AbortCode::TOGGLE_BIT));
            let mut scripted = Scripted::new(&[], Fault::FlipToggle(k));
            let mut down = ClientTransfer::download(server(), NAME, value);
            let (error, abort) = failed(run(&mut down, &mut scripted));
            prop_assert_eq!(error, TransferError::Toggle { expected: k % 2 == 1 });
            prop_assert_eq!(abort, Some(AbortCode::TOGGLE_BIT));
        }

        #[test]
        fn a_short_segment_fails(len in 8usize..=300, k in 0usize..50) {
            let segments = len.div_ceil(7);
            let k = k % (segments - 1);
            let mut scripted = Scripted::new(&value(len), Fault::ShortSegment(k));
            let mut up = ClientTransfer::upload(server(), NAME);
            let (error, abort) = failed(run(&mut up, &mut scripted));
            prop_assert_eq!(error, TransferError::ShortSegment { bytes: 6 });
            prop_assert_eq!(abort, Some(AbortCode::LENGTH_MISMATCH));
        }

        #[test]
        fn a_size_that_does_not_match_fails(len in 0usize..=300, delta in -20i64..=20) {
            prop_assume!(delta != 0 && len as i64 + delta >= 0);
            let mut scripted = Scripted::new(&value(len), Fault::WrongSize(delta));
            let mut up = ClientTransfer::upload(server(), NAME);
            let (error, abort) = failed(run(&mut up, &mut scripted));
            let TransferError::SizeMismatch { indicated, received } = error else {
                return Err(TestCaseError::fail(format!("{error:?}")));
            };
            prop_assert_eq!(i64::from(indicated), len as i64 + delta);
            if delta > 0 {
                prop_assert_eq!(received, len);
            } else {
                prop_assert!(received > indicated as usize);
            }
            prop_assert_eq!(abort, Some(AbortCode::LENGTH_MISMATCH));
        }

        #[test]
        fn another_object_or_command_fails(len in 0usize..=300, k in 0usize..50) {
            let mut scripted = Scripted::new(&value(len), Fault::OtherObject);
            let mut up = ClientTransfer::upload(server(), NAME);
            let (error, abort) = failed(run(&mut up, &mut scripted));
            prop_assert_eq!(error, TransferError::OtherObject {
                expected: NAME,
                received: ObjectAddr::new(0x1009, 0)
            });
            prop_assert_eq!(abort, Some(AbortCode::GENERAL));
            let segments = len.div_ceil(7).max(1);
            let mut scripted = Scripted::new(&value(len.max(5)), Fault::WrongCommand(k % segments));
            let mut up = ClientTransfer::upload(server(), NAME);
            let (error, abort) = failed(run(&mut up, &mut scripted));
            prop_assert_eq!(error, TransferError::UnexpectedCommand { scs: 3 });
            prop_assert_eq!(abort, Some(AbortCode::UNKNOWN_COMMAND));
        }

        #[test]
        fn a_silent_server_leaves_the_timeout_to_the_caller(len in 5usize..=300, k in 0usize..50) {
            let segments = len.div_ceil(7);
            let mut scripted = Scripted::new(&value(len), Fault::Silent(k % segments));
            let mut up = ClientTransfer::upload(server(), NAME);
            prop_assert_eq!(run(&mut up, &mut scripted), None);
            prop_assert!(!up.is_finished());
            let abort = up.abort(AbortCode::TIMEOUT).unwrap();
            prop_assert_eq!(abort_code(&abort), AbortCode::TIMEOUT);
            prop_assert!(up.is_finished());
        }

        #[test]
        fn any_response_bytes_never_panic(
            len in 0usize..=40,
            responses in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..=9), 1..8),
        ) {
            for mut transfer in [
                ClientTransfer::upload(server(), NAME),
                ClientTransfer::download(server(), NAME, value(len)),
            ] {
                transfer.start();
                for response in &responses {
                    if let Step::Failed { .. } | Step::Done(_) = transfer.on_response(response) {
                        prop_assert!(transfer.is_finished());
                    }
                }
            }
        }
    }
}
