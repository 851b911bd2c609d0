//! The CANopen master's bookkeeping and its SDO client (over any [`bus::Bus`]).
//!
//! [`NodeTable`] is pure: it folds received messages into what the master knows of each node
//! (NMT state from heartbeats, boot-ups, emergencies) and answers "who has gone silent" for a
//! given time. [`SdoClient`] runs expedited transfers with a timeout; frames that arrive while
//! it waits are handed back so nothing is lost.

use std::time::Duration;

use bus::{Bus, Frame, Received};
use protocol::NodeId;
use protocol::catalogue::{Catalogue, Message};
use protocol::heartbeat::{HeartbeatRepr, NmtState};
use protocol::od::ObjectAddr;
use protocol::sdo::{AbortCode, SdoData, SdoRequest, SdoResponse};
use tokio::time::Instant;

/// An error of the master, naming node and object.
#[derive(Debug, thiserror::Error)]
pub enum MasterError {
    #[error("node {node}: no boot-up or heartbeat within {timeout_ms} ms")]
    NoBoot { node: u8, timeout_ms: u32 },
    #[error(
        "node {node}: SDO {action} of 0x{index:04X}:{sub:02X} aborted: 0x{code:08X} ({description})"
    )]
    SdoAbort {
        node: u8,
        action: &'static str,
        index: u16,
        sub: u8,
        code: u32,
        description: &'static str,
    },
    #[error(
        "node {node}: SDO {action} of 0x{index:04X}:{sub:02X}: no answer within {timeout_ms} ms"
    )]
    SdoTimeout {
        node: u8,
        action: &'static str,
        index: u16,
        sub: u8,
        timeout_ms: u32,
    },
    #[error("node {node}: SDO upload of 0x{index:04X}:{sub:02X}: {reason}")]
    SdoValue {
        node: u8,
        index: u16,
        sub: u8,
        reason: String,
    },
    #[error(
        "node {node}: drive did not reach operation enabled within {timeout_ms} ms (state {state})"
    )]
    EnableTimeout {
        node: u8,
        timeout_ms: u32,
        state: String,
    },
    #[error("bus {iface}: {source}")]
    Bus { iface: String, source: bus::Error },
}

/// What the master knows of one node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeStatus {
    /// Last NMT state reported by heartbeat or boot-up.
    pub state: Option<NmtState>,
    /// When the last heartbeat or boot-up arrived.
    pub last_seen: Option<Instant>,
    /// Boot-up messages seen.
    pub boot_ups: u32,
    /// Last emergency error code (0 = none or reset).
    pub last_emergency: Option<u16>,
}

/// Per-node status of the nodes the master supervises.
#[derive(Debug, Clone)]
pub struct NodeTable {
    nodes: Vec<(NodeId, NodeStatus)>,
}

/// Something a received frame told the master about a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeEvent {
    BootUp(NodeId),
    Emergency { node: NodeId, code: u16 },
}

impl NodeTable {
    /// A table of `nodes`, none seen yet.
    pub fn new(nodes: &[NodeId]) -> Self {
        NodeTable {
            nodes: nodes
                .iter()
                .map(|&n| {
                    (
                        n,
                        NodeStatus {
                            state: None,
                            last_seen: None,
                            boot_ups: 0,
                            last_emergency: None,
                        },
                    )
                })
                .collect(),
        }
    }

    fn entry(&mut self, node: NodeId) -> Option<&mut NodeStatus> {
        self.nodes
            .iter_mut()
            .find(|(n, _)| *n == node)
            .map(|(_, s)| s)
    }

    /// The status of `node`, if it is supervised.
    pub fn get(&self, node: NodeId) -> Option<&NodeStatus> {
        self.nodes.iter().find(|(n, _)| *n == node).map(|(_, s)| s)
    }

    /// Fold in one received message, received at `now()` (asked only for a heartbeat).
    pub fn observe(
        &mut self,
        now: impl FnOnce() -> Instant,
        message: &Message,
    ) -> Option<NodeEvent> {
        match *message {
            Message::Heartbeat(HeartbeatRepr { node, state }) => {
                let status = self.entry(node)?;
                status.state = Some(state);
                status.last_seen = Some(now());
                if state == NmtState::BootUp {
                    status.boot_ups += 1;
                    return Some(NodeEvent::BootUp(node));
                }
                None
            }
            Message::Emcy { node, emcy } => {
                let status = self.entry(node)?;
                let code = emcy.code.0;
                status.last_emergency = Some(code);
                (code != 0).then_some(NodeEvent::Emergency { node, code })
            }
            _ => None,
        }
    }

    /// Whether every node has been seen (boot-up or heartbeat).
    pub fn all_seen(&self) -> bool {
        self.nodes.iter().all(|(_, s)| s.last_seen.is_some())
    }

    /// The first node not seen yet.
    pub fn first_unseen(&self) -> Option<NodeId> {
        self.nodes
            .iter()
            .find(|(_, s)| s.last_seen.is_none())
            .map(|(n, _)| *n)
    }

    /// The first node whose heartbeat is older than `timeout` at `now`.
    pub fn first_silent(&self, now: Instant, timeout: Duration) -> Option<NodeId> {
        self.nodes
            .iter()
            .find(|(_, s)| {
                s.last_seen
                    .is_some_and(|t| now.saturating_duration_since(t) > timeout)
            })
            .map(|(n, _)| *n)
    }
}

/// Counters of what the master received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RxCounters {
    /// Frames received.
    pub frames: u64,
    /// Frames with an identifier the catalogue does not know (ignored).
    pub unknown: u64,
    /// Frames with a known identifier but a bad payload (ignored).
    pub malformed: u64,
}

/// How many times an SDO transfer is tried before its node counts as not answering.
pub const SDO_ATTEMPTS: u32 = 3;

/// An expedited SDO client bound to one bus.
pub struct SdoClient<'a, B: Bus> {
    pub bus: &'a mut B,
    pub catalogue: &'a Catalogue,
    pub timeout: Duration,
    /// Frames received while waiting for an answer, for the caller to process.
    pub backlog: &'a mut Vec<Received>,
    /// The master's own heartbeat, kept going while the client waits (a slow configuration
    /// must not look like a dead master to the drive's heartbeat consumer).
    pub heartbeat: Option<Heartbeat>,
}

/// A heartbeat producer the SDO client services while it waits.
#[derive(Debug, Clone, Copy)]
pub struct Heartbeat {
    pub frame: Frame,
    pub period: Duration,
    pub next: Instant,
}

impl<B: Bus> SdoClient<'_, B> {
    async fn send(&mut self, frame: &Frame) -> Result<(), MasterError> {
        self.bus
            .send(frame)
            .await
            .map_err(|source| MasterError::Bus {
                iface: self.bus.name().to_string(),
                source,
            })
    }

    /// Write `data` to `addr` of `node`.
    ///
    /// # Errors
    /// An abort from the server, no answer in time, or a bus error.
    pub async fn download(
        &mut self,
        node: NodeId,
        addr: ObjectAddr,
        data: SdoData,
    ) -> Result<(), MasterError> {
        self.transfer(node, SdoRequest::Download { addr, data }, "download")
            .await
            .map(|_| ())
    }

    /// Read `addr` of `node`.
    ///
    /// # Errors
    /// An abort from the server, no answer in time, or a bus error.
    pub async fn upload(&mut self, node: NodeId, addr: ObjectAddr) -> Result<SdoData, MasterError> {
        self.transfer(node, SdoRequest::Upload { addr }, "upload")
            .await?
            .ok_or_else(|| MasterError::SdoValue {
                node: node.get(),
                index: addr.index.0,
                sub: addr.sub,
                reason: "the server answered without data".into(),
            })
    }

    /// One transfer, repeated after a timeout up to [`SDO_ATTEMPTS`] times: a lost request or
    /// response on a noisy bus is not a dead node. An abort is final.
    async fn transfer(
        &mut self,
        node: NodeId,
        request: SdoRequest,
        action: &'static str,
    ) -> Result<Option<SdoData>, MasterError> {
        let mut attempt = 1;
        loop {
            match self.transfer_once(node, request, action).await {
                Err(MasterError::SdoTimeout { .. }) if attempt < SDO_ATTEMPTS => attempt += 1,
                other => return other,
            }
        }
    }

    async fn transfer_once(
        &mut self,
        node: NodeId,
        request: SdoRequest,
        action: &'static str,
    ) -> Result<Option<SdoData>, MasterError> {
        let addr = request.addr();
        let iface = self.bus.name().to_string();
        let frame: Frame = request.to_frame(node);
        self.send(&frame).await?;
        let deadline = Instant::now() + self.timeout;
        loop {
            let wake = self.heartbeat.map_or(deadline, |h| h.next.min(deadline));
            let received = match tokio::time::timeout_at(wake, self.bus.recv()).await {
                Err(_) if Instant::now() < deadline => {
                    if let Some(h) = self.heartbeat.as_mut() {
                        h.next += h.period;
                        let frame = h.frame;
                        self.send(&frame).await?;
                    }
                    continue;
                }
                Err(_) => {
                    return Err(MasterError::SdoTimeout {
                        node: node.get(),
                        action,
                        index: addr.index.0,
                        sub: addr.sub,
                        timeout_ms: self.timeout.as_millis() as u32,
                    });
                }
                Ok(Err(source)) => return Err(MasterError::Bus { iface, source }),
                Ok(Ok(r)) => r,
            };
            if let Message::SdoResponse {
                node: from,
                response,
            } = self.catalogue.classify(&received.frame)
            {
                if from == node && response.addr() == addr {
                    return match response {
                        SdoResponse::Abort { code, .. } => Err(abort(node, action, addr, code)),
                        other => match other.answer_to(&request) {
                            Ok(data) => Ok(data),
                            Err(e) => Err(MasterError::SdoValue {
                                node: node.get(),
                                index: addr.index.0,
                                sub: addr.sub,
                                reason: format!("{e:?}"),
                            }),
                        },
                    };
                }
            }
            self.backlog.push(received);
        }
    }
}

fn abort(node: NodeId, action: &'static str, addr: ObjectAddr, code: AbortCode) -> MasterError {
    MasterError::SdoAbort {
        node: node.get(),
        action,
        index: addr.index.0,
        sub: addr.sub,
        code: code.0,
        description: code.description().unwrap_or("unknown abort code"),
    }
}
