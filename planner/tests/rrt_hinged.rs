//! The RRT with a known hinge against the independent check of `common/hinged_check.rs`: the
//! built-in `hinged-pair` geometry (plus a free third box) planned as one articulated object;
//! every plan re-simulated push by push with the pair model at many instants: the anchor's two
//! images coincide within 1 mm, the members never share an interior point (brute-force point
//! sampling), the other box keeps its clearance from both members, boxes not in the pair stay
//! bit for bit, the goal is reached. Also: no hinges gives exactly `plan`, and hinges that do not fit are errors.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

mod common;
#[path = "common/hinged_check.rs"]
mod hinged_check;
use common::three_boxes;
use hinged_check::{REACH, check_hinged_plan, models, problem, visc};

use slp_planner::executor::goal_on_hinges;
use slp_planner::hinged::{ANCHOR_TOLERANCE_M, BendRange, PairPush};
use slp_planner::problem::Hinge;
use slp_planner::rrt::plan_hinged;
use slp_planner::{HingedPair, Plan, PlanError, Problem, RrtConfig, plan};

#[test]
fn hinged_pair_plans_pass_the_independent_check() {
    let (problem, hinge) = problem();
    let models = models(&problem);
    let mut ok = 0;
    let seeds = 4;
    for seed in 1..=seeds {
        // Seeds that plan here do within 150 iterations; one that does not within 2000 does not
        // within 20 000 either (`iterations_to_a_plan_over_seeds`).
        let cfg = RrtConfig {
            seed,
            max_iterations: 2000,
            ..RrtConfig::default()
        };
        match plan_hinged(&problem, &[hinge], &models, &REACH, &cfg) {
            Ok(p) => {
                let gap = check_hinged_plan(&problem, &hinge, &p)
                    .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
                let pair_pushes = p.steps.iter().filter(|s| s.box_id < 2).count();
                eprintln!(
                    "seed {seed}: {} pushes ({pair_pushes} of the pair), {} nodes, {} model calls, anchor gap {:.2e} m",
                    p.steps.len(),
                    p.stats.nodes,
                    p.stats.propagations,
                    gap
                );
                assert!(pair_pushes > 0);
                ok += 1;
            }
            Err(e) => eprintln!("seed {seed}: {e}"),
        }
    }
    assert!(ok >= seeds - 1, "{ok} of {seeds} seeds planned");
}

#[test]
fn without_the_hinge_the_pair_moves_one_box_at_a_time() {
    // The unhinged planner never moves two boxes in one step: the hinge is what makes the
    // second box follow.
    let (problem, hinge) = problem();
    let models = models(&problem);
    let cfg = RrtConfig::default();
    let p = plan_hinged(&problem, &[hinge], &models, &REACH, &cfg).unwrap();
    let both = p
        .steps
        .iter()
        .zip(std::iter::once(&p.start).chain(p.steps.iter().map(|s| &s.config)))
        .filter(|(s, prev)| s.box_id < 2 && s.config[0] != prev[0] && s.config[1] != prev[1])
        .count();
    assert!(both > 0, "no step moved both members");
    if let Ok(q) = plan(&problem, &models, &REACH, &cfg) {
        let prevs = std::iter::once(&q.start).chain(q.steps.iter().map(|s| &s.config));
        for (s, prev) in q.steps.iter().zip(prevs) {
            let moved = (0..3).filter(|&i| s.config[i] != prev[i]).count();
            assert_eq!(moved, 1);
        }
    }
}

#[test]
fn no_hinges_is_plan_bit_for_bit() {
    let problem = three_boxes();
    let models = models(&problem);
    for seed in [1, 7] {
        let cfg = RrtConfig {
            seed,
            ..RrtConfig::default()
        };
        let a = plan(&problem, &models, &REACH, &cfg);
        let b = plan_hinged(&problem, &[], &models, &REACH, &cfg);
        assert_eq!(a, b);
    }
}

#[test]
fn hinges_that_do_not_fit_are_errors() {
    let (problem, hinge) = problem();
    let models = models(&problem);
    let cfg = RrtConfig::default();
    let run = |h: &[Hinge], p: &Problem| plan_hinged(p, h, &models, &REACH, &cfg);
    let bad = [
        Hinge {
            boxes: [0, 3],
            ..hinge
        },
        Hinge {
            boxes: [1, 1],
            ..hinge
        },
        Hinge {
            boxes: [0, 2],
            ..hinge
        },
    ];
    for h in bad {
        assert!(
            matches!(run(&[h], &problem), Err(PlanError::BadProblem { .. })),
            "{h:?}"
        );
    }
    let mut nan = hinge;
    nan.pair.anchor_in_boxes[1][0] = f64::NAN;
    assert!(matches!(
        run(&[nan], &problem),
        Err(PlanError::BadProblem { .. })
    ));
    // A box in two hinges (a chain) is refused for now.
    let mut p3 = problem.clone();
    p3.sizes[2] = p3.sizes[0];
    let second = Hinge {
        boxes: [1, 2],
        ..hinge
    };
    assert!(matches!(
        run(&[hinge, second], &p3),
        Err(PlanError::BadProblem { .. })
    ));
    // A goal the hinge cannot take: box 1 1 cm off.
    let mut far = problem.clone();
    far.goal[1].x_m += 0.01;
    assert!(matches!(
        run(&[hinge], &far),
        Err(PlanError::GoalInvalid { .. })
    ));
    // A start that does not respect the hinge (2 cm apart).
    let mut off = problem.clone();
    off.start[1].x_m += 0.02;
    assert!(matches!(
        run(&[hinge], &off),
        Err(PlanError::StartInvalid { .. })
    ));
}

/// A detected anchor is a few millimetres off the true one: the goal the true hinge reaches
/// leaves the modelled anchor's images apart at a bend other than the start's, and the planner
/// refuses it; moved onto the model (`goal_on_hinges`) it plans, and the plan's end is within
/// the tolerance of the true goals.
#[test]
fn a_goal_moved_onto_a_detected_hinge_is_planned() {
    let (mut problem, _) = problem();
    let s = problem.sizes[0];
    // As generated scenarios: faces 15 mm apart, the anchor 2 mm inside box 0.
    let truth = HingedPair::new([s, s], [[0.038, 0.0], [-0.057, 0.0]], [visc(s), visc(s)]).unwrap();
    problem.start[1] = truth.other_pose(0, &problem.start[0], 0.0);
    // The detector's anchor, 8 mm off along the link (the same world point at the start's bend).
    let pair = HingedPair::new([s, s], [[0.046, 0.0], [-0.049, 0.0]], [visc(s), visc(s)]).unwrap();
    let range = pair.bend_range(0.0, 0.002).unwrap();
    let bend = match range {
        BendRange::Free => 0.3,
        BendRange::Limited { hi_rad, .. } => (0.8 * hi_rad).min(0.3),
    };
    problem.goal[1] = truth.other_pose(0, &problem.goal[0], bend);
    let detected = Hinge {
        boxes: [0, 1],
        pair: pair.with_bend_limits(range),
    };
    assert!(
        detected
            .pair
            .anchor_gap_m(&[problem.start[0], problem.start[1]])
            < 1e-9
    );
    let gap = detected
        .pair
        .anchor_gap_m(&[problem.goal[0], problem.goal[1]]);
    assert!(
        gap > ANCHOR_TOLERANCE_M && gap < 0.005,
        "bend {bend}: gap {gap}"
    );
    let models = models(&problem);
    let cfg = RrtConfig::default();
    assert!(matches!(
        plan_hinged(&problem, &[detected], &models, &REACH, &cfg),
        Err(PlanError::GoalInvalid { .. })
    ));
    // Too large a gap for the allowance: left as it is.
    assert_eq!(
        goal_on_hinges(&problem.goal, &[detected], 0.5 * gap),
        problem.goal
    );
    let moved = goal_on_hinges(&problem.goal, &[detected], 0.005);
    assert!(detected.pair.anchor_gap_m(&[moved[0], moved[1]]) < 1e-9);
    for i in 0..2 {
        let d = (moved[i].x_m - problem.goal[i].x_m).hypot(moved[i].y_m - problem.goal[i].y_m);
        assert!((d - 0.5 * gap).abs() < 1e-9, "box {i}: moved {d}");
        assert_eq!(moved[i].theta_rad, problem.goal[i].theta_rad);
    }
    assert_eq!(moved[2], problem.goal[2]);
    let p2 = Problem {
        goal: moved,
        ..problem.clone()
    };
    let plan = plan_hinged(&p2, &[detected], &models, &REACH, &cfg).unwrap();
    let end = &plan.steps.last().unwrap().config;
    for i in 0..3 {
        assert!(
            problem
                .tolerance
                .reached(&end[i], &problem.goal[i], problem.sizes[i]),
            "box {i}: {:?} against {:?}",
            end[i],
            problem.goal[i]
        );
    }
}

/// The largest `|bend|` over a hinged plan, re-simulated at 20 instants per pair push.
fn max_abs_bend(hinge: &Hinge, plan: &Plan) -> f64 {
    let [a, b] = hinge.boxes;
    let mut prev = plan.start.clone();
    let mut worst: f64 = 0.0;
    for step in &plan.steps {
        if let Some(m) = hinge.boxes.iter().position(|&i| i == step.box_id) {
            let push = PairPush {
                start: [prev[a], prev[b]],
                pushed: m,
                edge: step.push.edge,
                offset_m: step.push.offset_m,
                motion: step.push.motion,
                duration_s: step.push.duration_s,
                pusher_radius_m: step.push.pusher_radius_m,
            };
            worst = worst.max((prev[b].theta_rad - prev[a].theta_rad).abs());
            for k in 1..=20 {
                let out = hinge
                    .pair
                    .simulate(&PairPush {
                        duration_s: push.duration_s * f64::from(k) / 20.0,
                        ..push
                    })
                    .unwrap();
                worst = worst.max(out.bend_rad.abs());
            }
        }
        prev.clone_from(&step.config);
    }
    worst
}

#[test]
fn a_plan_keeps_to_the_pairs_plan_bends() {
    // The goal needs no bend (both members at -0.3); the free plan bends the pair on the way.
    // With plan bends of +-0.05 rad (inside the limits) no pushed instant leaves them.
    let (problem, hinge) = problem();
    let models = models(&problem);
    let narrow = Hinge {
        pair: hinge.pair.with_plan_bends(-0.05, 0.05),
        ..hinge
    };
    assert_eq!(narrow.pair.plan_bends_rad, Some([-0.05, 0.05]));
    assert_eq!(narrow.pair.bend_limits_rad, hinge.pair.bend_limits_rad);
    let (mut planned, mut free_wider) = (0, false);
    for seed in 1..=3 {
        let cfg = RrtConfig {
            seed,
            ..RrtConfig::default()
        };
        let free = plan_hinged(&problem, &[hinge], &models, &REACH, &cfg)
            .map(|p| max_abs_bend(&hinge, &p));
        free_wider |= matches!(free, Ok(w) if w > 0.05 + 1e-5);
        match plan_hinged(&problem, &[narrow], &models, &REACH, &cfg) {
            Ok(p) => {
                let worst = max_abs_bend(&narrow, &p);
                eprintln!(
                    "seed {seed}: largest bend {worst:.4} rad with plan bends +-0.05, {free:?} without"
                );
                assert!(worst <= 0.05 + 1e-5, "seed {seed}: bend {worst}");
                check_hinged_plan(&problem, &narrow, &p)
                    .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
                planned += 1;
            }
            Err(e) => eprintln!("seed {seed}: {e}; without plan bends {free:?}"),
        }
    }
    assert!(planned >= 2, "{planned} of 3 seeds planned");
    // The check bites: without plan bends the same task bends the pair further.
    assert!(free_wider);
    // An empty intersection with the limits leaves the limits.
    let limits = hinge.pair.bend_limits_rad.unwrap();
    assert_eq!(
        hinge
            .pair
            .with_plan_bends(limits[1] + 0.1, limits[1] + 0.2)
            .plan_bends_rad,
        None
    );
}
