//! The `hal::Arm` conformance suite for the LWA3 driver on the in-process emulated bus, bare and
//! behind `Limited`, and the real control loop (`Runner` + `Controller`) driving it along a small
//! Cartesian trajectory and along the scripted push of `slp track` (the simulator's 2 mm bound).
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use slp_control::controller::{ControllerConfig, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::runner::{Pacing, Runner, RunnerCommand, RunnerConfig};
use slp_control::{Controller, RobotModel, Trajectory};
use slp_hal::lwa3::{EmulatedBus, Lwa3, Lwa3Config, emulated_lwa3};
use slp_hal::{Arm, CartesianWaypoint, JointVec, Limited, SimClock};

mod common;

/// The bus rate the LWA3 streams at (the simulator runs 1 kHz; the driver must not care).
const RATE_HZ: f64 = 250.0;

fn q_start(model: &RobotModel, p: Vector3<f64>) -> JointVec {
    let ik = IkSolver::new(Kinematics::new(model), IkConfig::default());
    ik.solve_global(&IkTarget::at(p), None).unwrap().q
}

fn make_lwa3_at(clock: SimClock, p: Vector3<f64>) -> Lwa3<EmulatedBus<SimClock>> {
    let model = RobotModel::lwa3().unwrap();
    let q0 = q_start(&model, p);
    let mut cfg = Lwa3Config::new(model.joint_names(), model.limits);
    cfg.control_rate_hz = RATE_HZ;
    emulated_lwa3(cfg, &q0, clock).unwrap()
}

fn make_lwa3() -> Lwa3<EmulatedBus<SimClock>> {
    make_lwa3_at(SimClock::new(), Vector3::new(0.35, 0.0, 0.25))
}

conformance!(lwa3, make_lwa3());
conformance!(limited_lwa3, Limited::new(make_lwa3()));

#[test]
fn the_control_loop_tracks_a_cartesian_trajectory_on_the_emulated_lwa3() {
    let model = RobotModel::lwa3().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let clock = SimClock::new();
    let mut arm = Limited::new(make_lwa3_at(clock.clone(), Vector3::new(0.40, 0.0, 0.20)));
    arm.configure().unwrap();
    arm.activate().unwrap();
    let mut st = slp_hal::ArmState::default();
    arm.read(&mut st).unwrap();
    let q0 = st.q_rad;
    let p0 = ik.kinematics().pusher_position(&q0);
    let yaw = ik.kinematics().tool_yaw_rad(&q0);
    let wp = |x: f64, y: f64, z: f64, t_s: f64| CartesianWaypoint {
        x_m: x,
        y_m: y,
        z_m: z,
        yaw_rad: yaw,
        t_s,
    };
    let traj = Trajectory::new(
        1,
        &[
            wp(p0.x, p0.y, p0.z, 0.0),
            wp(p0.x + 0.05, p0.y + 0.05, p0.z - 0.05, 2.0),
            wp(p0.x + 0.10, p0.y, p0.z - 0.08, 4.0),
        ],
    )
    .unwrap();
    let cfg = ControllerConfig::default();
    let checked = check_trajectory(&ik, &cfg, traj, &q0).unwrap();
    let controller = Controller::new(ik.clone(), cfg, &q0);
    let rc = RunnerConfig {
        pacing: Pacing::Lockstep,
        period_ns: arm.info().period_ns(),
        status_every: 1000,
        max_ticks: 5_000,
        settle_ticks: 100,
    };
    let (tx, mut rx) = crossbeam_channel::bounded(8);
    let (mut stx, _srx) = crossbeam_channel::bounded(10_000);
    tx.try_send(RunnerCommand::Trajectory(checked)).unwrap();
    tx.try_send(RunnerCommand::StopWhenIdle).unwrap();
    let (arm, s) = Runner::new(arm, clock, controller, rc)
        .run(&mut rx, &mut stx)
        .unwrap();
    eprintln!(
        "lwa3 emulated: {} ticks at {:.1} Hz, max tracking error {:.3} mm",
        s.ticks,
        s.loop_rate_hz,
        s.max_tracking_error_m * 1e3
    );
    assert_eq!(s.fault, None, "{s:?}");
    assert_eq!(s.trajectories_done, 1, "{s:?}");
    assert!(
        (s.loop_rate_hz - RATE_HZ).abs() < 1.0,
        "loop ran at {} Hz on the bus clock",
        s.loop_rate_hz
    );
    assert!(
        s.max_tracking_error_m < 0.002,
        "tracking error {} m",
        s.max_tracking_error_m
    );
    let end = ik.kinematics().pusher_position(&s.final_state.q_rad);
    assert!(
        (end - Vector3::new(p0.x + 0.10, p0.y, p0.z - 0.08)).norm() < 2e-3,
        "ended at {end:?}"
    );
    // The runner deactivated the arm at the end: every module stopped and braked.
    assert_eq!(arm.lifecycle(), slp_hal::Lifecycle::Inactive);
    for id in 1..=7 {
        let m = arm.inner().bus().emulator().module(id).unwrap();
        assert_eq!(m.qd_rad_s, 0.0);
        assert!(m.state.has(slp_hal::lwa3::consts::state::BRAKEACTIVE));
    }
}

#[test]
fn the_scripted_push_of_slp_track_tracks_within_the_simulators_bound_on_the_emulated_lwa3() {
    use slp::runtime::rig::{home_configuration, safe_height_m};
    use slp::runtime::track::plan_scripted_push;
    let scenario = slp_sim::scenario::Scenario::builtin("one-box").unwrap();
    let box0 = &scenario.boxes[0];
    let model = RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(scenario.pusher.radius_m)
        .unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let q_home = home_configuration(
        &ik,
        &box0.start,
        safe_height_m(box0.size_m, scenario.pusher.radius_m),
    )
    .unwrap();
    let cfg = ControllerConfig::default();
    let push = plan_scripted_push(
        &ik,
        &cfg,
        &q_home,
        &box0.start,
        box0.size_m,
        scenario.pusher.radius_m,
        1,
    )
    .unwrap();
    // What `slp track --backend lwa3 --can emulated` runs.
    let (arm, clock) = slp::runtime::rig::emulated_arm(&model, &q_home, RATE_HZ, None).unwrap();
    let mut arm = Limited::new(arm);
    arm.configure().unwrap();
    arm.activate().unwrap();
    let period_ns = arm.info().period_ns();
    let rc = RunnerConfig {
        pacing: Pacing::Lockstep,
        period_ns,
        status_every: 1000,
        max_ticks: ((push.checked.report.duration_s * 3.0 + 60.0) * 1e9 / period_ns as f64) as u64,
        settle_ticks: 100,
    };
    let (tx, mut rx) = crossbeam_channel::bounded(8);
    let (mut stx, _srx) = crossbeam_channel::bounded(100_000);
    tx.try_send(RunnerCommand::Trajectory(push.checked))
        .unwrap();
    tx.try_send(RunnerCommand::StopWhenIdle).unwrap();
    let controller = Controller::new(ik, cfg, &q_home);
    let (_arm, s) = Runner::new(arm, clock, controller, rc)
        .run(&mut rx, &mut stx)
        .unwrap();
    eprintln!(
        "scripted push on the emulated lwa3: {} ticks at {:.1} Hz, max tracking error {:.3} mm, lowest pusher {:.1} mm",
        s.ticks,
        s.loop_rate_hz,
        s.max_tracking_error_m * 1e3,
        s.min_pusher_height_m * 1e3
    );
    assert_eq!(s.fault, None, "{s:?}");
    assert_eq!(s.trajectories_done, 1, "{s:?}");
    assert!(
        s.max_tracking_error_m < 0.002,
        "tracking error {}",
        s.max_tracking_error_m
    );
    assert!(
        s.min_pusher_height_m > scenario.pusher.radius_m,
        "{}",
        s.min_pusher_height_m
    );
}
