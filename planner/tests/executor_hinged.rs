//! The executor with a known hinge against a world written here: the built-in `hinged-pair`
//! geometry plus a free box, where a push of either member moves both per the hinged-pair model
//! with the world's own (different) parameters, the free box per its own viscous model, and
//! the camera adds Gaussian noise. The run must reach every goal, the pair must have moved
//! together, and the world's boxes never overlap (point-sampled brute force).
#![allow(clippy::unwrap_used)]

use slp_hal::PlanarPose;
use slp_hal::math::SplitMix64;
use slp_planner::geometry::Footprint;
use slp_planner::hinged::PairPush;
use slp_planner::problem::Hinge;
use slp_planner::{
    Annulus, BoxSize, ExecConfig, ExecReport, Executor, HingedPair, PlanStep, Problem,
    PushFeedback, StopReason, Table, Tolerance, Viscous, World, WorldError, simulate,
};

/// The table of the built-in scenarios.
const TABLE: Table = Table {
    center_m: [0.45, 0.0],
    size_m: [0.5, 0.7],
};

const REACH: Annulus = Annulus {
    inner_m: 0.2,
    outer_m: 0.78,
};

const SIZE: BoxSize = BoxSize {
    length_m: 0.08,
    width_m: 0.05,
};
const THIRD: BoxSize = BoxSize {
    length_m: 0.06,
    width_m: 0.06,
};
const ANCHOR: [[f64; 2]; 2] = [[0.038, 0.0], [-0.047, 0.0]];

fn task() -> Problem {
    Problem {
        sizes: vec![SIZE, SIZE, THIRD],
        start: vec![PlanarPose::new(0.0, 0.0, 0.0); 3],
        goal: vec![
            PlanarPose::new(0.45, -0.10, -0.3),
            PlanarPose::new(0.531_204, -0.125_119, -0.3),
            PlanarPose::new(0.40, 0.20, 0.2),
        ],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    }
}

fn visc(a1: f64, c: f64) -> Viscous {
    Viscous::new(a1, a1 * c * c).unwrap()
}

fn gauss(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.next_f64().max(1e-300);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The world: true poses, a true pair (parameters unlike the executor's prior), a camera with
/// `noise_m` of position noise (and 3 mrad of heading noise per mm of it).
struct HingedWorld {
    poses: Vec<PlanarPose>,
    pair: HingedPair,
    third: Viscous,
    rng: SplitMix64,
    noise_m: f64,
    pushes: usize,
    worst_overlap: bool,
}

impl HingedWorld {
    fn new(seed: u64, noise_m: f64) -> Self {
        let pair =
            HingedPair::new([SIZE; 2], ANCHOR, [visc(150.0, 0.022), visc(260.0, 0.030)]).unwrap();
        let range = pair.bend_range(0.0, 0.0).unwrap();
        Self {
            poses: vec![
                PlanarPose::new(0.35, 0.10, 0.0),
                PlanarPose::new(0.435, 0.10, 0.0),
                PlanarPose::new(0.55, -0.05, 0.0),
            ],
            pair: pair.with_bend_limits(range),
            third: visc(220.0, 0.028),
            rng: SplitMix64::new(seed),
            noise_m,
            pushes: 0,
            worst_overlap: false,
        }
    }
}

fn brute_overlap(a: &Footprint, b: &Footprint) -> bool {
    let k = 30;
    let eps = 1e-6;
    let (hx, hy) = (0.5 * a.size.length_m - eps, 0.5 * a.size.width_m - eps);
    (0..=k).any(|i| {
        (0..=k).any(|j| {
            let bx = -hx + 2.0 * hx * f64::from(i) / f64::from(k);
            let by = -hy + 2.0 * hy * f64::from(j) / f64::from(k);
            let q = b
                .pose
                .inverse_transform_point(a.pose.transform_point([bx, by]));
            q[0].abs() < 0.5 * b.size.length_m - eps && q[1].abs() < 0.5 * b.size.width_m - eps
        })
    })
}

impl World for HingedWorld {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        let n = self.noise_m;
        let mut out = Vec::with_capacity(self.poses.len());
        for p in &self.poses {
            let (dx, dy, dt) = (
                gauss(&mut self.rng),
                gauss(&mut self.rng),
                gauss(&mut self.rng),
            );
            out.push(Some(PlanarPose::new(
                p.x_m + n * dx,
                p.y_m + n * dy,
                p.theta_rad + 3.0 * n * dt,
            )));
        }
        Ok(out)
    }

    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError> {
        self.pushes += 1;
        let b = step.box_id;
        // The push as the arm executes it: from the box's TRUE pose (the pusher goes to the
        // face it was sent to; the executor computed it from a noisy observation, the offset
        // and the face are what carry over).
        let push = step.push;
        if b < 2 {
            let out = self
                .pair
                .simulate(&PairPush {
                    start: [self.poses[0], self.poses[1]],
                    pushed: b,
                    edge: push.edge,
                    offset_m: push.offset_m,
                    motion: push.motion,
                    duration_s: push.duration_s,
                    pusher_radius_m: push.pusher_radius_m,
                })
                .map_err(|e| WorldError::Fault(e.to_string()))?;
            self.poses[0] = out.poses[0];
            self.poses[1] = out.poses[1];
        } else {
            let out = simulate(
                &self.third,
                &slp_planner::Push {
                    start: self.poses[b],
                    ..push
                },
            )
            .map_err(|e| WorldError::Fault(e.to_string()))?;
            self.poses[b] = out.pose;
        }
        let sizes = [SIZE, SIZE, THIRD];
        for i in 0..3 {
            for j in i + 1..3 {
                let fi = Footprint::new(self.poses[i], sizes[i]);
                let fj = Footprint::new(self.poses[j], sizes[j]);
                self.worst_overlap |= brute_overlap(&fi, &fj);
            }
        }
        Ok(PushFeedback::default())
    }
}

/// The hinge as the detector would give it: the anchor in the world at the first observation
/// (the true one here, 1 mm off), the parameters a placeholder the executor refreshes.
fn detected_hinge(world: &HingedWorld) -> Hinge {
    let anchor = world.poses[0].transform_point(ANCHOR[0]);
    let pair = HingedPair::from_world_anchor(
        [world.poses[0], world.poses[1]],
        [anchor[0] + 0.001, anchor[1]],
        [SIZE; 2],
        [visc(200.0, 0.025); 2],
    )
    .unwrap();
    let range = pair.bend_range(0.0, 0.002).unwrap();
    Hinge {
        boxes: [0, 1],
        pair: pair.with_bend_limits(range),
    }
}

fn run(seed: u64, hinged: bool) -> (ExecReport, HingedWorld) {
    let mut world = HingedWorld::new(seed, 0.0005);
    let hinge = detected_hinge(&world);
    let cfg = ExecConfig {
        max_pushes: 80,
        ..ExecConfig::default()
    };
    let task = task();
    let report = if hinged {
        Executor::builder(&task, &REACH)
            .hinges(&[hinge])
            .config(&cfg)
            .build()
            .run(&mut world, |_| {})
    } else {
        Executor::builder(&task, &REACH)
            .config(&cfg)
            .build()
            .run(&mut world, |_| {})
    };
    (report, world)
}

#[test]
fn with_the_hinge_the_pair_and_the_free_box_reach_their_goals() {
    let task = task();
    for seed in [1, 2] {
        let (r, world) = run(seed, true);
        eprintln!(
            "seed {seed}: {:?}, {} pushes, {} replans, {} plans",
            r.reason,
            r.pushes,
            r.replans,
            r.plans.len()
        );
        assert_eq!(r.reason, StopReason::Success, "seed {seed}: {r:?}");
        // Success is judged by the executor on noisy observations; the world's truth too.
        for (i, p) in world.poses.iter().enumerate() {
            let (e, a) = slp_planner::pose_error(p, &task.goal[i], task.sizes[i]);
            assert!(
                e <= task.tolerance.position_m + 0.002 && a <= task.tolerance.angle_rad + 0.01,
                "seed {seed}: box {i} truly {e:.4} m, {a:.3} rad from its goal"
            );
        }
        assert!(!world.worst_overlap, "seed {seed}: boxes overlapped");
        // Pushes of one member moved the other as the executor predicted (within noise and the
        // model gap), not as if it stayed put.
        let together = r
            .history
            .iter()
            .filter(|h| h.box_id < 2)
            .filter(|h| {
                let o = 1 - h.box_id;
                let moved =
                    (h.after[o].x_m - h.before[o].x_m).hypot(h.after[o].y_m - h.before[o].y_m);
                let pred_err = (h.after[o].x_m - h.step.config[o].x_m)
                    .hypot(h.after[o].y_m - h.step.config[o].y_m);
                moved > 0.01 && pred_err < 0.5 * moved
            })
            .count();
        assert!(
            together > 0,
            "seed {seed}: no push moved the pair together as predicted"
        );
        for h in &r.history {
            if h.box_id < 2 {
                assert_ne!(h.step.config[1 - h.box_id], h.before[1 - h.box_id]);
            }
        }
        // The pair's own filter learned from its members' pushes: the world's friction load
        // ratio is 260 / 150 where the executor's guess (one mass for both) is 1.
        let pair_pushes = r.history.iter().filter(|h| h.box_id < 2).count();
        let [learned] = r.pairs.as_slice() else {
            panic!("seed {seed}: {} pair filters", r.pairs.len());
        };
        eprintln!("seed {seed}: {pair_pushes} pair pushes, learned {learned:?}");
        assert_eq!(learned.boxes, [0, 1]);
        assert!(learned.pushes > 0 && learned.pushes <= pair_pushes);
        // Within half the guess's distance of the truth, in log (the c's are not asserted: the
        // bend limits' lock and the noise leave them poorly determined).
        let truth: f64 = 260.0 / 150.0;
        assert!(
            (learned.load_ratio / truth).ln().abs() < 0.5 * truth.ln(),
            "seed {seed}: load ratio {} (truth {truth})",
            learned.load_ratio
        );
    }
}

#[test]
fn without_the_hinge_the_same_world_does_worse() {
    // The executor that does not know the hinge predicts the partner to stay put: every push
    // of the pair is off its plan. It replans more (or fails) than the one that knows it.
    let (with, _) = run(1, true);
    let (without, _) = run(1, false);
    eprintln!(
        "with the hinge: {:?} after {} pushes, {} replans; without: {:?} after {} pushes, {} replans",
        with.reason, with.pushes, with.replans, without.reason, without.pushes, without.replans
    );
    assert!(with.success);
    assert!(!without.success || without.replans > with.replans);
}

/// A detector written here for the test: the relative centre of rotation of box 1 in box 0's
/// axes (paper III-C with two frames) between the latest observation and the earlier one whose
/// relative angle differs most, reported once that difference exceeds 0.06 rad (the first
/// pushes of the pair reveal it). It looks at pair (0, 1) only.
struct TwoFrameDetector {
    frames: Vec<(PlanarPose, PlanarPose)>,
    calls: usize,
    first_report: Option<usize>,
}

impl TwoFrameDetector {
    fn detect(&mut self, obs: &[PlanarPose]) -> Vec<([usize; 2], [f64; 2])> {
        self.calls += 1;
        let rel = |a: &PlanarPose, b: &PlanarPose| {
            let t = a.inverse_transform_point([b.x_m, b.y_m]);
            (t, b.theta_rad - a.theta_rad)
        };
        self.frames.push((obs[0], obs[1]));
        let (t1, p1) = rel(&obs[0], &obs[1]);
        let Some((t0, p0)) = self
            .frames
            .iter()
            .map(|(a, b)| rel(a, b))
            .max_by(|x, y| (x.1 - p1).abs().total_cmp(&(y.1 - p1).abs()))
        else {
            return Vec::new();
        };
        let d = p1 - p0;
        if d.abs() < 0.06 {
            return Vec::new();
        }
        // q1 o q0^-1: x -> R(d) (x - t0) + t1; its fixed point p: (I - R(d)) p = t1 - R(d) t0.
        let (s, c) = d.sin_cos();
        let r = [c * t0[0] - s * t0[1], s * t0[0] + c * t0[1]];
        let rhs = [t1[0] - r[0], t1[1] - r[1]];
        let (m00, m01, m10, m11) = (1.0 - c, s, -s, 1.0 - c);
        let det = m00 * m11 - m01 * m10;
        let p = [
            (m11 * rhs[0] - m01 * rhs[1]) / det,
            (-m10 * rhs[0] + m00 * rhs[1]) / det,
        ];
        self.first_report.get_or_insert(self.calls);
        vec![([0, 1], obs[0].transform_point(p))]
    }
}

#[test]
fn a_hinge_detected_during_the_run_is_planned_with_and_the_run_succeeds() {
    let task = task();
    let mut world = HingedWorld::new(3, 0.0003);
    // Without the long push: with it, this world's run meets one "no plan" (pushed toward the
    // goal, then planned again, and it succeeds), and that search's 100 000 iterations take
    // three minutes; this test is about the detection.
    let mut cfg = ExecConfig {
        max_pushes: 80,
        ..ExecConfig::default()
    };
    cfg.rrt.long_push_factor = 1.0;
    let mut det = TwoFrameDetector {
        frames: Vec::new(),
        calls: 0,
        first_report: None,
    };
    let mut messages = Vec::new();
    let r = Executor::builder(&task, &REACH)
        .config(&cfg)
        .detector(|obs| det.detect(obs))
        .build()
        .run(&mut world, |p| messages.push(p.message()));
    let adopted = messages
        .iter()
        .position(|m| m.contains("a hinge between boxes 0 and 1"));
    eprintln!(
        "{:?} after {} pushes, {} replans; detector first reported at call {:?} of {}; adopted at message {adopted:?}",
        r.reason, r.pushes, r.replans, det.first_report, det.calls
    );
    // One call per observation: the first and one after each push.
    assert_eq!(det.calls, r.pushes as usize + 1);
    let first = det
        .first_report
        .expect("the pair never rotated relative to each other");
    assert!(first > 1, "reported from the first frame alone");
    assert!(adopted.is_some(), "the reported hinge was not adopted");
    assert_eq!(r.reason, StopReason::Success, "{r:?}");
    // After adoption, pushes of a member predict the partner's motion.
    let k = first - 1;
    assert!(
        r.history[k..]
            .iter()
            .filter(|h| h.box_id < 2)
            .all(|h| h.step.config[1 - h.box_id] != h.before[1 - h.box_id])
    );
}

/// A short run: `max_pushes` pushes, plans of at most 2000 iterations.
fn short_run(max_pushes: u32) -> ExecConfig {
    ExecConfig {
        max_pushes,
        rrt: slp_planner::RrtConfig {
            max_iterations: 2000,
            ..slp_planner::RrtConfig::default()
        },
        ..ExecConfig::default()
    }
}

#[test]
fn garbage_from_the_detector_is_ignored() {
    // Out-of-range boxes, a box hinged to itself, a NaN anchor, an anchor that puts the boxes
    // in collision at no bend (far inside both): the run goes on as without hinges.
    let task = task();
    let cfg = short_run(3);
    let mut world = HingedWorld::new(4, 0.0);
    let mut calls = 0;
    let mut messages = Vec::new();
    let r = Executor::builder(&task, &REACH)
        .config(&cfg)
        .detector(|_| {
            calls += 1;
            vec![
                ([0, 7], [0.4, 0.1]),
                ([2, 2], [0.5, 0.0]),
                ([0, 1], [f64::NAN, 0.1]),
            ]
        })
        .build()
        .run(&mut world, |p| messages.push(p.message()));
    assert!(calls >= 1);
    assert!(!messages.iter().any(|m| m.contains("a hinge between")));
    // Without the hinge this task does not plan (see the test above): the exploratory pushes
    // use the budget or the plan fails.
    assert!(
        matches!(r.reason, StopReason::NoPlan { .. } | StopReason::PushBudget),
        "{:?}",
        r.reason
    );
    assert!(
        r.history
            .iter()
            .all(|h| h.box_id < 2 && h.step.config[2] == h.before[2])
    );
}

#[test]
fn a_hinge_the_observations_contradict_is_dropped_and_the_run_goes_on() {
    // The detector reports, once, a hinge between box 0 and the free box 2 (anchor midway):
    // the first push of either leaves the other behind, the anchor's images part, and the
    // executor drops the hinge instead of ending on an invalid start.
    let task = task();
    let cfg = short_run(6);
    let mut world = HingedWorld::new(5, 0.0);
    let (p0, p2) = (world.poses[0], world.poses[2]);
    let mid = [0.5 * (p0.x_m + p2.x_m), 0.5 * (p0.y_m + p2.y_m)];
    let mut calls = 0;
    let mut messages = Vec::new();
    let r = Executor::builder(&task, &REACH)
        .config(&cfg)
        .detector(|_| {
            calls += 1;
            if calls == 1 {
                vec![([0, 2], mid)]
            } else {
                vec![]
            }
        })
        .build()
        .run(&mut world, |p| messages.push(p.message()));
    // Adopted at the first observation (silently: no push has been made); the exploratory
    // pushes of box 1 drag box 0 along on the real hinge, box 2 stays.
    let dropped = messages
        .iter()
        .position(|m| m.contains("the hinge between boxes 0 and 2 is dropped"));
    // Then planned again, or (no plan: this task needs the real hinge) pushed toward the goal.
    let planned = messages
        .iter()
        .rposition(|m| m.starts_with("planned") || m.ends_with("toward the goal"));
    let pushed = messages
        .iter()
        .rposition(|m| m.starts_with("push ") && !m.contains("exploratory"));
    assert!(dropped.is_some(), "{messages:#?}");
    assert!(planned > dropped && pushed > planned, "{messages:#?}");
    assert!(r.pairs.is_empty(), "{:?}", r.pairs);
    let reason = format!("{:?}", r.reason);
    assert!(!reason.contains("anchor's images"), "{reason}");
    assert!(r.pushes >= 1, "{r:?}");
}
