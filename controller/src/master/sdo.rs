//! The master's SDO client, sans I/O: transfers in, request frames and results out.
//!
//! [`SdoClient`] keeps a queue of transfers per server node with one outstanding at a time,
//! sends each request again after [`SdoClient::timeout`] up to [`SDO_ATTEMPTS`] times (a lost
//! request or response on a noisy bus is not a dead node) and turns aborts and unexpected
//! answers into an [`SdoError`] naming the object. It never reads a clock (times are arguments)
//! and never touches a bus: the caller sends the frames it returns and feeds it the responses.
//! How one transfer talks to its server lives in [`Exchange`] alone: the wire's
//! [`ClientTransfer`], expedited for a value of 1..=4 bytes and segmented otherwise.

use std::collections::VecDeque;
use std::time::Duration;

use protocol::od::ObjectAddr;
use protocol::sdo::client::{ClientTransfer, Step, TransferError};
use protocol::sdo::{AbortCode, LEN};
use protocol::{CobId, NodeId};

/// How many times an SDO transfer is tried before its node counts as not answering.
pub const SDO_ATTEMPTS: u32 = 3;

/// What a transfer does with its object.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TransferKind {
    /// Write the value (any length).
    Write(Vec<u8>),
    /// Read the value.
    Read,
    /// Read the value and require it to be `expected` (as u32); `what` names the value in the
    /// error (`vendor 0x1234, expected 0x0E7D`).
    Verify { expected: u32, what: &'static str },
}

/// One SDO transfer: an object of a node, and what to do with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Transfer {
    /// The server.
    pub node: NodeId,
    /// The object.
    pub addr: ObjectAddr,
    /// What to do.
    pub kind: TransferKind,
}

impl Transfer {
    /// Write `data` to `addr` of `node`.
    pub fn write(node: NodeId, addr: ObjectAddr, data: Vec<u8>) -> Transfer {
        Transfer {
            node,
            addr,
            kind: TransferKind::Write(data),
        }
    }

    /// Read `addr` of `node`.
    pub fn read(node: NodeId, addr: ObjectAddr) -> Transfer {
        Transfer {
            node,
            addr,
            kind: TransferKind::Read,
        }
    }

    /// Read `addr` of `node` and require `expected`.
    pub fn verify(node: NodeId, addr: ObjectAddr, what: &'static str, expected: u32) -> Transfer {
        Transfer {
            node,
            addr,
            kind: TransferKind::Verify { expected, what },
        }
    }

    fn action(&self) -> &'static str {
        match self.kind {
            TransferKind::Write(_) => "download",
            TransferKind::Read | TransferKind::Verify { .. } => "upload",
        }
    }

    /// The wire's state machine for this transfer, not started.
    fn client(&self) -> ClientTransfer {
        match &self.kind {
            TransferKind::Write(data) => {
                ClientTransfer::download(self.node, self.addr, data.clone())
            }
            TransferKind::Read | TransferKind::Verify { .. } => {
                ClientTransfer::upload(self.node, self.addr)
            }
        }
    }
}

/// Why a transfer failed; the node is named by whoever reports it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SdoError {
    #[error(
        "SDO {action} of 0x{index:04X}:{sub:02X} aborted: 0x{code:08X} ({description})",
        index = addr.index.0,
        sub = addr.sub
    )]
    Abort {
        action: &'static str,
        addr: ObjectAddr,
        code: u32,
        description: &'static str,
    },
    #[error(
        "SDO {action} of 0x{index:04X}:{sub:02X}: no answer within {timeout_ms} ms ({attempts} tries)",
        index = addr.index.0,
        sub = addr.sub
    )]
    Timeout {
        action: &'static str,
        addr: ObjectAddr,
        timeout_ms: u32,
        attempts: u32,
    },
    #[error(
        "SDO {action} of 0x{index:04X}:{sub:02X}: {reason}",
        index = addr.index.0,
        sub = addr.sub
    )]
    Answer {
        action: &'static str,
        addr: ObjectAddr,
        reason: String,
    },
    #[error("{what} 0x{got:04X}, expected 0x{expected:04X}")]
    Mismatch {
        what: &'static str,
        got: u32,
        expected: u32,
    },
}

/// The result of a finished transfer: the value read (`None` for a write).
pub type Outcome = Result<Option<Vec<u8>>, SdoError>;

/// One transfer's conversation with its server: the wire's [`ClientTransfer`], and what its
/// end means for the transfer (a verified value, an error naming the object).
#[derive(Debug, Clone)]
pub struct Exchange {
    transfer: Transfer,
    client: ClientTransfer,
}

impl Exchange {
    /// Start the conversation of `transfer`: its initiate request goes into `frames`.
    pub fn start<F: embedded_can::Frame>(transfer: Transfer, frames: &mut Vec<F>) -> Exchange {
        let mut client = transfer.client();
        frames.push(request(transfer.node, client.start()));
        Exchange { transfer, client }
    }

    /// Try again after a lost frame: the initiate request again, or, past it (a repeated
    /// segment would break the toggle), the transfer again from its initiate, which ends the
    /// server's transfer in progress.
    pub fn retry<F: embedded_can::Frame>(&mut self, frames: &mut Vec<F>) {
        let payload = match self.client.retry() {
            Some(payload) => payload,
            None => {
                self.client = self.transfer.client();
                self.client.start()
            }
        };
        frames.push(request(self.transfer.node, payload));
    }

    /// Give up for want of an answer: the error, and into `frames` the abort of a segmented
    /// transfer under way (the server holds it until its own timeout otherwise).
    pub fn give_up<F: embedded_can::Frame>(
        &mut self,
        timeout: Duration,
        frames: &mut Vec<F>,
    ) -> SdoError {
        if self.client.retry().is_none() {
            if let Some(abort) = self.client.abort(AbortCode::TIMEOUT) {
                frames.push(request(self.transfer.node, abort));
            }
        }
        SdoError::Timeout {
            action: self.transfer.action(),
            addr: self.transfer.addr,
            timeout_ms: timeout.as_millis().min(u128::from(u32::MAX)) as u32,
            attempts: SDO_ATTEMPTS,
        }
    }

    /// Take the server's response `payload`: the next request (or the abort the client owes)
    /// goes into `frames`. A late answer to an earlier transfer (another object, or an
    /// initiate response this step does not wait for, as an earlier read's duplicate answer
    /// arriving while the same object is written) is not this one's: ignored, nothing sent.
    pub fn on_response<F: embedded_can::Frame>(
        &mut self,
        payload: &[u8],
        frames: &mut Vec<F>,
    ) -> Answered {
        let t = &self.transfer;
        if !self.client.awaits(payload) {
            return Answered::NotThis;
        }
        let action = t.action();
        let value = match self.client.on_response(payload) {
            Step::Send(next) => {
                frames.push(request(t.node, next));
                return Answered::Continues;
            }
            Step::Done(value) => value,
            Step::Failed { error, abort } => {
                if let Some(abort) = abort {
                    frames.push(request(t.node, abort));
                }
                return Answered::Ended(Err(failure(action, t.addr, error)));
            }
        };
        Answered::Ended(match (&t.kind, value) {
            (TransferKind::Write(_), _) => Ok(None),
            (_, None) => Err(SdoError::Answer {
                action,
                addr: t.addr,
                reason: "the server answered without data".into(),
            }),
            (TransferKind::Read, Some(data)) => Ok(Some(data)),
            (&TransferKind::Verify { expected, what }, Some(data)) => match exact_u32(&data) {
                Ok(got) if got == expected => Ok(Some(data)),
                Ok(got) => Err(SdoError::Mismatch {
                    what,
                    got,
                    expected,
                }),
                Err(code) => Err(SdoError::Answer {
                    action,
                    addr: t.addr,
                    reason: format!("{what}: {code}"),
                }),
            },
        })
    }
}

/// What a response did to a transfer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answered {
    /// It answers another transfer.
    NotThis,
    /// It answered a segment; the next request went out.
    Continues,
    /// The transfer ended.
    Ended(Outcome),
}

/// The request frame carrying `payload` to `server`.
fn request<F: embedded_can::Frame>(server: NodeId, payload: [u8; LEN]) -> F {
    protocol::frame::classic(CobId::sdo_rx(server), &payload)
}

/// A value of exactly four bytes as a u32; the abort a server would give another length.
fn exact_u32(data: &[u8]) -> Result<u32, AbortCode> {
    match <[u8; 4]>::try_from(data) {
        Ok(raw) => Ok(u32::from_le_bytes(raw)),
        Err(_) if data.len() > 4 => Err(AbortCode::LENGTH_TOO_HIGH),
        Err(_) => Err(AbortCode::LENGTH_TOO_LOW),
    }
}

/// The error of a transfer the wire's state machine ended: the server's abort, or how the
/// server broke the protocol with the abort the client sent for it.
fn failure(action: &'static str, addr: ObjectAddr, error: TransferError) -> SdoError {
    match error {
        TransferError::Aborted(code) => SdoError::Abort {
            action,
            addr,
            code: code.0,
            description: code.description().unwrap_or("unknown abort code"),
        },
        other => SdoError::Answer {
            action,
            addr,
            reason: match other.abort_code() {
                Some(code) => format!("{other} (the client aborted with 0x{:08X})", code.0),
                None => other.to_string(),
            },
        },
    }
}

/// A transfer that finished, with the caller's tag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Done {
    /// The tag given to [`SdoClient::submit`].
    pub tag: u32,
    /// The transfer.
    pub transfer: Transfer,
    /// Its outcome.
    pub outcome: Outcome,
}

#[derive(Debug, Clone)]
struct Outstanding {
    tag: u32,
    exchange: Exchange,
    attempt: u32,
    deadline: Duration,
}

#[derive(Debug, Clone)]
struct Server {
    node: NodeId,
    outstanding: Option<Outstanding>,
    queued: VecDeque<(u32, Transfer)>,
}

/// SDO transfers of any length to any number of servers, one outstanding per server.
#[derive(Debug, Clone)]
pub struct SdoClient {
    /// How long one attempt waits for its answer (each segment's answer, too).
    pub timeout: Duration,
    servers: Vec<Server>,
}

impl SdoClient {
    /// A client with nothing to do.
    pub fn new(timeout: Duration) -> SdoClient {
        SdoClient {
            timeout,
            servers: Vec::new(),
        }
    }

    /// Queue `transfer` under `tag` at `t`; the request goes into `frames` at once when its
    /// server has nothing outstanding.
    pub fn submit<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        tag: u32,
        transfer: Transfer,
        frames: &mut Vec<F>,
    ) {
        let timeout = self.timeout;
        let server = match self.servers.iter().position(|s| s.node == transfer.node) {
            Some(i) => &mut self.servers[i],
            None => {
                self.servers.push(Server {
                    node: transfer.node,
                    outstanding: None,
                    queued: VecDeque::new(),
                });
                self.servers.last_mut().expect("just pushed")
            }
        };
        server.queued.push_back((tag, transfer));
        server.start_next(t, timeout, frames);
    }

    /// Feed the response `payload` of `node` received at `t`: the transfer it finishes, if
    /// any. The next segment request, an abort the client owes, or the server's next transfer
    /// go into `frames`. Responses nobody waits for are ignored.
    pub fn on_response<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        node: NodeId,
        payload: &[u8],
        frames: &mut Vec<F>,
    ) -> Option<Done> {
        let timeout = self.timeout;
        let server = self.servers.iter_mut().find(|s| s.node == node)?;
        let current = server.outstanding.as_mut()?;
        let outcome = match current.exchange.on_response(payload, frames) {
            Answered::NotThis => return None,
            Answered::Continues => {
                // The next segment has its own time to be answered.
                current.deadline = t + timeout;
                return None;
            }
            Answered::Ended(outcome) => outcome,
        };
        let current = server.outstanding.take()?;
        server.start_next(t, timeout, frames);
        self.servers.retain(Server::is_busy);
        Some(Done {
            tag: current.tag,
            transfer: current.exchange.transfer,
            outcome,
        })
    }

    /// Retry or give up the transfers whose answer is overdue at `t`: requests sent again go
    /// into `frames`, transfers given up into `done`.
    pub fn poll<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        frames: &mut Vec<F>,
        done: &mut Vec<Done>,
    ) {
        if self.servers.is_empty() {
            return;
        }
        let timeout = self.timeout;
        for server in &mut self.servers {
            let Some(current) = server.outstanding.as_mut().filter(|o| t >= o.deadline) else {
                continue;
            };
            if current.attempt < SDO_ATTEMPTS {
                current.attempt += 1;
                current.deadline = t + timeout;
                current.exchange.retry(frames);
                continue;
            }
            let error = current.exchange.give_up(timeout, frames);
            let Some(current) = server.outstanding.take() else {
                continue;
            };
            done.push(Done {
                tag: current.tag,
                transfer: current.exchange.transfer,
                outcome: Err(error),
            });
            server.start_next(t, timeout, frames);
        }
        self.servers.retain(Server::is_busy);
    }

    /// Drop what is outstanding and queued for `node` (it rebooted: nothing will answer).
    pub fn cancel(&mut self, node: NodeId) {
        self.servers.retain(|s| s.node != node);
    }

    /// When [`SdoClient::poll`] must run next.
    pub fn next_deadline(&self) -> Option<Duration> {
        self.servers
            .iter()
            .filter_map(|s| s.outstanding.as_ref().map(|o| o.deadline))
            .min()
    }
}

impl Server {
    /// Whether the server has a transfer outstanding (idle servers are dropped: the client
    /// costs nothing between configurations).
    fn is_busy(&self) -> bool {
        self.outstanding.is_some()
    }

    fn start_next<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        timeout: Duration,
        frames: &mut Vec<F>,
    ) {
        if self.outstanding.is_some() {
            return;
        }
        let Some((tag, transfer)) = self.queued.pop_front() else {
            return;
        };
        self.outstanding = Some(Outstanding {
            tag,
            exchange: Exchange::start(transfer, frames),
            attempt: 1,
            deadline: t + timeout,
        });
    }
}
