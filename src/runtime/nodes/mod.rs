//! The slp nodes over iceoryx2: `control` (the runner over the rig's `hal::Arm`: the simulator
//! or the LWA3), `mission` (the planner of the mission: calibrate, observe, plan, push, learn),
//! `planner` (the scripted push of `slp track`, for bring-up) and `perception` (calibration,
//! identification and tracking over camera frames). [`run_threads`] runs control, the scripted
//! planner and perception as threads of one process (`slp run --scripted`; the mission's
//! threads are in `runtime::run`); `slp node ...` runs one of them per process on the same
//! services.
//!
//! Peers find each other by instance name (`slp/<instance>/...`); each waits for the others with
//! a timeout and says what it waited for. SIGINT / SIGTERM stop every node: the control loop
//! stops its arm (deactivate, or halt after a fault) and the services go with the nodes; a node
//! killed outright (SIGKILL) leaves shared memory that the next node's start-up removes.

pub mod control;
pub mod mission;
pub mod perception;
pub mod planner;

use std::time::Duration;

use serde::Serialize;
use slp_control::ik::IkSolver;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, RunSummary};
use slp_hal::{Arm, PlanarPose};
use slp_sim::scenario::{LabScenario, Scenario};

use crate::runtime::faults::FaultSpec;
use crate::runtime::ipc::messages::AfterTrajectory;
use crate::runtime::ipc::{IpcError, Names, Shutdown};
use crate::runtime::rig::{ArmUser, Rig, RigArm, RigOptions};
use crate::runtime::track::TrackReport;
use control::{ControlOutcome, ControlSetup, run_control};
use perception::{PerceptionOutcome, run_sim_perception_with_faults};
use planner::{PlannerOptions, PlannerOutcome, run_planner};

/// Why a node failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NodeError {
    /// A service, port or peer wait failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The backend (simulator, driver, bus, camera) or the run's recorder could not be set up.
    #[error("cannot set up the stack: {message}")]
    Setup {
        /// What failed.
        message: String,
    },
    /// The arm failed outside the loop.
    #[error("arm: {message}")]
    Arm {
        /// What failed.
        message: String,
    },
    /// A thread failed.
    #[error("thread: {message}")]
    Thread {
        /// What failed.
        message: String,
    },
    /// The planner could not plan.
    #[error("planner: {message}")]
    Plan {
        /// Why.
        message: String,
    },
    /// The control node refused or aborted the trajectory.
    #[error("the control node refused trajectory {seq} (reason code {code}; its log says why)")]
    Refused {
        /// The trajectory.
        seq: u64,
        /// The wire code of the reason.
        code: u32,
    },
}

impl NodeError {
    fn port(
        port: &'static str,
        names: &Names,
        topic: impl crate::runtime::ipc::ServicePath,
        e: &dyn std::fmt::Debug,
    ) -> Self {
        Self::Ipc(IpcError::Port {
            port,
            service: names.path(topic),
            message: format!("{e:?}"),
        })
    }
}

pub use crate::runtime::logs::set_quiet;

/// Default wait for peers.
pub const DEFAULT_PEER_TIMEOUT: Duration = Duration::from_secs(30);

/// Options shared by every way of running the nodes.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// The backend, pacing and real-time requests.
    pub rig: RigOptions,
    /// Instance name: the services live under `slp/<instance>/`.
    pub instance: String,
    /// How long a node waits for its peers.
    pub peer_timeout: Duration,
    /// What the control node does after the planner's push.
    pub after: AfterTrajectory,
    /// Stops the nodes of this stack (besides SIGINT / SIGTERM).
    pub shutdown: Shutdown,
    /// Lockstep: freeze simulated time whenever the arm has settled, until the next trajectory
    /// (the mission: perception and planning between pushes cost no simulated time).
    pub freeze_when_settled: bool,
    /// Faults to inject (`--fault`): the control node takes the HAL's, the simulator's and the
    /// emulated CAN bus's; the perception node the camera's.
    pub faults: Vec<FaultSpec>,
    /// What the perception node and the mission know of the table (`--lab FILE`); `None`: the
    /// scenario's lab view, the starts known.
    pub lab: Option<LabScenario>,
}

impl Default for NodeOptions {
    fn default() -> Self {
        Self {
            rig: RigOptions::default(),
            instance: Names::DEFAULT_INSTANCE.to_owned(),
            peer_timeout: DEFAULT_PEER_TIMEOUT,
            after: AfterTrajectory::StopWhenIdle,
            shutdown: Shutdown::new(),
            freeze_when_settled: false,
            faults: Vec::new(),
            lab: None,
        }
    }
}

impl NodeOptions {
    /// Options for `slp run`: all nodes are threads of this process, so the instance is private
    /// to it (`run-<pid>`) and two runs on one host never meet.
    #[must_use]
    pub fn for_run(rig: RigOptions) -> Self {
        Self {
            rig,
            instance: format!("run-{}", std::process::id()),
            ..Self::default()
        }
    }
}

/// What the control node reports on its own: `slp track`'s report without the pushed edge
/// (the planner's), plus the trajectory counts.
#[derive(Debug, Clone, Serialize)]
pub struct ControlReport {
    /// `slp track`'s report, `pushed_edge` empty (flattened into the same JSON object).
    #[serde(flatten)]
    pub track: TrackReport,
    /// Trajectories the check accepted.
    pub trajectories_accepted: u64,
    /// Trajectories the check refused.
    pub trajectories_refused: u64,
    /// Trajectories the loop finished.
    pub trajectories_done: u64,
    /// A fault that stopped the loop.
    pub fault: Option<String>,
    /// Simulator only: every box's true pose when the loop ended.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth_final_poses: Option<Vec<PlanarPose>>,
    /// Simulator only: every box's tilt when the loop ended (its vertical axis against the
    /// world's), rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth_final_tilts_rad: Option<Vec<f64>>,
    /// Injected faults that took effect in the control node: knocks applied, and whether the
    /// HAL fault (`hal-stall`, `module-error`) had started when the loop ended.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults_taken: Option<FaultsTaken>,
}

/// Injected faults that took effect in the control node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct FaultsTaken {
    /// Knocks the simulator applied.
    pub knocks: usize,
    /// The HAL fault had started.
    pub hal_fault: bool,
}

/// What backs the control node besides the arm.
struct Backing {
    /// Backend name for the report.
    name: &'static str,
    /// Pace by the wall clock whatever was asked (a real arm).
    force_realtime: bool,
    /// The simulator's camera view.
    scene: Option<slp_sim::SceneReader>,
}

impl ControlReport {
    /// `slp track`'s report, with the planner's edge.
    #[must_use]
    pub fn with_edge(&self, pushed_edge: &'static str) -> TrackReport {
        TrackReport {
            pushed_edge,
            ..self.track.clone()
        }
    }
}

/// Runs the control node over the backend `opts.rig.backend` names: the simulator of
/// `scenario` (the arm starting where `slp track` starts it, the pusher at a safe height
/// towards box 0, the scene tapped for the simulated camera), the emulated LWA3 modules
/// starting there too, or the LWA3 on a CAN interface where it is (realtime pacing, whatever
/// was asked; no boxes to report).
///
/// # Errors
/// [`NodeError`].
pub fn run_backend_control(
    scenario: &Scenario,
    opts: &NodeOptions,
) -> Result<(ControlReport, RunSummary), NodeError> {
    let (rig, extras) =
        Rig::build(scenario, &opts.rig, &opts.faults, true).map_err(|e| setup_err(&e))?;
    run_rig_control(rig, extras, &scenario.name, opts)
}

/// Runs the control node over the real arm `opts.rig.backend` names (the LWA3 on a CAN
/// interface, real-time pacing) for a table known as `lab` tells it: no simulator, no truth.
///
/// # Errors
/// [`NodeError`]; a backend that simulates the world is a setup error
/// ([`crate::runtime::rig::RigError::NeedsWorld`]).
pub fn run_arm_control(
    lab: &LabScenario,
    opts: &NodeOptions,
) -> Result<(ControlReport, RunSummary), NodeError> {
    let rig = Rig::for_arm(lab, &opts.rig, &opts.faults).map_err(|e| setup_err(&e))?;
    run_rig_control(
        rig,
        crate::runtime::rig::SimExtras::default(),
        &lab.name,
        opts,
    )
}

/// The control node over a built rig; the simulator's truth in the report where there is one.
fn run_rig_control(
    rig: Rig,
    extras: crate::runtime::rig::SimExtras,
    name: &str,
    opts: &NodeOptions,
) -> Result<(ControlReport, RunSummary), NodeError> {
    let start_pose = rig.start_pose;
    let user = ControlUser {
        ik: rig.robot.ik.clone(),
        name,
        opts,
        backend: rig.backend,
        scene: extras.scene,
    };
    let (report, summary, hal_fault, sim) = rig.drive(user)?;
    let (Some(sim), Some(start_pose)) = (sim, start_pose) else {
        return Ok((report, summary));
    };
    let end_pose: PlanarPose = sim.box_pose(0);
    let report = ControlReport {
        truth_final_poses: Some(sim.box_poses()),
        truth_final_tilts_rad: Some((0..sim.num_boxes()).map(|i| sim.box_tilt_rad(i)).collect()),
        faults_taken: (!opts.faults.is_empty()).then_some(FaultsTaken {
            knocks: sim.knocks_applied(),
            hal_fault,
        }),
        track: report
            .track
            .with_box(&start_pose, &end_pose, sim.time_ns() as f64 * 1e-9),
        ..report
    };
    Ok((report, summary))
}

fn setup_err(e: &dyn std::fmt::Display) -> NodeError {
    NodeError::Setup {
        message: e.to_string(),
    }
}

/// The control node over a rig's arm.
struct ControlUser<'a> {
    ik: IkSolver,
    /// The scenario's or lab file's name, for the report.
    name: &'a str,
    opts: &'a NodeOptions,
    backend: &'static str,
    scene: Option<slp_sim::SceneReader>,
}

impl ArmUser for ControlUser<'_> {
    /// The report (box fields empty: only a simulator knows them), the run's summary, whether
    /// the injected HAL fault had started, and the simulator after the run.
    type Output = Result<(ControlReport, RunSummary, bool, Option<slp_sim::Sim>), NodeError>;

    fn use_arm<A: RigArm, K: slp_hal::Clock + 'static>(
        self,
        arm: A,
        clock: K,
        realtime: bool,
    ) -> Self::Output {
        let (arm, report, summary) = control_over(
            arm,
            clock,
            self.ik,
            self.name,
            self.opts,
            Backing {
                name: self.backend,
                force_realtime: realtime,
                scene: self.scene,
            },
        )?;
        let hal_fault = arm.hal_fault_active();
        Ok((report, summary, hal_fault, arm.into_sim()))
    }
}

/// Configures and activates `arm`, runs the control node over it, and reports (box fields empty:
/// only a simulator knows them; `sim_time_s` for the caller to fill).
fn control_over<A: Arm + 'static, K: slp_hal::Clock + 'static>(
    mut arm: A,
    clock: K,
    ik: IkSolver,
    name: &str,
    opts: &NodeOptions,
    backing: Backing,
) -> Result<(A, ControlReport, RunSummary), NodeError> {
    let Backing {
        name: backend,
        force_realtime,
        scene,
    } = backing;
    let names = Names::new(&opts.instance)?;
    arm.configure().map_err(|e| setup_err(&e))?;
    arm.activate().map_err(|e| setup_err(&e))?;
    let period_ns = arm.info().period_ns();
    let t = &opts.rig;
    let realtime = t.realtime || force_realtime;
    let pacing = if realtime {
        Pacing::Realtime {
            spin_ns: t.spin_us * 1_000,
            rt: if t.request_rt {
                RtRequest::full()
            } else {
                RtRequest::none()
            },
        }
    } else {
        Pacing::Lockstep
    };
    let setup = ControlSetup {
        clock,
        ik,
        cfg: t
            .config
            .controller_config(arm.info().acceleration_max_rad_s2),
        runner: t.config.runner_config(pacing, period_ns),
        watchdog: t.config.watchdog(),
        first_trajectory_timeout: opts.peer_timeout,
        freeze_when_settled: opts.freeze_when_settled,
        scene,
    };
    let ControlOutcome {
        arm,
        summary,
        wall_time_s,
        time_scale,
        accepted,
        refused,
    } = run_control(arm, setup, &names, &opts.shutdown)?;
    let report = ControlReport {
        track: TrackReport::from_summary(
            name,
            backend,
            if realtime { "realtime" } else { "lockstep" },
            "",
            time_scale.unwrap_or(1.0),
            wall_time_s,
            &summary,
        ),
        trajectories_accepted: accepted,
        trajectories_refused: refused,
        trajectories_done: summary.trajectories_done,
        fault: summary.fault.clone(),
        truth_final_poses: None,
        truth_final_tilts_rad: None,
        faults_taken: None,
    };
    Ok((arm, report, summary))
}

/// Runs the scripted planner node for `scenario`.
///
/// # Errors
/// [`NodeError`].
pub fn run_planner_node(
    scenario: &Scenario,
    opts: &NodeOptions,
) -> Result<PlannerOutcome, NodeError> {
    let names = Names::new(&opts.instance)?;
    run_planner(
        scenario,
        &names,
        &opts.shutdown,
        &PlannerOptions {
            after: opts.after,
            peer_timeout: opts.peer_timeout,
            seq: 1,
            seed: opts.rig.seed,
            config: opts.rig.config.clone(),
        },
    )
}

/// Runs the perception node until a shutdown.
///
/// # Errors
/// [`NodeError`].
pub fn run_perception_node(
    scenario: &Scenario,
    opts: &NodeOptions,
) -> Result<PerceptionOutcome, NodeError> {
    run_sim_perception_with_faults(
        &Names::new(&opts.instance)?,
        &opts.shutdown,
        scenario,
        opts.lab.as_ref(),
        perception::Seeing::of(&opts.rig.config, opts.peer_timeout),
        &opts.faults,
        opts.rig.seed.unwrap_or(scenario.seed),
    )
}

/// `slp run`: control, planner and perception as threads of this process, linked by iceoryx2
/// under `slp/<instance>/`. Gives the same report as `slp track`.
///
/// # Errors
/// [`NodeError`] from whichever node failed first (the control node's error wins).
pub fn run_threads(
    scenario: &Scenario,
    opts: &NodeOptions,
) -> Result<(TrackReport, RunSummary), NodeError> {
    let _ = crate::runtime::ipc::shutdown::install_signal_handlers();
    // The stack's own stop, so ending this run stops only its threads.
    let stack = NodeOptions {
        shutdown: Shutdown::new(),
        ..opts.clone()
    };
    let outer = opts.shutdown.clone();
    let inner = stack.shutdown.clone();
    // A CPU hog, when asked for, loads the machine for the whole run.
    let _hog = crate::runtime::faults::CpuHog::for_faults(&opts.faults);
    let spawn = |name: &str| std::thread::Builder::new().name(name.to_owned());
    let perception = {
        let o = stack.clone();
        let s = scenario.clone();
        spawn("slp-perception")
            .spawn(move || run_perception_node(&s, &o))
            .map_err(|e| NodeError::Thread {
                message: e.to_string(),
            })?
    };
    let planner = {
        let o = stack.clone();
        let s = scenario.clone();
        spawn("slp-planner")
            .spawn(move || run_planner_node(&s, &o))
            .map_err(|e| NodeError::Thread {
                message: e.to_string(),
            })?
    };
    // Forward the caller's stop into the stack's.
    let forward = {
        let inner = inner.clone();
        spawn("slp-stop")
            .spawn(move || {
                while !inner.is_requested() {
                    if outer.is_requested() {
                        inner.request();
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            })
            .map_err(|e| NodeError::Thread {
                message: e.to_string(),
            })?
    };
    let control = run_backend_control(scenario, &stack);
    // The control loop has ended: stop the others (the planner ends by itself when the push is
    // done or the loop has ended).
    if control.is_err() {
        inner.request();
    }
    let planned = planner.join();
    inner.request();
    let _ = perception.join();
    let _ = forward.join();
    let (report, summary) = control?;
    let planned = planned.map_err(|_| NodeError::Thread {
        message: "the planner thread panicked".into(),
    })??;
    Ok((report.with_edge(planned.pushed_edge), summary))
}

#[cfg(test)]
mod tests {
    use super::NodeError;

    /// A camera, a CAN interface or a recorder that does not open is not the simulator's fault:
    /// the setup error names what failed and nothing else.
    #[test]
    fn regression_a_camera_that_does_not_open_is_not_called_the_simulator() {
        let e = NodeError::Setup {
            message: "camera /dev/video9: No such file or directory".into(),
        };
        assert_eq!(
            e.to_string(),
            "cannot set up the stack: camera /dev/video9: No such file or directory"
        );
    }
}
