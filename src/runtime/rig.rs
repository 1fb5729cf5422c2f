//! The rig builder: a scenario, a backend spec and the faults to inject become the robot model,
//! the seeded IK, the home pose and one arm with its clock. Every way of running the stack
//! (`slp track`, the control node, the benchmarks) builds its arm here, and the backend matrix
//! (simulator, emulated LWA3 in lockstep or in real time, LWA3 on SocketCAN) is expanded once,
//! in [`Rig::drive`]: the caller writes one [`ArmUser`], generic over the arm and its clock.

use slp_control::RobotModel;
use slp_control::ik::{IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_hal::lwa3::{
    BusClock, EmulatedBus, EmulatedPacing, EmulatorConfig, Fault, JointPlant, Lwa3, Lwa3Config,
    Lwa3Error, MotorTable, ScaledBus, consts::state, emulated_lwa3, emulated_lwa3_on,
};
use slp_hal::{
    Arm, ArmFault, Clock, ErrorKind, Faulty, JointVec, Limited, MonotonicClock, PlanarPose,
    ScaledClock, ScheduledFault, SimClock,
};
use slp_sim::scenario::{LabScenario, Scenario};
use slp_sim::{LabPlant, SceneReader, Sim, SimArm, SimConfig};

use crate::runtime::config::StackConfig;
use crate::runtime::faults::{FaultSpec, KNOCK_SPEED_M_S, KNOCK_TURN_RAD_S, at_ns};

/// The rate the LWA3 driver streams at: under the bus limit of about 500-600 Hz for seven
/// modules with acks (see `lwa3-hardware.md`).
pub const LWA3_RATE_HZ: f64 = 250.0;

/// Clearance of the pusher's underside over the box top in transit from the home pose, m.
const HOME_CLEARANCE_M: f64 = 0.08;

/// The emulated modules' watchdog timeout with real-time pacing, ms (the emulator's default).
const EMULATED_WATCHDOG_MS: u64 = 100;

/// The CAN "interface" of the in-process module emulator alone (no boxes).
pub const CAN_EMULATED: &str = "emulated";

/// The CAN "interface" of the simulated lab: the in-process module emulator whose joints are the
/// simulator's arm, with the scenario's table, boxes and camera.
pub const CAN_SIM_LAB: &str = "sim-lab";

/// Why the simulated lab refuses real-time pacing.
pub const SIM_LAB_LOCKSTEP: &str = "--can sim-lab runs in lockstep only (its physics is stepped by the bus clock): drop --realtime";

/// Which arm the stack drives.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum BackendSpec {
    /// The rapier simulator (arm, table and boxes).
    #[default]
    Sim,
    /// The Schunk LWA3 driver on a CAN interface; [`CAN_EMULATED`] for the in-process module
    /// emulator (no boxes: a push moves through empty space); [`CAN_SIM_LAB`] for the simulated
    /// lab (the emulator's joints are the simulator's arm, among the scenario's boxes).
    Lwa3 {
        /// Interface name, [`CAN_EMULATED`] or [`CAN_SIM_LAB`].
        can: String,
    },
}

impl BackendSpec {
    /// The name used on the command line and in reports.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Lwa3 { .. } => "lwa3",
        }
    }

    /// Whether the arm moves among boxes a camera can see: the simulator, or the LWA3 driver on
    /// the simulated lab.
    #[must_use]
    pub fn has_scene(&self) -> bool {
        match self {
            Self::Sim => true,
            Self::Lwa3 { can } => can == CAN_SIM_LAB,
        }
    }
}

/// How the stack runs its arm: the backend, the pacing and the real-time requests, the seed.
#[derive(Debug, Clone)]
pub struct RigOptions {
    /// Wall-clock pacing instead of lockstep.
    pub realtime: bool,
    /// Overrides the scenario's seed.
    pub seed: Option<u64>,
    /// Realtime pacing: ask for SCHED_FIFO, mlockall and a pinned core.
    pub request_rt: bool,
    /// Realtime pacing: sleep until this long before each deadline, then spin, us.
    pub spin_us: u64,
    /// Which arm.
    pub backend: BackendSpec,
    /// The LWA3 modules' motor constants; `None`: the bundled `config/lwa3-motors.toml`
    /// (unverified placeholders). The simulator ignores them.
    pub motors: Option<MotorTable>,
    /// The LWA3 on a CAN interface beside a slowed simulated lab (`slp sim serve
    /// --time-scale K`): the driver's bus and the loop on the wall clock times this (see
    /// [`slp_hal::ScaledClock`]); 1 for real time, and always 1 for a real arm.
    pub time_scale: f64,
    /// The LWA3 driver's ack timeout, ns of the arm's clock; `None`: the driver's default (5 ms).
    pub ack_timeout_ns: Option<u64>,
    /// The stack's tunables (`--config FILE`).
    pub config: StackConfig,
}

impl Default for RigOptions {
    fn default() -> Self {
        Self {
            realtime: false,
            seed: None,
            request_rt: true,
            spin_us: 200,
            backend: BackendSpec::Sim,
            motors: None,
            time_scale: 1.0,
            ack_timeout_ns: None,
            config: StackConfig::default(),
        }
    }
}

/// Why a rig could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RigError {
    /// A backend that simulates the world was asked for with a lab file alone.
    #[error(
        "the backend `{backend}` simulates the table: it needs a scenario (its world), not only a lab file"
    )]
    NeedsWorld {
        /// The backend as given.
        backend: String,
    },
    /// The scenario has no box to start from.
    #[error("scenario {scenario} has no box")]
    NoBox {
        /// The scenario's name.
        scenario: String,
    },
    /// The robot description could not be loaded or adapted.
    #[error("{message}")]
    Model {
        /// What failed.
        message: String,
    },
    /// IK found no home pose.
    #[error("no start configuration for the arm above the table")]
    NoHome,
    /// The simulator could not be built from the scenario.
    #[error("{message}")]
    Sim {
        /// What failed.
        message: String,
    },
    /// A fault cannot be injected into this backend (the message names the fault and why).
    #[error("{message}")]
    Fault {
        /// What is wrong with it.
        message: String,
    },
    /// The LWA3 driver or its bus could not be set up.
    #[error("{message}")]
    Lwa3 {
        /// What failed.
        message: String,
    },
}

/// The robot of a scenario: its model (the scenario's pusher radius), the IK solver seeded with
/// the run's seed and the home configuration (the pusher at a safe height towards box 0).
#[derive(Debug, Clone)]
pub struct Robot {
    /// The LWA3 with the scenario's pusher.
    pub model: RobotModel,
    /// The seeded IK solver.
    pub ik: IkSolver,
    /// Where the arm starts in the simulator and on the emulated modules.
    pub q_home: JointVec,
}

impl Robot {
    /// The robot of `scenario`, IK configured by `config` and seeded with `seed` (the
    /// scenario's when `None`).
    ///
    /// # Errors
    /// [`RigError::NoBox`], [`RigError::Model`], [`RigError::NoHome`].
    pub fn for_scenario(
        scenario: &Scenario,
        config: &StackConfig,
        seed: Option<u64>,
    ) -> Result<Self, RigError> {
        Self::for_lab(&scenario.lab(), config, seed)
    }

    /// The robot of a table known as `lab` tells it, IK configured by `config` and seeded with
    /// `seed` (the file's when `None`); the home configuration towards box 0's start, or its
    /// goal where the file gives no start.
    ///
    /// # Errors
    /// As [`Self::for_scenario`].
    pub fn for_lab(
        lab: &LabScenario,
        config: &StackConfig,
        seed: Option<u64>,
    ) -> Result<Self, RigError> {
        let Some(box0) = lab.boxes.first() else {
            return Err(RigError::NoBox {
                scenario: lab.name.clone(),
            });
        };
        let model = model_with_pusher(lab.pusher.radius_m)?;
        let ik = seeded_ik(&model, config, seed.unwrap_or(lab.seed));
        let q_home = home_configuration(
            &ik,
            &box0.start.unwrap_or(box0.goal),
            safe_height_m(box0.size_m, lab.pusher.radius_m),
        )?;
        Ok(Self { model, ik, q_home })
    }
}

/// The LWA3 with a pusher of `radius_m`.
///
/// # Errors
/// [`RigError::Model`] when the URDF does not load or the radius is refused.
pub fn model_with_pusher(radius_m: f64) -> Result<RobotModel, RigError> {
    RobotModel::lwa3()
        .and_then(|m| m.with_pusher_radius(radius_m))
        .map_err(|e| RigError::Model {
            message: e.to_string(),
        })
}

/// The controller's IK solver for `model`, configured by `config`'s `[ik]`, its restarts seeded
/// with `seed`.
#[must_use]
pub fn seeded_ik(model: &RobotModel, config: &StackConfig, seed: u64) -> IkSolver {
    IkSolver::new(Kinematics::new(model), config.ik_config(seed))
}

/// A start configuration: the pusher at a safe height over the segment from the base to the box,
/// tool pointing down.
///
/// # Errors
/// [`RigError::NoHome`] when IK finds no such configuration.
pub fn home_configuration(
    ik: &IkSolver,
    box_pose: &PlanarPose,
    z_m: f64,
) -> Result<JointVec, RigError> {
    let r = box_pose.x_m.hypot(box_pose.y_m).max(1e-6);
    let k = (0.40 / r).min(1.0);
    let target = IkTarget {
        position_m: nalgebra::Vector3::new(box_pose.x_m * k, box_pose.y_m * k, z_m),
        yaw_rad: None,
    };
    ik.solve_global(&target, None)
        .map(|s| s.q)
        .map_err(|_| RigError::NoHome)
}

/// Pusher centre height in transit over a box of `size_m` from the home pose, m.
#[must_use]
pub fn safe_height_m(size_m: [f64; 3], radius_m: f64) -> f64 {
    size_m[2] + HOME_CLEARANCE_M + radius_m
}

/// The robot description the driver checks the modules against.
///
/// # Errors
/// When the URDF cannot be loaded.
pub fn lwa3_model() -> Result<RobotModel, String> {
    RobotModel::lwa3().map_err(|e| format!("robot description: {e}"))
}

/// The LWA3 on the in-process emulator at `q0`, in lockstep on a new simulated clock (each
/// cycle takes one period of it). Give the clock to the runner. The arm is returned
/// unconfigured.
///
/// # Errors
/// Never with the default module ids (the driver constructor's `Result`).
pub fn emulated_arm(
    model: &RobotModel,
    q0: &JointVec,
    rate_hz: f64,
    motors: Option<MotorTable>,
) -> Result<(Lwa3<EmulatedBus<SimClock>>, SimClock), Lwa3Error> {
    let clock = SimClock::new();
    let arm = emulated_lwa3(lwa3_config(model, rate_hz, motors), q0, clock.clone())?;
    Ok((arm, clock))
}

/// The driver's settings for `model`'s arm streaming at `rate_hz`, with `motors` (`None`: the
/// bundled constants).
fn lwa3_config(model: &RobotModel, rate_hz: f64, motors: Option<MotorTable>) -> Lwa3Config {
    let mut cfg = Lwa3Config::new(model.joint_names(), model.limits);
    cfg.control_rate_hz = rate_hz;
    cfg.motors = motors;
    cfg
}

/// The LWA3 on the in-process emulator at `q0`, on the wall clock: wire times and reply latencies
/// pass in real time and the runner's realtime pacing sleeps between cycles; give it the
/// returned clock. `watchdog_ms` is the emulated modules' watchdog timeout (a host that stalls
/// longer trips it, as on hardware). The arm is returned unconfigured.
///
/// # Errors
/// Never with the default module ids (the driver constructor's `Result`).
pub fn emulated_arm_realtime(
    model: &RobotModel,
    q0: &JointVec,
    rate_hz: f64,
    watchdog_ms: u64,
    motors: Option<MotorTable>,
) -> Result<(Lwa3<EmulatedBus<MonotonicClock>>, MonotonicClock), Lwa3Error> {
    let mut emu = EmulatorConfig::lwa3(&model.limits, q0);
    emu.watchdog_timeout_ns = watchdog_ms * 1_000_000;
    let bus = EmulatedBus::new(emu, MonotonicClock, EmulatedPacing::FreeRunning);
    let cfg = lwa3_config(model, rate_hz, motors);
    Ok((Lwa3::new(bus, cfg)?, MonotonicClock))
}

/// The LWA3 on a SocketCAN interface, streaming at `rate_hz`; pace it with the wall clock. The
/// arm is returned unconfigured.
///
/// # Errors
/// When the interface cannot be opened.
#[cfg(target_os = "linux")]
pub fn socketcan_arm(
    model: &RobotModel,
    ifname: &str,
    rate_hz: f64,
    motors: Option<MotorTable>,
) -> Result<Lwa3<slp_hal::lwa3::socketcan::SocketCanBus>, String> {
    let bus = slp_hal::lwa3::socketcan::SocketCanBus::open(ifname)
        .map_err(|e| format!("CAN interface {ifname}: {e}"))?;
    let cfg = lwa3_config(model, rate_hz, motors);
    Lwa3::new(bus, cfg).map_err(|e| e.to_string())
}

/// An arm as a rig hands it out: a `hal::Arm` behind the limits and the fault injector, that
/// says after the run what only its backend knows.
pub trait RigArm: Arm + Send + 'static {
    /// Whether the injected HAL fault had started.
    fn hal_fault_active(&self) -> bool;
    /// The simulator behind the arm, for its truth; `None` on the LWA3.
    fn into_sim(self) -> Option<Sim>;
}

/// The simulator's arm as the rig builds it.
pub type SimRigArm = Faulty<Limited<SimArm>>;
/// The emulated LWA3 as the rig builds it, on clock `C`.
pub type EmulatedRigArm<C> = Faulty<Limited<Lwa3<EmulatedBus<C>>>>;
/// The LWA3 driver on the simulated lab as the rig builds it (lockstep, simulated clock).
pub type LabRigArm = Faulty<Limited<Lwa3<EmulatedBus<SimClock, LabPlant>>>>;

impl RigArm for SimRigArm {
    fn hal_fault_active(&self) -> bool {
        self.fault_active()
    }

    fn into_sim(self) -> Option<Sim> {
        Some(self.into_inner().into_inner().into_sim())
    }
}

impl<C: BusClock + Send + 'static> RigArm for EmulatedRigArm<C>
where
    Lwa3<EmulatedBus<C>>: Arm,
{
    fn hal_fault_active(&self) -> bool {
        self.fault_active()
    }

    fn into_sim(self) -> Option<Sim> {
        None
    }
}

impl RigArm for LabRigArm {
    fn hal_fault_active(&self) -> bool {
        self.fault_active()
    }

    fn into_sim(self) -> Option<Sim> {
        let lwa3 = self.into_inner().into_inner();
        Some(lwa3.into_bus().into_emulator().into_plant().into_sim())
    }
}

#[cfg(target_os = "linux")]
impl RigArm for Limited<Lwa3<slp_hal::lwa3::socketcan::SocketCanBus>> {
    fn hal_fault_active(&self) -> bool {
        false
    }

    fn into_sim(self) -> Option<Sim> {
        None
    }
}

#[cfg(target_os = "linux")]
impl RigArm for Limited<Lwa3<SlowedCan>> {
    fn hal_fault_active(&self) -> bool {
        false
    }

    fn into_sim(self) -> Option<Sim> {
        None
    }
}

/// What uses a rig's arm: one generic body for every backend.
pub trait ArmUser {
    /// What the use gives back.
    type Output;
    /// Uses `arm` on `clock` (the clock the control loop reads). `realtime` says the backend
    /// must be paced by the wall clock whatever was asked (a real arm).
    fn use_arm<A: RigArm, K: Clock + 'static>(
        self,
        arm: A,
        clock: K,
        realtime: bool,
    ) -> Self::Output;
}

/// The arm a rig built, with its clock.
enum Built {
    Sim(Box<SimRigArm>, SimClock),
    EmulatedLockstep(Box<EmulatedRigArm<SimClock>>, SimClock),
    EmulatedRealtime(Box<EmulatedRigArm<MonotonicClock>>, MonotonicClock),
    Lab(Box<LabRigArm>, SimClock),
    #[cfg(target_os = "linux")]
    SocketCan(Box<Limited<Lwa3<slp_hal::lwa3::socketcan::SocketCanBus>>>),
    #[cfg(target_os = "linux")]
    SocketCanSlowed(Box<Limited<Lwa3<SlowedCan>>>, ScaledClock),
}

/// SocketCAN on a slowed lab's clock.
#[cfg(target_os = "linux")]
type SlowedCan = ScaledBus<slp_hal::lwa3::socketcan::SocketCanBus>;

/// A robot and the arm it runs on, built from a scenario, the rig options and the faults.
pub struct Rig {
    /// The robot: model, IK, home pose.
    pub robot: Robot,
    /// The backend's name for reports (`sim`, `lwa3`).
    pub backend: &'static str,
    /// The simulator's box 0 at the start (simulator and simulated lab only).
    pub start_pose: Option<PlanarPose>,
    built: Built,
}

impl std::fmt::Debug for Rig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rig")
            .field("backend", &self.backend)
            .field("q_home", &self.robot.q_home)
            .finish_non_exhaustive()
    }
}

/// What a rig's simulator also gives: the scene for the simulated camera.
#[derive(Debug, Default)]
pub struct SimExtras {
    /// The simulator's camera view, when a scene tap was asked for.
    pub scene: Option<SceneReader>,
}

impl Rig {
    /// Builds the rig of `scenario` for `opts`, with `faults` scheduled where they belong (knocks
    /// in the simulator, HAL faults in the fault injector, CAN faults on the emulated bus).
    /// `scene_tap`: give the simulator a scene tap for the simulated camera (returned in
    /// [`SimExtras`]).
    ///
    /// # Errors
    /// [`RigError`]: a bad scenario for the simulator, a fault the backend cannot take, a CAN
    /// interface that does not open.
    pub fn build(
        scenario: &Scenario,
        opts: &RigOptions,
        faults: &[FaultSpec],
        scene_tap: bool,
    ) -> Result<(Self, SimExtras), RigError> {
        let robot = Robot::for_scenario(scenario, &opts.config, opts.seed)?;
        let mut extras = SimExtras::default();
        let mut start_pose = None;
        let built = match &opts.backend {
            BackendSpec::Sim => {
                let (arm, clock, start, scene) = sim_arm(scenario, &robot, faults, scene_tap)?;
                start_pose = Some(start);
                extras.scene = scene;
                Built::Sim(Box::new(arm), clock)
            }
            BackendSpec::Lwa3 { can } if can == CAN_EMULATED => emulated(&robot, opts, faults)?,
            BackendSpec::Lwa3 { can } if can == CAN_SIM_LAB => {
                let (arm, clock, start, scene) =
                    sim_lab(scenario, &robot, opts, faults, scene_tap)?;
                start_pose = Some(start);
                extras.scene = scene;
                Built::Lab(Box::new(arm), clock)
            }
            BackendSpec::Lwa3 { can } => socketcan(&robot, can, opts, faults)?,
        };
        Ok((
            Self {
                robot,
                backend: opts.backend.name(),
                start_pose,
                built,
            },
            extras,
        ))
    }

    /// The rig of a real arm (the LWA3 on a CAN interface) for a table known as `lab` tells it:
    /// no simulator, so no scenario.
    ///
    /// # Errors
    /// [`RigError::NeedsWorld`] for a backend that simulates the world (the simulator, the
    /// emulated modules, the simulated lab); else as [`Self::build`].
    pub fn for_arm(
        lab: &LabScenario,
        opts: &RigOptions,
        faults: &[FaultSpec],
    ) -> Result<Self, RigError> {
        let can = match &opts.backend {
            BackendSpec::Lwa3 { can } if can != CAN_EMULATED && can != CAN_SIM_LAB => can,
            BackendSpec::Lwa3 { can } => {
                return Err(RigError::NeedsWorld {
                    backend: format!("lwa3 --can {can}"),
                });
            }
            BackendSpec::Sim => {
                return Err(RigError::NeedsWorld {
                    backend: "sim".to_owned(),
                });
            }
        };
        let robot = Robot::for_lab(lab, &opts.config, opts.seed)?;
        let built = socketcan(&robot, can, opts, faults)?;
        Ok(Self {
            robot,
            backend: opts.backend.name(),
            start_pose: None,
            built,
        })
    }

    /// Hands the arm and its clock to `user`: the one place the backends are told apart.
    pub fn drive<U: ArmUser>(self, user: U) -> U::Output {
        match self.built {
            Built::Sim(arm, clock) => user.use_arm(*arm, clock, false),
            Built::EmulatedLockstep(arm, clock) => user.use_arm(*arm, clock, false),
            Built::EmulatedRealtime(arm, clock) => user.use_arm(*arm, clock, false),
            Built::Lab(arm, clock) => user.use_arm(*arm, clock, false),
            #[cfg(target_os = "linux")]
            Built::SocketCan(arm) => user.use_arm(*arm, MonotonicClock, true),
            #[cfg(target_os = "linux")]
            Built::SocketCanSlowed(arm, clock) => user.use_arm(*arm, clock, true),
        }
    }
}

/// The simulator of `scenario` with the arm at home, knocks scheduled, behind the limits and the
/// HAL fault; its clock, box 0's start and the scene reader when asked for.
fn sim_arm(
    scenario: &Scenario,
    robot: &Robot,
    faults: &[FaultSpec],
    scene_tap: bool,
) -> Result<(SimRigArm, SimClock, PlanarPose, Option<SceneReader>), RigError> {
    if let Some(f) = faults.iter().find(|f| f.needs_emulated_can()) {
        return Err(RigError::Fault {
            message: format!("--fault {f} needs the emulated LWA3: --backend lwa3 --can emulated"),
        });
    }
    let sim = world(scenario, robot, faults)?;
    let clock = sim.clock();
    let start_pose = sim.box_pose(0);
    let (arm, scene) = if scene_tap {
        let (tap, reader) = slp_sim::scene_tap();
        (SimArm::new(sim).with_tap(tap, scenario), Some(reader))
    } else {
        (SimArm::new(sim), None)
    };
    let arm = Faulty::new(Limited::new(arm), hal_fault(faults, 0, true));
    Ok((arm, clock, start_pose, scene))
}

/// The simulated world of `scenario` with the arm at home and the knocks among `faults`
/// scheduled.
pub(crate) fn world(
    scenario: &Scenario,
    robot: &Robot,
    faults: &[FaultSpec],
) -> Result<Sim, RigError> {
    let sim_err = |e: &dyn std::fmt::Display| RigError::Sim {
        message: e.to_string(),
    };
    let mut sim = Sim::new(&robot.model, scenario, &SimConfig::default(), &robot.q_home)
        .map_err(|e| sim_err(&e))?;
    for f in faults {
        if let FaultSpec::Knock { box_index, at_s } = *f {
            sim.schedule_knock(slp_sim::Knock {
                at_ns: at_ns(at_s),
                box_index,
                v_m_s: [0.0, KNOCK_SPEED_M_S],
                omega_rad_s: KNOCK_TURN_RAD_S,
            })
            .map_err(|e| sim_err(&format!("--fault {f}: {e}")))?;
        }
    }
    Ok(sim)
}

/// The LWA3 driver on the simulated lab: the world of `scenario` (knocks scheduled) as the
/// joints of the emulated chain at home, in lockstep on a new simulated clock, its modules'
/// currents those of the world's servo torques through the motor constants (the ones the driver
/// converts back with), the CAN faults on the bus and the HAL fault in front. Its clock, box
/// 0's start and the scene reader when asked for.
fn sim_lab(
    scenario: &Scenario,
    robot: &Robot,
    opts: &RigOptions,
    faults: &[FaultSpec],
    scene_tap: bool,
) -> Result<(LabRigArm, SimClock, PlanarPose, Option<SceneReader>), RigError> {
    let lwa3_err = |message: String| RigError::Lwa3 { message };
    if opts.realtime {
        return Err(lwa3_err(SIM_LAB_LOCKSTEP.to_owned()));
    }
    let sim = world(scenario, robot, faults)?;
    let start_pose = sim.box_pose(0);
    let clock = SimClock::new();
    let (plant, scene) = if scene_tap {
        let (tap, reader) = slp_sim::scene_tap();
        let plant = LabPlant::new(sim).with_tap(tap, scenario, clock.now_ns());
        (plant, Some(reader))
    } else {
        (LabPlant::new(sim), None)
    };
    let cfg = lwa3_config(&robot.model, LWA3_RATE_HZ, opts.motors);
    let mut arm = emulated_lwa3_on(cfg, &robot.q_home, clock.clone(), plant)
        .map_err(|e| lwa3_err(e.to_string()))?;
    let t0 = schedule_can_faults(&mut arm, faults, true)?;
    let arm = Faulty::new(Limited::new(arm), hal_fault(faults, t0, false));
    Ok((arm, clock, start_pose, scene))
}

/// The emulated LWA3 at home, on a simulated clock in lockstep or on the wall clock, with the
/// CAN faults on its bus and the HAL fault in front.
fn emulated(robot: &Robot, opts: &RigOptions, faults: &[FaultSpec]) -> Result<Built, RigError> {
    let lwa3_err = |e: Lwa3Error| RigError::Lwa3 {
        message: e.to_string(),
    };
    if opts.realtime {
        let (mut arm, clock) = emulated_arm_realtime(
            &robot.model,
            &robot.q_home,
            LWA3_RATE_HZ,
            EMULATED_WATCHDOG_MS,
            opts.motors,
        )
        .map_err(lwa3_err)?;
        let t0 = schedule_can_faults(&mut arm, faults, false)?;
        let arm = Faulty::new(Limited::new(arm), hal_fault(faults, t0, false));
        Ok(Built::EmulatedRealtime(Box::new(arm), clock))
    } else {
        let (mut arm, clock) = emulated_arm(&robot.model, &robot.q_home, LWA3_RATE_HZ, opts.motors)
            .map_err(lwa3_err)?;
        let t0 = schedule_can_faults(&mut arm, faults, false)?;
        let arm = Faulty::new(Limited::new(arm), hal_fault(faults, t0, false));
        Ok(Built::EmulatedLockstep(Box::new(arm), clock))
    }
}

/// The LWA3 on CAN interface `can`, behind the limits, on the wall clock or a slowed lab's
/// (`opts.time_scale`); no fault is ever injected into it.
fn socketcan(
    robot: &Robot,
    can: &str,
    opts: &RigOptions,
    faults: &[FaultSpec],
) -> Result<Built, RigError> {
    if let Some(f) = faults.first() {
        return Err(RigError::Fault {
            message: format!(
                "--fault {f}: faults are injected into the simulator and the emulated LWA3 \
                 only, never into a real arm on {can}"
            ),
        });
    }
    let Some(clock) = ScaledClock::new(opts.time_scale) else {
        return Err(RigError::Lwa3 {
            message: format!(
                "--time-scale {}: must be above 0 and at most 1",
                opts.time_scale
            ),
        });
    };
    #[cfg(target_os = "linux")]
    {
        let lwa3_err = |message: String| RigError::Lwa3 { message };
        let bus = slp_hal::lwa3::socketcan::SocketCanBus::open(can)
            .map_err(|e| lwa3_err(format!("CAN interface {can}: {e}")))?;
        let mut cfg = lwa3_config(&robot.model, LWA3_RATE_HZ, opts.motors);
        if let Some(t) = opts.ack_timeout_ns {
            cfg.ack_timeout_ns = t;
        }
        if clock.rate() == 1.0 {
            let arm = Lwa3::new(bus, cfg).map_err(|e| lwa3_err(e.to_string()))?;
            return Ok(Built::SocketCan(Box::new(Limited::new(arm))));
        }
        let arm =
            Lwa3::new(ScaledBus::new(bus, clock), cfg).map_err(|e| lwa3_err(e.to_string()))?;
        Ok(Built::SocketCanSlowed(Box::new(Limited::new(arm)), clock))
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (robot, clock);
        Err(RigError::Lwa3 {
            message: format!("CAN interface {can}: SocketCAN needs Linux"),
        })
    }
}

/// The HAL fault among `faults` (the first one: a stall, or on the simulator a module error as
/// a device fault), at `t0_ns` + its time on the arm's clock.
fn hal_fault(faults: &[FaultSpec], t0_ns: u64, module_error_too: bool) -> Option<ScheduledFault> {
    faults.iter().find_map(|f| match *f {
        FaultSpec::HalStall { at_s } => Some(ScheduledFault {
            fault: ArmFault::Stall,
            at_ns: t0_ns + at_ns(at_s),
        }),
        FaultSpec::ModuleError { at_s, .. } if module_error_too => Some(ScheduledFault {
            fault: ArmFault::Error(ErrorKind::DeviceFault),
            at_ns: t0_ns + at_ns(at_s),
        }),
        _ => None,
    })
}

/// Schedules the CAN-side faults among `faults` on the emulated bus; returns the bus clock's
/// time zero they are counted from. `knocks_ok`: the plant is the simulator, which has taken
/// the knocks already.
fn schedule_can_faults<C: BusClock, P: JointPlant>(
    arm: &mut Lwa3<EmulatedBus<C, P>>,
    faults: &[FaultSpec],
    knocks_ok: bool,
) -> Result<u64, RigError> {
    let t0 = arm.bus().clock().now_ns();
    for f in faults {
        let (module, at_s, fault) = match *f {
            FaultSpec::ModuleError { module, at_s } => (
                module,
                at_s,
                Fault::Raise {
                    module,
                    flags: state::TOW_ERROR,
                    sticky: false,
                },
            ),
            FaultSpec::CanAckLost { module, at_s } => {
                (module, at_s, Fault::DropReplies { module, count: 3 })
            }
            FaultSpec::CanAckLate { module, at_s } => (
                module,
                at_s,
                Fault::Latency {
                    module,
                    ns: 20_000_000,
                },
            ),
            FaultSpec::CanCorrupt { module, at_s } => {
                (module, at_s, Fault::CorruptReplies { module, count: 3 })
            }
            FaultSpec::Knock { .. } if knocks_ok => continue,
            FaultSpec::Knock { .. } => {
                return Err(RigError::Fault {
                    message: format!("--fault {f} needs the simulator (there are no boxes)"),
                });
            }
            _ => continue,
        };
        if !arm.bus_mut().schedule(t0 + at_ns(at_s), Some(fault)) {
            return Err(RigError::Fault {
                message: format!("--fault {f}: too many CAN faults (module {module})"),
            });
        }
    }
    Ok(t0)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn fault(s: &str) -> FaultSpec {
        FaultSpec::parse(s).unwrap()
    }

    fn build_err(opts: &RigOptions, faults: &[FaultSpec]) -> String {
        let s = Scenario::builtin("one-box").unwrap();
        match Rig::build(&s, opts, faults, false) {
            Ok(_) => panic!("the rig was built with {faults:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_fault_the_backend_cannot_take_is_refused_naming_the_fault_and_why() {
        let sim = RigOptions::default();
        let msg = build_err(&sim, &[fault("can-ack-lost:3@1")]);
        assert!(
            msg.contains("can-ack-lost") && msg.contains("emulated LWA3"),
            "{msg}"
        );
        let emulated = RigOptions {
            backend: BackendSpec::Lwa3 {
                can: "emulated".into(),
            },
            ..RigOptions::default()
        };
        let msg = build_err(&emulated, &[fault("knock:0@1")]);
        assert!(
            msg.contains("knock") && msg.contains("needs the simulator"),
            "{msg}"
        );
        let real = RigOptions {
            backend: BackendSpec::Lwa3 { can: "can0".into() },
            ..RigOptions::default()
        };
        let msg = build_err(&real, &[fault("hal-stall:1")]);
        assert!(msg.contains("never into a real arm on can0"), "{msg}");
    }

    #[test]
    fn a_scenario_without_boxes_has_no_home_to_start_from() {
        let mut s = Scenario::builtin("one-box").unwrap();
        s.boxes.clear();
        let e = Robot::for_scenario(&s, &StackConfig::default(), None).unwrap_err();
        assert_eq!(e, RigError::NoBox { scenario: s.name });
    }

    #[test]
    fn each_backend_hands_its_arm_to_the_user_with_its_pacing() {
        struct Probe;
        impl ArmUser for Probe {
            type Output = (bool, bool, f64);
            fn use_arm<A: RigArm, K: Clock + 'static>(
                self,
                arm: A,
                _clock: K,
                realtime: bool,
            ) -> Self::Output {
                let rate = 1e9 / arm.info().period_ns() as f64;
                (realtime, arm.into_sim().is_some(), rate)
            }
        }
        let s = Scenario::builtin("one-box").unwrap();
        let (rig, extras) = Rig::build(&s, &RigOptions::default(), &[], true).unwrap();
        assert_eq!(rig.backend, "sim");
        assert!(rig.start_pose.is_some() && extras.scene.is_some());
        let (realtime, sim, _) = rig.drive(Probe);
        assert!(!realtime && sim);
        let emulated = RigOptions {
            backend: BackendSpec::Lwa3 {
                can: "emulated".into(),
            },
            ..RigOptions::default()
        };
        let (rig, extras) = Rig::build(&s, &emulated, &[], true).unwrap();
        assert_eq!(rig.backend, "lwa3");
        assert!(rig.start_pose.is_none() && extras.scene.is_none());
        let (realtime, sim, rate) = rig.drive(Probe);
        assert!(!realtime && !sim);
        assert!((rate - LWA3_RATE_HZ).abs() < 1.0, "{rate}");
        // The simulated lab: the driver's rate, with the simulator's truth and scene behind it.
        let lab = RigOptions {
            backend: BackendSpec::Lwa3 {
                can: CAN_SIM_LAB.into(),
            },
            ..RigOptions::default()
        };
        assert!(lab.backend.has_scene() && !emulated.backend.has_scene());
        let (rig, extras) = Rig::build(&s, &lab, &[], true).unwrap();
        assert_eq!(rig.backend, "lwa3");
        assert!(rig.start_pose.is_some() && extras.scene.is_some());
        let (realtime, sim, rate) = rig.drive(Probe);
        assert!(!realtime && sim);
        assert!((rate - LWA3_RATE_HZ).abs() < 1.0, "{rate}");
    }
}
