//! An emulated LWA3: a chain of M5 modules answering on a bus exactly as the spec says, with
//! joint dynamics and injectable faults, driven by an injected clock.
//!
//! What is emulated, per module:
//! - replies: echo acks of RESET / HOME / HALT / SAVEPOS / SAVEPARAMS / SETPARAM, GETPARAM
//!   replies with the parameter's type, extended motion acks `0B <id> <pos before> <state> <dio>`;
//!   garbage and frames for other modules are ignored, as a module would;
//! - state: the state word and the short state byte; HALT stops at once, engages the brake and
//!   refuses motion until RESET; RESET clears errors (unless a fault is sticky) and the halt;
//!   HOME takes [`ModuleSpec::homing_ns`] with INPROGRESS set, then HOME_OK (the position is kept:
//!   the emulated encoder reference is already right); motion is refused while not homed;
//! - SYNC_MOTION: motion commands are latched until the STARTMOVE broadcast;
//! - the watchdog: armed by the first WATCHDOG broadcast when WATCHDOG_ENABLE is configured; when
//!   it is not refreshed within [`EmulatorConfig::watchdog_timeout_ns`] (unverified on hardware)
//!   a moving module stops with COMM_ERROR | ERROR;
//! - dynamics: velocity, step, ramp modes follow their target within the module's max velocity
//!   and acceleration (fixed substeps); crossing a soft limit stops the joint at the limit with
//!   BEYOND_SOFT | ERROR. Current mode is accepted and holds the joint (no torque model). With a
//!   [`JointPlant`] the modules' velocities are servo set-points and the plant's joints are
//!   what they report (positions, velocities, and the motor currents of its torques);
//! - motor current (ACT_FCUR): what a caller set through [`Emulator::set_current_a`], or the
//!   current that delivers the joint torque set through [`Emulator::set_joint_torque`] at the
//!   module's velocity, friction included, by the same [`MotorConstants`] the driver converts
//!   with (a simulated lab feeds its multibody's torques here). Zero by default (a gravity-free,
//!   unloaded arm), and zero while the brake is on (the brake carries the load).
//!
//! Faults ([`Fault`]): reply latency, dropped or corrupted replies (any, or those to one
//! parameter, e.g. ACT_FCUR), a module that stops
//! answering, any state-word error raised mid-motion; bus-off is a fault of the
//! [`EmulatedBus`].
//!
//! # Real-time
//! The emulator allocates only in `new`; handling a frame and advancing time are allocation-free.

use super::bus::{Bus, BusClock, BusError, BusStats, Endpoint, pair};
use super::codec::{
    BroadcastCommand, Command, Frame, M5Frame, ModuleId, Motion, ParamId, ParamValue, Reply,
    ShortState, StateWord, decode, encode,
};
use super::consts::{cmd, config, short, state};
use super::motors::{MotorConstants, MotorTable};
use crate::{JointLimits, JointVec, N_JOINTS, TimestampNs};

/// One emulated module's fixed facts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModuleSpec {
    /// Module id (1..=31).
    pub id: u8,
    /// DEF_SERIALNO.
    pub serial: u32,
    /// DEF_VERSION.
    pub version: u16,
    /// ACT_FMINPOS, rad.
    pub min_pos_rad: f32,
    /// ACT_FMAXPOS, rad.
    pub max_pos_rad: f32,
    /// ACT_FMAXVEL, rad/s.
    pub max_vel_rad_s: f32,
    /// ACT_FMAXACC, rad/s^2.
    pub max_acc_rad_s2: f32,
    /// ACT_FMAXCUR, A.
    pub max_cur_a: f32,
    /// ACT_CONFIG.
    pub config: u32,
    /// Initial position, rad.
    pub q0_rad: f64,
    /// Homed at power-up.
    pub homed: bool,
    /// How long HOME takes, ns.
    pub homing_ns: u64,
    /// Time from a request's arrival to its reply leaving, ns.
    pub reply_latency_ns: u64,
}

/// The emulated chain.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The modules, base to tip.
    pub modules: [ModuleSpec; N_JOINTS],
    /// Watchdog timeout, ns (unverified on hardware: one driver refreshes every 40 ms).
    pub watchdog_timeout_ns: u64,
    /// Integration substep, ns.
    pub substep_ns: u64,
    /// Unverified spec variant: the short state's ERROR bit is also set when HALTED or when
    /// HOME_OK is clear.
    pub short_error_on_halt_or_unhomed: bool,
}

impl EmulatorConfig {
    /// Seven modules with ids 1..=7, the position and velocity limits of `limits`, starting at
    /// `q0`, homed, with SYNC_MOTION, WATCHDOG_ENABLE and BRAKE_PRESENT configured, 8 rad/s^2
    /// acceleration (an emulator choice; the deployed drivers limited themselves to 0.8) and a
    /// 100 us reply latency.
    #[must_use]
    pub fn lwa3(limits: &JointLimits, q0: &JointVec) -> Self {
        let modules = core::array::from_fn(|i| ModuleSpec {
            id: (i + 1) as u8,
            serial: 0x0005_1000 + i as u32,
            version: 0x3523,
            min_pos_rad: limits.pos_min_rad[i] as f32,
            max_pos_rad: limits.pos_max_rad[i] as f32,
            max_vel_rad_s: limits.vel_max_rad_s[i] as f32,
            max_acc_rad_s2: 8.0,
            max_cur_a: 10.0,
            config: config::SYNC_MOTION | config::WATCHDOG_ENABLE | config::BRAKE_PRESENT,
            q0_rad: q0[i],
            homed: true,
            homing_ns: 2_000_000_000,
            reply_latency_ns: 100_000,
        });
        Self {
            modules,
            watchdog_timeout_ns: 100_000_000,
            substep_ns: 250_000,
            short_error_on_halt_or_unhomed: false,
        }
    }
}

/// A fault to inject into one module (by module id).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// Replies leave this long after the request arrives.
    Latency {
        /// Module id.
        module: u8,
        /// Latency, ns.
        ns: u64,
    },
    /// The next `count` replies are lost.
    DropReplies {
        /// Module id.
        module: u8,
        /// How many.
        count: u32,
    },
    /// The next `count` replies are corrupted (truncated, or an unknown command byte).
    CorruptReplies {
        /// Module id.
        module: u8,
        /// How many.
        count: u32,
    },
    /// The next `count` replies to GETPARAM `param` are lost (other replies go out).
    DropParamReplies {
        /// Module id.
        module: u8,
        /// The parameter.
        param: ParamId,
        /// How many.
        count: u32,
    },
    /// The next `count` replies to GETPARAM `param` are corrupted (truncated by a byte).
    CorruptParamReplies {
        /// Module id.
        module: u8,
        /// The parameter.
        param: ParamId,
        /// How many.
        count: u32,
    },
    /// Before each of its next `count` replies the module sends an unsolicited one (an
    /// ACT_FPOS value nobody asked for): a reply to a request never sent.
    SpuriousReplies {
        /// Module id.
        module: u8,
        /// How many.
        count: u32,
    },
    /// The module stops answering (and stops acting on frames) until cleared.
    Silent {
        /// Module id.
        module: u8,
        /// On or off.
        on: bool,
    },
    /// The module raises `flags | ERROR` now and stops. A sticky fault survives RESET.
    Raise {
        /// Module id.
        module: u8,
        /// State word bits (e.g. TOW_ERROR, BEYOND_SOFT, POWERFAULT).
        flags: u32,
        /// Survives RESET.
        sticky: bool,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Idle,
    Vel(f64),
    Step { target: f64, until_ns: TimestampNs },
    Ramp { target: f64 },
    Hold,
}

/// What loads a module's motor.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Load {
    /// A current, A.
    Current(f64),
    /// A joint torque the motor must deliver, N m, through these constants.
    Torque {
        torque_nm: f64,
        motor: MotorConstants,
    },
}

#[derive(Debug, Clone, Copy)]
struct Module {
    spec: ModuleSpec,
    q: f64,
    v: f64,
    state: u32,
    config: u32,
    mode: Mode,
    latched: Option<Mode>,
    ramp_vel: f64,
    ramp_acc: f64,
    watchdog_at: Option<TimestampNs>,
    homing_until: Option<TimestampNs>,
    sticky: u32,
    drop: u32,
    corrupt: u32,
    spurious: u32,
    /// Replies to GETPARAM of this parameter to lose / corrupt, and how many.
    drop_param: (Option<ParamId>, u32),
    corrupt_param: (Option<ParamId>, u32),
    silent: bool,
    latency_ns: u64,
    load: Load,
    /// The plant's measured joint velocity, when a plant moves the joint (the servo's set-point
    /// is `v`).
    qd_measured: Option<f64>,
}

/// A read-only view of one emulated module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModuleView {
    /// Position, rad.
    pub q_rad: f64,
    /// Velocity, rad/s.
    pub qd_rad_s: f64,
    /// State word.
    pub state: StateWord,
    /// The motor current ACT_FCUR reports now, A.
    pub current_a: f64,
}

/// The joints a [`JointPlant`] measured after its step, base to tip.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantJoints {
    /// Positions, rad.
    pub q_rad: JointVec,
    /// Velocities, rad/s.
    pub qd_rad_s: JointVec,
    /// The torques the joints' motors delivered, N m (what the motor currents measure).
    pub torque_nm: JointVec,
}

/// What moves an emulated chain's joints. By default ([`IdealServos`]) nothing outside the
/// emulator: each module integrates its own servo set-point, an ideal servo. A simulated lab
/// puts a physics engine's arm here: the modules keep M5's semantics (modes, limits, halt, brake,
/// watchdog) and compute each joint's servo velocity, the plant moves its joints by it, and the
/// modules then report the plant's positions, velocities and motor currents.
pub trait JointPlant: Send {
    /// The plant's step, ns: the emulator steps the plant each time its clock passes the next
    /// multiple of it. 0: no plant (the modules are their own joints).
    fn period_ns(&self) -> u64;

    /// One step of the plant, ending at `t_ns` on the emulator's clock, with each joint's servo
    /// velocity (rad/s; zero for a braked, halted or stopped module); fills `joints` with what
    /// the joints did.
    fn step(&mut self, t_ns: TimestampNs, qd_servo_rad_s: &JointVec, joints: &mut PlantJoints);
}

/// No plant: each module's joint follows its servo set-point exactly (the emulator's own
/// dynamics, acceleration-limited).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IdealServos;

impl JointPlant for IdealServos {
    fn period_ns(&self) -> u64 {
        0
    }

    fn step(&mut self, _t_ns: TimestampNs, _qd: &JointVec, _joints: &mut PlantJoints) {}
}

/// The emulated chain of modules, its joints moved by plant `P`.
pub struct Emulator<P: JointPlant = IdealServos> {
    cfg: EmulatorConfig,
    modules: [Module; N_JOINTS],
    t_ns: TimestampNs,
    frames_handled: u64,
    plant: P,
    /// When the plant steps next, ns (emulator clock).
    plant_next_ns: TimestampNs,
    /// What turns the plant's torques into the modules' currents.
    plant_motors: Option<MotorTable>,
    /// What the plant's last step filled in (scratch: the modules take it at once).
    plant_joints: PlantJoints,
}

impl Emulator {
    /// Powers the chain up at time `t0_ns`: brakes on, not halted, homed as configured; each
    /// joint is its module's ideal servo.
    #[must_use]
    pub fn new(cfg: EmulatorConfig, t0_ns: TimestampNs) -> Self {
        Emulator::with_plant(cfg, t0_ns, IdealServos, None)
    }
}

impl<P: JointPlant> Emulator<P> {
    /// Powers the chain up at time `t0_ns` (as [`Emulator::new`]) with its joints moved by
    /// `plant`, whose first step ends one plant period after `t0_ns`. The modules report the
    /// plant's joint torques as the currents `motors` says deliver them (none: the currents set
    /// through [`Self::set_current_a`] and the like).
    #[must_use]
    pub fn with_plant(
        cfg: EmulatorConfig,
        t0_ns: TimestampNs,
        plant: P,
        motors: Option<MotorTable>,
    ) -> Self {
        let modules = cfg.modules.map(|spec| {
            let mut st = 0;
            if spec.homed {
                st |= state::HOME_OK;
            }
            if spec.config & config::BRAKE_PRESENT != 0 {
                st |= state::BRAKEACTIVE;
            }
            Module {
                spec,
                q: spec.q0_rad,
                v: 0.0,
                state: st,
                config: spec.config,
                mode: Mode::Idle,
                latched: None,
                ramp_vel: 0.4,
                ramp_acc: 0.2,
                watchdog_at: None,
                homing_until: None,
                sticky: 0,
                drop: 0,
                corrupt: 0,
                spurious: 0,
                drop_param: (None, 0),
                corrupt_param: (None, 0),
                silent: false,
                latency_ns: spec.reply_latency_ns,
                load: Load::Current(0.0),
                qd_measured: None,
            }
        });
        let plant_next_ns = t0_ns + plant.period_ns();
        Self {
            cfg,
            modules,
            t_ns: t0_ns,
            frames_handled: 0,
            plant,
            plant_next_ns,
            plant_motors: motors,
            plant_joints: PlantJoints::default(),
        }
    }

    /// The plant that moves the joints.
    #[must_use]
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The plant, mutably (a simulated lab's world, e.g. to schedule a knock).
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    /// Gives the plant back.
    #[must_use]
    pub fn into_plant(self) -> P {
        self.plant
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &EmulatorConfig {
        &self.cfg
    }

    /// Emulated time, ns.
    #[must_use]
    pub fn now_ns(&self) -> TimestampNs {
        self.t_ns
    }

    /// Frames the modules have received.
    #[must_use]
    pub fn frames_handled(&self) -> u64 {
        self.frames_handled
    }

    /// The module with id `id`.
    #[must_use]
    pub fn module(&self, id: u8) -> Option<ModuleView> {
        self.modules
            .iter()
            .find(|m| m.spec.id == id)
            .map(|m| ModuleView {
                q_rad: m.q,
                qd_rad_s: m.velocity(),
                state: StateWord(m.state),
                current_a: m.current_a(),
            })
    }

    fn set_load(&mut self, id: u8, load: Load) -> bool {
        let Some(m) = self.modules.iter_mut().find(|m| m.spec.id == id) else {
            return false;
        };
        m.load = load;
        true
    }

    /// Makes module `id` report `current_a` amps from now on. Returns false when no module has
    /// that id.
    pub fn set_current_a(&mut self, id: u8, current_a: f64) -> bool {
        self.set_load(id, Load::Current(current_a))
    }

    /// Makes module `id` report, from now on, the current that delivers `torque_nm` to its
    /// joint through `motor` at its velocity of the moment (friction added as
    /// [`MotorConstants::current_for_a`] says). Returns false when no module has that id.
    pub fn set_joint_torque(&mut self, id: u8, torque_nm: f64, motor: &MotorConstants) -> bool {
        self.set_load(
            id,
            Load::Torque {
                torque_nm,
                motor: *motor,
            },
        )
    }

    /// [`Self::set_joint_torque`] for every module, base to tip (module `i` of the chain takes
    /// `torque_nm[i]` and the constants `motors` gives for its id). Returns false, changing
    /// nothing, when `motors` lacks one of the chain's modules.
    ///
    /// # Real-time
    /// Allocation-free: a simulated lab may call it every physics step.
    pub fn set_joint_torques(&mut self, torque_nm: &JointVec, motors: &MotorTable) -> bool {
        if self
            .modules
            .iter()
            .any(|m| motors.for_module(m.spec.id).is_none())
        {
            return false;
        }
        for (i, m) in self.modules.iter_mut().enumerate() {
            if let Some(motor) = motors.for_module(m.spec.id) {
                m.load = Load::Torque {
                    torque_nm: torque_nm[i],
                    motor: *motor,
                };
            }
        }
        true
    }

    /// Injects a fault now. Returns false when no module has that id.
    pub fn inject(&mut self, fault: Fault) -> bool {
        let id = match fault {
            Fault::Latency { module, .. }
            | Fault::DropReplies { module, .. }
            | Fault::CorruptReplies { module, .. }
            | Fault::SpuriousReplies { module, .. }
            | Fault::DropParamReplies { module, .. }
            | Fault::CorruptParamReplies { module, .. }
            | Fault::Silent { module, .. }
            | Fault::Raise { module, .. } => module,
        };
        let Some(m) = self.modules.iter_mut().find(|m| m.spec.id == id) else {
            return false;
        };
        match fault {
            Fault::Latency { ns, .. } => m.latency_ns = ns,
            Fault::DropReplies { count, .. } => m.drop = count,
            Fault::CorruptReplies { count, .. } => m.corrupt = count,
            Fault::SpuriousReplies { count, .. } => m.spurious = count,
            Fault::DropParamReplies { param, count, .. } => m.drop_param = (Some(param), count),
            Fault::CorruptParamReplies { param, count, .. } => {
                m.corrupt_param = (Some(param), count);
            }
            Fault::Silent { on, .. } => m.silent = on,
            Fault::Raise { flags, sticky, .. } => {
                m.state |= flags | state::ERROR;
                if sticky {
                    m.sticky |= flags;
                }
                m.stop();
            }
        }
        true
    }

    /// Advances the joints to `t_ns` (no-op for earlier times). With a plant, the substeps end
    /// on the plant's steps too, and after each plant step the modules take its joints.
    pub fn advance_to(&mut self, t_ns: TimestampNs) {
        let sub = self.cfg.substep_ns.max(1);
        let plant_period = self.plant.period_ns();
        while self.t_ns < t_ns {
            let mut dt_ns = sub.min(t_ns - self.t_ns);
            if plant_period > 0 {
                dt_ns = dt_ns.min(self.plant_next_ns.saturating_sub(self.t_ns).max(1));
            }
            let t_end = self.t_ns + dt_ns;
            for m in &mut self.modules {
                m.step(t_end, dt_ns as f64 * 1e-9, self.cfg.watchdog_timeout_ns);
            }
            self.t_ns = t_end;
            if plant_period > 0 && t_end >= self.plant_next_ns {
                self.step_plant(t_end);
                self.plant_next_ns += plant_period;
            }
        }
    }

    /// One plant step at the modules' servo velocities; the modules then take its joints.
    fn step_plant(&mut self, t_ns: TimestampNs) {
        let qd_servo = JointVec::from_fn(|i, _| self.modules[i].v);
        self.plant.step(t_ns, &qd_servo, &mut self.plant_joints);
        let j = &self.plant_joints;
        for (i, m) in self.modules.iter_mut().enumerate() {
            m.q = j.q_rad[i];
            m.qd_measured = Some(j.qd_rad_s[i]);
            if let Some(motor) = self
                .plant_motors
                .as_ref()
                .and_then(|t| t.for_module(m.spec.id))
            {
                m.load = Load::Torque {
                    torque_nm: j.torque_nm[i],
                    motor: *motor,
                };
            }
        }
    }

    /// Handles one frame that arrived at `at_ns`; replies go to `out(earliest_departure, frame)`.
    pub fn handle(&mut self, at_ns: TimestampNs, frame: &Frame, out: &mut dyn FnMut(u64, &Frame)) {
        self.advance_to(at_ns);
        self.frames_handled += 1;
        // A module ignores what it cannot parse: the host sees a missing reply.
        let Ok(msg) = decode(frame) else {
            return;
        };
        let short_err = self.cfg.short_error_on_halt_or_unhomed;
        match msg {
            M5Frame::Broadcast { command, .. } => {
                for m in self.modules.iter_mut().filter(|m| !m.silent) {
                    match command {
                        BroadcastCommand::StartMove => {
                            if let Some(mode) = m.latched.take() {
                                m.start(mode, at_ns);
                            }
                        }
                        BroadcastCommand::Watchdog => m.watchdog_at = Some(at_ns),
                        BroadcastCommand::RecalcPid => {}
                    }
                }
            }
            M5Frame::Command { module, command } => {
                let Some(m) = self.find(module) else { return };
                let reply = m.command(command, at_ns, short_err);
                if let Some(r) = reply {
                    m.reply(module, &r, at_ns, out);
                }
            }
            M5Frame::Get { module, param } => {
                let Some(m) = self.find(module) else { return };
                let value = m.get(param, short_err);
                m.reply(module, &Reply::Param { param, value }, at_ns, out);
            }
            M5Frame::Reply { .. } | M5Frame::State { .. } => {}
        }
    }

    fn find(&mut self, id: ModuleId) -> Option<&mut Module> {
        self.modules
            .iter_mut()
            .find(|m| m.spec.id == id.get() && !m.silent)
    }

    /// Serves the emulated chain on a real bus (e.g. SocketCAN) until `stop` is set: receives,
    /// advances the dynamics to the bus clock, replies at once (configured latencies are not
    /// waited for here: the real bus has its own).
    ///
    /// # Errors
    /// The first bus error.
    pub fn serve<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &std::sync::atomic::AtomicBool,
    ) -> Result<(), BusError> {
        let mut pending = [Frame::default(); 2];
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            let got = bus.receive(1_000_000)?;
            let now = bus.now_ns();
            self.advance_to(now);
            let Some(f) = got else { continue };
            let mut n = 0usize;
            self.handle(now, &f, &mut |_, r| {
                if n < pending.len() {
                    pending[n] = *r;
                    n += 1;
                }
            });
            for r in &pending[..n] {
                bus.send(r)?;
            }
        }
        Ok(())
    }
}

impl Module {
    fn current_a(&self) -> f64 {
        if self.state & state::BRAKEACTIVE != 0 {
            return 0.0;
        }
        match self.load {
            Load::Current(a) => a,
            Load::Torque { torque_nm, motor } => motor.current_for_a(torque_nm, self.velocity()),
        }
    }

    /// The joint's velocity: the plant's when one moves it, else the servo's.
    fn velocity(&self) -> f64 {
        self.qd_measured.unwrap_or(self.v)
    }

    fn refuses_motion(&self) -> bool {
        self.state & (state::HALTED | state::ERROR) != 0
            || self.state & state::HOME_OK == 0
            || self.homing_until.is_some()
    }

    fn stop(&mut self) {
        self.mode = Mode::Idle;
        self.latched = None;
        self.v = 0.0;
    }

    fn short_state(&self, short_err: bool) -> ShortState {
        let mut b = 0u8;
        if self.state & state::ERROR != 0
            || (short_err && (self.state & state::HALTED != 0 || self.state & state::HOME_OK == 0))
        {
            b |= short::ERROR;
        }
        if self.v.abs() > 1e-9 {
            b |= short::MOTION;
        }
        if let Mode::Ramp { target } = self.mode
            && (self.q - target).abs() < 1e-6
            && self.v == 0.0
        {
            b |= short::RAMP_END;
        }
        if self.homing_until.is_some() {
            b |= short::INPROGRESS;
        }
        ShortState(b)
    }

    fn state_word(&self) -> u32 {
        let mut s = self.state & !(state::MOTION | state::INPROGRESS);
        if self.v.abs() > 1e-9 {
            s |= state::MOTION;
        }
        if self.homing_until.is_some() {
            s |= state::INPROGRESS;
        }
        s
    }

    fn start(&mut self, mode: Mode, at_ns: TimestampNs) {
        if self.refuses_motion() {
            return;
        }
        self.state &= !state::BRAKEACTIVE;
        self.mode = match mode {
            Mode::Step { target, until_ns } => Mode::Step {
                target,
                until_ns: at_ns + until_ns,
            },
            other => other,
        };
    }

    fn command(&mut self, c: Command, at_ns: TimestampNs, short_err: bool) -> Option<Reply> {
        match c {
            Command::Reset => {
                self.state &= !(state::HALTED | state::ERROR) & !self.fault_mask();
                self.state |= self.sticky;
                if self.sticky != 0 {
                    self.state |= state::ERROR;
                }
                self.stop();
                self.watchdog_at = None;
                Some(Reply::Ack {
                    command: cmd::RESET,
                })
            }
            Command::Home => {
                if self.state & (state::HALTED | state::ERROR) == 0 {
                    self.homing_until = Some(at_ns + self.spec.homing_ns);
                    self.state &= !state::HOME_OK;
                }
                Some(Reply::Ack { command: cmd::HOME })
            }
            Command::Halt => {
                self.stop();
                self.state |= state::HALTED;
                if self.config & config::BRAKE_PRESENT != 0 {
                    self.state |= state::BRAKEACTIVE;
                }
                self.watchdog_at = None;
                Some(Reply::Ack { command: cmd::HALT })
            }
            Command::SavePos => Some(Reply::Ack {
                command: cmd::SAVEPOS,
            }),
            Command::SaveParams => Some(Reply::Ack {
                command: cmd::SAVEPARAMS,
            }),
            Command::SetParam { param, value } => {
                match (param, value) {
                    (ParamId::ActConfig, ParamValue::U32(v)) => self.config = v,
                    (ParamId::FRampVel, ParamValue::F32(v)) => self.ramp_vel = f64::from(v),
                    (ParamId::FRampAcc, ParamValue::F32(v)) => self.ramp_acc = f64::from(v),
                    _ => {}
                }
                Some(Reply::SetParamAck { param })
            }
            Command::Move { motion, acked } => {
                let pos_before = self.q as f32;
                let mode = match motion {
                    Motion::FVel { vel_rad_s } => Some(Mode::Vel(f64::from(vel_rad_s))),
                    Motion::FStep { pos_rad, time_ms } => Some(Mode::Step {
                        target: f64::from(pos_rad),
                        // Relative here; made absolute when the motion starts.
                        until_ns: u64::from(time_ms) * 1_000_000,
                    }),
                    Motion::FRamp { pos_rad } => Some(Mode::Ramp {
                        target: f64::from(pos_rad),
                    }),
                    Motion::FCur { .. } | Motion::ICur { .. } => Some(Mode::Hold),
                    // Integer modes need the encoder resolution, which the spec does not give.
                    Motion::IRamp { .. } | Motion::IStep { .. } | Motion::IVel { .. } => None,
                };
                if let Some(mode) = mode
                    && !self.refuses_motion()
                {
                    if self.config & config::SYNC_MOTION != 0 {
                        self.latched = Some(mode);
                    } else {
                        self.start(mode, at_ns);
                    }
                }
                let disable_ack = self.config & config::DISABLE_ACK != 0;
                (acked && !disable_ack).then(|| Reply::Motion {
                    motion_id: motion.plain_id() + super::consts::motion::EXT_OFFSET,
                    pos_rad: pos_before,
                    state: self.short_state(short_err),
                    dio: 0,
                })
            }
        }
    }

    fn fault_mask(&self) -> u32 {
        StateWord(u32::MAX).fault_bits()
    }

    fn get(&self, p: ParamId, short_err: bool) -> ParamValue {
        let s = &self.spec;
        match p {
            ParamId::ActFPos => ParamValue::F32(self.q as f32),
            ParamId::ActFVel => ParamValue::F32(self.velocity() as f32),
            ParamId::ActFCur => ParamValue::F32(self.current_a() as f32),
            ParamId::ActState => ParamValue::U32(self.state_word()),
            ParamId::ActConfig => ParamValue::U32(self.config),
            ParamId::ActFPosStateDio => ParamValue::PosStateDio {
                pos_rad: self.q as f32,
                state: self.short_state(short_err),
                dio: 0,
            },
            ParamId::ActFMinPos => ParamValue::F32(s.min_pos_rad),
            ParamId::ActFMaxPos => ParamValue::F32(s.max_pos_rad),
            ParamId::ActFMaxVel => ParamValue::F32(s.max_vel_rad_s),
            ParamId::ActFMaxAcc => ParamValue::F32(s.max_acc_rad_s2),
            ParamId::ActFMaxCur => ParamValue::F32(s.max_cur_a),
            ParamId::FRampVel => ParamValue::F32(self.ramp_vel as f32),
            ParamId::FRampAcc => ParamValue::F32(self.ramp_acc as f32),
            ParamId::DefSerialNo => ParamValue::U32(s.serial),
            ParamId::DefConfig => ParamValue::U32(s.config),
            ParamId::DefVersion => ParamValue::U16(s.version),
            ParamId::DefCanBaudrate => ParamValue::U16(1000),
            ParamId::DefSetup => ParamValue::U32(0),
            ParamId::FTemp => ParamValue::F32(35.0),
        }
    }

    fn reply(
        &mut self,
        module: ModuleId,
        r: &Reply,
        at_ns: TimestampNs,
        out: &mut dyn FnMut(u64, &Frame),
    ) {
        let to_param = match r {
            Reply::Param { param, .. } => Some(*param),
            _ => None,
        };
        let hits = |(p, n): &mut (Option<ParamId>, u32)| {
            let hit = *n > 0 && p.is_some() && *p == to_param;
            if hit {
                *n -= 1;
            }
            hit
        };
        if hits(&mut self.drop_param) {
            return;
        }
        let corrupt_this = hits(&mut self.corrupt_param);
        if self.drop > 0 {
            self.drop -= 1;
            return;
        }
        if self.spurious > 0 {
            self.spurious -= 1;
            let extra = Reply::Param {
                param: ParamId::ActFPos,
                value: ParamValue::F32(self.q as f32),
            };
            if let Ok(f) = encode(&M5Frame::Reply {
                module,
                reply: extra,
            }) {
                out(at_ns + self.latency_ns, &f);
            }
        }
        let Ok(mut f) = encode(&M5Frame::Reply { module, reply: *r }) else {
            return;
        };
        if corrupt_this || self.corrupt > 0 {
            if !corrupt_this {
                self.corrupt -= 1;
            }
            let p = f.payload();
            let mut d = [0u8; 8];
            d[..p.len()].copy_from_slice(p);
            let corrupted = if p.len() > 2 {
                Frame::data_frame(f.raw_id(), &d[..p.len() - 1])
            } else {
                d[0] = 0x5A;
                Frame::data_frame(f.raw_id(), &d[..p.len()])
            };
            if let Some(c) = corrupted {
                f = c;
            }
        }
        out(at_ns + self.latency_ns, &f);
    }

    fn step(&mut self, t_end: TimestampNs, dt: f64, wdg_timeout_ns: u64) {
        if let Some(until) = self.homing_until
            && t_end >= until
        {
            self.homing_until = None;
            self.state |= state::HOME_OK;
        }
        if let Some(w) = self.watchdog_at {
            let moving = !matches!(self.mode, Mode::Idle) || self.v != 0.0;
            if self.config & config::WATCHDOG_ENABLE != 0
                && self.state & state::HALTED == 0
                && t_end.saturating_sub(w) > wdg_timeout_ns
                && moving
            {
                self.state |= state::COMM_ERROR | state::ERROR;
                self.stop();
            }
        }
        if self.state & state::BRAKEACTIVE != 0 {
            self.v = 0.0;
            return;
        }
        let vmax = f64::from(self.spec.max_vel_rad_s);
        let amax = f64::from(self.spec.max_acc_rad_s2);
        let v_des = match self.mode {
            Mode::Idle | Mode::Hold => 0.0,
            Mode::Vel(v) => v,
            Mode::Step { target, until_ns } => {
                let remaining = until_ns.saturating_sub(t_end) as f64 * 1e-9;
                (target - self.q) / remaining.max(dt)
            }
            Mode::Ramp { target } => {
                let d = target - self.q;
                // Trapezoid: the fastest speed from which the ramp can still stop at the target.
                let v_stop = (2.0 * self.ramp_acc * d.abs()).sqrt();
                d.signum() * v_stop.min(self.ramp_vel).min(d.abs() / dt)
            }
        }
        .clamp(-vmax, vmax);
        let dv = (v_des - self.v).clamp(-amax * dt, amax * dt);
        self.v += dv;
        self.q += self.v * dt;
        let lo = f64::from(self.spec.min_pos_rad);
        let hi = f64::from(self.spec.max_pos_rad);
        if self.q < lo || self.q > hi {
            self.q = self.q.clamp(lo, hi);
            self.state |= state::BEYOND_SOFT | state::ERROR;
            self.stop();
        }
    }
}

/// How the emulated bus stands in for the host's sleep between cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmulatedPacing {
    /// Time passes only by frames and latencies: cycles run as fast as the bus allows.
    FreeRunning,
    /// The host sleeps to its next deadline after each STARTMOVE: the STARTMOVE send returns
    /// `period_ns` after the first frame of its cycle, as the runner's sleep at the end of its
    /// loop would. On a simulated clock this makes lockstep runs take the real period per
    /// cycle.
    Lockstep {
        /// The cycle period, ns.
        period_ns: u64,
    },
}

/// The in-process emulated bus: the host's [`Endpoint`], the emulated chain on the other
/// endpoint, stepped by the host's bus calls on the same thread (no threads, deterministic with a
/// [`crate::SimClock`]).
pub struct EmulatedBus<C: BusClock, P: JointPlant = IdealServos> {
    host: Endpoint<C>,
    device: Endpoint<C>,
    emulator: Emulator<P>,
    clock: C,
    pacing: EmulatedPacing,
    cycle_start_ns: Option<TimestampNs>,
    bus_off: bool,
    sent: u64,
    /// Replies computed but not yet on the wire, by ready time: they take the wire only when it
    /// falls idle at or after their ready time, competing with the host's frames by arbitration
    /// (replies have the lower ids, so they win a tie).
    pending: [(TimestampNs, Frame); PENDING_CAPACITY],
    n_pending: usize,
    /// Faults to inject later, by time (`None`: bus-off), sorted; the first `n_scheduled`.
    scheduled: [(TimestampNs, Option<Fault>); SCHEDULE_CAPACITY],
    n_scheduled: usize,
}

/// Replies the emulated bus can hold before they reach the wire.
const PENDING_CAPACITY: usize = 64;

/// Faults the emulated bus can hold for later injection.
pub const SCHEDULE_CAPACITY: usize = 16;

impl<C: BusClock> EmulatedBus<C> {
    /// An emulated chain powered up now on `clock`, its joints ideal servos.
    #[must_use]
    pub fn new(cfg: EmulatorConfig, clock: C, pacing: EmulatedPacing) -> Self {
        let emulator = Emulator::new(cfg, clock.now_ns());
        EmulatedBus::with_emulator(emulator, clock, pacing)
    }
}

impl<C: BusClock, P: JointPlant> EmulatedBus<C, P> {
    /// The chain `emulator` (e.g. [`Emulator::with_plant`], powered up at `clock`'s now) on an
    /// in-process bus on `clock`.
    #[must_use]
    pub fn with_emulator(emulator: Emulator<P>, clock: C, pacing: EmulatedPacing) -> Self {
        let (host, device) = pair(&clock);
        Self {
            host,
            device,
            emulator,
            clock,
            pacing,
            cycle_start_ns: None,
            bus_off: false,
            sent: 0,
            pending: [(0, Frame::default()); PENDING_CAPACITY],
            n_pending: 0,
            scheduled: [(0, None); SCHEDULE_CAPACITY],
            n_scheduled: 0,
        }
    }

    /// Injects `fault` at `at_ns` on the bus clock (`None`: the controller goes bus-off), at
    /// the first bus call at or after that time: a fault "mid-push" lands on the same cycle of
    /// every lockstep run. Returns false when [`SCHEDULE_CAPACITY`] faults are already waiting.
    pub fn schedule(&mut self, at_ns: TimestampNs, fault: Option<Fault>) -> bool {
        if self.n_scheduled == SCHEDULE_CAPACITY {
            return false;
        }
        let mut k = self.n_scheduled;
        while k > 0 && self.scheduled[k - 1].0 > at_ns {
            self.scheduled[k] = self.scheduled[k - 1];
            k -= 1;
        }
        self.scheduled[k] = (at_ns, fault);
        self.n_scheduled += 1;
        true
    }

    /// Applies the scheduled faults whose time has come.
    fn apply_scheduled(&mut self) {
        let now = self.clock.now_ns();
        while self.n_scheduled > 0 && self.scheduled[0].0 <= now {
            let (_, f) = self.scheduled[0];
            self.scheduled.copy_within(1..self.n_scheduled, 0);
            self.n_scheduled -= 1;
            match f {
                Some(f) => {
                    self.emulator.inject(f);
                }
                None => self.bus_off = true,
            }
        }
    }

    /// The emulated chain.
    #[must_use]
    pub fn emulator(&self) -> &Emulator<P> {
        &self.emulator
    }

    /// The emulated chain, to inject faults.
    pub fn emulator_mut(&mut self) -> &mut Emulator<P> {
        &mut self.emulator
    }

    /// Injects a fault (see [`Emulator::inject`]).
    pub fn inject(&mut self, fault: Fault) -> bool {
        self.emulator.inject(fault)
    }

    /// Puts the controller bus-off (every call fails with [`BusError::BusOff`]) or back on.
    pub fn set_bus_off(&mut self, off: bool) {
        self.bus_off = off;
    }

    /// Lets `dt_ns` pass with no traffic (the host doing something else).
    pub fn idle_ns(&mut self, dt_ns: u64) {
        // Replies still pending go out meanwhile (a queue error is not the idle host's).
        let _ = self.flush(true);
        self.clock.wait_until_ns(self.clock.now_ns() + dt_ns);
        self.emulator.advance_to(self.clock.now_ns());
    }

    /// Wire statistics.
    #[must_use]
    pub fn stats(&self) -> BusStats {
        self.host.stats()
    }

    /// Frames the host has sent.
    #[must_use]
    pub fn frames_sent(&self) -> u64 {
        self.sent
    }

    /// The clock.
    #[must_use]
    pub fn clock(&self) -> &C {
        &self.clock
    }
}

impl<C: BusClock, P: JointPlant> EmulatedBus<C, P> {
    /// Gives the emulated chain back (its plant: [`Emulator::into_plant`]).
    #[must_use]
    pub fn into_emulator(self) -> Emulator<P> {
        self.emulator
    }

    /// Puts pending replies on the wire in ready order: all of them (`all`: the host is
    /// listening), or those ready by the time the wire would take a host frame offered now.
    fn flush(&mut self, all: bool) -> Result<(), BusError> {
        while self.n_pending > 0 {
            let (ready, f) = self.pending[0];
            if !all {
                let start = self.clock.now_ns().max(self.host.wire_free_at_ns());
                if ready > start {
                    break;
                }
            }
            self.pending.copy_within(1..self.n_pending, 0);
            self.n_pending -= 1;
            self.device.send_at(&f, ready)?;
        }
        Ok(())
    }

    fn queue_reply(&mut self, ready: TimestampNs, f: &Frame) -> Result<(), BusError> {
        if self.n_pending == PENDING_CAPACITY {
            return Err(BusError::TxFull);
        }
        // Insertion by ready time, stable for equal times.
        let mut k = self.n_pending;
        while k > 0 && self.pending[k - 1].0 > ready {
            self.pending[k] = self.pending[k - 1];
            k -= 1;
        }
        self.pending[k] = (ready, *f);
        self.n_pending += 1;
        Ok(())
    }
}

impl<C: BusClock + Send, P: JointPlant> Bus for EmulatedBus<C, P> {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.apply_scheduled();
        if self.bus_off {
            return Err(BusError::BusOff);
        }
        if self.cycle_start_ns.is_none() {
            self.cycle_start_ns = Some(self.clock.now_ns());
        }
        // Replies ready when the wire would take this frame go first (lower ids win).
        self.flush(false)?;
        let at = self.host.send_at(frame, 0)?;
        self.sent += 1;
        // The modules see it when its last bit is in.
        if let Some(tf) = self.device.try_receive_by(at)? {
            let mut replies = [(0u64, Frame::default()); 2];
            let mut n = 0usize;
            self.emulator
                .handle(tf.at_ns, &tf.frame, &mut |earliest, r| {
                    if n < replies.len() {
                        replies[n] = (earliest, *r);
                        n += 1;
                    }
                });
            for (ready, r) in &replies[..n] {
                self.queue_reply(*ready, r)?;
            }
        }
        let is_startmove = frame.raw_id() == super::consts::id::BROADCAST
            && frame.payload().first() == Some(&cmd::STARTMOVE);
        if is_startmove
            && let (EmulatedPacing::Lockstep { period_ns }, Some(s)) =
                (self.pacing, self.cycle_start_ns.take())
        {
            self.clock.wait_until_ns(s + period_ns);
            self.emulator.advance_to(self.clock.now_ns());
        }
        Ok(())
    }

    fn receive(&mut self, timeout_ns: u64) -> Result<Option<Frame>, BusError> {
        self.apply_scheduled();
        if self.bus_off {
            return Err(BusError::BusOff);
        }
        // The host listens: nothing of its own competes for the wire.
        self.flush(true)?;
        let r = self.host.receive(timeout_ns)?;
        self.emulator.advance_to(self.clock.now_ns());
        Ok(r)
    }

    fn now_ns(&self) -> TimestampNs {
        self.clock.now_ns()
    }
}
