//! The scripted planner node (`slp run --scripted`, `slp node planner` without `--mission`):
//! the bring-up of an arm. From the arm's measured joints (the control node's joint state) it
//! plans `slp track`'s push of box 0, checks it the way the control node will, publishes it as a
//! trajectory and follows the control status until it is done. Box 0's pose comes from the
//! scenario file: there is no camera in this mode. The mission planner is `mission.rs`.

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::PortFactory;
use slp_sim::scenario::Scenario;

use super::NodeError;
use crate::runtime::config::StackConfig;
use crate::runtime::ipc::events::{Inlet, Outlet};
use crate::runtime::ipc::messages::TrajectoryAckMsg;
use crate::runtime::ipc::messages::{
    AfterTrajectory, ControlMode, ControlStatusMsg, JointStateMsg, TrajectoryMsg,
};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{Names, Shutdown, Svc, create_node, open_topic, wait_until};
use crate::runtime::logs::node_log;
use crate::runtime::rig::{model_with_pusher, seeded_ik};
use crate::runtime::track::{ScriptedPush, plan_scripted_push};

/// The planner's longest sleep on a listener when nothing is published (it wakes on the
/// control node's notifications; the timeout is for shutdowns and peer timeouts).
const WAIT_SLICE: Duration = Duration::from_millis(20);

/// Planner settings.
#[derive(Debug, Clone)]
pub struct PlannerOptions {
    /// What the control node does after the push: stop (the mission is one push) or hold.
    pub after: AfterTrajectory,
    /// How long to wait for the control node, and for its status to move.
    pub peer_timeout: Duration,
    /// Sequence number of the trajectory.
    pub seq: u64,
    /// Overrides the scenario's seed (IK restarts).
    pub seed: Option<u64>,
    /// The stack's tunables (the IK and the trajectory check).
    pub config: StackConfig,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        Self {
            after: AfterTrajectory::StopWhenIdle,
            peer_timeout: Duration::from_secs(30),
            seq: 1,
            seed: None,
            config: StackConfig::default(),
        }
    }
}

/// What the planner did.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PlannerOutcome {
    /// The edge of box 0 pushed.
    pub pushed_edge: &'static str,
    /// The trajectory's sequence number.
    pub seq: u64,
    /// The control node's time scale for it.
    pub time_scale: f64,
    /// Its duration after scaling, s.
    pub duration_s: f64,
    /// Whether the control node reported it done.
    pub done: bool,
    /// Wall time from publishing the trajectory to receiving the control node's acceptance
    /// (iceoryx2 both ways, the io thread's wake-up and the trajectory check), us.
    pub publish_to_ack_us: f64,
    /// Wall time from publishing the trajectory to seeing its `Started` status: an upper bound
    /// of publish-to-first-command (the command is written in the tick that reports `Started`;
    /// then the status crosses the relay and iceoryx2), us. In lockstep the loop starts only
    /// once the trajectory is checked, so this includes the loop's start.
    pub publish_to_started_us: f64,
}

/// Runs the scripted planner against the control node of `names`.
///
/// # Errors
/// [`NodeError`] when the control node does not appear, no edge can be pushed, the control node
/// refuses the trajectory or stops answering.
pub fn run_planner(
    scenario: &Scenario,
    names: &Names,
    shutdown: &Shutdown,
    opts: &PlannerOptions,
) -> Result<PlannerOutcome, NodeError> {
    let Some(box0) = scenario.boxes.first() else {
        return Err(NodeError::Plan {
            message: format!("scenario {} has no box to push", scenario.name),
        });
    };
    let node = create_node(names, "planner")?;
    let ports = Ports::open(&node, names)?;
    let state = ports.wait_for_control(names, shutdown, opts)?;

    let model = model_with_pusher(scenario.pusher.radius_m).map_err(|e| NodeError::Plan {
        message: e.to_string(),
    })?;
    let ik = seeded_ik(&model, &opts.config, opts.seed.unwrap_or(scenario.seed));
    let ScriptedPush {
        edge, trajectory, ..
    } = plan_scripted_push(
        &ik,
        &opts.config.controller_config(None),
        &state.q_rad,
        &box0.start,
        box0.size_m,
        scenario.pusher.radius_m,
        opts.seq,
    )
    .map_err(|e| NodeError::Plan {
        message: format!("{e:#}"),
    })?;
    node_log!(
        "planner",
        "scripted push of box 0 of {} (edge {edge}; box pose from the scenario file); publishing trajectory {}",
        scenario.name,
        opts.seq,
    );
    let published = Instant::now();
    if !ports
        .trajectories
        .send(TrajectoryMsg::from_trajectory(&trajectory, opts.after))
    {
        return Err(NodeError::Ipc(crate::runtime::ipc::IpcError::Send {
            service: names.path(topics::TRAJECTORY),
            message: "loan or send failed".into(),
        }));
    }
    let ack = ports.await_ack(names, shutdown, opts, published)?;
    let publish_to_ack_us = published.elapsed().as_secs_f64() * 1e6;
    if ack.accepted == 0 {
        return Err(NodeError::Refused {
            seq: opts.seq,
            code: ack.reject_code,
        });
    }
    let outcome = PlannerOutcome {
        pushed_edge: edge,
        seq: opts.seq,
        time_scale: ack.time_scale,
        duration_s: ack.duration_s,
        done: false,
        publish_to_ack_us,
        publish_to_started_us: f64::NAN,
    };
    ports.follow_status(names, shutdown, opts, published, outcome)
}

/// The scripted planner's ports.
struct Ports {
    joints: Subscriber<Svc, JointStateMsg, ()>,
    status: Inlet<ControlStatusMsg>,
    acks: Inlet<TrajectoryAckMsg>,
    traj_service: crate::runtime::ipc::Service<TrajectoryMsg>,
    trajectories: Outlet<TrajectoryMsg>,
}

impl Ports {
    fn open(node: &iceoryx2::node::Node<Svc>, names: &Names) -> Result<Self, NodeError> {
        let joints = open_topic::<JointStateMsg>(node, names, topics::JOINT_STATE)?
            .subscriber_builder()
            .create()
            .map_err(|e| NodeError::port("subscriber", names, topics::JOINT_STATE, &e))?;
        Ok(Self {
            joints,
            status: Inlet::create(node, names, topics::CONTROL_STATUS, None)?,
            acks: Inlet::create(node, names, topics::TRAJECTORY_ACK, None)?,
            traj_service: open_topic(node, names, topics::TRAJECTORY)?,
            trajectories: Outlet::create(node, names, topics::TRAJECTORY)?,
        })
    }

    /// Waits for the control node's joint state and trajectory subscriber; the newest state.
    fn wait_for_control(
        &self,
        names: &Names,
        shutdown: &Shutdown,
        opts: &PlannerOptions,
    ) -> Result<slp_hal::ArmState, NodeError> {
        node_log!(
            "planner",
            "waiting for the control node on {}",
            names.path(topics::JOINT_STATE),
        );
        let mut latest: Option<JointStateMsg> = None;
        wait_until(
            names,
            &format!(
                "the control node's joint state on {}",
                names.path(topics::JOINT_STATE)
            ),
            opts.peer_timeout,
            shutdown,
            || {
                while let Ok(Some(s)) = self.joints.receive() {
                    latest = Some(*s.payload());
                }
                latest.is_some()
            },
        )?;
        wait_until(
            names,
            &format!(
                "the control node's trajectory subscriber on {}",
                names.path(topics::TRAJECTORY)
            ),
            opts.peer_timeout,
            shutdown,
            || self.traj_service.dynamic_config().number_of_subscribers() > 0,
        )?;
        latest.map(|js| js.to_state()).ok_or(NodeError::Plan {
            message: "no joint state".into(),
        })
    }

    /// Waits for the control node's answer to trajectory `opts.seq`, published at `published`.
    fn await_ack(
        &self,
        names: &Names,
        shutdown: &Shutdown,
        opts: &PlannerOptions,
        published: Instant,
    ) -> Result<TrajectoryAckMsg, NodeError> {
        let what = || {
            format!(
                "the control node's answer on {}",
                names.path(topics::TRAJECTORY_ACK)
            )
        };
        loop {
            let mut ack = None;
            while let Ok(Some(s)) = self.acks.receive() {
                if s.payload().seq == opts.seq {
                    ack = Some(*s.payload());
                }
            }
            if let Some(ack) = ack {
                return Ok(ack);
            }
            if shutdown.is_requested() {
                return Err(NodeError::Ipc(crate::runtime::ipc::IpcError::ShutDown {
                    what: what(),
                }));
            }
            if published.elapsed() >= opts.peer_timeout {
                return Err(NodeError::Ipc(crate::runtime::ipc::IpcError::PeerTimeout {
                    what: what(),
                    instance: names.instance().to_owned(),
                    waited_s: published.elapsed().as_secs_f64(),
                }));
            }
            self.acks.wait(WAIT_SLICE);
        }
    }

    /// Follows the control status until the trajectory is done, refused, or the loop ends.
    fn follow_status(
        &self,
        names: &Names,
        shutdown: &Shutdown,
        opts: &PlannerOptions,
        published: Instant,
        mut outcome: PlannerOutcome,
    ) -> Result<PlannerOutcome, NodeError> {
        let mut last_heard = Instant::now();
        let mut newest = ControlStatusMsg::default();
        loop {
            let mut heard = false;
            while let Ok(Some(s)) = self.status.receive() {
                newest = *s.payload();
                heard = true;
            }
            if heard {
                last_heard = Instant::now();
                if outcome.publish_to_started_us.is_nan() && newest.last_started_seq == opts.seq {
                    outcome.publish_to_started_us = published.elapsed().as_secs_f64() * 1e6;
                }
            }
            let mode = newest.control_mode();
            outcome.done = newest.is_done(opts.seq);
            if outcome.done {
                node_log!(
                    "planner",
                    "trajectory {} done (publish to acceptance {:.0} us, to started {:.0} us)",
                    opts.seq,
                    outcome.publish_to_ack_us,
                    outcome.publish_to_started_us,
                );
                return Ok(outcome);
            }
            if newest.last_rejected_seq == opts.seq {
                return Err(NodeError::Refused {
                    seq: opts.seq,
                    code: newest.reject_code,
                });
            }
            if matches!(mode, ControlMode::Stopped | ControlMode::Faulted) && heard {
                node_log!(
                    "planner",
                    "the control loop ended ({mode:?}) before trajectory {} was done",
                    opts.seq,
                );
                return Ok(outcome);
            }
            if shutdown.is_requested() {
                node_log!(
                    "planner",
                    "shut down before trajectory {} was done",
                    opts.seq,
                );
                return Ok(outcome);
            }
            if last_heard.elapsed() > opts.peer_timeout {
                return Err(NodeError::Ipc(crate::runtime::ipc::IpcError::PeerTimeout {
                    what: format!("a control status on {}", names.path(topics::CONTROL_STATUS)),
                    instance: names.instance().to_owned(),
                    waited_s: last_heard.elapsed().as_secs_f64(),
                }));
            }
            self.status.wait(WAIT_SLICE);
        }
    }
}
