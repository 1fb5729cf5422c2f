//! The event-driven waits: an [`Inlet`] sleeps until its topic's [`Outlet`] sends (a
//! notification sent between the reader's drain and its wait is not lost), and the control
//! node's io thread, sleeping on its WaitSet, answers every trajectory with an acknowledgement
//! and a `trajectory/timing` message whose stamps are in the order of the path (a refused one
//! is never handed over). No wall-clock bound is asserted.
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use iceoryx2::prelude::PortFactory;
use slp::cli::bench::{Stamps, stamped_sim_arm};
use slp::runtime::ipc::events::{Inlet, Outlet};
use slp::runtime::ipc::messages::{
    AfterTrajectory, ControlStatusMsg, JointStateMsg, TrajectoryAckMsg, TrajectoryMsg,
    TrajectoryTimingMsg,
};
use slp::runtime::ipc::ports::REJECT_MALFORMED;
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{Names, Shutdown, create_node, open_topic};
use slp::runtime::nodes::control::{ControlSetup, run_control};
use slp_control::Trajectory;
use slp_control::controller::ControllerConfig;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, RunnerConfig};
use slp_hal::{Arm, CartesianWaypoint, MonotonicClock};

fn names(test: &str) -> Names {
    Names::new(&format!("t{}-{test}", std::process::id())).unwrap()
}

#[test]
fn an_inlet_sleeps_until_its_outlet_sends() {
    let names = names("inlet");
    let node = create_node(&names, "events").unwrap();
    let inlet = Inlet::<JointStateMsg>::create(&node, &names, topics::JOINT_STATE, None).unwrap();
    let outlet = Outlet::<JointStateMsg>::create(&node, &names, topics::JOINT_STATE).unwrap();
    // Nothing sent: the wait ends by its timeout, without a notification.
    assert!(!inlet.wait(Duration::from_millis(20)));
    assert!(inlet.receive().unwrap().is_none());

    // Sent from another thread while this one sleeps: the wait ends with the notification.
    let sender = {
        let names = names.clone();
        std::thread::spawn(move || {
            let node = create_node(&names, "events-sender").unwrap();
            let out = Outlet::<JointStateMsg>::create(&node, &names, topics::JOINT_STATE).unwrap();
            std::thread::sleep(Duration::from_millis(30));
            assert!(out.send(JointStateMsg {
                tick: 7,
                ..JointStateMsg::default()
            }));
            // Keep the publisher until the reader has the sample.
            std::thread::sleep(Duration::from_millis(200));
        })
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    let got = loop {
        if let Some(s) = inlet.receive().unwrap() {
            break *s.payload();
        }
        assert!(Instant::now() < deadline, "no sample in 10 s");
        inlet.wait(Duration::from_secs(10));
    };
    assert_eq!(got.tick, 7);
    sender.join().unwrap();

    // Sent between the drain and the wait: the notification waits for the reader.
    assert!(inlet.receive().unwrap().is_none());
    assert!(outlet.send(JointStateMsg {
        tick: 8,
        ..JointStateMsg::default()
    }));
    assert!(
        inlet.wait(Duration::from_secs(10)),
        "the notification was lost"
    );
    assert_eq!(inlet.receive().unwrap().unwrap().payload().tick, 8);
    // Taken: the next wait sleeps again.
    assert!(!inlet.wait(Duration::from_millis(20)));
}

#[test]
fn the_control_node_stamps_every_trajectory_along_its_path() {
    let names = names("timing");
    let scenario = slp_sim::scenario::Scenario::resolve("three-boxes").unwrap();
    let (arm, clock, ik, q_home) = stamped_sim_arm(&scenario, Stamps::new(1024)).unwrap();
    let period_ns = arm.info().period_ns();
    let setup = ControlSetup {
        clock,
        ik: ik.clone(),
        cfg: ControllerConfig::default(),
        runner: RunnerConfig {
            pacing: Pacing::Realtime {
                spin_ns: 100_000,
                rt: RtRequest::none(),
            },
            period_ns,
            status_every: 1,
            max_ticks: 60_000_000_000 / period_ns,
            settle_ticks: 100_000_000 / period_ns,
        },
        watchdog: slp_control::runner::Watchdog::default(),
        first_trajectory_timeout: Duration::from_secs(30),
        freeze_when_settled: false,
        scene: None,
    };
    let shutdown = Shutdown::new();
    let control = {
        let names = names.clone();
        let shutdown = shutdown.clone();
        std::thread::spawn(move || run_control(arm, setup, &names, &shutdown))
    };

    let node = create_node(&names, "timing-planner").unwrap();
    let status =
        Inlet::<ControlStatusMsg>::create(&node, &names, topics::CONTROL_STATUS, None).unwrap();
    let acks =
        Inlet::<TrajectoryAckMsg>::create(&node, &names, topics::TRAJECTORY_ACK, None).unwrap();
    let timings =
        Inlet::<TrajectoryTimingMsg>::create(&node, &names, topics::TRAJECTORY_TIMING, None)
            .unwrap();
    let trajectories = Outlet::<TrajectoryMsg>::create(&node, &names, topics::TRAJECTORY).unwrap();
    // The control node is up once its status arrives and it subscribes to trajectories.
    let deadline = Instant::now() + Duration::from_secs(30);
    let traj_service = open_topic::<TrajectoryMsg>(&node, &names, topics::TRAJECTORY).unwrap();
    while status.receive().unwrap().is_none()
        || traj_service.dynamic_config().number_of_subscribers() == 0
    {
        assert!(Instant::now() < deadline, "no control node");
        status.wait(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(50));

    let kin = ik.kinematics();
    let p = kin.pusher_position(&q_home);
    let yaw = kin.tool_yaw_rad(&q_home);
    let wp = |x: f64, t_s: f64| CartesianWaypoint {
        x_m: x,
        y_m: p.y,
        z_m: p.z,
        yaw_rad: yaw,
        t_s,
    };
    let good = TrajectoryMsg::from_trajectory(
        &Trajectory::new(1, &[wp(p.x, 0.0), wp(p.x + 0.005, 0.2)]).unwrap(),
        AfterTrajectory::Hold,
    );
    let mut malformed = good;
    malformed.seq = 2;
    malformed.waypoints[1].x_m = f64::NAN;

    let mut answers = Vec::new();
    for msg in [good, malformed] {
        let published = MonotonicClock::read_ns();
        assert!(trajectories.send(msg));
        let deadline = Instant::now() + Duration::from_secs(20);
        let (mut ack, mut timing) = (None, None);
        while ack.is_none() || timing.is_none() {
            while let Some(s) = acks.receive().unwrap() {
                if s.payload().seq == msg.seq {
                    ack = Some(*s.payload());
                }
            }
            while let Some(s) = timings.receive().unwrap() {
                if s.payload().seq == msg.seq {
                    timing = Some(*s.payload());
                }
            }
            assert!(Instant::now() < deadline, "no answer to {}", msg.seq);
            timings.wait(Duration::from_millis(20));
        }
        answers.push((published, ack.unwrap(), timing.unwrap()));
    }
    shutdown.request();
    control.join().unwrap().unwrap();

    let (published, ack, t) = answers[0];
    assert_eq!(ack.accepted, 1);
    assert_eq!(t.accepted, 1);
    assert!(published <= t.received_ns, "{published} {t:?}");
    assert!(
        t.received_ns <= t.checked_ns && t.checked_ns <= t.handed_ns,
        "{t:?}"
    );
    assert!(t.handed_ns <= t.acked_ns, "{t:?}");
    let (published, ack, t) = answers[1];
    assert_eq!(ack.accepted, 0);
    assert_eq!(ack.reject_code, REJECT_MALFORMED);
    assert_eq!(
        (t.accepted, t.handed_ns),
        (0, 0),
        "a refused one is never handed over"
    );
    assert!(
        published <= t.received_ns && t.received_ns <= t.checked_ns,
        "{t:?}"
    );
    assert!(t.checked_ns <= t.acked_ns, "{t:?}");
}
