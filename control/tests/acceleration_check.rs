//! The trajectory check's joint accelerations (`CheckReport::peak_acceleration_rad_s2`) and the
//! stretch it applies for an arm's acceleration limits (`ControllerConfig::acceleration_max_rad_s2`,
//! the LWA3 modules' ACT_FMAXACC).
#![allow(missing_docs, clippy::unwrap_used)]

use nalgebra::Vector3;
use slp_control::controller::{CheckReport, ControllerConfig, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::{RobotModel, Trajectory};
use slp_hal::{CartesianWaypoint, JointVec};

struct Arm {
    ik: IkSolver,
    q0: JointVec,
    p0: Vector3<f64>,
    yaw: f64,
}

fn arm() -> Arm {
    let model = RobotModel::lwa3().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let q0 = ik
        .solve_global(&IkTarget::at(Vector3::new(0.40, 0.05, 0.12)), None)
        .unwrap()
        .q;
    let p0 = ik.kinematics().pusher_position(&q0);
    let yaw = ik.kinematics().tool_yaw_rad(&q0);
    Arm { ik, q0, p0, yaw }
}

/// A straight move of `d` (m) from the start in `t_s`, its waypoints' times scaled by `scale`.
fn straight(a: &Arm, d: [f64; 3], t_s: f64, scale: f64) -> Trajectory {
    let w = |t: f64, p: Vector3<f64>| CartesianWaypoint {
        t_s: t * scale,
        x_m: p.x,
        y_m: p.y,
        z_m: p.z,
        yaw_rad: a.yaw,
    };
    Trajectory::new(1, &[w(0.0, a.p0), w(t_s, a.p0 + Vector3::from(d))]).unwrap()
}

fn check(a: &Arm, cfg: &ControllerConfig, t: Trajectory) -> CheckReport {
    check_trajectory(&a.ik, cfg, t, &a.q0).unwrap().report
}

const MOVES: [([f64; 3], f64); 3] = [
    ([0.10, 0.0, 0.0], 2.0),
    ([0.0, 0.20, 0.0], 3.25),
    ([0.15, -0.25, 0.05], 3.25),
];

/// The check once took the joint acceleration as the second difference of its IK chain, whose
/// solutions jitter by about 1e-4 rad: the figure grew as 1/dt^2 with the grid (4 to 99 rad/s^2
/// for one move at 20 down to 2.5 ms). A real acceleration does not depend on the grid.
#[test]
fn the_checks_joint_acceleration_does_not_grow_as_its_grid_shrinks() {
    let a = arm();
    for (d, t) in MOVES {
        let peaks: Vec<f64> = [0.02, 0.01, 0.005, 0.0025]
            .iter()
            .map(|&step| {
                let cfg = ControllerConfig {
                    check_step_s: step,
                    ..ControllerConfig::default()
                };
                check(&a, &cfg, straight(&a, d, t, 1.0)).peak_acceleration_rad_s2
            })
            .collect();
        println!("move {d:?} in {t} s: peak joint acceleration by grid 20/10/5/2.5 ms {peaks:.4?}");
        let finest = peaks[3];
        assert!(finest > 0.0);
        for p in &peaks {
            assert!((p - finest).abs() <= 0.03 * finest, "{d:?}: {peaks:?}");
        }
    }
}

/// An arm whose joints accelerate at most `acc` gets the move stretched until the stretched
/// move needs at most the margin's share of it (checked again as a trajectory of its own), and
/// no more than that: the stretch is the square root of the acceleration ratio over the margin.
#[test]
fn a_trajectory_the_arms_acceleration_limits_cannot_follow_is_stretched_until_it_can() {
    let a = arm();
    let (d, t) = MOVES[0];
    let free = check(&a, &ControllerConfig::default(), straight(&a, d, t, 1.0));
    assert_eq!(
        free.time_scale, 1.0,
        "a slow move needs no stretch for velocity: {free:?}"
    );
    assert_eq!(free.peak_acceleration_ratio, 0.0, "no limits, no ratio");
    let limited = ControllerConfig {
        acceleration_max_rad_s2: Some(JointVec::repeat(0.25 * free.peak_acceleration_rad_s2)),
        ..ControllerConfig::default()
    };
    let r = check(&a, &limited, straight(&a, d, t, 1.0));
    let margin = limited.acceleration_margin;
    println!(
        "peak {:.4} rad/s^2 against a limit of a quarter of it: ratio {:.3}, time scale {:.4}",
        r.peak_acceleration_rad_s2, r.peak_acceleration_ratio, r.time_scale
    );
    assert!((r.peak_acceleration_ratio - 4.0).abs() < 1e-9, "{r:?}");
    assert!((r.time_scale - (4.0 / margin).sqrt()).abs() < 1e-9, "{r:?}");
    // The move at that pace needs the margin's share of the limit, and no further stretch.
    let again = check(&a, &limited, straight(&a, d, t, r.time_scale));
    println!("stretched: ratio {:.4}", again.peak_acceleration_ratio);
    assert!(again.peak_acceleration_ratio <= margin * 1.01, "{again:?}");
    assert!(again.peak_acceleration_ratio >= margin * 0.97, "{again:?}");
    assert!((again.time_scale - 1.0).abs() < 0.01, "{again:?}");
    // A limit the move stays within changes nothing.
    let ample = ControllerConfig {
        acceleration_max_rad_s2: Some(JointVec::repeat(10.0 * free.peak_acceleration_rad_s2)),
        ..ControllerConfig::default()
    };
    assert_eq!(check(&a, &ample, straight(&a, d, t, 1.0)).time_scale, 1.0);
}
