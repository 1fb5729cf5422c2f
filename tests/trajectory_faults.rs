//! The fault "a trajectory that would cross the table or a joint limit", at the node level: the
//! control node (simulated arm, lockstep) is sent, over iceoryx2 like a planner, a valid
//! trajectory and then trajectories that dip below the table, wind joint 1 past its limit, or
//! are malformed. Each bad one is refused with an ack naming the reason (the `reject_code` of
//! `slp::runtime::ipc::messages::reject_code`, 100 for a malformed message), nothing starts, and the arm
//! holds where it was: joints unchanged and at rest, the loop ticking, no fault.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use nalgebra::Vector3;
use slp::runtime::ipc::messages::TrajectoryAckMsg;
use slp::runtime::ipc::messages::{
    AfterTrajectory, ControlCommandKind, ControlCommandMsg, ControlMode, ControlStatusMsg,
    JointStateMsg, TrajectoryMsg, reject_code,
};
use slp::runtime::ipc::ports::REJECT_MALFORMED;
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{Names, Svc, create_node, open_topic};
use slp::runtime::nodes::{NodeOptions, run_backend_control};
use slp_control::controller::RejectReason;
use slp_control::kinematics::Kinematics;
use slp_control::{RobotModel, Trajectory};
use slp_hal::{CartesianWaypoint, JointVec};
use slp_sim::scenario::Scenario;

/// The planner's side of the control services, and the test's eyes.
struct Planner {
    _node: iceoryx2::node::Node<Svc>,
    trajectories: Publisher<Svc, TrajectoryMsg, ()>,
    acks: Subscriber<Svc, TrajectoryAckMsg, ()>,
    status: Subscriber<Svc, ControlStatusMsg, ()>,
    joints: Subscriber<Svc, JointStateMsg, ()>,
    commands: Publisher<Svc, ControlCommandMsg, ()>,
    newest: ControlStatusMsg,
    newest_joints: Option<JointStateMsg>,
}

impl Planner {
    fn new(inst: &str) -> Self {
        let names = Names::new(inst).unwrap();
        let node = create_node(&names, "test-planner").unwrap();
        let trajectories = open_topic::<TrajectoryMsg>(&node, &names, topics::TRAJECTORY)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let acks = open_topic::<TrajectoryAckMsg>(&node, &names, topics::TRAJECTORY_ACK)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let status = open_topic::<ControlStatusMsg>(&node, &names, topics::CONTROL_STATUS)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let joints = open_topic::<JointStateMsg>(&node, &names, topics::JOINT_STATE)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let commands = open_topic::<ControlCommandMsg>(&node, &names, topics::CONTROL_COMMAND)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        Self {
            _node: node,
            trajectories,
            acks,
            status,
            joints,
            commands,
            newest: ControlStatusMsg::default(),
            newest_joints: None,
        }
    }

    fn update(&mut self) {
        while let Some(s) = self.status.receive().unwrap() {
            self.newest = *s.payload();
        }
        while let Some(s) = self.joints.receive().unwrap() {
            self.newest_joints = Some(*s.payload());
        }
    }

    fn wait_for(&mut self, what: &str, mut cond: impl FnMut(&Self) -> bool) {
        let start = Instant::now();
        loop {
            self.update();
            if cond(self) {
                return;
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "timed out waiting for {what}; last status {:?}",
                self.newest
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Sends `msg` (again every 100 ms until the control node's subscriber has it) and returns
    /// its ack.
    fn send(&mut self, msg: TrajectoryMsg) -> TrajectoryAckMsg {
        let start = Instant::now();
        let mut last_sent: Option<Instant> = None;
        loop {
            if last_sent.is_none_or(|t| t.elapsed() > Duration::from_millis(100))
                && self.trajectories.send_copy(msg).unwrap() > 0
            {
                last_sent = Some(Instant::now());
            }
            while let Some(a) = self.acks.receive().unwrap() {
                if a.payload().seq == msg.seq {
                    return *a.payload();
                }
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "no ack for trajectory {}",
                msg.seq
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn joints(&self) -> JointStateMsg {
        self.newest_joints.expect("a joint state")
    }
}

fn msg(seq: u64, wps: &[CartesianWaypoint]) -> TrajectoryMsg {
    TrajectoryMsg::from_trajectory(&Trajectory::new(seq, wps).unwrap(), AfterTrajectory::Hold)
}

/// Largest joint change and speed between `from` and now, over `ticks` more control ticks.
fn watch_hold(p: &mut Planner, from: &JointStateMsg, ticks: u64) -> (f64, f64) {
    let until = p.newest.tick + ticks;
    let (mut moved, mut speed) = (0.0f64, 0.0f64);
    let start = Instant::now();
    while p.newest.tick < until {
        p.update();
        let j = p.joints();
        for i in 0..7 {
            moved = moved.max((j.q_rad[i] - from.q_rad[i]).abs());
            speed = speed.max(j.qd_rad_s[i].abs());
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the loop stopped ticking"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    (moved, speed)
}

#[test]
fn trajectories_crossing_the_table_or_a_joint_limit_are_refused_and_the_arm_holds() {
    let scenario = Scenario::resolve("three-boxes").unwrap();
    let opts = NodeOptions {
        instance: format!("t{}-trajfaults", std::process::id()),
        peer_timeout: Duration::from_secs(60),
        after: AfterTrajectory::Hold,
        ..NodeOptions::default()
    };
    let control_opts = opts.clone();
    let sc = scenario.clone();
    let control = std::thread::spawn(move || run_backend_control(&sc, &control_opts));
    let mut p = Planner::new(&opts.instance);
    p.wait_for("the first joint state", |p| p.newest_joints.is_some());

    let kin = Kinematics::new(
        &RobotModel::lwa3()
            .unwrap()
            .with_pusher_radius(scenario.pusher.radius_m)
            .unwrap(),
    );
    let q0 = JointVec::from_column_slice(&p.joints().q_rad);
    let p0: Vector3<f64> = kin.pusher_position(&q0);
    let yaw = kin.tool_yaw_rad(&q0);
    let at = |x: f64, y: f64, z: f64, t: f64| CartesianWaypoint {
        x_m: x,
        y_m: y,
        z_m: z,
        yaw_rad: yaw,
        t_s: t,
    };

    // 1: a valid trajectory (3 cm along x and back, at the start height): accepted, runs, done.
    let ack = p.send(msg(
        1,
        &[
            at(p0.x, p0.y, p0.z, 0.0),
            at(p0.x + 0.03, p0.y, p0.z, 1.0),
            at(p0.x, p0.y, p0.z, 2.0),
        ],
    ));
    assert_eq!((ack.accepted, ack.reject_code), (1, 0), "{ack:?}");
    p.wait_for("trajectory 1 to finish", |p| p.newest.is_done(1));
    p.wait_for("the arm to come to rest", |p| {
        p.joints().qd_rad_s.iter().all(|v| v.abs() < 1e-4)
    });
    let held = p.joints();
    let p_held = kin.pusher_position(&JointVec::from_column_slice(&held.q_rad));

    let below_table = reject_code(&RejectReason::BelowTable {
        t_s: 0.0,
        z_m: 0.0,
        min_z_m: 0.0,
    });
    let unreachable = reject_code(&RejectReason::Unreachable {
        t_s: 0.0,
        target_m: [0.0; 3],
        reason: "",
    });
    // Twice round the base at the held radius: joint 1 would pass its limit.
    let (r, phi0) = (p_held.x.hypot(p_held.y), p_held.y.atan2(p_held.x));
    let mut orbit = vec![at(p_held.x, p_held.y, p_held.z, 0.0)];
    for k in 1..=9 {
        let phi = phi0 + 1.5 * f64::from(k);
        orbit.push(at(
            r * phi.cos(),
            r * phi.sin(),
            p_held.z,
            2.0 * f64::from(k),
        ));
    }
    let mut malformed = msg(5, &orbit);
    malformed.len = 1_000;
    let bad: [(&str, TrajectoryMsg, u32); 4] = [
        (
            "down through the table top",
            msg(
                2,
                &[
                    at(p_held.x, p_held.y, p_held.z, 0.0),
                    at(p_held.x, p_held.y, -0.01, 1.5),
                    at(p_held.x + 0.05, p_held.y, -0.01, 2.5),
                ],
            ),
            below_table,
        ),
        (
            "a pusher surface 1 mm into the table",
            msg(
                3,
                &[
                    at(p_held.x, p_held.y, p_held.z, 0.0),
                    at(p_held.x, p_held.y, scenario.pusher.radius_m - 0.001, 1.5),
                ],
            ),
            below_table,
        ),
        ("joint 1 past its limit", msg(4, &orbit), unreachable),
        ("a malformed message", malformed, REJECT_MALFORMED),
    ];
    for (what, m, code) in bad {
        let ack = p.send(m);
        assert_eq!(ack.accepted, 0, "{what}: accepted {ack:?}");
        assert_eq!(ack.reject_code, code, "{what}: {ack:?}");
        // Nothing started; the loop keeps ticking and the arm holds still for 1.5 s of loop
        // time (the refused trajectory would have moved it within that).
        let (moved, speed) = watch_hold(&mut p, &held, 1_500);
        // (The simulated servos settle by micro-radians; a started trajectory moves centimetres.)
        assert!(
            moved < 1e-4,
            "{what}: a joint moved {moved} rad while holding"
        );
        assert!(
            speed < 1e-3,
            "{what}: a joint moves at {speed} rad/s while holding"
        );
        assert_eq!(p.newest.last_started_seq, 1, "{what}");
        assert_eq!(p.newest.control_mode(), ControlMode::Holding, "{what}");
        assert_eq!(p.newest.fault_kind, 0, "{what}");
    }

    assert!(
        p.commands
            .send_copy(ControlCommandMsg::new(1, ControlCommandKind::Stop))
            .is_ok()
    );
    let (report, summary) = control.join().unwrap().unwrap();
    assert!(summary.fault.is_none(), "{:?}", summary.fault);
    assert_eq!(report.trajectories_done, 1);
    // The check is the line of defence: the loop itself never saw the refused trajectories.
    assert_eq!(summary.trajectories_rejected, 0);
}
