//! One node's configuration step: the commissioning conversation of [`crate::commission`]
//! moved over the master's SDO client (pure).
//!
//! The boot runs one of these per node after its checks; the run phase runs the drive's again
//! when a drive that rebooted is to be enabled again. Either way the conversation starts from
//! its first read, so a node that lost what it was given is brought back in full.
//!
//! A preview ([`Configure::preview`], `controller probe --plan`) runs the same conversation
//! with its writes kept here instead of sent: a read of an object it wrote is answered with
//! the value written, every other read goes to the node. It sends nothing but uploads.

use std::fmt;
use std::time::Duration;

use protocol::NodeId;
use protocol::od::ObjectAddr;
use protocol::sdo::{AbortCode, SdoData};

use super::sdo::{Done, SdoClient, SdoError, Transfer};
use crate::commission::{self, CommissionError, Commissioning, NodePlan, Reply, Tally};

/// Why a configuration step failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigureError {
    /// A transfer went unanswered or broke the protocol.
    Sdo(SdoError),
    /// The node refused or did not keep what the plan needs.
    Commission(CommissionError),
}

impl fmt::Display for ConfigureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigureError::Sdo(e) => write!(f, "{e}"),
            ConfigureError::Commission(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ConfigureError {}

/// One node's configuration in progress.
#[derive(Debug, Clone)]
pub struct Configure {
    plan: NodePlan,
    conversation: Commissioning,
    /// The tag of this step's transfers in the SDO client.
    tag: u32,
    /// A preview's writes, in the order made, the last value of each object only; `None`
    /// when the writes go to the node.
    kept: Option<Vec<(ObjectAddr, SdoData)>>,
}

impl Configure {
    /// The configuration step that brings a node to `plan`, its transfers tagged `tag`.
    pub fn new(plan: NodePlan, tag: u32) -> Configure {
        Configure {
            conversation: Commissioning::new(&plan),
            plan,
            tag,
            kept: None,
        }
    }

    /// The same conversation with the writes kept instead of sent ([`Configure::writes`]).
    pub fn preview(plan: NodePlan, tag: u32) -> Configure {
        Configure {
            kept: Some(Vec::new()),
            ..Configure::new(plan, tag)
        }
    }

    /// The writes a preview kept, in order; empty when the writes went to the node.
    pub fn writes(&self) -> &[(ObjectAddr, SdoData)] {
        self.kept.as_deref().unwrap_or_default()
    }

    /// The node configured.
    pub fn node(&self) -> NodeId {
        self.plan.node
    }

    /// Start (or start again) from the first setting at `t`; `Some` when it ended at once.
    pub fn start<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Option<Result<Tally, ConfigureError>> {
        self.conversation = Commissioning::new(&self.plan);
        if let Some(kept) = &mut self.kept {
            kept.clear();
        }
        self.advance(t, None, sdo, frames)
    }

    /// A transfer finished: the next one goes out, or the step ends (`Some`). Transfers of
    /// other steps are not this one's (`None`).
    pub fn on_done<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        done: &Done,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Option<Result<Tally, ConfigureError>> {
        if done.tag != self.tag {
            return None;
        }
        let reply = match &done.outcome {
            Ok(Some(data)) => Reply::Data(data.clone()),
            Ok(None) => Reply::Written,
            Err(SdoError::Abort { code, .. }) => Reply::Abort(AbortCode(*code)),
            Err(other) => return Some(Err(ConfigureError::Sdo(other.clone()))),
        };
        self.advance(t, Some(reply), sdo, frames)
    }

    fn advance<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        reply: Option<Reply>,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Option<Result<Tally, ConfigureError>> {
        let mut reply = reply;
        loop {
            let node = self.plan.node;
            let transfer = match self.conversation.next(reply.take()) {
                commission::Next::Transfer(commission::Transfer::Download(addr, data)) => {
                    if let Some(kept) = &mut self.kept {
                        kept.retain(|(a, _)| *a != addr);
                        kept.push((addr, data));
                        reply = Some(Reply::Written);
                        continue;
                    }
                    Transfer::write(node, addr, data.as_bytes().to_vec())
                }
                commission::Next::Transfer(commission::Transfer::Upload(addr)) => {
                    let written = self.kept.iter().flatten().find(|(a, _)| *a == addr);
                    if let Some((_, data)) = written {
                        reply = Some(Reply::Data(data.as_bytes().to_vec()));
                        continue;
                    }
                    Transfer::read(node, addr)
                }
                commission::Next::Done(tally) => return Some(Ok(tally)),
                commission::Next::Failed(error) => {
                    return Some(Err(ConfigureError::Commission(error)));
                }
            };
            sdo.submit(t, self.tag, transfer, frames);
            return None;
        }
    }
}
