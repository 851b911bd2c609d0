//! The master's SDO client, sans I/O: transfers in, request frames and results out.
//!
//! [`SdoClient`] keeps a queue of transfers per server node with one outstanding at a time,
//! sends each request again after [`SdoClient::timeout`] up to [`SDO_ATTEMPTS`] times (a lost
//! request or response on a noisy bus is not a dead node) and turns aborts and unexpected
//! answers into an [`SdoError`] naming the object. It never reads a clock (times are arguments)
//! and never touches a bus: the caller sends the frames it returns and feeds it the responses.
//! How one transfer talks to its server lives in [`Exchange`] alone (expedited today), so that
//! other transfer types change that type and nothing else.

use std::collections::VecDeque;
use std::time::Duration;

use protocol::NodeId;
use protocol::od::ObjectAddr;
use protocol::sdo::{AbortCode, SdoData, SdoRequest, SdoResponse};

/// How many times an SDO transfer is tried before its node counts as not answering.
pub const SDO_ATTEMPTS: u32 = 3;

/// What a transfer does with its object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransferKind {
    /// Write the value.
    Write(SdoData),
    /// Read the value.
    Read,
    /// Read the value and require it to be `expected` (as u32); `what` names the value in the
    /// error (`vendor 0x1234, expected 0x0E7D`).
    Verify { expected: u32, what: &'static str },
}

/// One SDO transfer: an object of a node, and what to do with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
    pub fn write(node: NodeId, addr: ObjectAddr, data: SdoData) -> Transfer {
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
pub type Outcome = Result<Option<SdoData>, SdoError>;

/// One transfer's conversation with its server: the request, and how an answer ends it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    transfer: Transfer,
}

impl Exchange {
    /// The conversation of `transfer`.
    pub fn new(transfer: Transfer) -> Exchange {
        Exchange { transfer }
    }

    /// The request that starts (or restarts) the transfer.
    pub fn request(&self) -> SdoRequest {
        let addr = self.transfer.addr;
        match self.transfer.kind {
            TransferKind::Write(data) => SdoRequest::Download { addr, data },
            TransferKind::Read | TransferKind::Verify { .. } => SdoRequest::Upload { addr },
        }
    }

    /// The outcome `response` gives the transfer; `None` when it answers something else.
    pub fn on_response(&self, response: &SdoResponse) -> Option<Outcome> {
        let t = &self.transfer;
        if response.addr() != t.addr {
            return None;
        }
        let action = t.action();
        let data = match response.answer_to(&self.request()) {
            Err(protocol::sdo::ClientError::Aborted(code)) => {
                return Some(Err(abort(action, t.addr, code)));
            }
            Err(e) => {
                return Some(Err(SdoError::Answer {
                    action,
                    addr: t.addr,
                    reason: e.to_string(),
                }));
            }
            Ok(data) => data,
        };
        Some(match (t.kind, data) {
            (TransferKind::Write(_), _) => Ok(None),
            (_, None) => Err(SdoError::Answer {
                action,
                addr: t.addr,
                reason: "the server answered without data".into(),
            }),
            (TransferKind::Read, Some(data)) => Ok(Some(data)),
            (TransferKind::Verify { expected, what }, Some(data)) => match data.to_u32() {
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

fn abort(action: &'static str, addr: ObjectAddr, code: AbortCode) -> SdoError {
    SdoError::Abort {
        action,
        addr,
        code: code.0,
        description: code.description().unwrap_or("unknown abort code"),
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

/// Expedited SDO transfers to any number of servers, one outstanding per server.
#[derive(Debug, Clone)]
pub struct SdoClient {
    /// How long one attempt waits for its answer.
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

    /// Feed a response of `node` received at `t`: the transfer it finishes, if any (the
    /// server's next request goes into `frames`). Responses nobody waits for are ignored.
    pub fn on_response<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        node: NodeId,
        response: &SdoResponse,
        frames: &mut Vec<F>,
    ) -> Option<Done> {
        let timeout = self.timeout;
        let server = self.servers.iter_mut().find(|s| s.node == node)?;
        let current = server.outstanding.as_ref()?;
        let outcome = current.exchange.on_response(response)?;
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
                frames.push(current.exchange.request().to_frame(server.node));
                continue;
            }
            let transfer = current.exchange.transfer;
            done.push(Done {
                tag: current.tag,
                transfer,
                outcome: Err(SdoError::Timeout {
                    action: transfer.action(),
                    addr: transfer.addr,
                    timeout_ms: timeout.as_millis().min(u128::from(u32::MAX)) as u32,
                    attempts: SDO_ATTEMPTS,
                }),
            });
            server.outstanding = None;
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
        let exchange = Exchange::new(transfer);
        frames.push(exchange.request().to_frame(self.node));
        self.outstanding = Some(Outstanding {
            tag,
            exchange,
            attempt: 1,
            deadline: t + timeout,
        });
    }
}
