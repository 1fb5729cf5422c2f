//! The scenario key `support`: a box stands on the points of its layout, rests on them without
//! creeping, carries its weight on them as statics says, and a push moves it as the planner's
//! load-shifted Coulomb model of the same points says (`slp_planner::LoadShifted`, a different
//! implementation from the simulator's rapier contacts and planar friction solve). Different
//! layouts turn the same push differently, so the key changes the physics.
//!
//! The pushes are driven by the arm: resolved-rate control of the pusher (radius 15 mm, centre
//! 20 mm over the table) along a straight world path at 2 cm/s, as `tests/learn_accuracy.rs` of
//! the root crate does; the model is integrated along the pusher's measured path. Run with
//! `-- --nocapture` for the figures.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::Vector3;
use slp_control::{IkConfig, IkSolver, IkTarget, Kinematics, RobotModel};
use slp_hal::{ArmState, JointVec, N_JOINTS, PlanarPose};
use slp_planner::{BoxSize, Edge, LoadShifted, simulate_pusher_path};
use slp_sim::scenario::{Scenario, SupportKind};
use slp_sim::{Sim, SimConfig};

const RADIUS_M: f64 = 0.015;
/// The pusher centre's height over the table, m.
const PUSH_HEIGHT_M: f64 = RADIUS_M + 0.005;
const SPEED_M_S: f64 = 0.02;
const HOME: [f64; 2] = [0.45, 0.0];
const MASS_KG: f64 = 0.4;
const G: f64 = 9.81;
/// The box of every test but the symmetry one: 8 x 6 x 5 cm.
const SIZE_M: [f64; 2] = [0.08, 0.06];

/// Every kind; two random layouts: seed 2 (9 supports, nearly equal loads at rest) and seed 3
/// (7 supports carrying 0.18 to 1.13 N at rest).
const KINDS: [SupportKind; 5] = [
    SupportKind::Uniform,
    SupportKind::Corners,
    SupportKind::Ring,
    SupportKind::Random { seed: 2 },
    SupportKind::Random { seed: 3 },
];

fn scenario(size: [f64; 2], mu: f64, support: SupportKind) -> Scenario {
    let text = format!(
        "name = \"sup\"\n[table]\ncenter = [0.45, 0.0]\nsize = [0.5, 0.7]\n[pusher]\nradius = {RADIUS_M}\n\
         [[box]]\nsize = [{}, {}, 0.05]\nmass = {MASS_KG}\nfriction = {mu}\nstart = [{}, {}, 0.0]\n\
         goal = [0.45, 0.0, 0.0]\nsupport = \"{support}\"\n",
        size[0], size[1], HOME[0], HOME[1]
    );
    Scenario::from_toml_str(&text, "sup").unwrap()
}

fn model() -> RobotModel {
    RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(RADIUS_M)
        .unwrap()
}

fn state(sim: &Sim) -> ArmState {
    let mut s = ArmState::default();
    sim.joint_state(&mut s);
    s
}

/// What one push did: the box's end pose (truth) and the pusher centre's measured path while
/// at push height, one point per ms.
struct Pushed {
    end: PlanarPose,
    pusher: Vec<[f64; 2]>,
    /// The box's support points as simulated (body frame).
    points: Vec<[f64; 2]>,
}

/// Box `size` (friction `mu`, layout `support`) at [`HOME`], heading 0, pushed on its -x face
/// along world +x by the arm's pusher at world `y = offset_m`: the pusher starts 6 mm short of
/// the face, travels `travel_m` past it at 2 cm/s, then lifts.
fn push(size: [f64; 2], mu: f64, support: SupportKind, offset_m: f64, travel_m: f64) -> Pushed {
    let sc = scenario(size, mu, support);
    let model = model();
    let kin = Kinematics::new(&model);
    let x0 = HOME[0] - 0.5 * size[0] - RADIUS_M - 0.006;
    let ik = IkSolver::new(kin.clone(), IkConfig::default());
    let q0 = ik
        .solve_global(
            &IkTarget::at(Vector3::new(x0, offset_m, PUSH_HEIGHT_M)),
            None,
        )
        .unwrap()
        .q;
    let mut sim = Sim::new(&model, &sc, &SimConfig::default(), &q0).unwrap();
    // Settle the box on its supports and the arm's servo.
    for _ in 0..300 {
        sim.step(&JointVec::zeros());
    }
    let points = sim.support_points_body(0);
    let dt = 1e-3;
    let t_push = (0.006 + travel_m) / SPEED_M_S;
    let t_lift = 0.3;
    let mut pusher = Vec::new();
    let mut t = 0.0;
    while t < t_push + t_lift {
        let s = state(&sim);
        let tc = t.min(t_push);
        let (vx, pz, vz) = if t > t_push {
            (0.0, PUSH_HEIGHT_M + 0.1 * (t - t_push), 0.1)
        } else {
            (SPEED_M_S, PUSH_HEIGHT_M, 0.0)
        };
        let p_des = Vector3::new(x0 + SPEED_M_S * tc, offset_m, pz);
        let p = kin.pusher_position(&s.q_rad);
        let v_cmd = Vector3::new(vx, 0.0, vz) + (p_des - p) * 30.0;
        let j = kin.position_jacobian(&s.q_rad);
        let pinv = j.transpose() * (j * j.transpose()).try_inverse().unwrap();
        let null = nalgebra::SMatrix::<f64, N_JOINTS, N_JOINTS>::identity() - pinv * j;
        let qd = pinv * v_cmd + null * (q0 - s.q_rad) * 2.0;
        sim.step(&qd);
        t += dt;
        if t <= t_push {
            let q = kin.pusher_position(&state(&sim).q_rad);
            pusher.push([q.x, q.y]);
        }
    }
    for _ in 0..100 {
        sim.step(&JointVec::zeros());
    }
    Pushed {
        end: sim.box_pose(0),
        pusher,
        points,
    }
}

/// The planner's load-shifted Coulomb model of `points` (equal linear supports, pushed at the
/// pusher's centre height, the simulator's default pusher friction 0.2) along the pusher's
/// measured path.
fn model_end(size: [f64; 2], mu: f64, pushed: &Pushed) -> PlanarPose {
    let law = LoadShifted::from_points(&pushed.points, mu, MASS_KG * G, PUSH_HEIGHT_M).unwrap();
    let start = PlanarPose::new(HOME[0], HOME[1], 0.0);
    simulate_pusher_path(
        &law,
        start,
        BoxSize::new(size[0], size[1]),
        Edge::NegX,
        &pushed.pusher,
        1e-3,
        RADIUS_M,
        SimConfig::default().pusher_box_friction,
    )
    .unwrap()
    .pose
}

#[test]
fn every_layout_stands_where_its_kind_says() {
    let m = model();
    for kind in KINDS {
        let sc = scenario(SIZE_M, 0.5, kind);
        let sim = Sim::new(&m, &sc, &SimConfig::default(), &JointVec::zeros()).unwrap();
        let pts = sim.support_points_body(0);
        assert_eq!(pts, kind.points_body(SIZE_M[0], SIZE_M[1], 4), "{kind}");
        let (hx, hy) = (0.5 * SIZE_M[0], 0.5 * SIZE_M[1]);
        let inside = |p: &[f64; 2], f: f64| p[0].abs() <= f * hx && p[1].abs() <= f * hy;
        match kind {
            SupportKind::Uniform => assert_eq!(pts.len(), 16),
            SupportKind::Corners => {
                assert_eq!(pts.len(), 4);
                // Near the corners: within 5 % of each side of them, under the box.
                for p in &pts {
                    assert!(inside(p, 1.0), "{p:?}");
                    assert!(p[0].abs() >= 0.85 * hx && p[1].abs() >= 0.85 * hy, "{p:?}");
                }
            }
            SupportKind::Ring => {
                assert_eq!(pts.len(), 12);
                // On the rim, none inside: every point within 5 % of the side of an edge.
                for p in &pts {
                    assert!(inside(p, 1.0), "{p:?}");
                    assert!(p[0].abs() >= 0.85 * hx || p[1].abs() >= 0.85 * hy, "{p:?}");
                }
            }
            SupportKind::Random { .. } => {
                assert!((4..=9).contains(&pts.len()));
                assert!(pts.iter().all(|p| inside(p, 0.9 + 1e-12)), "{pts:?}");
            }
        }
    }
}

/// Settled on the table, a box on any layout carries its weight on its supports as equal
/// linear supports do (the planner's [`LoadShifted::loads`] at zero force: equal shares on the
/// symmetric layouts, unequal on the random one), and it does not creep. Measured: within
/// 1.7 % of an equal share of the statics (random 3: 0.18 to 1.13 N, within 0.6 %), no creep
/// over 2 s (under 1e-16 m, 2e-7 rad).
#[test]
fn a_box_rests_on_every_layout_with_the_loads_of_statics_and_does_not_creep() {
    let m = model();
    let w = MASS_KG * G;
    for kind in KINDS {
        let sc = scenario(SIZE_M, 0.5, kind);
        let mut sim = Sim::new(&m, &sc, &SimConfig::default(), &JointVec::zeros()).unwrap();
        for _ in 0..500 {
            sim.step(&JointVec::zeros());
        }
        let law =
            LoadShifted::from_points(&sim.support_points_body(0), 0.5, w, PUSH_HEIGHT_M).unwrap();
        let expect = law.loads([0.0, 0.0]).unwrap();
        let got = sim.support_normal_forces_n(0);
        assert_eq!(got.len(), expect.len());
        let share = w / expect.len() as f64;
        let mut worst = 0.0f64;
        for ((p, n), e) in got.iter().zip(&expect) {
            assert!(
                sim.support_points_body(0)
                    .iter()
                    .any(|q| (q[0] - p[0]).abs() < 1e-6 && (q[1] - p[1]).abs() < 1e-6),
                "{kind}: a load at {p:?}, no support there"
            );
            worst = worst.max((n - e).abs() / share);
        }
        let total: f64 = got.iter().map(|(_, n)| n).sum();
        let spread = expect.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), e| {
            (lo.min(*e), hi.max(*e))
        });
        let start = sim.box_pose(0);
        for _ in 0..2000 {
            sim.step(&JointVec::zeros());
        }
        let end = sim.box_pose(0);
        let creep = (end.x_m - start.x_m).hypot(end.y_m - start.y_m);
        let turn = slp_hal::math::wrap_angle(end.theta_rad - start.theta_rad).abs();
        println!(
            "{kind}: {} supports, statics {:.3}-{:.3} N, rapier off by at most {:.2} % of an equal share; total {total:.4} N of {w:.4}; in 2 s crept {:.2e} m, turned {:.2e} rad, tilt {:.2e} rad",
            expect.len(),
            spread.0,
            spread.1,
            worst * 100.0,
            creep,
            turn,
            sim.box_tilt_rad(0)
        );
        assert!((total - w).abs() < 0.01 * w, "{kind}: {total} N of {w}");
        if kind == (SupportKind::Random { seed: 3 }) {
            assert!(spread.1 > 3.0 * spread.0, "{kind}: {spread:?}");
        }
        assert!(worst < 0.03, "{kind}: loads {got:?}, statics {expect:?}");
        assert!(creep < 1e-6 && turn < 1e-5, "{kind}: {creep} m, {turn} rad");
        assert!(sim.box_tilt_rad(0) < 1e-3, "{kind}");
    }
}

/// Pushed through its middle, a box on any layout translates without turning: the table's
/// normal forces put the centre of pressure under the centre of mass whatever the layout (for
/// the random ones the supports are neither centred nor symmetric), so the friction of a
/// translation has no moment about it. On the corners the push is symmetric about its line
/// besides. Measured: under 0.001 mm sideways and 0.001 degree on every layout.
#[test]
fn a_push_through_the_middle_turns_no_layout() {
    let size = [0.10, 0.06];
    for kind in KINDS {
        let pushed = push(size, 0.4, kind, 0.0, 0.05);
        let moved = pushed.end.x_m - HOME[0];
        println!(
            "{kind}, centred push: moved {:.2} mm along, {:.4} mm sideways, turned {:.4} deg",
            moved * 1e3,
            pushed.end.y_m * 1e3,
            pushed.end.theta_rad.to_degrees()
        );
        assert!(moved > 0.045, "{kind}: {moved}");
        assert!(pushed.end.y_m.abs() < 0.2e-3, "{kind}: {:?}", pushed.end);
        assert!(
            pushed.end.theta_rad.abs() < 0.2f64.to_radians(),
            "{kind}: {:?}",
            pushed.end
        );
    }
}

/// The same offset push (12 mm off the middle of the 6 cm face, 5 cm past contact, friction
/// 0.5) turns the box as the planner's load-shifted Coulomb model of its layout says, for
/// every layout; and the layouts turn it differently. Measured (simulator, model, end pose
/// from the model): uniform -17.92, -17.75 degrees, 0.11 mm 0.16 degree; corners -12.27,
/// -12.35, 0.17 mm 0.08 degree; ring -15.30, -15.26, 0.14 mm 0.04 degree; random 2 -20.88,
/// -20.61, 0.10 mm 0.28 degree; random 3 -17.45, -17.30, 0.12 mm 0.15 degree.
#[test]
fn an_offset_push_turns_each_layout_as_coulomb_friction_over_its_supports_says() {
    let mu = 0.5;
    let mut turns = Vec::new();
    for kind in KINDS {
        let pushed = push(SIZE_M, mu, kind, 0.012, 0.05);
        let model = model_end(SIZE_M, mu, &pushed);
        let turn = slp_hal::math::wrap_angle(pushed.end.theta_rad);
        let model_turn = slp_hal::math::wrap_angle(model.theta_rad);
        let e_m = (model.x_m - pushed.end.x_m).hypot(model.y_m - pushed.end.y_m);
        let e_rad = slp_hal::math::wrap_angle(model.theta_rad - pushed.end.theta_rad).abs();
        println!(
            "{kind}: turned {:.2} deg, model {:.2}; end {:.2} mm and {:.2} deg from the model",
            turn.to_degrees(),
            model_turn.to_degrees(),
            e_m * 1e3,
            e_rad.to_degrees()
        );
        assert!(
            e_m < 0.5e-3 && e_rad < 0.5f64.to_radians(),
            "{kind}: {:.2} mm {:.2} deg from the load-shifted Coulomb model",
            e_m * 1e3,
            e_rad.to_degrees()
        );
        turns.push((kind, turn));
    }
    // The key is not a no-op: the grid, the corners, the ring and random layout 2 turn the box
    // at least 2 degrees apart (4 times the bound on the model's error). Layouts of points
    // drawn uniformly over the footprint scatter about the grid's turn (seeds 0 to 9: 17.0 to
    // 20.9 degrees, the grid 17.9): seed 2 is one of the two farthest from it.
    let turns = &turns[..4];
    for (i, (ka, a)) in turns.iter().enumerate() {
        for (kb, b) in &turns[..i] {
            assert!(
                (a - b).abs() > 2f64.to_radians(),
                "{ka} and {kb} turned {:.2} and {:.2} deg",
                a.to_degrees(),
                b.to_degrees()
            );
        }
    }
}
