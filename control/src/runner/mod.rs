//! The fixed-rate runner: owns the control thread, reads the arm, runs the [`Controller`], writes
//! the arm, keeps statistics, and halts the arm on any fault.
//!
//! Two pacings:
//! - [`Pacing::Lockstep`]: no sleeping; each tick is one `read`/`write` cycle and, with the
//!   simulator, one physics step. Time comes from the injected clock (the simulator's), so a run
//!   is faster than real time and repeats bit for bit.
//! - [`Pacing::Realtime`]: absolute deadlines on the wall clock (`CLOCK_MONOTONIC`, or the
//!   [`WallClock`] given to [`Runner::with_wall_clock`]), a sleep to shortly before each
//!   deadline, then a spin; overruns are counted. The thread asks for SCHED_FIFO, locked memory
//!   and a pinned core and reports what it got.
//!
//! The loop's parts: `pacer` (the deadlines), `watchdog` ([`Watchdog`]: stale joint state, and
//! with real-time pacing a HAL over its time budget) and `stats` (period error, compute time,
//! overruns), each fed by the wall clock and tested on a mock one.
//!
//! Commands arrive through a [`CommandSource`] polled once per tick (a bounded crossbeam channel
//! polled with `try_recv`, lock-free for the array flavour when no sender is blocked, or the
//! application's iceoryx2 subscribers), and statuses leave through a [`StatusSink`], dropped and
//! counted when the consumer is slow. The loop never waits on another thread.

mod pacer;
mod stats;
mod watchdog;

use core::ops::ControlFlow;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use serde::Serialize;
use slp_hal::{Arm, ArmState, Clock, Error, ErrorKind, Lifecycle, MonotonicClock, TimestampNs};

pub use pacer::WallClock;
pub use stats::Percentiles;
pub use watchdog::Watchdog;

use crate::controller::{
    CheckedTrajectory, Controller, RejectReason, StepEvent, StepInput, StepOutput,
};
use crate::rt::{RtReport, RtRequest, configure_current_thread};
use pacer::Pacer;
use stats::LoopStats;
use watchdog::{WatchdogMonitor, WatchdogTrip};

/// How often a frozen lockstep loop looks for a command, ns of wall time.
const FREEZE_POLL_NS: u64 = 200_000;

/// How the loop is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// One tick per call, no sleeping; time from the injected (simulated) clock.
    Lockstep,
    /// Wall-clock deadlines.
    Realtime {
        /// Sleep until this long before each deadline, then spin, ns (200 us is a good start).
        spin_ns: u64,
        /// OS real-time settings to request.
        rt: RtRequest,
    },
}

/// Runner settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunnerConfig {
    /// Pacing.
    pub pacing: Pacing,
    /// Loop period, ns; normally the arm's `info().period_ns()`.
    pub period_ns: TimestampNs,
    /// Publish a status every this many ticks (events are always published).
    pub status_every: u64,
    /// Stop after this many ticks, whatever happens (a safety net for tests and tools).
    pub max_ticks: u64,
    /// With [`RunnerCommand::StopWhenIdle`]: ticks to keep holding after the last trajectory
    /// before stopping, so the arm settles.
    pub settle_ticks: u64,
}

/// Where the control thread takes its commands from: polled once per tick, never waited on.
///
/// # Real-time
/// `poll` must not block, allocate or lock. Implemented for a crossbeam [`Receiver`] here and for
/// iceoryx2 subscribers in the application.
pub trait CommandSource: Send {
    /// The next pending command, if any.
    fn poll(&mut self) -> Option<RunnerCommand>;
}

/// Where the control thread publishes its status: never waits for a consumer.
///
/// # Real-time
/// `publish` must not block, allocate or lock.
pub trait StatusSink: Send {
    /// Offers one status; returns false when it was dropped (no room, or nobody listening with
    /// room to spare).
    fn publish(&mut self, status: &RunnerStatus) -> bool;
}

impl CommandSource for Receiver<RunnerCommand> {
    fn poll(&mut self) -> Option<RunnerCommand> {
        self.try_recv().ok()
    }
}

impl StatusSink for Sender<RunnerStatus> {
    fn publish(&mut self, status: &RunnerStatus) -> bool {
        // A disconnected consumer is not a drop worth counting: nobody is listening.
        !matches!(self.try_send(*status), Err(TrySendError::Full(_)))
    }
}

/// A command to the control thread.
// A trajectory is carried by value on purpose: boxing it would make the control thread free heap
// memory when it drops the command.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunnerCommand {
    /// Start this trajectory now (replacing any active one).
    Trajectory(CheckedTrajectory),
    /// Stop the loop at once (the arm is deactivated).
    Stop,
    /// Stop once no trajectory is active and the arm has settled.
    StopWhenIdle,
}

/// Something the control thread reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunnerEvent {
    /// A trajectory started.
    Started {
        /// Its sequence number.
        seq: u64,
    },
    /// A trajectory finished; the arm holds at its end.
    Done {
        /// Its sequence number.
        seq: u64,
    },
    /// A trajectory was refused at its start, or stopped while running.
    Rejected {
        /// Its sequence number.
        seq: u64,
        /// Why.
        reason: RejectReason,
    },
    /// The controller has been idle (holding) for `settle_ticks` ticks since the last
    /// trajectory ended: the arm has settled, and the world it pushed has had that long to come
    /// to rest. Reported once per idle spell.
    Settled {
        /// The last trajectory done before it (0: none yet).
        seq: u64,
    },
    /// The arm failed; it was halted and the loop stopped.
    Fault {
        /// What failed.
        kind: ErrorKind,
    },
}

/// The control thread's status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunnerStatus {
    /// Tick count.
    pub tick: u64,
    /// The measured state.
    pub state: ArmState,
    /// The controller's output of this tick.
    pub output: StepOutput,
    /// Deadline overruns so far.
    pub overruns: u64,
    /// The event of this tick, if any.
    pub event: Option<RunnerEvent>,
}

/// What a run did. Everything here comes from the injected clock except `compute` and, in
/// realtime pacing, `period_error`, which are wall-clock measurements.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Time on the injected clock from the first to the last tick, s.
    pub clock_elapsed_s: f64,
    /// Ticks per second of the injected clock.
    pub loop_rate_hz: f64,
    /// Ticks that ended past their deadline (realtime pacing only).
    pub overruns: u64,
    /// |actual period - nominal period|, us: by the wall clock in realtime pacing, by the
    /// injected clock in lockstep.
    pub period_error: Percentiles,
    /// Wall-clock time of read + step + write per tick, us.
    pub compute: Percentiles,
    /// The tick with the longest compute time (0-based), to correlate spikes with events.
    pub compute_max_tick: u64,
    /// What the OS granted the thread.
    pub rt: RtReport,
    /// Largest distance between the Cartesian reference and the pusher from the measured joints
    /// while a trajectory was active, m.
    pub max_tracking_error_m: f64,
    /// The trajectory that had it (its sequence number).
    pub max_tracking_error_seq: Option<u64>,
    /// Lowest pusher centre height from the measured joints over the run, m.
    pub min_pusher_height_m: f64,
    /// Trajectories started.
    pub trajectories_started: u64,
    /// Trajectories finished.
    pub trajectories_done: u64,
    /// Trajectories refused or aborted.
    pub trajectories_rejected: u64,
    /// The last refusal, as text.
    pub last_rejection: Option<String>,
    /// Commands the PD loop had to clamp to the velocity limits.
    pub clamped_ticks: u64,
    /// Statuses dropped because the consumer was slow.
    pub statuses_dropped: u64,
    /// A hardware fault that stopped the run, if any.
    pub fault: Option<String>,
    /// The last measured state.
    #[serde(skip)]
    pub final_state: ArmState,
}

impl RunSummary {
    /// The summary before the first tick: nothing counted, the lowest pusher height not seen.
    #[must_use]
    pub(crate) fn before_the_first_tick(rt: crate::rt::RtReport) -> Self {
        Self {
            ticks: 0,
            clock_elapsed_s: 0.0,
            loop_rate_hz: 0.0,
            overruns: 0,
            period_error: Percentiles::default(),
            compute: Percentiles::default(),
            compute_max_tick: 0,
            rt,
            max_tracking_error_m: 0.0,
            max_tracking_error_seq: None,
            min_pusher_height_m: f64::INFINITY,
            trajectories_started: 0,
            trajectories_done: 0,
            trajectories_rejected: 0,
            last_rejection: None,
            clamped_ticks: 0,
            statuses_dropped: 0,
            fault: None,
            final_state: ArmState::default(),
        }
    }
}

/// What a finished run gives back: the arm and the summary.
pub type RunResult<A> = Result<(A, RunSummary), RunError>;

/// The fixed-rate control loop over any [`Arm`] and [`Clock`], paced and timed by a
/// [`WallClock`] (`CLOCK_MONOTONIC` unless [`Runner::with_wall_clock`] says otherwise).
pub struct Runner<A: Arm, K: Clock, W: WallClock = MonotonicClock> {
    arm: A,
    clock: K,
    wall: W,
    controller: Controller,
    cfg: RunnerConfig,
    freeze_when_settled: bool,
    watchdog: Watchdog,
}

/// Why a run could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The arm was not active.
    #[error("the arm must be active to run the control loop, it is {lifecycle:?}")]
    NotActive {
        /// Its state.
        lifecycle: Lifecycle,
    },
    /// The first read failed.
    #[error("first read of the arm failed: {message}")]
    FirstRead {
        /// The arm's error.
        message: String,
    },
    /// The configured control period is zero: no deadline can follow another.
    #[error("the control period must be positive, not {period_ns} ns")]
    BadPeriod {
        /// The period configured, ns.
        period_ns: u64,
    },
    /// The thread could not be spawned or panicked.
    #[error("control thread: {message}")]
    Thread {
        /// What happened.
        message: String,
    },
}

/// Why the loop ended.
#[derive(Debug, Clone, Copy)]
enum Exit {
    /// The tick budget, a stop command, or idle after [`RunnerCommand::StopWhenIdle`]: the arm
    /// is deactivated.
    Done,
    /// The arm failed or the watchdog tripped (`trip`): the arm is halted.
    Fault {
        kind: ErrorKind,
        trip: Option<WatchdogTrip>,
    },
}

impl Exit {
    fn arm(kind: ErrorKind) -> Self {
        Self::Fault { kind, trip: None }
    }

    fn watchdog(trip: WatchdogTrip) -> Self {
        Self::Fault {
            kind: ErrorKind::Timeout,
            trip: Some(trip),
        }
    }
}

/// What the loop carries from one tick to the next. Built before the loop, so a tick allocates
/// nothing.
struct LoopState {
    /// The last measured state.
    state: ArmState,
    input: StepInput,
    out: StepOutput,
    summary: RunSummary,
    stats: LoopStats,
    watchdog: WatchdogMonitor,
    /// With real-time pacing.
    pacer: Option<Pacer>,
    /// A command that ended a lockstep freeze, handled at the next tick.
    pending: Option<RunnerCommand>,
    stop_when_idle: bool,
    /// Ticks the controller has been idle in a row.
    idle_ticks: u64,
    /// The current idle spell's `Settled` has been reported.
    settled_reported: bool,
    last_done_seq: u64,
    last_rejection: Option<RejectReason>,
    /// Freeze simulated time once settled (lockstep with `freeze_when_settled`).
    freeze: bool,
}

impl<A: Arm + 'static, K: Clock + 'static> Runner<A, K> {
    /// A runner over an active `arm`, paced (with real-time pacing) and timed by
    /// [`MonotonicClock`].
    pub fn new(arm: A, clock: K, controller: Controller, cfg: RunnerConfig) -> Self {
        Self {
            arm,
            clock,
            wall: MonotonicClock,
            controller,
            cfg,
            freeze_when_settled: false,
            watchdog: Watchdog::default(),
        }
    }
}

impl<A: Arm + 'static, K: Clock + 'static, W: WallClock + 'static> Runner<A, K, W> {
    /// Replaces the wall clock that paces the loop (real-time pacing), times its HAL calls for
    /// the watchdog and its ticks for the statistics, and polls during a lockstep freeze. The
    /// controller's time stays the injected [`Clock`]'s.
    #[must_use]
    pub fn with_wall_clock<V: WallClock + 'static>(self, wall: V) -> Runner<A, K, V> {
        Runner {
            arm: self.arm,
            clock: self.clock,
            wall,
            controller: self.controller,
            cfg: self.cfg,
            freeze_when_settled: self.freeze_when_settled,
            watchdog: self.watchdog,
        }
    }

    /// Replaces the default [`Watchdog`] (5 stale reads; 3 consecutive reads + writes over one
    /// period with real-time pacing).
    #[must_use]
    pub fn watchdog(mut self, watchdog: Watchdog) -> Self {
        self.watchdog = watchdog;
        self
    }

    /// Lockstep only: once [`RunnerEvent::Settled`] is reported, stop ticking (simulated time
    /// stands still) until the next command arrives, polling for it every 200 us of wall time.
    /// A planner thinking between pushes then costs no simulated time and the run repeats bit
    /// for bit whatever the wall clock does. Ignored with realtime pacing, where the arm holds.
    #[must_use]
    pub fn freeze_when_settled(mut self, on: bool) -> Self {
        self.freeze_when_settled = on;
        self
    }

    /// Runs the loop on a new thread named `slp-control`; joins to the arm and the summary.
    ///
    /// # Errors
    /// When the thread cannot be spawned.
    pub fn spawn<C: CommandSource + 'static, S: StatusSink + 'static>(
        self,
        mut commands: C,
        mut status: S,
    ) -> Result<std::thread::JoinHandle<RunResult<A>>, RunError> {
        std::thread::Builder::new()
            .name("slp-control".into())
            .spawn(move || self.run(&mut commands, &mut status))
            .map_err(|e| RunError::Thread {
                message: e.to_string(),
            })
    }

    /// Runs the loop on the calling thread until a stop command, the tick budget or a fault.
    ///
    /// # Errors
    /// [`RunError`] when the loop cannot start; faults during the run end it normally and are
    /// reported in [`RunSummary::fault`].
    ///
    /// # Real-time
    /// Everything is allocated before the first tick; a tick allocates, locks and logs nothing.
    pub fn run(
        mut self,
        commands: &mut impl CommandSource,
        status: &mut impl StatusSink,
    ) -> Result<(A, RunSummary), RunError> {
        if self.cfg.period_ns == 0 {
            let _ = self.arm.halt();
            return Err(RunError::BadPeriod {
                period_ns: self.cfg.period_ns,
            });
        }
        if self.arm.lifecycle() != Lifecycle::Active {
            return Err(RunError::NotActive {
                lifecycle: self.arm.lifecycle(),
            });
        }
        let rt = match self.cfg.pacing {
            Pacing::Realtime { rt, .. } => configure_current_thread(&rt),
            Pacing::Lockstep => RtReport::default(),
        };
        let mut state = ArmState::default();
        if let Err(e) = self.arm.read(&mut state) {
            let _ = self.arm.halt();
            return Err(RunError::FirstRead {
                message: e.to_string(),
            });
        }
        self.controller.reset(&state);
        let mut lp = self.loop_state(state, rt);

        // --- the real-time loop: no allocation, no locks, no logging below this line ---
        let exit = loop {
            if lp.summary.ticks >= self.cfg.max_ticks {
                break Exit::Done;
            }
            if let ControlFlow::Break(exit) = self.tick(&mut lp, commands, status) {
                break exit;
            }
        };
        // --- end of the real-time loop ---

        Ok(self.finish(lp, exit, status))
    }

    /// Everything the loop needs, allocated now; the clocks' start is read here.
    fn loop_state(&self, state: ArmState, rt: RtReport) -> LoopState {
        let realtime = matches!(self.cfg.pacing, Pacing::Realtime { .. });
        let clock_start = self.clock.now_ns();
        let wall_start = self.wall.now_ns();
        let pacer = match self.cfg.pacing {
            Pacing::Realtime { spin_ns, .. } => {
                Some(Pacer::new(wall_start, self.cfg.period_ns, spin_ns))
            }
            Pacing::Lockstep => None,
        };
        LoopState {
            state,
            input: StepInput::default(),
            out: StepOutput::default(),
            summary: RunSummary::before_the_first_tick(rt),
            stats: LoopStats::new(self.cfg.period_ns, realtime, clock_start, wall_start),
            watchdog: WatchdogMonitor::new(
                self.watchdog,
                self.cfg.period_ns,
                realtime,
                state.stamp_ns,
            ),
            pacer,
            pending: None,
            stop_when_idle: false,
            idle_ticks: 0,
            settled_reported: false,
            last_done_seq: 0,
            last_rejection: None,
            freeze: self.freeze_when_settled && self.cfg.pacing == Pacing::Lockstep,
        }
    }

    /// One tick: read (and the stale check), commands, the controller's step, write (and the
    /// HAL's time check), statistics, statuses, the settle logic, then the wait for the next
    /// deadline with real-time pacing.
    ///
    /// # Real-time
    /// No allocation, lock or log.
    fn tick(
        &mut self,
        lp: &mut LoopState,
        commands: &mut impl CommandSource,
        status: &mut impl StatusSink,
    ) -> ControlFlow<Exit> {
        let wall_start = self.wall.now_ns();
        let now = self.clock.now_ns();
        lp.stats.tick_started(lp.summary.ticks, now, wall_start);

        if let Err(e) = self.arm.read(&mut lp.state) {
            return ControlFlow::Break(Exit::arm(e.kind()));
        }
        let read_ns = self.wall.now_ns().saturating_sub(wall_start);
        if let Err(trip) = lp.watchdog.check_stamp(lp.state.stamp_ns) {
            return ControlFlow::Break(Exit::watchdog(trip));
        }
        let (command_event, stop) = self.take_commands(lp, now, commands);
        if stop {
            return ControlFlow::Break(Exit::Done);
        }
        let event = self.step_controller(lp, now).or(command_event);
        let write_start = self.wall.now_ns();
        if let Err(e) = self.arm.write(&lp.out.command) {
            return ControlFlow::Break(Exit::arm(e.kind()));
        }
        if lp.watchdog.times_hal() {
            let hal_ns = read_ns + self.wall.now_ns().saturating_sub(write_start);
            if let Err(trip) = lp.watchdog.check_hal_time(hal_ns) {
                return ControlFlow::Break(Exit::watchdog(trip));
            }
        }
        let compute_ns = self.wall.now_ns().saturating_sub(wall_start);
        lp.stats.record_compute(lp.summary.ticks, compute_ns);
        lp.summary.ticks += 1;

        if event.is_some()
            || lp
                .summary
                .ticks
                .is_multiple_of(self.cfg.status_every.max(1))
        {
            publish(lp, event, status);
        }
        self.settle(lp, commands, status)?;
        if let Some(pacer) = &mut lp.pacer
            && pacer.wait(&self.wall)
        {
            lp.stats.record_overrun();
        }
        ControlFlow::Continue(())
    }

    /// Handles the command that ended a freeze and every command that has arrived. Returns the
    /// event they make (the last one's) and whether one was [`RunnerCommand::Stop`].
    fn take_commands(
        &mut self,
        lp: &mut LoopState,
        now: TimestampNs,
        commands: &mut impl CommandSource,
    ) -> (Option<RunnerEvent>, bool) {
        let mut event = None;
        let mut stop = false;
        while let Some(cmd) = lp.pending.take().or_else(|| commands.poll()) {
            match cmd {
                RunnerCommand::Trajectory(t) => match self.controller.start(&t, now, &lp.state) {
                    Ok(()) => {
                        lp.summary.trajectories_started += 1;
                        event = Some(RunnerEvent::Started { seq: t.report.seq });
                    }
                    Err(reason) => {
                        lp.summary.trajectories_rejected += 1;
                        lp.last_rejection = Some(reason);
                        event = Some(RunnerEvent::Rejected {
                            seq: t.report.seq,
                            reason,
                        });
                    }
                },
                RunnerCommand::Stop => stop = true,
                RunnerCommand::StopWhenIdle => lp.stop_when_idle = true,
            }
        }
        (event, stop)
    }

    /// The controller's step at `now` from the measured state into `lp.out`, with its event and
    /// the summary's tracking figures.
    fn step_controller(&mut self, lp: &mut LoopState, now: TimestampNs) -> Option<RunnerEvent> {
        lp.input.now_ns = now;
        lp.input.state = lp.state;
        self.controller.step(&lp.input, &mut lp.out);
        let out = &lp.out;
        let summary = &mut lp.summary;
        let event = match out.event {
            Some(StepEvent::Done { seq }) => {
                summary.trajectories_done += 1;
                lp.last_done_seq = seq;
                Some(RunnerEvent::Done { seq })
            }
            Some(StepEvent::Aborted { seq, reason }) => {
                summary.trajectories_rejected += 1;
                lp.last_rejection = Some(reason);
                Some(RunnerEvent::Rejected { seq, reason })
            }
            None => None,
        };
        if out.active_seq.is_some() && out.tracking_error_m > summary.max_tracking_error_m {
            summary.max_tracking_error_m = out.tracking_error_m;
            summary.max_tracking_error_seq = out.active_seq;
        }
        summary.min_pusher_height_m = summary.min_pusher_height_m.min(out.measured_pusher_m.z);
        summary.clamped_ticks += u64::from(out.clamped);
        event
    }

    /// Counts idle ticks; stops once idle for `settle_ticks` after
    /// [`RunnerCommand::StopWhenIdle`]; reports [`RunnerEvent::Settled`] once per idle spell and,
    /// when freezing, holds simulated time still until the next command.
    fn settle(
        &mut self,
        lp: &mut LoopState,
        commands: &mut impl CommandSource,
        status: &mut impl StatusSink,
    ) -> ControlFlow<Exit> {
        if self.controller.is_idle() {
            lp.idle_ticks += 1;
            if lp.stop_when_idle && lp.idle_ticks > self.cfg.settle_ticks {
                return ControlFlow::Break(Exit::Done);
            }
        } else {
            lp.idle_ticks = 0;
            lp.settled_reported = false;
        }
        if lp.settled_reported || lp.idle_ticks < self.cfg.settle_ticks.max(1) {
            return ControlFlow::Continue(());
        }
        lp.settled_reported = true;
        let event = Some(RunnerEvent::Settled {
            seq: lp.last_done_seq,
        });
        publish(lp, event, status);
        if lp.freeze && !lp.stop_when_idle {
            // Simulated time stands still until the next command.
            loop {
                if let Some(cmd) = commands.poll() {
                    lp.pending = Some(cmd);
                    break;
                }
                self.wall
                    .sleep_until_ns(self.wall.now_ns() + FREEZE_POLL_NS, 0);
            }
        }
        ControlFlow::Continue(())
    }

    /// After the loop: halts the arm on a fault (and reports it) or deactivates it, and
    /// completes the summary.
    fn finish(
        mut self,
        mut lp: LoopState,
        exit: Exit,
        status: &mut impl StatusSink,
    ) -> (A, RunSummary) {
        match exit {
            Exit::Fault { kind, trip } => {
                // Stop the arm first, then report.
                let _ = self.arm.halt();
                lp.summary.fault = Some(match trip {
                    Some(trip) => trip.to_string(),
                    None => format!("arm fault: {kind}; the arm was halted"),
                });
                let _ = status.publish(&RunnerStatus {
                    tick: lp.summary.ticks,
                    state: lp.state,
                    output: lp.out,
                    overruns: lp.stats.overruns(),
                    event: Some(RunnerEvent::Fault { kind }),
                });
            }
            Exit::Done => {
                if let Err(e) = self.arm.deactivate() {
                    let _ = self.arm.halt();
                    lp.summary.fault = Some(format!("deactivate failed: {e}; the arm was halted"));
                }
            }
        }
        let summary = &mut lp.summary;
        lp.stats.finish(summary);
        summary.last_rejection = lp.last_rejection.map(|r| r.to_string());
        summary.final_state = lp.state;
        if summary.min_pusher_height_m == f64::INFINITY {
            summary.min_pusher_height_m = f64::NAN;
        }
        (self.arm, lp.summary)
    }
}

/// Offers this tick's status with `event`; a dropped one is counted.
fn publish(lp: &mut LoopState, event: Option<RunnerEvent>, status: &mut impl StatusSink) {
    let s = RunnerStatus {
        tick: lp.summary.ticks,
        state: lp.state,
        output: lp.out,
        overruns: lp.stats.overruns(),
        event,
    };
    if !status.publish(&s) {
        lp.summary.statuses_dropped += 1;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use slp_hal::{ArmCommand, ArmInfo, CommandModes, JointVec, SimClock};

    use super::pacer::tests::MockWall;
    use super::*;
    use crate::controller::ControllerConfig;
    use crate::ik::{IkConfig, IkSolver};
    use crate::kinematics::Kinematics;
    use crate::model::RobotModel;

    const MS: TimestampNs = 1_000_000;

    /// An ideal velocity servo whose `read` and `write` take wall time on a mock clock: each read
    /// `read_ns` (tick `slow_tick`'s read `slow_read_ns` instead), each write `write_ns`.
    struct TimedArm {
        info: ArmInfo,
        wall: MockWall,
        sim: SimClock,
        state: ArmState,
        lifecycle: Lifecycle,
        read_ns: TimestampNs,
        write_ns: TimestampNs,
        slow_tick: u64,
        slow_read_ns: TimestampNs,
        reads: u64,
    }

    impl Arm for TimedArm {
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
            // Read 0 is the runner's first read, before the loop; read k is tick k - 1's.
            let slow = self.reads == self.slow_tick + 1;
            self.reads += 1;
            self.wall.advance_ns(if slow {
                self.slow_read_ns
            } else {
                self.read_ns
            });
            *state = self.state;
            Ok(())
        }
        fn write(&mut self, cmd: &ArmCommand) -> Result<(), ErrorKind> {
            self.wall.advance_ns(self.write_ns);
            self.state.qd_rad_s = cmd.qd_rad_s;
            self.state.q_rad += cmd.qd_rad_s * 1e-3;
            self.sim.advance_ns(MS);
            self.state.stamp_ns = self.sim.now_ns();
            Ok(())
        }
    }

    /// A runner with real-time pacing at 1 kHz over a [`TimedArm`], paced by `wall`, for
    /// `max_ticks` ticks.
    fn realtime_runner(
        wall: &MockWall,
        read_ns: TimestampNs,
        write_ns: TimestampNs,
        max_ticks: u64,
    ) -> Runner<TimedArm, SimClock, MockWall> {
        let model = RobotModel::lwa3().unwrap();
        let q0 = JointVec::zeros();
        let sim = SimClock::new();
        let mut arm = TimedArm {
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
            wall: wall.clone(),
            sim: sim.clone(),
            state: ArmState {
                q_rad: q0,
                ..ArmState::default()
            },
            lifecycle: Lifecycle::Unconfigured,
            read_ns,
            write_ns,
            slow_tick: u64::MAX - 1,
            slow_read_ns: read_ns,
            reads: 0,
        };
        arm.configure().unwrap();
        arm.activate().unwrap();
        let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
        let controller = Controller::new(ik, ControllerConfig::default(), &q0);
        let cfg = RunnerConfig {
            pacing: Pacing::Realtime {
                spin_ns: 0,
                rt: RtRequest::none(),
            },
            period_ns: MS,
            status_every: 1,
            max_ticks,
            settle_ticks: 1_000_000,
        };
        Runner::new(arm, sim, controller, cfg).with_wall_clock(wall.clone())
    }

    fn run(runner: Runner<TimedArm, SimClock, MockWall>) -> (TimedArm, RunSummary, Vec<u64>) {
        let (_tx, mut rx) = crossbeam_channel::bounded::<RunnerCommand>(1);
        let (mut stx, srx) = crossbeam_channel::bounded(64);
        let (arm, summary) = runner.run(&mut rx, &mut stx).unwrap();
        let overruns = srx.try_iter().map(|s: RunnerStatus| s.overruns).collect();
        (arm, summary, overruns)
    }

    #[test]
    fn realtime_ticks_start_on_absolute_deadlines() {
        let wall = MockWall::at(7 * MS);
        let (arm, s, _) = run(realtime_runner(&wall, 300_000, 200_000, 10));
        assert_eq!(s.ticks, 10);
        assert_eq!(s.overruns, 0);
        assert!(s.fault.is_none(), "{:?}", s.fault);
        // The first read is before the loop; its 0.3 ms is the start of the first period.
        assert_eq!(wall.now_ns(), 7 * MS + 300_000 + 10 * MS);
        assert_eq!(wall.sleeps(), 10);
        // Every tick starts on its deadline: no period error; each computes 0.5 ms.
        assert_eq!(s.period_error.max_us, 0.0);
        assert_eq!(s.compute.max_us, 500.0);
        assert_eq!(arm.lifecycle, Lifecycle::Inactive);
    }

    #[test]
    fn a_wall_clock_jump_in_one_tick_is_one_overrun_and_the_missed_deadlines_are_skipped() {
        let wall = MockWall::at(0);
        let mut runner = realtime_runner(&wall, 100_000, 100_000, 10);
        // Tick 4's read takes 3.5 ms: a single late tick does not trip the watchdog.
        runner.arm.slow_tick = 4;
        runner.arm.slow_read_ns = 3 * MS + MS / 2;
        let start = 100_000;
        let (_, s, overruns) = run(runner);
        assert_eq!(s.ticks, 10);
        assert!(s.fault.is_none(), "{:?}", s.fault);
        assert_eq!(s.overruns, 1);
        // From the loop's start: tick 4 starts at 4 ms and ends at 7.6 ms, deadlines 5, 6 and
        // 7 ms are skipped, and ticks 5..9 start at 8..12 ms.
        assert_eq!(wall.now_ns(), start + 13 * MS);
        // The overrun shows in the statuses from the tick after it.
        assert_eq!(overruns, [0, 0, 0, 0, 0, 1, 1, 1, 1, 1]);
    }

    #[test]
    fn a_slow_hal_trips_the_watchdog_after_exactly_budget_misses_ticks() {
        let wall = MockWall::at(0);
        // 1.2 ms of read + write against a budget of one period.
        let (arm, s, _) = run(realtime_runner(&wall, 600_000, 600_000, 1000));
        let misses = u64::from(Watchdog::default().budget_misses);
        // The tick that makes the last miss is not counted: it ends in the fault.
        assert_eq!(s.ticks, misses - 1);
        assert_eq!(
            s.fault.as_deref(),
            Some(
                "watchdog: the HAL's read + write took longer than its budget of 1000 us 3 \
                 ticks in a row (last 1200 us); the arm was halted"
            )
        );
        assert_eq!(arm.lifecycle, Lifecycle::Halted);
        // Each counted tick overran its deadline.
        assert_eq!(s.overruns, misses - 1);
    }

    /// Regression: a zero period made the real-time pacer divide by zero on its first missed
    /// deadline (a panic on the control thread); it is refused before the loop starts.
    #[test]
    fn a_zero_control_period_is_refused_before_the_loop_starts() {
        let wall = MockWall::at(0);
        let mut runner = realtime_runner(&wall, 100_000, 100_000, 10);
        runner.cfg.period_ns = 0;
        let (_tx, mut rx) = crossbeam_channel::bounded::<RunnerCommand>(1);
        let (mut stx, _srx) = crossbeam_channel::bounded::<RunnerStatus>(64);
        let err = runner.run(&mut rx, &mut stx).map(|_| ()).unwrap_err();
        assert_eq!(err, RunError::BadPeriod { period_ns: 0 });
        assert_eq!(
            err.to_string(),
            "the control period must be positive, not 0 ns"
        );
        assert_eq!(wall.sleeps(), 0);
    }

    #[test]
    fn a_hal_within_budget_never_trips() {
        let wall = MockWall::at(0);
        let (_, s, _) = run(realtime_runner(&wall, 500_000, 500_000, 200));
        assert_eq!(s.ticks, 200);
        assert!(s.fault.is_none(), "{:?}", s.fault);
        assert_eq!(s.overruns, 0);
    }
}
