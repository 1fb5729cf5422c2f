//! `slp bench ipc`: round-trip (ping-pong) latency of slp's real message types through iceoryx2
//! between two threads and between two processes, and through crossbeam-channel between two
//! threads; busy-polling and event-driven (iceoryx2 WaitSet on a Listener, or a blocking
//! `recv`) variants; p50, p90, p99, p99.9 and max of N round trips.
//!
//! Spinning: the busy variants spin on both sides, but only inside the measured loop of the
//! benchmark itself. On a two-core machine two spinning threads take both cores, so these
//! figures are the floor of the transport, not a design to copy: the nodes never spin (the
//! control thread's deadline wait is the only spin in the stack).
//!
//! The second process is `slp bench ipc-peer` (hidden), re-invoked from the running executable.

use std::fmt::Debug;
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{
    CallbackProgression, NodeBuilder, NodeName, PortFactory, ServiceName, SignalHandlingMode,
    SynchronousMultiplexing, WaitSetBuilder, ZeroCopySend, ipc, ipc_threadsafe,
};
use iceoryx2::service::Service;
use iceoryx2::waitset::WaitSet;
use serde::Serialize;
use slp_control::Trajectory;
use slp_hal::{CartesianWaypoint, MonotonicClock};

use crate::runtime::ipc::messages::{AfterTrajectory, JointStateMsg, TrajectoryMsg};
use crate::runtime::ipc::ports::Preloaned;
use crate::runtime::ipc::{Names, quiet_iceoryx2_logs};

use super::error::BenchError;
use super::hist::{Distribution, percentile, us_of, write_report};

/// `slp bench ipc` on the command line: the benchmark's arguments and where to put pictures.
#[derive(clap::Args, Debug, Clone)]
pub struct IpcCmd {
    /// The benchmark's arguments.
    #[command(flatten)]
    pub args: IpcArgs,
    /// Write one histogram PNG per case into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
}
/// `slp bench ipc`.
#[derive(clap::Args, Debug, Clone)]
pub struct IpcArgs {
    /// Round trips measured per case.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub samples: u64,
    /// Round trips before measuring, per case.
    #[arg(long, default_value_t = 1_000)]
    pub warmup: u64,
    /// Print one JSON object on stdout and nothing else.
    #[arg(long)]
    pub json: bool,
    /// Run only the cases whose name contains this text.
    #[arg(long)]
    pub only: Option<String>,
    /// Pin the two threads of the thread cases to CPUs 0 and 1 (as iceoryx2's own benchmark
    /// does), for comparing with it.
    #[arg(long)]
    pub pin: bool,
}

/// Pins the calling thread to `cpu`; returns the previous mask to restore (None if it failed).
fn pin_to(cpu: usize) -> Option<libc::cpu_set_t> {
    // SAFETY: cpu_set_t is plain data; the calls get and set the calling thread's mask.
    unsafe {
        let mut old: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &raw mut old) != 0 {
            return None;
        }
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &raw const set) != 0 {
            return None;
        }
        Some(old)
    }
}

fn restore_affinity(old: Option<libc::cpu_set_t>) {
    if let Some(old) = old {
        // SAFETY: restores a mask read by sched_getaffinity for this thread.
        unsafe {
            libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &raw const old);
        }
    }
}

/// How the echo side waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Wait {
    /// Poll in a loop.
    Busy,
    /// Sleep on an iceoryx2 WaitSet (or a blocking `recv` for crossbeam).
    Event,
}

/// Which message type travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PayloadKind {
    /// [`JointStateMsg`].
    JointState,
    /// [`TrajectoryMsg`] with 64 waypoints.
    Trajectory,
}

/// `slp bench ipc-peer`.
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {
    /// The services' root: `slp/<instance>/bench/...`
    #[arg(long)]
    pub instance: String,
    /// How to wait.
    #[arg(long, value_enum)]
    pub wait: Wait,
    /// The message.
    #[arg(long, value_enum)]
    pub payload: PayloadKind,
    /// What each side does with a message.
    #[arg(long, value_enum, default_value = "transport")]
    pub job: Job,
}
fn iox<E: Debug>(what: &str) -> impl FnOnce(E) -> BenchError + '_ {
    move |e| BenchError::Iceoryx2 {
        what: what.to_owned(),
        message: format!("{e:?}"),
    }
}

/// A message the benchmark can number.
trait Numbered: Copy + Debug + ZeroCopySend + Send + 'static {
    fn make() -> Self;
    fn seq(&self) -> u64;
    fn set_seq(&mut self, seq: u64);
}

impl Numbered for JointStateMsg {
    fn make() -> Self {
        let mut m = Self::default();
        for (i, q) in m.q_rad.iter_mut().enumerate() {
            *q = 0.1 * i as f64;
        }
        m
    }
    fn seq(&self) -> u64 {
        self.tick
    }
    fn set_seq(&mut self, seq: u64) {
        self.tick = seq;
    }
}

impl Numbered for TrajectoryMsg {
    fn make() -> Self {
        let wps: Vec<CartesianWaypoint> = (0..slp_control::interpolator::MAX_WAYPOINTS)
            .map(|i| CartesianWaypoint {
                x_m: 0.4,
                y_m: 0.001 * i as f64,
                z_m: 0.1,
                yaw_rad: 0.0,
                t_s: 0.1 * i as f64,
            })
            .collect();
        match Trajectory::new(0, &wps) {
            Ok(t) => Self::from_trajectory(&t, AfterTrajectory::Hold),
            Err(_) => Self::default(),
        }
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn set_seq(&mut self, seq: u64) {
        self.seq = seq;
    }
}

const STOP: u64 = u64::MAX;

/// What each side does with a message (`--job`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Job {
    /// The job of iceoryx2's own publish-subscribe benchmark, through slp's wrapper: every
    /// sample is loaned and written (the whole message) before the round trip starts
    /// ([`Preloaned`]); on the latency path the sender sets the sequence number in place and
    /// sends, the receiver reads the sequence number in place (zero copy) and checks it.
    Transport,
    /// A node's job: the receiver copies the whole message out of shared memory, the sender
    /// copies a whole message in (the echo sends back what it received). Every byte crosses
    /// between the cores each way.
    Copy,
}

/// One side's iceoryx2 ports (the listener is returned beside them, so a WaitSet can borrow it
/// while the ports send).
struct Ends<S: Service, T: Numbered> {
    _node: Node<S>,
    tx: Preloaned<S, T>,
    rx: Subscriber<S, T, ()>,
    notifier: Notifier<S>,
}

fn service_name(instance: &str, tag: &str, dir: &str) -> Result<ServiceName, BenchError> {
    ServiceName::new(&format!("slp/{instance}/bench/{tag}/{dir}")).map_err(iox("service name"))
}

/// Opens the ping and pong services; `echo` swaps the directions.
fn ends<S: Service, T: Numbered>(
    instance: &str,
    tag: &str,
    echo: bool,
) -> Result<(Ends<S, T>, Listener<S>), BenchError> {
    quiet_iceoryx2_logs();
    let node = NodeBuilder::new()
        .name(
            &NodeName::new(if echo {
                "slp-bench-echo"
            } else {
                "slp-bench-ping"
            })
            .map_err(iox("node name"))?,
        )
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(iox("node"))?;
    let open = |dir: &str| -> Result<_, BenchError> {
        node.service_builder(&service_name(instance, tag, dir)?)
            .publish_subscribe::<T>()
            .history_size(0)
            .subscriber_max_buffer_size(1)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(1)
            .open_or_create()
            .map_err(iox("service"))
    };
    let open_event = |dir: &str| -> Result<_, BenchError> {
        node.service_builder(&service_name(instance, tag, dir)?)
            .event()
            .open_or_create()
            .map_err(iox("event service"))
    };
    let (out, inp) = if echo {
        ("pong", "ping")
    } else {
        ("ping", "pong")
    };
    let tx = open(out)?
        .publisher_builder()
        .create()
        .map_err(iox("publisher"))?;
    let rx = open(inp)?
        .subscriber_builder()
        .create()
        .map_err(iox("subscriber"))?;
    let notifier = open_event(out)?
        .notifier_builder()
        .create()
        .map_err(iox("notifier"))?;
    let listener = open_event(inp)?
        .listener_builder()
        .create()
        .map_err(iox("listener"))?;
    Ok((
        Ends {
            _node: node,
            tx: Preloaned::with_template(tx, T::make()),
            rx,
            notifier,
        },
        listener,
    ))
}

/// A message as received: its sequence number, and with [`Job::Copy`] the whole value.
struct Received<T> {
    seq: u64,
    value: Option<T>,
}

impl<S: Service, T: Numbered> Ends<S, T>
where
    Listener<S>: SynchronousMultiplexing,
{
    /// Sends `seq` (transport: in place into the prepared sample) or `value` (copy).
    fn send(&mut self, seq: u64, value: &T, job: Job, wait: Wait) -> Result<(), BenchError> {
        let ok = match job {
            Job::Transport => self.tx.send_with(|m| m.set_seq(seq)),
            Job::Copy => self.tx.send(*value),
        };
        if !ok {
            return Err(BenchError::Iceoryx2 {
                what: "send".into(),
                message: "loan or send failed".into(),
            });
        }
        if wait == Wait::Event {
            self.notifier.notify().map_err(iox("notify"))?;
        }
        Ok(())
    }

    /// Waits for the next message: polls (busy) or sleeps on `ws` (event).
    fn receive(
        &self,
        job: Job,
        events: Option<(&WaitSet<S>, &Listener<S>)>,
    ) -> Result<Received<T>, BenchError> {
        loop {
            // No pause instruction while busy: iceoryx2's own benchmark polls bare, and a pause
            // costs tens of nanoseconds on the path being measured.
            if let Some(s) = self.rx.receive().map_err(iox("receive"))? {
                let r = match job {
                    Job::Transport => Received {
                        seq: s.payload().seq(),
                        value: None,
                    },
                    Job::Copy => {
                        let v = *s.payload();
                        Received {
                            seq: v.seq(),
                            value: Some(v),
                        }
                    }
                };
                if let Some((_, l)) = events {
                    let _ = l.try_wait(|_| {});
                }
                return Ok(r);
            }
            if let Some((ws, l)) = events {
                ws.wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Stop,
                    Duration::from_secs(5),
                )
                .map_err(iox("wait"))?;
                let _ = l.try_wait(|_| {});
            }
        }
    }
}

/// Runs `f` with the WaitSet the event variant sleeps on (`None` when busy).
fn with_events<S: Service, R>(
    listener: &Listener<S>,
    wait: Wait,
    f: impl FnOnce(Option<(&WaitSet<S>, &Listener<S>)>) -> Result<R, BenchError>,
) -> Result<R, BenchError>
where
    Listener<S>: SynchronousMultiplexing,
{
    match wait {
        Wait::Busy => f(None),
        Wait::Event => {
            let ws = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<S>()
                .map_err(iox("waitset"))?;
            let _guard = ws.attach_notification(listener).map_err(iox("attach"))?;
            f(Some((&ws, listener)))
        }
    }
}

/// The echo loop: answers every ping (with its sequence number, or with the message itself)
/// until the stop message.
fn echo<S: Service, T: Numbered>(
    e: &mut Ends<S, T>,
    listener: &Listener<S>,
    wait: Wait,
    job: Job,
) -> Result<(), BenchError>
where
    Listener<S>: SynchronousMultiplexing,
{
    let template = T::make();
    with_events(listener, wait, |ev| {
        loop {
            let m = e.receive(job, ev)?;
            if m.seq == STOP {
                return Ok(());
            }
            e.send(m.seq, m.value.as_ref().unwrap_or(&template), job, wait)?;
        }
    })
}

/// The ping loop: `warmup + samples` round trips, the last `samples` timed (ns).
fn ping<S: Service, T: Numbered>(
    e: &mut Ends<S, T>,
    listener: &Listener<S>,
    wait: Wait,
    job: Job,
    warmup: u64,
    samples: u64,
) -> Result<Vec<u64>, BenchError>
where
    Listener<S>: SynchronousMultiplexing,
{
    let mut out = Vec::with_capacity(usize::try_from(samples).unwrap_or(0));
    let mut m = T::make();
    with_events(listener, wait, |ev| {
        for i in 0..warmup + samples {
            m.set_seq(i);
            let t0 = MonotonicClock::read_ns();
            e.send(i, &m, job, wait)?;
            while e.receive(job, ev)?.seq != i {}
            let dt = MonotonicClock::read_ns().saturating_sub(t0);
            if i >= warmup {
                out.push(dt);
            }
        }
        m.set_seq(STOP);
        e.send(STOP, &m, job, wait)
    })?;
    Ok(out)
}

fn iceoryx2_threads<S: Service, T: Numbered>(
    instance: &str,
    tag: &str,
    wait: Wait,
    job: Job,
    a: &IpcArgs,
) -> Result<Vec<u64>, BenchError>
where
    Listener<S>: SynchronousMultiplexing,
{
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), BenchError>>();
    let inst = instance.to_owned();
    let tag2 = tag.to_owned();
    let pin = a.pin;
    let echo_thread = std::thread::Builder::new()
        .name("slp-bench-echo".into())
        .spawn(move || -> Result<(), BenchError> {
            if pin {
                let _ = pin_to(1);
            }
            let (mut e, l) = match ends::<S, T>(&inst, &tag2, true) {
                Ok(e) => e,
                Err(err) => {
                    let _ = ready_tx.send(Err(err.clone()));
                    return Err(err);
                }
            };
            let _ = ready_tx.send(Ok(()));
            echo(&mut e, &l, wait, job)
        })
        .map_err(|e| BenchError::Peer {
            message: e.to_string(),
        })?;
    let peer_err = |m: String| BenchError::Peer { message: m };
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .map_err(|e| peer_err(e.to_string()))??;
    let (mut e, l) = ends::<S, T>(instance, tag, false)?;
    let old = if a.pin { pin_to(0) } else { None };
    let r = ping(&mut e, &l, wait, job, a.warmup, a.samples);
    restore_affinity(old);
    let joined = echo_thread
        .join()
        .map_err(|_| peer_err("echo thread panicked".into()))?;
    let r = r?;
    joined?;
    Ok(r)
}

/// How the second process is started.
#[derive(Debug, Clone)]
pub struct PeerLauncher {
    /// The executable.
    pub program: PathBuf,
    /// Arguments before the peer's own (`--instance ... --wait ... --payload ... --job ...`).
    pub args: Vec<String>,
    /// Append the peer's own arguments; without, the peer reads them from the environment
    /// variable `SLP_BENCH_PEER` (`"<instance> <wait> <payload> <job>"`), which is always set.
    pub append_peer_args: bool,
}

const fn wait_arg(w: Wait) -> &'static str {
    match w {
        Wait::Busy => "busy",
        Wait::Event => "event",
    }
}

const fn payload_arg(p: PayloadKind) -> &'static str {
    match p {
        PayloadKind::JointState => "joint-state",
        PayloadKind::Trajectory => "trajectory",
    }
}

const fn job_arg(j: Job) -> &'static str {
    match j {
        Job::Transport => "transport",
        Job::Copy => "copy",
    }
}

impl PeerLauncher {
    /// This executable with `bench ipc-peer`.
    ///
    /// # Errors
    /// When the running executable's path is unknown.
    pub fn this_executable() -> Result<Self, BenchError> {
        Ok(Self {
            program: std::env::current_exe().map_err(|e| BenchError::Peer {
                message: format!("cannot find this executable: {e}"),
            })?,
            args: vec!["bench".into(), "ipc-peer".into()],
            append_peer_args: true,
        })
    }

    fn spawn(
        &self,
        instance: &str,
        wait: Wait,
        payload: PayloadKind,
        job: Job,
    ) -> Result<Child, BenchError> {
        let (w, p, j) = (wait_arg(wait), payload_arg(payload), job_arg(job));
        let mut cmd = Command::new(&self.program);
        cmd.args(&self.args);
        if self.append_peer_args {
            cmd.args([
                "--instance",
                instance,
                "--wait",
                w,
                "--payload",
                p,
                "--job",
                j,
            ]);
        }
        cmd.env("SLP_BENCH_PEER", format!("{instance} {w} {p} {j}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| BenchError::Peer {
                message: format!("cannot start {}: {e}", self.program.display()),
            })
    }
}

/// The peer's arguments from `SLP_BENCH_PEER` (`"<instance> <wait> <payload> <job>"`), if set
/// and well formed.
#[must_use]
pub fn peer_args_from_env() -> Option<PeerArgs> {
    parse_peer_args(&std::env::var("SLP_BENCH_PEER").ok()?)
}

/// [`peer_args_from_env`] on a given text; None unless it is four known words.
#[must_use]
pub fn parse_peer_args(v: &str) -> Option<PeerArgs> {
    let mut it = v.split_whitespace();
    let instance = it.next()?.to_owned();
    let wait = match it.next()? {
        "busy" => Wait::Busy,
        "event" => Wait::Event,
        _ => return None,
    };
    let payload = match it.next()? {
        "joint-state" => PayloadKind::JointState,
        "trajectory" => PayloadKind::Trajectory,
        _ => return None,
    };
    let job = match it.next()? {
        "transport" => Job::Transport,
        "copy" => Job::Copy,
        _ => return None,
    };
    if it.next().is_some() {
        return None;
    }
    Some(PeerArgs {
        instance,
        wait,
        payload,
        job,
    })
}

/// The echo side in this process (what `slp bench ipc-peer` runs).
///
/// # Errors
/// [`BenchError`].
pub fn run_peer(p: &PeerArgs) -> Result<(), BenchError> {
    let tag = tag_of(p.payload, p.wait, p.job, true);
    type Ts = ipc_threadsafe::Service;
    match p.payload {
        PayloadKind::JointState => {
            let (mut e, l) = ends::<Ts, JointStateMsg>(&p.instance, &tag, true)?;
            echo(&mut e, &l, p.wait, p.job)
        }
        PayloadKind::Trajectory => {
            let (mut e, l) = ends::<Ts, TrajectoryMsg>(&p.instance, &tag, true)?;
            echo(&mut e, &l, p.wait, p.job)
        }
    }
}

fn tag_of(payload: PayloadKind, wait: Wait, job: Job, process: bool) -> String {
    format!(
        "{}-{}-{}-{}",
        if process { "proc" } else { "thread" },
        match payload {
            PayloadKind::JointState => "js",
            PayloadKind::Trajectory => "traj",
        },
        wait_arg(wait),
        job_arg(job)
    )
}

fn iceoryx2_processes<T: Numbered>(
    instance: &str,
    payload: PayloadKind,
    wait: Wait,
    job: Job,
    a: &IpcArgs,
    launcher: &PeerLauncher,
) -> Result<Vec<u64>, BenchError> {
    let tag = tag_of(payload, wait, job, true);
    let (mut e, l) = ends::<ipc_threadsafe::Service, T>(instance, &tag, false)?;
    let mut child = launcher.spawn(instance, wait, payload, job)?;
    // The peer is ready when its subscriber, publisher and listener are there.
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc_threadsafe::Service>()
        .map_err(iox("node"))?;
    let ping_svc = node
        .service_builder(&service_name(instance, &tag, "ping")?)
        .publish_subscribe::<T>()
        .open()
        .map_err(iox("open ping"))?;
    let ping_ev = node
        .service_builder(&service_name(instance, &tag, "ping")?)
        .event()
        .open()
        .map_err(iox("open ping event"))?;
    let start = std::time::Instant::now();
    while ping_svc.dynamic_config().number_of_subscribers() < 1
        || ping_ev.dynamic_config().number_of_listeners() < 1
    {
        if let Ok(Some(status)) = child.try_wait() {
            return Err(BenchError::Peer {
                message: format!("the peer process exited early ({status})"),
            });
        }
        if start.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            return Err(BenchError::Peer {
                message: "the peer process did not connect within 20 s".into(),
            });
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    // The pong publisher may come a moment after the ping subscriber.
    std::thread::sleep(Duration::from_millis(20));
    let r = ping(&mut e, &l, wait, job, a.warmup, a.samples);
    if r.is_err() {
        let _ = child.kill();
    }
    let status = child.wait().map_err(|e| BenchError::Peer {
        message: e.to_string(),
    })?;
    let r = r?;
    if !status.success() {
        return Err(BenchError::Peer {
            message: format!("the peer process failed ({status})"),
        });
    }
    Ok(r)
}

fn crossbeam_threads<T: Numbered>(wait: Wait, a: &IpcArgs) -> Result<Vec<u64>, BenchError> {
    let (ping_tx, ping_rx) = crossbeam_channel::bounded::<T>(1);
    let (pong_tx, pong_rx) = crossbeam_channel::bounded::<T>(1);
    let recv = move |rx: &crossbeam_channel::Receiver<T>| -> Option<T> {
        match wait {
            Wait::Busy => loop {
                match rx.try_recv() {
                    Ok(m) => return Some(m),
                    Err(crossbeam_channel::TryRecvError::Empty) => {}
                    Err(crossbeam_channel::TryRecvError::Disconnected) => return None,
                }
            },
            Wait::Event => rx.recv().ok(),
        }
    };
    let echo_thread = std::thread::Builder::new()
        .name("slp-bench-echo".into())
        .spawn(move || {
            while let Some(m) = recv(&ping_rx) {
                if m.seq() == STOP || pong_tx.send(m).is_err() {
                    return;
                }
            }
        })
        .map_err(|e| BenchError::Peer {
            message: e.to_string(),
        })?;
    let mut out = Vec::with_capacity(usize::try_from(a.samples).unwrap_or(0));
    let mut m = T::make();
    let lost = || BenchError::Peer {
        message: "the echo thread ended".into(),
    };
    for i in 0..a.warmup + a.samples {
        m.set_seq(i);
        let t0 = MonotonicClock::read_ns();
        ping_tx.send(m).map_err(|_| lost())?;
        let back = recv(&pong_rx).ok_or_else(lost)?;
        let dt = MonotonicClock::read_ns().saturating_sub(t0);
        if back.seq() != i {
            return Err(lost());
        }
        if i >= a.warmup {
            out.push(dt);
        }
    }
    m.set_seq(STOP);
    let _ = ping_tx.send(m);
    echo_thread.join().map_err(|_| lost())?;
    Ok(out)
}

/// One case's figures, microseconds.
#[derive(Debug, Clone, Serialize)]
pub struct CaseReport {
    /// Case name.
    pub name: String,
    /// "iceoryx2" or "crossbeam".
    pub transport: &'static str,
    /// iceoryx2 service flavour ("ipc_threadsafe" is what the slp nodes use).
    pub flavour: &'static str,
    /// "threads" or "processes".
    pub between: &'static str,
    /// Busy-polling or event-driven.
    pub wait: Wait,
    /// The message.
    pub payload: PayloadKind,
    /// What each side does with it: `transport` (iceoryx2's own benchmark's job: sequence
    /// number set and read in place, the rest written before the round trip) or `copy` (the
    /// whole message copied out and back in; crossbeam always moves the whole value).
    pub job: Job,
    /// Its size, bytes.
    pub payload_bytes: usize,
    /// Round trips measured.
    pub samples: usize,
    /// Smallest, us.
    pub min_us: f64,
    /// Mean, us.
    pub mean_us: f64,
    /// Median, us.
    pub p50_us: f64,
    /// 90th percentile, us.
    pub p90_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// 99.9th percentile, us.
    pub p999_us: f64,
    /// Largest, us.
    pub max_us: f64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct IpcReport {
    /// Round trips per case.
    pub samples: u64,
    /// Warm-up round trips per case.
    pub warmup: u64,
    /// CPUs online.
    pub cpus: usize,
    /// What spins where.
    pub note: &'static str,
    /// The cases.
    pub cases: Vec<CaseReport>,
}

/// The figures of one case's round trips `ns` (nearest-rank percentiles, as every benchmark).
fn summarise(c: &Case<'_>, mut ns: Vec<u64>) -> CaseReport {
    let Case {
        name,
        transport,
        flavour,
        between,
        wait,
        payload,
        job,
        ..
    } = *c;
    ns.sort_unstable();
    let n = ns.len();
    let us = us_of(&ns);
    let q = |p: f64| percentile(&us, p);
    CaseReport {
        name: name.to_owned(),
        transport,
        flavour,
        between,
        wait,
        payload,
        job,
        payload_bytes: match payload {
            PayloadKind::JointState => size_of::<JointStateMsg>(),
            PayloadKind::Trajectory => size_of::<TrajectoryMsg>(),
        },
        samples: n,
        min_us: us.first().copied().unwrap_or(0.0),
        mean_us: if n == 0 {
            0.0
        } else {
            ns.iter().map(|v| *v as f64).sum::<f64>() / n as f64 / 1e3
        },
        p50_us: q(0.5),
        p90_us: q(0.9),
        p99_us: q(0.99),
        p999_us: q(0.999),
        max_us: us.last().copied().unwrap_or(0.0),
    }
}

/// One benchmark case: how to run it and how to label it.
struct Case<'a> {
    name: &'static str,
    transport: &'static str,
    flavour: &'static str,
    between: &'static str,
    wait: Wait,
    payload: PayloadKind,
    job: Job,
    run: Box<dyn Fn() -> Result<Vec<u64>, BenchError> + 'a>,
}

impl<'a> Case<'a> {
    fn new(
        name: &'static str,
        flavour: &'static str,
        between: &'static str,
        wait: Wait,
        payload: PayloadKind,
        job: Job,
        run: impl Fn() -> Result<Vec<u64>, BenchError> + 'a,
    ) -> Self {
        Self {
            name,
            transport: "iceoryx2",
            flavour,
            between,
            wait,
            payload,
            job,
            run: Box::new(run),
        }
    }

    fn crossbeam(
        name: &'static str,
        wait: Wait,
        run: impl Fn() -> Result<Vec<u64>, BenchError> + 'a,
    ) -> Self {
        Self {
            name,
            transport: "crossbeam",
            flavour: "-",
            between: "threads",
            wait,
            payload: PayloadKind::JointState,
            job: Job::Copy,
            run: Box::new(run),
        }
    }
}

/// Runs every case (or those matching `--only`), the second process started by `launcher`.
///
/// # Errors
/// [`BenchError`] from the first case that fails.
pub fn run_ipc(a: &IpcArgs, launcher: &PeerLauncher) -> Result<IpcReport, BenchError> {
    run_ipc_with_samples(a, launcher).map(|(r, _)| r)
}

/// Every case, named and labelled, each running against the instance `i` with `a`'s counts.
fn cases<'a>(i: &'a str, a: &'a IpcArgs, launcher: &'a PeerLauncher) -> Vec<Case<'a>> {
    type Ts = ipc_threadsafe::Service;
    type St = ipc::Service;
    use Job::{Copy as Cp, Transport as Tp};
    use PayloadKind::{JointState as Js, Trajectory as Tr};
    use Wait::{Busy, Event};
    let ts = "ipc_threadsafe";
    vec![
        Case::new(
            "iceoryx2 threads busy joint_state",
            ts,
            "threads",
            Busy,
            Js,
            Tp,
            move || iceoryx2_threads::<Ts, JointStateMsg>(i, "t-ts-js-busy", Busy, Tp, a),
        ),
        Case::new(
            "iceoryx2 threads busy joint_state copy",
            ts,
            "threads",
            Busy,
            Js,
            Cp,
            move || iceoryx2_threads::<Ts, JointStateMsg>(i, "t-ts-js-busy-copy", Busy, Cp, a),
        ),
        Case::new(
            "iceoryx2 threads busy trajectory",
            ts,
            "threads",
            Busy,
            Tr,
            Tp,
            move || iceoryx2_threads::<Ts, TrajectoryMsg>(i, "t-ts-traj-busy", Busy, Tp, a),
        ),
        Case::new(
            "iceoryx2 threads busy trajectory copy",
            ts,
            "threads",
            Busy,
            Tr,
            Cp,
            move || iceoryx2_threads::<Ts, TrajectoryMsg>(i, "t-ts-traj-busy-copy", Busy, Cp, a),
        ),
        Case::new(
            "iceoryx2(ipc) threads busy joint_state",
            "ipc",
            "threads",
            Busy,
            Js,
            Tp,
            move || iceoryx2_threads::<St, JointStateMsg>(i, "t-st-js-busy", Busy, Tp, a),
        ),
        Case::new(
            "iceoryx2(ipc) threads busy joint_state copy",
            "ipc",
            "threads",
            Busy,
            Js,
            Cp,
            move || iceoryx2_threads::<St, JointStateMsg>(i, "t-st-js-busy-copy", Busy, Cp, a),
        ),
        Case::new(
            "iceoryx2 threads event joint_state",
            ts,
            "threads",
            Event,
            Js,
            Cp,
            move || iceoryx2_threads::<Ts, JointStateMsg>(i, "t-ts-js-event", Event, Cp, a),
        ),
        Case::new(
            "iceoryx2 processes busy joint_state",
            ts,
            "processes",
            Busy,
            Js,
            Tp,
            move || iceoryx2_processes::<JointStateMsg>(i, Js, Busy, Tp, a, launcher),
        ),
        Case::new(
            "iceoryx2 processes busy joint_state copy",
            ts,
            "processes",
            Busy,
            Js,
            Cp,
            move || iceoryx2_processes::<JointStateMsg>(i, Js, Busy, Cp, a, launcher),
        ),
        Case::new(
            "iceoryx2 processes busy trajectory copy",
            ts,
            "processes",
            Busy,
            Tr,
            Cp,
            move || iceoryx2_processes::<TrajectoryMsg>(i, Tr, Busy, Cp, a, launcher),
        ),
        Case::new(
            "iceoryx2 processes event joint_state",
            ts,
            "processes",
            Event,
            Js,
            Cp,
            move || iceoryx2_processes::<JointStateMsg>(i, Js, Event, Cp, a, launcher),
        ),
        Case::crossbeam("crossbeam threads busy joint_state", Busy, move || {
            crossbeam_threads::<JointStateMsg>(Busy, a)
        }),
        Case::crossbeam("crossbeam threads event joint_state", Event, move || {
            crossbeam_threads::<JointStateMsg>(Event, a)
        }),
    ]
}

/// [`run_ipc`], with every case's round trips for the histograms.
///
/// # Errors
/// As [`run_ipc`].
pub fn run_ipc_with_samples(
    a: &IpcArgs,
    launcher: &PeerLauncher,
) -> Result<(IpcReport, Vec<Distribution>), BenchError> {
    quiet_iceoryx2_logs();
    let instance = format!("bench{}", std::process::id());
    Names::new(&instance).map_err(|e| BenchError::Peer {
        message: e.to_string(),
    })?;
    let cases = cases(&instance, a, launcher);
    let mut out = Vec::new();
    let mut dists = Vec::new();
    for c in cases {
        let name = c.name;
        if a.only.as_deref().is_some_and(|f| !name.contains(f)) {
            continue;
        }
        if !a.json {
            eprintln!("slp bench ipc: {name} ...");
        }
        let ns = (c.run)()?;
        dists.push(Distribution::new(
            &format!("ipc {name}"),
            &format!("round trip: {name}"),
            us_of(&ns),
        ));
        out.push(summarise(&c, ns));
    }
    let report = IpcReport {
        samples: a.samples,
        warmup: a.warmup,
        cpus: std::thread::available_parallelism().map_or(1, usize::from),
        note: "busy cases spin on both sides inside the measured loop only; event cases sleep (iceoryx2 WaitSet on a Listener, one WaitSet per side for the whole case; crossbeam blocking recv); transport = iceoryx2's own benchmark's job through slp's wrapper (samples loaned and written before the round trip, sequence number set and read in place), copy = the whole message copied out and back in on each side; round trips, CLOCK_MONOTONIC",
        cases: out,
    };
    Ok((report, dists))
}

fn print_table(r: &IpcReport) {
    println!(
        "round trip, {} samples per case ({} warm-up), {} CPUs; microseconds",
        r.samples, r.warmup, r.cpus
    );
    println!(
        "{:<40} {:>6} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9}",
        "case", "bytes", "p50", "p90", "p99", "p99.9", "max", "mean"
    );
    for c in &r.cases {
        println!(
            "{:<40} {:>6} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.1} {:>9.2}",
            c.name, c.payload_bytes, c.p50_us, c.p90_us, c.p99_us, c.p999_us, c.max_us, c.mean_us
        );
    }
    println!("{}", r.note);
}

/// `slp bench ipc` as the CLI runs it: 0, or 3 when the benchmark fails.
#[must_use]
pub fn main(cmd: &IpcCmd) -> ExitCode {
    let a = &cmd.args;
    let result = PeerLauncher::this_executable().and_then(|l| run_ipc_with_samples(a, &l));
    match result {
        Ok((r, dists)) => {
            if let Err(code) = write_report(cmd.report.as_deref(), &dists, a.json, "ipc") {
                return code;
            }
            if a.json {
                if let Err(code) = crate::cli::print_json(&r) {
                    return code;
                }
            } else {
                print_table(&r);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slp bench ipc: {e}");
            ExitCode::from(3)
        }
    }
}

/// `slp bench ipc-peer` as the CLI runs it: 0, or 3 when the echo fails.
#[must_use]
pub fn peer_main(p: &PeerArgs) -> ExitCode {
    match run_peer(p) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("slp bench ipc-peer: {e}");
            ExitCode::from(3)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::bench::hist::Summary;

    #[test]
    fn a_case_reports_the_percentiles_of_every_benchmark() {
        // Unsorted, with repeats.
        let ns: Vec<u64> = (1..=1000u64).map(|v| v * 37 % 1009 + 500).collect();
        let case = Case::crossbeam("x", Wait::Busy, || Ok(Vec::new()));
        let r = summarise(&case, ns.clone());
        let s = Summary::of_ns(&ns);
        assert_eq!(r.samples, s.samples);
        assert_eq!(
            [r.min_us, r.p50_us, r.p90_us, r.p99_us, r.p999_us, r.max_us],
            [s.min_us, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us]
        );
        let empty = summarise(&case, Vec::new());
        assert_eq!([empty.p50_us, empty.max_us, empty.mean_us], [0.0; 3]);
    }
}
