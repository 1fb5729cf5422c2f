//! The perception node over real iceoryx2 and the real simulator: the test plays the control
//! node's part, publishing the simulator's scene (`sim/scene`, the pusher placed where each
//! calibration point is), and drives the node with requests. Calibration from marker requests;
//! `Observe` gives the boxes within 2 mm and 1 degree of the simulator's truth with the
//! scenario's ids; a box turned by 140 degrees over several observations reads 140 degrees.
//! Every failure is an ack with its code. Each test has its own instance name.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use slp::runtime::ipc::messages::{
    FrameHeaderMsg, ObjectListMsg, PerceptionAckMsg, PerceptionRequestKind, PerceptionRequestMsg,
    SimSceneMsg, TrackedBox, perception_code,
};
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{Names, Shutdown, Svc, create_node, open_topic};
use slp::runtime::nodes::NodeError;
use slp::runtime::nodes::perception::{PerceptionOutcome, PerceptionSetup, run_perception_with};
use slp_control::RobotModel;
use slp_hal::JointVec;
use slp_perception::track::continue_angle;
use slp_sim::scenario::Scenario;
use slp_sim::{Scene, Sim, SimConfig};

const POSITION_M: f64 = 0.002;
const ANGLE_RAD: f64 = 1.0 * std::f64::consts::PI / 180.0;
/// Where the pusher waits while boxes are observed: near the base, high up.
const PARKED_M: [f64; 3] = [0.22, 0.0, 0.28];

struct Rig {
    sim: Sim,
    scenario: Scenario,
    _node: iceoryx2::node::Node<Svc>,
    scenes: Publisher<Svc, SimSceneMsg, ()>,
    requests: Publisher<Svc, PerceptionRequestMsg, ()>,
    acks: Subscriber<Svc, PerceptionAckMsg, ()>,
    objects: Subscriber<Svc, ObjectListMsg, ()>,
    seq: u64,
    stamp_ns: u64,
    shutdown: Shutdown,
    handle: Option<JoinHandle<Result<PerceptionOutcome, NodeError>>>,
}

impl Rig {
    fn new(test: &str, frame_timeout: Duration) -> Self {
        let scenario = Scenario::resolve("three-boxes").unwrap();
        let model = RobotModel::lwa3()
            .unwrap()
            .with_pusher_radius(scenario.pusher.radius_m)
            .unwrap();
        // The arm folded up; the pusher the camera sees is the one this test places.
        let q = JointVec::from_column_slice(&[0.0, -0.3, 0.0, 0.6, 0.0, 0.3, 0.0]);
        let mut sim = Sim::new(&model, &scenario, &SimConfig::default(), &q).unwrap();
        for _ in 0..200 {
            sim.step(&JointVec::zeros());
        }
        let instance = format!("t{}-{test}", std::process::id());
        let names = Names::new(&instance).unwrap();
        let node = create_node(&names, "test").unwrap();
        let scenes = open_topic::<SimSceneMsg>(&node, &names, topics::SIM_SCENE)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let common::perception::Requester {
            requests,
            acks,
            objects,
        } = common::perception::Requester::open(&node, &names);
        let shutdown = Shutdown::new();
        let handle = {
            let (s, sd) = (scenario.clone(), shutdown.clone());
            std::thread::spawn(move || {
                let setup = PerceptionSetup::sim(&names, &s, frame_timeout)?;
                run_perception_with(&names, &sd, setup)
            })
        };
        let mut rig = Self {
            sim,
            scenario,
            _node: node,
            scenes,
            requests,
            acks,
            objects,
            seq: 0,
            stamp_ns: 0,
            shutdown,
            handle: Some(handle),
        };
        rig.wait_for_node();
        rig
    }

    /// Requests sent before the node subscribes are lost (no history): ping with a request of
    /// an unknown kind until one is answered (with UNKNOWN_REQUEST).
    fn wait_for_node(&mut self) {
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "no perception node"
            );
            self.seq += 1;
            self.send(PerceptionRequestMsg {
                kind: 77,
                ..PerceptionRequestMsg::default()
            });
            std::thread::sleep(Duration::from_millis(20));
            if let Some(a) = self.acks.receive().unwrap() {
                let a = *a.payload();
                assert_eq!(a.ok, 0);
                assert_eq!(a.code, perception_code::UNKNOWN_REQUEST);
                break;
            }
        }
        // Skip the answers to the other pings.
        std::thread::sleep(Duration::from_millis(100));
        while self.acks.receive().unwrap().is_some() {}
    }

    fn send(&self, mut r: PerceptionRequestMsg) {
        r.seq = self.seq;
        assert!(slp::runtime::ipc::send_now(&self.requests, r));
    }

    /// The scene of the simulator, with the pusher at `pusher` (none drawn for `None`), and a
    /// stamp later than every earlier one.
    fn scene(&mut self, pusher: Option<[f64; 3]>) -> SimSceneMsg {
        let s = Scene::from_sim(&self.sim, &self.scenario);
        self.stamp_ns = self.sim.time_ns().max(self.stamp_ns + 1);
        let mut m = SimSceneMsg {
            stamp_ns: self.stamp_ns,
            count: u32::try_from(s.boxes.len()).unwrap(),
            has_pusher: u32::from(pusher.is_some()),
            pusher_m: pusher.unwrap_or_default(),
            pusher_radius_m: self.scenario.pusher.radius_m,
            ..SimSceneMsg::default()
        };
        for (dst, b) in m.boxes.iter_mut().zip(&s.boxes) {
            *dst = [b.pose.x_m, b.pose.y_m, b.pose.theta_rad, b.base_z_m];
        }
        m
    }

    fn publish(&self, m: SimSceneMsg) {
        assert!(slp::runtime::ipc::send_now(&self.scenes, m));
    }

    /// Sends `r` (its `seq` set here) and waits for its ack.
    fn ask(&mut self, r: PerceptionRequestMsg) -> PerceptionAckMsg {
        self.seq += 1;
        self.send(r);
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "no ack for request {}",
                self.seq
            );
            if let Some(a) = self.acks.receive().unwrap() {
                if a.payload().seq == self.seq {
                    return *a.payload();
                }
            } else {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }

    /// The object list answering request `seq` (published before its ack).
    fn objects_for(&mut self, seq: u64) -> Vec<TrackedBox> {
        while let Some(o) = self.objects.receive().unwrap() {
            if o.payload().request_seq == seq {
                return o.payload().boxes().collect();
            }
        }
        panic!("no object list for request {seq}");
    }

    fn marker(&mut self, point_m: [f64; 3]) -> PerceptionAckMsg {
        let m = self.scene(Some(point_m));
        self.publish(m);
        self.ask(PerceptionRequestMsg {
            kind: PerceptionRequestKind::Marker as u32,
            not_before_ns: m.stamp_ns,
            point_m,
            ..PerceptionRequestMsg::default()
        })
    }

    /// Marker requests at `slp perceive`'s calibration points, then the calibration; the
    /// held-out residual.
    fn calibrate(&mut self) -> f64 {
        let z = 0.08;
        let mut pts = Vec::new();
        for &x in &[0.32, 0.45, 0.58] {
            for &y in &[-0.22, 0.0, 0.22] {
                pts.push([x, y, z]);
            }
        }
        for &(x, y) in &[(0.34, -0.18), (0.56, 0.18), (0.56, -0.18), (0.34, 0.18)] {
            pts.push([x, y, z + 0.10]);
        }
        pts.push([0.45, 0.0, z + 0.20]);
        pts.push([0.40, 0.10, z + 0.16]);
        let held = [
            [0.385, 0.11, z],
            [0.515, -0.11, z],
            [0.385, -0.11, z],
            [0.515, 0.11, z],
            [0.45, -0.05, z + 0.12],
        ];
        pts.extend(held);
        for p in pts {
            let a = self.marker(p);
            assert_eq!((a.ok, a.code), (1, 0), "marker at {p:?}");
            assert!(a.image_px.iter().all(|v| v.is_finite() && *v > 0.0));
        }
        let a = self.ask(PerceptionRequestMsg {
            kind: PerceptionRequestKind::Calibrate as u32,
            held_out: u32::try_from(held.len()).unwrap(),
            ..PerceptionRequestMsg::default()
        });
        assert_eq!((a.ok, a.code), (1, 0));
        a.value
    }

    /// Publishes the scene (`edit`ed) and observes it; the ack, the list and the wall time.
    fn observe(
        &mut self,
        expected: u32,
        edit: impl FnOnce(&mut SimSceneMsg),
    ) -> (PerceptionAckMsg, Vec<TrackedBox>, Duration) {
        let mut m = self.scene(Some(PARKED_M));
        edit(&mut m);
        self.publish(m);
        let start = Instant::now();
        let a = self.ask(PerceptionRequestMsg {
            kind: PerceptionRequestKind::Observe as u32,
            not_before_ns: m.stamp_ns,
            expected,
            ..PerceptionRequestMsg::default()
        });
        let dt = start.elapsed();
        let list = if a.frame_stamp_ns != 0 {
            assert_eq!(a.frame_stamp_ns, m.stamp_ns);
            self.objects_for(a.seq)
        } else {
            Vec::new()
        };
        (a, list, dt)
    }

    fn stop(mut self) -> PerceptionOutcome {
        self.shutdown.request();
        self.handle.take().unwrap().join().unwrap().unwrap()
    }
}

/// The largest position and angle errors of `list` against the simulator, angles compared
/// directly (they are continuous, not modulo the symmetry) with `truth_theta[id]`.
fn errors(sim: &Sim, list: &[TrackedBox], truth_theta: &[f64]) -> (f64, f64) {
    let mut worst = (0.0f64, 0.0f64);
    for b in list {
        let i = b.id as usize;
        let t = sim.box_pose(i);
        let d = (b.pose.x_m - t.x_m).hypot(b.pose.y_m - t.y_m);
        let a = (b.pose.theta_rad - truth_theta[i]).abs();
        worst = (worst.0.max(d), worst.1.max(a));
    }
    worst
}

#[test]
fn calibrates_observes_and_tracks_a_turn() {
    let mut rig = Rig::new("turn", Duration::from_secs(5));
    let residual = rig.calibrate();
    assert!(residual < 0.001, "held-out residual {residual} m");

    let (a, list, dt) = rig.observe(3, |_| {});
    assert_eq!((a.ok, a.code, a.value), (1, 0, 3.0));
    let ids: Vec<u32> = list.iter().map(|b| b.id).collect();
    assert_eq!(ids, vec![0, 1, 2]);
    let mut truth: Vec<f64> = (0..3).map(|i| rig.sim.box_pose(i).theta_rad).collect();
    let (e_pos, e_ang) = errors(&rig.sim, &list, &truth);
    eprintln!(
        "first observe: {:.2} mm, {:.3} deg worst; {:.1} ms request to ack",
        e_pos * 1e3,
        e_ang.to_degrees(),
        dt.as_secs_f64() * 1e3
    );
    assert!(e_pos < POSITION_M && e_ang < ANGLE_RAD, "{list:?}");
    for (b, spec) in list.iter().zip(&rig.scenario.boxes) {
        assert!((b.size_m[0] - spec.size_m[0]).abs() < 0.003, "{b:?}");
        assert!((b.size_m[1] - spec.size_m[1]).abs() < 0.003, "{b:?}");
    }

    // Turn box 0 (a 10 x 6 cm rectangle) by about 140 degrees, some 24 degrees between
    // observations: each step is less than half its symmetry, so the angle must read 140
    // degrees more, not wrap.
    let start_theta = list[0].pose.theta_rad;
    let start_truth = truth[0];
    let omega = 1.0;
    let steps = (25f64.to_radians() / omega * 1000.0).round() as usize;
    let mut times = Vec::new();
    for k in 0..6 {
        for _ in 0..steps {
            rig.sim.set_box_velocity(0, [0.0, 0.0], omega);
            rig.sim.step(&JointVec::zeros());
        }
        for _ in 0..300 {
            rig.sim.set_box_velocity(0, [0.0, 0.0], 0.0);
            rig.sim.step(&JointVec::zeros());
        }
        for (i, t) in truth.iter_mut().enumerate() {
            *t = continue_angle(
                rig.sim.box_pose(i).theta_rad,
                *t,
                2.0 * std::f64::consts::PI,
            );
        }
        let (a, list, dt) = rig.observe(3, |_| {});
        times.push(dt.as_secs_f64() * 1e3);
        assert_eq!((a.ok, a.code), (1, 0), "observation {k}");
        assert_eq!(list.iter().map(|b| b.id).collect::<Vec<_>>(), vec![0, 1, 2]);
        let (e_pos, e_ang) = errors(&rig.sim, &list, &truth);
        assert!(
            e_pos < POSITION_M && e_ang < ANGLE_RAD,
            "observation {k}: {:.2} mm, {:.3} deg: {list:?} vs {truth:?}",
            e_pos * 1e3,
            e_ang.to_degrees()
        );
    }
    let (_, list, _) = rig.observe(3, |_| {});
    let turned = (list[0].pose.theta_rad - start_theta).to_degrees();
    let truly = (truth[0] - start_truth).to_degrees();
    eprintln!(
        "box 0 turned {turned:.2} deg (truth {truly:.2}); observe request to ack: {:.1} ms mean ({times:.1?})",
        times.iter().sum::<f64>() / times.len() as f64
    );
    assert!(truly > 120.0, "{truly}");
    assert!((turned - truly).abs() < 1.0, "{turned} vs {truly}");

    let out = rig.stop();
    assert_eq!(out.marker, 20);
    assert_eq!(out.calibrate, 1);
    assert_eq!(out.observe, 8);
    assert_eq!(out.failures, out.unknown);
    assert_eq!(out.frames, 28);
    assert_eq!(out.frames_published, 28);
    assert_eq!(out.last_boxes.len(), 3);
    assert_eq!(out.calibration_points, 20);
    assert!(out.calibration_residual_m.is_some_and(|r| r < 0.001));
}

#[test]
fn failures_are_acks_with_codes() {
    let timeout = Duration::from_millis(300);
    let mut rig = Rig::new("garbage", timeout);
    let code = |a: PerceptionAckMsg| (a.ok, a.code);

    // An unknown kind (the start-up ping already was one; once more with a kind past the
    // known ones).
    let a = rig.ask(PerceptionRequestMsg {
        kind: 4,
        ..PerceptionRequestMsg::default()
    });
    assert_eq!(code(a), (0, perception_code::UNKNOWN_REQUEST));

    // Observing before calibrating.
    let (a, list, _) = rig.observe(3, |_| {});
    assert_eq!(code(a), (0, perception_code::NOT_CALIBRATED));
    assert!(list.is_empty());

    // Calibrating with nothing to calibrate from.
    let a = rig.ask(PerceptionRequestMsg {
        kind: PerceptionRequestKind::Calibrate as u32,
        held_out: 2,
        ..PerceptionRequestMsg::default()
    });
    assert_eq!(code(a), (0, perception_code::CALIBRATION_FAILED));

    // A frame from the future never comes: NO_FRAME, within the timeout.
    let start = Instant::now();
    let a = rig.ask(PerceptionRequestMsg {
        kind: PerceptionRequestKind::Marker as u32,
        not_before_ns: u64::MAX / 2,
        point_m: [0.45, 0.0, 0.08],
        ..PerceptionRequestMsg::default()
    });
    let waited = start.elapsed();
    assert_eq!(code(a), (0, perception_code::NO_FRAME));
    assert!(
        waited >= timeout && waited < timeout + Duration::from_secs(2),
        "{waited:?}"
    );

    // No pusher in the scene: no marker.
    let m = rig.scene(None);
    rig.publish(m);
    let a = rig.ask(PerceptionRequestMsg {
        kind: PerceptionRequestKind::Marker as u32,
        not_before_ns: m.stamp_ns,
        point_m: [0.45, 0.0, 0.08],
        ..PerceptionRequestMsg::default()
    });
    assert_eq!(code(a), (0, perception_code::NO_MARKER));

    // A marker with a non-finite point.
    let m = rig.scene(Some([0.45, 0.0, 0.08]));
    rig.publish(m);
    let a = rig.ask(PerceptionRequestMsg {
        kind: PerceptionRequestKind::Marker as u32,
        not_before_ns: m.stamp_ns,
        point_m: [f64::NAN, 0.0, 0.08],
        ..PerceptionRequestMsg::default()
    });
    assert_eq!(code(a), (0, perception_code::CALIBRATION_FAILED));

    // A scene that cannot be rendered.
    let mut m = rig.scene(Some(PARKED_M));
    m.boxes[1][0] = f64::INFINITY;
    rig.publish(m);
    let a = rig.ask(PerceptionRequestMsg {
        kind: PerceptionRequestKind::Marker as u32,
        not_before_ns: m.stamp_ns,
        point_m: PARKED_M,
        ..PerceptionRequestMsg::default()
    });
    assert_eq!(code(a), (0, perception_code::BAD_FRAME));

    assert!(rig.calibrate() < 0.001);

    // Box 2 missing from the scene: the list still comes, with the others' ids; then the ack
    // says BOX_MISSING.
    let (a, list, _) = rig.observe(3, |m| m.count = 2);
    assert_eq!(code(a), (0, perception_code::BOX_MISSING));
    assert_eq!(a.value, 2.0);
    assert_eq!(list.iter().map(|b| b.id).collect::<Vec<_>>(), vec![0, 1]);
    // Without an expectation it is no failure.
    let (a, list, _) = rig.observe(0, |m| m.count = 2);
    assert_eq!(code(a), (1, 0));
    assert_eq!(list.len(), 2);
    // Box 2 comes back and gets its label.
    let (a, list, _) = rig.observe(3, |_| {});
    assert_eq!(code(a), (1, 0));
    let truth: Vec<f64> = (0..3).map(|i| rig.sim.box_pose(i).theta_rad).collect();
    let (e_pos, e_ang) = errors(&rig.sim, &list, &truth);
    assert_eq!(list.iter().map(|b| b.id).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert!(e_pos < POSITION_M && e_ang < ANGLE_RAD, "{list:?}");

    let out = rig.stop();
    // Failures: the pings (at least one), the unknown kind, not calibrated, the empty
    // calibration, no frame, no marker, the NaN point, the bad scene, box missing.
    assert_eq!(out.failures, out.unknown + 7);
    assert!(out.unknown >= 2);
}

#[test]
fn frames_are_published_for_other_nodes() {
    let mut rig = Rig::new("frames", Duration::from_secs(5));
    let names = Names::new(&format!("t{}-frames", std::process::id())).unwrap();
    let node = create_node(&names, "test-frames").unwrap();
    let qos = topics::CAMERA_FRAME.qos();
    let frames = node
        .service_builder(&names.service(topics::CAMERA_FRAME).unwrap())
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeaderMsg>()
        .history_size(qos.history)
        .subscriber_max_buffer_size(qos.buffer)
        .enable_safe_overflow(true)
        .open_or_create()
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let a = rig.marker([0.45, 0.0, 0.08]);
    assert_eq!(a.ok, 1);
    let s = frames.receive().unwrap().expect("a frame");
    let mut f = slp_hal::GrayFrame::default();
    s.user_header().to_frame(s.payload(), &mut f).unwrap();
    assert_eq!((f.width_px, f.height_px), (640, 480));
    assert_eq!(f.stamp_ns, a.frame_stamp_ns);
    // The marker is where the ack says.
    let [u, v] = a.image_px.map(|c| c as u32);
    assert!(f.pixels[(v * 640 + u) as usize] > 240);
    drop(s);
    let out = rig.stop();
    assert_eq!(out.frames_published, 1);
}
