//! Real-time discipline on the arm that runs on hardware: a whole loop iteration of the runner
//! (read, commands, the controller's step, write, statistics, statuses, pacing) with the LWA3
//! driver as its arm, behind the joint limits as the rig puts it (`Limited<Lwa3<_>>`), allocates
//! nothing. The emulated modules answer on the in-process emulated bus in lockstep on the
//! runner's simulated clock, on the loop's thread, so the count covers them too; lockstep
//! pacing, and real-time pacing on a mock wall clock.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use slp_control::controller::{ControllerConfig, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, RunSummary, Runner, RunnerCommand, RunnerConfig, WallClock};
use slp_control::{Controller, RobotModel, Trajectory};
use slp_hal::alloc_count::{CountingAlloc, arm, count};
use slp_hal::lwa3::{EmulatedBus, Lwa3, Lwa3Config, emulated_lwa3};
use slp_hal::{
    Arm, ArmCommand, ArmInfo, ArmState, CartesianWaypoint, Clock, JointVec, Lifecycle, Limited,
    SimClock,
};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

const RATE_HZ: f64 = 250.0;

/// The arm under test, noting this thread's allocation count at every write (counting armed
/// from the first), so the test sees what each whole loop iteration allocated.
struct Marking<A: Arm> {
    inner: A,
    marks: Vec<u64>,
}

impl<A: Arm> Arm for Marking<A> {
    type Error = A::Error;
    fn info(&self) -> &ArmInfo {
        self.inner.info()
    }
    fn lifecycle(&self) -> Lifecycle {
        self.inner.lifecycle()
    }
    fn configure(&mut self) -> Result<(), Self::Error> {
        self.inner.configure()
    }
    fn activate(&mut self) -> Result<(), Self::Error> {
        self.inner.activate()
    }
    fn deactivate(&mut self) -> Result<(), Self::Error> {
        self.inner.deactivate()
    }
    fn halt(&mut self) -> Result<(), Self::Error> {
        self.inner.halt()
    }
    fn read(&mut self, state: &mut ArmState) -> Result<(), Self::Error> {
        self.inner.read(state)
    }
    fn write(&mut self, cmd: &ArmCommand) -> Result<(), Self::Error> {
        arm(true);
        // Reserved at construction: recording a mark never allocates.
        self.marks.push(count());
        self.inner.write(cmd)
    }
}

type Lwa3Arm = Marking<Limited<Lwa3<EmulatedBus<SimClock>>>>;

/// A push-like trajectory from an IK start pose, checked for the controller.
fn trajectory(ik: &IkSolver, q0: &JointVec) -> Trajectory {
    let p0 = ik.kinematics().pusher_position(q0);
    let yaw = ik.kinematics().tool_yaw_rad(q0);
    let w = |x: f64, y: f64, z: f64, t: f64| CartesianWaypoint {
        x_m: x,
        y_m: y,
        z_m: z,
        yaw_rad: yaw,
        t_s: t,
    };
    Trajectory::new(
        7,
        &[
            w(p0.x, p0.y, p0.z, 0.0),
            w(0.45, 0.05, 0.15, 1.0),
            w(0.45, 0.05, 0.025, 2.0),
            w(0.50, 0.08, 0.025, 3.5),
            w(0.50, 0.08, 0.15, 4.5),
        ],
    )
    .unwrap()
}

/// A runner over the emulated LWA3 that will run one trajectory, then stop when idle.
fn lwa3_runner(
    pacing: Pacing,
) -> (
    Runner<Lwa3Arm, SimClock>,
    crossbeam_channel::Receiver<RunnerCommand>,
) {
    let model = RobotModel::lwa3().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let q0 = ik
        .solve_global(
            &IkTarget {
                position_m: nalgebra::Vector3::new(0.40, 0.05, 0.15),
                yaw_rad: None,
            },
            None,
        )
        .unwrap()
        .q;
    let cfg = ControllerConfig::default();
    let checked = check_trajectory(&ik, &cfg, trajectory(&ik, &q0), &q0).unwrap();
    let clock = SimClock::new();
    let mut lwa3_cfg = Lwa3Config::new(model.joint_names(), model.limits);
    lwa3_cfg.control_rate_hz = RATE_HZ;
    let lwa3 = emulated_lwa3(lwa3_cfg, &q0, clock.clone()).unwrap();
    let mut arm_ = Marking {
        inner: Limited::new(lwa3),
        marks: Vec::with_capacity(20_000),
    };
    arm_.configure().unwrap();
    arm_.activate().unwrap();
    let period_ns = arm_.info().period_ns();
    let controller = Controller::new(ik, cfg, &q0);
    let rc = RunnerConfig {
        pacing,
        period_ns,
        status_every: 10,
        max_ticks: 5_000,
        settle_ticks: 100,
    };
    let (tx, rx) = crossbeam_channel::bounded(4);
    tx.try_send(RunnerCommand::Trajectory(checked)).unwrap();
    tx.try_send(RunnerCommand::StopWhenIdle).unwrap();
    (Runner::new(arm_, clock, controller, rc), rx)
}

/// The allocations between consecutive writes, over a whole run on the driver.
fn assert_no_iteration_allocated(summary: &RunSummary, arm_back: &Lwa3Arm) {
    assert_eq!(summary.trajectories_done, 1, "{summary:?}");
    assert!(summary.fault.is_none(), "{summary:?}");
    assert!(
        summary.statuses_dropped > 0,
        "the test should exercise a full status queue"
    );
    let marks = &arm_back.marks;
    // 4.5 s of trajectory at 250 Hz, then the settling.
    assert!(marks.len() > 1_100, "{} ticks", marks.len());
    // Every write is a driver cycle, and the orderly stop at the end runs at least one more.
    let cycles = arm_back.inner.inner().cycles();
    assert!(
        cycles > marks.len() as u64,
        "{cycles} cycles, {} writes",
        marks.len()
    );
    let per_tick: Vec<u64> = marks.windows(2).map(|w| w[1] - w[0]).collect();
    let worst = per_tick.iter().copied().max().unwrap_or(0);
    assert_eq!(
        worst, 0,
        "a loop iteration on the LWA3 allocated {worst} times"
    );
}

#[test]
fn the_counter_sees_this_threads_allocations() {
    arm(true);
    let before = count();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(8)));
    let seen = count() - before;
    arm(false);
    assert_eq!(seen, 2, "one allocation and one free");
}

#[test]
fn a_whole_runner_iteration_on_the_lwa3_allocates_nothing() {
    let (runner, mut rx) = lwa3_runner(Pacing::Lockstep);
    let (mut stx, srx) = crossbeam_channel::bounded(64);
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
fn a_whole_realtime_runner_iteration_on_the_lwa3_allocates_nothing() {
    let pacing = Pacing::Realtime {
        spin_ns: 0,
        rt: RtRequest::none(),
    };
    let (runner, mut rx) = lwa3_runner(pacing);
    let (mut stx, srx) = crossbeam_channel::bounded(64);
    let (arm_back, summary) = runner
        .with_wall_clock(JumpingWall::default())
        .run(&mut rx, &mut stx)
        .unwrap();
    arm(false);
    drop(srx);
    assert_no_iteration_allocated(&summary, &arm_back);
    assert_eq!(summary.overruns, 0);
}
