//! `Lwa3<B: Bus>`: the Schunk LWA3 as a [`crate::Arm`] over any [`Bus`].
//!
//! - `configure` probes each module (version, serial, limits, state, config) and refuses a
//!   module in ERROR or whose limits disagree with the expected ones (from the URDF, passed in),
//!   naming the module;
//! - `activate` resets every module, homes those that need it, releases the brakes (a zero
//!   velocity motion) and checks that no module is halted, in error or braked;
//! - the arm's position limits ([`crate::Arm::info`]) lie [`Lwa3Config::soft_limit_margin_rad`]
//!   inside the modules' soft limits, and each commanded velocity is one a module decelerating
//!   at its ACT_FMAXACC can stop from before them (a module past its soft limit faults);
//! - each `write` is one streaming cycle: MoveStepExt for modules configured to use it, else
//!   MoveVelExt, each ack awaited within its timeout; then the motor current (GETPARAM
//!   ACT_FCUR) of [`Lwa3Config::current_reads_per_cycle`] modules, round robin, each reply
//!   awaited like an ack (or, when pipelined, the requests sent right after the motion
//!   commands and every reply collected in whatever order it comes); a WATCHDOG broadcast
//!   when due; the STARTMOVE broadcast last;
//! - `read` returns the positions of the last cycle's acks and velocities from consecutive
//!   acks, or polls ACT_FPOSSTATEDIO / ACT_FVEL when no cycle ran since the last read;
//! - `read`'s `effort_nm` is each joint's torque from its last motor current, converted with the
//!   module's [`MotorConstants`] (`k_t N I` less the joint friction at the velocity of the
//!   moment; see [`super::motors`]): the motor torque the push-force estimator expects. A joint
//!   whose current is older than [`Lwa3Config::current_max_age_ns`] (relative to the joint
//!   sample), or was never read, reports NaN: not measured. The force estimator turns NaN into
//!   a NaN force, which its averager skips, so with currents off (0 reads per cycle) or all
//!   stale no push force reaches the learner and it learns from poses alone;
//! - any missing ack, ERROR bit, malformed or unexpected reply, or bus error halts every module
//!   within the same call and returns an error naming the module and the cause.
//!
//! Unverified spec items (see `../shared/docs/lwa3-hardware.md`) are fields of [`Lwa3Config`],
//! never constants. So are the motor constants: the bundled `config/lwa3-motors.toml` holds
//! placeholder estimates, and none of the current reading has touched a real LWA3 (the
//! emulator answers ACT_FCUR as the spec describes it: an f32 in amps).
//!
//! # Bus budget
//! A current read is a 2-byte request and a 6-byte reply, about 0.16-0.2 ms of wire time at
//! 1 Mbit/s, plus one reply latency when the cycle is not pipelined; the seven motion pairs and
//! STARTMOVE are about 1.6-2.0 ms. One read per cycle refreshes every joint's torque every
//! seven cycles (28 ms at 250 Hz) for about a tenth more bus time; seven per cycle nearly
//! double it. `slp can bench` prints the cycle rate and bus time for 0, 1 and 7 reads.

use super::bus::{Bus, BusError};
use super::codec::{
    BroadcastCommand, Command, DecodeError, M5Frame, ModuleId, Motion, ParamId, ParamValue, Reply,
    ShortState, StateWord, decode, encode,
};
use super::consts::{STEP_TIME_CAP_MS, cmd, config, id, state};
use super::motors::{MotorConstants, MotorTable};
use crate::{
    Arm, ArmCommand, ArmInfo, ArmState, CommandMode, CommandModes, ErrorKind, JointLimits,
    JointVec, Lifecycle, N_JOINTS, TimestampNs,
};

/// Driver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Lwa3Config {
    /// Module ids, base to tip.
    pub module_ids: [u8; N_JOINTS],
    /// Joint names, base to tip (from the robot description).
    pub joint_names: [String; N_JOINTS],
    /// The limits the modules must report (from the robot description).
    pub expected_limits: JointLimits,
    /// How far a module's limit may differ from the expected one (rad, rad/s): the modules
    /// report f32.
    pub limit_tolerance: f64,
    /// How far inside the modules' soft position limits the arm's limits ([`Arm::info`]) lie,
    /// rad. A module that passes its soft limit by any amount raises BEYOND_SOFT and stops, so a
    /// velocity that would end exactly on the limit must end short of it: the servo lags its
    /// set-point and decelerates at its own rate. 0.01 rad is a choice, not a measured
    /// overshoot.
    pub soft_limit_margin_rad: f64,
    /// The streaming rate, Hz (the bus rate; e.g. 250).
    pub control_rate_hz: f64,
    /// How long to wait for each reply, ns (unverified: module reply latency).
    pub ack_timeout_ns: u64,
    /// Which modules take MoveStepExt (the PRL modules) rather than MoveVelExt (unverified: the
    /// spec gives no way to probe it).
    pub step_modules: [bool; N_JOINTS],
    /// MoveStepExt horizon added to the cycle time, ns (step time = dt + horizon, capped at
    /// 50 ms).
    pub step_horizon_ns: u64,
    /// WATCHDOG broadcast interval, ns (unverified: the module timeout; one driver refreshes
    /// every 40 ms).
    pub watchdog_refresh_ns: u64,
    /// Send all seven motion commands of a cycle before collecting their acks (the cycle then
    /// costs the bus time plus one reply latency instead of seven). Off by default: the
    /// deployed drivers wait for each ack before the next command, and whether the modules
    /// cope with back-to-back commands on a loaded bus is unverified.
    pub pipelined: bool,
    /// Whether RESET / HOME / HALT are acknowledged by an echo (unverified); when false the
    /// driver confirms them by the state word only.
    pub simple_commands_acked: bool,
    /// Byte 1 of the STARTMOVE and WATCHDOG broadcasts (unverified: the spec gives
    /// `<cmd> <param>` without the value).
    pub broadcast_param: u8,
    /// Longest homing, ns.
    pub homing_timeout_ns: u64,
    /// Interval of state polls while waiting (homing, stopping), ns.
    pub poll_interval_ns: u64,
    /// Longest orderly stop in `deactivate`, ns.
    pub stop_timeout_ns: u64,
    /// Modules whose motor current (ACT_FCUR) each streaming cycle reads, round robin, 0..=7
    /// (0: none, the effort is NaN).
    pub current_reads_per_cycle: u8,
    /// A joint's current older than this when the joints are sampled reports NaN effort, ns.
    /// `None`: two rounds of the round robin at the control rate plus one period (60 ms at
    /// 250 Hz with one read per cycle). Less than one round is refused.
    pub current_max_age_ns: Option<u64>,
    /// The modules' motor constants; `None`: the bundled `config/lwa3-motors.toml`
    /// ([`MotorTable::bundled`], unverified placeholders).
    pub motors: Option<MotorTable>,
}

impl Lwa3Config {
    /// Defaults for the LWA3 (module ids 1..=7, 250 Hz, MoveVelExt everywhere, 5 ms ack timeout,
    /// 10 ms step horizon, watchdog refreshed every 40 ms, one motor current read per cycle
    /// with the bundled motor constants).
    #[must_use]
    pub fn new(joint_names: [String; N_JOINTS], expected_limits: JointLimits) -> Self {
        Self {
            module_ids: super::consts::LWA3_MODULE_IDS,
            joint_names,
            expected_limits,
            limit_tolerance: 1e-3,
            soft_limit_margin_rad: 0.01,
            control_rate_hz: 250.0,
            ack_timeout_ns: 5_000_000,
            step_modules: [false; N_JOINTS],
            step_horizon_ns: 10_000_000,
            watchdog_refresh_ns: 40_000_000,
            pipelined: false,
            broadcast_param: 0,
            simple_commands_acked: true,
            homing_timeout_ns: 60_000_000_000,
            poll_interval_ns: 10_000_000,
            stop_timeout_ns: 2_000_000_000,
            current_reads_per_cycle: 1,
            current_max_age_ns: None,
            motors: None,
        }
    }
}

impl Lwa3Config {
    /// The motor constants the driver converts currents with: [`Self::motors`], or the bundled
    /// ones.
    ///
    /// # Errors
    /// [`Lwa3Error::BundledMotorTable`] when the bundled file does not parse.
    pub fn motor_table(&self) -> Result<MotorTable, Lwa3Error> {
        match self.motors {
            Some(t) => Ok(t),
            None => MotorTable::bundled().map_err(|_| Lwa3Error::BundledMotorTable),
        }
    }
}

/// Which limit disagreed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitName {
    /// ACT_FMINPOS.
    MinPosition,
    /// ACT_FMAXPOS.
    MaxPosition,
    /// ACT_FMAXVEL.
    MaxVelocity,
}

/// Errors of the LWA3 driver. `Copy`, no `String`: they are raised on the real-time path.
/// `module` is the M5 module id (0 for the broadcast).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Lwa3Error {
    /// The call is not allowed in this lifecycle state.
    #[error("not allowed while the arm is {lifecycle:?}")]
    InvalidState {
        /// The state.
        lifecycle: Lifecycle,
    },
    /// The arm is halted: configure and activate again.
    #[error("the arm is halted; configure and activate it again")]
    Halted,
    /// Only velocity commands are accepted.
    #[error("the LWA3 driver accepts velocity commands only, not {mode:?}")]
    UnsupportedMode {
        /// The mode.
        mode: CommandMode,
    },
    /// A command was not finite; the arm was halted.
    #[error("command for joint {joint} is not finite; the arm was halted")]
    NotANumber {
        /// Joint index (0-based).
        joint: usize,
    },
    /// The bus failed; the arm was halted as far as the bus allowed.
    #[error("module {module}: bus error: {error}; the arm was halted")]
    Bus {
        /// The module being addressed (0: broadcast).
        module: u8,
        /// The bus error.
        error: BusError,
    },
    /// No reply within the timeout; the arm was halted.
    #[error(
        "module {module}: no reply to command {command:#04x}/{param:#04x} within {timeout_us} us; the arm was halted"
    )]
    NoReply {
        /// The module.
        module: u8,
        /// Byte 0 of the request.
        command: u8,
        /// Byte 1 of the request (0 if none).
        param: u8,
        /// The timeout, us.
        timeout_us: u64,
    },
    /// A frame that is not M5 arrived while waiting for `module`; the arm was halted.
    #[error("module {module}: malformed reply: {error}; the arm was halted")]
    Malformed {
        /// The module awaited.
        module: u8,
        /// What was wrong.
        error: DecodeError,
    },
    /// A reply that matches no request arrived; the arm was halted.
    #[error(
        "module {module}: unexpected reply {command:#04x}/{param:#04x} from module {from}; the arm was halted"
    )]
    UnexpectedReply {
        /// The module awaited.
        module: u8,
        /// The module that answered.
        from: u8,
        /// Its byte 0.
        command: u8,
        /// Its byte 1 (0 if none).
        param: u8,
    },
    /// A module reported an error while running; the arm was halted. `state` is its state word
    /// read after the halt (just ERROR if it could not be read).
    #[error("module {module}: fault {state}; the arm was halted")]
    ModuleFault {
        /// The module.
        module: u8,
        /// Its state word.
        state: StateWord,
    },
    /// `configure` found a module in ERROR.
    #[error("module {module} is in error ({state}); acknowledge the fault first")]
    ModuleInError {
        /// The module.
        module: u8,
        /// Its state word.
        state: StateWord,
    },
    /// `configure` found a limit that disagrees with the robot description.
    #[error(
        "module {module}: {limit:?} is {module_value} but the robot description says {expected}"
    )]
    LimitMismatch {
        /// The module.
        module: u8,
        /// Which limit.
        limit: LimitName,
        /// What the module reports.
        module_value: f64,
        /// What the description says.
        expected: f64,
    },
    /// A reply had a value of the wrong type.
    #[error("module {module}: parameter {param:#04x} has the wrong type")]
    ParamType {
        /// The module.
        module: u8,
        /// The parameter.
        param: u8,
    },
    /// Homing did not finish in time.
    #[error("module {module}: homing did not finish within the timeout; the arm was halted")]
    HomingTimeout {
        /// The module.
        module: u8,
    },
    /// After activation a module was still braked, halted or in error.
    #[error("module {module}: not released after activation ({state}); the arm was halted")]
    NotReleased {
        /// The module.
        module: u8,
        /// Its state word.
        state: StateWord,
    },
    /// The orderly stop of `deactivate` did not settle; the arm was halted.
    #[error("module {module} did not stop within the timeout; the arm was halted")]
    StopTimeout {
        /// The module.
        module: u8,
    },
    /// A module id in the configuration is outside 1..=31.
    #[error("module id {module} is outside 1..=31")]
    BadModuleId {
        /// The id.
        module: u8,
    },
    /// More current reads per cycle than modules.
    #[error("{per_cycle} current reads per cycle; the arm has 7 modules (0..=7)")]
    BadCurrentReads {
        /// The configured number.
        per_cycle: u8,
    },
    /// A current age bound shorter than one round of the round robin: every joint would be
    /// stale before it is read again.
    #[error(
        "a current max age of {max_age_us} us is shorter than the {round_us} us it takes to read every module's current once"
    )]
    CurrentAgeTooShort {
        /// The configured bound, us.
        max_age_us: u64,
        /// One round of the round robin at the control rate, us.
        round_us: u64,
    },
    /// The motor constants have no entry for a module.
    #[error("module {module}: no motor constants in the given table")]
    NoMotorConstants {
        /// The module.
        module: u8,
    },
    /// The bundled `config/lwa3-motors.toml` did not parse (a broken build; a test parses it).
    #[error("the bundled motor constants (config/lwa3-motors.toml) do not parse")]
    BundledMotorTable,
}

impl crate::Error for Lwa3Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::InvalidState { .. } => ErrorKind::InvalidState,
            Self::Halted => ErrorKind::Halted,
            Self::UnsupportedMode { .. }
            | Self::BadModuleId { .. }
            | Self::BadCurrentReads { .. }
            | Self::CurrentAgeTooShort { .. }
            | Self::NoMotorConstants { .. }
            | Self::BundledMotorTable => ErrorKind::Configuration,
            Self::NotANumber { .. } => ErrorKind::NotANumber,
            Self::Bus { .. }
            | Self::Malformed { .. }
            | Self::UnexpectedReply { .. }
            | Self::ParamType { .. } => ErrorKind::Communication,
            Self::NoReply { .. } | Self::HomingTimeout { .. } | Self::StopTimeout { .. } => {
                ErrorKind::Timeout
            }
            Self::ModuleFault { .. } | Self::ModuleInError { .. } | Self::NotReleased { .. } => {
                ErrorKind::DeviceFault
            }
            Self::LimitMismatch { .. } => ErrorKind::Configuration,
        }
    }
}

/// What `configure` learned about one module.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModuleProbe {
    /// Module id.
    pub id: u8,
    /// DEF_VERSION.
    pub version: u16,
    /// DEF_SERIALNO.
    pub serial: u32,
    /// ACT_FMINPOS, rad.
    pub min_pos_rad: f32,
    /// ACT_FMAXPOS, rad.
    pub max_pos_rad: f32,
    /// ACT_FMAXVEL, rad/s.
    pub max_vel_rad_s: f32,
    /// ACT_FMAXACC, rad/s^2.
    pub max_acc_rad_s2: f32,
    /// ACT_STATE at the probe.
    pub state: StateWord,
    /// ACT_CONFIG.
    pub config: u32,
}

/// The LWA3 over a CAN bus.
///
/// # Real-time
/// `read` and `write` allocate nothing; `write` blocks for the cycle's bus traffic: seven
/// command/ack pairs, the current reads and one or two broadcasts, each reply at most
/// [`Lwa3Config::ack_timeout_ns`].
pub struct Lwa3<B: Bus> {
    bus: B,
    cfg: Lwa3Config,
    info: ArmInfo,
    lifecycle: Lifecycle,
    ids: [ModuleId; N_JOINTS],
    probes: [ModuleProbe; N_JOINTS],
    q: [f64; N_JOINTS],
    qd: [f64; N_JOINTS],
    t_ns: [TimestampNs; N_JOINTS],
    fresh: bool,
    last_cycle_ns: Option<TimestampNs>,
    last_watchdog_ns: Option<TimestampNs>,
    last_cycle_bus_ns: u64,
    ack_latency_ns: [u64; N_JOINTS],
    cycles: u64,
    currents: Currents,
}

/// The motor currents of the round robin and the joint torques from them.
#[derive(Debug, Clone, Copy)]
struct Currents {
    motors: [MotorConstants; N_JOINTS],
    per_cycle: usize,
    max_age_ns: u64,
    /// Next module to read.
    next: usize,
    current_a: [f64; N_JOINTS],
    /// When each current arrived (0: never).
    t_ns: [TimestampNs; N_JOINTS],
    torque_nm: [f64; N_JOINTS],
}

impl Currents {
    fn new(
        cfg: &Lwa3Config,
        ids: &[ModuleId; N_JOINTS],
        period_ns: u64,
    ) -> Result<Self, Lwa3Error> {
        let per_cycle = cfg.current_reads_per_cycle;
        if usize::from(per_cycle) > N_JOINTS {
            return Err(Lwa3Error::BadCurrentReads { per_cycle });
        }
        let table = cfg.motor_table()?;
        let mut motors = *table.modules();
        for (m, id) in motors.iter_mut().zip(ids) {
            *m = *table
                .for_module(id.get())
                .ok_or(Lwa3Error::NoMotorConstants { module: id.get() })?;
        }
        let per_cycle = usize::from(per_cycle);
        let round_ns = N_JOINTS.div_ceil(per_cycle.max(1)) as u64 * period_ns;
        let max_age_ns = match cfg.current_max_age_ns {
            None => 2 * round_ns + period_ns,
            Some(age) if per_cycle > 0 && age < round_ns => {
                return Err(Lwa3Error::CurrentAgeTooShort {
                    max_age_us: age / 1000,
                    round_us: round_ns / 1000,
                });
            }
            Some(age) => age,
        };
        Ok(Self {
            motors,
            per_cycle,
            max_age_ns,
            next: 0,
            current_a: [f64::NAN; N_JOINTS],
            t_ns: [0; N_JOINTS],
            torque_nm: [f64::NAN; N_JOINTS],
        })
    }

    /// The modules to read this cycle.
    fn due(&self) -> [bool; N_JOINTS] {
        let mut due = [false; N_JOINTS];
        for k in 0..self.per_cycle {
            due[(self.next + k) % N_JOINTS] = true;
        }
        due
    }

    fn advance(&mut self) {
        self.next = (self.next + self.per_cycle) % N_JOINTS;
    }

    /// Module `i`'s current `a`, arrived at `t` while its joint moved at `qd_rad_s`.
    fn take(&mut self, i: usize, a: f32, t: TimestampNs, qd_rad_s: f64) {
        let a = f64::from(a);
        self.current_a[i] = a;
        self.t_ns[i] = t;
        self.torque_nm[i] = self.motors[i].joint_torque_nm(a, qd_rad_s);
    }

    /// Joint `i`'s torque for joints sampled at `stamp`: NaN when stale or never read.
    fn effort_nm(&self, i: usize, stamp: TimestampNs) -> f64 {
        let t = self.t_ns[i];
        if t > 0 && stamp.saturating_sub(t) <= self.max_age_ns {
            self.torque_nm[i]
        } else {
            f64::NAN
        }
    }

    fn forget(&mut self) {
        self.t_ns = [0; N_JOINTS];
        self.next = 0;
    }
}

/// Wire time of a MoveStepExt frame (8 bytes, typical stuffing) at 1 Mbit/s, ns.
const STEP_FRAME_WIRE_NS: u64 = 115_000;

/// What a transaction waits for: (byte 0, byte 1 or None).
type Expect = (u8, Option<u8>);

impl<B: Bus> Lwa3<B> {
    /// A driver over `bus`; nothing is sent until `configure`.
    ///
    /// # Errors
    /// [`Lwa3Error::BadModuleId`] for a module id outside 1..=31.
    pub fn new(bus: B, cfg: Lwa3Config) -> Result<Self, Lwa3Error> {
        let mut ids = [ModuleId::new(1).ok_or(Lwa3Error::BadModuleId { module: 1 })?; N_JOINTS];
        for (slot, &raw) in ids.iter_mut().zip(cfg.module_ids.iter()) {
            *slot = ModuleId::new(raw).ok_or(Lwa3Error::BadModuleId { module: raw })?;
        }
        let currents = Currents::new(&cfg, &ids, (1e9 / cfg.control_rate_hz).round() as u64)?;
        let mut limits = cfg.expected_limits;
        let margin = cfg.soft_limit_margin_rad.max(0.0);
        for i in 0..N_JOINTS {
            let half = 0.5 * (limits.pos_max_rad[i] - limits.pos_min_rad[i]);
            let m = margin.min(half.max(0.0));
            limits.pos_min_rad[i] += m;
            limits.pos_max_rad[i] -= m;
        }
        let info = ArmInfo {
            joint_names: cfg.joint_names.clone(),
            limits,
            command_modes: CommandModes {
                velocity: true,
                position: false,
            },
            control_rate_hz: cfg.control_rate_hz,
            // Known from the modules' ACT_FMAXACC once configured.
            acceleration_max_rad_s2: None,
        };
        Ok(Self {
            bus,
            cfg,
            info,
            lifecycle: Lifecycle::Unconfigured,
            ids,
            probes: [ModuleProbe::default(); N_JOINTS],
            q: [0.0; N_JOINTS],
            qd: [0.0; N_JOINTS],
            t_ns: [0; N_JOINTS],
            fresh: false,
            last_cycle_ns: None,
            last_watchdog_ns: None,
            last_cycle_bus_ns: 0,
            ack_latency_ns: [0; N_JOINTS],
            cycles: 0,
            currents,
        })
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The bus, e.g. to inject emulator faults in tests.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// Gives the bus back (a simulated lab's world is behind it). Nothing is sent: halt first
    /// if the modules may be moving.
    #[must_use]
    pub fn into_bus(self) -> B {
        self.bus
    }

    /// The driver settings.
    #[must_use]
    pub fn config(&self) -> &Lwa3Config {
        &self.cfg
    }

    /// What `configure` found, per module.
    #[must_use]
    pub fn probes(&self) -> &[ModuleProbe; N_JOINTS] {
        &self.probes
    }

    /// Command-to-ack time of each module in the last cycle, ns (bus clock).
    #[must_use]
    pub fn ack_latencies_ns(&self) -> &[u64; N_JOINTS] {
        &self.ack_latency_ns
    }

    /// The last motor current read from each module, A (NaN before the first).
    #[must_use]
    pub fn currents_a(&self) -> &[f64; N_JOINTS] {
        &self.currents.current_a
    }

    /// When each module's last current arrived, ns on the bus clock (0: never since
    /// `configure`).
    #[must_use]
    pub fn current_stamps_ns(&self) -> &[TimestampNs; N_JOINTS] {
        &self.currents.t_ns
    }

    /// The motor constants in use, base to tip.
    #[must_use]
    pub fn motors(&self) -> &[MotorConstants; N_JOINTS] {
        &self.currents.motors
    }

    /// The age beyond which a current reports NaN effort, ns (resolved from
    /// [`Lwa3Config::current_max_age_ns`]).
    #[must_use]
    pub fn current_max_age_ns(&self) -> u64 {
        self.currents.max_age_ns
    }

    /// Streaming cycles run since construction.
    #[must_use]
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Sends RESET to every module to acknowledge faults (an operator action, not done
    /// automatically), then leaves the arm unconfigured.
    ///
    /// # Errors
    /// When a module does not answer or the bus fails.
    pub fn acknowledge_faults(&mut self) -> Result<(), Lwa3Error> {
        self.drain();
        for i in 0..N_JOINTS {
            self.simple(i, Command::Reset, cmd::RESET)?;
        }
        self.lifecycle = Lifecycle::Unconfigured;
        Ok(())
    }

    /// The next frame before `deadline` that is not a module state message (when and what those
    /// carry is unverified; the driver does not use them). `no_reply` is the error for a
    /// deadline that passes first.
    fn next_frame(
        &mut self,
        module: u8,
        deadline: TimestampNs,
        no_reply: Lwa3Error,
    ) -> Result<super::codec::Frame, Lwa3Error> {
        loop {
            let now = self.bus.now_ns();
            if now >= deadline {
                return Err(no_reply);
            }
            let Some(f) = self
                .bus
                .receive(deadline - now)
                .map_err(|error| Lwa3Error::Bus { module, error })?
            else {
                return Err(no_reply);
            };
            if !(id::STATE..=id::STATE + 31).contains(&f.raw_id()) {
                return Ok(f);
            }
        }
    }

    fn module_raw(&self, i: usize) -> u8 {
        self.ids[i].get()
    }

    fn send(&mut self, module: u8, m: &M5Frame) -> Result<(), Lwa3Error> {
        let f = encode(m).map_err(|_| Lwa3Error::ParamType { module, param: 0 })?;
        self.bus
            .send(&f)
            .map_err(|error| Lwa3Error::Bus { module, error })
    }

    fn broadcast(&mut self, command: BroadcastCommand) -> Result<(), Lwa3Error> {
        let param = self.cfg.broadcast_param;
        self.send(0, &M5Frame::Broadcast { command, param })
    }

    /// Discards whatever is queued (stale replies of a failed cycle).
    fn drain(&mut self) {
        for _ in 0..1024 {
            match self.bus.receive(0) {
                Ok(Some(_)) => {}
                _ => break,
            }
        }
    }

    /// Lets `dt_ns` pass on the bus clock, discarding frames that arrive meanwhile.
    fn wait_on_bus(&mut self, dt_ns: u64) -> Result<(), Lwa3Error> {
        let end = self.bus.now_ns().saturating_add(dt_ns);
        loop {
            let now = self.bus.now_ns();
            if now >= end {
                return Ok(());
            }
            self.bus
                .receive(end - now)
                .map_err(|error| Lwa3Error::Bus { module: 0, error })?;
        }
    }

    /// Waits for the reply of module `i` matching `expect`.
    fn await_reply(&mut self, i: usize, expect: Expect) -> Result<Reply, Lwa3Error> {
        let module = self.module_raw(i);
        let timeout = self.cfg.ack_timeout_ns;
        let deadline = self.bus.now_ns().saturating_add(timeout);
        let no_reply = Lwa3Error::NoReply {
            module,
            command: expect.0,
            param: expect.1.unwrap_or(0),
            timeout_us: timeout / 1000,
        };
        loop {
            let f = self.next_frame(module, deadline, no_reply)?;
            let msg = decode(&f).map_err(|error| Lwa3Error::Malformed { module, error })?;
            let M5Frame::Reply {
                module: from,
                reply,
            } = msg
            else {
                // Another host's request on the bus: not ours to answer.
                continue;
            };
            let (c, p) = match reply {
                Reply::Ack { command } => (command, None),
                Reply::SetParamAck { param } => (cmd::SETPARAM, Some(param.raw())),
                Reply::Param { param, .. } => (cmd::GETPARAM, Some(param.raw())),
                Reply::Motion { motion_id, .. } => (cmd::SETMOVE, Some(motion_id)),
            };
            let matches =
                from == self.ids[i] && c == expect.0 && (expect.1.is_none() || p == expect.1);
            if !matches {
                return Err(Lwa3Error::UnexpectedReply {
                    module,
                    from: from.get(),
                    command: c,
                    param: p.unwrap_or(0),
                });
            }
            return Ok(reply);
        }
    }

    fn get_param(&mut self, i: usize, param: ParamId) -> Result<ParamValue, Lwa3Error> {
        let module = self.ids[i];
        self.send(module.get(), &M5Frame::Get { module, param })?;
        match self.await_reply(i, (cmd::GETPARAM, Some(param.raw())))? {
            Reply::Param { value, .. } if value.value_type() == param.value_type() => Ok(value),
            _ => Err(Lwa3Error::ParamType {
                module: module.get(),
                param: param.raw(),
            }),
        }
    }

    fn get_f32(&mut self, i: usize, param: ParamId) -> Result<f32, Lwa3Error> {
        let v = self.get_param(i, param)?;
        v.as_f32().ok_or(Lwa3Error::ParamType {
            module: self.module_raw(i),
            param: param.raw(),
        })
    }

    fn get_u32(&mut self, i: usize, param: ParamId) -> Result<u32, Lwa3Error> {
        let v = self.get_param(i, param)?;
        v.as_u32().ok_or(Lwa3Error::ParamType {
            module: self.module_raw(i),
            param: param.raw(),
        })
    }

    fn state_word(&mut self, i: usize) -> Result<StateWord, Lwa3Error> {
        self.get_u32(i, ParamId::ActState).map(StateWord)
    }

    fn simple(&mut self, i: usize, c: Command, byte: u8) -> Result<(), Lwa3Error> {
        let module = self.ids[i];
        self.send(module.get(), &M5Frame::Command { module, command: c })?;
        if self.cfg.simple_commands_acked {
            self.await_reply(i, (byte, None))?;
        }
        Ok(())
    }

    /// One acknowledged motion; returns (position before, short state).
    fn motion(&mut self, i: usize, m: Motion) -> Result<(f32, ShortState), Lwa3Error> {
        let module = self.ids[i];
        self.send(
            module.get(),
            &M5Frame::Command {
                module,
                command: Command::Move {
                    motion: m,
                    acked: true,
                },
            },
        )?;
        let ext = m.plain_id() + super::consts::motion::EXT_OFFSET;
        match self.await_reply(i, (cmd::SETMOVE, Some(ext)))? {
            Reply::Motion { pos_rad, state, .. } => Ok((pos_rad, state)),
            _ => Err(Lwa3Error::UnexpectedReply {
                module: module.get(),
                from: module.get(),
                command: cmd::SETMOVE,
                param: ext,
            }),
        }
    }

    /// HALT to every module (all sent first, then the echoes collected). Best effort: returns
    /// the first failure after trying them all.
    fn halt_all(&mut self) -> Result<(), Lwa3Error> {
        let mut first = None;
        let mut sent = [false; N_JOINTS];
        for (i, s) in sent.iter_mut().enumerate() {
            let module = self.ids[i];
            match self.send(
                module.get(),
                &M5Frame::Command {
                    module,
                    command: Command::Halt,
                },
            ) {
                Ok(()) => *s = true,
                Err(e) => {
                    first.get_or_insert(e);
                }
            }
        }
        self.lifecycle = Lifecycle::Halted;
        self.fresh = false;
        self.last_cycle_ns = None;
        if self.cfg.simple_commands_acked {
            let mut acked = [false; N_JOINTS];
            let deadline = self.bus.now_ns().saturating_add(self.cfg.ack_timeout_ns);
            while !(0..N_JOINTS).all(|i| acked[i] || !sent[i]) {
                let now = self.bus.now_ns();
                if now >= deadline {
                    break;
                }
                match self.bus.receive(deadline - now) {
                    Ok(Some(f)) => {
                        if let Ok(M5Frame::Reply {
                            module,
                            reply: Reply::Ack { command: cmd::HALT },
                        }) = decode(&f)
                            && let Some(i) = self.ids.iter().position(|&m| m == module)
                        {
                            acked[i] = true;
                        }
                    }
                    Ok(None) => break,
                    Err(error) => {
                        first.get_or_insert(Lwa3Error::Bus { module: 0, error });
                        break;
                    }
                }
            }
            if let Some(i) = (0..N_JOINTS).find(|&i| sent[i] && !acked[i]) {
                first.get_or_insert(Lwa3Error::NoReply {
                    module: self.module_raw(i),
                    command: cmd::HALT,
                    param: 0,
                    timeout_us: self.cfg.ack_timeout_ns / 1000,
                });
            }
        }
        first.map_or(Ok(()), Err)
    }

    /// Halts everything and returns `e`; for a module fault, reads the module's state word
    /// afterwards to name the cause.
    fn fail(&mut self, e: Lwa3Error) -> Lwa3Error {
        let _ = self.halt_all();
        if let Lwa3Error::ModuleFault { module, state } = e {
            if let Some(i) = self.ids.iter().position(|m| m.get() == module) {
                self.drain();
                if let Ok(w) = self.state_word(i) {
                    return Lwa3Error::ModuleFault { module, state: w };
                }
            }
            return Lwa3Error::ModuleFault { module, state };
        }
        e
    }

    fn record(&mut self, i: usize, pos_rad: f32, t: TimestampNs) {
        let q = f64::from(pos_rad);
        if self.t_ns[i] > 0 && t > self.t_ns[i] {
            self.qd[i] = (q - self.q[i]) / ((t - self.t_ns[i]) as f64 * 1e-9);
        }
        self.q[i] = q;
        self.t_ns[i] = t;
    }

    /// Polls every module's position, short state and velocity.
    fn poll(&mut self) -> Result<(), Lwa3Error> {
        for i in 0..N_JOINTS {
            let module = self.module_raw(i);
            let v = self.get_param(i, ParamId::ActFPosStateDio)?;
            let ParamValue::PosStateDio { pos_rad, state, .. } = v else {
                return Err(Lwa3Error::ParamType {
                    module,
                    param: ParamId::ActFPosStateDio.raw(),
                });
            };
            if state.error() {
                return Err(Lwa3Error::ModuleFault {
                    module,
                    state: StateWord(super::consts::state::ERROR),
                });
            }
            // Stamped when the position arrives, not after the velocity request.
            let t = self.bus.now_ns();
            let vel = self.get_f32(i, ParamId::ActFVel)?;
            self.q[i] = f64::from(pos_rad);
            self.qd[i] = f64::from(vel);
            self.t_ns[i] = t;
        }
        Ok(())
    }

    fn probe(&mut self, i: usize) -> Result<ModuleProbe, Lwa3Error> {
        let module = self.module_raw(i);
        let version = match self.get_param(i, ParamId::DefVersion)? {
            ParamValue::U16(v) => v,
            _ => {
                return Err(Lwa3Error::ParamType {
                    module,
                    param: ParamId::DefVersion.raw(),
                });
            }
        };
        let p = ModuleProbe {
            id: module,
            version,
            serial: self.get_u32(i, ParamId::DefSerialNo)?,
            min_pos_rad: self.get_f32(i, ParamId::ActFMinPos)?,
            max_pos_rad: self.get_f32(i, ParamId::ActFMaxPos)?,
            max_vel_rad_s: self.get_f32(i, ParamId::ActFMaxVel)?,
            max_acc_rad_s2: self.get_f32(i, ParamId::ActFMaxAcc)?,
            state: self.state_word(i)?,
            config: self.get_u32(i, ParamId::ActConfig)?,
        };
        if p.state.has(state::ERROR) {
            return Err(Lwa3Error::ModuleInError {
                module,
                state: p.state,
            });
        }
        let lim = &self.cfg.expected_limits;
        let checks = [
            (LimitName::MinPosition, p.min_pos_rad, lim.pos_min_rad[i]),
            (LimitName::MaxPosition, p.max_pos_rad, lim.pos_max_rad[i]),
            (
                LimitName::MaxVelocity,
                p.max_vel_rad_s,
                lim.vel_max_rad_s[i],
            ),
        ];
        for (limit, got, expected) in checks {
            let got = f64::from(got);
            if !got.is_finite() || (got - expected).abs() > self.cfg.limit_tolerance {
                return Err(Lwa3Error::LimitMismatch {
                    module,
                    limit,
                    module_value: got,
                    expected,
                });
            }
        }
        Ok(p)
    }

    fn do_activate(&mut self) -> Result<(), Lwa3Error> {
        for i in 0..N_JOINTS {
            self.simple(i, Command::Reset, cmd::RESET)?;
        }
        for i in 0..N_JOINTS {
            let w = self.state_word(i)?;
            if w.has(state::ERROR) {
                return Err(Lwa3Error::ModuleInError {
                    module: self.module_raw(i),
                    state: w,
                });
            }
            if !w.has(state::HOME_OK) {
                self.simple(i, Command::Home, cmd::HOME)?;
                let start = self.bus.now_ns();
                loop {
                    self.wait_on_bus(self.cfg.poll_interval_ns)?;
                    let w = self.state_word(i)?;
                    if w.has(state::ERROR) {
                        return Err(Lwa3Error::ModuleFault {
                            module: self.module_raw(i),
                            state: w,
                        });
                    }
                    if w.has(state::HOME_OK) && !w.has(state::INPROGRESS) {
                        break;
                    }
                    if self.bus.now_ns().saturating_sub(start) > self.cfg.homing_timeout_ns {
                        return Err(Lwa3Error::HomingTimeout {
                            module: self.module_raw(i),
                        });
                    }
                }
            }
        }
        // Release the brakes: a zero-velocity motion, started by STARTMOVE; arm the watchdog.
        for i in 0..N_JOINTS {
            let (_, st) = self.motion(i, Motion::FVel { vel_rad_s: 0.0 })?;
            if st.error() {
                return Err(Lwa3Error::ModuleFault {
                    module: self.module_raw(i),
                    state: StateWord(state::ERROR),
                });
            }
        }
        self.broadcast(BroadcastCommand::Watchdog)?;
        self.last_watchdog_ns = Some(self.bus.now_ns());
        self.broadcast(BroadcastCommand::StartMove)?;
        for i in 0..N_JOINTS {
            let w = self.state_word(i)?;
            let braked =
                w.has(state::BRAKEACTIVE) && self.probes[i].config & config::BRAKE_PRESENT != 0;
            if w.has(state::ERROR) || w.has(state::HALTED) || braked {
                return Err(Lwa3Error::NotReleased {
                    module: self.module_raw(i),
                    state: w,
                });
            }
        }
        self.poll()?;
        self.qd = [0.0; N_JOINTS];
        self.fresh = true;
        self.last_cycle_ns = None;
        Ok(())
    }

    /// The motion command of module `i` for velocity `v` in a cycle that started at `now`.
    fn motion_for(&self, i: usize, v: f64, dt_ns: u64, now: TimestampNs) -> Motion {
        let lim = &self.cfg.expected_limits;
        if !self.cfg.step_modules[i] {
            return Motion::FVel {
                vel_rad_s: v as f32,
            };
        }
        let horizon_ns = (dt_ns + self.cfg.step_horizon_ns)
            .min(u64::from(STEP_TIME_CAP_MS) * 1_000_000)
            .max(1_000_000);
        // Where the joint will be when this step starts: the last ack plus the measured
        // velocity since. A step starts at the frame's arrival, or with SYNC_MOTION at the
        // STARTMOVE broadcast (estimated from the last cycle's length); a stale base would slow
        // the joint by the fraction of the step time it misses.
        let start = if self.probes[i].config & config::SYNC_MOTION != 0 {
            now + self.last_cycle_bus_ns
        } else {
            self.bus.now_ns() + STEP_FRAME_WIRE_NS
        };
        let since = start.saturating_sub(self.t_ns[i]) as f64 * 1e-9;
        let q_now = self.q[i] + self.qd[i] * since.min(0.05);
        let target =
            (q_now + v * horizon_ns as f64 * 1e-9).clamp(lim.pos_min_rad[i], lim.pos_max_rad[i]);
        Motion::FStep {
            pos_rad: target as f32,
            time_ms: (horizon_ns / 1_000_000) as u16,
        }
    }

    /// Handles module `i`'s motion ack received at `t_ack` for a command sent at `t_send`.
    fn take_ack(
        &mut self,
        i: usize,
        pos: f32,
        st: ShortState,
        t_send: TimestampNs,
        t_ack: TimestampNs,
    ) -> Result<(), Lwa3Error> {
        self.ack_latency_ns[i] = t_ack.saturating_sub(t_send);
        if st.error() {
            return Err(Lwa3Error::ModuleFault {
                module: self.module_raw(i),
                state: StateWord(state::ERROR),
            });
        }
        self.record(i, pos, t_ack);
        Ok(())
    }

    /// Pipelined: every command and current request first, then the seven acks and the
    /// currents of the modules `reading` in whatever order they come.
    fn pipelined_replies(
        &mut self,
        motions: &[Motion; N_JOINTS],
        t_send: &[TimestampNs; N_JOINTS],
        reading: &[bool; N_JOINTS],
    ) -> Result<(), Lwa3Error> {
        let ext = |k: usize| motions[k].plain_id() + super::consts::motion::EXT_OFFSET;
        let fcur = ParamId::ActFCur;
        let mut got = [false; N_JOINTS];
        // A module whose current is not read this cycle has nothing to wait for.
        let mut got_current = reading.map(|r| !r);
        let timeout = self.cfg.ack_timeout_ns;
        let deadline = self.bus.now_ns().saturating_add(timeout);
        loop {
            let awaited = (0..N_JOINTS)
                .find(|&i| !got[i])
                .map(|i| (i, cmd::SETMOVE, ext(i)))
                .or_else(|| {
                    (0..N_JOINTS)
                        .find(|&i| !got_current[i])
                        .map(|i| (i, cmd::GETPARAM, fcur.raw()))
                });
            let Some((missing, command, param)) = awaited else {
                return Ok(());
            };
            let module = self.module_raw(missing);
            let no_reply = Lwa3Error::NoReply {
                module,
                command,
                param,
                timeout_us: timeout / 1000,
            };
            let f = self.next_frame(module, deadline, no_reply)?;
            let msg = decode(&f).map_err(|error| Lwa3Error::Malformed {
                // The sender is known from the id even when the payload is garbage.
                module: f
                    .raw_id()
                    .checked_sub(id::REPLY)
                    .and_then(|m| u8::try_from(m).ok())
                    .filter(|m| self.ids.iter().any(|x| x.get() == *m))
                    .unwrap_or(module),
                error,
            })?;
            let M5Frame::Reply {
                module: from,
                reply,
            } = msg
            else {
                continue;
            };
            let idx = self.ids.iter().position(|&m| m == from);
            match (idx, reply) {
                (
                    Some(k),
                    Reply::Motion {
                        motion_id,
                        pos_rad,
                        state,
                        ..
                    },
                ) if !got[k] && motion_id == ext(k) => {
                    got[k] = true;
                    let t_ack = self.bus.now_ns();
                    self.take_ack(k, pos_rad, state, t_send[k], t_ack)?;
                }
                (Some(k), Reply::Param { param, value }) if param == fcur && !got_current[k] => {
                    got_current[k] = true;
                    self.take_current(k, value)?;
                }
                (_, r) => {
                    let (c, p) = match r {
                        Reply::Ack { command } => (command, 0),
                        Reply::SetParamAck { param } => (cmd::SETPARAM, param.raw()),
                        Reply::Param { param, .. } => (cmd::GETPARAM, param.raw()),
                        Reply::Motion { motion_id, .. } => (cmd::SETMOVE, motion_id),
                    };
                    return Err(Lwa3Error::UnexpectedReply {
                        module,
                        from: from.get(),
                        command: c,
                        param: p,
                    });
                }
            }
        }
    }

    /// Records module `i`'s ACT_FCUR reply value, arrived now.
    fn take_current(&mut self, i: usize, value: ParamValue) -> Result<(), Lwa3Error> {
        let a = value.as_f32().ok_or(Lwa3Error::ParamType {
            module: self.module_raw(i),
            param: ParamId::ActFCur.raw(),
        })?;
        let t = self.bus.now_ns();
        self.currents.take(i, a, t, self.qd[i]);
        Ok(())
    }

    /// Sends the current requests of the modules `reading`.
    fn request_currents(&mut self, reading: &[bool; N_JOINTS]) -> Result<(), Lwa3Error> {
        for i in (0..N_JOINTS).filter(|&i| reading[i]) {
            let module = self.ids[i];
            let get = M5Frame::Get {
                module,
                param: ParamId::ActFCur,
            };
            self.send(module.get(), &get)?;
        }
        Ok(())
    }

    /// One streaming cycle with velocities `qd`.
    fn cycle(&mut self, qd: &JointVec) -> Result<(), Lwa3Error> {
        let now = self.bus.now_ns();
        let period_ns = self.info.period_ns();
        let dt_ns = self
            .last_cycle_ns
            .map_or(period_ns, |t| now.saturating_sub(t))
            .min(u64::from(STEP_TIME_CAP_MS) * 1_000_000);
        let lim = self.info.limits;
        let dt_s = period_ns as f64 * 1e-9;
        let mut motions = [Motion::FVel { vel_rad_s: 0.0 }; N_JOINTS];
        let mut t_send = [0; N_JOINTS];
        for i in 0..N_JOINTS {
            let v = qd[i].clamp(-lim.vel_max_rad_s[i], lim.vel_max_rad_s[i]);
            let v = stoppable_velocity(
                v,
                self.q[i],
                (lim.pos_min_rad[i], lim.pos_max_rad[i]),
                f64::from(self.probes[i].max_acc_rad_s2),
                dt_s,
            );
            motions[i] = self.motion_for(i, v, dt_ns, now);
            t_send[i] = self.bus.now_ns();
            if self.cfg.pipelined {
                let module = self.ids[i];
                self.send(
                    module.get(),
                    &M5Frame::Command {
                        module,
                        command: Command::Move {
                            motion: motions[i],
                            acked: true,
                        },
                    },
                )?;
            } else {
                let (pos, st) = self.motion(i, motions[i])?;
                let t_ack = self.bus.now_ns();
                self.take_ack(i, pos, st, t_send[i], t_ack)?;
            }
        }
        let reading = self.currents.due();
        if self.cfg.pipelined {
            self.request_currents(&reading)?;
            self.pipelined_replies(&motions, &t_send, &reading)?;
        } else {
            for i in (0..N_JOINTS).filter(|&i| reading[i]) {
                let value = self.get_param(i, ParamId::ActFCur)?;
                self.take_current(i, value)?;
            }
        }
        self.currents.advance();
        let due = self
            .last_watchdog_ns
            .is_none_or(|t| now.saturating_sub(t) >= self.cfg.watchdog_refresh_ns);
        if due {
            self.broadcast(BroadcastCommand::Watchdog)?;
            self.last_watchdog_ns = Some(now);
        }
        self.last_cycle_bus_ns = self.bus.now_ns().saturating_sub(now);
        self.broadcast(BroadcastCommand::StartMove)?;
        self.last_cycle_ns = Some(now);
        self.fresh = true;
        self.cycles += 1;
        Ok(())
    }

    fn do_deactivate(&mut self) -> Result<(), Lwa3Error> {
        let start = self.bus.now_ns();
        let period = self.info.period_ns();
        loop {
            self.cycle(&JointVec::zeros())?;
            let still = (0..N_JOINTS).find(|&i| self.qd[i].abs() > 1e-4);
            let Some(moving) = still else { break };
            if self.bus.now_ns().saturating_sub(start) > self.cfg.stop_timeout_ns {
                return Err(Lwa3Error::StopTimeout {
                    module: self.module_raw(moving),
                });
            }
            self.wait_on_bus(period)?;
        }
        self.halt_all()
    }
}

impl<B: Bus> Arm for Lwa3<B> {
    type Error = Lwa3Error;

    fn info(&self) -> &ArmInfo {
        &self.info
    }

    fn lifecycle(&self) -> Lifecycle {
        self.lifecycle
    }

    fn configure(&mut self) -> Result<(), Lwa3Error> {
        if self.lifecycle == Lifecycle::Active {
            return Err(Lwa3Error::InvalidState {
                lifecycle: self.lifecycle,
            });
        }
        self.drain();
        self.lifecycle = Lifecycle::Unconfigured;
        for i in 0..N_JOINTS {
            self.probes[i] = self.probe(i)?;
        }
        // A module that reports no positive acceleration limit leaves the arm's unknown.
        let acc = JointVec::from_fn(|i, _| f64::from(self.probes[i].max_acc_rad_s2));
        self.info.acceleration_max_rad_s2 =
            acc.iter().all(|a| *a > 0.0 && a.is_finite()).then_some(acc);
        self.fresh = false;
        self.last_cycle_ns = None;
        self.t_ns = [0; N_JOINTS];
        self.currents.forget();
        self.lifecycle = Lifecycle::Inactive;
        Ok(())
    }

    fn activate(&mut self) -> Result<(), Lwa3Error> {
        if self.lifecycle != Lifecycle::Inactive {
            return Err(Lwa3Error::InvalidState {
                lifecycle: self.lifecycle,
            });
        }
        match self.do_activate() {
            Ok(()) => {
                self.lifecycle = Lifecycle::Active;
                Ok(())
            }
            Err(e) => Err(self.fail(e)),
        }
    }

    fn deactivate(&mut self) -> Result<(), Lwa3Error> {
        match self.lifecycle {
            Lifecycle::Active => match self.do_deactivate() {
                Ok(()) => {
                    self.lifecycle = Lifecycle::Inactive;
                    Ok(())
                }
                Err(e) => Err(self.fail(e)),
            },
            Lifecycle::Inactive => Ok(()),
            l => Err(Lwa3Error::InvalidState { lifecycle: l }),
        }
    }

    fn halt(&mut self) -> Result<(), Lwa3Error> {
        self.halt_all()
    }

    fn read(&mut self, out: &mut ArmState) -> Result<(), Lwa3Error> {
        if self.lifecycle == Lifecycle::Unconfigured {
            return Err(Lwa3Error::InvalidState {
                lifecycle: self.lifecycle,
            });
        }
        if !self.fresh
            && let Err(e) = self.poll()
        {
            return Err(self.fail(e));
        }
        self.fresh = false;
        let stamp = self.t_ns.iter().copied().max().unwrap_or(0);
        out.stamp_ns = stamp;
        out.q_rad = JointVec::from_column_slice(&self.q);
        out.qd_rad_s = JointVec::from_column_slice(&self.qd);
        out.effort_nm = JointVec::from_fn(|i, _| self.currents.effort_nm(i, stamp));
        Ok(())
    }

    fn write(&mut self, command: &ArmCommand) -> Result<(), Lwa3Error> {
        match self.lifecycle {
            Lifecycle::Active => {}
            Lifecycle::Halted => return Err(Lwa3Error::Halted),
            l => return Err(Lwa3Error::InvalidState { lifecycle: l }),
        }
        if command.mode != CommandMode::Velocity {
            return Err(Lwa3Error::UnsupportedMode { mode: command.mode });
        }
        if let Some(joint) = command.first_non_finite_joint() {
            return Err(self.fail(Lwa3Error::NotANumber { joint }));
        }
        match self.cycle(&command.qd_rad_s) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.fail(e)),
        }
    }
}

/// `v` limited so that a module at `q` moving with it stops inside `(lo, hi)`: decelerating at
/// `acc_rad_s2` (its ACT_FMAXACC; not positive: unknown, no braking bound) it must stop before
/// the limit, and within one cycle of `dt_s` it must not pass it.
fn stoppable_velocity(v: f64, q: f64, (lo, hi): (f64, f64), acc_rad_s2: f64, dt_s: f64) -> f64 {
    let bound = |room: f64| {
        let room = room.max(0.0);
        let braking = if acc_rad_s2 > 0.0 {
            (2.0 * acc_rad_s2 * room).sqrt()
        } else {
            f64::INFINITY
        };
        braking.min(room / dt_s.max(1e-6))
    };
    v.clamp(-bound(q - lo), bound(hi - q))
}
