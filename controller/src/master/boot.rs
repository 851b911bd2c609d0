//! The boot of the rig as named steps, in the order of CiA 302-2's boot-slave process (pure).
//!
//! 1. **Await node**: every node's boot-up or heartbeat; a node that stays silent gets an NMT
//!    reset communication (it then sends its boot-up again), until the boot timeout.
//! 2. Per node, in the order cart encoder, pendulum encoder, drive: **check device type**
//!    (0x1000) and **check identity** (0x1018 vendor id, product code) against the expected
//!    values, each skipped when nothing is expected; then **configure**: the node's
//!    commissioning (every PDO the catalogue uses written in CiA 301's order, the unused ones
//!    disabled, SYNC, heartbeats, mode, target; only what differs is written, and every write
//!    is read back — [`crate::commission`]).
//! 3. **Start**: NMT start to every node. Error control (heartbeat consumption) is the run
//!    phase's from then on.
//!
//! The checks are single transfers; the configuration is a conversation whose next transfer
//! depends on what the node answered. A node that fails a step is reported with the step. This module decides; it never sends: frames
//! go out through the master's actions.

use std::fmt;
use std::time::Duration;

use protocol::NodeId;
use protocol::od;

use super::MasterError;
use super::configure::{Configure, ConfigureError};
use super::nodes::{NodeEvent, NodeTable};
use super::sdo::{Done, SdoClient, SdoError, Transfer};
use crate::commission::{self, CommissionError, NodePlan, Targets};
use crate::plan::Plan;

/// Why a node failed a step of its boot.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StepError {
    #[error("{0}")]
    Sdo(SdoError),
    #[error("{0}")]
    Commission(CommissionError),
}

impl From<ConfigureError> for StepError {
    fn from(error: ConfigureError) -> StepError {
        match error {
            ConfigureError::Sdo(e) => StepError::Sdo(e),
            ConfigureError::Commission(e) => StepError::Commission(e),
        }
    }
}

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
#[derive(Debug, Clone, PartialEq, Eq)]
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

/// What the master knows of the devices beyond the configuration: how many PDOs of each
/// direction the drive, the cart encoder and the pendulum encoder have (from their device
/// descriptions; CiA 301's predefined connection set, 4 and 4, when none is given).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceFacts {
    pub pdo_counts: [(u16, u16); 3],
}

impl Default for DeviceFacts {
    fn default() -> Self {
        DeviceFacts {
            pdo_counts: [(4, 4); 3],
        }
    }
}

/// The commissioning plans of the drive, the cart encoder and the pendulum encoder.
pub fn plans(config: &rig::Config, plan: &Plan, facts: &DeviceFacts) -> [NodePlan; 3] {
    let timing = &config.timing;
    commission::plan(
        &config.catalogue,
        &Targets {
            heartbeat_period_ms: timing.heartbeat_period_ms,
            heartbeat_timeout_ms: timing.heartbeat_timeout_ms,
            rpdo_deadline_ms: u16::try_from(timing.rpdo_timeout_ms()).unwrap_or(u16::MAX),
            mode: i8::from(plan.mode),
            target: plan.target_object.sub(0),
            preset_counts: plan.preset_counts,
            pdo_counts: facts.pdo_counts,
        },
    )
}

/// One step of the boot over SDO.
#[derive(Debug, Clone)]
pub enum Task {
    /// A single check.
    Check(Job),
    /// A node's configuration.
    Configure(Configure),
}

impl Task {
    fn node(&self) -> NodeId {
        match self {
            Task::Check(job) => job.transfer.node,
            Task::Configure(c) => c.node(),
        }
    }

    fn step(&self) -> BootStep {
        match self {
            Task::Check(job) => job.step,
            Task::Configure(_) => BootStep::Configure,
        }
    }
}

/// Every SDO step of the boot, node after node (cart encoder, pendulum encoder, drive: the
/// drive last, so that its heartbeat consumer starts watching the master just before the
/// run): checks, then the configuration.
pub fn tasks(
    config: &rig::Config,
    plan: &Plan,
    expect: &Expectations,
    facts: &DeviceFacts,
) -> Vec<Task> {
    let [drive, cart, pendulum] = plans(config, plan, facts);
    let mut tasks = Vec::new();
    for (node_plan, expected) in [
        (cart, &expect.cart_encoder),
        (pendulum, &expect.pendulum_encoder),
        (drive, &expect.drive),
    ] {
        tasks.extend(
            checks(node_plan.node, expected)
                .into_iter()
                .map(Task::Check),
        );
        let tag = tasks.len() as u32;
        tasks.push(Task::Configure(Configure::new(node_plan, tag)));
    }
    tasks
}

impl Expectations {
    /// What `devices` expects of each node.
    pub fn of(devices: &rig::DevicesConfig) -> Expectations {
        let one = |d: &rig::DeviceConfig| Expected {
            device_type: d.device_type,
            vendor_id: d.vendor_id,
            product_code: d.product_code,
        };
        Expectations {
            drive: one(&devices.drive),
            cart_encoder: one(&devices.cart_encoder),
            pendulum_encoder: one(&devices.pendulum_encoder),
        }
    }
}

/// Where the boot is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Waiting for every node; a silent one is reset at `next_reset`.
    AwaitNodes {
        deadline: Duration,
        next_reset: Duration,
    },
    /// Running task `current` of the list.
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
    tasks: Vec<Task>,
    boot_timeout_ms: u32,
    reset_interval: Duration,
}

impl Boot {
    /// A boot that runs `tasks` once every node is present; it waits `boot_timeout_ms` from
    /// time 0 for them, resetting a silent one every `reset_interval`.
    pub fn new(tasks: Vec<Task>, boot_timeout_ms: u32, reset_interval: Duration) -> Boot {
        Boot {
            state: State::AwaitNodes {
                deadline: Duration::from_millis(boot_timeout_ms.into()),
                next_reset: reset_interval,
            },
            tasks,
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
                let Some(first) = self.tasks.iter().position(|task| task.node() == node) else {
                    return Progress::Pending;
                };
                if first <= current {
                    sdo.cancel(self.tasks[current].node());
                    sdo.cancel(node);
                    return self.submit(t, first, sdo, frames);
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

    /// Run tasks from `index` on at `t`, until one waits for an answer or fails.
    fn submit<F: embedded_can::Frame>(
        &mut self,
        t: Duration,
        mut index: usize,
        sdo: &mut SdoClient,
        frames: &mut Vec<F>,
    ) -> Progress {
        loop {
            let Some(task) = self.tasks.get_mut(index) else {
                self.state = State::Done;
                return Progress::Done;
            };
            self.state = State::Transfers { current: index };
            match task {
                Task::Check(job) => {
                    sdo.submit(t, index as u32, job.transfer.clone(), frames);
                    return Progress::Pending;
                }
                Task::Configure(configure) => match configure.start(t, sdo, frames) {
                    None => return Progress::Pending,
                    Some(Ok(_)) => index += 1,
                    Some(Err(error)) => return self.failed(index, error.into()),
                },
            }
        }
    }

    fn failed(&self, index: usize, error: StepError) -> Progress {
        let task = &self.tasks[index];
        Progress::Failed(MasterError::Step {
            node: task.node().get(),
            step: task.step(),
            error,
        })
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
        match &mut self.tasks[current] {
            Task::Check(_) => match done.outcome {
                Ok(_) => self.submit(t, current + 1, sdo, frames),
                Err(error) => self.failed(current, StepError::Sdo(error)),
            },
            Task::Configure(configure) => match configure.on_done(t, &done, sdo, frames) {
                None => Progress::Pending,
                Some(Ok(_)) => self.submit(t, current + 1, sdo, frames),
                Some(Err(error)) => self.failed(current, error.into()),
            },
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
