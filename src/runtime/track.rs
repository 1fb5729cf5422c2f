//! `slp track`: one scripted push with the real stack, end to end. From a safe height, approach
//! the first box, descend to push height (pusher centre one radius plus 5 mm above the table),
//! push through the centre of one edge for 5 cm past the point of contact, retreat. The edge is
//! the first of the four (in a fixed order) whose whole trajectory passes the controller's check.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use slp_control::controller::{CheckedTrajectory, ControllerConfig, check_trajectory};
use slp_control::ik::IkSolver;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, RunSummary, Runner, RunnerCommand, RunnerConfig, Watchdog};
use slp_control::{Controller, Trajectory};
use slp_hal::{Arm, Clock, JointVec, PlanarPose};
use slp_sim::scenario::Scenario;

use crate::runtime::pushes::scripted_push;
use crate::runtime::rig::{ArmUser, Rig, RigArm, RigOptions, safe_height_m};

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
    /// The trajectory that had it (its sequence number); none before any ran.
    pub max_tracking_error_seq: Option<u64>,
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
            max_tracking_error_seq: summary.max_tracking_error_seq,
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

/// The four push directions in body axes, in the order they are tried.
const EDGES: [(&str, [f64; 2]); 4] = [
    ("+x", [1.0, 0.0]),
    ("-x", [-1.0, 0.0]),
    ("+y", [0.0, 1.0]),
    ("-y", [0.0, -1.0]),
];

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
        let wps = scripted_push(
            [from.x, from.y, from.z],
            yaw,
            box_pose,
            size_m,
            radius_m,
            safe_height_m(size_m, radius_m),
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

/// Runs the scripted push on `scenario` on the backend `opts` names.
///
/// # Errors
/// When the scenario cannot be simulated, no edge of box 0 can be pushed, or the control
/// thread fails to start.
pub fn track(scenario: &Scenario, opts: &RigOptions) -> Result<(TrackReport, RunSummary)> {
    let Some(box0) = scenario.boxes.first() else {
        bail!("scenario {} has no box to push", scenario.name);
    };
    let (rig, _) = Rig::build(scenario, opts, &[], false)?;
    let cfg = opts.config.controller_config(None);
    let radius_m = scenario.pusher.radius_m;
    let robot = &rig.robot;
    let ScriptedPush { edge, checked, .. } = plan_scripted_push(
        &robot.ik,
        &cfg,
        &robot.q_home,
        &box0.start,
        box0.size_m,
        radius_m,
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
    let pacing_name = if opts.realtime {
        "realtime"
    } else {
        "lockstep"
    };
    let backend = rig.backend;
    let start_pose = rig.start_pose;
    let run = ScriptedRun {
        ik: robot.ik.clone(),
        cfg,
        q_home: robot.q_home,
        box_pose: box0.start,
        size_m: box0.size_m,
        radius_m,
        edge,
        checked,
        pacing,
        watchdog: opts.config.watchdog(),
        spin_us: opts.spin_us,
    };
    let wall = Instant::now();
    let (summary, pushed_edge, time_scale, sim) = rig.drive(run)?;
    let mut report = TrackReport::from_summary(
        &scenario.name,
        backend,
        pacing_name,
        pushed_edge,
        time_scale,
        wall.elapsed().as_secs_f64(),
        &summary,
    );
    if let (Some(start), Some(sim)) = (start_pose, sim) {
        report = report.with_box(&start, &sim.box_pose(0), sim.time_ns() as f64 * 1e-9);
    }
    Ok((report, summary))
}

/// The scripted push as planned from the home pose, to run on any rig's arm.
struct ScriptedRun {
    ik: IkSolver,
    cfg: ControllerConfig,
    q_home: JointVec,
    box_pose: PlanarPose,
    size_m: [f64; 3],
    radius_m: f64,
    edge: &'static str,
    checked: CheckedTrajectory,
    pacing: Pacing,
    watchdog: Watchdog,
    spin_us: u64,
}

impl ArmUser for ScriptedRun {
    /// The run's summary, the edge pushed, the time scale and the simulator after the run.
    type Output = Result<(RunSummary, &'static str, f64, Option<slp_sim::Sim>)>;

    fn use_arm<A: RigArm, K: Clock + 'static>(
        self,
        arm: A,
        clock: K,
        realtime: bool,
    ) -> Self::Output {
        if !realtime {
            // The simulator and the emulated modules start at the home pose.
            let controller = Controller::new(self.ik, self.cfg, &self.q_home);
            let pacing = (self.pacing, self.watchdog);
            let (arm, summary) = drive(arm, clock, controller, self.checked, pacing)?;
            return Ok((
                summary,
                self.edge,
                self.checked.report.time_scale,
                arm.into_sim(),
            ));
        }
        // A real arm is where it is: the push is planned from its measured joints.
        let pacing = match self.pacing {
            Pacing::Lockstep => Pacing::Realtime {
                spin_ns: self.spin_us * 1_000,
                rt: RtRequest::full(),
            },
            p => p,
        };
        let target = PushTarget {
            box_pose: self.box_pose,
            size_m: self.size_m,
            radius_m: self.radius_m,
        };
        let pacing = (pacing, self.watchdog);
        let (summary, push) =
            push_from_where_it_is(arm, clock, self.ik, self.cfg, &target, pacing)?;
        Ok((summary, push.edge, push.checked.report.time_scale, None))
    }
}

/// The box a scripted push is for, as the pusher sees it.
#[derive(Debug, Clone, Copy)]
pub struct PushTarget {
    /// The box's pose.
    pub box_pose: PlanarPose,
    /// Its size (length, breadth, height), m.
    pub size_m: [f64; 3],
    /// The pusher's radius, m.
    pub radius_m: f64,
}

/// One scripted push of `target` by an arm that is where it is (a real arm, or a lab's): the
/// push planned from its measured joints, then run with `pacing` and its watchdog until it is
/// done and the arm has settled. The run's summary and the push.
///
/// # Errors
/// When the arm cannot be configured or read, no edge can be pushed, or the loop fails.
pub fn push_from_where_it_is<A: Arm + 'static, K: Clock + 'static>(
    mut arm: A,
    clock: K,
    ik: IkSolver,
    cfg: ControllerConfig,
    target: &PushTarget,
    pacing: (Pacing, Watchdog),
) -> Result<(RunSummary, ScriptedPush)> {
    arm.configure()
        .map_err(|e| anyhow::anyhow!("configuring the arm: {e}"))?;
    let mut state = slp_hal::ArmState::default();
    arm.read(&mut state)
        .map_err(|e| anyhow::anyhow!("reading the arm: {e}"))?;
    let push = plan_scripted_push(
        &ik,
        &cfg,
        &state.q_rad,
        &target.box_pose,
        target.size_m,
        target.radius_m,
        1,
    )?;
    let controller = Controller::new(ik, cfg, &state.q_rad);
    let summary = drive(arm, clock, controller, push.checked, pacing)?.1;
    Ok((summary, push))
}

/// Activates `arm` and runs the control loop on its own thread until `checked` is done and the
/// arm has settled; returns the arm and the run's summary.
fn drive<A: Arm + 'static, K: Clock + 'static>(
    mut arm: A,
    clock: K,
    controller: Controller,
    checked: CheckedTrajectory,
    pacing: (Pacing, Watchdog),
) -> Result<(A, RunSummary)> {
    let (pacing, watchdog) = pacing;
    // Paced at the clock's rate against the wall: real time, or a slowed lab's.
    let pace = slp_hal::ScaledClock::new(clock.wall_rate())
        .context("a clock that cannot pace the control loop")?;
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
    let handle = Runner::new(arm, clock, controller, runner_cfg)
        .with_wall_clock(pace)
        .watchdog(watchdog)
        .spawn(cmd_rx, status_tx)?;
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
