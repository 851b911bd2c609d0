//! The vcan integration suite: the rig's programs as separate processes on vcan0 / vcan1.
//!
//! Run it with `vcan-tests/run` (it brings a kernel with vcan when this one has none). Each test
//! is written with `vcan_test!`, which gives it the buses to itself and a fresh directory. The
//! modules live in `tests/vcan/`; test names are `<module>::<test>`, which is what the run
//! script's filters select on:
//!
//! | module | proves |
//! |---|---|
//! | `smoke` | the harness: interfaces, socketcan ↔ candump ↔ can-utils, CAN FD, timestamps |
//! | `boot` | the controller brings both emulators to operational and the drive to operation enabled |
//! | `balance` | 30 s upright, then the +0.1 m step: within 5 mm, never beyond ±5° |
//! | `timing` | every cycle complete in the candump log; `controller timing` and telemetry agree |
//! | `faults` | kill -9 of each program, and a restarted emulator, judged from the candump logs |
//! | `bad_input` | cangen floods and wrong-length frames on the live bus |
//! | `config` | other interfaces and node IDs from a config file |
//! | `gateway` | the controller in its own network namespace, through vxcan and the kernel's CAN gateway: boots, balances, the hop measured |
//! | `reaction` | benchmark: the controller's reaction and SYNC timing against a minimal blocking-socket loop, alternating |
//! | `interop` | `controller probe --all` finds every emulated node with its name within 2 s; `probe --plan` shows a vendor drive's remap, and nothing once commissioned |
//! | `python_canopen` | python-canopen as a second master (CiA 402 profile velocity) and as a vendor tool that remapped every node before the controller starts |
//! | `rigs` | three rigs as three `controller run --rig K` processes, two emulator processes serving all their nodes (`--rigs 3`): all balance and follow the step |
//! | `identify` | `controller identify` measures a cart unlike its model; its overlay balances it |

#[macro_use]
#[path = "vcan/util.rs"]
mod util;

#[path = "vcan/bad_input.rs"]
mod bad_input;
#[path = "vcan/balance.rs"]
mod balance;
#[path = "vcan/boot.rs"]
mod boot;
#[path = "vcan/config.rs"]
mod config;
#[path = "vcan/faults.rs"]
mod faults;
#[path = "vcan/gateway.rs"]
mod gateway;
#[path = "vcan/identify.rs"]
mod identify;
#[path = "vcan/interop.rs"]
mod interop;
#[path = "vcan/python_canopen.rs"]
mod python_canopen;
#[path = "vcan/reaction.rs"]
mod reaction;
#[path = "vcan/rigs.rs"]
mod rigs;
#[path = "vcan/smoke.rs"]
mod smoke;
#[path = "vcan/timing.rs"]
mod timing;
