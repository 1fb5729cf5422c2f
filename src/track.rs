//! `slp track`: one scripted push with the real stack, end to end. From a safe height, approach
//! the first box, descend to push height (pusher centre one radius plus 5 mm above the table),
//! push through the centre of one edge for 5 cm past the point of contact, retreat. The edge is
//! the first of the four (in a fixed order) whose whole trajectory passes the controller's check.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use slp_control::controller::{CheckedTrajectory, ControllerConfig, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, RunSummary, Runner, RunnerCommand, RunnerConfig};
use slp_control::{Controller, RobotModel, Trajectory};
use slp_hal::{Arm, CartesianWaypoint, Clock, JointVec, Limited, MonotonicClock, PlanarPose};
use slp_sim::scenario::Scenario;
use slp_sim::{Sim, SimArm, SimConfig};

/// Speeds of the scripted push.
const TRANSIT_SPEED_M_S: f64 = 0.10;
const DESCEND_SPEED_M_S: f64 = 0.05;
const PUSH_SPEED_M_S: f64 = 0.03;
/// How far before the contact the pusher comes down, m.
const APPROACH_GAP_M: f64 = 0.03;
/// How far past the contact it pushes, m.
const PUSH_PAST_CONTACT_M: f64 = 0.05;
/// Clearance of the pusher's underside over the box top in transit, m.
const SAFE_CLEARANCE_M: f64 = 0.08;
/// Pusher centre height during the push above one radius, m.
const PUSH_HEIGHT_ABOVE_RADIUS_M: f64 = 0.005;

/// Options of `slp track`.
#[derive(Debug, Clone)]
pub struct TrackOptions {
    /// Wall-clock pacing instead of lockstep.
    pub realtime: bool,
    /// Overrides the scenario's seed.
    pub seed: Option<u64>,
    /// Realtime pacing: ask for SCHED_FIFO, mlockall and a pinned core.
    pub request_rt: bool,
    /// Realtime pacing: sleep until this long before each deadline, then spin, us.
    pub spin_us: u64,
    /// Which arm.
    pub backend: TrackBackend,
}

/// Which arm `slp track` drives.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum TrackBackend {
    /// The rapier simulator (arm, table and boxes).
    #[default]
    Sim,
    /// The Schunk LWA3 driver on a CAN interface, or `emulated` for the in-process module
    /// emulator (no boxes: the push moves through empty space).
    Lwa3 {
        /// Interface name, or `emulated`.
        can: String,
    },
}

impl TrackBackend {
    /// The name used on the command line and in reports.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Lwa3 { .. } => "lwa3",
        }
    }
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            realtime: false,
            seed: None,
            request_rt: true,
            spin_us: 200,
            backend: TrackBackend::Sim,
        }
    }
}

/// What `slp track --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct TrackReport {
    /// Scenario name.
    pub scenario: String,
    /// Lockstep or realtime.
    pub pacing: &'static str,
    /// `sim`, or `lwa3` (emulated or on a CAN interface).
    pub backend: &'static str,
    /// Which edge of box 0 was pushed (body axis direction of the push: "+x", "-x", "+y", "-y");
    /// empty, and left out of the JSON, in a control node's own report (the planner knows it).
    #[serde(skip_serializing_if = "str::is_empty")]
    pub pushed_edge: &'static str,
    /// Largest distance between the interpolated pusher position and the one from the measured
    /// joints over the whole trajectory, m.
    pub max_tracking_error_m: f64,
    /// Lowest pusher centre height from the measured joints, m.
    pub min_pusher_height_m: f64,
    /// How far box 0 moved (simulator truth), m; null where nothing can know it (the LWA3).
    pub box_displacement_m: Option<f64>,
    /// How far box 0 turned (simulator truth), rad; null on the LWA3.
    pub box_rotation_rad: Option<f64>,
    /// Control ticks per second of the injected clock.
    pub loop_rate_hz: f64,
    /// Deadline overruns (realtime only).
    pub overruns: u64,
    /// 99th percentile of |period - nominal|, us (wall clock in realtime, simulated clock in
    /// lockstep).
    pub p99_period_error_us: f64,
    /// Max of the same, us.
    pub max_period_error_us: f64,
    /// Factor the trajectory check slowed the timeline by for the joint velocity limits.
    pub time_scale: f64,
    /// Time on the control loop's clock, s: simulated in lockstep.
    pub sim_time_s: f64,
    /// Wall-clock time of the control run, s.
    pub wall_time_s: f64,
    /// What the OS granted the control thread.
    pub rt: String,
}

impl TrackReport {
    /// A report carrying the loop's figures from `summary`. The box fields are empty (only a
    /// simulator knows them: see [`TrackReport::with_box`]) and `sim_time_s` is the time on the
    /// loop's clock.
    #[must_use]
    pub fn from_summary(
        scenario: &str,
        backend: &'static str,
        pacing: &'static str,
        pushed_edge: &'static str,
        time_scale: f64,
        wall_time_s: f64,
        summary: &RunSummary,
    ) -> Self {
        Self {
            scenario: scenario.to_owned(),
            pacing,
            backend,
            pushed_edge,
            max_tracking_error_m: summary.max_tracking_error_m,
            min_pusher_height_m: summary.min_pusher_height_m,
            box_displacement_m: None,
            box_rotation_rad: None,
            loop_rate_hz: summary.loop_rate_hz,
            overruns: summary.overruns,
            p99_period_error_us: summary.period_error.p99_us,
            max_period_error_us: summary.period_error.max_us,
            time_scale,
            sim_time_s: summary.clock_elapsed_s,
            wall_time_s,
            rt: summary.rt.summary(),
        }
    }

    /// The same with the simulator's truth: box 0 from `start` to `end`, and the simulated time.
    #[must_use]
    pub fn with_box(mut self, start: &PlanarPose, end: &PlanarPose, sim_time_s: f64) -> Self {
        self.box_displacement_m = Some((end.x_m - start.x_m).hypot(end.y_m - start.y_m));
        self.box_rotation_rad = Some(end.theta_rad - start.theta_rad);
        self.sim_time_s = sim_time_s;
        self
    }
}

fn waypoint(p: [f64; 3], yaw: f64, t: f64) -> CartesianWaypoint {
    CartesianWaypoint {
        x_m: p[0],
        y_m: p[1],
        z_m: p[2],
        yaw_rad: yaw,
        t_s: t,
    }
}

/// The scripted push of one box edge, as waypoints from the pusher's current position `from`.
/// `edge_dir_body` is the push direction in the box's body axes (a unit axis).
#[must_use]
pub fn push_waypoints(
    from: [f64; 3],
    yaw: f64,
    pose: &PlanarPose,
    size_m: [f64; 3],
    radius_m: f64,
    edge_dir_body: [f64; 2],
) -> Vec<CartesianWaypoint> {
    let half = if edge_dir_body[0] != 0.0 {
        size_m[0] / 2.0
    } else {
        size_m[1] / 2.0
    };
    let (s, c) = pose.theta_rad.sin_cos();
    let dir = [
        c * edge_dir_body[0] - s * edge_dir_body[1],
        s * edge_dir_body[0] + c * edge_dir_body[1],
    ];
    // Pusher centre touching the edge's midpoint.
    let contact_body = [
        -edge_dir_body[0] * (half + radius_m),
        -edge_dir_body[1] * (half + radius_m),
    ];
    let contact = pose.transform_point(contact_body);
    let along = |d: f64| [contact[0] + d * dir[0], contact[1] + d * dir[1]];
    let pre = along(-APPROACH_GAP_M);
    let end = along(PUSH_PAST_CONTACT_M);
    let z_push = radius_m + PUSH_HEIGHT_ABOVE_RADIUS_M;
    let z_safe = size_m[2] + SAFE_CLEARANCE_M + radius_m;
    let mut t = 0.0;
    let mut out = vec![waypoint(from, yaw, 0.0)];
    let mut go = |p: [f64; 3], speed: f64, out: &mut Vec<CartesianWaypoint>| {
        let last = out[out.len() - 1];
        let d = ((p[0] - last.x_m).powi(2) + (p[1] - last.y_m).powi(2) + (p[2] - last.z_m).powi(2))
            .sqrt();
        // PCHIP starts and stops each straight segment at rest: 1.5x the constant-speed time.
        t += (1.5 * d / speed).max(0.2);
        out.push(waypoint(p, yaw, t));
    };
    go([pre[0], pre[1], z_safe], TRANSIT_SPEED_M_S, &mut out);
    go([pre[0], pre[1], z_push], DESCEND_SPEED_M_S, &mut out);
    go([end[0], end[1], z_push], PUSH_SPEED_M_S, &mut out);
    go([end[0], end[1], z_safe], DESCEND_SPEED_M_S, &mut out);
    out
}

/// The four push directions in body axes, in the order they are tried.
const EDGES: [(&str, [f64; 2]); 4] = [
    ("+x", [1.0, 0.0]),
    ("-x", [-1.0, 0.0]),
    ("+y", [0.0, 1.0]),
    ("-y", [0.0, -1.0]),
];

/// A start configuration: the pusher at a safe height over the segment from the base to the box,
/// tool pointing down.
///
/// # Errors
/// When IK finds no such configuration.
pub fn home_configuration(ik: &IkSolver, box_pose: &PlanarPose, z_m: f64) -> Result<JointVec> {
    let r = box_pose.x_m.hypot(box_pose.y_m).max(1e-6);
    let k = (0.40 / r).min(1.0);
    let target = IkTarget {
        position_m: nalgebra::Vector3::new(box_pose.x_m * k, box_pose.y_m * k, z_m),
        yaw_rad: None,
    };
    Ok(ik
        .solve_global(&target, None)
        .context("no start configuration for the arm above the table")?
        .q)
}

/// Pusher centre height in transit over a box of `size_m`, m.
#[must_use]
pub fn safe_height_m(size_m: [f64; 3], radius_m: f64) -> f64 {
    size_m[2] + SAFE_CLEARANCE_M + radius_m
}

/// A planned scripted push.
#[derive(Debug, Clone, Copy)]
pub struct ScriptedPush {
    /// The edge pushed ("+x", "-x", "+y", "-y": body-axis direction of the push).
    pub edge: &'static str,
    /// The trajectory as planned (what a planner sends).
    pub trajectory: Trajectory,
    /// The same after the controller's check.
    pub checked: CheckedTrajectory,
}

/// The scripted push from the arm at `q_start`: the first edge of the box (in a fixed order)
/// whose whole trajectory passes the controller's check, with that trajectory (sequence number
/// `seq`).
///
/// # Errors
/// When no edge can be pushed (each edge's refusal is listed).
pub fn plan_scripted_push(
    ik: &IkSolver,
    cfg: &ControllerConfig,
    q_start: &JointVec,
    box_pose: &PlanarPose,
    size_m: [f64; 3],
    radius_m: f64,
    seq: u64,
) -> Result<ScriptedPush> {
    let kin = ik.kinematics();
    let from = kin.pusher_position(q_start);
    let yaw = kin.tool_yaw_rad(q_start);
    let mut refusals = Vec::new();
    for (name, dir) in EDGES {
        let wps = push_waypoints(
            [from.x, from.y, from.z],
            yaw,
            box_pose,
            size_m,
            radius_m,
            dir,
        );
        let traj = Trajectory::new(seq, &wps)?;
        match check_trajectory(ik, cfg, traj, q_start) {
            Ok(checked) => {
                return Ok(ScriptedPush {
                    edge: name,
                    trajectory: traj,
                    checked,
                });
            }
            Err(e) => refusals.push(format!("edge {name}: {e}")),
        }
    }
    bail!(
        "no edge of box 0 can be pushed:\n  {}",
        refusals.join("\n  ")
    )
}

/// Runs the scripted push on `scenario` in the simulator.
///
/// # Errors
/// When the scenario cannot be simulated, no edge of box 0 can be pushed, or the control
/// thread fails to start.
pub fn track(scenario: &Scenario, opts: &TrackOptions) -> Result<(TrackReport, RunSummary)> {
    let Some(box0) = scenario.boxes.first() else {
        bail!("scenario {} has no box to push", scenario.name);
    };
    let model = RobotModel::lwa3()?.with_pusher_radius(scenario.pusher.radius_m)?;
    let kin = Kinematics::new(&model);
    let seed = opts.seed.unwrap_or(scenario.seed);
    let ik = IkSolver::new(
        kin.clone(),
        IkConfig {
            seed,
            ..IkConfig::default()
        },
    );
    let q_home = home_configuration(
        &ik,
        &box0.start,
        safe_height_m(box0.size_m, scenario.pusher.radius_m),
    )?;

    let cfg = ControllerConfig::default();
    let ScriptedPush {
        edge: pushed_edge,
        checked,
        ..
    } = plan_scripted_push(
        &ik,
        &cfg,
        &q_home,
        &box0.start,
        box0.size_m,
        scenario.pusher.radius_m,
        1,
    )?;

    let pacing = if opts.realtime {
        Pacing::Realtime {
            spin_ns: opts.spin_us * 1_000,
            rt: if opts.request_rt {
                RtRequest::full()
            } else {
                RtRequest::none()
            },
        }
    } else {
        Pacing::Lockstep
    };
    let controller = Controller::new(ik, cfg, &q_home);
    let pacing_name = if opts.realtime {
        "realtime"
    } else {
        "lockstep"
    };
    let wall = Instant::now();
    // Each backend gives the run's summary, the edge and time scale it pushed with, and (the
    // simulator only) box 0's start and end with the simulated time.
    type SimTruth = Option<(PlanarPose, PlanarPose, f64)>;
    let (summary, pushed_edge, time_scale, truth): (RunSummary, &'static str, f64, SimTruth) =
        match &opts.backend {
            TrackBackend::Sim => {
                // The simulator itself draws no random numbers; the seed feeds the IK restarts
                // (and, later, camera noise).
                let sim = Sim::new(&model, scenario, &SimConfig::default(), &q_home)?;
                let clock = sim.clock();
                let start_pose = sim.box_pose(0);
                let (arm, summary) = drive(
                    Limited::new(SimArm::new(sim)),
                    clock,
                    controller,
                    checked,
                    pacing,
                )?;
                let sim = arm.into_inner().into_sim();
                let truth = Some((start_pose, sim.box_pose(0), sim.time_ns() as f64 * 1e-9));
                (summary, pushed_edge, checked.report.time_scale, truth)
            }
            TrackBackend::Lwa3 { can } if can == "emulated" => {
                // The emulated modules start where the simulator's arm would: at q_home.
                let summary = if opts.realtime {
                    let (arm, clock) =
                        crate::cli_can::emulated_arm_realtime(&model, &q_home, LWA3_RATE_HZ, 100)?;
                    drive(Limited::new(arm), clock, controller, checked, pacing)?.1
                } else {
                    let (arm, clock) = crate::cli_can::emulated_arm(&model, &q_home, LWA3_RATE_HZ)?;
                    drive(Limited::new(arm), clock, controller, checked, pacing)?.1
                };
                (summary, pushed_edge, checked.report.time_scale, None)
            }
            TrackBackend::Lwa3 { can } => {
                // A real arm is where it is: the push is planned from its measured joints.
                let mut arm = Limited::new(
                    crate::cli_can::socketcan_arm(&model, can, LWA3_RATE_HZ)
                        .map_err(|e| anyhow::anyhow!(e))?,
                );
                arm.configure()?;
                let mut state = slp_hal::ArmState::default();
                arm.read(&mut state)?;
                let push = plan_scripted_push(
                    controller.ik(),
                    controller.config(),
                    &state.q_rad,
                    &box0.start,
                    box0.size_m,
                    scenario.pusher.radius_m,
                    1,
                )?;
                let controller =
                    Controller::new(controller.ik().clone(), *controller.config(), &state.q_rad);
                let pacing = match pacing {
                    Pacing::Lockstep => Pacing::Realtime {
                        spin_ns: opts.spin_us * 1_000,
                        rt: RtRequest::full(),
                    },
                    p => p,
                };
                let summary = drive(arm, MonotonicClock, controller, push.checked, pacing)?.1;
                (summary, push.edge, push.checked.report.time_scale, None)
            }
        };
    let mut report = TrackReport::from_summary(
        &scenario.name,
        opts.backend.name(),
        pacing_name,
        pushed_edge,
        time_scale,
        wall.elapsed().as_secs_f64(),
        &summary,
    );
    if let Some((start, end, sim_time_s)) = truth {
        report = report.with_box(&start, &end, sim_time_s);
    }
    Ok((report, summary))
}

/// The rate the LWA3 driver streams at: under the bus limit of about 500-600 Hz for seven
/// modules with acks (see `lwa3-hardware.md`).
pub const LWA3_RATE_HZ: f64 = 250.0;

/// Activates `arm` and runs the control loop on its own thread until `checked` is done and the
/// arm has settled; returns the arm and the run's summary.
fn drive<A: Arm + 'static, K: Clock + 'static>(
    mut arm: A,
    clock: K,
    controller: Controller,
    checked: CheckedTrajectory,
    pacing: Pacing,
) -> Result<(A, RunSummary)> {
    if arm.lifecycle() == slp_hal::Lifecycle::Unconfigured {
        arm.configure()
            .map_err(|e| anyhow::anyhow!("configuring the arm: {e}"))?;
    }
    arm.activate()
        .map_err(|e| anyhow::anyhow!("activating the arm: {e}"))?;
    let period_ns = arm.info().period_ns();
    let runner_cfg = RunnerConfig {
        pacing,
        period_ns,
        status_every: 100,
        // A generous safety net: three times the trajectory plus a minute.
        max_ticks: ((checked.report.duration_s * 3.0 + 60.0) * 1e9 / period_ns as f64) as u64,
        // Half a second to settle.
        settle_ticks: (0.5e9 / period_ns as f64) as u64,
    };
    let (cmd_tx, cmd_rx) = crossbeam_channel::bounded(8);
    let (status_tx, status_rx) = crossbeam_channel::bounded(4096);
    cmd_tx
        .try_send(RunnerCommand::Trajectory(checked))
        .context("queueing the trajectory")?;
    cmd_tx
        .try_send(RunnerCommand::StopWhenIdle)
        .context("queueing the stop")?;
    let handle = Runner::new(arm, clock, controller, runner_cfg).spawn(cmd_rx, status_tx)?;
    while !handle.is_finished() {
        // Drain statuses so the control thread never finds the queue full.
        while status_rx.try_recv().is_ok() {}
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    match handle.join() {
        Ok(r) => Ok(r?),
        Err(_) => bail!("the control thread panicked"),
    }
}
