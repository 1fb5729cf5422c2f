//! The iceoryx2 payloads: conversions to and from the library types, and a trip through real
//! iceoryx2 shared memory for every payload. Each test uses its own instance name (with the
//! process id) so parallel tests never share a service.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use slp::runtime::ipc::messages::TrajectoryAckMsg;
use slp::runtime::ipc::messages::{
    AfterTrajectory, ControlCommandKind, ControlCommandMsg, ControlMode, ControlStatusMsg,
    EventCode, FrameHeaderMsg, JointStateMsg, MAX_OBJECTS, ObjectListMsg, PerceptionRequestKind,
    PerceptionRequestMsg, ToolPoseMsg, TrackedBox, TrajectoryMsg, TrajectoryMsgError, fault_code,
    fault_kind,
};
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{IpcError, Names, Svc, Topic, create_node, open_topic};
use slp_control::Trajectory;
use slp_control::controller::{RejectReason, StepOutput};
use slp_control::interpolator::MAX_WAYPOINTS;
use slp_control::runner::{RunnerEvent, RunnerStatus};
use slp_hal::{ArmState, CartesianWaypoint, ErrorKind, GrayFrame, JointVec, PlanarPose};

fn names(test: &str) -> Names {
    Names::new(&format!("t{}-{test}", std::process::id())).unwrap()
}

fn state() -> ArmState {
    ArmState {
        stamp_ns: 123_456_789,
        q_rad: JointVec::from_fn(|i, _| 0.1 * i as f64 - 0.3),
        qd_rad_s: JointVec::from_fn(|i, _| -0.01 * i as f64),
        effort_nm: JointVec::from_fn(|i, _| 2.5 + i as f64),
    }
}

fn trajectory(seq: u64, n: usize) -> Trajectory {
    let wps: Vec<CartesianWaypoint> = (0..n)
        .map(|i| CartesianWaypoint {
            x_m: 0.4 + 0.001 * i as f64,
            y_m: -0.1,
            z_m: 0.05 + 0.002 * i as f64,
            yaw_rad: 0.3,
            t_s: 0.25 * i as f64,
        })
        .collect();
    Trajectory::new(seq, &wps).unwrap()
}

#[test]
fn joint_state_round_trip() {
    let s = state();
    let m = JointStateMsg::from_state(&s, 42);
    assert_eq!(m.tick, 42);
    assert_eq!(m.to_state(), s);
}

#[test]
fn tool_pose_round_trip() {
    let pose = Isometry3::from_parts(
        Translation3::new(0.4, -0.2, 0.07),
        UnitQuaternion::from_euler_angles(3.1, 0.05, -0.7),
    );
    let back = ToolPoseMsg::from_pose(7, &pose).pose();
    assert!((back.translation.vector - pose.translation.vector).norm() < 1e-15);
    assert!(back.rotation.angle_to(&pose.rotation) < 1e-12);
}

#[test]
fn trajectory_round_trip_every_length() {
    for n in [2, 5, MAX_WAYPOINTS] {
        let t = trajectory(9, n);
        let m = TrajectoryMsg::from_trajectory(&t, AfterTrajectory::StopWhenIdle);
        assert_eq!(m.len as usize, n);
        assert_eq!(m.after().unwrap(), AfterTrajectory::StopWhenIdle);
        assert_eq!(m.to_trajectory().unwrap(), t);
    }
}

#[test]
fn malformed_trajectories_are_refused() {
    let mut m = TrajectoryMsg::from_trajectory(&trajectory(3, 4), AfterTrajectory::Hold);
    m.len = (MAX_WAYPOINTS + 1) as u32;
    assert!(matches!(
        m.to_trajectory(),
        Err(TrajectoryMsgError::Length { seq: 3, .. })
    ));
    m.len = 4;
    m.waypoints[2].t_s = f64::NAN;
    assert!(matches!(
        m.to_trajectory(),
        Err(TrajectoryMsgError::Invalid { seq: 3, .. })
    ));
    m.after = 7;
    assert!(matches!(
        m.after(),
        Err(TrajectoryMsgError::After { code: 7, .. })
    ));
    assert!(TrajectoryMsg::default().to_trajectory().is_err());
}

fn status(tick: u64, active: Option<u64>, event: Option<RunnerEvent>) -> RunnerStatus {
    RunnerStatus {
        tick,
        state: state(),
        output: StepOutput {
            active_seq: active,
            tracking_error_m: 0.002,
            ..StepOutput::default()
        },
        overruns: 3,
        event,
    }
}

#[test]
fn control_status_keeps_sticky_fields() {
    let mut m = ControlStatusMsg::default();
    m.update(&status(1, Some(5), Some(RunnerEvent::Started { seq: 5 })));
    assert_eq!(m.control_mode(), ControlMode::Tracking);
    assert_eq!(m.event, EventCode::Started as u32);
    assert_eq!((m.active_seq, m.last_started_seq), (5, 5));
    m.update(&status(2, Some(5), None));
    assert_eq!(m.event, EventCode::None as u32);
    assert_eq!(m.last_started_seq, 5);
    assert!(!m.is_done(5));
    m.update(&status(3, None, Some(RunnerEvent::Done { seq: 5 })));
    assert!(m.is_done(5));
    assert_eq!(m.control_mode(), ControlMode::Holding);
    m.update(&status(
        4,
        None,
        Some(RunnerEvent::Rejected {
            seq: 6,
            reason: RejectReason::StartTooFar {
                distance_m: 0.1,
                tolerance_m: 0.01,
            },
        }),
    ));
    assert_eq!((m.last_rejected_seq, m.reject_code), (6, 1));
    assert!(m.is_done(5));
    m.update(&status(
        5,
        None,
        Some(RunnerEvent::Fault {
            kind: ErrorKind::Communication,
        }),
    ));
    assert_eq!(m.control_mode(), ControlMode::Faulted);
    assert_eq!(fault_kind(m.fault_kind), Some(ErrorKind::Communication));
    assert_eq!(m.overruns, 3);
}

#[test]
fn fault_codes_round_trip() {
    for k in [
        ErrorKind::InvalidState,
        ErrorKind::LimitViolation,
        ErrorKind::NotANumber,
        ErrorKind::Timeout,
        ErrorKind::Communication,
        ErrorKind::DeviceFault,
        ErrorKind::Halted,
        ErrorKind::Configuration,
    ] {
        assert_eq!(fault_kind(fault_code(k)), Some(k));
    }
    assert_eq!(fault_kind(0), None);
}

#[test]
fn commands_round_trip() {
    for k in [ControlCommandKind::Stop, ControlCommandKind::StopWhenIdle] {
        assert_eq!(ControlCommandMsg::new(1, k).command_kind(), Some(k));
    }
    let unknown = ControlCommandMsg {
        kind: 77,
        ..ControlCommandMsg::default()
    };
    assert_eq!(unknown.command_kind(), None);
}

fn boxes(n: usize) -> Vec<TrackedBox> {
    (0..n)
        .map(|i| TrackedBox {
            id: i as u32 + 1,
            pose: PlanarPose::new(0.3 + 0.01 * i as f64, -0.2, 0.1 * i as f64),
            size_m: [0.1, 0.05, 0.04],
            stamp_ns: 1_000 + i as u64,
        })
        .collect()
}

#[test]
fn object_list_round_trip_and_capacity() {
    let b = boxes(MAX_OBJECTS);
    let m = ObjectListMsg::new(5, 2, &b).unwrap();
    assert_eq!(m.boxes().collect::<Vec<_>>(), b);
    assert!(ObjectListMsg::new(5, 2, &boxes(MAX_OBJECTS + 1)).is_err());
    let mut bad = m;
    bad.count = 1_000;
    assert_eq!(bad.boxes().count(), MAX_OBJECTS);
}

#[test]
fn frame_header_round_trip_and_size_check() {
    let f = GrayFrame {
        width_px: 4,
        height_px: 3,
        stamp_ns: 99,
        pixels: (0..12).collect(),
    };
    let h = FrameHeaderMsg::of(&f, 8);
    let mut back = GrayFrame::default();
    h.to_frame(&f.pixels, &mut back).unwrap();
    assert_eq!(back, f);
    assert!(h.to_frame(&f.pixels[..11], &mut back).is_err());
}

#[test]
fn bad_instance_names_are_refused() {
    for bad in ["", "a/b", "with space", &"x".repeat(65)] {
        assert!(matches!(
            Names::new(bad),
            Err(IpcError::InstanceName { .. })
        ));
    }
    assert_eq!(
        Names::new("lab-2_b").unwrap().path(topics::JOINT_STATE),
        "slp/lab-2_b/joint_state"
    );
}

/// Publishes `value` on `topic` and receives it back through shared memory.
fn through_iceoryx2<T>(names: &Names, topic: Topic<T>, value: T) -> T
where
    T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    let node = create_node(names, "test").unwrap();
    let service = open_topic(&node, names, topic).unwrap();
    let sub = service.subscriber_builder().create().unwrap();
    let publ = service.publisher_builder().create().unwrap();
    publ.send_copy(value).unwrap();
    for _ in 0..1000 {
        if let Some(s) = sub.receive().unwrap() {
            return *s.payload();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!("nothing arrived on {}", names.path(topic));
}

#[test]
fn every_payload_crosses_shared_memory() {
    let n = names("every");
    let js = JointStateMsg::from_state(&state(), 3);
    assert_eq!(through_iceoryx2(&n, topics::JOINT_STATE, js), js);
    let tp = ToolPoseMsg::from_pose(4, &Isometry3::translation(0.1, 0.2, 0.3));
    assert_eq!(through_iceoryx2(&n, topics::TOOL_POSE, tp), tp);
    let tr = TrajectoryMsg::from_trajectory(&trajectory(11, MAX_WAYPOINTS), AfterTrajectory::Hold);
    let got = through_iceoryx2(&n, topics::TRAJECTORY, tr);
    assert_eq!(got.to_trajectory().unwrap(), trajectory(11, MAX_WAYPOINTS));
    let mut st = ControlStatusMsg::default();
    st.update(&status(9, Some(2), Some(RunnerEvent::Started { seq: 2 })));
    assert_eq!(through_iceoryx2(&n, topics::CONTROL_STATUS, st), st);
    let cmd = ControlCommandMsg::new(5, ControlCommandKind::StopWhenIdle);
    assert_eq!(through_iceoryx2(&n, topics::CONTROL_COMMAND, cmd), cmd);
    let ack = TrajectoryAckMsg {
        seq: 11,
        accepted: 1,
        reject_code: 0,
        time_scale: 1.25,
        duration_s: 6.0,
    };
    assert_eq!(through_iceoryx2(&n, topics::TRAJECTORY_ACK, ack), ack);
    let ol = ObjectListMsg::new(77, 4, &boxes(3)).unwrap();
    assert_eq!(through_iceoryx2(&n, topics::OBJECTS, ol), ol);
    let rq = PerceptionRequestMsg {
        seq: 4,
        stamp_ns: 70,
        kind: PerceptionRequestKind::Marker as u32,
        held_out: 0,
        not_before_ns: 65,
        point_m: [0.4, -0.1, 0.08],
        expected: 0,
        reserved: 0,
    };
    assert_eq!(rq.request_kind(), Some(PerceptionRequestKind::Marker));
    assert_eq!(through_iceoryx2(&n, topics::PERCEPTION_REQUEST, rq), rq);
}

#[test]
fn camera_frame_crosses_shared_memory_as_a_slice() {
    let n = names("frame");
    let node = create_node(&n, "test").unwrap();
    let service = node
        .service_builder(&n.service(topics::CAMERA_FRAME).unwrap())
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeaderMsg>()
        .open_or_create()
        .unwrap();
    let frame = GrayFrame {
        width_px: 64,
        height_px: 48,
        stamp_ns: 5,
        pixels: (0..64 * 48).map(|i| (i % 251) as u8).collect(),
    };
    let sub = service.subscriber_builder().create().unwrap();
    let publ = service
        .publisher_builder()
        .initial_max_slice_len(frame.pixels.len())
        .create()
        .unwrap();
    let mut sample = publ.loan_slice_uninit(frame.pixels.len()).unwrap();
    *sample.user_header_mut() = FrameHeaderMsg::of(&frame, 1);
    sample.write_from_slice(&frame.pixels).send().unwrap();
    let s = loop {
        if let Some(s) = sub.receive().unwrap() {
            break s;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let mut back = GrayFrame::default();
    s.user_header().to_frame(s.payload(), &mut back).unwrap();
    assert_eq!(back, frame);
}

#[test]
fn two_instances_do_not_collide() {
    let a = names("coll-a");
    let b = names("coll-b");
    let node = create_node(&a, "test").unwrap();
    let sa = open_topic::<JointStateMsg>(&node, &a, topics::JOINT_STATE).unwrap();
    let sb = open_topic::<JointStateMsg>(&node, &b, topics::JOINT_STATE).unwrap();
    let sub_b = sb.subscriber_builder().create().unwrap();
    let pub_a = sa.publisher_builder().create().unwrap();
    pub_a.send_copy(JointStateMsg::default()).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    assert!(sub_b.receive().unwrap().is_none());
    let _: &iceoryx2::node::Node<Svc> = &node;
}
