//! Property tests of the trajectory check and the controller on random and adversarial Cartesian
//! trajectories (waypoints that dip below the table, leave the workspace, move too fast for the
//! joints or wind the tool yaw past joint 7's range):
//!
//! - every trajectory `check_trajectory` ACCEPTS, run tick by tick through the controller (its
//!   interpolator and IK) on an ideal velocity-servoed arm, keeps the pusher centre of the
//!   commanded joints at or above `table + radius + margin` and every commanded joint inside its
//!   position and velocity limits at every tick;
//! - every trajectory it REJECTS comes with a reason consistent with the independent numbers
//!   (a height below the minimum, a start farther than the tolerance, a named IK constraint), and
//!   a controller given nothing to start holds its joints.
//!
//! The limits, the pusher radius and the forward kinematics used for the checks are computed
//! here from the URDF (`assets/lwa3.urdf`, parsed with urdf-rs), independently of
//! `slp_control::kinematics` and of the check's own sampling.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::OnceLock;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use proptest::prelude::*;
use slp_control::controller::{
    ControllerConfig, RejectReason, StepEvent, StepInput, StepOutput, check_trajectory,
};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::{Controller, RobotModel, Trajectory};
use slp_hal::{CartesianWaypoint, JointVec, N_JOINTS};

const URDF: &str = include_str!("../../assets/lwa3.urdf");
const PERIOD_NS: u64 = 1_000_000;
/// Floating-point slack of the height and limit comparisons (the controller clamps exactly).
const EPS: f64 = 1e-9;

/// The arm as the URDF describes it, read here without `slp_control`.
struct UrdfArm {
    /// Joint origins and axes, base to flange.
    joints: Vec<(Isometry3<f64>, Unit<Vector3<f64>>)>,
    /// Flange to pusher centre (fixed joints after the last revolute one).
    tool: Isometry3<f64>,
    lower: [f64; N_JOINTS],
    upper: [f64; N_JOINTS],
    velocity: [f64; N_JOINTS],
    pusher_radius_m: f64,
}

fn origin(p: &urdf_rs::Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]),
    )
}

impl UrdfArm {
    fn load() -> Self {
        let robot = urdf_rs::read_from_string(URDF).unwrap();
        let mut link = robot
            .links
            .iter()
            .find(|l| robot.joints.iter().all(|j| j.child.link != l.name))
            .unwrap()
            .name
            .clone();
        let mut joints = Vec::new();
        let mut tool = Isometry3::identity();
        let (mut lower, mut upper, mut velocity) = ([0.0; 7], [0.0; 7], [0.0; 7]);
        while let Some(j) = robot.joints.iter().find(|j| j.parent.link == link) {
            match j.joint_type {
                urdf_rs::JointType::Revolute => {
                    assert!(
                        tool == Isometry3::identity(),
                        "a fixed joint inside the arm"
                    );
                    let i = joints.len();
                    lower[i] = j.limit.lower;
                    upper[i] = j.limit.upper;
                    velocity[i] = j.limit.velocity;
                    let a = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                    joints.push((origin(&j.origin), Unit::new_normalize(a)));
                }
                urdf_rs::JointType::Fixed => tool *= origin(&j.origin),
                ref other => panic!("unexpected joint type {other:?}"),
            }
            link = j.child.link.clone();
        }
        assert_eq!(joints.len(), N_JOINTS);
        let pusher = robot.links.iter().find(|l| l.name == link).unwrap();
        let sphere = pusher
            .collision
            .iter()
            .find_map(|c| match c.geometry {
                urdf_rs::Geometry::Sphere { radius } => Some((radius, origin(&c.origin))),
                _ => None,
            })
            .expect("the pusher link has a sphere");
        tool *= sphere.1;
        Self {
            joints,
            tool,
            lower,
            upper,
            velocity,
            pusher_radius_m: sphere.0,
        }
    }

    fn pusher(&self, q: &JointVec) -> Vector3<f64> {
        let mut t = Isometry3::identity();
        for (i, (o, axis)) in self.joints.iter().enumerate() {
            t = t * o * UnitQuaternion::from_axis_angle(axis, q[i]);
        }
        (t * self.tool).translation.vector
    }
}

struct Fixture {
    urdf: UrdfArm,
    ik: IkSolver,
    cfg: ControllerConfig,
    q0: JointVec,
    p0: Vector3<f64>,
    yaw0: f64,
    /// table + radius + margin, from the URDF and the safety settings.
    min_z_m: f64,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let model = RobotModel::lwa3().unwrap();
        let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
        let q0 = ik
            .solve_global(&IkTarget::at(Vector3::new(0.40, 0.05, 0.12)), None)
            .unwrap()
            .q;
        let urdf = UrdfArm::load();
        let cfg = ControllerConfig::default();
        let min_z_m = cfg.safety.table_z_m + urdf.pusher_radius_m + cfg.safety.pusher_margin_m;
        let p0 = ik.kinematics().pusher_position(&q0);
        // The model and the independent chain agree at the start (else nothing below is tested).
        assert!((urdf.pusher(&q0) - p0).norm() < 1e-9);
        Fixture {
            yaw0: ik.kinematics().tool_yaw_rad(&q0),
            urdf,
            ik,
            cfg,
            q0,
            p0,
            min_z_m,
        }
    })
}

/// One waypoint after the start, relative to the previous one or absolute.
#[derive(Debug, Clone, Copy)]
enum Step {
    /// A short move from the previous waypoint (may dip below the table).
    Near { d: [f64; 3], dyaw: f64, dt: f64 },
    /// Anywhere in a box well beyond the reach (1.2 m) of the arm.
    Far { p: [f64; 3], yaw: f64, dt: f64 },
    /// Round the base at the current radius and height: winds joint 1 towards +-pi.
    Orbit { dphi: f64, dt: f64 },
}

fn step() -> impl Strategy<Value = Step> {
    prop_oneof![
        4 => (
            (-0.12..0.12f64, -0.12..0.12f64, -0.05..0.06f64).prop_map(|(x, y, z)| [x, y, z]),
            -1.5..1.5f64,
            prop_oneof![0.002..0.05f64, 0.05..2.0f64],
        )
            .prop_map(|(d, dyaw, dt)| Step::Near { d, dyaw, dt }),
        1 => (
            (-1.3..1.3f64, -1.3..1.3f64, -0.3..1.5f64),
            -7.0..7.0f64,
            0.01..3.0f64
        )
            .prop_map(|((x, y, z), yaw, dt)| Step::Far { p: [x, y, z], yaw, dt }),
        1 => (-2.5..2.5f64, 0.2..3.0f64).prop_map(|(dphi, dt)| Step::Orbit { dphi, dt }),
    ]
}

fn build(steps: &[Step], descend_to: Option<f64>) -> Trajectory {
    let f = fixture();
    let mut w = CartesianWaypoint {
        x_m: f.p0.x,
        y_m: f.p0.y,
        z_m: f.p0.z,
        yaw_rad: f.yaw0,
        t_s: 0.0,
    };
    let mut wps = vec![w];
    if let Some(z) = descend_to {
        // Straight down to a push height near (or under) the minimum first: the common case.
        w.z_m = z;
        w.t_s += 1.0;
        wps.push(w);
    }
    for s in steps {
        match *s {
            Step::Near { d, dyaw, dt } => {
                w.x_m += d[0];
                w.y_m += d[1];
                w.z_m += d[2];
                w.yaw_rad += dyaw;
                w.t_s += dt;
            }
            Step::Far { p, yaw, dt } => {
                [w.x_m, w.y_m, w.z_m] = p;
                w.yaw_rad = yaw;
                w.t_s += dt;
            }
            Step::Orbit { dphi, dt } => {
                let (r, phi) = (w.x_m.hypot(w.y_m), w.y_m.atan2(w.x_m) + dphi);
                w.x_m = r * phi.cos();
                w.y_m = r * phi.sin();
                w.t_s += dt;
            }
        }
        wps.push(w);
    }
    Trajectory::new(1, &wps).unwrap()
}

/// How a checked trajectory ended on the controller.
#[derive(Debug, PartialEq)]
enum Ending {
    Done,
    Aborted,
}

/// Runs `traj` (accepted by the check) through a controller on an ideal arm that integrates the
/// commanded joint velocities, asserting the safety invariants at every tick.
fn run_accepted(traj: Trajectory) -> Result<Ending, TestCaseError> {
    let f = fixture();
    let checked = check_trajectory(&f.ik, &f.cfg, traj, &f.q0).unwrap();
    let mut ctl = Controller::new(f.ik.clone(), f.cfg, &f.q0);
    let mut input = StepInput::default();
    input.state.q_rad = f.q0;
    let mut out = StepOutput::default();
    ctl.start(&checked, 0, &input.state).unwrap();
    let ticks = (checked.report.duration_s * 1e3).ceil() as u64 + 10;
    let dt = PERIOD_NS as f64 * 1e-9;
    let mut ending = None;
    for k in 0..=ticks {
        input.now_ns = k * PERIOD_NS;
        input.state.stamp_ns = input.now_ns;
        ctl.step(&input, &mut out);
        let q_ref = out.q_ref;
        let z = f.urdf.pusher(&q_ref).z;
        prop_assert!(
            z >= f.min_z_m - EPS,
            "tick {k}: commanded pusher centre at z = {z} < {} (seq {:?})",
            f.min_z_m,
            out.active_seq
        );
        for i in 0..N_JOINTS {
            prop_assert!(
                q_ref[i] >= f.urdf.lower[i] - EPS && q_ref[i] <= f.urdf.upper[i] + EPS,
                "tick {k}: joint {} commanded to {} outside [{}, {}]",
                i + 1,
                q_ref[i],
                f.urdf.lower[i],
                f.urdf.upper[i]
            );
            let v = out.command.qd_rad_s[i];
            prop_assert!(
                v.abs() <= f.urdf.velocity[i] + EPS,
                "tick {k}: joint {} commanded at {v} rad/s, limit {}",
                i + 1,
                f.urdf.velocity[i]
            );
        }
        match out.event {
            Some(StepEvent::Done { .. }) => ending = Some(Ending::Done),
            Some(StepEvent::Aborted { reason, .. }) => {
                prop_assert!(
                    matches!(reason, RejectReason::TrackingLost { .. }),
                    "aborted with {reason:?}"
                );
                prop_assert!(!reason.to_string().is_empty());
                ending = Some(Ending::Aborted);
            }
            None => {}
        }
        // The ideal arm: the joints move at the commanded velocity.
        input.state.qd_rad_s = out.command.qd_rad_s;
        input.state.q_rad += out.command.qd_rad_s * dt;
        if ending.is_some() {
            break;
        }
    }
    let ending = ending.expect("a checked trajectory ends within its duration");
    // Afterwards (done or aborted) nothing moves the reference: it holds for good.
    let held = out.q_ref;
    for k in 1..=200 {
        input.now_ns += PERIOD_NS;
        ctl.step(&input, &mut out);
        prop_assert!(ctl.is_idle());
        prop_assert_eq!(out.active_seq, None);
        prop_assert_eq!(out.q_ref, held, "tick {} after the end", k);
        input.state.q_rad += out.command.qd_rad_s * dt;
    }
    Ok(ending)
}

/// A refusal must agree with the independent numbers.
fn check_refusal(reason: &RejectReason) -> Result<(), TestCaseError> {
    let f = fixture();
    let msg = reason.to_string();
    prop_assert!(!msg.is_empty());
    match *reason {
        RejectReason::BelowTable { z_m, min_z_m, .. } => {
            prop_assert!((min_z_m - f.min_z_m).abs() < 1e-12, "{msg}");
            prop_assert!(z_m < min_z_m, "{msg}");
            prop_assert!(msg.contains("below the minimum"), "{msg}");
        }
        RejectReason::Unreachable { reason, .. } => {
            prop_assert!(!reason.is_empty(), "{msg}");
            prop_assert!(msg.contains(reason), "{msg}");
        }
        RejectReason::StartTooFar {
            distance_m,
            tolerance_m,
        } => prop_assert!(distance_m > tolerance_m, "{msg}"),
        other => prop_assert!(false, "the check refused with {other:?}"),
    }
    Ok(())
}

/// A controller that was given nothing to start holds its joints exactly.
fn holds_without_a_trajectory() -> Result<(), TestCaseError> {
    let f = fixture();
    let mut ctl = Controller::new(f.ik.clone(), f.cfg, &f.q0);
    let mut input = StepInput::default();
    input.state.q_rad = f.q0;
    let mut out = StepOutput::default();
    for k in 0..50 {
        input.now_ns = k * PERIOD_NS;
        ctl.step(&input, &mut out);
        prop_assert_eq!(out.q_ref, f.q0);
        prop_assert_eq!(out.command.qd_rad_s, JointVec::zeros());
        prop_assert!(ctl.is_idle());
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn accepted_trajectories_keep_the_pusher_above_the_table_and_joints_in_limits(
        descend_to in prop::option::weighted(0.7, 0.0..0.09f64),
        steps in prop::collection::vec(step(), 1..7),
    ) {
        let traj = build(&steps, descend_to);
        match check_trajectory(&fixture().ik, &fixture().cfg, traj, &fixture().q0) {
            Ok(_) => {
                run_accepted(traj)?;
            }
            Err(reason) => {
                check_refusal(&reason)?;
                holds_without_a_trajectory()?;
            }
        }
    }
}

/// A dip below the table that falls between two of the check's samples (every 5 ms of nominal
/// time): the reference passes through every waypoint, so it does go below the minimum.
#[test]
fn a_dip_between_check_samples_is_refused() {
    let f = fixture();
    let w = |z: f64, t: f64| CartesianWaypoint {
        x_m: f.p0.x,
        y_m: f.p0.y,
        z_m: z,
        yaw_rad: f.yaw0,
        t_s: t,
    };
    let traj = Trajectory::new(
        3,
        &[
            w(f.p0.z, 0.0),
            w(0.05, 1.0),
            w(-0.05, 1.0025),
            w(0.05, 1.005),
            w(0.05, 1.5),
        ],
    )
    .unwrap();
    let r = check_trajectory(&f.ik, &f.cfg, traj, &f.q0);
    assert!(
        matches!(r, Err(RejectReason::BelowTable { .. })),
        "accepted: {:?}",
        r.map(|c| c.report)
    );
}

/// The generator is not vacuous: from a fixed seed, the same strategy as the property yields
/// trajectories the check accepts (and that run to the end) as well as refusals for the table
/// and for IK constraints.
#[test]
fn the_generated_trajectories_cover_acceptance_and_both_refusals() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let f = fixture();
    let strategy = (
        prop::option::weighted(0.7, 0.0..0.09f64),
        prop::collection::vec(step(), 1..7),
    );
    let mut runner = TestRunner::deterministic();
    let (mut done, mut below, mut unreachable) = (0, 0, 0);
    for _ in 0..60 {
        let (descend_to, steps) = strategy.new_tree(&mut runner).unwrap().current();
        let traj = build(&steps, descend_to);
        match check_trajectory(&f.ik, &f.cfg, traj, &f.q0) {
            Ok(_) => {
                if run_accepted(traj).unwrap() == Ending::Done {
                    done += 1;
                }
            }
            Err(RejectReason::BelowTable { .. }) => below += 1,
            Err(RejectReason::Unreachable { .. }) => unreachable += 1,
            Err(other) => panic!("unexpected refusal {other:?}"),
        }
    }
    assert!(
        done >= 6 && below >= 6 && unreachable >= 6,
        "done {done}, below the table {below}, unreachable {unreachable} of 60"
    );
}

/// Twice round the base: joint 1 would have to pass its limit (+-3.1415 rad) and no posture of
/// the other joints makes up for it (once round, past the back, they do: the arm is redundant).
/// Refused, naming the IK constraint, before anything moves.
#[test]
fn an_orbit_past_joint_1_limit_is_refused() {
    let f = fixture();
    let steps = [Step::Orbit { dphi: 1.5, dt: 2.0 }; 9];
    let traj = build(&steps, None);
    match check_trajectory(&f.ik, &f.cfg, traj, &f.q0) {
        Err(r @ RejectReason::Unreachable { .. }) => {
            eprintln!("{r}");
            check_refusal(&r).unwrap();
        }
        other => panic!("expected an IK refusal, got {:?}", other.map(|c| c.report)),
    }
}

/// The same for reach: a waypoint 1.5 m out, between two of the check's samples.
#[test]
fn an_unreachable_waypoint_between_check_samples_is_refused() {
    let f = fixture();
    let w = |x: f64, t: f64| CartesianWaypoint {
        x_m: x,
        y_m: f.p0.y,
        z_m: f.p0.z,
        yaw_rad: f.yaw0,
        t_s: t,
    };
    let traj = Trajectory::new(
        4,
        &[
            w(f.p0.x, 0.0),
            w(f.p0.x, 1.0),
            w(1.9, 1.0025),
            w(f.p0.x, 1.005),
            w(f.p0.x, 1.5),
        ],
    )
    .unwrap();
    let r = check_trajectory(&f.ik, &f.cfg, traj, &f.q0);
    assert!(
        matches!(r, Err(RejectReason::Unreachable { .. })),
        "accepted: {:?}",
        r.map(|c| c.report)
    );
}
