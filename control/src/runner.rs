//! The fixed-rate runner: owns the control thread, reads the arm, runs the [`Controller`], writes
//! the arm, keeps statistics, and halts the arm on any fault.
//!
//! Two pacings:
//! - [`Pacing::Lockstep`]: no sleeping; each tick is one `read`/`write` cycle and, with the
//!   simulator, one physics step. Time comes from the injected clock (the simulator's), so a run
//!   is faster than real time and repeats bit for bit.
//! - [`Pacing::Realtime`]: absolute deadlines on `CLOCK_MONOTONIC`, `clock_nanosleep` to shortly
//!   before each deadline, then a spin; overruns are counted. The thread asks for SCHED_FIFO,
//!   locked memory and a pinned core and reports what it got.
//!
//! Commands arrive on a bounded crossbeam channel that the loop polls with `try_recv` (lock-free
//! for the array flavour when no sender is blocked; senders use `try_send`), and statuses leave
//! with `try_send`, dropped and counted when the consumer is slow. The loop never waits on
//! another thread.

use crossbeam_channel::{Receiver, Sender, TrySendError};
use serde::Serialize;
use slp_hal::{Arm, ArmState, Clock, Error, ErrorKind, Lifecycle, MonotonicClock, TimestampNs};

use crate::controller::{
    CheckedTrajectory, Controller, RejectReason, StepEvent, StepInput, StepOutput,
};
use crate::rt::{RtReport, RtRequest, configure_current_thread, sleep_until_ns};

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

/// Percentiles of a distribution, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest sample.
    pub max_us: f64,
}

/// A fixed histogram with 1 us bins, allocated before the loop.
#[derive(Debug, Clone)]
struct Histogram {
    bins: Box<[u32]>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

impl Histogram {
    const BIN_NS: u64 = 1_000;

    fn new(range_ns: u64) -> Self {
        let n = usize::try_from(range_ns / Self::BIN_NS)
            .unwrap_or(20_000)
            .max(1);
        Self {
            bins: vec![0; n].into_boxed_slice(),
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        let i = usize::try_from(ns / Self::BIN_NS).unwrap_or(usize::MAX);
        match self.bins.get_mut(i) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
    }

    fn percentiles(&self) -> Percentiles {
        let q = |p: f64| -> f64 {
            if self.count == 0 {
                return 0.0;
            }
            let want = ((self.count as f64) * p).ceil().max(1.0) as u64;
            let mut seen = 0u64;
            for (i, b) in self.bins.iter().enumerate() {
                seen += u64::from(*b);
                if seen >= want {
                    // Upper edge of the bin (a conservative figure), but never above the max.
                    let upper = (i as u64 + 1) * Self::BIN_NS;
                    return upper.min(self.max_ns) as f64 / 1e3;
                }
            }
            self.max_ns as f64 / 1e3
        };
        Percentiles {
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: self.max_ns as f64 / 1e3,
        }
    }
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

/// What a finished run gives back: the arm and the summary.
pub type RunResult<A> = Result<(A, RunSummary), RunError>;

/// The fixed-rate control loop over any [`Arm`] and [`Clock`].
pub struct Runner<A: Arm, K: Clock> {
    arm: A,
    clock: K,
    controller: Controller,
    cfg: RunnerConfig,
    freeze_when_settled: bool,
    watchdog: Watchdog,
}

/// The control thread's watchdog on the HAL: when the arm stops answering, the loop halts it
/// (the fault is [`ErrorKind::Timeout`], reported as [`RunnerEvent::Fault`], and
/// [`RunSummary::fault`] says which check tripped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watchdog {
    /// Halt when this many consecutive reads return a joint state whose stamp did not advance
    /// (the device stopped answering while the link still returns data). 0 disables.
    pub stale_ticks: u32,
    /// Real-time pacing only: a tick's `read` plus `write` longer than this is a budget miss,
    /// ns; 0 means one control period.
    pub hal_budget_ns: TimestampNs,
    /// Real-time pacing only: halt after this many consecutive budget misses (a single late
    /// tick is the host's scheduling, several in a row are a HAL that answers too slowly).
    /// 0 disables.
    pub budget_misses: u32,
}

impl Default for Watchdog {
    fn default() -> Self {
        Self {
            stale_ticks: 5,
            hal_budget_ns: 0,
            budget_misses: 3,
        }
    }
}

/// Which watchdog check halted the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum WatchdogTrip {
    Stale {
        ticks: u32,
    },
    OverBudget {
        ns: TimestampNs,
        budget_ns: TimestampNs,
        misses: u32,
    },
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
    /// The thread could not be spawned or panicked.
    #[error("control thread: {message}")]
    Thread {
        /// What happened.
        message: String,
    },
}

impl<A: Arm + 'static, K: Clock + 'static> Runner<A, K> {
    /// A runner over an active `arm`.
    pub fn new(arm: A, clock: K, controller: Controller, cfg: RunnerConfig) -> Self {
        Self {
            arm,
            clock,
            controller,
            cfg,
            freeze_when_settled: false,
            watchdog: Watchdog::default(),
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
    pub fn run(
        mut self,
        commands: &mut impl CommandSource,
        status: &mut impl StatusSink,
    ) -> Result<(A, RunSummary), RunError> {
        if self.arm.lifecycle() != Lifecycle::Active {
            return Err(RunError::NotActive {
                lifecycle: self.arm.lifecycle(),
            });
        }
        let rt = match self.cfg.pacing {
            Pacing::Realtime { rt, .. } => configure_current_thread(&rt),
            Pacing::Lockstep => RtReport::default(),
        };
        let mut period_hist = Histogram::new(20 * self.cfg.period_ns.max(1_000_000));
        let mut compute_hist = Histogram::new(20 * self.cfg.period_ns.max(1_000_000));
        let mut summary = RunSummary {
            ticks: 0,
            clock_elapsed_s: 0.0,
            loop_rate_hz: 0.0,
            overruns: 0,
            period_error: Percentiles::default(),
            compute: Percentiles::default(),
            compute_max_tick: 0,
            rt,
            max_tracking_error_m: 0.0,
            min_pusher_height_m: f64::INFINITY,
            trajectories_started: 0,
            trajectories_done: 0,
            trajectories_rejected: 0,
            last_rejection: None,
            clamped_ticks: 0,
            statuses_dropped: 0,
            fault: None,
            final_state: ArmState::default(),
        };
        let mut state = ArmState::default();
        if let Err(e) = self.arm.read(&mut state) {
            let _ = self.arm.halt();
            return Err(RunError::FirstRead {
                message: e.to_string(),
            });
        }
        self.controller.reset(&state);

        let mut input = StepInput::default();
        let mut out = StepOutput::default();
        let mut stop_when_idle = false;
        let mut idle_ticks = 0u64;
        let mut settled_reported = false;
        let mut last_done_seq = 0u64;
        let mut pending: Option<RunnerCommand> = None;
        let freeze = self.freeze_when_settled && self.cfg.pacing == Pacing::Lockstep;
        let mut fault: Option<ErrorKind> = None;
        let mut last_rejection: Option<RejectReason> = None;
        let clock_start = self.clock.now_ns();
        let mut last_tick_clock = clock_start;
        let mut last_tick_wall = MonotonicClock::read_ns();
        let mut deadline = last_tick_wall + self.cfg.period_ns;
        let wd = self.watchdog;
        let realtime = matches!(self.cfg.pacing, Pacing::Realtime { .. });
        let hal_budget_ns = if wd.hal_budget_ns == 0 {
            self.cfg.period_ns
        } else {
            wd.hal_budget_ns
        };
        let mut last_stamp = state.stamp_ns;
        let mut stale = 0u32;
        let mut over_budget = 0u32;
        let mut trip: Option<WatchdogTrip> = None;

        // --- the real-time loop: no allocation, no locks, no logging below this line ---
        while summary.ticks < self.cfg.max_ticks {
            let wall_start = MonotonicClock::read_ns();
            let now = self.clock.now_ns();
            if summary.ticks > 0 {
                let period = match self.cfg.pacing {
                    Pacing::Lockstep => now.saturating_sub(last_tick_clock),
                    Pacing::Realtime { .. } => wall_start.saturating_sub(last_tick_wall),
                };
                period_hist.record(period.abs_diff(self.cfg.period_ns));
            }
            last_tick_clock = now;
            last_tick_wall = wall_start;

            if let Err(e) = self.arm.read(&mut state) {
                fault = Some(e.kind());
                break;
            }
            let read_ns = MonotonicClock::read_ns().saturating_sub(wall_start);
            if state.stamp_ns > last_stamp {
                last_stamp = state.stamp_ns;
                stale = 0;
            } else {
                stale += 1;
                if wd.stale_ticks > 0 && stale >= wd.stale_ticks {
                    trip = Some(WatchdogTrip::Stale { ticks: stale });
                    fault = Some(ErrorKind::Timeout);
                    break;
                }
            }
            let mut event = None;
            let mut stop = false;
            while let Some(cmd) = pending.take().or_else(|| commands.poll()) {
                match cmd {
                    RunnerCommand::Trajectory(t) => match self.controller.start(&t, now, &state) {
                        Ok(()) => {
                            summary.trajectories_started += 1;
                            event = Some(RunnerEvent::Started { seq: t.report.seq });
                        }
                        Err(reason) => {
                            summary.trajectories_rejected += 1;
                            last_rejection = Some(reason);
                            event = Some(RunnerEvent::Rejected {
                                seq: t.report.seq,
                                reason,
                            });
                        }
                    },
                    RunnerCommand::Stop => stop = true,
                    RunnerCommand::StopWhenIdle => stop_when_idle = true,
                }
            }
            if stop {
                break;
            }
            input.now_ns = now;
            input.state = state;
            self.controller.step(&input, &mut out);
            match out.event {
                Some(StepEvent::Done { seq }) => {
                    summary.trajectories_done += 1;
                    last_done_seq = seq;
                    event = Some(RunnerEvent::Done { seq });
                }
                Some(StepEvent::Aborted { seq, reason }) => {
                    summary.trajectories_rejected += 1;
                    last_rejection = Some(reason);
                    event = Some(RunnerEvent::Rejected { seq, reason });
                }
                None => {}
            }
            if out.active_seq.is_some() {
                summary.max_tracking_error_m =
                    summary.max_tracking_error_m.max(out.tracking_error_m);
            }
            summary.min_pusher_height_m = summary.min_pusher_height_m.min(out.measured_pusher_m.z);
            summary.clamped_ticks += u64::from(out.clamped);
            let write_start = MonotonicClock::read_ns();
            if let Err(e) = self.arm.write(&out.command) {
                fault = Some(e.kind());
                break;
            }
            if realtime && wd.budget_misses > 0 {
                let hal_ns = read_ns + MonotonicClock::read_ns().saturating_sub(write_start);
                if hal_ns > hal_budget_ns {
                    over_budget += 1;
                    if over_budget >= wd.budget_misses {
                        trip = Some(WatchdogTrip::OverBudget {
                            ns: hal_ns,
                            budget_ns: hal_budget_ns,
                            misses: over_budget,
                        });
                        fault = Some(ErrorKind::Timeout);
                        break;
                    }
                } else {
                    over_budget = 0;
                }
            }
            let compute_ns = MonotonicClock::read_ns().saturating_sub(wall_start);
            if compute_ns > compute_hist.max_ns {
                summary.compute_max_tick = summary.ticks;
            }
            compute_hist.record(compute_ns);
            summary.ticks += 1;

            if event.is_some() || summary.ticks.is_multiple_of(self.cfg.status_every.max(1)) {
                let s = RunnerStatus {
                    tick: summary.ticks,
                    state,
                    output: out,
                    overruns: summary.overruns,
                    event,
                };
                if !status.publish(&s) {
                    summary.statuses_dropped += 1;
                }
            }
            if self.controller.is_idle() {
                idle_ticks += 1;
                if stop_when_idle && idle_ticks > self.cfg.settle_ticks {
                    break;
                }
            } else {
                idle_ticks = 0;
                settled_reported = false;
            }
            if !settled_reported && idle_ticks >= self.cfg.settle_ticks.max(1) {
                settled_reported = true;
                let s = RunnerStatus {
                    tick: summary.ticks,
                    state,
                    output: out,
                    overruns: summary.overruns,
                    event: Some(RunnerEvent::Settled { seq: last_done_seq }),
                };
                if !status.publish(&s) {
                    summary.statuses_dropped += 1;
                }
                if freeze && !stop_when_idle {
                    // Simulated time stands still until the next command.
                    loop {
                        if let Some(cmd) = commands.poll() {
                            pending = Some(cmd);
                            break;
                        }
                        sleep_until_ns(MonotonicClock::read_ns() + FREEZE_POLL_NS, 0);
                    }
                }
            }
            if let Pacing::Realtime { spin_ns, .. } = self.cfg.pacing {
                let now_wall = MonotonicClock::read_ns();
                if now_wall > deadline {
                    summary.overruns += 1;
                    // Skip the missed deadlines rather than bursting to catch up.
                    let missed = (now_wall - deadline) / self.cfg.period_ns + 1;
                    deadline += missed * self.cfg.period_ns;
                }
                sleep_until_ns(deadline, spin_ns);
                deadline += self.cfg.period_ns;
            }
        }
        // --- end of the real-time loop ---

        if let Some(kind) = fault {
            // Stop the arm first, then report.
            let _ = self.arm.halt();
            summary.fault = Some(match trip {
                Some(WatchdogTrip::Stale { ticks }) => format!(
                    "watchdog: the arm's joint state did not advance for {ticks} ticks \
                     (the HAL stopped answering); the arm was halted"
                ),
                Some(WatchdogTrip::OverBudget {
                    ns,
                    budget_ns,
                    misses,
                }) => format!(
                    "watchdog: the HAL's read + write took longer than its budget of {} us \
                     {misses} ticks in a row (last {} us); the arm was halted",
                    budget_ns / 1000,
                    ns / 1000
                ),
                None => format!("arm fault: {kind}; the arm was halted"),
            });
            let _ = status.publish(&RunnerStatus {
                tick: summary.ticks,
                state,
                output: out,
                overruns: summary.overruns,
                event: Some(RunnerEvent::Fault { kind }),
            });
        } else if let Err(e) = self.arm.deactivate() {
            let _ = self.arm.halt();
            summary.fault = Some(format!("deactivate failed: {e}; the arm was halted"));
        }
        summary.clock_elapsed_s = last_tick_clock.saturating_sub(clock_start) as f64 * 1e-9;
        summary.loop_rate_hz = if summary.ticks > 1 && summary.clock_elapsed_s > 0.0 {
            (summary.ticks - 1) as f64 / summary.clock_elapsed_s
        } else {
            0.0
        };
        summary.period_error = period_hist.percentiles();
        summary.compute = compute_hist.percentiles();
        summary.last_rejection = last_rejection.map(|r| r.to_string());
        summary.final_state = state;
        if summary.min_pusher_height_m == f64::INFINITY {
            summary.min_pusher_height_m = f64::NAN;
        }
        Ok((self.arm, summary))
    }
}
