//! The control node: owns the fixed-rate [`Runner`] over any [`Arm`] and the control services.
//!
//! Three threads:
//! - `slp-control`: the runner. Commands come from [`IpcCommands`] (checked trajectories from
//!   the io thread, control commands straight from iceoryx2, a requested shutdown as `Stop`);
//!   statuses leave through [`RelayedStatus`](crate::runtime::ipc::ports::RelayedStatus). It never waits on another node.
//! - `slp-control-io`: publishes the relayed statuses (joint state, tool pose, control status),
//!   receives trajectories, checks them (`check_trajectory`, milliseconds of IK, so never on the
//!   loop) from the newest measured joints, acknowledges them (with the wall-clock stamps of
//!   receipt, end of check and handoff), and notices a planner that has gone (dead nodes are
//!   cleaned and the publisher count drops). It sleeps on an iceoryx2 WaitSet: woken by the
//!   planner after each trajectory (the `trajectory` event) and, with realtime pacing, by the
//!   control thread after each status ([`RelayWake`]), with a timeout for the heartbeat, the
//!   peer check and the end of the loop (in lockstep, where the loop runs flat out in
//!   simulated time, the timeout is 1 ms and is the statuses' relay period). With two cores
//!   nothing here spins.
//! - the caller's thread, which waits for the runner.

use std::time::{Duration, Instant};

use crossbeam_channel::Sender;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, PortFactory, SignalHandlingMode, WaitSetBuilder};
use slp_control::Controller;
use slp_control::controller::{ControllerConfig, StepOutput, check_trajectory};
use slp_control::ik::IkSolver;
use slp_control::runner::{
    Pacing, RunSummary, Runner, RunnerCommand, RunnerConfig, RunnerStatus, Watchdog,
};
use slp_hal::{Arm, ArmState, Clock, ScaledClock};
use slp_sim::SceneReader;

use super::NodeError;
use crate::runtime::ipc::events::{
    CONTROL_RELAY_EVENT, Inlet, Outlet, RelayWake, listener, take_pending,
};
use crate::runtime::ipc::messages::{
    AfterTrajectory, ControlMode, SimSceneMsg, TrajectoryAckMsg, TrajectoryMsg,
    TrajectoryTimingMsg, reject_code,
};
use crate::runtime::ipc::ports::{
    IpcCommands, IpcStatus, REJECT_MALFORMED, StatusRelay, status_relay,
};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{Names, Shutdown, Svc, create_node, open_topic, wait_until};
use crate::runtime::logs::node_log;
use slp_hal::MonotonicClock;

/// The io thread's longest sleep when nothing wakes it (and its poll period should the WaitSet
/// fail).
const IO_WAIT: Duration = Duration::from_millis(10);
/// The io thread's longest sleep in lockstep, where the control thread does not wake it: the
/// relay period of the statuses (as the poll before the nodes waited on events).
const IO_WAIT_LOCKSTEP: Duration = Duration::from_millis(1);
/// Republish the last status after this long without one (see [`IpcStatus::heartbeat`]).
const HEARTBEAT: Duration = Duration::from_millis(50);
/// How often it looks for dead peers.
const PEER_CHECK: Duration = Duration::from_millis(250);
/// Room for statuses between the control thread and the io thread (seconds at 1 kHz; the io
/// thread may be busy checking a trajectory for tens of milliseconds).
const RELAY_CAPACITY: usize = 8192;

/// What the control node needs besides the arm.
pub struct ControlSetup<K: Clock> {
    /// The loop's clock (the simulator's in lockstep).
    pub clock: K,
    /// IK for the controller and the trajectory check (the check uses a clone).
    pub ik: IkSolver,
    /// Controller settings.
    pub cfg: ControllerConfig,
    /// Runner settings.
    pub runner: RunnerConfig,
    /// The loop's watchdog on the arm.
    pub watchdog: Watchdog,
    /// Lockstep only: how long to wait for the first trajectory before the loop starts (a
    /// lockstep loop waiting would only burn simulated time).
    pub first_trajectory_timeout: Duration,
    /// Lockstep only: freeze simulated time once the arm has settled, until the next command
    /// (see [`Runner::freeze_when_settled`]).
    pub freeze_when_settled: bool,
    /// Simulator only: the world's camera view, published on `sim/scene` for the simulated
    /// camera of the perception node.
    pub scene: Option<SceneReader>,
}

/// What the control node did.
pub struct ControlOutcome<A> {
    /// The arm, deactivated (or halted after a fault).
    pub arm: A,
    /// The runner's summary.
    pub summary: RunSummary,
    /// Wall-clock time of the loop, s.
    pub wall_time_s: f64,
    /// Time scale of the first accepted trajectory (1 = as sent).
    pub time_scale: Option<f64>,
    /// Trajectories accepted by the check.
    pub accepted: u64,
    /// Trajectories refused by the check (or malformed).
    pub refused: u64,
}

/// The io thread's ports and state.
struct Io {
    relay: StatusRelay,
    scene: Option<(SceneReader, Outlet<SimSceneMsg>)>,
    last_scene_ns: Option<u64>,
    trajectory_publishers: Box<dyn Fn() -> usize + Send>,
    ack: Outlet<TrajectoryAckMsg>,
    timing: Outlet<TrajectoryTimingMsg>,
    to_loop: Sender<RunnerCommand>,
    ik: IkSolver,
    cfg: ControllerConfig,
    latest: ArmState,
    node: iceoryx2::node::Node<Svc>,
    names: Names,
    time_scale: Option<f64>,
    accepted: u64,
    refused: u64,
    /// A trajectory came with "stop when idle": the planner leaving is expected.
    mission_over: bool,
}

/// What the io thread sleeps on.
struct IoWake {
    trajectories: Inlet<TrajectoryMsg>,
    relay: Option<Listener<Svc>>,
    /// The longest sleep.
    timeout: Duration,
}

impl Io {
    fn handle_trajectories(&mut self, trajectories: &Inlet<TrajectoryMsg>) {
        loop {
            let msg = match trajectories.receive() {
                Ok(Some(s)) => *s.payload(),
                Ok(None) => return,
                Err(e) => {
                    node_log!("control", "receiving a trajectory failed: {e:?}");
                    return;
                }
            };
            let received_ns = MonotonicClock::read_ns();
            self.check_and_forward(&msg, received_ns);
        }
    }

    fn refuse(&mut self, seq: u64, code: u32, why: &str, received_ns: u64, checked_ns: u64) {
        self.refused += 1;
        node_log!("control", "trajectory {seq} refused: {why}");
        let _ = self.ack.send(TrajectoryAckMsg {
            seq,
            accepted: 0,
            reject_code: code,
            time_scale: 0.0,
            duration_s: 0.0,
        });
        self.send_timing(seq, received_ns, checked_ns, 0);
    }

    /// The stamps of trajectory `seq`, after its acknowledgement (`handed_ns` 0: refused).
    fn send_timing(&self, seq: u64, received_ns: u64, checked_ns: u64, handed_ns: u64) {
        let _ = self.timing.send(TrajectoryTimingMsg {
            seq,
            received_ns,
            checked_ns,
            handed_ns,
            acked_ns: MonotonicClock::read_ns(),
            accepted: u32::from(handed_ns != 0),
            reserved: 0,
        });
    }

    fn check_and_forward(&mut self, msg: &TrajectoryMsg, received_ns: u64) {
        let (traj, after) = match (msg.to_trajectory(), msg.after()) {
            (Ok(t), Ok(a)) => (t, a),
            (Err(e), _) | (_, Err(e)) => {
                let now = MonotonicClock::read_ns();
                return self.refuse(msg.seq, REJECT_MALFORMED, &e.to_string(), received_ns, now);
            }
        };
        let checked = check_trajectory(&self.ik, &self.cfg, traj, &self.latest.q_rad);
        let checked_ns = MonotonicClock::read_ns();
        match checked {
            Ok(checked) => {
                let report = checked.report;
                let mut ok = self
                    .to_loop
                    .try_send(RunnerCommand::Trajectory(checked))
                    .is_ok();
                let handed_ns = MonotonicClock::read_ns();
                if ok && after == AfterTrajectory::StopWhenIdle {
                    ok = self.to_loop.try_send(RunnerCommand::StopWhenIdle).is_ok();
                    self.mission_over = true;
                }
                if !ok {
                    return self.refuse(
                        msg.seq,
                        REJECT_MALFORMED,
                        "the control loop has ended",
                        received_ns,
                        checked_ns,
                    );
                }
                // The ack first, the log line after: the line is off the latency path.
                let _ = self.ack.send(TrajectoryAckMsg {
                    seq: msg.seq,
                    accepted: 1,
                    reject_code: 0,
                    time_scale: report.time_scale,
                    duration_s: report.duration_s,
                });
                self.send_timing(msg.seq, received_ns, checked_ns, handed_ns);
                self.accepted += 1;
                self.time_scale.get_or_insert(report.time_scale);
                node_log!(
                    "control",
                    "trajectory {} accepted: {:.2} s (time scale {:.3}, peak joint \
                         acceleration {:.2} rad/s^2 nominal){}",
                    msg.seq,
                    report.duration_s,
                    report.time_scale,
                    report.peak_acceleration_rad_s2,
                    if after == AfterTrajectory::StopWhenIdle {
                        ", then stop"
                    } else {
                        ""
                    },
                );
            }
            Err(reason) => self.refuse(
                msg.seq,
                reject_code(&reason),
                &reason.to_string(),
                received_ns,
                checked_ns,
            ),
        }
    }

    /// Publishes the simulator's newest camera view when it has changed.
    fn publish_scene(&mut self) {
        let Some((reader, publisher)) = &self.scene else {
            return;
        };
        let Some(tap) = reader.read() else {
            return;
        };
        if self.last_scene_ns == Some(tap.stamp_ns) {
            return;
        }
        if publisher.send(SimSceneMsg::from_tap(&tap)) {
            self.last_scene_ns = Some(tap.stamp_ns);
        }
    }

    /// Runs until the control thread's sink is dropped; returns the publisher for the final
    /// status. Sleeps on `wake` between rounds.
    fn run(mut self, wake: &IoWake) -> (IpcStatus, IoTotals) {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| {
                node_log!(
                    "control",
                    "no WaitSet ({e:?}): the io thread polls every {} ms",
                    IO_WAIT.as_millis(),
                );
            })
            .ok();
        let mut guards = Vec::new();
        if let Some(ws) = &waitset {
            for l in std::iter::once(wake.trajectories.listener()).chain(wake.relay.as_ref()) {
                match ws.attach_notification(l) {
                    Ok(g) => guards.push(g),
                    Err(e) => node_log!("control", "cannot attach a listener: {e:?}"),
                }
            }
        }
        let mut last_peer_check = Instant::now();
        let mut planner_seen = false;
        let mut last_publish = Instant::now();
        loop {
            // Take the notifications first: whatever is sent from now on wakes the next wait.
            let _ = take_pending(wake.trajectories.listener());
            if let Some(l) = &wake.relay {
                let _ = take_pending(l);
            }
            let mut relayed = false;
            let alive = self.relay.drain_with(|s| {
                self.latest = s.state;
                relayed = true;
            });
            if relayed {
                last_publish = Instant::now();
            } else if last_publish.elapsed() >= HEARTBEAT {
                let _ = self.relay.heartbeat();
                last_publish = Instant::now();
            }
            self.handle_trajectories(&wake.trajectories);
            self.publish_scene();
            if last_peer_check.elapsed() >= PEER_CHECK {
                last_peer_check = Instant::now();
                let _ = self.node.try_cleanup_dead_nodes();
                let publishers = (self.trajectory_publishers)();
                if publishers > 0 && !planner_seen {
                    planner_seen = true;
                } else if publishers == 0 && planner_seen {
                    planner_seen = false;
                    if !self.mission_over {
                        node_log!(
                            "control",
                            "the planner left (no publisher on {}); the loop keeps running and holds at the end of the last trajectory",
                            self.names.path(topics::TRAJECTORY),
                        );
                    }
                }
            }
            if !alive {
                break;
            }
            match &waitset {
                Some(ws) if !guards.is_empty() => {
                    let _ = ws.wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Stop,
                        wake.timeout,
                    );
                }
                _ => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        drop(guards);
        let rest = IoTotals {
            time_scale: self.time_scale,
            accepted: self.accepted,
            refused: self.refused,
        };
        (self.relay.into_publisher(), rest)
    }
}

/// What the io thread hands back besides the publisher.
struct IoTotals {
    time_scale: Option<f64>,
    accepted: u64,
    refused: u64,
}

/// Runs the control node over `arm` (configured and active) until the loop stops: by a
/// `StopWhenIdle` after the last trajectory, a `Stop` command, a shutdown (signal or
/// `shutdown.request()`), the tick budget, or an arm fault (the arm is halted).
///
/// # Errors
/// [`NodeError`] when the services cannot be set up, no trajectory arrives in time (lockstep),
/// or the control thread fails.
pub fn run_control<A: Arm + 'static, K: Clock + 'static>(
    mut arm: A,
    setup: ControlSetup<K>,
    names: &Names,
    shutdown: &Shutdown,
) -> Result<ControlOutcome<A>, NodeError> {
    // The loop paces itself at its clock's rate against the wall: real time, or a slowed lab's.
    let rate = setup.clock.wall_rate();
    let pace = ScaledClock::new(rate).ok_or_else(|| NodeError::Setup {
        message: format!("a clock at {rate} times real time cannot pace the control loop"),
    })?;
    let node = create_node(names, "control")?;
    let (to_loop, from_io) = crossbeam_channel::bounded(16);
    let pending = from_io.clone();
    let commands = IpcCommands::new(&node, names, from_io, shutdown.clone())?;
    let publisher = IpcStatus::new(&node, names, setup.ik.kinematics().clone())?;
    let (sink, relay) = status_relay(publisher, RELAY_CAPACITY);
    // Realtime: the control thread wakes the io thread after each status. Lockstep: the loop
    // ticks back to back in simulated time, and waking the io thread per tick would only take
    // the cores from the loop and the other nodes; the io thread relays every IO_WAIT_LOCKSTEP
    // (still woken at once by a trajectory).
    let realtime = setup.runner.pacing != Pacing::Lockstep;
    let (sink, relay_listener, io_wait) = if realtime {
        (
            sink.with_wake(RelayWake::new(&node, names)?),
            Some(listener(&node, names, CONTROL_RELAY_EVENT)?),
            IO_WAIT,
        )
    } else {
        (sink, None, IO_WAIT_LOCKSTEP)
    };
    let io_thread = spawn_io(
        node,
        names,
        &mut arm,
        relay,
        IoSetup {
            scene: setup.scene,
            ik: setup.ik.clone(),
            cfg: setup.cfg,
            to_loop,
            relay_listener,
            io_wait,
        },
    )?;
    let (io_thread, initial) = io_thread;

    if setup.runner.pacing == Pacing::Lockstep {
        let waited = wait_until(
            names,
            &format!(
                "a trajectory on {} (the planner node)",
                names.path(topics::TRAJECTORY)
            ),
            setup.first_trajectory_timeout,
            shutdown,
            || !pending.is_empty() || io_thread.is_finished(),
        );
        if let Err(e) = waited {
            // Let the io thread end: dropping the sink disconnects the relay.
            drop(sink);
            drop(commands);
            let _ = arm.deactivate();
            let _ = io_thread.join();
            return Err(e.into());
        }
    }
    let controller = Controller::new(setup.ik, setup.cfg, &initial.q_rad);
    let wall = Instant::now();
    let handle = Runner::new(arm, setup.clock, controller, setup.runner)
        .with_wall_clock(pace)
        .watchdog(setup.watchdog)
        .freeze_when_settled(setup.freeze_when_settled)
        .spawn(commands, sink)
        .map_err(|e| NodeError::Thread {
            message: e.to_string(),
        })?;
    let joined = handle.join();
    let wall_time_s = wall.elapsed().as_secs_f64();
    let (mut publisher, rest) = io_thread.join().map_err(|_| NodeError::Thread {
        message: "the control io thread panicked".into(),
    })?;
    let (arm, summary) = match joined {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => {
            publisher.finish(ControlMode::Faulted);
            return Err(NodeError::Arm {
                message: e.to_string(),
            });
        }
        Err(_) => {
            publisher.finish(ControlMode::Faulted);
            return Err(NodeError::Thread {
                message: "the control thread panicked".into(),
            });
        }
    };
    publisher.finish(if summary.fault.is_some() {
        ControlMode::Faulted
    } else {
        ControlMode::Stopped
    });
    node_log!(
        "control",
        "loop ended after {} ticks{}",
        summary.ticks,
        match &summary.fault {
            Some(f) => format!(": {f}"),
            None => "; the arm is deactivated".into(),
        },
    );
    Ok(ControlOutcome {
        arm,
        summary,
        wall_time_s,
        time_scale: rest.time_scale,
        accepted: rest.accepted,
        refused: rest.refused,
    })
}

/// What the io thread is built from besides the node, the relay and the arm's first state.
struct IoSetup {
    scene: Option<SceneReader>,
    ik: IkSolver,
    cfg: ControllerConfig,
    to_loop: crossbeam_channel::Sender<RunnerCommand>,
    relay_listener: Option<Listener<Svc>>,
    io_wait: Duration,
}

/// The io thread's handle.
type IoThread = std::thread::JoinHandle<(IpcStatus, IoTotals)>;

/// Reads the arm's first state, publishes it, opens the io thread's ports and starts it; the
/// thread and that state (the check's start).
fn spawn_io<A: Arm>(
    node: iceoryx2::node::Node<Svc>,
    names: &Names,
    arm: &mut A,
    mut relay: StatusRelay,
    io: IoSetup,
) -> Result<(IoThread, ArmState), NodeError> {
    let traj_service = open_topic::<TrajectoryMsg>(&node, names, topics::TRAJECTORY)?;
    let trajectories = Inlet::<TrajectoryMsg>::create(&node, names, topics::TRAJECTORY, None)?;
    let ack = Outlet::<TrajectoryAckMsg>::create(&node, names, topics::TRAJECTORY_ACK)?;
    let timing = Outlet::<TrajectoryTimingMsg>::create(&node, names, topics::TRAJECTORY_TIMING)?;

    // The state the peers see before the first tick, and the check's start.
    let mut initial = ArmState::default();
    arm.read(&mut initial).map_err(|e| NodeError::Arm {
        message: format!("first read of the arm failed: {e}"),
    })?;
    relay.publish_now(&RunnerStatus {
        tick: 0,
        state: initial,
        output: StepOutput::default(),
        overruns: 0,
        event: None,
    });
    let traj_service_for_count = traj_service;
    let scene = match io.scene {
        Some(reader) => Some((
            reader,
            Outlet::<SimSceneMsg>::create(&node, names, topics::SIM_SCENE)?,
        )),
        None => None,
    };
    let state = Io {
        relay,
        scene,
        last_scene_ns: None,
        trajectory_publishers: Box::new(move || {
            traj_service_for_count
                .dynamic_config()
                .number_of_publishers()
        }),
        ack,
        timing,
        to_loop: io.to_loop,
        ik: io.ik,
        cfg: io.cfg,
        latest: initial,
        node,
        names: names.clone(),
        time_scale: None,
        accepted: 0,
        refused: 0,
        mission_over: false,
    };
    node_log!(
        "control",
        "up on slp/{}: publishing joint_state, tool_pose, control/status; waiting for trajectories",
        names.instance(),
    );
    let io_thread = std::thread::Builder::new()
        .name("slp-control-io".into())
        .spawn(move || {
            state.run(&IoWake {
                trajectories,
                relay: io.relay_listener,
                timeout: io.io_wait,
            })
        })
        .map_err(|e| NodeError::Thread {
            message: e.to_string(),
        })?;
    Ok((io_thread, initial))
}
