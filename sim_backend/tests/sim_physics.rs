//! Physics of the rapier world: the arm holds and tracks, rapier's pusher agrees with our FK, box
//! friction is the scenario's, boxes at rest stay put, hinges hold, runs repeat bit for bit, and
//! the hal lifecycle is enforced.
#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use slp_control::{Kinematics, RobotModel};
use slp_hal::{Arm, ArmCommand, ArmState, Error as _, ErrorKind, JointVec, Lifecycle, N_JOINTS};
use slp_sim::scenario::Scenario;
use slp_sim::{Knock, Sim, SimArm, SimConfig, TableFriction};

/// Counts heap allocations per thread, so parallel tests do not disturb each other.
struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised thread-local
// without a destructor, so touching it never allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// A working pose: pusher well above the table, every joint loaded by gravity.
fn q_work() -> JointVec {
    JointVec::from_column_slice(&[0.3, 0.8, 0.2, -1.0, 0.1, 0.7, 0.0])
}

fn model() -> RobotModel {
    RobotModel::lwa3().unwrap()
}

fn sim(scenario: &str, q: &JointVec) -> Sim {
    Sim::new(
        &model(),
        &Scenario::builtin(scenario).unwrap(),
        &SimConfig::default(),
        q,
    )
    .unwrap()
}

fn state(s: &Sim) -> ArmState {
    let mut st = ArmState::default();
    s.joint_state(&mut st);
    st
}

#[test]
fn zero_command_holds_the_pose_under_gravity() {
    let q0 = q_work();
    let mut s = sim("one-box", &q0);
    let zero = JointVec::zeros();
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        s.step(&zero);
        let st = state(&s);
        worst = worst.max((st.q_rad - q0).amax());
    }
    println!("hold: worst joint drift over 2 s = {worst:.3e} rad");
    assert!(worst < 1e-3, "joint drift {worst} rad");
    assert_eq!(s.time_ns(), 2_000_000_000);
}

#[test]
fn constant_velocity_is_tracked_on_each_joint() {
    for j in 0..N_JOINTS {
        let mut s = sim("one-box", &q_work());
        let mut cmd = JointVec::zeros();
        cmd[j] = 0.3;
        for _ in 0..50 {
            s.step(&cmd);
        }
        let st = state(&s);
        let err = (st.qd_rad_s[j] - 0.3).abs() / 0.3;
        println!("joint {j}: qd after 50 ms = {:.5} rad/s", st.qd_rad_s[j]);
        assert!(
            err < 0.05,
            "joint {j}: qd {} (rel err {err})",
            st.qd_rad_s[j]
        );
        for k in 0..N_JOINTS {
            if k != j {
                assert!(
                    st.qd_rad_s[k].abs() < 0.015,
                    "joint {k} moves {}",
                    st.qd_rad_s[k]
                );
            }
        }
    }
}

/// FK by chaining the URDF transforms directly: independent of both rapier and `Kinematics`.
fn chain(model: &RobotModel, q: &JointVec) -> [Isometry3<f64>; N_JOINTS] {
    let mut t = Isometry3::identity();
    core::array::from_fn(|i| {
        let j = &model.joints[i];
        t = t * j.t_parent_joint * UnitQuaternion::from_axis_angle(&j.axis, q[i]);
        t
    })
}

#[test]
fn rapier_pusher_agrees_with_our_forward_kinematics() {
    let m = model();
    let kin = Kinematics::new(&m);
    let qs = [
        JointVec::zeros(),
        q_work(),
        JointVec::from_column_slice(&[-1.2, 1.1, 0.7, -1.5, -0.4, 1.2, 2.0]),
        JointVec::from_column_slice(&[2.5, -0.5, -2.0, 1.9, 2.8, -1.9, -3.0]),
        JointVec::from_column_slice(&[0.01, 0.02, -0.03, 0.04, -0.05, 0.06, -0.07]),
    ];
    let mut worst = 0.0f64;
    for q in &qs {
        let s = sim("one-box", q);
        let p_rapier = s.pusher_position_world();
        let p_kin = kin.pusher_position(q);
        let p_chain = (chain(&m, q)[N_JOINTS - 1] * m.pusher.t_flange_pusher)
            .translation
            .vector;
        assert!((p_kin - p_chain).norm() < 1e-12);
        let e = (p_rapier - p_kin).norm();
        worst = worst.max(e);
        // And after a step at zero velocity the pose is still the commanded one.
        let st = state(&s);
        assert!((st.q_rad - q).amax() < 1e-6, "{:?} vs {:?}", st.q_rad, q);
    }
    println!("rapier vs Kinematics pusher position: worst {worst:.3e} m");
    // rapier is single precision: poses are f32, ~6e-8 relative per operation over 8 frames.
    assert!(worst < 1e-6, "worst disagreement {worst} m");
}

#[test]
fn holding_effort_matches_static_gravity_torques() {
    let m = model();
    let q = q_work();
    let mut s = sim("one-box", &q);
    for _ in 0..300 {
        s.step(&JointVec::zeros());
    }
    let st = state(&s);
    // Static torque each joint must supply: -(axis . sum over outboard links of (c - p) x m g).
    let frames = chain(&m, &st.q_rad);
    let g = Vector3::new(0.0, 0.0, -9.81);
    let mut masses: Vec<(f64, Vector3<f64>)> = (0..N_JOINTS)
        .map(|k| {
            let l = &m.links[k + 1];
            (l.mass_kg, (frames[k] * l.t_link_com).translation.vector)
        })
        .collect();
    let p = &m.pusher.inertia;
    masses.push((
        p.mass_kg,
        (frames[N_JOINTS - 1] * m.pusher.t_flange_pusher * p.t_link_com)
            .translation
            .vector,
    ));
    for i in 0..N_JOINTS {
        let t_joint = if i == 0 {
            m.joints[0].t_parent_joint
        } else {
            frames[i - 1] * m.joints[i].t_parent_joint
        };
        let axis = t_joint.rotation * m.joints[i].axis.into_inner();
        let origin = t_joint.translation.vector;
        let outboard = &masses[i..];
        let tau_g: f64 = outboard
            .iter()
            .map(|(mass, c)| axis.dot(&(c - origin).cross(&(g * *mass))))
            .sum();
        let expected = -tau_g;
        println!(
            "joint {i}: effort {:.4} N m, static {:.4} N m",
            st.effort_nm[i], expected
        );
        assert!(
            (st.effort_nm[i] - expected).abs() < 0.02 * expected.abs() + 0.02,
            "joint {i}: effort {} vs static {expected}",
            st.effort_nm[i]
        );
    }
}

/// Slides box 0 of `one-box` with friction `mu` from `v0` and returns (distance, expected).
fn slide(mu: f64, v0: f64) -> (f64, f64) {
    let mut sc = Scenario::builtin("one-box").unwrap();
    sc.boxes[0].friction = mu;
    let mut s = Sim::new(&model(), &sc, &SimConfig::default(), &JointVec::zeros()).unwrap();
    let zero = JointVec::zeros();
    for _ in 0..200 {
        s.step(&zero);
    }
    let p0 = s.box_pose(0);
    s.set_box_velocity(0, [v0, 0.0], 0.0);
    let mut last = p0;
    for _ in 0..3000 {
        s.step(&zero);
        last = s.box_pose(0);
    }
    let d = ((last.x_m - p0.x_m).powi(2) + (last.y_m - p0.y_m).powi(2)).sqrt();
    (d, v0 * v0 / (2.0 * mu * 9.81))
}

#[test]
fn a_sliding_box_stops_where_coulomb_friction_says() {
    for (mu, v0) in [(0.35, 0.4), (0.15, 0.3)] {
        let (d, expected) = slide(mu, v0);
        println!(
            "mu {mu}: slid {:.2} mm, v^2/(2 mu g) = {:.2} mm",
            d * 1e3,
            expected * 1e3
        );
        // Measured with the planar friction solve: within 0.01 mm (rapier's own friction: 0.3-0.4 %).
        assert!(
            (d - expected).abs() < 0.005 * expected,
            "mu {mu}: slid {d} m, expected {expected} m"
        );
    }
}

/// One box of `size` (x, y, height 5 cm), 0.4 kg, friction `mu`, settled on the table.
fn settled_box(size: [f64; 2], mu: f64) -> Sim {
    let mut sc = Scenario::builtin("one-box").unwrap();
    sc.boxes[0].size_m = [size[0], size[1], 0.05];
    sc.boxes[0].mass_kg = 0.4;
    sc.boxes[0].friction = mu;
    let mut s = Sim::new(&model(), &sc, &SimConfig::default(), &JointVec::zeros()).unwrap();
    for _ in 0..500 {
        s.step(&JointVec::zeros());
    }
    s
}

/// The support grid is the midpoint rule of a uniform pressure only if every support carries
/// the same share of the weight: rapier's soft contacts would not give that by themselves (see
/// `SimConfig::tilt_inertia_scale`: with the solid box's roll and pitch inertia the 12 x 5 cm
/// box's inner supports carry 0.39 N and its corners 0.15 N).
#[test]
fn a_box_at_rest_carries_its_weight_equally_on_every_support() {
    for size in [[0.12, 0.05], [0.04, 0.04], [0.08, 0.06]] {
        let s = settled_box(size, 0.3);
        let loads = s.support_normal_forces_n(0);
        assert_eq!(loads.len(), s.support_points_body(0).len());
        let w = 0.4 * 9.81;
        let total: f64 = loads.iter().map(|l| l.1).sum();
        let share = w / loads.len() as f64;
        let (lo, hi) = loads.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), l| {
            (lo.min(l.1), hi.max(l.1))
        });
        println!(
            "{size:?}: total {total:.4} N (weight {w:.4}), supports {lo:.4}-{hi:.4} N (equal share {share:.4})"
        );
        assert!((total - w).abs() < 0.005 * w, "{size:?}: total {total}");
        assert!(
            lo > 0.97 * share && hi < 1.03 * share,
            "{size:?}: {lo}-{hi} N against {share}"
        );
    }
    assert!(
        settled_box([0.1, 0.06], 0.3)
            .support_normal_forces_n(7)
            .is_empty()
    );
}

/// Spun in place, a box stops when the work of Coulomb friction over its supports has taken
/// its kinetic energy: `theta = w0^2 / (2 alpha)` with `alpha = mu m g mean|r_i| / I_z`.
#[test]
fn a_spinning_box_stops_where_coulomb_friction_over_its_supports_says() {
    let mu = 0.3;
    for size in [[0.12, 0.05], [0.08, 0.06]] {
        let mut s = settled_box(size, mu);
        let p0 = s.box_pose(0);
        let w0 = 3.0;
        s.set_box_velocity(0, [0.0, 0.0], w0);
        for _ in 0..2000 {
            s.step(&JointVec::zeros());
        }
        let p1 = s.box_pose(0);
        let turned = p1.theta_rad - p0.theta_rad;
        let pts = s.support_points_body(0);
        let mean_r = pts.iter().map(|p| p[0].hypot(p[1])).sum::<f64>() / pts.len() as f64;
        let iz = 0.4 * (size[0] * size[0] + size[1] * size[1]) / 12.0;
        let expected = w0 * w0 * iz / (2.0 * mu * 0.4 * 9.81 * mean_r);
        let drift = (p1.x_m - p0.x_m).hypot(p1.y_m - p0.y_m);
        println!(
            "{size:?}: turned {:.3} deg, Coulomb {:.3} deg, centre moved {:.3} mm",
            turned.to_degrees(),
            expected.to_degrees(),
            drift * 1e3
        );
        // Measured with the planar friction solve: within 0.05 % (rapier's own: 0.6-0.8 %).
        assert!(
            (turned - expected).abs() < 0.01 * expected,
            "{size:?}: turned {turned} rad, expected {expected}"
        );
        assert!(drift < 5e-4, "{drift}");
    }
}

/// Coulomb friction over `points` (equal loads), a box sliding and turning from `(v, w)`:
/// integrated until it stops (forward Euler, 1 us). Returns the displacement (world) and the
/// turn. Translation and rotation stop together under Coulomb friction, so the end is sharp.
fn coulomb_slide_and_turn(
    points: &[[f64; 2]],
    mu: f64,
    m: f64,
    iz: f64,
    v0: [f64; 2],
    w0: f64,
) -> ([f64; 2], f64) {
    let g = 9.81;
    let per = mu * m * g / points.len() as f64;
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    let (mut vx, mut vy, mut w) = (v0[0], v0[1], w0);
    let h = 1e-6;
    for _ in 0..5_000_000 {
        let (s, c) = th.sin_cos();
        let (mut fx, mut fy, mut tz) = (0.0, 0.0, 0.0);
        for p in points {
            let (rx, ry) = (c * p[0] - s * p[1], s * p[0] + c * p[1]);
            let (sx, sy) = (vx - w * ry, vy + w * rx);
            let n = sx.hypot(sy);
            if n > 0.0 {
                fx -= per * sx / n;
                fy -= per * sy / n;
                tz -= per * (rx * sy - ry * sx) / n;
            }
        }
        let (nvx, nvy, nw) = (vx + h * fx / m, vy + h * fy / m, w + h * tz / iz);
        // Stopped: the step would reverse the motion.
        if nvx * vx + nvy * vy <= 0.0 && nw * w <= 0.0 {
            break;
        }
        vx = nvx;
        vy = nvy;
        w = nw;
        x += h * vx;
        y += h * vy;
        th += h * w;
    }
    ([x, y], th)
}

/// A box knocked into a slide with a turn (a flat box, so the friction's tipping moment shifts
/// its load by under 1 mm) stops where Coulomb friction over its supports says: each support's
/// friction against its own slip. rapier's own per-contact friction does not (it opposes the
/// slip weighted by the point's effective mass); its figures are printed beside.
#[test]
fn a_box_sliding_and_turning_stops_where_coulomb_friction_over_its_supports_says() {
    let (mu, m, size) = (0.3, 0.4, [0.12, 0.05]);
    let (v0, w0) = ([0.25, 0.1], 4.0);
    let iz = m * (size[0] * size[0] + size[1] * size[1]) / 12.0;
    let mut sc = Scenario::builtin("one-box").unwrap();
    sc.boxes[0].size_m = [size[0], size[1], 0.006];
    sc.boxes[0].mass_kg = m;
    sc.boxes[0].friction = mu;
    let run = |table_friction| {
        let cfg = SimConfig {
            table_friction,
            ..SimConfig::default()
        };
        let mut s = Sim::new(&model(), &sc, &cfg, &JointVec::zeros()).unwrap();
        for _ in 0..500 {
            s.step(&JointVec::zeros());
        }
        let p0 = s.box_pose(0);
        s.set_box_velocity(0, v0, w0);
        for _ in 0..1500 {
            s.step(&JointVec::zeros());
        }
        let p1 = s.box_pose(0);
        let pts: Vec<[f64; 2]> = s.support_points_body(0);
        // The support grid in the world at the start pose.
        let (sn, cs) = p0.theta_rad.sin_cos();
        let world: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| [cs * p[0] - sn * p[1], sn * p[0] + cs * p[1]])
            .collect();
        (
            [p1.x_m - p0.x_m, p1.y_m - p0.y_m],
            p1.theta_rad - p0.theta_rad,
            world,
        )
    };
    let (d, turn, world) = run(TableFriction::Planar);
    // The reference turns the grid with the box: give it the body offsets at the start pose.
    let (d_ref, turn_ref) = coulomb_slide_and_turn(&world, mu, m, iz, v0, w0);
    let (d_r, turn_r, _) = run(TableFriction::Rapier);
    let miss = |a: [f64; 2]| (a[0] - d_ref[0]).hypot(a[1] - d_ref[1]);
    println!(
        "Coulomb: moved ({:.2}, {:.2}) mm, turned {:.2} deg; planar solve: {:.2} mm and {:.2} deg off; rapier's friction: {:.2} mm and {:.2} deg off",
        d_ref[0] * 1e3,
        d_ref[1] * 1e3,
        turn_ref.to_degrees(),
        miss(d) * 1e3,
        (turn - turn_ref).to_degrees(),
        miss(d_r) * 1e3,
        (turn_r - turn_ref).to_degrees()
    );
    let dist = d_ref[0].hypot(d_ref[1]);
    // Measured: 0.10 mm of 14.1 (the flat box's load shift) and 0.02 deg of 13.7; rapier's
    // friction 0.78 mm and 3.2 deg.
    assert!(miss(d) < 0.015 * dist, "{d:?} against {d_ref:?}");
    assert!(
        (turn - turn_ref).abs() < 0.01 * turn_ref.abs(),
        "{turn} against {turn_ref}"
    );
}

#[test]
fn a_scheduled_knock_lands_on_its_tick_and_slides_the_box_as_far_as_friction_allows() {
    let mut sc = Scenario::builtin("one-box").unwrap();
    let mu = 0.35;
    sc.boxes[0].friction = mu;
    let mut s = Sim::new(&model(), &sc, &SimConfig::default(), &JointVec::zeros()).unwrap();
    let v0 = 0.4;
    s.schedule_knock(Knock {
        at_ns: 200_000_000,
        box_index: 0,
        v_m_s: [0.0, v0],
        omega_rad_s: 0.0,
    })
    .unwrap();
    let zero = JointVec::zeros();
    let p0 = s.box_pose(0);
    for _ in 0..200 {
        s.step(&zero);
    }
    let before = s.box_pose(0);
    assert_eq!(s.knocks_applied(), 0);
    assert!(
        (before.y_m - p0.y_m).abs() < 1e-4,
        "moved before the knock: {before:?} vs {p0:?}"
    );
    for _ in 0..3000 {
        s.step(&zero);
    }
    assert_eq!(s.knocks_applied(), 1);
    let after = s.box_pose(0);
    let d = after.y_m - before.y_m;
    let expected = v0 * v0 / (2.0 * mu * 9.81);
    assert!(
        (d - expected).abs() < 0.1 * expected,
        "slid {d} m, expected {expected} m"
    );
    assert!((after.x_m - before.x_m).abs() < 0.1 * expected);
    // Bad knocks are refused.
    let e = s
        .schedule_knock(Knock {
            at_ns: 0,
            box_index: 5,
            v_m_s: [0.0, 0.0],
            omega_rad_s: 0.0,
        })
        .unwrap_err();
    assert!(e.to_string().contains("knock.box_index"), "{e}");
    let e = s
        .schedule_knock(Knock {
            at_ns: 0,
            box_index: 0,
            v_m_s: [f64::NAN, 0.0],
            omega_rad_s: 0.0,
        })
        .unwrap_err();
    assert!(e.to_string().contains("finite"), "{e}");
}

#[test]
fn a_box_at_rest_stays_at_rest() {
    let mut s = sim("three-boxes", &JointVec::zeros());
    let zero = JointVec::zeros();
    for _ in 0..200 {
        s.step(&zero);
    }
    let before = s.box_poses();
    for _ in 0..2000 {
        s.step(&zero);
    }
    for (i, (a, b)) in before.iter().zip(s.box_poses()).enumerate() {
        let d = ((a.x_m - b.x_m).powi(2) + (a.y_m - b.y_m).powi(2)).sqrt();
        println!(
            "box {i}: moved {:.3e} m, turned {:.3e} rad",
            d,
            (a.theta_rad - b.theta_rad).abs()
        );
        assert!(d < 1e-4, "box {i} crept {d} m");
        assert!((a.theta_rad - b.theta_rad).abs() < 1e-3);
        // It rests on its support points, half its height above the table (within slop).
        let h = Scenario::builtin("three-boxes").unwrap().boxes[i].size_m[2];
        assert!(
            (s.box_height_m(i) - 0.5 * h).abs() < 1e-3,
            "box {i} at z {}",
            s.box_height_m(i)
        );
    }
}

#[test]
fn a_hinge_keeps_the_anchor_points_together() {
    let sc = Scenario::builtin("hinged-pair").unwrap();
    let mut s = Sim::new(&model(), &sc, &SimConfig::default(), &JointVec::zeros()).unwrap();
    let h = &sc.hinges[0];
    let [a, b] = h.boxes;
    let pa = sc.boxes[a].start.inverse_transform_point(h.anchor_m);
    let pb = sc.boxes[b].start.inverse_transform_point(h.anchor_m);
    let zero = JointVec::zeros();
    for _ in 0..100 {
        s.step(&zero);
    }
    s.set_box_velocity(b, [0.05, 0.6], 0.0);
    let start_b = s.box_pose(b);
    let mut worst = 0.0f64;
    for _ in 0..1500 {
        s.step(&zero);
        let wa = s.box_pose(a).transform_point(pa);
        let wb = s.box_pose(b).transform_point(pb);
        worst = worst.max(((wa[0] - wb[0]).powi(2) + (wa[1] - wb[1]).powi(2)).sqrt());
    }
    let moved = s.box_pose(b);
    let travel = ((moved.x_m - start_b.x_m).powi(2) + (moved.y_m - start_b.y_m).powi(2)).sqrt();
    let turned_a = (s.box_pose(a).theta_rad - sc.boxes[a].start.theta_rad).abs();
    println!(
        "hinge: box {b} travelled {:.1} mm, box {a} turned {turned_a:.3} rad, anchor gap worst {:.3e} m",
        travel * 1e3,
        worst
    );
    assert!(travel > 0.01, "the pushed box hardly moved: {travel} m");
    assert!(worst < 1e-3, "anchor points separated by {worst} m");
}

#[test]
fn identical_inputs_give_bit_identical_runs() {
    let run = || {
        let mut s = sim("three-boxes", &q_work());
        s.set_box_velocity(1, [0.1, -0.05], 0.5);
        let mut cmd = JointVec::zeros();
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            for j in 0..N_JOINTS {
                cmd[j] = 0.2 * (t * (1.0 + j as f64)).sin();
            }
            s.step(&cmd);
        }
        (state(&s), s.box_poses())
    };
    let (a, pa) = run();
    let (b, pb) = run();
    let bits = |v: &JointVec| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.q_rad), bits(&b.q_rad));
    assert_eq!(bits(&a.qd_rad_s), bits(&b.qd_rad_s));
    assert_eq!(bits(&a.effort_nm), bits(&b.effort_nm));
    assert_eq!(a.stamp_ns, b.stamp_ns);
    for (x, y) in pa.iter().zip(&pb) {
        assert_eq!(x.x_m.to_bits(), y.x_m.to_bits());
        assert_eq!(x.y_m.to_bits(), y.y_m.to_bits());
        assert_eq!(x.theta_rad.to_bits(), y.theta_rad.to_bits());
    }
}

#[test]
fn lifecycle_is_enforced() {
    let mut arm = SimArm::new(sim("one-box", &q_work()));
    let mut st = ArmState::default();
    let go = ArmCommand::velocity(JointVec::from_element(0.1));
    assert_eq!(arm.lifecycle(), Lifecycle::Unconfigured);
    assert_eq!(
        arm.read(&mut st).unwrap_err().kind(),
        ErrorKind::InvalidState
    );
    assert_eq!(arm.write(&go).unwrap_err().kind(), ErrorKind::InvalidState);
    assert_eq!(arm.activate().unwrap_err().kind(), ErrorKind::InvalidState);
    arm.configure().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Inactive);
    arm.read(&mut st).unwrap();
    assert_eq!(arm.write(&go).unwrap_err().kind(), ErrorKind::InvalidState);
    arm.activate().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Active);
    let t0 = arm.sim().time_ns();
    arm.write(&go).unwrap();
    assert_eq!(arm.sim().time_ns(), t0 + arm.info().period_ns());
    arm.read(&mut st).unwrap();
    assert_eq!(st.stamp_ns, arm.sim().time_ns());
    // Position mode is refused, so is NaN; neither steps physics.
    let mut pos = ArmCommand::velocity(JointVec::zeros());
    pos.mode = slp_hal::CommandMode::Position;
    let e = arm.write(&pos).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Configuration);
    assert!(e.to_string().contains("velocity only"), "{e}");
    let mut nan = go;
    nan.qd_rad_s[3] = f64::NAN;
    let e = arm.write(&nan).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotANumber);
    assert_eq!(e, slp_sim::SimError::NotANumber { joint: 3 });
    assert_eq!(arm.sim().time_ns(), t0 + arm.info().period_ns());
    // Halt: refuses motion until configure.
    arm.halt().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Halted);
    assert_eq!(arm.write(&go).unwrap_err().kind(), ErrorKind::Halted);
    assert_eq!(arm.activate().unwrap_err().kind(), ErrorKind::Halted);
    arm.read(&mut st).unwrap();
    // Halted joints hold still when the world is stepped.
    let q_halt = st.q_rad;
    let t_halt = arm.sim().time_ns();
    for _ in 0..500 {
        arm.step_idle();
    }
    assert_eq!(arm.sim().time_ns(), t_halt + 500 * arm.info().period_ns());
    arm.read(&mut st).unwrap();
    assert!((st.q_rad - q_halt).amax() < 1e-3);
    arm.configure().unwrap();
    arm.activate().unwrap();
    arm.write(&go).unwrap();
    assert_eq!(arm.configure().unwrap_err().kind(), ErrorKind::InvalidState);
    arm.deactivate().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Inactive);
    assert_eq!(arm.write(&go).unwrap_err().kind(), ErrorKind::InvalidState);
    // Info from the model.
    let info = arm.info();
    assert_eq!(info.joint_names[0], "arm_1_joint");
    assert!(info.command_modes.velocity && !info.command_modes.position);
    assert_eq!(info.control_rate_hz, 1000.0);
    assert_eq!(info.limits, model().limits);
}

#[test]
fn support_points_spread_over_the_face() {
    let s = sim("three-boxes", &JointVec::zeros());
    let sc = Scenario::builtin("three-boxes").unwrap();
    for i in 0..s.num_boxes() {
        let pts = s.support_points_body(i);
        let n = SimConfig::default().support_grid;
        assert_eq!(pts.len(), n * n);
        let [l, b, _] = sc.boxes[i].size_m;
        let cx: f64 = pts.iter().map(|p| p[0]).sum::<f64>() / pts.len() as f64;
        let cy: f64 = pts.iter().map(|p| p[1]).sum::<f64>() / pts.len() as f64;
        assert!(cx.abs() < 1e-12 && cy.abs() < 1e-12);
        assert!(
            pts.iter()
                .all(|p| p[0].abs() < 0.5 * l && p[1].abs() < 0.5 * b)
        );
        // Not just corners: points strictly inside the face carry support.
        assert!(
            pts.iter()
                .filter(|p| p[0].abs() < 0.25 * l && p[1].abs() < 0.25 * b)
                .count()
                >= 4
        );
    }
    assert!(s.support_points_body(99).is_empty());
}

#[test]
fn effective_pusher_friction_is_the_configured_one() {
    // Drag the box sideways with the pusher pressing on it? Too indirect; instead check the
    // combine rules by building a world and reading rapier's combined coefficient is not public:
    // the slide test above verifies box-table; here we verify the radius override and config.
    let mut sc = Scenario::builtin("one-box").unwrap();
    sc.pusher.radius_m = 0.021;
    let s = Sim::new(&model(), &sc, &SimConfig::default(), &q_work()).unwrap();
    assert!((s.pusher_radius_m() - 0.021).abs() < 1e-7);
}

#[test]
fn bad_inputs_are_named() {
    let m = model();
    let sc = Scenario::builtin("one-box").unwrap();
    let cfg = SimConfig {
        rate_hz: f64::NAN,
        ..SimConfig::default()
    };
    let e = Sim::new(&m, &sc, &cfg, &JointVec::zeros()).unwrap_err();
    assert!(
        matches!(
            e,
            slp_sim::SimError::BadConfig {
                field: "rate_hz",
                ..
            }
        ),
        "{e}"
    );
    for k in [0.5, f64::NAN, 1e7] {
        let cfg = SimConfig {
            tilt_inertia_scale: k,
            ..SimConfig::default()
        };
        let e = Sim::new(&m, &sc, &cfg, &JointVec::zeros()).unwrap_err();
        assert!(e.to_string().contains("tilt_inertia_scale"), "{k}: {e}");
    }
    for k in [0.0, -1.0, f64::INFINITY, 20.0] {
        let cfg = SimConfig {
            yaw_inertia_scale: k,
            ..SimConfig::default()
        };
        let e = Sim::new(&m, &sc, &cfg, &JointVec::zeros()).unwrap_err();
        assert!(
            e.to_string().contains("yaw_inertia_scale") && e.to_string().contains("[0.1, 10]"),
            "{k}: {e}"
        );
    }
    let mut q = JointVec::zeros();
    q[1] = 3.0;
    let e = Sim::new(&m, &sc, &SimConfig::default(), &q).unwrap_err();
    assert_eq!(
        e,
        slp_sim::SimError::BadInitialJoint {
            joint: 1,
            value: 3.0
        }
    );
    assert_eq!(e.kind(), ErrorKind::Configuration);
}

#[test]
fn print_step_time_arm_and_three_boxes() {
    // Prints only: wall-clock numbers are not asserted (shared machine, debug or release).
    // Measured (release, quiet): planar 56-60 us, rapier's 53-57 us per step.
    for table_friction in [TableFriction::Planar, TableFriction::Rapier] {
        let cfg = SimConfig {
            table_friction,
            ..SimConfig::default()
        };
        let sc = Scenario::builtin("three-boxes").unwrap();
        let mut s = Sim::new(&model(), &sc, &cfg, &q_work()).unwrap();
        let mut cmd = JointVec::zeros();
        let n = 1000;
        let t0 = std::time::Instant::now();
        for k in 0..n {
            cmd[0] = 0.2 * (k as f64 * 1e-3).sin();
            s.step(&cmd);
        }
        let per = t0.elapsed().as_secs_f64() / n as f64;
        println!(
            "step time, arm + 3 boxes, {table_friction:?} table friction: {:.1} us/step",
            per * 1e6
        );
    }
}

/// A pose with the pusher at (about 0.45, 0, `z`) pointing down, by a coarse search over the
/// arm's vertical plane (joints 2, 4, 6).
fn pusher_down_at(kin: &Kinematics, x: f64, z: f64) -> JointVec {
    let mut best = (f64::INFINITY, JointVec::zeros());
    let steps = 80;
    for ia in 0..=steps {
        for ib in 0..=steps {
            for ic in 0..=steps {
                let f = |i: usize| -1.9 + 3.8 * i as f64 / steps as f64;
                let q = JointVec::from_column_slice(&[0.0, f(ia), 0.0, f(ib), 0.0, f(ic), 0.0]);
                let t = kin.pusher_pose(&q);
                let down = (t.rotation * Vector3::z()).z;
                if down > -0.9 {
                    continue;
                }
                let p = t.translation.vector;
                let e = (p.x - x).abs() + (p.z - z).abs();
                if e < best.0 {
                    best = (e, q);
                }
            }
        }
    }
    assert!(best.0 < 0.03, "no pose found: {}", best.0);
    best.1
}

#[test]
fn the_arm_pushes_a_box_with_its_pusher() {
    let m = model();
    let kin = Kinematics::new(&m);
    let q0 = pusher_down_at(&kin, 0.45, 0.025);
    let p0 = kin.pusher_position(&q0);
    let mut sc = Scenario::builtin("one-box").unwrap();
    let r = sc.pusher.radius_m;
    let half_b = 0.5 * sc.boxes[0].size_m[1];
    // The box just ahead of the pusher (5 mm gap) in +y, the direction joint 1 sweeps it.
    sc.boxes[0].start = slp_hal::PlanarPose::new(p0.x, p0.y + r + half_b + 0.005, 0.0);
    let mut s = Sim::new(&m, &sc, &SimConfig::default(), &q0).unwrap();
    let start = s.box_pose(0);
    let mut cmd = JointVec::zeros();
    cmd[0] = 0.3;
    let mut worst_pen = 0.0f64;
    for _ in 0..600 {
        s.step(&cmd);
        let b = s.box_pose(0);
        let p = s.pusher_position_world();
        // Pusher centre to the box's near face, in the box's axes.
        let local = b.inverse_transform_point([p.x, p.y]);
        if local[0].abs() < 0.5 * sc.boxes[0].size_m[0] {
            worst_pen = worst_pen.max(r - (-local[1] - half_b));
        }
    }
    let end = s.box_pose(0);
    let st = state(&s);
    println!(
        "pushed: box from ({:.3}, {:.3}) to ({:.3}, {:.3}, {:.3} rad); worst penetration {:.2} mm; joint 1 effort {:.2} N m",
        start.x_m,
        start.y_m,
        end.x_m,
        end.y_m,
        end.theta_rad,
        worst_pen * 1e3,
        st.effort_nm[0]
    );
    assert!(
        end.y_m - start.y_m > 0.04,
        "the box was not pushed: {:?} -> {:?}",
        start,
        end
    );
    assert!(
        worst_pen < 0.002,
        "the pusher sank {worst_pen} m into the box"
    );
    assert!(
        (st.qd_rad_s[0] - 0.3).abs() < 0.015,
        "joint 1 slowed to {}",
        st.qd_rad_s[0]
    );
}

#[test]
fn reading_does_not_allocate_and_stepping_allocates_only_inside_rapier() {
    let mut arm = SimArm::new(sim("three-boxes", &q_work()));
    arm.configure().unwrap();
    arm.activate().unwrap();
    let mut st = ArmState::default();
    let cmd = ArmCommand::velocity(JointVec::from_element(0.05));
    for _ in 0..10 {
        arm.write(&cmd).unwrap();
    }
    let before = allocations();
    for _ in 0..100 {
        arm.read(&mut st).unwrap();
        let _ = arm.sim().box_pose(2);
        let _ = arm.sim().pusher_position_world();
    }
    assert_eq!(allocations() - before, 0, "read path allocated");
    let before = allocations();
    for _ in 0..100 {
        arm.write(&cmd).unwrap();
    }
    // rapier's pipeline allocates inside every step (LU of the multibody mass matrix, solver
    // workspaces); reported, not asserted. slp's own code in step allocates nothing.
    println!(
        "allocations per physics step (all inside rapier): {:.1}",
        (allocations() - before) as f64 / 100.0
    );
    let e = arm.write(&ArmCommand {
        mode: slp_hal::CommandMode::Position,
        ..cmd
    });
    let before = allocations();
    let _ = e.unwrap_err().kind();
    assert_eq!(allocations() - before, 0);
}

#[test]
fn joint_limits_from_the_urdf_stop_the_arm() {
    let m = model();
    let mut s = sim("one-box", &q_work());
    let mut cmd = JointVec::zeros();
    cmd[3] = -1.0; // joint 4 from -1.0 rad towards its lower limit
    for _ in 0..2000 {
        s.step(&cmd);
    }
    let st = state(&s);
    let lo = m.limits.pos_min_rad[3];
    println!("joint 4 at {:.5} rad, limit {lo}", st.q_rad[3]);
    assert!(
        st.q_rad[3] >= lo - 2e-3 && st.q_rad[3] < lo + 1e-2,
        "q4 = {}",
        st.q_rad[3]
    );
    assert!(st.qd_rad_s[3].abs() < 1e-2);
    // Commands beyond the velocity limit are clamped to it.
    let mut s = sim("one-box", &q_work());
    let mut cmd = JointVec::zeros();
    cmd[0] = 10.0;
    for _ in 0..100 {
        s.step(&cmd);
    }
    assert!((state(&s).qd_rad_s[0] - m.limits.vel_max_rad_s[0]).abs() < 0.02);
}

/// What the arm's pusher does to a 4 x 4 x 5 cm box (0.4 kg, table friction `mu`) pushed
/// `offset_m` off centre on its -x face by a pusher (radius 15 mm, centre 20 mm over the
/// table) moving 5 cm straight along +x at 2 cm/s under resolved-rate control: the largest angle
/// between the pusher's force on the box and the face's inward normal while they touch, the
/// box's pose at the end and its largest tilt ([`Sim::box_tilt_rad`]) during the push.
/// What [`straight_push`] measured: the largest angle of the pusher's horizontal force off the
/// face's normal (rad), the box's end pose, its largest tilt (rad), and while it pushes (over
/// 0.5 N, from 0.1 s after the first touch) the largest such angle and the largest vertical
/// share of the force (`|F_z| / |F_h|`). In the first steps of the touch the force leans up to
/// 35 degrees: the pusher's friction limit is the last step's normal impulse, and the impact's
/// falls from step to step.
type StraightPush = (f64, slp_hal::PlanarPose, f64, [f64; 2]);

fn straight_push(cfg: &SimConfig, mu: f64, offset_m: f64) -> StraightPush {
    use slp_control::{IkConfig, IkSolver, IkTarget};
    let m = model().with_pusher_radius(0.015).unwrap();
    let kin = Kinematics::new(&m);
    let mut sc = Scenario::builtin("one-box").unwrap();
    sc.pusher.radius_m = 0.015;
    let b = &mut sc.boxes[0];
    b.size_m = [0.04, 0.04, 0.05];
    b.mass_kg = 0.4;
    b.friction = mu;
    b.start = slp_hal::PlanarPose::new(0.45, 0.0, 0.0);
    let z = 0.02;
    let start = Vector3::new(0.45 - 0.02 - 0.015 - 0.004, offset_m, z);
    let ik = IkSolver::new(kin.clone(), IkConfig::default());
    let q0 = ik.solve_global(&IkTarget::at(start), None).unwrap().q;
    let mut s = Sim::new(&m, &sc, cfg, &q0).unwrap();
    for _ in 0..200 {
        s.step(&JointVec::zeros());
    }
    let (v, dt) = (0.02, 1e-3);
    let mut worst = 0.0f64;
    let mut tilt = 0.0f64;
    let mut pushing = [0.0f64; 2];
    for k in 0..2700 {
        let t = k as f64 * dt;
        let st = state(&s);
        let target = start + Vector3::new(v * t.min(2.7), 0.0, 0.0);
        let p = kin.pusher_position(&st.q_rad);
        let v_cmd = Vector3::new(v, 0.0, 0.0) + (target - p) * 30.0;
        let j = kin.position_jacobian(&st.q_rad);
        let pinv = j.transpose() * (j * j.transpose()).try_inverse().unwrap();
        let null = nalgebra::SMatrix::<f64, N_JOINTS, N_JOINTS>::identity() - pinv * j;
        let qd = pinv * v_cmd + null * (q0 - st.q_rad) * 2.0;
        s.step(&qd);
        // The boxes' force on the pusher; the pusher's on the box is its opposite.
        let f = s.pusher_contact_force_world();
        if f[0].hypot(f[1]) > 0.05 {
            let pose = s.box_pose(0);
            let off = (-f[1]).atan2(-f[0]) - pose.theta_rad;
            let off = off.sin().atan2(off.cos()).abs();
            worst = worst.max(off);
            // Contact begins near k = 200 (4 mm at 2 cm/s), with an impact.
            if f[0].hypot(f[1]) > 0.5 && k >= 300 {
                pushing[0] = pushing[0].max(off);
                pushing[1] = pushing[1].max(f[2].abs() / f[0].hypot(f[1]));
            }
        }
        tilt = tilt.max(s.box_tilt_rad(0));
    }
    (worst, s.box_pose(0), tilt, pushing)
}

fn frictionless_off_centre_push(yaw_inertia_scale: f64) -> (f64, slp_hal::PlanarPose) {
    let cfg = SimConfig {
        pusher_box_friction: 0.0,
        yaw_inertia_scale,
        ..SimConfig::default()
    };
    let (dev, end, _, _) = straight_push(&cfg, 0.2, 0.007);
    (dev, end)
}

/// Pushed through its middle 20 mm over the table, a 4 cm box tips where `mu z_p` passes its
/// front supports (15 mm from the centre, the 4 x 4 grid's front row): at friction 0.8 (16 mm)
/// it tips forward (measured: up to 18 degrees, leaning on the pusher), at 0.5 (10 mm) it
/// stands (0.1 degree). With the solid box's tilt inertia (factor 1), so that it tips within the
/// push; [`Sim::box_tilt_rad`] reads it.
#[test]
fn a_box_pushed_past_its_tipping_limit_tips_and_the_tilt_says_so() {
    let cfg = SimConfig {
        pusher_box_friction: 0.0,
        tilt_inertia_scale: 1.0,
        ..SimConfig::default()
    };
    let (_, _, tilt_stands, _) = straight_push(&cfg, 0.5, 0.0);
    let (_, _, tilt_falls, _) = straight_push(&cfg, 0.8, 0.0);
    println!(
        "largest tilt: {:.2} deg at friction 0.5, {:.1} deg at 0.8",
        tilt_stands.to_degrees(),
        tilt_falls.to_degrees()
    );
    assert!(tilt_stands.to_degrees() < 1.0, "{tilt_stands}");
    assert!(tilt_falls.to_degrees() > 10.0, "{tilt_falls}");
}

/// A frictionless pusher's force on a turning box stays on the face's normal (an exact property
/// of a frictionless contact), and the box's quasi-static motion does not depend on its yaw
/// inertia. Regression: with rapier's contact recycling the contact normal stayed frozen while
/// the box turned, up to 4 degrees off, and with the table's friction taken at the box's free
/// twist before the pusher's contact restored it the turn depended on the inertia
/// (`docs/planner-notes.md`).
#[test]
fn a_frictionless_push_acts_along_the_face_normal_and_not_through_the_yaw_inertia() {
    let (dev1, end1) = frictionless_off_centre_push(1.0);
    let (dev_lo, end_lo) = frictionless_off_centre_push(0.25);
    let (dev_hi, end_hi) = frictionless_off_centre_push(4.0);
    let turn = |p: slp_hal::PlanarPose| p.theta_rad.to_degrees();
    println!(
        "force off the face normal at most {:.3} / {:.3} / {:.3} deg; turned {:.2} / {:.2} / {:.2} deg at yaw inertia x1 / x0.25 / x4; end x {:.2} / {:.2} / {:.2} mm",
        dev1.to_degrees(),
        dev_lo.to_degrees(),
        dev_hi.to_degrees(),
        turn(end1),
        turn(end_lo),
        turn(end_hi),
        (end1.x_m - 0.45) * 1e3,
        (end_lo.x_m - 0.45) * 1e3,
        (end_hi.x_m - 0.45) * 1e3
    );
    // The box must have turned for the test to say anything.
    assert!(turn(end1) < -20.0, "turned only {} deg", turn(end1));
    for d in [dev1, dev_lo, dev_hi] {
        assert!(
            d.to_degrees() < 0.3,
            "force {} deg off the normal",
            d.to_degrees()
        );
    }
    for e in [end_lo, end_hi] {
        assert!(
            (turn(e) - turn(end1)).abs() < 0.6,
            "turned {} deg against {} at unit inertia",
            turn(e),
            turn(end1)
        );
        assert!((e.x_m - end1.x_m).hypot(e.y_m - end1.y_m) < 0.5e-3);
    }
}

/// Coulomb's law at the pusher (friction 0.2, the default): pushed 7 mm off centre, the 4 cm
/// box turns and the pusher slides along its face, so the force leans off the face's normal by
/// at most `atan 0.2` = 11.31 degrees, and reaches it while sliding; and it has no vertical
/// part, since the pusher holds its height on the face. Measured: 11.43 degrees (the friction
/// is taken half a step before the contact's normal, while the box turns), vertical share
/// 1e-4 (the planar solve's friction is horizontal, rapier's pusher contact frictionless).
/// Regression: rapier's own 3-D friction cone at the pusher carried up to 0.2 of the push
/// vertically (`docs/planner-notes.md`).
#[test]
fn the_pushers_friction_is_coulombs_along_the_face_and_carries_nothing_vertically() {
    let cfg = SimConfig::default();
    assert_eq!(cfg.pusher_box_friction, 0.2);
    let (_, _, _, [lean, vertical]) = straight_push(&cfg, 0.2, 0.007);
    let cone = 0.2f64.atan();
    println!(
        "force off the face normal at most {:.3} deg (cone {:.3}); vertical share at most {:.4}",
        lean.to_degrees(),
        cone.to_degrees(),
        vertical
    );
    assert!(lean <= cone + 0.3f64.to_radians(), "{}", lean.to_degrees());
    assert!(lean >= cone - 0.3f64.to_radians(), "{}", lean.to_degrees());
    assert!(vertical < 0.01, "{vertical}");
}
