//! The whole rig as separate processes: controller, drive emulator, encoder emulator, and
//! candump recording the control bus and the plant link from before the first frame to after
//! the last.
//!
//! The command lines are the programs' documented interfaces:
//!
//! ```text
//! drive-emulator   --iface <control> --plant-link <plant> [--config F]
//! encoder-emulator --iface <control> --plant-link <plant> [--config F]
//! controller run   --iface <control> [--config F] [extra arguments]
//! ```
//!
//! Several rigs on one pair of buses ([`Rig::start_rigs`]): each emulator with `--rigs N`,
//! and `controller run --rig K` once per rig.
//!
//! With [`RigSpec::iface_args`] off, no interface is named on the command line: the
//! configuration file alone says which buses to use.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, ExitStatus};
use std::time::Duration;

use crate::candump::Log;
use crate::canopen::{DriveStatus, Nodes, heartbeat_id, heartbeat_state, nmt_state};
use crate::capture::Candump;
use crate::env::{bin, program as program_command};
use crate::gateway::Gateway;
use crate::process::Proc;
use crate::testdir::TestDir;

/// The controller's process name in a [`Rig`].
pub const CONTROLLER: &str = "controller";
/// The drive emulator's process name.
pub const DRIVE: &str = "drive-emulator";
/// The encoder emulator's process name.
pub const ENCODERS: &str = "encoder-emulator";

/// How long the emulated nodes may take to boot and be enabled by the controller. Generous: the
/// suite runs in a software-emulated VM on CI.
pub const BOOT_TIMEOUT: Duration = Duration::from_secs(30);

/// How the rig is set up.
#[derive(Debug, Clone)]
pub struct RigSpec {
    /// Control bus interface.
    pub control: String,
    /// Plant link interface.
    pub plant_link: String,
    /// Node IDs the configuration gives the slaves.
    pub nodes: Nodes,
    /// Configuration file contents (TOML), written to `rig.toml` and passed as `--config`.
    pub config: Option<String>,
    /// Name the interfaces with `--iface` / `--plant-link` (off: only the config names them).
    pub iface_args: bool,
    /// Extra arguments of `controller run`.
    pub controller_args: Vec<String>,
    /// Environment of every program (`RUST_LOG=info` unless set here).
    pub env: Vec<(String, String)>,
}

impl Default for RigSpec {
    fn default() -> Self {
        RigSpec {
            control: "vcan0".into(),
            plant_link: "vcan1".into(),
            nodes: Nodes::default(),
            config: None,
            iface_args: true,
            controller_args: Vec::new(),
            env: Vec::new(),
        }
    }
}

/// The loop's timing in the configuration a rig runs with, for the tests' bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopTiming {
    /// The sample period Ts (the SYNC period).
    pub ts: Duration,
    /// The drive's RPDO deadline.
    pub rpdo_timeout: Duration,
    /// The heartbeat consumer time.
    pub heartbeat_timeout: Duration,
}

impl LoopTiming {
    pub fn of(config: &::rig::Config) -> LoopTiming {
        let t = &config.timing;
        LoopTiming {
            ts: Duration::from_secs_f64(t.sample_period_s),
            rpdo_timeout: Duration::from_millis(u64::from(t.rpdo_timeout_ms())),
            heartbeat_timeout: Duration::from_millis(u64::from(t.heartbeat_timeout_ms)),
        }
    }
}

/// The environment variable naming the suite's base profile: a TOML file every configuration
/// the suite gives the rig is laid over (empty or unset: none). `vcan-tests/run` sets it to
/// `vcan-tests/vm.toml` in the VM.
pub const BASE_PROFILE_VAR: &str = "VCAN_RIG_BASE";

/// The configuration a rig runs with: `test` laid over `base` table by table (a key of `test`
/// replaces the same key of `base`; tables merge).
///
/// # Errors
/// Either text is not TOML.
pub fn layered_config(base: &str, test: &str) -> Result<String, String> {
    fn merge(into: &mut toml::Table, over: toml::Table) {
        for (key, value) in over {
            match (into.get_mut(&key), value) {
                (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
                (_, value) => {
                    into.insert(key, value);
                }
            }
        }
    }
    let parse = |what: &str, text: &str| {
        text.parse::<toml::Table>()
            .map_err(|e| format!("{what} configuration: {e}"))
    };
    let mut table = parse("base", base)?;
    merge(&mut table, parse("test", test)?);
    toml::to_string(&table).map_err(|e| e.to_string())
}

/// A running rig.
#[derive(Debug)]
pub struct Rig {
    pub spec: RigSpec,
    /// The effective configuration of every program (base profile, test configuration,
    /// defaults).
    pub config: ::rig::Config,
    dir: PathBuf,
    config_file: Option<PathBuf>,
    /// candump of the control bus.
    pub control: Candump,
    /// candump of the plant link.
    pub plant: Candump,
    procs: BTreeMap<&'static str, Proc>,
    starts: BTreeMap<&'static str, u32>,
    /// Programs that have ended (killed, or replaced by a restart), in the order they ended.
    finished: Vec<Proc>,
}

/// What a rig left behind once stopped: both logs and every process's exit status.
#[derive(Debug)]
pub struct Recording {
    /// The effective configuration the rig ran with.
    pub config: ::rig::Config,
    pub control: Log,
    pub plant: Log,
    /// `(process name, exit status)` in the order they ended; a restarted program appears once
    /// per run, as `name`, `name#2`, ...
    pub exits: Vec<(String, ExitStatus)>,
    /// The outputs of every process, by the same names (stderr then stdout).
    pub outputs: BTreeMap<String, String>,
}

impl Recording {
    /// The loop's timing the rig ran with.
    pub fn timing(&self) -> LoopTiming {
        LoopTiming::of(&self.config)
    }

    /// The exit status of the last run of `name`.
    pub fn exit(&self, name: &str) -> Option<ExitStatus> {
        self.exits
            .iter()
            .rev()
            .find(|(n, _)| n == name || n.starts_with(&format!("{name}#")))
            .map(|(_, status)| *status)
    }
}

impl Rig {
    /// Start recording both buses; no program runs yet.
    ///
    /// # Panics
    /// The base profile cannot be read, or the configuration is not one the programs accept.
    pub fn new(dir: &TestDir, spec: RigSpec) -> Rig {
        for program in ALL {
            bin(program);
        }
        let base = match std::env::var_os(BASE_PROFILE_VAR) {
            Some(path) if !path.is_empty() => std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{BASE_PROFILE_VAR}={}: {e}", path.to_string_lossy())),
            _ => String::new(),
        };
        let text = layered_config(&base, spec.config.as_deref().unwrap_or(""))
            .unwrap_or_else(|e| panic!("{e}"));
        let config = ::rig::Config::from_toml_str(&text)
            .unwrap_or_else(|e| panic!("the rig's configuration: {e}\n{text}"));
        let config_file =
            (spec.config.is_some() || !base.is_empty()).then(|| dir.write("rig.toml", &text));
        let control = Candump::start(dir.path(), &spec.control);
        let plant = Candump::start(dir.path(), &spec.plant_link);
        Rig {
            spec,
            config,
            dir: dir.path().to_owned(),
            config_file,
            control,
            plant,
            procs: BTreeMap::new(),
            starts: BTreeMap::new(),
            finished: Vec::new(),
        }
    }

    /// Start recording, then the emulators, then the controller.
    pub fn start(dir: &TestDir, spec: RigSpec) -> Rig {
        let mut rig = Rig::new(dir, spec);
        rig.start_drive();
        rig.start_encoders();
        rig.start_controller();
        rig
    }

    fn command(&self, program: &str, subcommand: Option<&str>, plant_link: bool) -> Command {
        self.command_on(&self.spec.control, program, subcommand, plant_link)
    }

    /// The command line of `program` with `control` as its control bus.
    fn command_on(
        &self,
        control: &str,
        program: &str,
        subcommand: Option<&str>,
        plant_link: bool,
    ) -> Command {
        self.with_rig_args(program_command(program), control, subcommand, plant_link)
    }

    /// `command` with the rig's arguments and environment.
    fn with_rig_args(
        &self,
        mut command: Command,
        control: &str,
        subcommand: Option<&str>,
        plant_link: bool,
    ) -> Command {
        if let Some(subcommand) = subcommand {
            command.arg(subcommand);
        }
        if self.spec.iface_args {
            command.args(["--iface", control]);
            if plant_link {
                command.args(["--plant-link", &self.spec.plant_link]);
            }
        }
        if let Some(config) = &self.config_file {
            command.arg("--config").arg(config);
        }
        if !self.spec.env.iter().any(|(k, _)| k == "RUST_LOG") {
            command.env("RUST_LOG", "info");
        }
        command.envs(self.spec.env.iter().map(|(k, v)| (k, v)));
        command
    }

    fn launch(&mut self, name: &'static str, command: Command) {
        if let Some(mut old) = self.procs.remove(name) {
            old.stop(Duration::from_secs(5));
            self.finished.push(old);
        }
        let count = self.starts.entry(name).or_insert(0);
        *count += 1;
        let label = if *count == 1 {
            name.to_owned()
        } else {
            format!("{name}#{count}")
        };
        let proc = Proc::spawn(&label, command, &self.dir);
        self.procs.insert(name, proc);
    }

    /// Start (or restart) the drive emulator.
    pub fn start_drive(&mut self) {
        let command = self.command(DRIVE, None, true);
        self.launch(DRIVE, command);
    }

    /// Start (or restart) the encoder emulator.
    pub fn start_encoders(&mut self) {
        let command = self.command(ENCODERS, None, true);
        self.launch(ENCODERS, command);
    }

    /// Start rigs 0..`n` on the one pair of buses: one drive emulator and one encoder emulator
    /// serving every rig's nodes (`--rigs n`), and one `controller run --rig k` per rig, named
    /// [`RIG_CONTROLLERS`]`[k]`.
    ///
    /// # Panics
    /// `n` is 0 or more than [`RIG_CONTROLLERS`] names.
    pub fn start_rigs(&mut self, n: usize) {
        assert!(
            (1..=RIG_CONTROLLERS.len()).contains(&n),
            "{n} rigs: expected 1..={}",
            RIG_CONTROLLERS.len()
        );
        let rigs = n.to_string();
        for program in [DRIVE, ENCODERS] {
            let mut command = self.command(program, None, true);
            command.args(["--rigs", &rigs]);
            self.launch(program, command);
        }
        for (k, name) in RIG_CONTROLLERS.iter().enumerate().take(n) {
            let mut command = self.command(CONTROLLER, Some("run"), false);
            command.args(&self.spec.controller_args);
            command.args(["--rig", &k.to_string()]);
            self.launch(name, command);
        }
    }

    /// The slave nodes of rig block `k` of this rig's configuration.
    ///
    /// # Panics
    /// The block leaves the node-ID space.
    pub fn rig_nodes(&self, k: u8) -> Nodes {
        let catalogue = self
            .config
            .catalogue
            .rig_block(k)
            .unwrap_or_else(|e| panic!("rig block {k}: {e}"));
        Nodes::of(&catalogue)
    }

    /// Start (or restart) `controller run`.
    pub fn start_controller(&mut self) {
        let mut command = self.command(CONTROLLER, Some("run"), false);
        command.args(&self.spec.controller_args);
        self.launch(CONTROLLER, command);
    }

    /// Start (or restart) `controller run` at normal scheduling, whatever priority the suite
    /// gives its programs ([`crate::env::program`]), with `args` after the spec's: to measure
    /// the loop's own `--realtime` against no real-time scheduling at all.
    pub fn start_controller_unprioritised(&mut self, args: &[&str]) {
        let mut command = self.with_rig_args(
            Command::new(bin(CONTROLLER)),
            &self.spec.control,
            Some("run"),
            false,
        );
        command.args(&self.spec.controller_args).args(args);
        self.launch(CONTROLLER, command);
    }

    /// Start (or restart) `controller run` in the gateway's namespace, on its far end: a
    /// controller on another host, reaching the control bus through the CAN gateway.
    pub fn start_controller_through(&mut self, gateway: &Gateway) {
        let mut command = self.command_on(&gateway.far, CONTROLLER, Some("run"), false);
        command.args(&self.spec.controller_args);
        let command = gateway.wrap(&command);
        self.launch(CONTROLLER, command);
    }

    /// The process `name` ([`CONTROLLER`], [`DRIVE`], [`ENCODERS`]).
    ///
    /// # Panics
    /// It was never started.
    pub fn proc(&mut self, name: &str) -> &mut Proc {
        self.procs
            .get_mut(name)
            .unwrap_or_else(|| panic!("{name} was not started"))
    }

    /// `kill -9` process `name`; returns when it is reaped.
    ///
    /// # Panics
    /// It was not running.
    pub fn kill9(&mut self, name: &str) {
        let mut proc = self
            .procs
            .remove(name)
            .unwrap_or_else(|| panic!("{name} is not running"));
        proc.assert_running("before kill -9");
        proc.kill9();
        self.finished.push(proc);
    }

    /// Wait for process `name` to exit by itself, at most `timeout`; returns its status.
    ///
    /// # Panics
    /// It is still running after `timeout`.
    pub fn wait_exit(&mut self, name: &str, timeout: Duration) -> ExitStatus {
        let proc = self.proc(name);
        let status = proc.wait_timeout(timeout).unwrap_or_else(|| {
            panic!(
                "{name} still running after {timeout:?}\n{}",
                proc.report(30)
            )
        });
        let proc = self.procs.remove(name).expect("present");
        self.finished.push(proc);
        status
    }

    /// Keep the rig running for `duration` (wall clock), failing at once if one of `must_run`
    /// exits meanwhile.
    pub fn hold(&mut self, duration: Duration, must_run: &[&str]) {
        let end = std::time::Instant::now() + duration;
        loop {
            for name in must_run {
                if let Some(proc) = self.procs.get_mut(*name) {
                    proc.assert_running(&format!("during a {duration:?} run"));
                }
            }
            let left = end.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return;
            }
            std::thread::sleep(left.min(Duration::from_millis(50)));
        }
    }

    /// True while process `name` runs.
    pub fn is_running(&mut self, name: &str) -> bool {
        self.procs.get_mut(name).is_some_and(|p| p.is_running())
    }

    /// Panic (with the outputs) unless every started program is still running.
    pub fn assert_running(&mut self, context: &str) {
        for proc in self.procs.values_mut() {
            proc.assert_running(context);
        }
    }

    /// Wait until the controller has the rig running: every node booted (boot-up frame),
    /// reports operational in its heartbeat, and the drive reports operation enabled, then
    /// both encoders answer a SYNC. Returns the control-bus log at that point.
    ///
    /// # Panics
    /// Not within [`BOOT_TIMEOUT`], or a program died meanwhile.
    pub fn wait_balancing(&mut self) -> Log {
        let nodes = self.spec.nodes;
        self.wait_all_balancing(&[nodes])
    }

    /// [`Rig::wait_balancing`] for every rig of `rigs` (their slave nodes) on the bus.
    ///
    /// # Panics
    /// Not all within [`BOOT_TIMEOUT`], or a program died meanwhile.
    pub fn wait_all_balancing(&mut self, rigs: &[Nodes]) -> Log {
        let mut last_check = std::time::Instant::now();
        let mut procs = std::mem::take(&mut self.procs);
        let log = self.control.wait_for(
            BOOT_TIMEOUT,
            "boot-up, operational heartbeats of every node, operation enabled and encoder TPDOs",
            |log| {
                if last_check.elapsed() > Duration::from_millis(200) {
                    last_check = std::time::Instant::now();
                    for proc in procs.values_mut() {
                        proc.assert_running("while the rig boots");
                    }
                }
                rigs.iter().all(|nodes| is_balancing(log, nodes))
            },
        );
        self.procs = procs;
        log
    }

    /// The loop's timing the rig runs with.
    pub fn timing(&self) -> LoopTiming {
        LoopTiming::of(&self.config)
    }

    /// Wait (on the control-bus log) for `what`, at most `timeout`.
    pub fn wait_for(
        &mut self,
        timeout: Duration,
        what: &str,
        done: impl FnMut(&Log) -> bool,
    ) -> Log {
        self.control.wait_for(timeout, what, done)
    }

    /// Stop the rig: SIGINT to the controller (it ramps to zero and disables the drive), then to
    /// the emulators, then stop recording. Programs already gone are just reaped.
    pub fn stop(mut self) -> Recording {
        for name in RIG_CONTROLLERS.iter().chain(&ALL) {
            if let Some(mut proc) = self.procs.remove(name) {
                proc.stop(Duration::from_secs(10));
                self.finished.push(proc);
            }
        }
        let mut exits = Vec::new();
        let mut outputs = BTreeMap::new();
        for proc in &mut self.finished {
            let status = proc.try_status().expect("stopped programs are reaped");
            eprintln!("[rig] {}: {status}", proc.name());
            exits.push((proc.name().to_owned(), status));
            outputs.insert(
                proc.name().to_owned(),
                format!("{}{}", proc.stderr_text(), proc.stdout_text()),
            );
        }
        let Rig {
            control,
            plant,
            config,
            ..
        } = self;
        Recording {
            config,
            control: control.stop(),
            plant: plant.stop(),
            exits,
            outputs,
        }
    }
}

/// The three programs of the rig, in the order [`Rig::stop`] stops them.
pub const ALL: [&str; 3] = [CONTROLLER, DRIVE, ENCODERS];

/// The process names of the controllers of several rigs ([`Rig::start_rigs`]), rig block `k`
/// at `k`; [`Rig::stop`] stops them before [`ALL`].
pub const RIG_CONTROLLERS: [&str; 4] = [
    "controller-0",
    "controller-1",
    "controller-2",
    "controller-3",
];

/// Now, on the clock candump's timestamps use (realtime, since the Unix epoch).
pub fn wall_now() -> Duration {
    std::time::SystemTime::now()
        .duration_since(std::time::SystemTime::UNIX_EPOCH)
        .expect("clock after 1970")
}

/// The rig is up: boot-up and operational heartbeats of every node, a drive TPDO1 reporting
/// operation enabled, and after it a TPDO from each encoder.
pub fn is_balancing(log: &Log, nodes: &Nodes) -> bool {
    let booted = nodes.all().iter().all(|&node| {
        let id = heartbeat_id(node);
        log.with_id(id)
            .any(|r| heartbeat_state(r) == Some(nmt_state::BOOT_UP))
            && log
                .with_id(id)
                .any(|r| heartbeat_state(r) == Some(nmt_state::OPERATIONAL))
    });
    if !booted {
        return false;
    }
    let Some(enabled) = log
        .with_id(nodes.drive_tpdo1())
        .find(|r| DriveStatus::decode(r).is_some_and(|s| s.operation_enabled()))
    else {
        return false;
    };
    nodes
        .encoder_tpdos()
        .iter()
        .all(|&id| log.with_id(id).any(|r| r.time > enabled.time))
}

/// The time the drive first reported operation enabled.
pub fn enabled_at(log: &Log, nodes: &Nodes) -> Option<Duration> {
    log.with_id(nodes.drive_tpdo1())
        .find(|r| DriveStatus::decode(r).is_some_and(|s| s.operation_enabled()))
        .map(|r| r.time)
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn the_test_configuration_is_laid_over_the_base_table_by_table() {
        let base = "[timing]\nsample_period_s = 0.02\nheartbeat_period_ms = 50\n[drive]\nplant_state_every = 10\n";
        let test = "[timing]\nheartbeat_period_ms = 200\n[scenario]\nsteps = []\n";
        let text = layered_config(base, test).unwrap();
        let config = ::rig::Config::from_toml_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(config.timing.sample_period_s, 0.02, "kept from the base");
        assert_eq!(
            config.timing.heartbeat_period_ms, 200,
            "the test's value wins"
        );
        assert_eq!(config.drive.plant_state_every, 10);
        assert!(config.scenario.steps.is_empty());
        assert!(layered_config("[timing", "").is_err());
        assert!(layered_config("", "x = ").is_err());
    }

    #[test]
    fn the_vm_profile_is_a_rig_configuration() {
        let text = include_str!("../vm.toml");
        let config = ::rig::Config::from_toml_str(text).unwrap_or_else(|e| panic!("{e}"));
        assert!(config.drive.plant_state_every > 1);
        let timing = LoopTiming::of(&config);
        assert!(timing.rpdo_timeout >= 3 * timing.ts);
    }
}
