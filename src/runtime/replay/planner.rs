//! The mission planner's replay: the real planner against a replayed control node and
//! perception node. Each trajectory or perception request it publishes is compared with the
//! recorded one of the same kind and number, then answered with what followed it in the
//! recording.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use slp_sim::scenario::Scenario;

use super::ReplayError;
use super::peers::{Out, fresh_names, subscriber, wait_for};
use super::recording::{Recording, peer_timeout, recorded_faults};
use super::report::{Divergence, PartReport, Tally, diverge};
use crate::runtime::ipc::messages::TrajectoryAckMsg;
use crate::runtime::ipc::messages::{
    AfterTrajectory, ControlMode, ControlStatusMsg, JointStateMsg, ObjectListMsg, PerceptionAckMsg,
    PerceptionRequestMsg, TrajectoryMsg,
};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{Names, Shutdown, Svc, TopicKind, create_node};

/// Control ticks published per millisecond while replaying a trajectory to the planner (its
/// joint-state queue of 2048 then holds over a tenth of a second of them).
const TICKS_PER_MS: usize = 16;

/// A planner output.
#[derive(Debug, Clone)]
enum Output {
    Trajectory(Box<TrajectoryMsg>),
    Request(PerceptionRequestMsg),
}

/// Whether `s` ends the planner's wait on trajectory `seq` (as `IpcWorld` decides it).
fn ends_wait(s: &ControlStatusMsg, seq: u64) -> bool {
    s.last_rejected_seq == seq
        || matches!(
            s.control_mode(),
            ControlMode::Faulted | ControlMode::Stopped
        )
        || (s.is_done(seq) && s.last_settled_seq == seq)
}

/// The replayed control node and perception node as the planner sees them.
struct Peer {
    joints: Out<JointStateMsg>,
    statuses: Out<ControlStatusMsg>,
    traj_acks: Out<TrajectoryAckMsg>,
    objects: Out<ObjectListMsg>,
    answers: Out<PerceptionAckMsg>,
    trajectories: Subscriber<Svc, TrajectoryMsg, ()>,
    requests: Subscriber<Svc, PerceptionRequestMsg, ()>,
}

impl Peer {
    fn open(node: &iceoryx2::node::Node<Svc>, names: &Names) -> Result<Self, ReplayError> {
        Ok(Self {
            joints: Out::new(
                node,
                names,
                topics::JOINT_STATE,
                crate::runtime::ipc::JOINT_STATE_BUFFER,
            )?,
            statuses: Out::new(
                node,
                names,
                topics::CONTROL_STATUS,
                crate::runtime::record::RECORD_BUFFER,
            )?,
            traj_acks: Out::new(node, names, topics::TRAJECTORY_ACK, 0)?,
            objects: Out::new(node, names, topics::OBJECTS, 0)?,
            answers: Out::new(node, names, topics::PERCEPTION_ACK, 0)?,
            trajectories: subscriber(node, names, topics::TRAJECTORY)?,
            requests: subscriber(node, names, topics::PERCEPTION_REQUEST)?,
        })
    }

    /// Whether the planner has subscribed to every replayed output.
    fn subscribed(&self) -> bool {
        self.joints.subscribed()
            && self.statuses.subscribed()
            && self.traj_acks.subscribed()
            && self.objects.subscribed()
            && self.answers.subscribed()
    }

    /// The planner's next output; none once it has ended (`done`, and 200 ms of silence) or
    /// fallen silent for twice the peer timeout.
    fn next_output(&self, done: &AtomicBool, timeout: Duration) -> Option<Output> {
        let asked = Instant::now();
        loop {
            if let Ok(Some(s)) = self.trajectories.receive() {
                return Some(Output::Trajectory(Box::new(*s.payload())));
            }
            if let Ok(Some(s)) = self.requests.receive() {
                return Some(Output::Request(*s.payload()));
            }
            if (done.load(Ordering::Acquire) && asked.elapsed() > Duration::from_millis(200))
                || asked.elapsed() > timeout * 2
            {
                return None;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}

/// Replays the mission planner: its trajectories and perception requests compared, each
/// answered with what followed it in the recording.
///
/// # Errors
/// [`ReplayError::Failed`] when the services or the planner cannot run.
pub fn replay_planner(rec: &Recording, scenario: &Scenario) -> Result<PartReport, ReplayError> {
    use crate::runtime::nodes::mission::{MissionOptions, run_mission};
    let start = Instant::now();
    let timeout = peer_timeout(&rec.meta);
    let names = fresh_names("planner")?;
    let node = create_node(&names, "replayer")?;
    let peer = Peer::open(&node, &names)?;
    let stop = Shutdown::new();
    let done = Arc::new(AtomicBool::new(false));
    let thread = {
        let names = names.clone();
        let stop = stop.clone();
        let s = scenario.clone();
        let done = done.clone();
        let config = rec.meta.config.clone().unwrap_or_default();
        let opts = MissionOptions {
            peer_timeout: timeout,
            exec: config.exec_config(rec.meta.seed, slp_planner::EstimatorKind::Rls),
            config,
            progress: false,
            faults: recorded_faults(&rec.meta)?,
        };
        std::thread::Builder::new()
            .name("slp-replay-planner".into())
            .spawn(move || {
                let r = run_mission(&s.lab(), &names, &stop, &opts);
                done.store(true, Ordering::Release);
                r
            })
            .map_err(|e| ReplayError::Failed {
                message: e.to_string(),
            })?
    };
    let mut replay = PlannerReplay {
        rec,
        peer: &peer,
        seen_traj: vec![false; rec.trajectories.len()],
        seen_req: vec![false; rec.requests.len()],
        tally: Tally::default(),
        boundary: 0,
    };
    let result = replay.run(&done, timeout);
    stop.request();
    let outcome = thread.join();
    let divergence = result?;
    let result = match outcome {
        Ok(Ok(o)) => format!(
            "mission {}: {} pushes, {} replans, {} trajectories ({:?})",
            if o.exec.success { "succeeded" } else { "ended" },
            o.exec.pushes,
            o.exec.replans,
            o.trajectories,
            o.exec.reason
        ),
        Ok(Err(e)) => format!("the planner failed: {e}"),
        Err(_) => "the planner thread panicked".to_owned(),
    };
    Ok(PartReport {
        part: "planner",
        compared: replay.tally.compared,
        published: replay.tally.published,
        divergence,
        result,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// The state of a planner replay: which recorded outputs the planner has matched, and the
/// last control tick played to it.
struct PlannerReplay<'a> {
    rec: &'a Recording,
    peer: &'a Peer,
    seen_traj: Vec<bool>,
    seen_req: Vec<bool>,
    tally: Tally,
    /// The last control tick published (joint states and statuses up to it are out).
    boundary: u64,
}

impl PlannerReplay<'_> {
    /// The whole replay; the first divergence.
    fn run(
        &mut self,
        done: &AtomicBool,
        timeout: Duration,
    ) -> Result<Option<Divergence>, ReplayError> {
        wait_for(timeout, "the planner's subscribers", || {
            self.peer.subscribed()
        })?;
        self.play_at_rest()?;
        // The planner's outputs one by one (it waits for the answer to each before the next),
        // each matched with the recorded one of the same kind and number: the recorder polls
        // its queues in turn, so its log order of two topics is not always the planner's.
        let mut n = 0usize;
        loop {
            let Some(got) = self.peer.next_output(done, timeout) else {
                // The planner has ended (or fell silent): every recorded output must have come.
                return Ok(self.missing(n));
            };
            n += 1;
            self.tally.compared += 1;
            let divergence = match got {
                Output::Trajectory(b) => self.on_trajectory(n, &b)?,
                Output::Request(b) => self.on_request(n, &b)?,
            };
            if divergence.is_some() {
                return Ok(divergence);
            }
        }
    }

    /// Before the first trajectory starts: the arm at rest, as the planner found it (the
    /// lockstep loop does not tick until then).
    fn play_at_rest(&mut self) -> Result<(), ReplayError> {
        let rec = self.rec;
        let first_start = rec
            .statuses
            .iter()
            .find(|s| s.msg.last_started_seq != 0)
            .map_or(u64::MAX, |s| s.msg.tick);
        let mut last_joint: Option<u64> = None;
        for j in rec.joints.iter().filter(|j| j.msg.tick < first_start) {
            if last_joint.is_none_or(|t| j.msg.tick > t) {
                self.peer.joints.send(j.msg)?;
                last_joint = Some(j.msg.tick);
                self.boundary = self.boundary.max(j.msg.tick);
                self.tally.published += 1;
            }
        }
        for s in rec.statuses.iter().filter(|s| s.msg.tick < first_start) {
            self.peer.statuses.send(s.msg)?;
            self.boundary = self.boundary.max(s.msg.tick);
            self.tally.published += 1;
        }
        Ok(())
    }

    /// The earliest recorded output the planner never published, after its `n` outputs.
    fn missing(&self, n: usize) -> Option<Divergence> {
        let rec = self.rec;
        let total = rec.trajectories.len() + rec.requests.len();
        let trajectories = rec
            .trajectories
            .iter()
            .zip(&self.seen_traj)
            .filter(|(_, s)| !**s)
            .map(|(t, _)| {
                (
                    t.index,
                    TopicKind::Trajectory,
                    format!("trajectory {}", t.msg.seq),
                )
            });
        let requests = rec
            .requests
            .iter()
            .zip(&self.seen_req)
            .filter(|(_, s)| !**s)
            .map(|(r, _)| {
                (
                    r.index,
                    TopicKind::PerceptionRequest,
                    format!("perception request {}", r.msg.seq),
                )
            });
        let (index, topic, what) = trajectories.chain(requests).min_by_key(|m| m.0)?;
        Some(Divergence::at(
            Some(index),
            rec.topic(topic),
            format!(
                "the planner published {n} of the {total} recorded outputs and then not the recorded {what}"
            ),
        ))
    }

    /// Output `n`, trajectory `b`: compared, then answered with its recorded acknowledgement
    /// and the control ticks that followed it.
    fn on_trajectory(
        &mut self,
        n: usize,
        b: &TrajectoryMsg,
    ) -> Result<Option<Divergence>, ReplayError> {
        let rec = self.rec;
        let seq = b.seq;
        let topic = rec.topic(TopicKind::Trajectory);
        let Some((k, a)) = rec
            .trajectories
            .iter()
            .enumerate()
            .find(|(_, t)| t.msg.seq == seq)
        else {
            return Ok(Some(Divergence::at(
                None,
                topic,
                format!(
                    "output {n}: the planner published trajectory {seq}, which the recording does not have"
                ),
            )));
        };
        if a.msg != *b {
            return Ok(Some(diverge(
                Some(a.index),
                topic,
                format!("output {n}: trajectory {seq}"),
                &a.msg,
                b,
            )));
        }
        self.seen_traj[k] = true;
        let Some(ack) = rec.traj_acks.iter().find(|k| k.msg.seq == seq) else {
            return Ok(None);
        };
        self.peer.traj_acks.send(ack.msg)?;
        self.tally.published += 1;
        if ack.msg.accepted == 0 || a.msg.after().ok() == Some(AfterTrajectory::StopWhenIdle) {
            return Ok(None);
        }
        self.play_ticks(seq)?;
        Ok(None)
    }

    /// The ticks after the boundary up to the status that ends the planner's wait on
    /// trajectory `seq`, tick by tick: the joint state, then the status.
    fn play_ticks(&mut self, seq: u64) -> Result<(), ReplayError> {
        let rec = self.rec;
        let boundary = self.boundary;
        let end = rec
            .statuses
            .iter()
            .find(|s| s.msg.tick > boundary && ends_wait(&s.msg, seq))
            .map_or(u64::MAX, |s| s.msg.tick);
        let mut merged: Vec<(u64, u8, usize)> = Vec::new();
        let mut last_tick = boundary;
        for (i, j) in rec.joints.iter().enumerate() {
            if j.msg.tick > last_tick && j.msg.tick <= end {
                merged.push((j.msg.tick, 0, i));
                last_tick = j.msg.tick;
            }
        }
        for (i, s) in rec.statuses.iter().enumerate() {
            if s.msg.tick > boundary && s.msg.tick <= end {
                merged.push((s.msg.tick, 1, i));
            }
        }
        merged.sort_by_key(|m| (m.0, m.1, m.2));
        let mut ticks = 0usize;
        let mut prev_tick = boundary;
        for (tick, kind, i) in merged {
            if kind == 0 {
                self.peer.joints.send(rec.joints[i].msg)?;
            } else {
                self.peer.statuses.send(rec.statuses[i].msg)?;
            }
            self.tally.published += 1;
            if tick != prev_tick {
                prev_tick = tick;
                ticks += 1;
                if ticks.is_multiple_of(TICKS_PER_MS) {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
        self.boundary = prev_tick.max(last_tick);
        Ok(())
    }

    /// Output `n`, perception request `b`: compared (all but `stamp_ns`, "when it was asked"),
    /// then answered with its recorded object list and answer.
    fn on_request(
        &mut self,
        n: usize,
        b: &PerceptionRequestMsg,
    ) -> Result<Option<Divergence>, ReplayError> {
        let rec = self.rec;
        let seq = b.seq;
        let topic = rec.topic(TopicKind::PerceptionRequest);
        let Some((k, a)) = rec
            .requests
            .iter()
            .enumerate()
            .find(|(_, r)| r.msg.seq == seq)
        else {
            return Ok(Some(Divergence::at(
                None,
                topic,
                format!(
                    "output {n}: the planner published perception request {seq}, which the recording does not have"
                ),
            )));
        };
        let mut a_cmp = a.msg;
        a_cmp.stamp_ns = b.stamp_ns;
        if a_cmp != *b {
            return Ok(Some(diverge(
                Some(a.index),
                topic,
                format!("output {n}: perception request {seq}"),
                &a.msg,
                b,
            )));
        }
        self.seen_req[k] = true;
        if let Some(o) = rec.objects.iter().find(|o| o.msg.request_seq == seq) {
            self.peer.objects.send(o.msg)?;
            self.tally.published += 1;
        }
        if let Some(k) = rec.perception_acks.iter().find(|k| k.msg.seq == seq) {
            self.peer.answers.send(k.msg)?;
            self.tally.published += 1;
        }
        Ok(None)
    }
}
