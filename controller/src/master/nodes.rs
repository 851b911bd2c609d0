//! What the master knows of the nodes it supervises, and what it received (pure).
//!
//! [`NodeTable`] folds received messages into each node's NMT state and last sign of life
//! (heartbeat or boot-up) and answers "who has gone silent" at a given time. It never decides
//! what to do about it: the boot steps and the run phase do.

use std::time::Duration;

use protocol::NodeId;
use protocol::catalogue::{Catalogue, Message};
use protocol::heartbeat::{HeartbeatRepr, NmtState};

/// What the master knows of one node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeStatus {
    /// Last NMT state reported by heartbeat or boot-up.
    pub state: Option<NmtState>,
    /// When the last heartbeat or boot-up arrived (time since the start of the run).
    pub last_seen: Option<Duration>,
}

/// Per-node status of the nodes the master supervises.
#[derive(Debug, Clone)]
pub struct NodeTable {
    nodes: Vec<(NodeId, NodeStatus)>,
}

/// Something a received frame told the master about a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeEvent {
    /// The node sent its boot-up message.
    BootUp(NodeId),
    /// The node sent an emergency with a non-zero error code.
    Emergency { node: NodeId, code: u16 },
}

impl NodeTable {
    /// A table of `nodes`, none seen yet.
    pub fn new(nodes: &[NodeId]) -> Self {
        NodeTable {
            nodes: nodes.iter().map(|&n| (n, NodeStatus::default())).collect(),
        }
    }

    /// Fold in one message received at `t`.
    pub fn observe(&mut self, t: Duration, message: &Message) -> Option<NodeEvent> {
        match *message {
            Message::Heartbeat(HeartbeatRepr { node, state }) => {
                let (_, status) = self.nodes.iter_mut().find(|(n, _)| *n == node)?;
                status.state = Some(state);
                status.last_seen = Some(t);
                (state == NmtState::BootUp).then_some(NodeEvent::BootUp(node))
            }
            Message::Emcy { node, emcy } => {
                self.nodes.iter().find(|(n, _)| *n == node)?;
                let code = emcy.code.0;
                (code != 0).then_some(NodeEvent::Emergency { node, code })
            }
            _ => None,
        }
    }

    /// The first node not seen yet.
    pub fn first_unseen(&self) -> Option<NodeId> {
        self.nodes
            .iter()
            .find(|(_, s)| s.last_seen.is_none())
            .map(|(n, _)| *n)
    }

    /// The first node whose last heartbeat is older than `timeout` at `t`.
    pub fn first_silent(&self, t: Duration, timeout: Duration) -> Option<NodeId> {
        self.nodes
            .iter()
            .find(|(_, s)| {
                s.last_seen
                    .is_some_and(|seen| t.saturating_sub(seen) > timeout)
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

impl RxCounters {
    /// Classify a received frame and count it.
    pub fn classify<F: embedded_can::Frame>(&mut self, cat: &Catalogue, frame: &F) -> Message {
        self.frames += 1;
        let message = cat.classify(frame);
        match message {
            Message::Unknown { .. } => self.unknown += 1,
            Message::Malformed { .. } => self.malformed += 1,
            _ => {}
        }
        message
    }
}

/// Kernel receive filters for exactly what the controller consumes: the drive's and encoders'
/// TPDOs, their SDO responses, heartbeats and emergencies. The drive's position (TPDO2) only
/// where it is the cart's position (`position_source`): else the kernel keeps it from the
/// controller, which spares the loop a wake-up per cycle.
pub fn filters(cat: &Catalogue, position_source: rig::PositionSource) -> Vec<bus::Filter> {
    let n = &cat.nodes;
    let mut ids = vec![
        cat.drive_tpdo1_cob_id(),
        cat.cart_encoder_tpdo1_cob_id(),
        cat.pendulum_encoder_tpdo1_cob_id(),
    ];
    if position_source == rig::PositionSource::Drive {
        ids.push(cat.drive_tpdo2_cob_id());
    }
    for node in [n.drive, n.cart_encoder, n.pendulum_encoder] {
        ids.extend([
            protocol::CobId::sdo_tx(node),
            protocol::CobId::heartbeat(node),
            protocol::CobId::emcy(node),
        ]);
    }
    ids.into_iter()
        .map(|c| bus::Filter::standard(c.raw()))
        .collect()
}

#[cfg(test)]
mod test {
    use super::*;

    fn id(n: u8) -> NodeId {
        NodeId::new(n).unwrap()
    }

    fn heartbeat(node: u8, state: NmtState) -> Message {
        Message::Heartbeat(HeartbeatRepr {
            node: id(node),
            state,
        })
    }

    #[test]
    fn a_boot_up_is_an_event_and_a_sign_of_life() {
        let mut table = NodeTable::new(&[id(1), id(2)]);
        assert_eq!(table.first_unseen(), Some(id(1)));
        let ms = Duration::from_millis;
        assert_eq!(
            table.observe(ms(5), &heartbeat(1, NmtState::BootUp)),
            Some(NodeEvent::BootUp(id(1)))
        );
        assert_eq!(
            table.observe(ms(6), &heartbeat(2, NmtState::Operational)),
            None
        );
        assert_eq!(table.first_unseen(), None);
        // Not supervised: ignored.
        assert_eq!(table.observe(ms(7), &heartbeat(9, NmtState::BootUp)), None);
        assert_eq!(table.first_silent(ms(105), ms(100)), None);
        assert_eq!(table.first_silent(ms(106), ms(100)), Some(id(1)));
    }

    #[test]
    fn the_drives_position_is_received_only_where_it_is_the_carts() {
        let cat = rig::Config::default().catalogue;
        let tpdo2 = bus::Filter::standard(cat.drive_tpdo2_cob_id().raw());
        for (source, wanted) in [
            (rig::PositionSource::Encoder, false),
            (rig::PositionSource::Drive, true),
        ] {
            let list = filters(&cat, source);
            assert_eq!(list.contains(&tpdo2), wanted, "{source:?}");
            // The rest is the same either way: TPDO1s, SDO responses, heartbeats, EMCYs.
            assert_eq!(list.len(), 12 + usize::from(wanted), "{source:?}");
        }
    }
}
