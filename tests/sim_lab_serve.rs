//! The served simulated lab (`slp sim serve`'s [`slp::runtime::sim_lab::serve`]) in real time,
//! its bus one end of an in-process wire and the LWA3 driver on the other, on two threads as
//! the two processes over a CAN interface would be (the socket layer itself is tested over vcan
//! in the VM): a scripted push planned from the arm's measured joints moves the box in the
//! world's truth, and the frames the lab publishes for `--camera sim-lab` follow the world.
#![allow(missing_docs, clippy::unwrap_used)]

use std::time::Duration;

use slp::runtime::ipc::{Names, Shutdown};
use slp::runtime::lab_camera::LabCamera;
use slp::runtime::rig::Robot;
use slp::runtime::sim_lab::{ServeOptions, serve};
use slp::runtime::track::{PushTarget, push_from_where_it_is};
use slp_control::controller::ControllerConfig;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, Watchdog};
use slp_hal::lwa3::bus::pair;
use slp_hal::lwa3::{Lwa3, Lwa3Config, ScaledBus};
use slp_hal::{Camera, Clock, GrayFrame, MonotonicClock, ScaledClock};
use slp_sim::SimCamera;
use slp_sim::scenario::Scenario;

/// At half real time: the server's bus and the driver's on one slowed clock, the loop paced by it
/// (`slp sim serve --time-scale` beside `slp run --time-scale`).
#[test]
fn a_push_through_the_driver_moves_the_served_labs_box_and_its_camera_shows_it_moved() {
    let clock = ScaledClock::new(0.5).unwrap();
    let scenario = Scenario::builtin("one-box").unwrap();
    let names = Names::new(&format!("t{}-servedlab", std::process::id())).unwrap();
    let info = SimCamera::for_scenario(&scenario).unwrap().info();
    let mut camera = LabCamera::connect(&names, info).unwrap();
    let (host, device) = pair(&MonotonicClock);
    let mut device = ScaledBus::new(device, clock);
    let shutdown = Shutdown::new();

    let robot = Robot::for_scenario(
        &scenario,
        &slp::runtime::config::StackConfig::default(),
        None,
    )
    .unwrap();
    let mut cfg = Lwa3Config::new(robot.model.joint_names(), robot.model.limits);
    // Two threads of a loaded test machine stand in for two processes: a reply may wait for
    // the scheduler longer than on a CAN bus.
    cfg.ack_timeout_ns = 50_000_000;
    let arm = Lwa3::new(ScaledBus::new(host, clock), cfg).unwrap();
    let b = &scenario.boxes[0];
    let target = PushTarget {
        box_pose: b.start,
        size_m: b.size_m,
        radius_m: scenario.pusher.radius_m,
    };

    let (summary, push, run, before, after) = std::thread::scope(|s| {
        let lab = s.spawn(|| {
            let opts = ServeOptions {
                // The test's two threads may stall the driver's watchdog broadcasts.
                watchdog_ms: 1_000,
                time_scale: clock.rate(),
                ..ServeOptions::default()
            };
            serve(&scenario, &mut device, &names, &opts, &shutdown)
        });
        // The lab's first view, before anything moved.
        let mut before = GrayFrame::default();
        let first = camera.capture_after(0, Duration::from_secs(10), &mut before);
        let pushed = push_from_where_it_is(
            arm,
            clock,
            robot.ik.clone(),
            ControllerConfig::default(),
            &target,
            (
                Pacing::Realtime {
                    spin_ns: 200_000,
                    rt: RtRequest::none(),
                },
                // Two threads of a loaded test machine stand in for two processes: a HAL call
                // that waits for the scheduler is not a slow bus here.
                Watchdog {
                    budget_misses: 0,
                    ..Watchdog::default()
                },
            ),
        );
        // A frame exposed after the push, while the arm settled (the loop ends half a second
        // after the trajectory; the lab stops serving once the driver has gone).
        let settled_ns = clock.now_ns().saturating_sub(100_000_000);
        let mut after = GrayFrame::default();
        let seen = camera.capture_after(settled_ns, Duration::from_secs(10), &mut after);
        shutdown.request();
        let summary = lab.join().unwrap().unwrap();
        let (run, push) = pushed.unwrap();
        first.unwrap();
        seen.unwrap();
        (summary, push, run, before, after)
    });

    let end = summary.boxes[0].final_pose;
    let moved = (end.x_m - b.start.x_m).hypot(end.y_m - b.start.y_m);
    println!("the loop: {run:?}\nthe lab: {summary:?}");
    assert!((summary.moved_m[0] - moved).abs() < 1e-12);
    // The scripted push runs 5 cm past contact.
    assert!(
        moved > 0.03,
        "the box moved {moved} m on edge {}; {summary:?}; the loop: {run:?}",
        push.edge
    );
    // The frames follow the world: the one after the push differs from the first where the
    // box and the arm moved (an ideal camera: an unchanged world renders the same bytes; the
    // box alone covers some 1 500 pixels).
    let changed = before
        .pixels
        .iter()
        .zip(&after.pixels)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > 1_000,
        "{changed} pixels changed between the frames"
    );
    assert!(after.stamp_ns > before.stamp_ns);
    assert!(
        summary.camera_frames > 0 && summary.frames_handled > 0,
        "{summary:?}"
    );
    assert!(camera.frames_received() > 0);
}
