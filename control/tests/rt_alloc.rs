//! Real-time discipline: the control `step()` and a whole loop iteration of the runner (lockstep,
//! and real-time pacing on a mock wall clock) allocate nothing. A counting global allocator counts
//! allocations made by the calling thread while armed.
#![allow(clippy::unwrap_used)]

use slp_control::controller::{ControllerConfig, StepInput, StepOutput, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, RunSummary, Runner, RunnerCommand, RunnerConfig, WallClock};
use slp_control::{Controller, RobotModel, Trajectory};
use slp_hal::{
    Arm, ArmCommand, ArmInfo, ArmState, CartesianWaypoint, Clock, CommandModes, ErrorKind,
    JointVec, Lifecycle, SimClock,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

use slp_hal::alloc_count::{CountingAlloc, arm, count};

fn setup() -> (IkSolver, JointVec, Trajectory) {
    let model = RobotModel::lwa3().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let start = nalgebra::Vector3::new(0.40, 0.05, 0.15);
    let q0 = ik
        .solve_global(
            &IkTarget {
                position_m: start,
                yaw_rad: None,
            },
            None,
        )
        .unwrap()
        .q;
    let p0 = ik.kinematics().pusher_position(&q0);
    let yaw = ik.kinematics().tool_yaw_rad(&q0);
    let w = |x: f64, y: f64, z: f64, t: f64| CartesianWaypoint {
        x_m: x,
        y_m: y,
        z_m: z,
        yaw_rad: yaw,
        t_s: t,
    };
    let traj = Trajectory::new(
        7,
        &[
            w(p0.x, p0.y, p0.z, 0.0),
            w(0.45, 0.05, 0.15, 1.0),
            w(0.45, 0.05, 0.025, 2.0),
            w(0.50, 0.08, 0.025, 3.5),
            w(0.50, 0.08, 0.15, 4.5),
        ],
    )
    .unwrap();
    (ik, q0, traj)
}

#[test]
fn controller_step_allocates_nothing() {
    let (ik, q0, traj) = setup();
    let cfg = ControllerConfig::default();
    let checked = check_trajectory(&ik, &cfg, traj, &q0).unwrap();
    let mut ctl = Controller::new(ik, cfg, &q0);
    let mut input = StepInput::default();
    input.state.q_rad = q0;
    let mut out = StepOutput::default();
    let dt = 0.001;
    let mut done = false;
    arm(true);
    // The counter works: one allocation and one free are seen.
    let probe = count();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(8)));
    assert_eq!(
        count() - probe,
        2,
        "the counting allocator must see this thread's allocations"
    );
    let before = count();
    ctl.start(&checked, 0, &input.state).unwrap();
    for k in 0..6000u64 {
        input.now_ns = k * 1_000_000;
        ctl.step(&input, &mut out);
        done |= matches!(
            out.event,
            Some(slp_control::controller::StepEvent::Done { .. })
        );
        // An ideal velocity servo.
        input.state.qd_rad_s = out.command.qd_rad_s;
        input.state.q_rad += out.command.qd_rad_s * dt;
    }
    let allocations = count() - before;
    arm(false);
    assert!(done, "the trajectory should finish within 6 s");
    assert_eq!(
        allocations, 0,
        "Controller::start/step allocated {allocations} times"
    );
}

/// An ideal velocity-servoed arm that notes the allocation count at every write, so the test
/// sees what one whole loop iteration (read, commands, step, write, statistics, status, pacing)
/// allocated.
struct IdealArm {
    info: ArmInfo,
    clock: SimClock,
    state: ArmState,
    lifecycle: Lifecycle,
    marks: Vec<u64>,
}

impl Arm for IdealArm {
    type Error = ErrorKind;
    fn info(&self) -> &ArmInfo {
        &self.info
    }
    fn lifecycle(&self) -> Lifecycle {
        self.lifecycle
    }
    fn configure(&mut self) -> Result<(), ErrorKind> {
        self.lifecycle = Lifecycle::Inactive;
        Ok(())
    }
    fn activate(&mut self) -> Result<(), ErrorKind> {
        self.lifecycle = Lifecycle::Active;
        // Reserve so that recording a mark never allocates inside the loop.
        self.marks.reserve(20_000);
        Ok(())
    }
    fn deactivate(&mut self) -> Result<(), ErrorKind> {
        self.lifecycle = Lifecycle::Inactive;
        Ok(())
    }
    fn halt(&mut self) -> Result<(), ErrorKind> {
        self.lifecycle = Lifecycle::Halted;
        Ok(())
    }
    fn read(&mut self, state: &mut ArmState) -> Result<(), ErrorKind> {
        *state = self.state;
        Ok(())
    }
    fn write(&mut self, cmd: &ArmCommand) -> Result<(), ErrorKind> {
        arm(true);
        self.marks.push(count());
        let dt = 1.0 / self.info.control_rate_hz;
        self.state.qd_rad_s = cmd.qd_rad_s;
        self.state.q_rad += cmd.qd_rad_s * dt;
        self.clock.advance_ns(1_000_000);
        self.state.stamp_ns = self.clock.now_ns();
        Ok(())
    }
}

/// A runner over an [`IdealArm`] that will run one trajectory, then stop when idle.
fn ideal_runner(
    pacing: Pacing,
) -> (
    Runner<IdealArm, SimClock>,
    crossbeam_channel::Receiver<RunnerCommand>,
) {
    let (ik, q0, traj) = setup();
    let cfg = ControllerConfig::default();
    let checked = check_trajectory(&ik, &cfg, traj, &q0).unwrap();
    let model = RobotModel::lwa3().unwrap();
    let clock = SimClock::new();
    let mut arm_ = IdealArm {
        info: ArmInfo {
            joint_names: model.joint_names(),
            limits: model.limits,
            command_modes: CommandModes {
                velocity: true,
                position: false,
            },
            control_rate_hz: 1000.0,
            acceleration_max_rad_s2: None,
        },
        clock: clock.clone(),
        state: ArmState {
            q_rad: q0,
            ..ArmState::default()
        },
        lifecycle: Lifecycle::Unconfigured,
        marks: Vec::new(),
    };
    arm_.configure().unwrap();
    arm_.activate().unwrap();
    let controller = Controller::new(ik, cfg, &q0);
    let rc = RunnerConfig {
        pacing,
        period_ns: 1_000_000,
        status_every: 10,
        max_ticks: 15_000,
        settle_ticks: 200,
    };
    let (tx, rx) = crossbeam_channel::bounded(4);
    tx.try_send(RunnerCommand::Trajectory(checked)).unwrap();
    tx.try_send(RunnerCommand::StopWhenIdle).unwrap();
    (Runner::new(arm_, clock, controller, rc), rx)
}

/// The allocations between consecutive writes, over a whole run.
fn assert_no_iteration_allocated(summary: &RunSummary, arm_back: &IdealArm) {
    assert_eq!(summary.trajectories_done, 1, "{summary:?}");
    assert!(
        summary.statuses_dropped > 0,
        "the test should exercise a full status queue"
    );
    let marks = &arm_back.marks;
    assert!(marks.len() > 4000, "{} ticks", marks.len());
    let per_tick: Vec<u64> = marks.windows(2).map(|w| w[1] - w[0]).collect();
    let worst = per_tick.iter().copied().max().unwrap_or(0);
    assert_eq!(worst, 0, "a loop iteration allocated {worst} times");
}

#[test]
fn a_whole_runner_iteration_allocates_nothing() {
    let (runner, mut rx) = ideal_runner(Pacing::Lockstep);
    let (mut stx, srx) = crossbeam_channel::bounded(64);
    // Run on this thread: the status queue fills up and statuses are dropped, which must not
    // allocate either.
    let (arm_back, summary) = runner.run(&mut rx, &mut stx).unwrap();
    arm(false);
    drop(srx);
    assert_no_iteration_allocated(&summary, &arm_back);
}

/// A wall clock that jumps to each deadline it is asked to wait for, so real-time pacing runs
/// at once.
#[derive(Debug, Clone, Default)]
struct JumpingWall {
    now: Arc<AtomicU64>,
}

impl Clock for JumpingWall {
    fn now_ns(&self) -> u64 {
        self.now.load(Ordering::SeqCst)
    }
}

impl WallClock for JumpingWall {
    fn sleep_until_ns(&self, deadline_ns: u64, _spin_ns: u64) {
        self.now.fetch_max(deadline_ns, Ordering::SeqCst);
    }
}

#[test]
fn a_whole_realtime_runner_iteration_allocates_nothing() {
    // Real-time pacing puts the pacer and the watchdog's HAL timing on the counted path.
    let pacing = Pacing::Realtime {
        spin_ns: 0,
        rt: RtRequest::none(),
    };
    let (runner, mut rx) = ideal_runner(pacing);
    let (mut stx, srx) = crossbeam_channel::bounded(64);
    let wall = JumpingWall::default();
    let (arm_back, summary) = runner
        .with_wall_clock(wall.clone())
        .run(&mut rx, &mut stx)
        .unwrap();
    arm(false);
    drop(srx);
    assert_no_iteration_allocated(&summary, &arm_back);
    assert_eq!(summary.overruns, 0);
    // One wait per tick but the last, which stopped the loop.
    assert_eq!(wall.now_ns(), (summary.ticks - 1) * 1_000_000);
}
