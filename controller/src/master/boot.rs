//! The boot of the rig as named steps, in the order of CiA 302-2's boot-slave process (pure).
//!
//! 1. **Await node**: every node's boot-up or heartbeat; a node that stays silent gets an NMT
//!    reset communication (it then sends its boot-up again), until the boot timeout.
//! 2. Per node, in the order cart encoder, pendulum encoder, drive: **check device type**
//!    (0x1000) and **check identity** (0x1018 vendor id, product code) against the expected
//!    values, each skipped when nothing is expected; then **configure**: the node's list of SDO
//!    transfers, computed from the configuration by [`configuration`].
//! 3. **Start**: NMT start to every node. Error control (heartbeat consumption) is the run
//!    phase's from then on.
//!
//! Every SDO step is a list of [`Transfer`]s run one after the other by the same mechanism, so
//! a longer configuration (every PDO written and read back) only computes a longer list. A node
//! that fails a step is reported with the step. This module decides; it never sends: frames
//! go out through the master's actions.

use std::fmt;
use std::time::Duration;

use protocol::NodeId;
use protocol::od;
use protocol::sdo::SdoData;

use super::nodes::{NodeEvent, NodeTable};
use super::sdo::{Done, SdoClient, Transfer};
use super::{Ids, MasterError};
use crate::plan::Plan;

/// A step of a node's boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BootStep {
    /// Wait for the node's boot-up or heartbeat.
    AwaitNode,
    /// Compare the device type (0x1000) with the expected one.
    CheckDeviceType,
    /// Compare the identity (0x1018) with the expected one.
    CheckIdentity,
    /// Write (and read back) the node's configuration.
    Configure,
    /// NMT start.
    Start,
}

impl fmt::Display for BootStep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BootStep::AwaitNode => "await node",
            BootStep::CheckDeviceType => "check device type",
            BootStep::CheckIdentity => "check identity",
            BootStep::Configure => "configure",
            BootStep::Start => "start",
        })
    }
}

/// What a node is expected to report; `None` skips the check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Expected {
    /// Device type (0x1000), all 32 bits.
    pub device_type: Option<u32>,
    /// Vendor id (0x1018:01).
    pub vendor_id: Option<u32>,
    /// Product code (0x1018:02).
    pub product_code: Option<u32>,
}

/// What each node of the rig is expected to report (nothing by default: no checks).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Expectations {
    pub drive: Expected,
    pub cart_encoder: Expected,
    pub pendulum_encoder: Expected,
}

/// One SDO transfer of the boot, with the step it belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Job {
    /// The step.
    pub step: BootStep,
    /// The transfer.
    pub transfer: Transfer,
}

/// The check transfers of `node` for what is expected of it.
pub fn checks(node: NodeId, expected: &Expected) -> Vec<Job> {
    let job = |step, addr, what, value: Option<u32>| {
        value.map(|v| Job {
            step,
            transfer: Transfer::verify(node, addr, what, v),
        })
    };
    [
        job(
            BootStep::CheckDeviceType,
            od::DEVICE_TYPE.sub(0),
            "device type",
            expected.device_type,
        ),
        job(
            BootStep::CheckIdentity,
            od::IDENTITY_VENDOR_ID,
            "vendor",
            expected.vendor_id,
        ),
        job(
            BootStep::CheckIdentity,
            od::IDENTITY_PRODUCT_CODE,
            "product code",
            expected.product_code,
        ),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// The configuration of `node` (one of the rig's): encoders get their heartbeat producer and
/// preset; the drive its heartbeat producer, mode of operation, RPDO deadline, target 0, and
/// last our heartbeat in its consumer (from then on it watches us).
pub fn configuration(config: &rig::Config, plan: &Plan, ids: Ids, node: NodeId) -> Vec<Transfer> {
    let hb_ms = config.timing.heartbeat_period_ms;
    let heartbeat = Transfer::write(
        node,
        od::PRODUCER_HEARTBEAT_TIME.sub(0),
        SdoData::u16(hb_ms),
    );
    if node != ids.drive {
        let preset = if node == ids.cart {
            plan.preset_counts[0]
        } else {
            plan.preset_counts[1]
        };
        return vec![
            heartbeat,
            Transfer::write(node, od::PRESET_VALUE.sub(0), SdoData::i32(preset)),
        ];
    }
    let consumer =
        (u32::from(ids.controller.get()) << 16) | u32::from(config.timing.heartbeat_timeout_ms);
    vec![
        heartbeat,
        Transfer::write(
            node,
            od::MODES_OF_OPERATION.sub(0),
            SdoData::i8(i8::from(plan.mode)),
        ),
        Transfer::write(
            node,
            od::RPDO1_EVENT_TIMER,
            SdoData::u16(config.timing.rpdo_timeout_ms() as u16),
        ),
        Transfer::write(node, plan.target_object.sub(0), SdoData::i32(0)),
        Transfer::write(
            node,
            od::CONSUMER_HEARTBEAT_TIME.sub(1),
            SdoData::u32(consumer),
        ),
    ]
}

/// Every SDO transfer of the boot, node after node: checks, then configuration.
pub fn jobs(config: &rig::Config, plan: &Plan, ids: Ids, expect: &Expectations) -> Vec<Job> {
    let mut jobs = Vec::new();
    for (node, expected) in [
        (ids.cart, &expect.cart_encoder),
        (ids.pendulum, &expect.pendulum_encoder),
        (ids.drive, &expect.drive),
    ] {
        jobs.extend(checks(node, expected));
        jobs.extend(
            configuration(config, plan, ids, node)
                .into_iter()
                .map(|transfer| Job {
                    step: BootStep::Configure,
                    transfer,
                }),
        );
    }
    jobs
}

/// Where the boot is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Waiting for every node; a silent one is reset at `next_reset`.
    AwaitNodes {
        deadline: Duration,
        next_reset: Duration,
    },
    /// Running job `current` of the list.
    Transfers { current: usize },
    /// Every job done: the nodes are to be started.
    Done,
}

/// How a call moved the boot on.
#[derive(Debug)]
pub enum Progress {
    /// Nothing to report.
    Pending,
    /// Every node is present: the transfers are to begin ([`Boot::begin`]).
    Present,
    /// Every transfer is done: start the nodes.
    Done,
    /// A node failed a step.
    Failed(MasterError),
}

/// The boot steps before the nodes are started.
#[derive(Debug, Clone)]
pub struct Boot {
    state: State,
    jobs: Vec<Job>,
    boot_timeout_ms: u32,
    reset_interval: Duration,
}

impl Boot {
    /// A boot that runs `jobs` once every node is present; it waits `boot_timeout_ms` from time
    /// 0 for them, resetting a silent one every `reset_interval`.
    pub fn new(jobs: Vec<Job>, boot_timeout_ms: u32, reset_interval: Duration) -> Boot {
        Boot {
            state: State::AwaitNodes {
                deadline: Duration::from_millis(boot_timeout_ms.into()),
                next_reset: reset_interval,
            },
            jobs,
            boot_timeout_ms,
            reset_interval,
        }
    }

    /// A node event at `t` (the table already holds it).
    pub fn on_event<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        event: Option<NodeEvent>,
        table: &NodeTable,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Progress {
        match (self.state, event) {
            (State::AwaitNodes { .. }, _) if table.first_unseen().is_none() => Progress::Present,
            (State::Transfers { current }, Some(NodeEvent::BootUp(node))) => {
                // A node that rebooted lost what it was given: its steps again, from the first.
                let Some(first) = self.jobs.iter().position(|j| j.transfer.node == node) else {
                    return Progress::Pending;
                };
                if first <= current {
                    sdo.cancel(self.jobs[current].transfer.node);
                    sdo.cancel(node);
                    self.submit(t, first, sdo, frames);
                }
                Progress::Pending
            }
            _ => Progress::Pending,
        }
    }

    /// Every node is present at `t`: run the transfers (or be done at once without any).
    pub fn begin<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Progress {
        self.submit(t, 0, sdo, frames)
    }

    fn submit<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        index: usize,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Progress {
        match self.jobs.get(index) {
            Some(job) => {
                self.state = State::Transfers { current: index };
                sdo.submit(t, index as u32, job.transfer, frames);
                Progress::Pending
            }
            None => {
                self.state = State::Done;
                Progress::Done
            }
        }
    }

    /// A transfer finished at `t`.
    pub fn on_done<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        done: Done,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Progress {
        let State::Transfers { current } = self.state else {
            return Progress::Pending;
        };
        if done.tag as usize != current {
            return Progress::Pending;
        }
        match done.outcome {
            Ok(_) => self.submit(t, current + 1, sdo, frames),
            Err(error) => Progress::Failed(MasterError::Step {
                node: done.transfer.node.get(),
                step: self.jobs[current].step,
                error,
            }),
        }
    }

    /// The timers at `t`: the boot timeout, and the reset of a silent node (into `frames`).
    pub fn poll<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        table: &NodeTable,
        frames: &mut Vec<F>,
    ) -> Progress {
        let State::AwaitNodes {
            deadline,
            next_reset,
        } = self.state
        else {
            return Progress::Pending;
        };
        let Some(silent) = table.first_unseen() else {
            return Progress::Present;
        };
        if t >= deadline {
            return Progress::Failed(MasterError::NoBoot {
                node: silent.get(),
                timeout_ms: self.boot_timeout_ms,
            });
        }
        if t >= next_reset {
            let nmt = protocol::nmt::NmtRepr {
                command: protocol::nmt::NmtCommand::ResetCommunication,
                target: Some(silent),
            };
            frames.push(nmt.to_frame());
            self.state = State::AwaitNodes {
                deadline,
                next_reset: t + self.reset_interval,
            };
        }
        Progress::Pending
    }

    /// When [`Boot::poll`] must run next (the SDO client has its own deadlines).
    pub fn next_deadline(&self) -> Option<Duration> {
        match self.state {
            State::AwaitNodes {
                deadline,
                next_reset,
            } => Some(deadline.min(next_reset)),
            _ => None,
        }
    }
}
