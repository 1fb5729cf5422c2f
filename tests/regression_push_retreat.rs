//! Regression: a pusher that rose straight up from the end of a push, still pressing on the
//! face, rode up the face and over the box's top edge and carried the box back: a 6.1 x 10.4 x
//! 4.1 cm box pushed 10 mm ended 4 mm behind where it started, and the mission's pushes near a
//! goal then missed their predictions by 14 mm. A compiled push backs off the face before it
//! rises (`slp::runtime::pushes`), so the box stays where the push left it.
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use slp::runtime::pushes::{PlannedPush, compile_push, push_height_m};
use slp::runtime::rig::safe_height_m;
use slp_control::controller::{ControllerConfig, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::runner::{Pacing, Runner, RunnerCommand, RunnerConfig};
use slp_control::{Controller, RobotModel, Trajectory};
use slp_hal::{Arm, Limited, PlanarPose};
use slp_sim::scenario::{Scenario, SupportKind};
use slp_sim::{SimArm, SimConfig};

const RADIUS_M: f64 = 0.015;
const SIZE_M: [f64; 3] = [0.061, 0.104, 0.041];
const PUSH_M: f64 = 0.010;

/// How far (m) box 0 of a one-box table at `pose` ends along the push of [`PUSH_M`] through
/// the middle of its -x face, the push compiled and run by the controller on the simulator.
fn pushed_along_m(support: SupportKind, pose: PlanarPose) -> f64 {
    let mut sc = Scenario::builtin("one-box").unwrap();
    sc.pusher.radius_m = RADIUS_M;
    let b = &mut sc.boxes[0];
    b.size_m = SIZE_M;
    b.mass_kg = 0.28;
    b.friction = 0.59;
    b.support = support;
    b.start = pose;
    let model = RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(RADIUS_M)
        .unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let (s, c) = pose.theta_rad.sin_cos();
    let dir = [c, s];
    let contact = pose.transform_point([-(0.5 * SIZE_M[0] + RADIUS_M), 0.0]);
    let path: Vec<[f64; 2]> = (0..=10)
        .map(|k| {
            let d = PUSH_M * f64::from(k) / 10.0;
            [contact[0] + d * dir[0], contact[1] + d * dir[1]]
        })
        .collect();
    let speed = 0.016;
    let safe_z = safe_height_m(SIZE_M, RADIUS_M);
    let start = Vector3::new(
        contact[0] - 0.02 * dir[0],
        contact[1] - 0.02 * dir[1],
        safe_z,
    );
    let q0 = ik.solve_global(&IkTarget::at(start), None).unwrap().q;
    let kin = ik.kinematics();
    let from = kin.pusher_position(&q0);
    let push = compile_push(
        [from.x, from.y, from.z],
        kin.tool_yaw_rad(&q0),
        push_height_m(RADIUS_M),
        safe_z,
        &PlannedPush {
            path_m: &path,
            duration_s: PUSH_M / speed,
            speed_m_s: speed,
        },
    )
    .unwrap();
    let cfg = ControllerConfig::default();
    let traj = Trajectory::new(1, &push.waypoints).unwrap();
    let checked = check_trajectory(&ik, &cfg, traj, &q0).unwrap();
    let mut arm = Limited::new(SimArm::build(&model, &sc, &SimConfig::default(), &q0).unwrap());
    arm.configure().unwrap();
    arm.activate().unwrap();
    let before = arm.inner().sim().box_pose(0);
    let clock = arm.inner().sim().clock();
    let (tx, mut rx) = crossbeam_channel::bounded(4);
    let (mut stx, _srx) = crossbeam_channel::bounded(100_000);
    tx.try_send(RunnerCommand::Trajectory(checked)).unwrap();
    tx.try_send(RunnerCommand::StopWhenIdle).unwrap();
    let rc = RunnerConfig {
        pacing: Pacing::Lockstep,
        period_ns: 1_000_000,
        status_every: 1000,
        max_ticks: 60_000,
        settle_ticks: 500,
    };
    let controller = Controller::new(ik.clone(), cfg, &q0);
    let (arm, summary) = Runner::new(arm, clock, controller, rc)
        .run(&mut rx, &mut stx)
        .unwrap();
    assert_eq!(summary.trajectories_done, 1, "{summary:?}");
    let after = arm.inner().sim().box_pose(0);
    (after.x_m - before.x_m) * dir[0] + (after.y_m - before.y_m) * dir[1]
}

#[test]
fn regression_a_pusher_rising_from_the_face_it_pressed_carried_the_box_back() {
    let pose = PlanarPose::new(0.2626, -0.2555, -0.457);
    for support in [
        SupportKind::Ring,
        SupportKind::Uniform,
        SupportKind::Corners,
    ] {
        let d = pushed_along_m(support, pose);
        eprintln!("{support}: the box ends {:.1} mm along the push", d * 1e3);
        assert!(
            (0.006..=0.012).contains(&d),
            "{support}: pushed {PUSH_M} m, the box ended {d} m along the push"
        );
    }
}
