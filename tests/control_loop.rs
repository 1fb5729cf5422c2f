//! The control loop against the simulator: trajectories that break a limit are refused before
//! they start, too-fast ones are slowed down, a refused or finished trajectory leaves the arm
//! holding, a hardware fault halts the arm, and the realtime pacing runs and reports.
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use slp_control::controller::{ControllerConfig, RejectReason, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, RunSummary, Runner, RunnerCommand, RunnerConfig, Watchdog};
use slp_control::{Controller, RobotModel, Trajectory};
use slp_hal::{
    Arm, ArmCommand, ArmFault, ArmInfo, ArmState, CartesianWaypoint, ErrorKind, Faulty, JointVec,
    Lifecycle, Limited, ScheduledFault,
};
use slp_sim::scenario::Scenario;
use slp_sim::{SimArm, SimConfig};

struct Rig {
    model: RobotModel,
    ik: IkSolver,
    q0: JointVec,
    p0: Vector3<f64>,
    yaw: f64,
}

fn rig() -> Rig {
    let model = RobotModel::lwa3().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let q0 = ik
        .solve_global(&IkTarget::at(Vector3::new(0.40, 0.0, 0.20)), None)
        .unwrap()
        .q;
    let p0 = ik.kinematics().pusher_position(&q0);
    let yaw = ik.kinematics().tool_yaw_rad(&q0);
    Rig {
        model,
        ik,
        q0,
        p0,
        yaw,
    }
}

impl Rig {
    fn traj(&self, seq: u64, points: &[([f64; 3], f64)]) -> Trajectory {
        let mut w = vec![CartesianWaypoint {
            x_m: self.p0.x,
            y_m: self.p0.y,
            z_m: self.p0.z,
            yaw_rad: self.yaw,
            t_s: 0.0,
        }];
        for (p, t) in points {
            w.push(CartesianWaypoint {
                x_m: p[0],
                y_m: p[1],
                z_m: p[2],
                yaw_rad: self.yaw,
                t_s: *t,
            });
        }
        Trajectory::new(seq, &w).unwrap()
    }

    fn arm(&self) -> Limited<SimArm> {
        // An empty corner of the table: no box in the way of these motions.
        let scenario = Scenario::builtin("one-box").unwrap();
        let mut arm = Limited::new(
            SimArm::build(&self.model, &scenario, &SimConfig::default(), &self.q0).unwrap(),
        );
        arm.configure().unwrap();
        arm.activate().unwrap();
        arm
    }

    fn run<A: Arm + 'static>(
        &self,
        arm: A,
        clock: slp_hal::SimClock,
        cmds: &[RunnerCommand],
        max_ticks: u64,
    ) -> (A, RunSummary) {
        self.run_with(arm, clock, cmds, lockstep(max_ticks), Watchdog::default())
    }

    fn run_with<A: Arm + 'static>(
        &self,
        arm: A,
        clock: slp_hal::SimClock,
        cmds: &[RunnerCommand],
        rc: RunnerConfig,
        watchdog: Watchdog,
    ) -> (A, RunSummary) {
        let controller = Controller::new(self.ik.clone(), ControllerConfig::default(), &self.q0);
        let (tx, mut rx) = crossbeam_channel::bounded(8);
        let (mut stx, _srx) = crossbeam_channel::bounded(10_000);
        for c in cmds {
            tx.try_send(*c).unwrap();
        }
        Runner::new(arm, clock, controller, rc)
            .watchdog(watchdog)
            .run(&mut rx, &mut stx)
            .unwrap()
    }
}

fn lockstep(max_ticks: u64) -> RunnerConfig {
    RunnerConfig {
        pacing: Pacing::Lockstep,
        period_ns: 1_000_000,
        status_every: 1000,
        max_ticks,
        settle_ticks: 300,
    }
}

/// Real-time pacing without SCHED_FIFO (the test machine is shared).
fn realtime(max_ticks: u64) -> RunnerConfig {
    RunnerConfig {
        pacing: Pacing::Realtime {
            spin_ns: 200_000,
            rt: RtRequest::none(),
        },
        period_ns: 1_000_000,
        status_every: 100,
        max_ticks,
        settle_ticks: 100,
    }
}

#[test]
fn a_trajectory_through_the_table_is_refused_before_it_starts() {
    let r = rig();
    let t = r.traj(1, &[([0.45, 0.0, 0.05], 2.0), ([0.45, 0.0, 0.005], 3.0)]);
    let e = check_trajectory(&r.ik, &ControllerConfig::default(), t, &r.q0).unwrap_err();
    assert!(matches!(e, RejectReason::BelowTable { .. }), "{e}");
    assert!(e.to_string().contains("below the minimum"), "{e}");
}

#[test]
fn an_unreachable_trajectory_is_refused_before_it_starts() {
    let r = rig();
    let t = r.traj(1, &[([1.3, 0.0, 0.20], 5.0)]);
    let e = check_trajectory(&r.ik, &ControllerConfig::default(), t, &r.q0).unwrap_err();
    assert!(matches!(e, RejectReason::Unreachable { .. }), "{e}");
}

#[test]
fn a_trajectory_that_does_not_start_at_the_pusher_is_refused() {
    let r = rig();
    let mut w = r.traj(1, &[([0.45, 0.05, 0.20], 2.0)]).waypoints().to_vec();
    w[0].x_m += 0.02;
    let t = Trajectory::new(1, &w).unwrap();
    let e = check_trajectory(&r.ik, &ControllerConfig::default(), t, &r.q0).unwrap_err();
    assert!(matches!(e, RejectReason::StartTooFar { .. }), "{e}");
}

#[test]
fn a_too_fast_trajectory_is_slowed_down_to_the_joint_velocity_limits() {
    let r = rig();
    // 40 cm in 0.1 s (a 6 m/s peak): far beyond what 2 rad/s joints allow.
    let t = r.traj(1, &[([0.35, 0.30, 0.20], 0.1)]);
    let c = check_trajectory(&r.ik, &ControllerConfig::default(), t, &r.q0).unwrap();
    assert!(c.report.time_scale > 1.5, "{:?}", c.report);
    assert!(c.report.peak_velocity_ratio > 1.0);
    let arm = r.arm();
    let clock = arm.inner().sim().clock();
    let (arm, s) = r.run(
        arm,
        clock,
        &[RunnerCommand::Trajectory(c), RunnerCommand::StopWhenIdle],
        60_000,
    );
    assert_eq!(s.trajectories_done, 1, "{s:?}");
    assert!(s.max_tracking_error_m < 0.005, "{}", s.max_tracking_error_m);
    let end = r.ik.kinematics().pusher_position(&s.final_state.q_rad);
    assert!(
        (end - Vector3::new(0.35, 0.30, 0.20)).norm() < 1e-3,
        "ended at {end:?}"
    );
    drop(arm);
}

/// Regression: a trajectory refused at its start (here: it begins 3 cm away, e.g. stale, planned
/// from an old pose) must leave the arm holding where it is, not jumping toward the trajectory.
#[test]
fn regression_refused_trajectory_leaves_the_arm_holding() {
    let r = rig();
    let good = r.traj(1, &[([0.45, 0.05, 0.20], 1.5)]);
    let checked = check_trajectory(&r.ik, &ControllerConfig::default(), good, &r.q0).unwrap();
    // A second controller whose arm is elsewhere: start the run from another configuration.
    let q_other =
        r.ik.solve_global(&IkTarget::at(Vector3::new(0.40, -0.03, 0.20)), Some(&r.q0))
            .unwrap()
            .q;
    let scenario = Scenario::builtin("one-box").unwrap();
    let mut arm =
        Limited::new(SimArm::build(&r.model, &scenario, &SimConfig::default(), &q_other).unwrap());
    arm.configure().unwrap();
    arm.activate().unwrap();
    let clock = arm.inner().sim().clock();
    let (_arm, s) = r.run(
        arm,
        clock,
        &[
            RunnerCommand::Trajectory(checked),
            RunnerCommand::StopWhenIdle,
        ],
        5_000,
    );
    assert_eq!(s.trajectories_started, 0);
    assert_eq!(s.trajectories_rejected, 1);
    assert!(
        s.last_rejection.as_deref().unwrap_or("").contains("starts"),
        "{:?}",
        s.last_rejection
    );
    let drift = (s.final_state.q_rad - q_other).amax();
    assert!(drift < 1e-3, "the arm moved {drift} rad instead of holding");
}

/// Wraps an arm and fails its `write` from the n-th cycle on, as a bus or module fault would.
struct FailingArm<A: Arm> {
    inner: A,
    writes_left: u64,
    halted: bool,
}

impl<A: Arm> Arm for FailingArm<A> {
    type Error = ErrorKind;
    fn info(&self) -> &ArmInfo {
        self.inner.info()
    }
    fn lifecycle(&self) -> Lifecycle {
        self.inner.lifecycle()
    }
    fn configure(&mut self) -> Result<(), ErrorKind> {
        self.inner.configure().map_err(|e| slp_hal::Error::kind(&e))
    }
    fn activate(&mut self) -> Result<(), ErrorKind> {
        self.inner.activate().map_err(|e| slp_hal::Error::kind(&e))
    }
    fn deactivate(&mut self) -> Result<(), ErrorKind> {
        self.inner
            .deactivate()
            .map_err(|e| slp_hal::Error::kind(&e))
    }
    fn halt(&mut self) -> Result<(), ErrorKind> {
        self.halted = true;
        self.inner.halt().map_err(|e| slp_hal::Error::kind(&e))
    }
    fn read(&mut self, state: &mut ArmState) -> Result<(), ErrorKind> {
        self.inner.read(state).map_err(|e| slp_hal::Error::kind(&e))
    }
    fn write(&mut self, command: &ArmCommand) -> Result<(), ErrorKind> {
        if self.writes_left == 0 {
            return Err(ErrorKind::Timeout);
        }
        self.writes_left -= 1;
        self.inner
            .write(command)
            .map_err(|e| slp_hal::Error::kind(&e))
    }
}

#[test]
fn a_fault_mid_motion_halts_the_arm_and_is_reported() {
    let r = rig();
    let t = r.traj(1, &[([0.45, 0.10, 0.20], 3.0)]);
    let c = check_trajectory(&r.ik, &ControllerConfig::default(), t, &r.q0).unwrap();
    let arm = r.arm();
    let clock = arm.inner().sim().clock();
    let failing = FailingArm {
        inner: arm,
        writes_left: 800,
        halted: false,
    };
    let (arm, s) = r.run(
        failing,
        clock,
        &[RunnerCommand::Trajectory(c), RunnerCommand::StopWhenIdle],
        10_000,
    );
    assert_eq!(s.ticks, 800, "the loop stops at the failing cycle");
    assert!(arm.halted, "the arm must be halted");
    assert_eq!(arm.lifecycle(), Lifecycle::Halted);
    let f = s.fault.unwrap();
    assert!(f.contains("timeout") && f.contains("halted"), "{f}");
}

/// Runs a trajectory to `[0.45, 0.10, 0.20]` ending at `end_s` on the simulator with `fault`
/// injected at `at_s`; returns the arm (to look at the simulator afterwards) and the summary.
fn run_faulty(
    r: &Rig,
    fault: ArmFault,
    at_s: f64,
    end_s: f64,
    rc: RunnerConfig,
    watchdog: Watchdog,
) -> (Faulty<Limited<SimArm>>, RunSummary) {
    let t = r.traj(1, &[([0.45, 0.10, 0.20], end_s)]);
    let c = check_trajectory(&r.ik, &ControllerConfig::default(), t, &r.q0).unwrap();
    let arm = r.arm();
    let clock = arm.inner().sim().clock();
    let faulty = Faulty::new(
        arm,
        Some(ScheduledFault {
            fault,
            at_ns: (at_s * 1e9) as u64,
        }),
    );
    let cmds = [RunnerCommand::Trajectory(c), RunnerCommand::StopWhenIdle];
    r.run_with(faulty, clock, &cmds, rc, watchdog)
}

/// A 3 s trajectory, `fault` at 0.8 s, lockstep, the default watchdog.
fn run_with_fault(r: &Rig, fault: ArmFault) -> (Faulty<Limited<SimArm>>, RunSummary) {
    run_faulty(r, fault, 0.8, 3.0, lockstep(10_000), Watchdog::default())
}

/// After a halt the simulated arm must stand still: step the simulator on and measure how far
/// the pusher drifts.
fn drift_after_halt(arm: &mut Faulty<Limited<SimArm>>, r: &Rig) -> f64 {
    let sim = arm.inner_mut().inner_mut();
    let mut st = ArmState::default();
    sim.read(&mut st).unwrap();
    let before = r.ik.kinematics().pusher_position(&st.q_rad);
    for _ in 0..200 {
        // A halted arm refuses commands; physics goes on.
        let _ = sim.write(&ArmCommand::stop());
        sim.sim_mut().step(&JointVec::zeros());
    }
    sim.read(&mut st).unwrap();
    (r.ik.kinematics().pusher_position(&st.q_rad) - before).norm()
}

#[test]
fn a_module_error_mid_motion_halts_the_arm_at_that_tick() {
    let r = rig();
    let (mut arm, s) = run_with_fault(&r, ArmFault::Error(ErrorKind::DeviceFault));
    assert_eq!(s.trajectories_done, 0, "the trajectory must not complete");
    // The fault starts with the read stamped 0.8 s: tick 800 (the first read is stamped 0).
    assert_eq!(s.ticks, 800, "{s:?}");
    assert_eq!(arm.lifecycle(), Lifecycle::Halted);
    let f = s.fault.clone().unwrap();
    assert!(f.contains("device fault") && f.contains("halted"), "{f}");
    let drift = drift_after_halt(&mut arm, &r);
    assert!(drift < 1e-3, "the halted arm drifted {drift} m");
}

#[test]
fn a_stalled_hal_trips_the_watchdog_within_its_stale_limit() {
    let r = rig();
    let (mut arm, s) = run_with_fault(&r, ArmFault::Stall);
    assert!(arm.fault_active());
    // Reads from 0.8 s on repeat the last good state: the watchdog counts 5 stale reads.
    let stale = u64::from(Watchdog::default().stale_ticks);
    assert_eq!(s.ticks, 800 + stale - 1, "{s:?}");
    assert_eq!(arm.lifecycle(), Lifecycle::Halted);
    let f = s.fault.clone().unwrap();
    assert!(
        f.contains("watchdog") && f.contains("did not advance"),
        "{f}"
    );
    assert_eq!(s.trajectories_done, 0);
    let drift = drift_after_halt(&mut arm, &r);
    assert!(drift < 1e-3, "the halted arm drifted {drift} m");
}

#[test]
fn without_the_stale_check_a_stalled_hal_would_keep_the_arm_moving() {
    // The counterfactual that shows the watchdog is what stops the arm: with the check off the
    // loop runs the whole trajectory on a frozen state.
    let r = rig();
    let off = Watchdog {
        stale_ticks: 0,
        ..Watchdog::default()
    };
    let (arm, s) = run_faulty(&r, ArmFault::Stall, 0.8, 1.5, lockstep(1_200), off);
    assert!(s.fault.is_none(), "{s:?}");
    assert_eq!(s.ticks, 1_200);
    assert_ne!(arm.lifecycle(), Lifecycle::Halted);
}

#[test]
fn a_hal_slower_than_its_budget_trips_the_watchdog_with_realtime_pacing() {
    let r = rig();
    // Every read from 0.2 s on takes 3 ms more: three periods, never less (a sleep never ends
    // early), so each of those ticks misses the 1 ms budget whatever the machine does.
    let slow = ArmFault::Slow(std::time::Duration::from_millis(3));
    let (arm, s) = run_faulty(&r, slow, 0.2, 1.0, realtime(5_000), Watchdog::default());
    assert_eq!(arm.lifecycle(), Lifecycle::Halted, "{s:?}");
    assert_eq!(s.trajectories_done, 0);
    let f = s.fault.clone().unwrap();
    assert!(
        f.contains("watchdog") && f.contains("budget of 1000 us"),
        "{f}"
    );
    // Simulated time: it tripped on the third slow tick after 0.2 s, not later.
    let budget = u64::from(Watchdog::default().budget_misses);
    assert!(
        s.ticks >= 200 + budget - 1 && s.ticks <= 200 + budget,
        "{}",
        s.ticks
    );
}

#[test]
fn realtime_pacing_runs_and_reports_period_statistics() {
    let r = rig();
    let t = r.traj(1, &[([0.42, 0.02, 0.20], 0.3)]);
    let c = check_trajectory(&r.ik, &ControllerConfig::default(), t, &r.q0).unwrap();
    let arm = r.arm();
    let clock = arm.inner().sim().clock();
    // Figures are printed, never asserted. The HAL-budget watchdog is off here: on a shared
    // machine a debug-build physics step may exceed 1 ms of wall time, and this test is about
    // pacing (the watchdog has its own test).
    let cmds = [RunnerCommand::Trajectory(c), RunnerCommand::StopWhenIdle];
    let no_budget = Watchdog {
        budget_misses: 0,
        ..Watchdog::default()
    };
    let (_arm, s) = r.run_with(arm, clock, &cmds, realtime(2_000), no_budget);
    assert_eq!(s.trajectories_done, 1, "{s:?}");
    assert!(s.ticks > 300);
    assert!(
        s.period_error.max_us >= s.period_error.p99_us
            && s.period_error.p99_us >= s.period_error.p50_us
    );
    assert!(s.compute.p50_us > 0.0);
    println!(
        "realtime: period error {:?}, compute {:?}, overruns {}",
        s.period_error, s.compute, s.overruns
    );
}

/// Lockstep with `freeze_when_settled`: once the arm has settled after a trajectory, simulated
/// time stands still however long the next command takes, and the loop then runs it.
#[test]
fn lockstep_freezes_when_settled_until_the_next_command() {
    use slp_control::runner::{RunnerEvent, RunnerStatus};
    let r = rig();
    let cfg = ControllerConfig::default();
    let t1 = r.traj(1, &[([0.42, 0.02, 0.20], 0.4)]);
    let c1 = check_trajectory(&r.ik, &cfg, t1, &r.q0).unwrap();
    let arm = r.arm();
    let clock = arm.inner().sim().clock();
    let controller = Controller::new(r.ik.clone(), cfg, &r.q0);
    let rc = RunnerConfig {
        pacing: Pacing::Lockstep,
        period_ns: 1_000_000,
        status_every: 1,
        max_ticks: 100_000,
        settle_ticks: 150,
    };
    let (tx, rx) = crossbeam_channel::bounded(4);
    let (stx, srx) = crossbeam_channel::bounded::<RunnerStatus>(100_000);
    tx.try_send(RunnerCommand::Trajectory(c1)).unwrap();
    let handle = Runner::new(arm, clock, controller, rc)
        .freeze_when_settled(true)
        .spawn(rx, stx)
        .unwrap();
    // Wait for the settle after trajectory 1.
    let settled = loop {
        let s = srx
            .recv_timeout(std::time::Duration::from_secs(30))
            .unwrap();
        if let Some(RunnerEvent::Settled { seq }) = s.event {
            break (seq, s.tick, s.state);
        }
    };
    assert_eq!(settled.0, 1, "settled after trajectory 1");
    // While frozen, nothing ticks, whatever the wall clock does.
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut later = Vec::new();
    while let Ok(s) = srx.try_recv() {
        later.push(s.tick);
    }
    assert!(
        later.iter().all(|&t| t <= settled.1),
        "ticks after the settle while frozen: {later:?}"
    );
    // The next command wakes it: a second move from where the arm settled, then the stop.
    let q = settled.2.q_rad;
    let p = r.ik.kinematics().pusher_position(&q);
    let w = |x: f64, t: f64| CartesianWaypoint {
        x_m: x,
        y_m: p.y,
        z_m: p.z,
        yaw_rad: r.yaw,
        t_s: t,
    };
    let t2 = Trajectory::new(2, &[w(p.x, 0.0), w(p.x + 0.02, 0.4)]).unwrap();
    let c2 = check_trajectory(&r.ik, &cfg, t2, &q).unwrap();
    tx.try_send(RunnerCommand::Trajectory(c2)).unwrap();
    tx.try_send(RunnerCommand::StopWhenIdle).unwrap();
    let (arm, s) = handle.join().unwrap().unwrap();
    assert_eq!(s.trajectories_done, 2, "{s:?}");
    // Simulated time = ticks: the 300 ms of waiting cost none of it.
    let sim_s = arm.inner().sim().time_ns() as f64 * 1e-9;
    assert!(
        (sim_s - s.ticks as f64 * 1e-3).abs() < 2e-3,
        "sim time {sim_s} s for {} ticks",
        s.ticks
    );
    let mut settles = 0;
    while let Ok(st) = srx.try_recv() {
        if let Some(RunnerEvent::Settled { seq }) = st.event {
            assert_eq!(seq, 2);
            settles += 1;
        }
    }
    assert_eq!(settles, 1, "one settle after trajectory 2, before the stop");
}
