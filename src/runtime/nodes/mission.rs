//! The mission planner node (what `slp run` runs, paper section IV): calibrate the camera with
//! the arm, then the executor of `slp-planner` (observe, plan with the RRT, push, learn,
//! replan) over the other nodes.
//!
//! [`IpcWorld`] is the executor's [`World`] over iceoryx2: a push becomes one Cartesian
//! trajectory for the control node (approach above the push at a safe height, descend, follow
//! the predicted pusher path, retreat), an observation a park move out of the camera's view and
//! an "observe now" request to the perception node. Between the two it waits until the control
//! node reports the arm settled (in lockstep the simulated world then stands still, so what the
//! camera sees is the world after the motion, bit for bit the same on every run).
//!
//! It knows what a robot would: joint states, control statuses, perception's answers, and a
//! [`LabScenario`]: what a user gives (the boxes' sizes and goals, the table, the tolerance, the
//! push budget, and rough start positions where the user knows them).

use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::PortFactory;
use serde::Serialize;
use slp_control::Trajectory;
use slp_control::kinematics::Kinematics;
use slp_hal::{CartesianWaypoint, PlanarPose};
use slp_planner::executor::{
    ExecConfig, ExecReport, ExecTuning, Progress, PushFeedback, World, WorldError,
};
use slp_planner::{BoxSize, PlanStep, Problem, Table, Tolerance};

use crate::runtime::config::{StackConfig, force};
use crate::runtime::faults::BadTrajectoryKind;
use crate::runtime::pushes::{
    self, PUSH_ABOVE_RADIUS_M, TRANSIT_SPEED_M_S, VERTICAL_SPEED_M_S, push_height_m,
};
use crate::runtime::reach::IkReach;
use slp_sim::scenario::LabScenario;

use super::NodeError;
use crate::runtime::logs::node_log;
use push_logger::{PathSampler, PendingPush};
use slp_planner::push_log::LoggedPush;

mod push_logger;
use crate::runtime::ipc::events::{Inlet, Outlet};
use crate::runtime::ipc::messages::TrajectoryAckMsg;
use crate::runtime::ipc::messages::{
    AfterTrajectory, ControlMode, ControlStatusMsg, JointStateMsg, ObjectListMsg, PerceptionAckMsg,
    PerceptionRequestKind, PerceptionRequestMsg, TrajectoryMsg, perception_code,
};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{Names, Shutdown, Svc, create_node, open_topic, wait_until};

/// Transit clearance above the tallest box.
const SAFE_CLEARANCE_M: f64 = 0.05;
/// Where the pusher waits while the camera looks: near the base and high, so it projects
/// outside the table (the calibration points of `slp perceive` end here too).
pub const PARK_M: [f64; 3] = [0.22, 0.0, 0.28];

/// Mission settings.
#[derive(Debug, Clone)]
pub struct MissionOptions {
    /// How long to wait for a peer, and for a status while the arm moves.
    pub peer_timeout: Duration,
    /// The executor's settings: `config`'s executor and planner with the run's seed and
    /// estimator (the push budget is the scenario's).
    pub exec: ExecConfig,
    /// The stack's tunables: the force estimate, the hinge detector, the reach's IK.
    pub config: StackConfig,
    /// Print progress lines on stderr.
    pub progress: bool,
    /// Faults to inject (`--fault`): the planner takes `bad-trajectory`.
    pub faults: Vec<crate::runtime::faults::FaultSpec>,
}

/// One calibration point.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MarkerRecord {
    /// Pusher centre from forward kinematics, m.
    pub world_m: [f64; 3],
    /// The marker in the image, px.
    pub image_px: [f64; 2],
}

/// What the mission did.
#[derive(Debug, Clone, Serialize)]
pub struct MissionOutcome {
    /// The motion model the boxes were planned and learned with.
    pub estimator: &'static str,
    /// The executor's report.
    pub exec: ExecReport,
    /// Held-out RMS error of the calibration, m.
    pub calibration_error_m: Option<f64>,
    /// Calibration points measured.
    pub markers: Vec<MarkerRecord>,
    /// Calibration points the arm could not reach (the control node refused the move).
    pub markers_refused: usize,
    /// Trajectories sent.
    pub trajectories: u64,
    /// Pushes the control node refused.
    pub refused_pushes: u64,
    /// Box footprints and heights as perception measured them at the first observation, m.
    pub measured_sizes_m: Vec<[f64; 3]>,
    /// The planner's reach: the heights and seed its [`IkReach`] was made with.
    pub reach: ReachSpec,
    /// The pushes, as a push log records them (`pushes.jsonl` of the report directory).
    #[serde(skip)]
    pub push_log: Vec<LoggedPush>,
    /// The stack's tunables the mission ran with (the report records them).
    #[serde(skip)]
    pub config: StackConfig,
}

/// How a mission's [`IkReach`] was made (the LWA3 model's IK at these heights, with this
/// seed), so a planning problem of the run can be planned again with the same reach.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct ReachSpec {
    /// Pusher centre height while pushing, m.
    pub push_z_m: f64,
    /// Travel height above the boxes, m.
    pub safe_z_m: f64,
    /// The IK's seed.
    pub seed: u64,
}

impl ReachSpec {
    /// The reach, with the IK of `config` (the run's).
    ///
    /// # Errors
    /// The LWA3 model does not load (a build defect), or the heights are not a push height
    /// above the table with a travel height no lower.
    pub fn build(&self, config: &StackConfig) -> Result<IkReach, String> {
        let (p, t) = (self.push_z_m, self.safe_z_m);
        if !(p.is_finite() && t.is_finite() && p > 0.0 && t >= p) {
            return Err(format!(
                "reach heights: push {p} m, travel {t} m (the push height must be above the table and the travel height no lower)"
            ));
        }
        let model = slp_control::RobotModel::lwa3().map_err(|e| e.to_string())?;
        Ok(IkReach::configured(&model, config, self.seed)
            .with_heights(self.push_z_m, self.safe_z_m))
    }
}

/// Samples joint states during a push for the force estimate: a baseline over the free
/// approach just before contact, then the mean force along the push while in contact.
struct ForceSampler {
    /// Trajectory time of the baseline window and of the contact window, s (before the
    /// control node's time scale).
    baseline_s: (f64, f64),
    contact_s: (f64, f64),
    baseline: Vec<slp_hal::ArmState>,
    averager: slp_control::dynamics::PushForceAverager,
    /// Joint states in contact a mean force needs.
    min_samples: usize,
    calibrated: bool,
    /// The push's path and force for the push log.
    log: PathSampler,
}

impl ForceSampler {
    fn new(
        dir: [f64; 2],
        (baseline_s, contact_s): ((f64, f64), (f64, f64)),
        cfg: &force::Section,
        log: PathSampler,
    ) -> Self {
        Self {
            baseline_s,
            contact_s,
            baseline: Vec::new(),
            averager: slp_control::dynamics::PushForceAverager::new(
                nalgebra::Vector2::new(dir[0], dir[1]),
                cfg.contact_threshold_n,
            ),
            min_samples: cfg.min_contact_samples,
            calibrated: false,
            log,
        }
    }

    /// One joint state at trajectory time `t_s`.
    fn feed(
        &mut self,
        est: &mut slp_control::dynamics::ForceEstimator,
        kin: &Kinematics,
        t_s: f64,
        state: &slp_hal::ArmState,
    ) {
        self.feed_force(est, t_s, state);
        self.log
            .feed(kin, self.calibrated.then_some(&*est), t_s, state);
    }

    /// The force windows: the baseline, then the mean over the contact.
    fn feed_force(
        &mut self,
        est: &mut slp_control::dynamics::ForceEstimator,
        t_s: f64,
        state: &slp_hal::ArmState,
    ) {
        if t_s >= self.baseline_s.0 && t_s < self.baseline_s.1 {
            self.baseline.push(*state);
        } else if t_s >= self.contact_s.0 && t_s <= self.contact_s.1 {
            if !self.calibrated {
                est.calibrate_baseline(self.baseline.iter());
                self.calibrated = true;
            }
            self.averager.add_state(est, state);
        }
    }

    /// The mean force while in contact, N; `None` with too few samples.
    fn mean_force_n(&self) -> Option<f64> {
        (self.averager.count() >= self.min_samples)
            .then(|| self.averager.mean_force_n())
            .flatten()
    }
}

/// The push log's path goes on this long after the push's end, s (the pusher holds there).
const LOG_AFTER_S: f64 = pushes::HOLD_AT_END_S;

/// A box as perception saw it: its pose and its measured size, m.
type Seen = (PlanarPose, [f64; 3]);

/// The longest sleep on a listener while waiting for a peer's answer or status (the peers
/// notify after publishing; the timeout is for shutdowns and peer timeouts).
const WAIT_SLICE: Duration = Duration::from_millis(20);

/// The executor's world over iceoryx2.
pub struct IpcWorld<'a> {
    names: &'a Names,
    shutdown: &'a Shutdown,
    timeout: Duration,
    model: slp_control::RobotModel,
    kin: Kinematics,
    force: slp_control::dynamics::ForceEstimator,
    joints: Subscriber<Svc, JointStateMsg, ()>,
    status: Inlet<ControlStatusMsg>,
    acks: Inlet<TrajectoryAckMsg>,
    trajectories: Outlet<TrajectoryMsg>,
    requests: Outlet<PerceptionRequestMsg>,
    answers: Inlet<PerceptionAckMsg>,
    objects: Subscriber<Svc, ObjectListMsg, ()>,
    joint: JointStateMsg,
    newest: ControlStatusMsg,
    seq: u64,
    request_seq: u64,
    n_boxes: usize,
    yaw_rad: f64,
    push_z_m: f64,
    safe_z_m: f64,
    /// Stamp of the arm's clock when it last settled, ns.
    settled_ns: u64,
    refused_pushes: u64,
    last_sizes: Vec<[f64; 3]>,
    /// An injected fault: the next push is replaced by this bad trajectory.
    bad_trajectory: Option<BadTrajectoryKind>,
    /// Calibrations run again because perception answered uncalibrated (a restarted node).
    recalibrations: u32,
    /// The pusher's radius, m.
    radius_m: f64,
    /// The last push, until the observation after it says where its box came to rest.
    pending: Option<PendingPush>,
    /// The pushes done, as a push log records them.
    logged: Vec<LoggedPush>,
    /// The push log's `source`.
    source: String,
    /// The calibration plane's height, m (above the scenario's tallest box).
    cal_plane_z_m: f64,
    /// The push force's settings (`[force]`).
    force_cfg: force::Section,
}

/// Calibrations a mission runs again for a restarted perception node before it gives up.
const MAX_RECALIBRATIONS: u32 = 3;

fn fault(e: impl std::fmt::Display) -> WorldError {
    WorldError::Fault(e.to_string())
}

impl<'a> IpcWorld<'a> {
    /// Opens the ports and waits for the control node (joint state, trajectory subscriber) and
    /// the perception node (request subscriber).
    ///
    /// # Errors
    /// [`NodeError`] when a port cannot be made or a peer does not appear in time.
    pub fn connect(
        node: &iceoryx2::node::Node<Svc>,
        names: &'a Names,
        shutdown: &'a Shutdown,
        scenario: &LabScenario,
        timeout: Duration,
        config: &StackConfig,
    ) -> Result<Self, NodeError> {
        let joints = open_topic::<JointStateMsg>(node, names, topics::JOINT_STATE)?
            .subscriber_builder()
            .buffer_size(crate::runtime::ipc::JOINT_STATE_BUFFER)
            .create()
            .map_err(|e| NodeError::port("subscriber", names, topics::JOINT_STATE, &e))?;
        let status = Inlet::create(node, names, topics::CONTROL_STATUS, None)?;
        let acks = Inlet::create(node, names, topics::TRAJECTORY_ACK, None)?;
        let traj_service = open_topic::<TrajectoryMsg>(node, names, topics::TRAJECTORY)?;
        let trajectories = Outlet::create(node, names, topics::TRAJECTORY)?;
        let req_service =
            open_topic::<PerceptionRequestMsg>(node, names, topics::PERCEPTION_REQUEST)?;
        let requests = Outlet::create(node, names, topics::PERCEPTION_REQUEST)?;
        let answers = Inlet::create(node, names, topics::PERCEPTION_ACK, None)?;
        let objects = open_topic::<ObjectListMsg>(node, names, topics::OBJECTS)?
            .subscriber_builder()
            .create()
            .map_err(|e| NodeError::port("subscriber", names, topics::OBJECTS, &e))?;

        let mut latest: Option<JointStateMsg> = None;
        wait_until(
            names,
            &format!(
                "the control node's joint state on {}",
                names.path(topics::JOINT_STATE)
            ),
            timeout,
            shutdown,
            || {
                while let Ok(Some(s)) = joints.receive() {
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
            timeout,
            shutdown,
            || traj_service.dynamic_config().number_of_subscribers() > 0,
        )?;
        wait_until(
            names,
            &format!(
                "the perception node's request subscriber on {}",
                names.path(topics::PERCEPTION_REQUEST)
            ),
            timeout,
            shutdown,
            || req_service.dynamic_config().number_of_subscribers() > 0,
        )?;
        let joint = latest.unwrap_or_default();
        let model = slp_control::RobotModel::lwa3()
            .and_then(|m| m.with_pusher_radius(scenario.pusher.radius_m))
            .map_err(|e| NodeError::Plan {
                message: e.to_string(),
            })?;
        let kin = Kinematics::new(&model);
        let yaw_rad = kin.tool_yaw_rad(&joint.to_state().q_rad);
        let tallest = scenario.heights_m().fold(0.0_f64, f64::max);
        Ok(Self {
            names,
            shutdown,
            timeout,
            force: slp_control::dynamics::ForceEstimator::new(
                slp_control::dynamics::Dynamics::new(&model),
                config.force_estimator_config(),
            ),
            model,
            kin,
            joints,
            status,
            acks,
            trajectories,
            requests,
            answers,
            objects,
            joint,
            newest: ControlStatusMsg::default(),
            seq: 0,
            request_seq: 0,
            n_boxes: scenario.boxes.len(),
            yaw_rad,
            push_z_m: push_height_m(scenario.pusher.radius_m),
            // Until perception has measured the boxes: the scenario's heights stand in for the
            // user's statement of how tall the objects are at most.
            safe_z_m: tallest + SAFE_CLEARANCE_M + scenario.pusher.radius_m,
            settled_ns: 0,
            refused_pushes: 0,
            last_sizes: Vec::new(),
            bad_trajectory: None,
            recalibrations: 0,
            radius_m: scenario.pusher.radius_m,
            pending: None,
            logged: Vec::new(),
            source: format!("slp run, scenario {}", scenario.name),
            cal_plane_z_m: crate::runtime::calibration::calibration_plane_z_m(scenario),
            force_cfg: config.force.clone(),
        })
    }

    /// The pushes done so far whose outcome was observed, as a push log records them.
    #[must_use]
    pub fn push_log(&self) -> &[LoggedPush] {
        &self.logged
    }

    /// Replaces the end of the last logged push of box `box_id` (if the last one is of that
    /// box) with `end`: the pose read in the axes the caller expects (its prediction's).
    pub fn reread_last_end(&mut self, box_id: usize, end: PlanarPose) {
        if let Some(last) = self.logged.last_mut()
            && last.box_id == box_id as u64
        {
            last.end = end.into();
        }
    }

    fn drain(&mut self) {
        while let Ok(Some(s)) = self.joints.receive() {
            self.joint = *s.payload();
        }
        while let Ok(Some(s)) = self.status.receive() {
            self.newest = *s.payload();
        }
    }

    /// The pusher centre from forward kinematics of the newest joint state.
    fn pusher_m(&mut self) -> [f64; 3] {
        self.drain();
        let p = self.kin.pusher_position(&self.joint.to_state().q_rad);
        [p.x, p.y, p.z]
    }

    fn stopped(&self, what: &str) -> Result<(), WorldError> {
        if self.shutdown.is_requested() {
            return Err(WorldError::Stopped(format!("shut down while {what}")));
        }
        Ok(())
    }

    /// Sends `waypoints` as one trajectory, then waits until it is done and the arm has
    /// settled. `after`: what the control node does after it.
    fn run_trajectory(
        &mut self,
        waypoints: &[CartesianWaypoint],
        after: AfterTrajectory,
    ) -> Result<(), WorldError> {
        self.run_sampled(waypoints, after, None)
    }

    /// [`Self::run_trajectory`], feeding the joint states seen during it to `sampler`.
    fn run_sampled(
        &mut self,
        waypoints: &[CartesianWaypoint],
        after: AfterTrajectory,
        sampler: Option<&mut ForceSampler>,
    ) -> Result<(), WorldError> {
        self.seq += 1;
        let seq = self.seq;
        let traj = Trajectory::new(seq, waypoints)
            .map_err(|e| WorldError::Refused(format!("trajectory {seq}: {e}")))?;
        if !self
            .trajectories
            .send(TrajectoryMsg::from_trajectory(&traj, after))
        {
            return Err(fault(format!(
                "sending trajectory {seq} on {} failed",
                self.names.path(topics::TRAJECTORY)
            )));
        }
        // The control node's check: accepted or refused.
        let asked = Instant::now();
        let ack = loop {
            self.stopped("waiting for the control node's answer")?;
            let mut got = None;
            while let Ok(Some(s)) = self.acks.receive() {
                if s.payload().seq == seq {
                    got = Some(*s.payload());
                }
            }
            if let Some(a) = got {
                break a;
            }
            if asked.elapsed() > self.timeout {
                return Err(fault(format!(
                    "the control node did not answer trajectory {seq} within {:.0} s",
                    self.timeout.as_secs_f64()
                )));
            }
            self.acks.wait(WAIT_SLICE);
        };
        if ack.accepted == 0 {
            return Err(WorldError::Refused(format!(
                "the control node refused trajectory {seq} (reason code {})",
                ack.reject_code
            )));
        }
        if after == AfterTrajectory::StopWhenIdle {
            return Ok(());
        }
        // Follow the status until done and settled.
        let mut last_heard = Instant::now();
        let mut collected: Vec<JointStateMsg> = Vec::new();
        let scale = if ack.time_scale.is_finite() && ack.time_scale > 0.0 {
            ack.time_scale
        } else {
            1.0
        };
        loop {
            self.stopped("the arm was moving")?;
            let before = self.newest.tick;
            while let Ok(Some(st)) = self.status.receive() {
                self.newest = *st.payload();
            }
            while let Ok(Some(j)) = self.joints.receive() {
                let js = *j.payload();
                // Every tick once (a heartbeat or a settle repeats one), in order.
                if sampler.is_some() && js.tick > self.joint.tick {
                    collected.push(js);
                }
                self.joint = js;
            }
            let s = self.newest;
            if s.tick != before {
                last_heard = Instant::now();
            }
            if s.last_rejected_seq == seq {
                return Err(WorldError::Refused(format!(
                    "the control loop aborted trajectory {seq} (reason code {})",
                    s.reject_code
                )));
            }
            match s.control_mode() {
                ControlMode::Faulted => {
                    return Err(fault(format!(
                        "the arm faulted during trajectory {seq} (fault code {})",
                        s.fault_kind
                    )));
                }
                ControlMode::Stopped => {
                    return Err(WorldError::Stopped(format!(
                        "the control loop stopped during trajectory {seq}"
                    )));
                }
                _ => {}
            }
            if s.is_done(seq) && s.last_settled_seq == seq {
                self.settled_ns = s.stamp_ns;
                if let Some(smp) = sampler {
                    // The trajectory's time zero is the tick that started it.
                    let t0 = s.last_started_stamp_ns as f64;
                    let mut gaps = 0u64;
                    for w in collected.windows(2) {
                        gaps += w[1].tick.saturating_sub(w[0].tick + 1);
                    }
                    if gaps > 0 {
                        node_log!(
                            "planner",
                            "trajectory {seq}: {gaps} joint states missed (the force estimate uses the rest; this run may not repeat bit for bit)",
                        );
                    }
                    for js in &collected {
                        let t = (js.stamp_ns as f64 - t0) * 1e-9 / scale;
                        smp.feed(&mut self.force, &self.kin, t, &js.to_state());
                    }
                }
                return Ok(());
            }
            if last_heard.elapsed() > self.timeout {
                return Err(fault(format!(
                    "no control status for {:.0} s during trajectory {seq}",
                    self.timeout.as_secs_f64()
                )));
            }
            // The control node's io thread notifies after every batch of statuses.
            self.status.wait(WAIT_SLICE);
        }
    }

    /// Moves the pusher to `to`: up to the safe height first when it is lower, across, down.
    fn move_to(&mut self, to: [f64; 3], after: AfterTrajectory) -> Result<(), WorldError> {
        let from = self.pusher_m();
        let wps = pushes::transfer(from, self.yaw_rad, to, self.safe_z_m);
        self.run_trajectory(&wps, after)
    }

    /// One perception request; waits for its answer.
    fn ask(&mut self, mut req: PerceptionRequestMsg) -> Result<PerceptionAckMsg, WorldError> {
        self.request_seq += 1;
        req.seq = self.request_seq;
        req.not_before_ns = self.settled_ns;
        if !self.requests.send(req) {
            return Err(fault(format!(
                "sending a request on {} failed",
                self.names.path(topics::PERCEPTION_REQUEST)
            )));
        }
        let mut asked = Instant::now();
        let mut resent = false;
        loop {
            self.stopped("waiting for perception")?;
            while let Ok(Some(s)) = self.answers.receive() {
                if s.payload().seq == req.seq {
                    return Ok(*s.payload());
                }
            }
            if asked.elapsed() > self.timeout {
                if resent {
                    return Err(fault(format!(
                        "perception did not answer request {} within {:.0} s, twice",
                        req.seq,
                        self.timeout.as_secs_f64()
                    )));
                }
                // A perception node that died took the request with it (requests are not
                // replayed to a node that starts later): ask once more, for a restarted one.
                node_log!(
                    "planner",
                    "perception did not answer request {} within {:.0} s: asking once more",
                    req.seq,
                    self.timeout.as_secs_f64(),
                );
                resent = true;
                asked = Instant::now();
                if !self.requests.send(req) {
                    return Err(fault(format!(
                        "sending a request on {} failed",
                        self.names.path(topics::PERCEPTION_REQUEST)
                    )));
                }
            }
            self.answers.wait(WAIT_SLICE);
        }
    }

    /// Calibrates the camera: the pusher to each point, a marker request at each, then the
    /// solve with the last `held.len()` points held out.
    ///
    /// # Errors
    /// When too few points can be measured, or perception fails.
    pub fn calibrate(
        &mut self,
        fit: &[[f64; 3]],
        held: &[[f64; 3]],
        markers: &mut Vec<MarkerRecord>,
    ) -> Result<(f64, usize), WorldError> {
        let mut refused = 0;
        let mut held_ok = 0u32;
        for (k, &p) in fit.iter().chain(held).enumerate() {
            match self.move_to(p, AfterTrajectory::Hold) {
                Ok(()) => {}
                Err(WorldError::Refused(why)) => {
                    node_log!("planner", "calibration point {p:.3?} skipped: {why}",);
                    refused += 1;
                    continue;
                }
                Err(e) => return Err(e),
            }
            let world_m = self.pusher_m();
            let ack = self.ask_retrying(
                PerceptionRequestMsg {
                    kind: PerceptionRequestKind::Marker as u32,
                    point_m: world_m,
                    ..PerceptionRequestMsg::default()
                },
                &[
                    perception_code::NO_FRAME,
                    perception_code::BAD_FRAME,
                    perception_code::NO_MARKER,
                ],
            )?;
            if ack.ok == 0 {
                return Err(fault(format!(
                    "calibration: {} at {world_m:.3?}",
                    perception_code::describe(ack.code)
                )));
            }
            if k >= fit.len() {
                held_ok += 1;
            }
            markers.push(MarkerRecord {
                world_m,
                image_px: ack.image_px,
            });
        }
        let ack = self.ask(PerceptionRequestMsg {
            kind: PerceptionRequestKind::Calibrate as u32,
            held_out: held_ok,
            ..PerceptionRequestMsg::default()
        })?;
        if ack.ok == 0 {
            return Err(fault(format!(
                "calibration: {}",
                perception_code::describe(ack.code)
            )));
        }
        Ok((ack.value, refused))
    }

    /// Replaces the next push by a trajectory the control node must refuse (an injected
    /// fault: a planner bug, a corrupted message).
    pub fn inject_bad_trajectory(&mut self, kind: BadTrajectoryKind) {
        self.bad_trajectory = Some(kind);
    }

    /// Sends the injected bad trajectory: from the pusher down through the table, or out of
    /// the arm's reach. The control node must refuse it before it starts; the arm holds.
    fn send_bad_trajectory(&mut self, kind: BadTrajectoryKind) -> Result<PushFeedback, WorldError> {
        let from = self.pusher_m();
        let mut s = pushes::Segments::from(from, self.yaw_rad);
        match kind {
            BadTrajectoryKind::Table => s.go([from[0], from[1], -0.03], VERTICAL_SPEED_M_S),
            BadTrajectoryKind::Joint => s.go([1.6, 0.0, from[2]], TRANSIT_SPEED_M_S),
        }
        let wps = s.into_waypoints();
        node_log!(
            "planner",
            "injected fault: sending a trajectory {kind:?} instead of the next push",
        );
        match self.run_sampled(&wps, AfterTrajectory::Hold, None) {
            Err(WorldError::Refused(why)) => {
                self.refused_pushes += 1;
                Err(WorldError::Refused(format!(
                    "injected bad trajectory: {why}"
                )))
            }
            Err(e) => Err(e),
            Ok(()) => Err(fault(
                "the control node ran an injected trajectory it had to refuse",
            )),
        }
    }

    /// [`Self::ask`], asked again (up to [`ExecTuning::observe_attempts`] times in all) while the
    /// answer fails with one of `transient` (a dropped frame, a marker hidden for a moment).
    fn ask_retrying(
        &mut self,
        req: PerceptionRequestMsg,
        transient: &[u32],
    ) -> Result<PerceptionAckMsg, WorldError> {
        let mut attempt = 1;
        loop {
            let ack = self.ask(req)?;
            if ack.ok != 0
                || !transient.contains(&ack.code)
                || attempt >= ExecTuning::default().observe_attempts
            {
                return Ok(ack);
            }
            node_log!(
                "planner",
                "perception: {} (request {}); asking again",
                perception_code::describe(ack.code),
                ack.seq,
            );
            attempt += 1;
        }
    }

    /// Parks and asks perception for the boxes; also keeps their measured sizes. A frame that
    /// did not come or a box not seen is asked for again; a frame that never comes is an
    /// observation the world could not make ([`WorldError::Refused`]: the executor looks again).
    fn look(&mut self) -> Result<Vec<Option<Seen>>, WorldError> {
        self.move_to(PARK_M, AfterTrajectory::Hold)?;
        let ack = self.ask_retrying(
            PerceptionRequestMsg {
                kind: PerceptionRequestKind::Observe as u32,
                expected: u32::try_from(self.n_boxes).unwrap_or(0),
                ..PerceptionRequestMsg::default()
            },
            &[
                perception_code::NO_FRAME,
                perception_code::BAD_FRAME,
                perception_code::BOX_MISSING,
            ],
        )?;
        if ack.ok == 0 && ack.code == perception_code::NOT_CALIBRATED {
            // Perception restarted (it lost its calibration): calibrate again and look again.
            if self.recalibrations >= MAX_RECALIBRATIONS {
                return Err(fault(format!(
                    "perception lost its calibration {} times",
                    self.recalibrations + 1
                )));
            }
            self.recalibrations += 1;
            node_log!(
                "planner",
                "{}",
                "perception answered uncalibrated (a restarted node?): calibrating again",
            );
            let (fit, held) = crate::runtime::calibration::calibration_targets(self.cal_plane_z_m);
            let mut markers = Vec::new();
            let (residual, _) = self.calibrate(&fit, &held, &mut markers)?;
            node_log!(
                "planner",
                "camera calibrated again from {} points: held-out error {:.2} mm",
                markers.len(),
                residual * 1e3,
            );
            return self.look();
        }
        if ack.ok == 0
            && [perception_code::NO_FRAME, perception_code::BAD_FRAME].contains(&ack.code)
        {
            return Err(WorldError::Refused(format!(
                "perception: {}",
                perception_code::describe(ack.code)
            )));
        }
        if ack.ok == 0 && ack.code != perception_code::BOX_MISSING {
            return Err(fault(format!(
                "perception: {}",
                perception_code::describe(ack.code)
            )));
        }
        // The list was published before the answer.
        let mut list = None;
        while let Ok(Some(s)) = self.objects.receive() {
            if s.payload().request_seq == ack.seq {
                list = Some(*s.payload());
            }
        }
        let Some(list) = list else {
            return Err(fault(format!(
                "perception answered request {} but its object list did not arrive",
                ack.seq
            )));
        };
        let mut out = vec![None; self.n_boxes];
        for b in list.boxes() {
            if let Some(slot) = usize::try_from(b.id).ok().and_then(|i| out.get_mut(i)) {
                *slot = Some((b.pose, b.size_m));
            }
        }
        Ok(out)
    }

    /// The first look: every box's pose and measured size, and the safe height from them.
    ///
    /// # Errors
    /// When a box is not seen.
    pub fn survey(&mut self) -> Result<Vec<(PlanarPose, [f64; 3])>, WorldError> {
        let seen = self.look()?;
        let mut out = Vec::with_capacity(seen.len());
        for (i, s) in seen.into_iter().enumerate() {
            match s {
                Some(b) => out.push(b),
                None => return Err(fault(format!("box {i} is not seen by the camera"))),
            }
        }
        let tallest = out.iter().map(|b| b.1[2]).fold(0.0_f64, f64::max);
        let r = self.push_z_m - PUSH_ABOVE_RADIUS_M;
        self.safe_z_m = self.safe_z_m.max(tallest + SAFE_CLEARANCE_M + r);
        self.last_sizes = out.iter().map(|b| b.1).collect();
        Ok(out)
    }

    /// Parks the arm and asks the control node to stop once it has settled.
    ///
    /// # Errors
    /// As the move.
    pub fn finish(&mut self) -> Result<(), WorldError> {
        self.move_to(PARK_M, AfterTrajectory::StopWhenIdle)
    }

    /// The arm's model (pusher radius from the scenario).
    #[must_use]
    pub fn model(&self) -> &slp_control::RobotModel {
        &self.model
    }

    /// Pusher centre heights, m: during a push, and in transit.
    #[must_use]
    pub fn heights_m(&self) -> (f64, f64) {
        (self.push_z_m, self.safe_z_m)
    }

    /// Trajectories sent so far.
    #[must_use]
    pub fn trajectories(&self) -> u64 {
        self.seq
    }
}

impl World for IpcWorld<'_> {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        let seen: Vec<Option<PlanarPose>> = self
            .look()?
            .into_iter()
            .map(|b| b.map(|(p, _)| p))
            .collect();
        if let Some(pending) = self.pending.take()
            && let Some(Some(end)) = seen.get(pending.box_id).copied()
            && let Some(line) = pending.finish(end, &self.source)
        {
            self.logged.push(line);
        }
        Ok(seen)
    }

    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError> {
        if let Some(kind) = self.bad_trajectory.take() {
            return self.send_bad_trajectory(kind);
        }
        let speed_m_s = match step.push.motion {
            slp_planner::PusherMotion::BodyNormal { speed_m_s } => speed_m_s,
            slp_planner::PusherMotion::WorldStraight { velocity_m_s, .. } => {
                velocity_m_s[0].hypot(velocity_m_s[1])
            }
        };
        let planned = pushes::PlannedPush {
            path_m: &step.pusher_path_m,
            duration_s: step.push.duration_s,
            speed_m_s,
        };
        let push = pushes::compile_push(
            self.pusher_m(),
            self.yaw_rad,
            self.push_z_m,
            self.safe_z_m,
            &planned,
        )
        .map_err(|e| WorldError::Refused(e.to_string()))?;
        let (t_pre, t_contact) = (push.t_pre_s, push.t_contact_s);
        // The force: baseline over the last part of the approach at push height (moving at
        // the push's speed, not touching), the mean along the push over the contact.
        let mut sampler = ForceSampler::new(
            push.dir,
            (
                (t_pre + 0.5 * (t_contact - t_pre), t_contact - 0.02),
                (
                    t_contact + self.force_cfg.impact_s,
                    t_contact + planned.duration_s,
                ),
            ),
            &self.force_cfg,
            PathSampler::new(t_pre, t_contact + planned.duration_s + LOG_AFTER_S),
        );
        let wps = push.waypoints;
        self.force.clear_baseline();
        self.pending = None;
        match self.run_sampled(&wps, AfterTrajectory::Hold, Some(&mut sampler)) {
            Err(WorldError::Refused(why)) => {
                self.refused_pushes += 1;
                Err(WorldError::Refused(why))
            }
            other => other.map(|()| {
                let mean_force_n = sampler.mean_force_n();
                self.pending = Some(PendingPush {
                    box_id: step.box_id,
                    size_m: [
                        step.push.size.length_m,
                        step.push.size.width_m,
                        self.last_sizes.get(step.box_id).map_or(0.0, |s| s[2]),
                    ],
                    start: step.push.start,
                    radius_m: self.radius_m,
                    samples: sampler.log,
                });
                PushFeedback { mean_force_n }
            }),
        }
    }

    fn stop_requested(&self) -> bool {
        self.shutdown.is_requested()
    }
}

/// The problem the executor solves: the lab file's goals, table and tolerance, with the
/// footprints perception measured (the start is the executor's first observation).
///
/// A goal's angle is given in the box's body axes, x along the file's `size[0]`. The camera
/// names the axes its own way (x along the longer side seen), so the goal is turned into the
/// camera's axes: by the quarter turns between the seen heading and the file's rough start
/// where the file gives one; else by a quarter turn where the file's `size[0]` is the shorter
/// side (a footprint's half turn is a symmetry, which the goal check allows).
#[must_use]
pub fn task_of(scenario: &LabScenario, surveyed: &[(PlanarPose, [f64; 3])]) -> Problem {
    let quarter = std::f64::consts::FRAC_PI_2;
    Problem {
        sizes: surveyed
            .iter()
            .map(|(_, s)| BoxSize::new(s[0], s[1]))
            .collect(),
        start: surveyed.iter().map(|(p, _)| *p).collect(),
        goal: scenario
            .boxes
            .iter()
            .zip(surveyed)
            .map(|(b, (seen, _))| {
                let k = match b.start {
                    Some(start) => ((seen.theta_rad - start.theta_rad) / quarter).round(),
                    None if b.size_m[0] < b.size_m[1] => 1.0,
                    None => 0.0,
                };
                PlanarPose::new(b.goal.x_m, b.goal.y_m, b.goal.theta_rad + k * quarter)
            })
            .collect(),
        table: Table {
            center_m: scenario.table.center,
            size_m: scenario.table.size,
        },
        tolerance: Tolerance {
            position_m: scenario.goal_tolerance.position_m,
            angle_rad: scenario.goal_tolerance.angle_rad,
        },
        pusher_radius_m: scenario.pusher.radius_m,
    }
}

/// One progress line.
#[must_use]
pub fn progress_line(p: &Progress) -> String {
    let errors: Vec<String> = p
        .errors
        .iter()
        .zip(&p.c_m)
        .enumerate()
        .map(|(i, ((e, a), c))| {
            format!(
                "box {i}: {:5.1} mm {:5.1} deg c {:4.1} mm",
                e * 1e3,
                a.to_degrees(),
                c * 1e3
            )
        })
        .collect();
    format!(
        "push {:>3}/{}  replans {:>2}  {}{}",
        p.pushes,
        p.max_pushes,
        p.replans,
        errors.join(" | "),
        match p.message() {
            m if m.is_empty() => String::new(),
            m => format!("  ({m})"),
        }
    )
}

/// A connected, calibrated world.
pub struct Prepared<'a> {
    /// The world.
    pub world: IpcWorld<'a>,
    /// Held-out calibration error, m.
    pub residual: f64,
    /// The calibration points measured.
    pub markers: Vec<MarkerRecord>,
    /// Calibration points the arm could not reach.
    pub markers_refused: usize,
}

/// Connects to the control and perception nodes and calibrates the camera with the arm.
///
/// # Errors
/// When a peer does not appear or the calibration fails.
pub fn prepare<'a>(
    node: &iceoryx2::node::Node<Svc>,
    scenario: &LabScenario,
    names: &'a Names,
    shutdown: &'a Shutdown,
    timeout: Duration,
    config: &StackConfig,
) -> Result<Prepared<'a>, NodeError> {
    let mut world = IpcWorld::connect(node, names, shutdown, scenario, timeout, config)?;
    let (fit, held) = crate::runtime::calibration::calibration_targets(world.cal_plane_z_m);
    let mut markers = Vec::new();
    let (residual, markers_refused) =
        world
            .calibrate(&fit, &held, &mut markers)
            .map_err(|e| NodeError::Plan {
                message: e.to_string(),
            })?;
    node_log!(
        "planner",
        "camera calibrated from {} points: held-out error {:.2} mm",
        markers.len(),
        residual * 1e3,
    );
    Ok(Prepared {
        world,
        residual,
        markers,
        markers_refused,
    })
}

/// Runs the mission against the control and perception nodes of `names`.
///
/// # Errors
/// [`NodeError`] when a peer does not appear or the calibration fails; a failed mission (goal
/// not reached, a box lost, a fault during the pushes) is an `Ok` with its reason in the
/// executor's report.
pub fn run_mission(
    scenario: &LabScenario,
    names: &Names,
    shutdown: &Shutdown,
    opts: &MissionOptions,
) -> Result<MissionOutcome, NodeError> {
    let node = create_node(names, "planner")?;
    node_log!(
        "planner",
        "mission on {}: waiting for the control and perception nodes",
        scenario.name,
    );
    let Prepared {
        mut world,
        residual,
        markers,
        markers_refused,
    } = prepare(
        &node,
        scenario,
        names,
        shutdown,
        opts.peer_timeout,
        &opts.config,
    )?;
    let world_err = |e: WorldError| NodeError::Plan {
        message: e.to_string(),
    };
    for f in &opts.faults {
        if let crate::runtime::faults::FaultSpec::BadTrajectory { kind } = *f {
            world.inject_bad_trajectory(kind);
        }
    }
    let surveyed = world.survey().map_err(world_err)?;
    let task = task_of(scenario, &surveyed);
    // The planner's reach: the arm's IK at the heights this world pushes and travels at.
    let reach_spec = ReachSpec {
        push_z_m: world.push_z_m,
        safe_z_m: world.safe_z_m,
        seed: opts.exec.rrt.seed,
    };
    let reach = IkReach::configured(&world.model, &opts.config, opts.exec.rrt.seed)
        .with_heights(world.push_z_m, world.safe_z_m);
    let mut exec_cfg = opts.exec;
    exec_cfg.max_pushes = scenario.limits.max_pushes;
    let show = opts.progress;
    // Hinges from the detector, fed every observation the executor makes (the first, and one
    // after each push): a reported hinge is planned with from the next push on.
    let mut detector =
        slp_perception::hinge::HingeDetector::new(task.sizes.len(), opts.config.hinge_config());
    for (i, s) in task.sizes.iter().enumerate() {
        detector.set_box_size(i, [s.length_m, s.width_m]);
    }
    let mut frame = 0u64;
    let mut detect = |obs: &[PlanarPose]| {
        frame += 1;
        let poses: Vec<Option<PlanarPose>> = obs.iter().copied().map(Some).collect();
        let _ = detector.update(frame, &poses);
        detector
            .hinges()
            .into_iter()
            .map(|h| (h.boxes, h.anchor))
            .collect::<Vec<_>>()
    };
    let progress = |p: &Progress| {
        if show {
            node_log!("run", "{}", progress_line(p));
        }
    };
    let builder = slp_planner::executor::Executor::builder(&task, &reach)
        .config(&exec_cfg)
        .detector(&mut detect);
    let exec = match exec_cfg.estimator {
        slp_planner::EstimatorKind::Friction => builder
            .model::<slp_planner::LearnedFriction>()
            .build()
            .run(&mut world, progress),
        _ => builder.build().run(&mut world, progress),
    };
    node_log!(
        "planner",
        "mission {}: {} pushes, {} replans ({:?})",
        if exec.success { "succeeded" } else { "ended" },
        exec.pushes,
        exec.replans,
        exec.reason,
    );
    if let Err(e) = world.finish() {
        node_log!("planner", "final park: {e}");
    }
    let push_log =
        push_logger::with_executor_ends(std::mem::take(&mut world.logged), &exec.history);
    Ok(MissionOutcome {
        estimator: exec_cfg.estimator.name(),
        exec,
        calibration_error_m: Some(residual),
        markers,
        markers_refused,
        trajectories: world.seq,
        refused_pushes: world.refused_pushes,
        measured_sizes_m: world.last_sizes.clone(),
        reach: reach_spec,
        push_log,
        config: opts.config.clone(),
    })
}
