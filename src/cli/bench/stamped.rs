//! A HAL wrapper that stamps the control thread's arm calls with the wall clock, and the
//! simulator's arm wrapped in it: what `slp bench loop` and `slp bench e2e` measure with.

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};

use slp_control::RobotModel;
use slp_control::ik::IkSolver;
use slp_hal::{Arm, ArmCommand, ArmInfo, ArmState, JointVec, Lifecycle, Limited, MonotonicClock};

use super::error::{BenchError, setup_err};
use crate::runtime::config::StackConfig;

/// Wall-clock stamps of the control thread's HAL calls, one slot per tick (a ring).
///
/// # Real-time
/// Written by [`StampedArm`] on the control thread with relaxed and release stores only.
#[derive(Debug)]
pub struct Stamps {
    read_ns: Box<[AtomicU64]>,
    write_ns: Box<[AtomicU64]>,
    tag: Box<[AtomicU64]>,
    writes: AtomicU64,
    policy: AtomicI64,
    priority: AtomicI64,
}

impl Stamps {
    /// A ring of `len` ticks (at least 2).
    #[must_use]
    pub fn new(len: usize) -> Arc<Self> {
        let len = len.max(2);
        let zeros = || (0..len).map(|_| AtomicU64::new(0)).collect::<Box<[_]>>();
        Arc::new(Self {
            read_ns: zeros(),
            write_ns: zeros(),
            tag: zeros(),
            writes: AtomicU64::new(0),
            policy: AtomicI64::new(-1),
            priority: AtomicI64::new(-1),
        })
    }

    fn slot(&self, tick: u64) -> usize {
        (tick % self.tag.len() as u64) as usize
    }

    /// `(read, write)` wall-clock stamps of tick `tick` (1-based, as in `RunnerStatus::tick`),
    /// ns: the start of its HAL read and the end of its HAL write. None when the ring no longer
    /// (or not yet) holds it.
    #[must_use]
    pub fn tick(&self, tick: u64) -> Option<(u64, u64)> {
        let i = self.slot(tick);
        if self.tag[i].load(Ordering::Acquire) != tick {
            return None;
        }
        let r = self.read_ns[i].load(Ordering::Relaxed);
        let w = self.write_ns[i].load(Ordering::Relaxed);
        (self.tag[i].load(Ordering::Acquire) == tick).then_some((r, w))
    }

    /// Writes so far (= ticks).
    #[must_use]
    pub fn writes(&self) -> u64 {
        self.writes.load(Ordering::Acquire)
    }

    /// The control thread's scheduling policy and priority as read on its first write.
    #[must_use]
    pub fn sched(&self) -> String {
        let p = self.policy.load(Ordering::Relaxed);
        let name = match i32::try_from(p) {
            Ok(libc::SCHED_OTHER) => "SCHED_OTHER".to_owned(),
            Ok(libc::SCHED_FIFO) => "SCHED_FIFO".to_owned(),
            Ok(libc::SCHED_RR) => "SCHED_RR".to_owned(),
            Ok(libc::SCHED_BATCH) => "SCHED_BATCH".to_owned(),
            Ok(libc::SCHED_IDLE) => "SCHED_IDLE".to_owned(),
            _ if p < 0 => "unknown".to_owned(),
            _ => format!("policy {p}"),
        };
        format!("{name} priority {}", self.priority.load(Ordering::Relaxed))
    }
}

/// An [`Arm`] that stamps every state it reads with `CLOCK_MONOTONIC` (at the start of the
/// read, as a driver stamps its bus sample) and records the wall clock of every read and write
/// in [`Stamps`].
///
/// # Real-time
/// `read` and `write` add two clock reads and a few atomic stores; the first `write` also asks
/// the OS for the thread's scheduling policy (two system calls, once).
pub struct StampedArm<A: Arm> {
    inner: A,
    stamps: Arc<Stamps>,
    writes: u64,
}

impl<A: Arm> StampedArm<A> {
    /// Wraps `inner`, recording into `stamps`.
    pub fn new(inner: A, stamps: Arc<Stamps>) -> Self {
        Self {
            inner,
            stamps,
            writes: 0,
        }
    }

    /// The wrapped arm.
    pub fn into_inner(self) -> A {
        self.inner
    }
}

impl<A: Arm> Arm for StampedArm<A> {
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
        let t = MonotonicClock::read_ns();
        self.inner.read(state)?;
        state.stamp_ns = t;
        // The read of the tick that the next write ends.
        let i = self.stamps.slot(self.writes + 1);
        self.stamps.read_ns[i].store(t, Ordering::Relaxed);
        Ok(())
    }

    fn write(&mut self, command: &ArmCommand) -> Result<(), Self::Error> {
        let r = self.inner.write(command);
        let t = MonotonicClock::read_ns();
        self.writes += 1;
        if self.writes == 1 {
            // SAFETY: plain queries of the calling thread's scheduling; `param` is written by
            // the OS.
            unsafe {
                let policy = libc::sched_getscheduler(0);
                let mut param: libc::sched_param = std::mem::zeroed();
                libc::sched_getparam(0, &raw mut param);
                self.stamps
                    .policy
                    .store(i64::from(policy), Ordering::Relaxed);
                self.stamps
                    .priority
                    .store(i64::from(param.sched_priority), Ordering::Relaxed);
            }
        }
        let i = self.stamps.slot(self.writes);
        self.stamps.write_ns[i].store(t, Ordering::Relaxed);
        self.stamps.tag[i].store(self.writes, Ordering::Release);
        self.stamps.writes.store(self.writes, Ordering::Release);
        r
    }
}

/// The model, IK and start configuration of `slp track` for `scenario`.
pub(super) fn arm_setup(
    scenario: &slp_sim::scenario::Scenario,
) -> Result<(RobotModel, IkSolver, JointVec), BenchError> {
    let robot = crate::runtime::rig::Robot::for_scenario(scenario, &StackConfig::default(), None)
        .map_err(|e| setup_err(&e))?;
    Ok((robot.model, robot.ik, robot.q_home))
}

/// The stamped simulator arm, its clock, the IK and the start configuration.
pub type StampedSim = (
    StampedArm<Limited<slp_sim::SimArm>>,
    slp_hal::SimClock,
    IkSolver,
    JointVec,
);

/// The simulator's arm of `scenario` at the start of `slp track`, stamped, configured and
/// active; with its clock, IK and period.
///
/// # Errors
/// [`BenchError::Setup`].
pub fn stamped_sim_arm(
    scenario: &slp_sim::scenario::Scenario,
    stamps: Arc<Stamps>,
) -> Result<StampedSim, BenchError> {
    let (model, ik, q_home) = arm_setup(scenario)?;
    let sim = slp_sim::Sim::new(&model, scenario, &slp_sim::SimConfig::default(), &q_home)
        .map_err(|e| setup_err(&e))?;
    let clock = sim.clock();
    let mut arm = StampedArm::new(Limited::new(slp_sim::SimArm::new(sim)), stamps);
    arm.configure().map_err(|e| setup_err(&e))?;
    arm.activate().map_err(|e| setup_err(&e))?;
    Ok((arm, clock, ik, q_home))
}
