//! The RRT push planner against independent checks: random problems (proptest) whose plans
//! must pass `check_plan` and a brute-force point-sampling overlap test written here, seeded
//! determinism, success rates over fixed seeds, and the separating-axis test on hand cases.

mod common;
use common::{TABLE, three_boxes};

use proptest::prelude::*;
use slp_hal::PlanarPose;
use slp_planner::geometry::{Footprint, overlap, separation};
use slp_planner::{
    Annulus, BoxSize, Edge, PlanError, PlanningModel, Problem, RrtConfig, STOP_POLL_ITERATIONS,
    Tolerance, Viscous, check_plan, plan, plan_hinged_until,
};

const REACH: Annulus = Annulus {
    inner_m: 0.2,
    outer_m: 0.78,
};

fn fp(x: f64, y: f64, th: f64, l: f64, w: f64) -> Footprint {
    Footprint::new(PlanarPose::new(x, y, th), BoxSize::new(l, w))
}

/// Viscous models with `c` near the Coulomb-equivalent of each footprint.
fn models(p: &Problem) -> Vec<PlanningModel> {
    p.sizes
        .iter()
        .map(|s| {
            let c = 0.38 * s.length_m.hypot(s.width_m);
            PlanningModel::fixed(Viscous::new(200.0, 200.0 * c * c).expect("viscous"))
        })
        .collect()
}

/// Brute force: whether two footprints share an interior point, by sampling a grid over `a`
/// (shrunk by `eps` so touching does not count) and testing each point against `b` in its body
/// frame. Misses only overlaps thinner than the grid spacing.
fn brute_overlap(a: &Footprint, b: &Footprint, eps: f64) -> bool {
    let k = 60;
    let (hx, hy) = (0.5 * a.size.length_m - eps, 0.5 * a.size.width_m - eps);
    for i in 0..=k {
        for j in 0..=k {
            let bx = -hx + 2.0 * hx * f64::from(i) / f64::from(k);
            let by = -hy + 2.0 * hy * f64::from(j) / f64::from(k);
            let p = a.pose.transform_point([bx, by]);
            let q = b.pose.inverse_transform_point(p);
            if q[0].abs() < 0.5 * b.size.length_m - eps && q[1].abs() < 0.5 * b.size.width_m - eps {
                return true;
            }
        }
    }
    false
}

fn brute_on_table(f: &Footprint) -> bool {
    let [x0, x1, y0, y1] = TABLE.bounds();
    let (hx, hy) = (0.5 * f.size.length_m, 0.5 * f.size.width_m);
    [[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]
        .iter()
        .all(|c| {
            let p = f.pose.transform_point(*c);
            p[0] >= x0 - 1e-9 && p[0] <= x1 + 1e-9 && p[1] >= y0 - 1e-9 && p[1] <= y1 + 1e-9
        })
}

#[test]
fn sat_hand_cases() {
    let a = fp(0.0, 0.0, 0.0, 0.1, 0.1);
    // Touching faces: distance 0, no overlap at margin 0, overlap with any margin.
    let t = fp(0.1, 0.0, 0.0, 0.1, 0.1);
    assert!(!overlap(&a, &t, 0.0));
    assert!(overlap(&a, &t, 1e-6));
    assert!(separation(&a, &t).abs() < 1e-12);
    // Slightly apart / slightly in.
    assert!(!overlap(&a, &fp(0.1001, 0.0, 0.0, 0.1, 0.1), 0.0));
    assert!(overlap(&a, &fp(0.0999, 0.0, 0.0, 0.1, 0.1), 0.0));
    // Rotated 45 degrees, corner toward a's face: the corner reaches x = 0.1 - 0.05 sqrt 2.
    let r = std::f64::consts::FRAC_PI_4;
    let h = 0.05 * std::f64::consts::SQRT_2;
    let touching = fp(0.05 + h, 0.0, r, 0.1, 0.1);
    assert!(!overlap(&a, &touching, 0.0));
    assert!(separation(&a, &touching) < 1e-12);
    assert!(overlap(&a, &fp(0.05 + h - 1e-4, 0.0, r, 0.1, 0.1), 0.0));
    let apart = fp(0.05 + h + 0.003, 0.0, r, 0.1, 0.1);
    assert!((separation(&a, &apart) - 0.003).abs() < 1e-12);
    // Corner to corner along the diagonal: the axis gaps underestimate, the distance is exact.
    let diag = fp(0.1 + 0.01, 0.1 + 0.01, 0.0, 0.1, 0.1);
    assert!((separation(&a, &diag) - 0.01 * std::f64::consts::SQRT_2).abs() < 1e-12);
    assert!(!overlap(&a, &diag, 0.014));
    assert!(overlap(&a, &diag, 0.0142));
    // A rotated box whose corners all miss `a`'s axes yet crosses it (the 45 degree cross).
    let cross = fp(0.0, 0.0, r, 0.3, 0.01);
    assert!(overlap(&a, &cross, 0.0));
    // Contained, both ways, and a long thin bar across a square without containing a corner.
    let small = fp(0.01, -0.01, 0.4, 0.02, 0.03);
    assert!(overlap(&a, &small, 0.0) && overlap(&small, &a, 0.0));
    assert_eq!(separation(&a, &small), 0.0);
    let bar = fp(0.0, 0.0, 0.0, 0.5, 0.02);
    assert!(overlap(&a, &bar, 0.0));
}

#[test]
fn three_boxes_plans_for_most_seeds() {
    let p = three_boxes();
    let m = models(&p);
    let seeds = 40;
    let mut ok = 0;
    for seed in 0..seeds {
        let cfg = RrtConfig {
            seed,
            ..RrtConfig::default()
        };
        match plan(&p, &m, &REACH, &cfg) {
            Ok(pl) => {
                check_plan(&p, &pl).expect("valid plan");
                ok += 1;
            }
            Err(PlanError::NoPlan { .. }) => {}
            Err(e) => panic!("{e}"),
        }
    }
    assert!(ok * 100 >= 95 * seeds, "{ok} of {seeds}");
}

/// Random boxes 4-12 cm on the table, starts and goals apart (circumscribed circles 1 cm
/// apart, so they cannot overlap whatever the SAT says) and `edge_m` inside the table.
fn random_problem(n: usize, seed: u64, edge_m: f64) -> Problem {
    let mut rng = slp_hal::math::SplitMix64::new(seed);
    let mut u = |a: f64, b: f64| a + (b - a) * rng.next_f64();
    let sizes: Vec<BoxSize> = (0..n)
        .map(|_| BoxSize::new(u(0.04, 0.12), u(0.04, 0.12)))
        .collect();
    let [x0, x1, y0, y1] = TABLE.bounds();
    let place = |u: &mut dyn FnMut(f64, f64) -> f64| -> Vec<PlanarPose> {
        'again: loop {
            let mut poses: Vec<PlanarPose> = Vec::new();
            for s in &sizes {
                let r = 0.5 * s.length_m.hypot(s.width_m);
                let mut tries = 0;
                loop {
                    tries += 1;
                    if tries > 200 {
                        continue 'again;
                    }
                    let p = PlanarPose::new(
                        u(x0 + r + edge_m, x1 - r - edge_m),
                        u(y0 + r + edge_m, y1 - r - edge_m),
                        u(-3.2, 3.2),
                    );
                    let free = poses.iter().zip(&sizes).all(|(q, t)| {
                        let rq = 0.5 * t.length_m.hypot(t.width_m);
                        (p.x_m - q.x_m).hypot(p.y_m - q.y_m) > r + rq + 0.01
                    });
                    if free {
                        poses.push(p);
                        break;
                    }
                }
            }
            return poses;
        }
    };
    let start = place(&mut u);
    let goal = place(&mut u);
    Problem {
        sizes,
        start,
        goal,
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    }
}

/// The independent checks of every planned configuration and pusher path.
fn brute_check(p: &Problem, pl: &slp_planner::Plan) -> Result<(), String> {
    let n = p.sizes.len();
    let mut prev = &pl.start;
    for (k, step) in pl.steps.iter().enumerate() {
        let c = &step.config;
        for i in 0..n {
            let fi = Footprint::new(c[i], p.sizes[i]);
            if !brute_on_table(&fi) {
                return Err(format!("step {k}: box {i} off the table"));
            }
            for (j, (cj, sj)) in c.iter().zip(&p.sizes).enumerate().skip(i + 1) {
                if brute_overlap(&fi, &Footprint::new(*cj, *sj), 1e-6) {
                    return Err(format!("step {k}: boxes {i} and {j} overlap"));
                }
            }
            if i != step.box_id {
                // The pusher's path points (and the midpoints of its chords) stay out of box i.
                let pts = &step.pusher_path_m;
                let mids = pts
                    .windows(2)
                    .map(|w| [0.5 * (w[0][0] + w[1][0]), 0.5 * (w[0][1] + w[1][1])]);
                for q in pts.iter().copied().chain(mids) {
                    let b = prev[i].inverse_transform_point(q);
                    let dx = (b[0].abs() - 0.5 * p.sizes[i].length_m).max(0.0);
                    let dy = (b[1].abs() - 0.5 * p.sizes[i].width_m).max(0.0);
                    if dx.hypot(dy) < p.pusher_radius_m - 1e-9 {
                        return Err(format!("step {k}: pusher inside box {i}"));
                    }
                }
            }
        }
        prev = c;
    }
    Ok(())
}

fn random_models(p: &Problem, seed: u64) -> Vec<PlanningModel> {
    let mut rng = slp_hal::math::SplitMix64::new(seed ^ 0x00C0_FFEE);
    p.sizes
        .iter()
        .map(|s| {
            let c = (0.3 + 0.15 * rng.next_f64()) * s.length_m.hypot(s.width_m);
            PlanningModel::fixed(Viscous::new(200.0, 200.0 * c * c).expect("viscous"))
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Every plan found on a random problem is valid, by `check_plan` and by brute force, and
    /// the same seed gives the same plan.
    #[test]
    fn random_problems_give_valid_deterministic_plans(
        n in 1usize..=4,
        problem_seed in any::<u64>(),
        seed in any::<u64>(),
    ) {
        let p = random_problem(n, problem_seed, 0.0);
        let m = random_models(&p, problem_seed);
        let cfg = RrtConfig { seed, max_iterations: 3000, ..RrtConfig::default() };
        let a = plan(&p, &m, &REACH, &cfg);
        let b = plan(&p, &m, &REACH, &cfg);
        prop_assert_eq!(&a, &b);
        match a {
            Ok(pl) => {
                prop_assert!(check_plan(&p, &pl).is_ok(), "{:?}", check_plan(&p, &pl));
                prop_assert!(brute_check(&p, &pl).is_ok(), "{:?}", brute_check(&p, &pl));
                prop_assert!(pl.stats.nodes > pl.steps.len() as u64);
            }
            Err(PlanError::NoPlan { .. }) => {}
            Err(e) => prop_assert!(false, "unexpected error {}", e),
        }
    }
}

#[test]
fn random_problems_mostly_plan() {
    // Starts and goals 3 cm inside the table edge (the pusher needs room behind a box).
    let mut ok = 0;
    let total = 60;
    for k in 0..total {
        let p = random_problem(1 + (k as usize % 3), 1000 + k, 0.03);
        let m = random_models(&p, k);
        let cfg = RrtConfig {
            seed: k,
            ..RrtConfig::default()
        };
        if let Ok(pl) = plan(&p, &m, &REACH, &cfg) {
            check_plan(&p, &pl).expect("valid");
            brute_check(&p, &pl).expect("valid by brute force");
            ok += 1;
        }
    }
    eprintln!("random problems: {ok} of {total} planned");
    assert!(ok * 100 >= 90 * total, "{ok} of {total}");
}

#[test]
fn a_stop_predicate_ends_the_search_and_otherwise_changes_nothing() {
    let p = three_boxes();
    let m = models(&p);
    // Without the long push, whose plans of this problem take fewer iterations than the three
    // poll periods this test needs (46 on seed 1).
    let cfg = RrtConfig {
        long_push_factor: 1.0,
        ..RrtConfig::default()
    };
    let free = plan(&p, &m, &REACH, &cfg).expect("plan");
    assert!(
        free.stats.iterations > 3 * STOP_POLL_ITERATIONS,
        "{:?}",
        free.stats
    );
    // Asked but never true: the same plan, bit for bit, and asked once per poll period.
    let asked = std::cell::Cell::new(0_u64);
    let never = plan_hinged_until(&p, &[], &m, &REACH, &cfg, &|| {
        asked.set(asked.get() + 1);
        false
    })
    .expect("plan");
    assert_eq!(never, free);
    assert_eq!(
        asked.get(),
        free.stats.iterations.div_ceil(STOP_POLL_ITERATIONS)
    );
    // True from its third call on: the search ends there, with the iterations spent.
    asked.set(0);
    let stopped = plan_hinged_until(&p, &[], &m, &REACH, &cfg, &|| {
        asked.set(asked.get() + 1);
        asked.get() >= 3
    });
    assert_eq!(
        stopped,
        Err(PlanError::Stopped {
            iterations: 2 * STOP_POLL_ITERATIONS
        })
    );
    // Already requested: no iteration at all.
    assert_eq!(
        plan_hinged_until(&p, &[], &m, &REACH, &cfg, &|| true),
        Err(PlanError::Stopped { iterations: 0 })
    );
}

#[test]
fn same_seed_same_plan_other_seed_other_plan() {
    let p = three_boxes();
    let m = models(&p);
    let cfg = RrtConfig::default();
    let a = plan(&p, &m, &REACH, &cfg).expect("plan");
    let b = plan(&p, &m, &REACH, &cfg).expect("plan");
    assert_eq!(a, b);
    let c = plan(&p, &m, &REACH, &RrtConfig { seed: 99, ..cfg }).expect("plan");
    assert_ne!(a, c);
}

#[test]
fn primitives_take_a_long_push_then_the_papers_and_shorter_ones() {
    let cfg = RrtConfig::default();
    let (d, n) = cfg.durations_s();
    assert_eq!(&d[..n], &[4.0, 2.0, 0.5, 0.125]);
    // Without the long push: the paper's duration and the shorter ones, as before it existed;
    // a stored configuration without the field is read that way.
    let short = RrtConfig {
        long_push_factor: 1.0,
        ..cfg
    };
    let (d, n) = short.durations_s();
    assert_eq!(&d[..n], &[2.0, 0.5, 0.125]);
    let mut stored = serde_json::to_value(cfg).expect("json");
    stored
        .as_object_mut()
        .expect("an object")
        .remove("long_push_factor");
    let read: RrtConfig = serde_json::from_value(stored).expect("a config");
    assert_eq!(read, short);
    // At most four durations in all.
    let many = RrtConfig {
        duration_levels: 9,
        ..cfg
    };
    assert_eq!(many.durations_s().1, 4);
    // The plans use it: some step of a three-box plan travels the long push's 8 cm.
    let p = three_boxes();
    let plan = plan(&p, &models(&p), &REACH, &cfg).expect("a plan");
    let longest = plan
        .steps
        .iter()
        .map(|s| s.push.pusher_travel_m())
        .fold(0.0, f64::max);
    assert!((longest - 0.08).abs() < 1e-9, "longest push {longest} m");
    let bad = RrtConfig {
        long_push_factor: -1.0,
        ..cfg
    };
    let e =
        plan_hinged_until(&p, &[], &models(&p), &REACH, &bad, &|| false).expect_err("a bad config");
    assert!(e.to_string().contains("long push factor"), "{e}");
}

/// Two boxes seen touching (face to face, their footprints crossed by 4 mm as a camera sees
/// touching boxes) with goals apart: planned from contact, never closer.
#[test]
fn touching_boxes_at_the_start_are_planned_apart() {
    let size = BoxSize::new(0.08, 0.05);
    let p = Problem {
        sizes: vec![size, size],
        start: vec![
            PlanarPose::new(0.45, -0.023, 0.0),
            PlanarPose::new(0.45, 0.023, 0.0),
        ],
        goal: vec![
            PlanarPose::new(0.40, -0.15, 0.3),
            PlanarPose::new(0.50, 0.15, -0.2),
        ],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    };
    let [a, b] = [0, 1].map(|i| Footprint::new(p.start[i], size));
    assert!(overlap(&a, &b, 0.0), "the start overlaps");
    assert!(slp_planner::start_overlap_allowance_m(size, size) > 0.004);
    let m = models(&p);
    for seed in 0..4 {
        let cfg = RrtConfig {
            seed,
            ..RrtConfig::default()
        };
        let pl = plan(&p, &m, &REACH, &cfg).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        // check_plan holds a pair that overlapped at the start to never overlap more.
        check_plan(&p, &pl).expect("valid plan");
    }
}

/// A box left with its centre just past the table area's edge (a push that ran long) is
/// planned back; one far beyond it is refused.
#[test]
fn a_box_just_past_the_tables_edge_is_planned_back() {
    let size = BoxSize::new(0.07, 0.05);
    let [_, x1, _, _] = TABLE.bounds();
    let mut p = Problem {
        sizes: vec![size],
        start: vec![PlanarPose::new(x1 + 0.006, 0.1, 0.2)],
        goal: vec![PlanarPose::new(0.5, 0.0, 0.0)],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    };
    assert!(slp_planner::start_off_table_allowance_m(size) > 0.006);
    let m = models(&p);
    let pl = plan(&p, &m, &REACH, &RrtConfig::default()).expect("planned back");
    check_plan(&p, &pl).expect("valid plan");
    p.start[0].x_m = x1 + 0.1;
    let e = plan(&p, &m, &REACH, &RrtConfig::default()).expect_err("far off the table");
    assert!(e.to_string().contains("box 0 at"), "{e}");
    assert!(e.to_string().contains("is off the table"), "{e}");
}

/// With a least push depth, a long narrow box is pushed only on its short faces (pushed on
/// its long faces it would tip), and still reaches a goal that needs it moved sideways and
/// turned.
#[test]
fn a_least_push_depth_keeps_the_plan_off_a_narrow_boxs_long_faces() {
    let size = BoxSize::new(0.098, 0.042);
    let p = Problem {
        sizes: vec![size],
        start: vec![PlanarPose::new(0.40, -0.10, 0.0)],
        goal: vec![PlanarPose::new(0.52, -0.06, 0.4)],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    };
    let m = models(&p);
    let cfg = RrtConfig {
        min_push_depth_m: 0.05,
        ..RrtConfig::default()
    };
    let pl = plan(&p, &m, &REACH, &cfg).expect("a plan on the short faces");
    check_plan(&p, &pl).expect("valid plan");
    for (k, s) in pl.steps.iter().enumerate() {
        assert!(
            matches!(s.push.edge, Edge::PosX | Edge::NegX),
            "step {k} pushes {:?}",
            s.push.edge
        );
    }
    // Without it the planner uses the long faces too (so the check above can fail).
    let free = plan(&p, &m, &REACH, &RrtConfig::default()).expect("a plan");
    assert!(
        free.steps
            .iter()
            .any(|s| matches!(s.push.edge, Edge::PosY | Edge::NegY))
    );
    let bad = RrtConfig {
        min_push_depth_m: -1.0,
        ..cfg
    };
    let e = plan(&p, &m, &REACH, &bad).expect_err("a negative depth");
    assert!(e.to_string().contains("min_push_depth_m"), "{e}");
}

#[test]
fn bad_problems_are_errors() {
    let p = three_boxes();
    let m = models(&p);
    let cfg = RrtConfig::default();
    let mut q = p.clone();
    q.goal.pop();
    assert!(matches!(
        plan(&q, &m, &REACH, &cfg),
        Err(PlanError::Lengths { .. })
    ));
    let mut q = p.clone();
    // Boxes on top of each other are not touching boxes but a wrong observation.
    q.start[1] = q.start[0];
    let e = plan(&q, &m, &REACH, &cfg).expect_err("coincident boxes");
    assert!(matches!(e, PlanError::StartInvalid { .. }), "{e}");
    assert!(e.to_string().contains("boxes 0 and 1 overlap by"), "{e}");
    let mut q = p.clone();
    q.goal[2].x_m = 0.9;
    assert!(matches!(
        plan(&q, &m, &REACH, &cfg),
        Err(PlanError::GoalInvalid { .. })
    ));
    let mut q = p.clone();
    q.start[0].theta_rad = f64::NAN;
    assert!(matches!(
        plan(&q, &m, &REACH, &cfg),
        Err(PlanError::BadProblem { .. })
    ));
    let bad = RrtConfig {
        goal_bias: 2.0,
        ..cfg
    };
    assert!(matches!(
        plan(&p, &m, &REACH, &bad),
        Err(PlanError::BadConfig { .. })
    ));
    // Out of reach: nothing can be pushed.
    let none = Annulus {
        inner_m: 5.0,
        outer_m: 6.0,
    };
    assert!(matches!(
        plan(
            &p,
            &m,
            &none,
            &RrtConfig {
                max_iterations: 200,
                ..cfg
            }
        ),
        Err(PlanError::NoPlan { .. })
    ));
    // Already there: an empty plan.
    let mut q = p.clone();
    q.start = q.goal.clone();
    assert!(plan(&q, &m, &REACH, &cfg).expect("plan").steps.is_empty());
}
