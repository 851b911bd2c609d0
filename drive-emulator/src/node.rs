//! The drive node as a pure state machine: CiA 402 on top of the CANopen slave core, moving
//! the plant.
//!
//! [`DriveNode`] owns the slave core (NMT, SDO server, heartbeats, PDO scheduling), the CiA 402
//! power state machine, the velocity (or voltage) demand generator and the [`Simulator`]. It
//! is driven by [`DriveNode::handle_frame`] and [`DriveNode::poll`], which take the time since
//! the node's start and return the frames to send on the control bus and the plant states to
//! publish on the plant link. Every call first advances the physics to its time in whole
//! fixed steps, so the plant's trajectory depends only on the times passed in, never on when
//! the caller got round to calling.
//!
//! Behaviour, as a real drive of the rig would show it:
//! - modes: profile velocity (3, target applied on receipt through the 0x6083/0x6084 ramps),
//!   cyclic synchronous velocity (9, target applied at the next SYNC), vendor voltage (−1, the
//!   rotary plant's motor voltage from 0x2010, applied on receipt);
//! - a target written before the drive is enabled is kept, and enabling starts from rest;
//! - quick stop (controlword, RPDO deadline, NMT leaving operational) brakes on 0x6085 and ends
//!   in the state 0x605A selects (Switch on disabled by default);
//! - faults (lost controller heartbeat: EMCY 0x8130; rail or arm travel limit: EMCY 0xFF00)
//!   brake on 0x6085 and end in Fault; a rising edge of controlword bit 7 resets;
//! - a receive PDO shorter than its mapping is refused whole, with one EMCY 0x8210 per run
//!   of bad PDOs;
//! - a disabled drive holds zero velocity (the cart's servo reference is 0, the motor's voltage
//!   is 0);
//! - until the drive first enters Operation enabled the pendulum is held at its initial state
//!   (the physics clock runs, the plant does not move); scenario kicks count from the release.

use std::time::Duration;

use embedded_can::Frame;
use protocol::catalogue::Catalogue;
use protocol::cia402::{
    Command, Controlword, ModeOfOperation, QuickStopOption, State, Statusword, Transition,
};
use protocol::emcy::ErrorCode;
use protocol::frame::frame_cob_id;
use protocol::heartbeat::{HeartbeatRepr, NmtState, Reset};
use protocol::od::{self, ObjectAddr};
use protocol::plant_link::{PlantState, flags};
use slave::od::Value;
use slave::{Disposition, Event, Events, Slave};

use crate::od::{DriveDictionary, DriveSetup, to_units_i32};
use emulator::{LogEvent, NodeOutput};
use plant::{Plant, Simulator, StepReport};

/// What the node counted (the slave core's counters plus the drive's own).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveCounters {
    /// Frames for this node that did not decode.
    pub malformed: u64,
    /// Frames for this node not processed in the present NMT state.
    pub ignored_in_state: u64,
    /// NMT commands with an unknown command specifier.
    pub unknown_nmt: u64,
    /// Frames addressed to this node's function codes that it does not serve (an unmapped
    /// RPDO, a remote frame, a 29-bit identifier).
    pub unexpected: u64,
    /// Frames of other nodes (normal traffic on a shared bus).
    pub foreign: u64,
    /// Receive PDOs refused (too short, a value out of range).
    pub rpdo_refused: u64,
    /// SDO requests answered / answered with an abort.
    pub sdo_requests: u64,
    /// SDO requests answered with an abort.
    pub sdo_aborts: u64,
    /// RPDO deadline misses.
    pub rpdo_timeouts: u64,
    /// Lost controller heartbeats.
    pub heartbeat_losses: u64,
    /// Travel limit faults.
    pub travel_limit_faults: u64,
    /// Transmit PDOs that could not be built.
    pub tpdo_failures: u64,
}

/// With `drive.plant_state_every` above 1, states are published this many whole physics
/// steps before the step the next expected SYNC falls in (fewer if the interval is shorter):
/// 2 to 3 ms before it at 1 kHz, early enough that on a slow machine they reach the encoders
/// before the SYNC does, late enough that the encoders extrapolate over little.
pub const PUBLISH_LEAD_STEPS: u64 = 2;

/// The CiA 402 drive with its plant. Pure: time and frames are arguments.
#[derive(Debug, Clone)]
pub struct DriveNode {
    slave: Slave<DriveDictionary>,
    setup: DriveSetup,
    sim: Simulator,
    /// CiA 402 power state.
    state: State,
    /// The last controlword received (for the fault-reset edge).
    controlword: Controlword,
    /// The active mode of operation (0x6061).
    mode: ModeOfOperation,
    /// What the demand follows: m/s (cart) or V (rotary).
    setpoint: f64,
    /// The ramped demand: m/s (cart) or V (rotary).
    demand: f64,
    /// The physics input of the last step: volt-equivalent (cart) or V (rotary).
    input: f64,
    /// How long the demand has been zero while stopping, s.
    standstill_s: f64,
    /// Position at power-on (0x6064 counts from here, as an incremental encoder does).
    origin: f64,
    /// The cart (arm) was beyond its travel limit after the last step.
    beyond_limit: bool,
    /// Nominal servo gain K, (m/s) per volt-equivalent (the command conversion).
    nominal_gain: f64,
    /// Servo command saturation of the cart, or the rotary voltage limit.
    input_limit: f64,
    /// The demand asked for more than the input limit in the last step.
    saturated: bool,
    /// Slave timers are due no earlier than this (just after the last timer round).
    timer_floor: Duration,
    /// The last receive PDO was refused (EMCY 0x8210 sent).
    rpdo_refused: bool,
    /// The true state is published after every this many physics steps (at least 1).
    publish_every: u64,
    /// The published steps are those whose count is this modulo `publish_every`: set at each
    /// SYNC so that a state comes out a little before the next one ([`PUBLISH_LEAD_STEPS`]).
    publish_phase: u64,
    /// The last physics step whose state was published.
    published: u64,
    /// Step only when called, publishing the newest state at every call (see
    /// [`DriveNode::step_on_demand`]).
    on_demand: bool,
    /// What the process values in the dictionary were last computed from.
    process_inputs: Option<ProcessInputs>,
    counters: DriveCounters,
}

/// Everything the process values (0x6041, 0x6061, 0x6064, 0x606C, 0x2011) follow from: while
/// it stays the same, so do they.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ProcessInputs {
    steps: u64,
    state: State,
    controlword: u16,
    mode: ModeOfOperation,
    // Bit patterns: a NaN is equal to itself here.
    setpoint: u64,
    demand: u64,
    input: u64,
    saturated: bool,
    beyond_limit: bool,
}

impl DriveNode {
    /// A drive for a rig configuration, powered on but not yet booted.
    pub fn new(config: &rig::Config) -> DriveNode {
        DriveNode::with_parts(DriveSetup::from_config(config), config.simulator(), config)
    }

    /// A drive from an explicit setup and simulator; `config` gives the plant's nominal model.
    pub fn with_parts(setup: DriveSetup, sim: Simulator, config: &rig::Config) -> DriveNode {
        let od = DriveDictionary::new(&setup);
        let input_limit = if setup.rotary {
            config.plant.rotary.voltage_limit_v
        } else {
            config.plant.cart.command_limit
        };
        DriveNode {
            slave: Slave::new(setup.catalogue.nodes.drive, od).with_heartbeat_phase(
                setup
                    .catalogue
                    .heartbeat
                    .phase_ms
                    .map(|ms| Duration::from_millis(ms.into())),
            ),
            mode: setup.mode,
            setup,
            origin: sim.plant().position(),
            sim,
            state: State::INITIAL,
            controlword: Controlword::default(),
            setpoint: 0.0,
            demand: 0.0,
            input: 0.0,
            standstill_s: 0.0,
            beyond_limit: false,
            nominal_gain: config.plant.cart.servo_gain,
            input_limit,
            saturated: false,
            timer_floor: Duration::ZERO,
            rpdo_refused: false,
            publish_every: u64::from(config.drive.plant_state_every.max(1)),
            publish_phase: 0,
            published: 0,
            on_demand: false,
            process_inputs: None,
            counters: DriveCounters::default(),
        }
    }

    /// Step the physics only when called (a frame, a timer, a sampler asking for the state at
    /// its instant) instead of at every published step as well, and publish the newest state
    /// at every call besides every N-th step: a call at an instant then publishes the state of
    /// that instant, whatever N is, and the trajectory is the same as on the timer.
    pub fn step_on_demand(&mut self, on: bool) {
        self.on_demand = on;
    }

    /// The catalogue the node was built from.
    pub fn catalogue(&self) -> &Catalogue {
        &self.setup.catalogue
    }

    /// The CiA 402 state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.slave.state()
    }

    /// The active mode of operation.
    pub fn mode(&self) -> ModeOfOperation {
        self.mode
    }

    /// The physics.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// The dictionary.
    pub fn od(&self) -> &DriveDictionary {
        self.slave.od()
    }

    /// The demand the drive follows now: m/s (cart) or V (rotary).
    pub fn demand(&self) -> f64 {
        self.demand
    }

    /// The physics input of the last step: volt-equivalent (cart) or V (rotary).
    pub fn input(&self) -> f64 {
        self.input
    }

    /// The counters, with the slave core's.
    pub fn counters(&self) -> DriveCounters {
        let slave = self.slave.counters();
        DriveCounters {
            malformed: slave.malformed,
            ignored_in_state: slave.ignored_in_state,
            unknown_nmt: slave.unknown_nmt,
            rpdo_refused: slave.rpdo_refused,
            sdo_requests: slave.sdo_requests,
            sdo_aborts: slave.sdo_aborts,
            ..self.counters
        }
    }

    /// Boot: the boot-up message, pre-operational, CiA 402 Switch on disabled. What it
    /// produces is appended to `out`, as for every call of the node.
    pub fn boot<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        self.process_inputs = None;
        self.advance(now, out);
        let core = self.slave.boot::<F>(now);
        out.control.extend(core.frames);
        self.init_cia402();
        self.handle_events(core.events, out);
        self.refresh_process_values();
        self.send_changed_tpdos(out);
    }

    /// Process one received frame at `now` (the time since the node's start it arrived).
    pub fn handle_frame<F: Frame>(&mut self, now: Duration, frame: &F, out: &mut NodeOutput<F>) {
        self.advance(now, out);
        let core = self.slave.handle_frame(now, frame);
        if core.disposition == Disposition::NotMine {
            self.classify_foreign(frame);
        }
        out.control.extend(core.frames);
        self.handle_events(core.events, out);
        self.refresh_process_values();
        self.send_changed_tpdos(out);
    }

    /// Run the timers and the physics up to `now`.
    pub fn poll<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        self.advance(now, out);
        self.poll_slave(now, out);
        self.refresh_process_values();
        self.send_changed_tpdos(out);
    }

    /// Send the transmit PDOs of type 255 whose values changed (the statusword of the vendor
    /// factory mapping): a CiA 402 drive's event is a change of what it reports.
    fn send_changed_tpdos<F: Frame>(&mut self, out: &mut NodeOutput<F>) {
        out.control.extend(self.slave.changed_tpdos::<F>());
    }

    fn poll_slave<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        let booting = self.slave.state() == NmtState::BootUp;
        let core = self.slave.poll::<F>(now);
        if booting {
            self.init_cia402();
        }
        out.control.extend(core.frames);
        self.handle_events(core.events, out);
        self.timer_floor = self.timer_floor.max(now + Duration::from_nanos(1));
    }

    /// When [`DriveNode::poll`] must next run: the end of the next published physics step or
    /// the next slave timer; stepping on demand, the next slave timer only.
    ///
    /// Calling later is harmless: every call first replays the steps and timers it missed, in
    /// time order, so the result is the same as if it had been called on time.
    pub fn next_deadline(&self) -> Option<Duration> {
        if self.on_demand {
            return self.next_timer();
        }
        let (every, next) = (self.publish_every, self.sim.steps() + 1);
        let published = next + (self.publish_phase + every - next % every) % every;
        let step = self.sim.step_end(published);
        Some(self.next_timer().map_or(step, |timer| timer.min(step)))
    }

    /// The next slave timer, never earlier than just after the last one handled (a timer that
    /// fires only strictly after its deadline then fires on the next round): when
    /// [`DriveNode::poll`] must next run for the node's own sake, the physics steps aside.
    pub fn next_timer(&self) -> Option<Duration> {
        self.slave.next_deadline().map(|d| d.max(self.timer_floor))
    }

    /// Power down at `now`: stop the axis, publish the last state, send a last heartbeat that
    /// reports the node stopped.
    pub fn shutdown<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        self.advance(now, out);
        self.state = State::SwitchOnDisabled;
        self.demand = 0.0;
        self.setpoint = 0.0;
        self.input = 0.0;
        self.refresh_process_values();
        out.plant_link.push((now, self.plant_state(), 0));
        out.control.push(
            HeartbeatRepr {
                node: self.setup.catalogue.nodes.drive,
                state: NmtState::Stopped,
            }
            .to_frame(),
        );
    }

    // --- physics -------------------------------------------------------------------------

    /// Bring physics and timers up to `now`, in time order: the steps up to each timer that
    /// fell due, that timer, and so on.
    fn advance<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        while let Some(timer) = self.next_timer().filter(|&t| t <= now) {
            self.step_to(timer, out);
            self.poll_slave(timer, out);
        }
        self.step_to(now, out);
        if self.on_demand {
            self.publish_newest(out);
        }
    }

    /// At a SYNC: publish from now on [`PUBLISH_LEAD_STEPS`] before each whole multiple of
    /// `publish_every` steps after it. The encoders sample at the SYNC and extrapolate the
    /// newest state to it; published on a grid of its own, that state could be nearly a
    /// period old, and the servo's response to the last command makes a poor guess then.
    /// Published just before the SYNC it has arrived when the SYNC does and is extrapolated
    /// over a step or two. Stepping on demand publishes at every call and needs no phase.
    fn phase_publishing_to_sync(&mut self) {
        let every = self.publish_every;
        if self.on_demand || every == 1 {
            return;
        }
        let lead = PUBLISH_LEAD_STEPS.min(every - 1);
        self.publish_phase = (self.sim.steps() + every - lead) % every;
    }

    fn publish_newest<F: Frame>(&mut self, out: &mut NodeOutput<F>) {
        let k = self.sim.steps();
        if k > self.published {
            self.published = k;
            out.plant_link
                .push((self.sim.step_end(k), self.plant_state(), 0));
        }
    }

    fn step_to<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        let due = self.sim.steps_due_at(now);
        for _ in 0..due {
            let h = self.sim.step_s();
            self.update_demand(h);
            let requested = self.requested_input();
            self.saturated = requested.abs() > self.input_limit;
            let input = requested.clamp(-self.input_limit, self.input_limit);
            // The motor turns the way it is wired: the rig's axis may point the other way.
            let report = self.sim.step(self.setup.direction * input);
            self.input = input;
            self.after_step(report, out);
            if self.sim.steps() % self.publish_every == self.publish_phase {
                self.publish_newest(out);
            }
        }
    }

    fn is_rotary(&self) -> bool {
        self.setup.rotary
    }

    /// The target object's value in SI units (m/s or V).
    fn target(&self) -> f64 {
        let od = self.slave.od();
        if self.is_rotary() {
            od.get_f64(od::TARGET_VOLTAGE.var()).unwrap_or(0.0) * 1e-3
        } else {
            let limit = self.unit_u32(od::MAX_PROFILE_VELOCITY.var());
            let target = od.get_f64(od::TARGET_VELOCITY.var()).unwrap_or(0.0)
                * self.setup.catalogue.scaling.drive_target_per_unit;
            target.clamp(-limit, limit)
        }
    }

    /// An unsigned velocity-unit object in SI units.
    fn unit_u32(&self, addr: ObjectAddr) -> f64 {
        self.slave.od().get_f64(addr).unwrap_or(0.0) * self.setup.velocity_per_unit()
    }

    fn quick_stop_option(&self) -> QuickStopOption {
        let raw = self
            .slave
            .od()
            .get_i64(od::QUICK_STOP_OPTION_CODE.var())
            .unwrap_or(2);
        QuickStopOption::from(i16::try_from(raw).unwrap_or(2))
    }

    /// The setpoint with halt and the limit switches applied.
    fn effective_setpoint(&self) -> f64 {
        let halted = self.controlword.halt() && self.mode != ModeOfOperation::VendorVoltage;
        let mut sp = if halted { 0.0 } else { self.setpoint };
        // The position along the motor's direction, the direction the setpoint moves it.
        let x = self.setup.direction * self.sim.plant().position();
        let limit = self.travel_limit();
        if (x >= limit && sp > 0.0) || (x <= -limit && sp < 0.0) {
            sp = 0.0;
        }
        sp
    }

    fn travel_limit(&self) -> f64 {
        match self.sim.plant() {
            Plant::Cart(c) => c.params().rail_limit_m,
            Plant::Rotary(r) => r.params().arm_limit_rad,
        }
    }

    fn update_demand(&mut self, h: f64) {
        let rotary = self.is_rotary();
        match self.state {
            State::OperationEnabled => {
                let sp = self.effective_setpoint();
                if rotary || self.mode != ModeOfOperation::ProfileVelocity {
                    self.demand = sp;
                } else {
                    let speeding_up = sp.abs() > self.demand.abs() && sp * self.demand >= 0.0;
                    let rate = if speeding_up {
                        self.unit_u32(od::PROFILE_ACCELERATION.var())
                    } else {
                        self.unit_u32(od::PROFILE_DECELERATION.var())
                    };
                    self.demand = ramp(self.demand, sp, rate * h);
                }
                self.standstill_s = 0.0;
            }
            State::QuickStopActive | State::FaultReactionActive => {
                let option = self.quick_stop_option();
                let rate = match option {
                    QuickStopOption::DisableDrive => f64::INFINITY,
                    QuickStopOption::SlowDownRamp | QuickStopOption::SlowDownRampStay => {
                        self.unit_u32(od::PROFILE_DECELERATION.var())
                    }
                    _ => self.unit_u32(od::QUICK_STOP_DECELERATION.var()),
                };
                let rate = if rotary { f64::INFINITY } else { rate };
                self.demand = ramp(self.demand, 0.0, rate * h);
                if self.demand == 0.0 {
                    self.standstill_s += h;
                }
            }
            _ => {
                self.demand = 0.0;
                self.setpoint = 0.0;
            }
        }
    }

    /// How long the demand must be zero before a stop counts as done: the servo's settling
    /// time (five time constants) for the cart; the motor voltage acts at once.
    fn standstill_time_s(&self) -> f64 {
        match self.sim.plant() {
            Plant::Cart(c) => 5.0 * c.params().servo_time_constant_s,
            Plant::Rotary(_) => 0.0,
        }
    }

    /// The physics input the demand asks for, before the amplifier's limit.
    fn requested_input(&self) -> f64 {
        if !self.state.drive_enabled() {
            return 0.0;
        }
        if self.is_rotary() {
            self.demand
        } else {
            self.demand / self.nominal_gain
        }
    }

    fn after_step<F: Frame>(&mut self, report: StepReport, out: &mut NodeOutput<F>) {
        let entered = report.beyond_limit && !self.beyond_limit;
        self.beyond_limit = report.beyond_limit;
        if entered && self.sim.is_released() {
            self.counters.travel_limit_faults += 1;
            self.fault(ErrorCode::TRAVEL_LIMIT, out);
        }
        let stopping = matches!(
            self.state,
            State::QuickStopActive | State::FaultReactionActive
        );
        if stopping && self.demand == 0.0 && self.standstill_s + 1e-12 >= self.standstill_time_s() {
            let transition = if self.state == State::QuickStopActive {
                self.state.on_quick_stop_done(self.quick_stop_option())
            } else {
                self.state.on_fault_reaction_done()
            };
            if let Some(t) = transition {
                self.apply(t);
            }
        }
    }

    // --- CiA 402 ---------------------------------------------------------------------------

    fn init_cia402(&mut self) {
        self.state = State::INITIAL;
        if let Some(t) = self.state.on_init_done() {
            self.state = t.to;
        }
        self.controlword = Controlword::default();
        self.demand = 0.0;
        self.setpoint = 0.0;
        self.mode = self.od_mode();
    }

    fn od_mode(&self) -> ModeOfOperation {
        let raw = self
            .slave
            .od()
            .get_i64(od::MODES_OF_OPERATION.var())
            .unwrap_or(0);
        ModeOfOperation::from(i8::try_from(raw).unwrap_or(0))
    }

    fn apply(&mut self, t: Transition) {
        self.state = t.to;
        match t.to {
            State::OperationEnabled => {
                // Enabled from rest (or, after transition 16, from the quick stop's ramp).
                self.sim.release();
                self.setpoint = match self.mode {
                    ModeOfOperation::CyclicSynchronousVelocity => 0.0,
                    _ => self.target(),
                };
            }
            State::QuickStopActive | State::FaultReactionActive => {
                self.standstill_s = 0.0;
            }
            _ => {}
        }
        if !t.to.drive_enabled() {
            self.demand = 0.0;
            self.setpoint = 0.0;
        }
    }

    fn on_controlword<F: Frame>(&mut self, cw: Controlword, out: &mut NodeOutput<F>) {
        let previous = self.controlword;
        self.controlword = cw;
        let Some(command) = cw.command_after(previous) else {
            return;
        };
        let Some(t) = self.state.on_command(command, self.quick_stop_option()) else {
            return;
        };
        if t.from == State::Fault {
            // Transition 15: the error is gone; CiA 301 announces it with an error reset EMCY.
            self.slave.od_mut().set(od::ERROR_CODE.var(), Value::U16(0));
            if let Some(frame) = self.slave.emcy(ErrorCode::NO_ERROR, [0; 5]) {
                out.control.push(frame);
            }
        }
        self.apply(t);
    }

    fn quick_stop(&mut self) {
        if let Some(t) = self
            .state
            .on_command(Command::QuickStop, self.quick_stop_option())
            .filter(|t| t.to == State::QuickStopActive)
        {
            self.apply(t);
        }
    }

    fn fault<F: Frame>(&mut self, code: ErrorCode, out: &mut NodeOutput<F>) {
        self.slave
            .od_mut()
            .set(od::ERROR_CODE.var(), Value::U16(code.0));
        if let Some(frame) = self.slave.emcy(code, [0; 5]) {
            out.control.push(frame);
        }
        out.events.push(LogEvent::Fault { code: code.0 });
        if let Some(t) = self.state.on_fault() {
            self.state = t.to;
            self.standstill_s = 0.0;
        }
    }

    // --- events of the slave core ----------------------------------------------------------

    fn handle_events<F: Frame>(&mut self, events: Events, out: &mut NodeOutput<F>) {
        for event in events {
            match event {
                Event::StateChanged { from, to } => {
                    if from == NmtState::Operational && to != NmtState::Operational {
                        // The master took the node out of operational while the axis may be
                        // moving: stop it as on a lost command stream (no EMCY in Stopped).
                        self.quick_stop();
                    }
                }
                Event::Reset(scope) => {
                    // A reset puts dictionary values back to their defaults.
                    self.process_inputs = None;
                    if scope == Reset::Application {
                        self.init_cia402();
                        self.apply_servo_objects();
                    }
                }
                Event::Written(addr) => self.on_written(addr, out),
                Event::Rpdo { written, .. } => {
                    self.rpdo_refused = false;
                    for addr in written {
                        self.on_written(addr, out);
                    }
                }
                Event::RpdoRefused { .. } => {
                    // CiA 301: a PDO that does not match its mapping may be answered with EMCY
                    // 0x8210; once per run of bad PDOs, so that a flood cannot flood back.
                    if !self.rpdo_refused {
                        self.rpdo_refused = true;
                        if let Some(frame) = self.slave.emcy(ErrorCode::PDO_LENGTH, [0; 5]) {
                            out.control.push(frame);
                        }
                    }
                }
                Event::Sync { .. } => {
                    self.phase_publishing_to_sync();
                    if self.state == State::OperationEnabled
                        && self.mode == ModeOfOperation::CyclicSynchronousVelocity
                    {
                        self.setpoint = self.target();
                    }
                }
                Event::TpdoDue(n) => {
                    self.refresh_process_values();
                    match self.slave.tpdo_frame(n) {
                        Ok(frame) => out.control.push(frame),
                        Err(_) => self.counters.tpdo_failures += 1,
                    }
                }
                Event::RpdoTimeout(_) => {
                    self.counters.rpdo_timeouts += 1;
                    if let Some(frame) = self.slave.emcy(ErrorCode::RPDO_TIMEOUT, [0; 5]) {
                        out.control.push(frame);
                    }
                    self.slave
                        .od_mut()
                        .set(od::ERROR_CODE.var(), Value::U16(ErrorCode::RPDO_TIMEOUT.0));
                    self.quick_stop();
                }
                Event::HeartbeatLost(node) => {
                    if node == self.setup.catalogue.nodes.master {
                        self.counters.heartbeat_losses += 1;
                        self.fault(ErrorCode::HEARTBEAT, out);
                    }
                }
                Event::HeartbeatRestored { .. } | Event::RemoteBoot(_) => {}
            }
        }
    }

    fn on_written<F: Frame>(&mut self, addr: ObjectAddr, out: &mut NodeOutput<F>) {
        let od = self.slave.od();
        if addr == od::CONTROLWORD.var() {
            let raw = od.get_i64(addr).unwrap_or(0);
            let cw = Controlword(u16::try_from(raw).unwrap_or(0));
            self.on_controlword(cw, out);
        } else if addr == od::TARGET_VELOCITY.var() || addr == od::TARGET_VOLTAGE.var() {
            let applies_on_receipt = matches!(
                self.mode,
                ModeOfOperation::ProfileVelocity | ModeOfOperation::VendorVoltage
            );
            if self.state == State::OperationEnabled && applies_on_receipt {
                self.setpoint = self.target();
            }
        } else if addr == od::MODES_OF_OPERATION.var() {
            // Bumpless: the demand carries on from where it is.
            self.mode = self.od_mode();
        } else if addr.index.is_manufacturer_specific() {
            self.apply_servo_objects();
        }
    }

    /// Copy the servo-model objects 0x2000..=0x2002 into the cart's physics.
    fn apply_servo_objects(&mut self) {
        let od = self.slave.od();
        let time_constant = od.get_f64(od::SERVO_TIME_CONSTANT.var());
        let gain_factor = od.get_f64(od::SERVO_VELOCITY_GAIN.var());
        let bias = od.get_f64(od::VELOCITY_BIAS.var());
        let velocity_unit = self.setup.velocity_per_unit();
        let nominal = self.nominal_gain;
        if let Plant::Cart(cart) = self.sim.plant_mut() {
            let p = cart.params_mut();
            if let Some(t) = time_constant {
                p.servo_time_constant_s = t;
            }
            if let Some(k) = gain_factor {
                p.servo_gain = nominal * k;
            }
            if let Some(b) = bias {
                cart.set_command_bias(b * velocity_unit / nominal);
            }
        }
    }

    // --- process values and frames ---------------------------------------------------------

    fn statusword(&self) -> Statusword {
        let enabled = self.state == State::OperationEnabled;
        let target_reached = enabled && self.demand == self.effective_setpoint();
        let saturated = self.saturated;
        Statusword::for_state(self.state)
            .with_voltage_enabled(self.state.voltage_enabled())
            .with_remote(true)
            .with_target_reached(target_reached)
            .with_internal_limit_active(self.beyond_limit || saturated)
    }

    fn refresh_process_values(&mut self) {
        let inputs = ProcessInputs {
            steps: self.sim.steps(),
            state: self.state,
            controlword: self.controlword.0,
            mode: self.mode,
            setpoint: self.setpoint.to_bits(),
            demand: self.demand.to_bits(),
            input: self.input.to_bits(),
            saturated: self.saturated,
            beyond_limit: self.beyond_limit,
        };
        if self.process_inputs == Some(inputs) {
            return;
        }
        self.process_inputs = Some(inputs);
        let s = self.sim.plant().state();
        let (position, velocity) = match self.sim.plant() {
            Plant::Cart(_) => (s[0], s[1]),
            Plant::Rotary(_) => (s[0], s[2]),
        };
        let statusword = self.statusword();
        let position_unit = self.setup.position_per_unit();
        let velocity_unit = self.setup.velocity_per_unit();
        // The drive's own encoder counts the motor's way.
        let direction = self.setup.direction;
        let mode = i8::from(self.mode);
        let volts_mv = to_units_i32(self.input, 1e-3);
        let od = self.slave.od_mut();
        od.set(od::STATUSWORD.var(), Value::U16(statusword.0));
        od.set(od::MODES_OF_OPERATION_DISPLAY.var(), Value::I8(mode));
        od.set(
            od::POSITION_ACTUAL.var(),
            Value::I32(to_units_i32(
                direction * (position - self.origin),
                position_unit,
            )),
        );
        od.set(
            od::VELOCITY_ACTUAL.var(),
            Value::I32(to_units_i32(direction * velocity, velocity_unit)),
        );
        od.set(od::VOLTAGE_ACTUAL.var(), Value::I32(volts_mv));
    }

    /// The true plant state, as the plant link carries it.
    pub fn plant_state(&self) -> PlantState {
        let s = self.sim.plant().state();
        // The rates with the input of the last step held, as it is until the next change.
        let d = self.sim.derivative(self.setup.direction * self.input);
        let (position, velocity, acceleration) = match self.sim.plant() {
            Plant::Cart(_) => ([s[0], s[2]], [s[1], s[3]], [d[1], d[3]]),
            Plant::Rotary(_) => ([s[0], s[1]], [s[2], s[3]], [d[2], d[3]]),
        };
        let mut bits = 0;
        if matches!(self.state, State::Fault | State::FaultReactionActive) {
            bits |= flags::FAULT;
        }
        if self.beyond_limit {
            bits |= flags::TRAVEL_LIMIT;
        }
        if self.is_rotary() {
            bits |= flags::ROTARY;
        }
        if self.saturated {
            bits |= flags::SATURATED;
        }
        PlantState {
            time_s: self.sim.time_s(),
            position,
            velocity,
            acceleration: acceleration.map(|a| a as f32),
            command: self.input as f32,
            flags: bits,
            // The shell knows the clock: it stamps the state when it sends it.
            stamp_ns: 0,
        }
    }

    fn classify_foreign<F: Frame>(&mut self, frame: &F) {
        let me = self.setup.catalogue.nodes.drive;
        let addressed_to_me = match frame_cob_id(frame) {
            Ok(cob) => {
                let (_, node) = cob.function();
                node == Some(me) || frame.is_remote_frame()
            }
            Err(_) => true,
        };
        if addressed_to_me {
            self.counters.unexpected += 1;
        } else {
            self.counters.foreign += 1;
        }
    }
}

#[cfg(test)]
mod test;

/// Move `value` towards `target` by at most `max_step`; a zero or non-finite step (a ramp
/// object of 0) jumps.
fn ramp(value: f64, target: f64, max_step: f64) -> f64 {
    if !max_step.is_finite() || max_step <= 0.0 || (target - value).abs() <= max_step {
        target
    } else if target > value {
        value + max_step
    } else {
        value - max_step
    }
}
