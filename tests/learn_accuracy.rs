//! The acceptance for learning (issue 5): in the simulator, with camera noise, for boxes
//! from 4 to 12 cm and box-table friction from 0.2 to 0.8, the learned load-shifted Coulomb
//! model's prediction of a 5 cm push is within 3 mm and 2 degrees from the third push on (the
//! viscous RLS and the paper's law are compared with it by `scripts/learn-survey.py`).
//!
//! The pushes are driven in the rapier simulator (the arm itself, resolved-rate control of the
//! pusher along the model's predicted pusher path, at 2 cm/s and push height, as the mission
//! does); each push starts from a fresh simulator with the box back at (0.45, 0), turned as the
//! last push left it (the box is at rest between pushes, so this is the same physics, and it
//! keeps the box in the arm's reach).
//!
//! The robot's side sees the box only through the simulated camera. Before and after every push
//! the box, alone in the view (the pusher lifted out of it), is rendered by the scenario's
//! camera (640 x 480, 1.2 m over (0.45, 0), 2 grey levels of pixel noise, a noise seed of its
//! own per image; its view spans world x 0.45 +- 0.52 m and y +- 0.69 m, the boxes stay within
//! 12 cm of its centre), then identified and fitted in 3-D by the perception library, with a
//! calibration solved from rendered marker images (`tests/common/camera.rs`). A failed
//! identification or fit fails the test; nothing falls back on the truth.
//!
//! Measured from a scratch test (release; the grid's three footprints at (0.45, 0) and 2-5 cm
//! from it, three headings, 20 noise seeds each): per image the pose scatters by 0.002-0.008 mm
//! per coordinate and 0.005-0.04 degree (std). Its mean is off by under 0.005 mm and 0.08 degree
//! at (0.45, 0), and by up to 0.38 mm and 0.12 degree 5 cm from it (the 3-D fit's bias). Each
//! acceptance test prints how far its images are off the truth. Run with `-- --nocapture` for the per-push table.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::camera::{calibrate, observe_box};
use nalgebra::Vector3;
use slp_control::{IkConfig, IkSolver, IkTarget, Kinematics, RobotModel};
use slp_hal::{ArmState, JointVec, N_JOINTS, PlanarPose};
use slp_planner::{
    BoxSize, Edge, EstimatorKind, LearnedLoadShift, LearnedViscous, LoadShifted, MotionModel,
    Noise, Observation, Push, PusherMotion, PusherTrack, pusher_path, simulate_pusher_path,
};
use slp_sim::scenario::Scenario;
use slp_sim::{Sim, SimConfig, TableFriction};

const SPEED_M_S: f64 = 0.02;
const TRAVEL_M: f64 = 0.05;
const OFFSETS: [f64; 6] = [0.35, -0.25, 0.15, -0.45, 0.0, 0.3];
const PATH_SAMPLES: usize = 24;
const RADIUS_M: f64 = 0.015;
/// Where every push starts (table frame): in the arm's comfortable reach.
const HOME: [f64; 2] = [0.45, 0.0];
/// The boxes' height, m.
const HEIGHT_M: f64 = 0.05;
/// The camera's pixel noise, grey levels: the built-in scenarios'.
const CAMERA_NOISE_GREY: f64 = 2.0;

fn scenario(size: [f64; 2], mass: f64, mu: f64, start: PlanarPose) -> Scenario {
    let text = format!(
        "name = \"acc\"\n[table]\ncenter = [0.45, 0.0]\nsize = [0.5, 0.7]\n[pusher]\nradius = {RADIUS_M}\n\
         [camera]\nheight = 1.2\nresolution = [640, 480]\nfov_deg = 60.0\nnoise_std = {CAMERA_NOISE_GREY}\n\
         [[box]]\nsize = [{}, {}, {HEIGHT_M}]\nmass = {mass}\nfriction = {mu}\nstart = [{}, {}, {}]\ngoal = [0.45, 0.0, 0.0]\n",
        size[0], size[1], start.x_m, start.y_m, start.theta_rad
    );
    Scenario::from_toml_str(&text, "acc").unwrap()
}

fn state(sim: &Sim) -> ArmState {
    let mut s = ArmState::default();
    sim.joint_state(&mut s);
    s
}

/// What the simulator did in one push.
struct Executed {
    /// Box pose after the push and the lift (truth).
    end: PlanarPose,
    /// The pusher centre's measured path while at push height, world xy, one per ms.
    pusher: Vec<[f64; 2]>,
}

/// Runs the push in a fresh simulator: the pusher starts 6 mm behind the path's first point
/// (at push height), closes the gap, follows the path on the push's clock, then lifts.
fn execute(
    cfg: &SimConfig,
    size: [f64; 2],
    mass: f64,
    mu: f64,
    start: PlanarPose,
    path: &[[f64; 2]],
    duration_s: f64,
) -> Executed {
    let sc = scenario(size, mass, mu, start);
    let model = RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(RADIUS_M)
        .unwrap();
    let kin = Kinematics::new(&model);
    let z = RADIUS_M + 0.005;
    let d = [path[1][0] - path[0][0], path[1][1] - path[0][1]];
    let dn = d[0].hypot(d[1]);
    let pre_m = 0.006;
    let pre = [
        path[0][0] - pre_m * d[0] / dn,
        path[0][1] - pre_m * d[1] / dn,
    ];
    let ik = IkSolver::new(kin.clone(), IkConfig::default());
    let q0 = ik
        .solve_global(&IkTarget::at(Vector3::new(pre[0], pre[1], z)), None)
        .unwrap()
        .q;
    let mut sim = Sim::new(&model, &sc, cfg, &q0).unwrap();
    let dt = 1e-3;
    // Settle the box on its supports and the arm's servo.
    for _ in 0..200 {
        sim.step(&JointVec::zeros());
    }
    // The reference: pre -> path[0] at push speed, then the path (linear between samples).
    let t_gap = pre_m / SPEED_M_S;
    let n = path.len();
    let reference = |t: f64| -> ([f64; 2], [f64; 2]) {
        if t < t_gap {
            let k = t / t_gap;
            let v = [(path[0][0] - pre[0]) / t_gap, (path[0][1] - pre[1]) / t_gap];
            (
                [
                    pre[0] + k * (path[0][0] - pre[0]),
                    pre[1] + k * (path[0][1] - pre[1]),
                ],
                v,
            )
        } else {
            let s = ((t - t_gap) / duration_s).min(1.0) * (n - 1) as f64;
            let i = (s.floor() as usize).min(n - 2);
            let f = s - i as f64;
            let a = path[i];
            let b = path[i + 1];
            let seg_t = duration_s / (n - 1) as f64;
            let v = if t - t_gap >= duration_s {
                [0.0, 0.0]
            } else {
                [(b[0] - a[0]) / seg_t, (b[1] - a[1]) / seg_t]
            };
            ([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], v)
        }
    };
    let t_push = t_gap + duration_s;
    let t_lift = 0.3;
    let mut pusher = Vec::new();
    let mut t = 0.0;
    while t < t_push + t_lift {
        let s = state(&sim);
        let (p_xy, v_xy) = reference(t.min(t_push));
        let (pz, vz) = if t > t_push {
            (z + 0.1 * (t - t_push), 0.1)
        } else {
            (z, 0.0)
        };
        let p_des = Vector3::new(p_xy[0], p_xy[1], pz);
        let p = kin.pusher_position(&s.q_rad);
        let v_cmd = Vector3::new(v_xy[0], v_xy[1], vz) + (p_des - p) * 30.0;
        let j = kin.position_jacobian(&s.q_rad);
        let jjt_inv = (j * j.transpose()).try_inverse().unwrap();
        let pinv = j.transpose() * jjt_inv;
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
    Executed {
        end: sim.box_pose(0),
        pusher,
    }
}

fn err(a: PlanarPose, b: PlanarPose) -> (f64, f64) {
    (
        (a.x_m - b.x_m).hypot(a.y_m - b.y_m),
        slp_hal::math::wrap_angle(a.theta_rad - b.theta_rad).abs(),
    )
}

/// The pusher's commanded track (what the robot knows it did): 6 mm of approach at push speed,
/// then the path on the push's clock, sampled every 10 ms.
fn commanded_track(path: &[[f64; 2]], duration_s: f64) -> PusherTrack {
    let pre_m = 0.006;
    let d = [path[1][0] - path[0][0], path[1][1] - path[0][1]];
    let dn = d[0].hypot(d[1]);
    let pre = [
        path[0][0] - pre_m * d[0] / dn,
        path[0][1] - pre_m * d[1] / dn,
    ];
    let t_gap = pre_m / SPEED_M_S;
    let n = path.len();
    let dt = 0.01;
    let steps = ((t_gap + duration_s) / dt).round() as usize;
    let at = |t: f64| -> [f64; 2] {
        if t < t_gap {
            let k = t / t_gap;
            [
                pre[0] + k * (path[0][0] - pre[0]),
                pre[1] + k * (path[0][1] - pre[1]),
            ]
        } else {
            let s = ((t - t_gap) / duration_s).min(1.0) * (n - 1) as f64;
            let i = (s.floor() as usize).min(n - 2);
            let f = s - i as f64;
            [
                path[i][0] + f * (path[i + 1][0] - path[i][0]),
                path[i][1] + f * (path[i + 1][1] - path[i][1]),
            ]
        }
    };
    PusherTrack {
        points_m: (0..=steps).map(|k| at(k as f64 * dt)).collect(),
        dt_s: dt,
        mu_pusher: 0.2,
        radius_m: RADIUS_M,
    }
}

/// One push: its edge and offset, and the prediction error: predicted from the observed start
/// before the push, against the simulator's true end (`error_*`: the model's error, what the
/// acceptance is about) and against the observed end (`seen_error_*`: that plus the end image's
/// error, what `slp learn` can print on a device).
struct PushFigures {
    edge: Edge,
    offset_m: f64,
    /// The start's and the end's image against the truth, (m, rad).
    start_image_error: (f64, f64),
    end_image_error: (f64, f64),
    error_m: f64,
    error_rad: f64,
    seen_error_m: f64,
    seen_error_rad: f64,
    /// The simulator predicting itself: the same pusher path run on a box placed at the
    /// observed start, against the true end (`None` unless asked for). No model can do better
    /// from that image, so this is the floor the camera's noise sets.
    oracle_error: Option<(f64, f64)>,
    /// The true end minus the prediction, along the push direction (at the observed start) and
    /// to its left, m.
    miss_along_left_m: [f64; 2],
}

/// The simulated camera's noise seed for image `which` (0 before, 1 after) of push `k` of the
/// session with `seed`: every image of a run has its own.
fn image_seed(seed: u64, k: usize, which: u64) -> u64 {
    seed * 1000 + 2 * k as u64 + which
}

/// A 5 cm push at 2 cm/s along the face's normal, as the harness makes them.
fn learning_push(start: PlanarPose, size: BoxSize, edge: Edge, offset_m: f64) -> Push {
    Push {
        start,
        size,
        edge,
        offset_m,
        motion: PusherMotion::BodyNormal {
            speed_m_s: SPEED_M_S,
        },
        duration_s: TRAVEL_M / SPEED_M_S,
        pusher_radius_m: RADIUS_M,
    }
}

/// Which estimator a session runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Estimator {
    /// The viscous model with one of its estimators.
    Viscous(EstimatorKind),
    /// [`LearnedLoadShift`]: the load-shifted Coulomb model of the simulator's support grid,
    /// its friction learned, pushed at the pusher's centre height with pusher friction 0.2.
    LoadShift,
}

enum Learner {
    Viscous(LearnedViscous),
    LoadShift(LearnedLoadShift),
}

impl Learner {
    fn new(kind: Estimator, size: [f64; 2], grid: usize) -> Self {
        match kind {
            Estimator::Viscous(k) => {
                Self::Viscous(LearnedViscous::for_box(k, size[0], size[1], 0.4).unwrap())
            }
            Estimator::LoadShift => Self::LoadShift(
                LearnedLoadShift::new(grid, RADIUS_M + 0.005, Noise::default()).unwrap(),
            ),
        }
    }

    /// The prediction of `push`: the model's rollout along the commanded track, with the
    /// pusher's friction (what the arm's path does to the box; the frictionless primitive
    /// ignores the pusher's slip on the face).
    /// The viscous models always have one; [`LearnedLoadShift`] has none when its rollout
    /// tips the box (its centre of pressure leaves the supports), which is a miss.
    fn predict_for(&self, push: &Push, track: &PusherTrack) -> Option<PlanarPose> {
        match self {
            Self::Viscous(m) => Some(m.predict_along(push, track).unwrap().outcome.pose),
            Self::LoadShift(m) => m.predict_along(push, track).ok().map(|p| p.outcome.pose),
        }
    }

    /// On error (a [`LearnedLoadShift`] whose every friction tips the box on this track) the
    /// model stays as it was.
    fn update_along(&mut self, push: &Push, track: &PusherTrack, observed: &Observation) {
        match self {
            Self::Viscous(m) => m.update_along(push, track, observed).unwrap(),
            Self::LoadShift(m) => {
                let _ = m.update_along(push, track, observed);
            }
        }
    }
}

impl MotionModel for Learner {
    fn predict(&self, push: &Push) -> Result<slp_planner::Prediction, slp_planner::PlannerError> {
        match self {
            Self::Viscous(m) => m.predict(push),
            Self::LoadShift(m) => m.predict(push),
        }
    }

    fn update(
        &mut self,
        push: &Push,
        observed: &Observation,
    ) -> Result<(), slp_planner::PlannerError> {
        match self {
            Self::Viscous(m) => m.update(push, observed),
            Self::LoadShift(m) => m.update(push, observed),
        }
    }
}

/// `pushes` learning pushes of one box (edges in turn, offsets as `slp learn` chooses them),
/// every start and end seen through the simulated camera ([`observe_box`], calibrated once per
/// session from marker images), in the simulator `cfg`. Panics, naming the push and the image,
/// when perception fails.
#[allow(clippy::too_many_arguments)]
fn session(
    cfg: &SimConfig,
    kind: Estimator,
    size: [f64; 2],
    mass: f64,
    mu: f64,
    pushes: usize,
    seed: u64,
    oracle: bool,
) -> Vec<PushFigures> {
    let bs = BoxSize::new(size[0], size[1]);
    let mut model = Learner::new(kind, size, cfg.support_grid);
    let mut theta = 0.3;
    // The calibration depends only on the table, the camera and the scenario's seed, which do
    // not change with the box: every session gets the same one.
    let sc = scenario(size, mass, mu, PlanarPose::new(HOME[0], HOME[1], theta));
    let cal = calibrate(&sc);
    let size3 = [size[0], size[1], HEIGHT_M];
    let look = |truth: PlanarPose, k: usize, which: u64, near_rad: f64| {
        observe_box(
            &sc,
            &cal,
            size3,
            truth,
            image_seed(seed, k, which),
            near_rad,
        )
        .unwrap_or_else(|e| {
            panic!(
                "push {} of the {size:?} box, mu {mu}: the {} image at {truth:?}: {e}",
                k + 1,
                ["start", "end"][which as usize]
            )
        })
    };
    // The heading the robot last saw, to take each image's heading on its branch (the box's
    // symmetry): at first the start heading this session sets.
    let mut seen_theta = theta;
    let mut out = Vec::new();
    for k in 0..pushes {
        let edge = Edge::ALL[k % 4];
        let frac = OFFSETS[k % OFFSETS.len()];
        let (_, half) = edge.half_extents(bs);
        let truth_start = PlanarPose::new(HOME[0], HOME[1], theta);
        let seen_start = look(truth_start, k, 0, seen_theta);
        let push = learning_push(seen_start, bs, edge, frac * half);
        // The model's own pusher path; where its primitive tips the box (the load-shifted model
        // with a large friction), the prior viscous model's, so the push is still made.
        let path = pusher_path(&model, &push, RADIUS_M, PATH_SAMPLES).unwrap_or_else(|_| {
            let prior =
                LearnedViscous::for_box(EstimatorKind::Rls, size[0], size[1], mass).unwrap();
            pusher_path(&prior, &push, RADIUS_M, PATH_SAMPLES).unwrap()
        });
        let ex = execute(cfg, size, mass, mu, truth_start, &path, push.duration_s);
        let prediction = model.predict_for(&push, &commanded_track(&path, push.duration_s));
        // No prediction counts as an infinite miss; the figures below take the start for it.
        let predicted = prediction.unwrap_or(seen_start);
        let seen_end = look(ex.end, k, 1, predicted.theta_rad);
        seen_theta = seen_end.theta_rad;
        let observed = Observation {
            pose: seen_end,
            mean_force_n: None,
        };
        model.update_along(&push, &commanded_track(&path, push.duration_s), &observed);
        let (error_m, error_rad) = match prediction {
            Some(p) => err(p, ex.end),
            None => (f64::INFINITY, f64::INFINITY),
        };
        let (seen_error_m, seen_error_rad) = err(predicted, seen_end);
        let n = edge.inward_normal();
        let (sn, cs) = seen_start.theta_rad.sin_cos();
        let d = [cs * n[0] - sn * n[1], sn * n[0] + cs * n[1]];
        let miss = [ex.end.x_m - predicted.x_m, ex.end.y_m - predicted.y_m];
        let miss_along_left_m = [
            miss[0] * d[0] + miss[1] * d[1],
            -miss[0] * d[1] + miss[1] * d[0],
        ];
        let oracle_error = oracle.then(|| {
            let own = execute(cfg, size, mass, mu, seen_start, &path, push.duration_s);
            err(own.end, ex.end)
        });
        out.push(PushFigures {
            edge,
            offset_m: push.offset_m,
            start_image_error: err(seen_start, truth_start),
            end_image_error: err(seen_end, ex.end),
            error_m,
            error_rad,
            seen_error_m,
            seen_error_rad,
            oracle_error,
            miss_along_left_m,
        });
        theta = ex.end.theta_rad;
    }
    out
}

/// The grid: the corners of 4-12 cm and friction 0.2-0.8, and the middle.
const GRID: [([f64; 2], f64); 5] = [
    ([0.04, 0.04], 0.2),
    ([0.04, 0.04], 0.8),
    ([0.12, 0.05], 0.2),
    ([0.12, 0.05], 0.8),
    ([0.08, 0.06], 0.5),
];

/// The acceptance criterion itself: from the third push on, every prediction within 3 mm and
/// 2 degrees of where the box ends, for the corners and the middle of 4-12 cm and friction
/// 0.2-0.8, seen through the simulated camera. Held to the estimator that learns the motion
/// the simulator's physics has: [`LearnedLoadShift`], the load-shifted Coulomb model of the
/// supports with its friction learned (a Kalman filter on `ln mu` over all pushes so far, with
/// its uncertainty). The viscous RLS cannot meet the criterion, since its `c` is one number for
/// every offset and edge and it has no load shift; it and the paper's law are compared with this
/// estimator by `scripts/learn-survey.py` (`docs/planner-notes.md` has their figures on this grid).
///
/// The simulator here has a 6 x 6 support grid (the model the same): with the default 4 x 4,
/// the 4 cm box at friction 0.8, pushed at the 20 mm push height, has its centre of pressure
/// `mu z_p` = 16 mm ahead, past the grid's front row at 15 mm (a discretisation's inset: a real
/// box's edge is at 20 mm), so the model honestly predicts it tipping on its fifth push, while
/// only the slow tilt inertia keeps it up. 6 x 6 puts the front row at 16.7 mm.
///
/// Each prediction is the model's rollout along the commanded track with the pusher's friction
/// (the frictionless primitive ignores the pusher's slip on the face), from the start's image,
/// against the simulator's true end. Beside it the table prints the error against the end's
/// image and the floor no model can beat from those images: the simulator itself, run from the
/// observed start along the same pusher path.
///
/// One test per box of [`GRID`] (below), so that libtest runs them side by side.
fn third_push_and_later_within_3_mm_and_2_degrees((size, mu): ([f64; 2], f64)) {
    let cfg = SimConfig {
        support_grid: 6,
        ..SimConfig::default()
    };
    let mut worst: (f64, f64) = (0.0, 0.0);
    let mut floor: (f64, f64) = (0.0, 0.0);
    let mut image: (f64, f64) = (0.0, 0.0);
    // The other estimators (the viscous RLS and its variants, the paper's law) are compared on a
    // wider distribution by `scripts/learn-survey.py`; here only the one held to the criterion.
    let kind = Estimator::LoadShift;
    for (k, f) in session(&cfg, kind, size, 0.4, mu, 5, 1, true)
        .iter()
        .enumerate()
    {
        let (om, or) = f.oracle_error.unwrap_or((f64::NAN, f64::NAN));
        for (m, r) in [f.start_image_error, f.end_image_error] {
            image = (image.0.max(m), image.1.max(r));
        }
        println!(
            "{kind:?} box {:.0} x {:.0} mm mu {mu}: push {} {:?} u {:+5.1} mm: {:4.1} mm {:4.1} deg (against the image {:4.1} mm {:4.1} deg; the simulator from the image {:4.1} mm {:4.1} deg; miss along {:+5.1} left {:+5.1} mm; images off by {:.3} mm {:.3} deg and {:.3} mm {:.3} deg)",
            size[0] * 1e3,
            size[1] * 1e3,
            k + 1,
            f.edge,
            f.offset_m * 1e3,
            f.error_m * 1e3,
            f.error_rad.to_degrees(),
            f.seen_error_m * 1e3,
            f.seen_error_rad.to_degrees(),
            om * 1e3,
            or.to_degrees(),
            f.miss_along_left_m[0] * 1e3,
            f.miss_along_left_m[1] * 1e3,
            f.start_image_error.0 * 1e3,
            f.start_image_error.1.to_degrees(),
            f.end_image_error.0 * 1e3,
            f.end_image_error.1.to_degrees()
        );
        if k >= 2 {
            worst = (worst.0.max(f.error_m), worst.1.max(f.error_rad));
            floor = (floor.0.max(om), floor.1.max(or));
        }
    }
    println!(
        "load-shifted Coulomb, friction learned, box {:.0} x {:.0} mm mu {mu}: worst from the third push on {:.1} mm {:.1} deg; the simulator predicting itself from the same images: {:.1} mm {:.1} deg; the images' worst error against the truth: {:.3} mm {:.3} deg",
        size[0] * 1e3,
        size[1] * 1e3,
        worst.0 * 1e3,
        worst.1.to_degrees(),
        floor.0 * 1e3,
        floor.1.to_degrees(),
        image.0 * 1e3,
        image.1.to_degrees()
    );
    assert!(
        worst.0 <= 3e-3 && worst.1 <= 2f64.to_radians(),
        "load-shifted Coulomb, box {:.0} x {:.0} mm mu {mu}: {:.1} mm {:.1} deg",
        size[0] * 1e3,
        size[1] * 1e3,
        worst.0 * 1e3,
        worst.1.to_degrees()
    );
}

#[test]
fn from_the_third_push_a_4_cm_box_at_friction_0_2_is_predicted_within_3_mm_and_2_degrees() {
    third_push_and_later_within_3_mm_and_2_degrees(GRID[0]);
}

#[test]
fn from_the_third_push_a_4_cm_box_at_friction_0_8_is_predicted_within_3_mm_and_2_degrees() {
    third_push_and_later_within_3_mm_and_2_degrees(GRID[1]);
}

#[test]
fn from_the_third_push_a_12_cm_box_at_friction_0_2_is_predicted_within_3_mm_and_2_degrees() {
    third_push_and_later_within_3_mm_and_2_degrees(GRID[2]);
}

#[test]
fn from_the_third_push_a_12_cm_box_at_friction_0_8_is_predicted_within_3_mm_and_2_degrees() {
    third_push_and_later_within_3_mm_and_2_degrees(GRID[3]);
}

#[test]
fn from_the_third_push_an_8_cm_box_at_friction_0_5_is_predicted_within_3_mm_and_2_degrees() {
    third_push_and_later_within_3_mm_and_2_degrees(GRID[4]);
}

/// What does hold in the simulator: a centred push (no rotation to learn), seen through the
/// simulated camera, is predicted within 1.5 mm and 1.5 degrees once `c` has been learned from
/// the four offset pushes before it, for every box of the grid.
#[test]
fn centred_pushes_are_predicted_within_1_5_mm_and_1_5_degrees() {
    for (size, mu) in GRID {
        let figs = session(
            &SimConfig::default(),
            Estimator::Viscous(EstimatorKind::Rls),
            size,
            0.4,
            mu,
            5,
            2,
            false,
        );
        let f = &figs[4];
        assert!(f.offset_m.abs() < 1e-12);
        println!(
            "box {:.0} x {:.0} mm mu {mu}: centred fifth push {:.2} mm {:.2} deg (start image off by {:.3} mm {:.3} deg)",
            size[0] * 1e3,
            size[1] * 1e3,
            f.error_m * 1e3,
            f.error_rad.to_degrees(),
            f.start_image_error.0 * 1e3,
            f.start_image_error.1.to_degrees()
        );
        // Against the true end. Measured with seed 2: 0.43-0.64 mm and 0.06-0.68 degree, from
        // start images off by at most 0.013 mm and 0.55 degree (with the pusher's friction
        // along the face; 0.17-0.60 mm and 0.00-0.42 degree without it, and 0.14-0.71 mm and
        // 0.01-0.68 degree with rapier's table friction). That is the model's error: the simulator
        // itself, run from the image, misses the pushes by up to 0.2 mm and 0.6 degree with
        // seed 1 (a centred push is the unstable one). The bounds leave about twice the
        // measured error. (With synthetic 1 mm / 0.5 degree images they had to be 4 mm and 3
        // degrees.)
        assert!(
            f.error_m < 1.5e-3 && f.error_rad < 1.5f64.to_radians(),
            "{size:?} {mu}: {:.1} mm {:.1} deg",
            f.error_m * 1e3,
            f.error_rad.to_degrees()
        );
    }
}

/// The simulator's own physics, apart from learning: a pusher (the arm, along a prior model's
/// pusher path) moves a box where the Coulomb model of its 16 supports, with the loads
/// following the push's tipping moment ([`LoadShifted`] at the pusher's centre height) and the
/// same pusher friction, says it goes along the pusher's measured path. A 12 x 5 cm box at
/// friction 0.2 on its long face 0.35 of the half edge off centre (it turns about 44 degrees)
/// and on its short face 0.45 off (it slides while it turns); a 4 x 4 cm box at 0.2 on a face
/// 0.35 off centre (it turns about 84 degrees frictionless, 80 with the pusher's friction 0.2).
/// Measured, frictionless: 0.13 mm and 0.19 degree, 0.14 mm and 0.07 degree, 0.27 mm and 0.02
/// degree; with the pusher's friction 0.2 (the default): 0.17 and 0.18, 0.36 and 0.38, 0.38
/// and 0.21. With rapier's contact recycling (`docs/planner-notes.md`) the frictionless ones were 0.54
/// mm and 0.59 degree, 0.87 and 0.38, and 2.7 mm and 3.2 degrees for the 4 cm box (rapier's
/// contact recycling held the pusher's contact normal up to 4 degrees off a turning box's
/// face). rapier's 3-D cone for the pusher's friction carried up to a fifth of the push
/// vertically, so the pusher's friction is the planar solve's instead. rapier's own table
/// friction, printed beside for the frictionless pusher, ends 0.9 mm and 0.3 degree off on the
/// long face but 3.5 mm and 5.7 degrees on the short one (it turns the box 30 degrees, the
/// model 24), and 4.1 mm and 6.5 degrees on the 4 cm box.
#[test]
fn a_push_follows_the_load_shifted_coulomb_model_of_the_supports() {
    let mass = 0.4;
    for (size, mu, edge, frac) in [
        ([0.12, 0.05], 0.2, Edge::PosY, 0.35),
        ([0.12, 0.05], 0.2, Edge::NegX, -0.45),
        ([0.04, 0.04], 0.2, Edge::PosX, 0.35),
    ] {
        let bs = BoxSize::new(size[0], size[1]);
        let prior = LearnedViscous::for_box(EstimatorKind::Rls, size[0], size[1], mass).unwrap();
        let law =
            LoadShifted::grid(size[0], size[1], 4, mu, mass * 9.81, RADIUS_M + 0.005).unwrap();
        let (_, half) = edge.half_extents(bs);
        let start = PlanarPose::new(HOME[0], HOME[1], 0.3);
        let push = learning_push(start, bs, edge, frac * half);
        let path = pusher_path(&prior, &push, RADIUS_M, PATH_SAMPLES).unwrap();
        for (mu_pusher, table_friction) in [
            (0.0, TableFriction::Planar),
            (0.0, TableFriction::Rapier),
            (0.2, TableFriction::Planar),
        ] {
            let cfg = SimConfig {
                pusher_box_friction: mu_pusher,
                table_friction,
                ..SimConfig::default()
            };
            let ex = execute(&cfg, size, mass, mu, start, &path, push.duration_s);
            let model =
                simulate_pusher_path(&law, start, bs, edge, &ex.pusher, 1e-3, RADIUS_M, mu_pusher)
                    .unwrap()
                    .pose;
            let (e_m, e_rad) = err(model, ex.end);
            println!(
                "{size:?} {edge:?} u {:+.1} mm, pusher friction {mu_pusher}, {table_friction:?} table friction: turned {:.1} deg, model {:.1}; {:.2} mm {:.2} deg from the model",
                push.offset_m * 1e3,
                slp_hal::math::wrap_angle(ex.end.theta_rad - start.theta_rad).to_degrees(),
                slp_hal::math::wrap_angle(model.theta_rad - start.theta_rad).to_degrees(),
                e_m * 1e3,
                e_rad.to_degrees()
            );
            if table_friction == TableFriction::Planar {
                assert!(
                    e_m < 0.5e-3 && e_rad < 0.5f64.to_radians(),
                    "{size:?} {edge:?}, pusher friction {mu_pusher}: {:.2} mm {:.2} deg from the load-shifted Coulomb model",
                    e_m * 1e3,
                    e_rad.to_degrees()
                );
            }
        }
    }
}
