//! `slp bench e2e`: two end-to-end latencies of the real control node ([`run_control`] over the
//! simulator's arm), N samples each.
//!
//! 1. **Planner to command.** A planner-side thread (this one) sends N small valid trajectories
//!    (1 cm moves of the pusher, each sent only once the previous one has started, after a
//!    random 0.3 to 2.3 ms pause so that the sends fall on every phase of the control tick).
//!    Each is stamped with `CLOCK_MONOTONIC` just before `send`; the end is the wall clock read
//!    *in the control thread* right after the joint command of the tick whose status reports
//!    `RunnerEvent::Started` for it has been written to the arm. That stamp comes from
//!    [`StampedArm`](super::stamped::StampedArm), a HAL wrapper whose `read` and `write` store
//!    the wall clock in a preallocated ring of atomics indexed by tick (no allocation, no lock,
//!    no system call), which this thread looks up once it sees the `Started` status.
//!    The breakdown, from the control node's own stamps (`trajectory/timing`, one
//!    [`TrajectoryTimingMsg`] per trajectory, same clock): publish -> io thread received
//!    (iceoryx2 and the io thread's wake-up) -> checked (decode and `check_trajectory`) ->
//!    handed (in the control thread's queue) -> first joint command (the wait for the next
//!    tick, then that tick's read, step and write). Besides: handed -> the next tick's HAL
//!    read, publish -> acknowledgement seen here, publish -> `Started` status seen here, and
//!    the `Started` tick's own read -> write.
//! 2. **HAL to subscriber.** [`StampedArm`](super::stamped::StampedArm) stamps every measured
//!    joint state with `CLOCK_MONOTONIC` at the HAL read (the simulator stamps its own time
//!    otherwise); the control node publishes it on `joint_state` (control thread -> relay ->
//!    io thread -> iceoryx2); a subscriber in another process (`slp bench e2e-peer`, hidden,
//!    this executable again) reads its own `CLOCK_MONOTONIC` on arrival. The clock is one per
//!    host, so the difference is valid across processes.
//!
//! Pacing: realtime (wall-clock deadlines, `clock_nanosleep` then a short spin), with no
//! SCHED_FIFO, mlockall or pinning requested. Latencies to a *command* only mean something
//! against the wall clock: in lockstep the loop ticks back to back (and waits for the first
//! trajectory before it starts), so the wait for the next tick, the largest share after the
//! check, would vanish. Real-time requests are left out on purpose: the machine is shared, and
//! a SCHED_FIFO thread that spins starves whatever shares its core. What the OS granted is
//! printed.
//!
//! This thread and the peer sleep on the listeners beside their subscribers (the control node's
//! io thread notifies after publishing), as the nodes do; with `--poll` they poll every
//! `--poll-us` instead (timer slack 1 us; a sighting is late by up to one poll).

use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{CallbackProgression, PortFactory, SignalHandlingMode, WaitSetBuilder};
use serde::{Deserialize, Serialize};
use slp_control::Trajectory;
use slp_control::ik::IkSolver;
use slp_control::rt::RtRequest;
use slp_control::runner::Pacing;
use slp_hal::{Arm, CartesianWaypoint, JointVec, MonotonicClock};

use super::error::{BenchError, peer_err, setup_err};
use super::hist::{Distribution, Summary, us_of, write_report};
use super::stamped::{Stamps, stamped_sim_arm};
use crate::runtime::ipc::events::{Inlet, notifier, take_pending};
use crate::runtime::ipc::messages::{
    AfterTrajectory, ControlStatusMsg, EventCode, JointStateMsg, TrajectoryAckMsg, TrajectoryMsg,
    TrajectoryTimingMsg,
};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{Names, Shutdown, Svc, create_node, open_topic, wait_until};
use crate::runtime::nodes::control::{ControlSetup, run_control};

/// `slp bench e2e`.
#[derive(clap::Args, Debug, Clone)]
pub struct E2eArgs {
    /// Samples of each latency.
    #[arg(long, default_value_t = 1_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub samples: u64,
    /// Print one JSON object on stdout and nothing else.
    #[arg(long)]
    pub json: bool,
    /// Write one histogram PNG per distribution into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// The control thread sleeps until this many microseconds before each deadline, then spins.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=100_000))]
    pub spin_us: u64,
    /// With `--poll`: how often the planner-side thread and the peer look at their
    /// subscribers, microseconds.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub poll_us: u64,
    /// Poll the planner side's and the peer's subscribers every `--poll-us` instead of sleeping
    /// on their listeners (the control node notifies after publishing).
    #[arg(long)]
    pub poll: bool,
    /// A scenario file, or the name of a built-in scenario (the arm starts as in `slp track`).
    #[arg(long, default_value = "three-boxes")]
    pub scenario: String,
}

/// `slp bench e2e-peer`: the subscriber of `slp bench e2e` in another process.
#[derive(clap::Args, Debug, Clone)]
pub struct E2ePeerArgs {
    /// The stack's instance: `slp/<instance>/joint_state`.
    #[arg(long)]
    pub instance: String,
    /// Joint states to time.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub samples: u64,
    /// Joint states received and not timed first.
    #[arg(long, default_value_t = 50)]
    pub warmup: u64,
    /// Poll period, microseconds (with `--poll`).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub poll_us: u64,
    /// Poll every `--poll-us` instead of sleeping on the `joint_state` listener.
    #[arg(long)]
    pub poll: bool,
}

/// What `slp bench e2e` measured (microseconds).
#[derive(Debug, Clone, Serialize)]
pub struct E2eReport {
    /// Samples asked for, per latency.
    pub samples: u64,
    /// CPUs online.
    pub cpus: usize,
    /// How the control loop was paced.
    pub pacing: &'static str,
    /// Control period, us.
    pub period_us: f64,
    /// The control thread's spin before each deadline, us.
    pub spin_us: u64,
    /// How the planner side and the peer wait: "event" (on the listeners) or "poll".
    pub wait: &'static str,
    /// The subscribers' poll period with `wait` = "poll", us.
    pub poll_us: u64,
    /// What the control thread asked for and got (the runner's report).
    pub control_rt: String,
    /// The control thread's scheduling as read on its first tick.
    pub control_sched: String,
    /// The other threads (planner side, io thread, peer process).
    pub other_threads: &'static str,
    /// Ticks run.
    pub ticks: u64,
    /// Deadline overruns over the run.
    pub overruns: u64,
    /// Statuses the relay dropped.
    pub statuses_dropped: u64,
    /// Publish (planner side) -> first joint command written (control thread).
    pub planner_to_command: Summary,
    /// Publish -> the control node's io thread took it from its subscriber (its own stamp).
    pub publish_to_io_received: Summary,
    /// Io received -> decode and `check_trajectory` done.
    pub io_received_to_checked: Summary,
    /// Checked -> in the control thread's queue.
    pub checked_to_handed: Summary,
    /// In the queue -> first joint command written (the control thread takes it at its next
    /// tick, then steps and writes).
    pub handed_to_command: Summary,
    /// In the queue -> the HAL read of the tick that takes it (the wait for the next tick).
    pub handed_to_tick_start: Summary,
    /// Publish -> the acknowledgement seen by the planner side.
    pub publish_to_ack: Summary,
    /// The `Started` tick's HAL read -> HAL write (includes the controller's start).
    pub started_tick_read_to_write: Summary,
    /// Publish -> the `Started` status seen by the planner side.
    pub publish_to_started_status: Summary,
    /// HAL read stamp -> arrival at a subscriber in another process.
    pub hal_to_subscriber: Summary,
    /// Joint states the peer missed (tick gaps) while timing.
    pub hal_lost: u64,
    /// Trajectories whose `Started` event was not seen (not timed).
    pub started_missed: u64,
    /// How to read the figures.
    pub note: &'static str,
}

/// The report and its distributions, for `--report`.
pub struct E2eRun {
    /// The figures.
    pub report: E2eReport,
    /// Every distribution, for the histograms.
    pub distributions: Vec<Distribution>,
}

/// What the peer prints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerResult {
    /// Arrival minus HAL stamp, ns, one per joint state timed.
    pub latencies_ns: Vec<u64>,
    /// Tick gaps while timing.
    pub lost: u64,
}

/// How the peer process is started.
#[derive(Debug, Clone)]
pub struct E2eLauncher {
    /// The executable.
    pub program: PathBuf,
    /// Arguments before the peer's own (`--instance ... --samples ... --poll-us ...`).
    pub args: Vec<String>,
}

impl E2eLauncher {
    /// This executable with `bench e2e-peer`.
    ///
    /// # Errors
    /// When the running executable's path is unknown.
    pub fn this_executable() -> Result<Self, BenchError> {
        Ok(Self {
            program: std::env::current_exe().map_err(|e| BenchError::Peer {
                message: format!("cannot find this executable: {e}"),
            })?,
            args: vec!["bench".into(), "e2e-peer".into()],
        })
    }
}

/// Sets the calling thread's timer slack to 1 us, so short sleeps end on time.
fn tight_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument and affects the calling thread only.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1_000 as libc::c_ulong, 0, 0, 0);
    }
}

/// A small xorshift for the pauses between sends.
struct Jitter(u64);

impl Jitter {
    fn next_unit(&mut self) -> f64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        (x >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One timed trajectory, ns (wall clock, `CLOCK_MONOTONIC`).
struct TrajSample {
    published: u64,
    ack_seen: u64,
    started_seen: u64,
    tick_read: u64,
    tick_write: u64,
    /// The io thread's stamps.
    timing: TrajectoryTimingMsg,
}

/// Checks the arguments a caller other than the CLI may get wrong; resolves the scenario.
///
/// # Errors
/// [`BenchError::Setup`] saying which argument is wrong.
pub fn validate(a: &E2eArgs) -> Result<slp_sim::scenario::Scenario, BenchError> {
    if a.samples == 0 {
        return Err(setup_err(&"--samples must be at least 1"));
    }
    if a.poll_us == 0 {
        return Err(setup_err(&"--poll-us must be at least 1"));
    }
    slp_sim::scenario::Scenario::resolve(&a.scenario).map_err(|e| setup_err(&e))
}

/// Runs both measurements against a control node started here; the peer process is started by
/// `launcher`.
///
/// # Errors
/// [`BenchError`] when the node cannot be set up, a trajectory is refused, or the peer fails.
pub fn run_e2e(a: &E2eArgs, launcher: &E2eLauncher) -> Result<E2eRun, BenchError> {
    let scenario = validate(a)?;
    let instance = format!("e2e{}", std::process::id());
    let names = Names::new(&instance).map_err(|e| setup_err(&e))?;
    let stamps = Stamps::new(1 << 16);
    let (arm, clock, ik, q_home) = stamped_sim_arm(&scenario, stamps.clone())?;
    let period_ns = arm.info().period_ns();
    let defaults = crate::runtime::config::StackConfig::default();
    let setup = ControlSetup {
        clock,
        ik: ik.clone(),
        // The stack as it runs without a configuration file.
        cfg: defaults.controller_config(None),
        runner: defaults.runner_config(
            Pacing::Realtime {
                spin_ns: a.spin_us * 1_000,
                rt: RtRequest::none(),
            },
            period_ns,
        ),
        watchdog: defaults.watchdog(),
        first_trajectory_timeout: Duration::from_secs(30),
        freeze_when_settled: false,
        scene: None,
    };
    let shutdown = Shutdown::new();
    let control = {
        let names = names.clone();
        let shutdown = shutdown.clone();
        std::thread::Builder::new()
            .name("slp-bench-node".into())
            .spawn(move || run_control(arm, setup, &names, &shutdown))
            .map_err(|e| setup_err(&e))?
    };
    let measured = measure(a, &names, &shutdown, &stamps, &ik, &q_home, launcher);
    shutdown.request();
    let outcome = control
        .join()
        .map_err(|_| setup_err(&"the control node's thread panicked"))?
        .map_err(|e| setup_err(&e))?;
    let (traj, peer, missed) = measured?;
    let summary = &outcome.summary;
    let d = Durations::of(&traj, &peer);
    let report = E2eReport {
        samples: a.samples,
        cpus: std::thread::available_parallelism().map_or(1, usize::from),
        pacing: "realtime: wall-clock deadlines, clock_nanosleep then spin; no SCHED_FIFO, mlockall or pinning requested",
        period_us: period_ns as f64 / 1e3,
        spin_us: a.spin_us,
        wait: if a.poll { "poll" } else { "event" },
        poll_us: a.poll_us,
        control_rt: summary.rt.summary(),
        control_sched: stamps.sched(),
        other_threads: "planner side, control io thread and peer process: SCHED_OTHER, not pinned",
        ticks: summary.ticks,
        overruns: summary.overruns,
        statuses_dropped: summary.statuses_dropped,
        planner_to_command: Summary::of(&d.total),
        publish_to_io_received: Summary::of(&d.recv),
        io_received_to_checked: Summary::of(&d.check),
        checked_to_handed: Summary::of(&d.hand),
        handed_to_command: Summary::of(&d.cmd),
        handed_to_tick_start: Summary::of(&d.tick_start),
        publish_to_ack: Summary::of(&d.ack),
        started_tick_read_to_write: Summary::of(&d.tick),
        publish_to_started_status: Summary::of(&d.started),
        hal_to_subscriber: Summary::of(&d.hal),
        hal_lost: peer.lost,
        started_missed: missed,
        note: "CLOCK_MONOTONIC throughout (one clock per host); publish -> io received -> checked -> handed are the control node's own stamps (trajectory/timing); the first joint command is stamped in the control thread right after the HAL write of the tick reporting Started; handed -> tick start is the wait for the control thread's next tick (signed: a tick whose read came before the handoff can still take it); sightings on the planner side and in the peer are by listener wake-ups (or polls with --poll)",
    };
    Ok(E2eRun {
        report,
        distributions: d.distributions(),
    })
}

/// Every measured duration, one sample per timed trajectory (per joint state for `hal`), us.
struct Durations {
    total: Vec<f64>,
    recv: Vec<f64>,
    check: Vec<f64>,
    hand: Vec<f64>,
    cmd: Vec<f64>,
    tick_start: Vec<f64>,
    ack: Vec<f64>,
    tick: Vec<f64>,
    started: Vec<f64>,
    hal: Vec<f64>,
}

impl Durations {
    fn of(traj: &[TrajSample], peer: &PeerResult) -> Self {
        let us = |ns: i128| ns as f64 / 1e3;
        let col = |f: &dyn Fn(&TrajSample) -> i128| -> Vec<f64> {
            traj.iter().map(|s| us(f(s))).collect()
        };
        let i = |v: u64| i128::from(v);
        Self {
            total: col(&|s| i(s.tick_write) - i(s.published)),
            recv: col(&|s| i(s.timing.received_ns) - i(s.published)),
            check: col(&|s| i(s.timing.checked_ns) - i(s.timing.received_ns)),
            hand: col(&|s| i(s.timing.handed_ns) - i(s.timing.checked_ns)),
            cmd: col(&|s| i(s.tick_write) - i(s.timing.handed_ns)),
            tick_start: col(&|s| i(s.tick_read) - i(s.timing.handed_ns)),
            ack: col(&|s| i(s.ack_seen) - i(s.published)),
            tick: col(&|s| i(s.tick_write) - i(s.tick_read)),
            started: col(&|s| i(s.started_seen) - i(s.published)),
            hal: us_of(&peer.latencies_ns),
        }
    }

    /// The distributions to draw, named and titled.
    fn distributions(self) -> Vec<Distribution> {
        vec![
            Distribution::new(
                "e2e-planner-to-command",
                "planner publish -> first joint command (control thread)",
                self.total,
            ),
            Distribution::new(
                "e2e-publish-to-io-received",
                "publish -> control io thread received",
                self.recv,
            ),
            Distribution::new(
                "e2e-io-received-to-checked",
                "io received -> check done",
                self.check,
            ),
            Distribution::new(
                "e2e-checked-to-handed",
                "check done -> in the control thread's queue",
                self.hand,
            ),
            Distribution::new(
                "e2e-handed-to-command",
                "in the queue -> first joint command written",
                self.cmd,
            ),
            Distribution::new(
                "e2e-handed-to-tick-start",
                "in the queue -> HAL read of the tick taking it (signed)",
                self.tick_start,
            ),
            Distribution::new(
                "e2e-publish-to-ack",
                "publish -> acknowledgement seen (planner side)",
                self.ack,
            ),
            Distribution::new(
                "e2e-started-tick-read-to-write",
                "Started tick: HAL read -> HAL write",
                self.tick,
            ),
            Distribution::new(
                "e2e-publish-to-started-status",
                "publish -> Started status seen (planner side)",
                self.started,
            ),
            Distribution::new(
                "e2e-hal-to-subscriber",
                "HAL read stamp -> subscriber in another process",
                self.hal,
            ),
        ]
    }
}

/// The timed trajectories, the peer's result and the trajectories whose start was not seen.
type Measured = (Vec<TrajSample>, PeerResult, u64);

/// The planner side's ports on the control node's services (fields in the order they are
/// dropped: the ports before their node).
struct PlannerSide {
    wake_control: iceoryx2::port::notifier::Notifier<Svc>,
    publisher: Publisher<Svc, TrajectoryMsg, ()>,
    traj_service: crate::runtime::ipc::Service<TrajectoryMsg>,
    timings: Inlet<TrajectoryTimingMsg>,
    acks: Inlet<TrajectoryAckMsg>,
    status: Inlet<ControlStatusMsg>,
    joints: Subscriber<Svc, JointStateMsg, ()>,
    _node: iceoryx2::node::Node<Svc>,
}

/// What was seen of one trajectory: its acknowledgement, its `Started` status (tick and when)
/// and its timing, each once it came.
#[derive(Default)]
struct Sightings {
    ack_seen: Option<u64>,
    timing: Option<TrajectoryTimingMsg>,
    started: Option<(u64, u64)>,
    /// A status showed the trajectory started without its `Started` event (dropped).
    seen_without_event: bool,
}

impl PlannerSide {
    fn open(names: &Names) -> Result<Self, BenchError> {
        let node = create_node(names, "bench-planner").map_err(|e| setup_err(&e))?;
        let joints = open_topic::<JointStateMsg>(&node, names, topics::JOINT_STATE)
            .map_err(|e| setup_err(&e))?
            .subscriber_builder()
            .buffer_size(topics::JOINT_STATE.qos().buffer)
            .create()
            .map_err(|e| setup_err(&format!("joint_state subscriber: {e:?}")))?;
        let status = Inlet::<ControlStatusMsg>::create(&node, names, topics::CONTROL_STATUS, None)
            .map_err(|e| setup_err(&e))?;
        let acks = Inlet::<TrajectoryAckMsg>::create(&node, names, topics::TRAJECTORY_ACK, None)
            .map_err(|e| setup_err(&e))?;
        let timings =
            Inlet::<TrajectoryTimingMsg>::create(&node, names, topics::TRAJECTORY_TIMING, None)
                .map_err(|e| setup_err(&e))?;
        let traj_service = open_topic::<TrajectoryMsg>(&node, names, topics::TRAJECTORY)
            .map_err(|e| setup_err(&e))?;
        let publisher = traj_service
            .publisher_builder()
            .create()
            .map_err(|e| setup_err(&format!("trajectory publisher: {e:?}")))?;
        let wake_control =
            notifier(&node, names, topics::TRAJECTORY.path()).map_err(|e| setup_err(&e))?;
        Ok(Self {
            wake_control,
            publisher,
            traj_service,
            timings,
            acks,
            status,
            joints,
            _node: node,
        })
    }

    /// Takes the joint states queued so far, keeping the newest in `latest`.
    fn take_joints(&self, latest: &mut Option<JointStateMsg>) {
        while let Ok(Some(s)) = self.joints.receive() {
            *latest = Some(*s.payload());
        }
    }

    /// Waits for the control node's first joint state (the newest one) and its trajectory
    /// subscriber.
    fn wait_ready(
        &self,
        names: &Names,
        shutdown: &Shutdown,
    ) -> Result<Option<JointStateMsg>, BenchError> {
        let mut latest: Option<JointStateMsg> = None;
        let wait = Duration::from_secs(30);
        wait_until(
            names,
            "the control node's joint state",
            wait,
            shutdown,
            || {
                self.take_joints(&mut latest);
                latest.is_some()
            },
        )
        .map_err(|e| setup_err(&e))?;
        wait_until(
            names,
            "the control node's trajectory subscriber",
            wait,
            shutdown,
            || self.traj_service.dynamic_config().number_of_subscribers() > 0,
        )
        .map_err(|e| setup_err(&e))?;
        Ok(latest)
    }

    /// Publishes `traj` and wakes the control node; the wall clock just before the send.
    fn publish(&self, traj: &Trajectory) -> Result<u64, BenchError> {
        let msg = TrajectoryMsg::from_trajectory(traj, AfterTrajectory::Hold);
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| setup_err(&format!("trajectory loan: {e:?}")))?;
        let published = MonotonicClock::read_ns();
        sample
            .write_payload(msg)
            .send()
            .map_err(|e| setup_err(&format!("trajectory send: {e:?}")))?;
        let _ = self.wake_control.notify();
        Ok(published)
    }

    /// Looks once at the timings, acknowledgements and statuses for trajectory `seq`.
    fn look(&self, seq: u64, seen: &mut Sightings) -> Result<(), BenchError> {
        while let Ok(Some(s)) = self.timings.receive() {
            if s.payload().seq == seq {
                seen.timing = Some(*s.payload());
            }
        }
        while let Ok(Some(s)) = self.acks.receive() {
            let m = *s.payload();
            if m.seq == seq {
                if m.accepted == 0 {
                    return Err(setup_err(&format!(
                        "the control node refused trajectory {seq} (reason code {})",
                        m.reject_code
                    )));
                }
                seen.ack_seen.get_or_insert(MonotonicClock::read_ns());
            }
        }
        while let Ok(Some(s)) = self.status.receive() {
            let m = *s.payload();
            if m.event == EventCode::Started as u32 && m.event_seq == seq {
                seen.started
                    .get_or_insert((m.tick, MonotonicClock::read_ns()));
            } else if m.last_rejected_seq == seq {
                return Err(setup_err(&format!(
                    "the control loop rejected trajectory {seq} (reason code {})",
                    m.reject_code
                )));
            } else if m.last_started_seq >= seq && seen.started.is_none() {
                seen.seen_without_event = true;
            }
        }
        Ok(())
    }

    /// Watches trajectory `seq` until its acknowledgement, its timing and its start have been
    /// seen (or its start is known to have been missed), for at most 10 s; `pause` between looks.
    fn await_started(
        &self,
        seq: u64,
        shutdown: &Shutdown,
        pause: &dyn Fn(),
    ) -> Result<Sightings, BenchError> {
        let mut seen = Sightings::default();
        let deadline = Instant::now() + Duration::from_secs(10);
        while seen.ack_seen.is_none()
            || seen.timing.is_none()
            || (seen.started.is_none() && !seen.seen_without_event)
        {
            self.look(seq, &mut seen)?;
            if Instant::now() > deadline {
                return Err(setup_err(&format!(
                    "trajectory {seq}: no {} within 10 s",
                    if seen.ack_seen.is_none() {
                        "acknowledgement"
                    } else if seen.timing.is_none() {
                        "timing"
                    } else {
                        "Started status"
                    }
                )));
            }
            if shutdown.is_requested() {
                return Err(setup_err(&"shut down"));
            }
            pause();
        }
        Ok(seen)
    }
}

/// Both measurements, against the running control node of `names`.
fn measure(
    a: &E2eArgs,
    names: &Names,
    shutdown: &Shutdown,
    stamps: &Stamps,
    ik: &IkSolver,
    q_home: &JointVec,
    launcher: &E2eLauncher,
) -> Result<Measured, BenchError> {
    tight_timer_slack();
    let side = PlannerSide::open(names)?;
    // Between looks at the subscribers: sleep on their listeners, or poll.
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| setup_err(&format!("WaitSet: {e:?}")))?;
    let listeners = [
        side.acks.listener(),
        side.status.listener(),
        side.timings.listener(),
    ];
    let mut guards = Vec::new();
    if !a.poll {
        for l in listeners {
            guards.push(
                waitset
                    .attach_notification(l)
                    .map_err(|e| setup_err(&format!("WaitSet attach: {e:?}")))?,
            );
        }
    }
    let pause = || {
        if a.poll {
            std::thread::sleep(Duration::from_micros(a.poll_us));
        } else {
            let _ = waitset.wait_and_process_once_with_timeout(
                |_| CallbackProgression::Stop,
                Duration::from_millis(20),
            );
            for l in listeners {
                let _ = take_pending(l);
            }
        }
    };
    let mut latest = side.wait_ready(names, shutdown)?;
    let (out, missed) =
        time_trajectories(a, &side, shutdown, stamps, ik, q_home, &pause, &mut latest)?;
    drop(guards);
    let peer = run_peer_process(a, names, launcher)?;
    Ok((out, peer, missed))
}

/// The planner-to-command measurement: `a.samples` trajectories of 1 cm, each sent once the
/// previous one has started, after a random 0.3 to 2.3 ms pause; the samples and the number
/// of trajectories whose start was not seen.
#[allow(clippy::too_many_arguments)]
fn time_trajectories(
    a: &E2eArgs,
    side: &PlannerSide,
    shutdown: &Shutdown,
    stamps: &Stamps,
    ik: &IkSolver,
    q_home: &JointVec,
    pause: &dyn Fn(),
    latest: &mut Option<JointStateMsg>,
) -> Result<(Vec<TrajSample>, u64), BenchError> {
    let kin = ik.kinematics();
    let home = kin.pusher_position(q_home);
    let yaw = kin.tool_yaw_rad(q_home);
    let mut jitter = Jitter(0x9E37_79B9_7F4A_7C15 ^ u64::from(std::process::id()));
    let mut out = Vec::with_capacity(usize::try_from(a.samples).unwrap_or(0));
    let mut missed = 0u64;
    let mut seq = 0u64;
    while (out.len() as u64) < a.samples {
        if missed > a.samples {
            return Err(setup_err(&format!(
                "{missed} Started events were not seen: the status relay is dropping"
            )));
        }
        seq += 1;
        std::thread::sleep(Duration::from_secs_f64(
            0.3e-3 + 2.0e-3 * jitter.next_unit(),
        ));
        side.take_joints(latest);
        while let Ok(Some(_)) = side.status.receive() {}
        while let Ok(Some(_)) = side.acks.receive() {}
        while let Ok(Some(_)) = side.timings.receive() {}
        let Some(js) = *latest else {
            return Err(setup_err(&"no joint state"));
        };
        let q = js.to_state().q_rad;
        let p = kin.pusher_position(&q);
        // 1 cm along x, towards the start so the pusher never wanders off.
        let dx = if p.x > home.x { -0.01 } else { 0.01 };
        let wp = |x: f64, t_s: f64| CartesianWaypoint {
            x_m: x,
            y_m: p.y,
            z_m: p.z,
            yaw_rad: yaw,
            t_s,
        };
        let traj =
            Trajectory::new(seq, &[wp(p.x, 0.0), wp(p.x + dx, 0.25)]).map_err(|e| setup_err(&e))?;
        let published = side.publish(&traj)?;
        let seen = side.await_started(seq, shutdown, pause)?;
        let (Some(ack_seen), Some((tick, started_seen)), Some(timing)) =
            (seen.ack_seen, seen.started, seen.timing)
        else {
            missed += 1;
            continue;
        };
        let Some((tick_read, tick_write)) = stamps.tick(tick) else {
            missed += 1;
            continue;
        };
        if timing.handed_ns == 0 {
            return Err(setup_err(&format!(
                "trajectory {seq} was acknowledged but its timing says refused"
            )));
        }
        out.push(TrajSample {
            published,
            ack_seen,
            started_seen,
            tick_read,
            tick_write,
            timing,
        });
    }
    Ok((out, missed))
}

/// Starts the peer process on `names` and reads its result.
fn run_peer_process(
    a: &E2eArgs,
    names: &Names,
    launcher: &E2eLauncher,
) -> Result<PeerResult, BenchError> {
    let child = Command::new(&launcher.program)
        .args(&launcher.args)
        .args([
            "--instance",
            names.instance(),
            "--samples",
            &a.samples.to_string(),
            "--poll-us",
            &a.poll_us.to_string(),
        ])
        .args(a.poll.then_some("--poll"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| peer_err(&format!("cannot start {}: {e}", launcher.program.display())))?;
    let out = child.wait_with_output().map_err(|e| peer_err(&e))?;
    if !out.status.success() {
        return Err(peer_err(&format!(
            "the peer process failed ({})",
            out.status
        )));
    }
    serde_json::from_slice(&out.stdout)
        .map_err(|e| peer_err(&format!("the peer's answer is not readable: {e}")))
}

/// The peer: times `samples` joint states of `instance` from their HAL stamp to their arrival
/// here, then prints a [`PeerResult`] as JSON on stdout.
///
/// # Errors
/// [`BenchError`] when the services cannot be opened or no joint state comes in time.
pub fn run_e2e_peer(p: &E2ePeerArgs) -> Result<PeerResult, BenchError> {
    tight_timer_slack();
    let names = Names::new(&p.instance).map_err(|e| setup_err(&e))?;
    let node = create_node(&names, "bench-peer").map_err(|e| setup_err(&e))?;
    let joints = Inlet::<JointStateMsg>::create(&node, &names, topics::JOINT_STATE, None)
        .map_err(|e| setup_err(&e))?;
    let poll = Duration::from_micros(p.poll_us);
    let start = MonotonicClock::read_ns();
    let mut out = Vec::with_capacity(usize::try_from(p.samples).unwrap_or(0));
    let mut seen = 0u64;
    let mut last_tick: Option<u64> = None;
    let mut lost = 0u64;
    // Ten seconds for the first sample, then two per sample at most.
    let give_up = Instant::now() + Duration::from_secs(10) + Duration::from_millis(2 * p.samples);
    while (out.len() as u64) < p.samples {
        loop {
            let s = match joints.receive() {
                Ok(Some(s)) => *s.payload(),
                Ok(None) => break,
                Err(e) => return Err(peer_err(&format!("receive: {e:?}"))),
            };
            let now = MonotonicClock::read_ns();
            // The topic's history (published before this subscriber existed) is not timed.
            if s.stamp_ns < start {
                continue;
            }
            seen += 1;
            if seen <= p.warmup {
                last_tick = Some(s.tick);
                continue;
            }
            if let Some(t) = last_tick {
                lost += s.tick.saturating_sub(t + 1);
            }
            last_tick = Some(s.tick);
            if (out.len() as u64) < p.samples {
                out.push(now.saturating_sub(s.stamp_ns));
            }
        }
        if Instant::now() > give_up {
            return Err(peer_err(&format!(
                "only {} joint states on {} in time",
                out.len(),
                names.path(topics::JOINT_STATE)
            )));
        }
        if p.poll {
            std::thread::sleep(poll);
        } else {
            // Woken by the control node's io thread after each batch of joint states.
            joints.wait(Duration::from_millis(20));
        }
    }
    Ok(PeerResult {
        latencies_ns: out,
        lost,
    })
}

/// Prints the table of `r`.
pub fn print_table(r: &E2eReport) {
    println!(
        "end to end, {} samples each, control at {:.0} Hz ({}), {} CPUs; microseconds",
        r.samples,
        1e6 / r.period_us,
        r.pacing,
        r.cpus
    );
    println!(
        "{:<46} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "path", "n", "p50", "p90", "p99", "p99.9", "max"
    );
    let row = |name: &str, s: &Summary| {
        println!(
            "{:<46} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            name, s.samples, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us
        );
    };
    row(
        "planner publish -> first joint command",
        &r.planner_to_command,
    );
    row("  publish -> io thread received", &r.publish_to_io_received);
    row("  io received -> checked", &r.io_received_to_checked);
    row(
        "  checked -> handed to control thread",
        &r.checked_to_handed,
    );
    row("  handed -> first joint command", &r.handed_to_command);
    row(
        "    handed -> next tick's HAL read (signed)",
        &r.handed_to_tick_start,
    );
    row("  publish -> ack seen (planner side)", &r.publish_to_ack);
    row(
        "  Started tick: HAL read -> write",
        &r.started_tick_read_to_write,
    );
    row(
        "  publish -> Started status seen",
        &r.publish_to_started_status,
    );
    row(
        "HAL stamp -> subscriber in another process",
        &r.hal_to_subscriber,
    );
    println!(
        "lost joint states {}, Started not seen {}, ticks {}, overruns {}, statuses dropped {}",
        r.hal_lost, r.started_missed, r.ticks, r.overruns, r.statuses_dropped
    );
    println!(
        "scheduling     control thread: {} ({})",
        r.control_sched, r.control_rt
    );
    println!("               {}", r.other_threads);
    if r.wait == "poll" {
        println!(
            "waiting        planner side and peer poll every {} us; control spin {} us",
            r.poll_us, r.spin_us
        );
    } else {
        println!(
            "waiting        planner side and peer sleep on iceoryx2 listeners; control spin {} us",
            r.spin_us
        );
    }
    println!("{}", r.note);
}

/// `slp bench e2e` as the CLI runs it: 0, 2 for bad input, 3 when the benchmark fails.
#[must_use]
pub fn main(a: &E2eArgs) -> ExitCode {
    // The control node's log lines (one per accepted trajectory) are not the benchmark's output.
    crate::runtime::nodes::set_quiet(true);
    if let Err(e) = validate(a) {
        eprintln!("slp bench e2e: {e}");
        return ExitCode::from(2);
    }
    let run = match E2eLauncher::this_executable().and_then(|l| run_e2e(a, &l)) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("slp bench e2e: {e}");
            return ExitCode::from(3);
        }
    };
    if let Err(code) = write_report(a.report.as_deref(), &run.distributions, a.json, "e2e") {
        return code;
    }
    if a.json {
        if let Err(code) = crate::cli::print_json(&run.report) {
            return code;
        }
    } else {
        print_table(&run.report);
    }
    ExitCode::SUCCESS
}

/// `slp bench e2e-peer` as the CLI runs it: prints the result as JSON; 0, or 3 on failure.
#[must_use]
pub fn peer_main(p: &E2ePeerArgs) -> ExitCode {
    match run_e2e_peer(p) {
        Ok(r) => match serde_json::to_string(&r) {
            Ok(s) => {
                println!("{s}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("slp bench e2e-peer: {e}");
                ExitCode::from(3)
            }
        },
        Err(e) => {
            eprintln!("slp bench e2e-peer: {e}");
            ExitCode::from(3)
        }
    }
}
