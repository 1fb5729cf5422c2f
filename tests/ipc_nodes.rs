//! The nodes over iceoryx2: `slp run`'s threads give `slp track`'s result; separate processes
//! give the same; the control loop keeps running and holds when the planner process is killed
//! mid-trajectory and its subscriber disappears; a SIGKILLed run leaves nothing that stops the
//! next from starting; peers that never come are reported, not waited on forever.
//!
//! Child processes are this test binary re-invoked on the `child` test with `SLP_IPC_CHILD` set.
//! Every test uses its own instance name (process id and test name), so parallel tests never
//! share a service.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use slp::ipc::messages::{
    AfterTrajectory, ControlCommandKind, ControlCommandMsg, ControlMode, ControlStatusMsg,
    JointStateMsg,
};
use slp::ipc::{IpcError, Names, Shutdown, TopicKind, create_node, open_topic};
use slp::nodes::{NodeError, NodeOptions, run_planner_node, run_sim_control, run_threads};
use slp::track::{TrackOptions, track};
use slp_sim::scenario::Scenario;

fn instance(test: &str) -> String {
    format!("t{}-{test}", std::process::id())
}

fn scenario() -> Scenario {
    Scenario::resolve("three-boxes").unwrap()
}

fn opts(test: &str) -> NodeOptions {
    NodeOptions {
        instance: instance(test),
        peer_timeout: Duration::from_secs(60),
        ..NodeOptions::default()
    }
}

/// The child side: runs the node named by `SLP_IPC_CHILD` on `SLP_IPC_INSTANCE`.
#[test]
fn child() {
    let Ok(which) = std::env::var("SLP_IPC_CHILD") else {
        return;
    };
    let mut o = NodeOptions {
        instance: std::env::var("SLP_IPC_INSTANCE").unwrap(),
        peer_timeout: Duration::from_secs(60),
        ..NodeOptions::default()
    };
    if std::env::var("SLP_IPC_THEN").as_deref() == Ok("hold") {
        o.after = AfterTrajectory::Hold;
    }
    let _ = slp::ipc::shutdown::install_signal_handlers();
    match which.as_str() {
        "planner" => {
            let out = run_planner_node(&scenario(), &o).unwrap();
            println!("CHILD-PLANNER {} {}", out.pushed_edge, out.done);
        }
        "control" => {
            let (r, _) = run_sim_control(&scenario(), &o).unwrap();
            println!("CHILD-CONTROL {}", serde_json::to_string(&r).unwrap());
        }
        "hog" => {
            // Creates every control service as a control node would, then waits to be killed.
            let (r, _) = run_sim_control(&scenario(), &o).unwrap();
            println!("CHILD-HOG ended {}", r.trajectories_done);
        }
        other => panic!("unknown child {other}"),
    }
}

fn spawn_child(which: &str, instance: &str, then: &str) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child", "--nocapture", "--test-threads=1"])
        .env("SLP_IPC_CHILD", which)
        .env("SLP_IPC_INSTANCE", instance)
        .env("SLP_IPC_THEN", then)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

#[test]
fn threads_give_the_result_of_track() {
    let s = scenario();
    let (tracked, _) = track(&s, &TrackOptions::default()).unwrap();
    let (ran, summary) = run_threads(&s, &opts("threads")).unwrap();
    assert!(summary.fault.is_none());
    assert_eq!(summary.trajectories_done, 1);
    assert_eq!(ran.pushed_edge, tracked.pushed_edge);
    assert_eq!(ran.pacing, "lockstep");
    // The nodes plan and check from the measured joints, which the simulator (f32 inside) gives
    // back 5e-8 rad off the commanded start that `slp track` uses: equal to well under a micron.
    let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol;
    assert!(close(
        ran.box_displacement_m,
        tracked.box_displacement_m,
        1e-6
    ));
    assert!(close(ran.box_rotation_rad, tracked.box_rotation_rad, 1e-5));
    assert!(close(
        ran.max_tracking_error_m,
        tracked.max_tracking_error_m,
        1e-6
    ));
    assert!(close(
        ran.min_pusher_height_m,
        tracked.min_pusher_height_m,
        1e-6
    ));
    assert!(close(ran.time_scale, tracked.time_scale, 1e-9));
    assert!(close(ran.sim_time_s, tracked.sim_time_s, 0.0105));
}
