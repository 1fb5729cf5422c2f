//! The executor against two kinds of worlds: a scripted one written here (pre-written or
//! as-planned observations, faults, refusals, vanishing boxes) and one whose physics is the
//! Coulomb reference with camera noise (`common/coulomb_world.rs`), where the run must reach the
//! goals and learn `c`.

mod common;
#[path = "common/coulomb_world.rs"]
mod coulomb_world;
use common::{TABLE, three_boxes};
use coulomb_world::coulomb_world;

use std::collections::VecDeque;

use slp_hal::PlanarPose;
use slp_planner::{
    Annulus, BoxSize, ExecConfig, Executor, PlanStep, Problem, PushFeedback, StopReason, Tolerance,
    World, WorldError,
};

const REACH: Annulus = Annulus {
    inner_m: 0.2,
    outer_m: 0.78,
};

/// What the scripted world's next observation is.
#[derive(Debug, Clone)]
enum Obs {
    /// The configuration the last push's step predicted.
    AsPlanned,
    /// As planned, with box `id` shifted.
    Shifted { id: usize, dx: f64, dy: f64 },
    /// Exactly this.
    Fixed(Vec<Option<PlanarPose>>),
}

/// What the scripted world's next push does.
#[derive(Debug, Clone)]
enum Act {
    Ok,
    Refuse,
    Fault,
    Stop,
}

struct Scripted {
    first: Option<Vec<Option<PlanarPose>>>,
    obs: VecDeque<Obs>,
    acts: VecDeque<Act>,
    last: Vec<PlanarPose>,
    pushes: usize,
    refused: usize,
}

impl Scripted {
    fn new(start: &[PlanarPose], obs: Vec<Obs>, acts: Vec<Act>) -> Self {
        Self {
            first: Some(start.iter().copied().map(Some).collect()),
            obs: obs.into(),
            acts: acts.into(),
            last: start.to_vec(),
            pushes: 0,
            refused: 0,
        }
    }
}

impl World for Scripted {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        if let Some(f) = self.first.take() {
            return Ok(f);
        }
        Ok(match self.obs.pop_front().unwrap_or(Obs::AsPlanned) {
            Obs::AsPlanned => self.last.iter().copied().map(Some).collect(),
            Obs::Shifted { id, dx, dy } => {
                self.last[id].x_m += dx;
                self.last[id].y_m += dy;
                self.last.iter().copied().map(Some).collect()
            }
            Obs::Fixed(v) => v,
        })
    }

    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError> {
        match self.acts.pop_front().unwrap_or(Act::Ok) {
            Act::Ok => {
                self.pushes += 1;
                self.last.clone_from(&step.config);
                Ok(PushFeedback::default())
            }
            Act::Refuse => {
                self.refused += 1;
                Err(WorldError::Refused("joint limit".into()))
            }
            Act::Fault => Err(WorldError::Fault("CAN bus off".into())),
            Act::Stop => Err(WorldError::Stopped("operator".into())),
        }
    }
}

fn run(world: &mut dyn World, cfg: &ExecConfig) -> slp_planner::ExecReport {
    let task = three_boxes();
    let mut calls = 0;
    let report = Executor::builder(&task, &REACH)
        .config(cfg)
        .build()
        .run(world, |_p| calls += 1);
    assert!(calls > 0 || report.pushes == 0);
    report
}

#[test]
fn as_planned_world_succeeds_without_replanning() {
    let task = three_boxes();
    let mut w = Scripted::new(&task.start, vec![], vec![]);
    let r = run(&mut w, &ExecConfig::default());
    assert_eq!(r.reason, StopReason::Success, "{r:?}");
    assert!(r.success);
    assert_eq!(r.replans, 0);
    assert_eq!(r.plans.len(), 1);
    assert!(r.pushes as usize <= r.plans[0].steps.len());
    assert_eq!(r.pushes as usize, w.pushes);
    assert_eq!(r.history.len(), w.pushes);
    for b in &r.boxes {
        assert!(b.final_error_m <= task.tolerance.position_m);
        assert!(b.final_error_rad <= task.tolerance.angle_rad);
        assert_eq!(b.learning.len() as u32, b.pushes);
    }
    // Each push was computed from the pose observed before it.
    for h in &r.history {
        assert_eq!(h.step.push.start, h.before[h.box_id]);
        assert!(!h.replanned);
    }
}

#[test]
fn drift_beyond_the_threshold_replans_once() {
    let task = three_boxes();
    // After the second push, box 1 is 3 cm away from where the plan put it.
    let obs = vec![
        Obs::AsPlanned,
        Obs::Shifted {
            id: 1,
            dx: 0.0,
            dy: 0.03,
        },
    ];
    let mut w = Scripted::new(&task.start, obs, vec![]);
    let r = run(&mut w, &ExecConfig::default());
    assert_eq!(r.reason, StopReason::Success, "{:?}", r.reason);
    assert_eq!(r.replans, 1);
    assert_eq!(r.plans.len(), 2);
    assert!(!r.history[0].replanned && r.history[1].replanned);
    // The second plan starts at the drifted observation.
    assert_eq!(r.plans[1].start, r.history[1].after);
    // A drift within the threshold does not replan.
    let obs = vec![Obs::Shifted {
        id: 0,
        dx: 0.004,
        dy: 0.0,
    }];
    let mut w = Scripted::new(&task.start, obs, vec![]);
    let r = run(&mut w, &ExecConfig::default());
    assert!(r.success, "{:?}", r.reason);
    assert_eq!(r.replans, 0);
}

#[test]
fn a_vanished_box_stops_the_run_after_three_looks() {
    let task = three_boxes();
    let mut lost: Vec<Option<PlanarPose>> = task.start.iter().copied().map(Some).collect();
    lost[2] = None;
    let gone = Obs::Fixed(lost.clone());
    let mut w = Scripted::new(
        &task.start,
        vec![
            Obs::AsPlanned,
            Obs::AsPlanned,
            gone.clone(),
            gone.clone(),
            gone.clone(),
        ],
        vec![],
    );
    let r = run(&mut w, &ExecConfig::default());
    assert_eq!(r.reason, StopReason::LostBox { id: 2 });
    assert_eq!(r.pushes, 3);
    assert!(!r.success);
    assert!(w.obs.is_empty(), "it must have looked three times");
    // Not seen at the first observation either (the first look and two more).
    let mut w = Scripted::new(&task.start, vec![gone.clone(), gone.clone()], vec![]);
    w.first = Some(lost);
    let r = run(&mut w, &ExecConfig::default());
    assert_eq!(r.reason, StopReason::LostBox { id: 2 });
    assert!(r.first_observation.is_empty() && r.pushes == 0);
}

#[test]
fn a_box_missing_for_two_looks_is_looked_for_again_and_the_run_goes_on() {
    // A hand over the table, a dropped frame: the third look sees every box.
    let task = three_boxes();
    let mut lost: Vec<Option<PlanarPose>> = task.start.iter().copied().map(Some).collect();
    lost[1] = None;
    let gone = Obs::Fixed(lost);
    let mut w = Scripted::new(
        &task.start,
        vec![Obs::AsPlanned, gone.clone(), gone],
        vec![],
    );
    let r = run(&mut w, &ExecConfig::default());
    assert_eq!(r.reason, StopReason::Success, "{:?}", r.reason);
    assert_eq!(
        r.replans, 0,
        "the observation after the retry is as planned"
    );
}

/// A world whose observations fail (the camera answered nothing) on given calls.
struct Blind {
    inner: Scripted,
    calls: u32,
    fail_on: Vec<u32>,
}

impl World for Blind {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        self.calls += 1;
        if self.fail_on.contains(&self.calls) {
            return Err(WorldError::Refused("no frame within 2 s".into()));
        }
        self.inner.observe()
    }

    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError> {
        self.inner.push(step)
    }
}

#[test]
fn an_observation_the_world_could_not_make_is_retried_then_gives_up() {
    let task = three_boxes();
    let mut w = Blind {
        inner: Scripted::new(&task.start, vec![], vec![]),
        calls: 0,
        fail_on: vec![1, 3, 4],
    };
    let r = run(&mut w, &ExecConfig::default());
    assert_eq!(r.reason, StopReason::Success, "{:?}", r.reason);
    let mut w = Blind {
        inner: Scripted::new(&task.start, vec![], vec![]),
        calls: 0,
        fail_on: vec![3, 4, 5],
    };
    let r = run(&mut w, &ExecConfig::default());
    match &r.reason {
        StopReason::Fault { message } => {
            assert!(
                message.contains("after 3 looks") && message.contains("no frame"),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(r.pushes, 2);
}

#[test]
fn faults_and_stops_end_the_run() {
    let task = three_boxes();
    let mut w = Scripted::new(&task.start, vec![], vec![Act::Ok, Act::Fault]);
    let r = run(&mut w, &ExecConfig::default());
    assert_eq!(
        r.reason,
        StopReason::Fault {
            message: "CAN bus off".into()
        }
    );
    assert_eq!(r.pushes, 1);
    let mut w = Scripted::new(&task.start, vec![], vec![Act::Stop]);
    let r = run(&mut w, &ExecConfig::default());
    assert!(matches!(r.reason, StopReason::Stopped { .. }));
    assert_eq!(r.pushes, 0);
}

/// A world that asks to stop as soon as the planner polls it: the run must end before its
/// first push, as stopped, not planned out.
struct StopWhilePlanning {
    start: Vec<Option<PlanarPose>>,
    polled: std::cell::Cell<u32>,
    pushes: usize,
}

impl World for StopWhilePlanning {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        Ok(self.start.clone())
    }

    fn push(&mut self, _step: &PlanStep) -> Result<PushFeedback, WorldError> {
        self.pushes += 1;
        Ok(PushFeedback::default())
    }

    fn stop_requested(&self) -> bool {
        self.polled.set(self.polled.get() + 1);
        true
    }
}

#[test]
fn a_stop_requested_while_planning_ends_the_run_before_a_push() {
    let task = three_boxes();
    let mut w = StopWhilePlanning {
        start: task.start.iter().copied().map(Some).collect(),
        polled: std::cell::Cell::new(0),
        pushes: 0,
    };
    let r = run(&mut w, &ExecConfig::default());
    match &r.reason {
        StopReason::Stopped { message } => {
            assert!(message.contains("while planning"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(r.pushes, 0);
    assert_eq!(w.pushes, 0);
    assert!(r.plans.is_empty());
    assert_eq!(
        w.polled.get(),
        1,
        "one plan attempt, stopped at its first poll"
    );
}

#[test]
fn refused_pushes_are_replanned_then_given_up() {
    let task = three_boxes();
    let mut w = Scripted::new(&task.start, vec![], vec![Act::Refuse, Act::Ok, Act::Refuse]);
    let r = run(&mut w, &ExecConfig::default());
    assert!(r.success, "{:?}", r.reason);
    assert_eq!(w.refused, 2);
    assert!(r.replans >= 2);
    // The refused primitive is not tried again right away.
    assert_ne!(
        r.plans[0].steps[0].pusher_path_m[0],
        r.plans[1].steps[0].pusher_path_m[0]
    );
    let cfg = ExecConfig {
        max_refused: 3,
        ..ExecConfig::default()
    };
    let mut w = Scripted::new(&task.start, vec![], vec![Act::Refuse; 10]);
    let r = run(&mut w, &cfg);
    assert!(
        matches!(r.reason, StopReason::NoPlan { .. }),
        "{:?}",
        r.reason
    );
    assert_eq!(w.refused, 4);
    assert_eq!(r.pushes, 0);
}

/// The operations table's bad trajectory: with the default settings the executor replans
/// after each of 5 refused pushes and the sixth ends the run.
#[test]
fn by_default_five_refused_pushes_are_replanned_and_the_sixth_ends_the_run() {
    let task = three_boxes();
    let mut w = Scripted::new(&task.start, vec![], vec![Act::Refuse; 10]);
    let r = run(&mut w, &ExecConfig::default());
    match &r.reason {
        StopReason::NoPlan { message } => {
            assert!(message.contains("the arm refused 6 pushes"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(w.refused, 6);
    assert_eq!(r.pushes, 0);
    assert!(r.replans >= 5, "{}", r.replans);
}

#[test]
fn a_run_without_a_plan_reports_its_planning_case_which_plans_the_same_again() {
    let task = three_boxes();
    // Three iterations per attempt: the tree cannot reach three goals 10 to 30 cm away.
    // (Without pushes toward the goal instead, which the next test holds.)
    let mut cfg = ExecConfig {
        toward_goal_without_plan: false,
        ..ExecConfig::default()
    };
    cfg.rrt.max_iterations = 3;
    let mut w = Scripted::new(&task.start, vec![], vec![]);
    let r = run(&mut w, &cfg);
    let StopReason::NoPlan { message } = &r.reason else {
        panic!("{:?}", r.reason);
    };
    assert!(message.contains("no plan within"), "{message}");
    let case = r.failed_planning.as_deref().expect("the case is reported");
    assert_eq!(case.problem.start, task.start);
    assert_eq!(case.problem.goal, task.goal);
    assert_eq!(case.models.len(), 3);
    assert!(case.hinges.is_empty() && case.refused_paths_m.is_empty());
    assert_eq!(case.rrt.max_iterations, 3);
    // Through JSON (as a report carries it) and planned again: the same failure, counters and
    // all. With the default budget the same problem plans.
    let text = serde_json::to_string(&r).expect("json");
    let back: serde_json::Value = serde_json::from_str(&text).expect("json");
    let again: slp_planner::PlanningCase =
        serde_json::from_value(back["failed_planning"].clone()).expect("a case");
    assert_eq!(&again, case);
    let e = again.replan(&REACH, None, &|| false).expect_err("no plan");
    assert_eq!(&e.to_string(), message);
    let mut roomy = again.clone();
    roomy.rrt.max_iterations = ExecConfig::default().rrt.max_iterations;
    let plan = roomy.replan(&REACH, None, &|| false).expect("a plan");
    assert!(!plan.steps.is_empty());
    // A run that found its plans reports none.
    let mut w = Scripted::new(&task.start, vec![], vec![]);
    let r = run(&mut w, &ExecConfig::default());
    assert!(r.success && r.failed_planning.is_none());
    assert!(
        !serde_json::to_string(&r)
            .expect("json")
            .contains("failed_planning")
    );
}

#[test]
fn without_a_plan_the_run_pushes_toward_the_goal_while_that_gets_closer() {
    // One box 25 cm from its goal and one iteration per planning attempt: no tree reaches the
    // goal region from the start (a push moves the box at most 8 cm).
    let task = Problem {
        sizes: vec![BoxSize::new(0.08, 0.06)],
        start: vec![PlanarPose::new(0.40, -0.10, 0.0)],
        goal: vec![PlanarPose::new(0.42, 0.15, 0.2)],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    };
    let mut cfg = ExecConfig::default();
    cfg.rrt.max_iterations = 1;
    let off = ExecConfig {
        toward_goal_without_plan: false,
        ..cfg
    };
    let mut w = Scripted::new(&task.start, vec![], vec![]);
    let r = Executor::builder(&task, &REACH)
        .config(&off)
        .build()
        .run(&mut w, |_p| {});
    assert!(
        matches!(r.reason, StopReason::NoPlan { .. }),
        "{:?}",
        r.reason
    );
    assert_eq!(r.pushes, 0);
    // With the fallback the same run gets there, each push toward the goal bringing the box
    // closer in the planner's metric (the world moves it as predicted).
    let mut w = Scripted::new(&task.start, vec![], vec![]);
    let mut messages = Vec::new();
    let r = Executor::builder(&task, &REACH)
        .config(&cfg)
        .build()
        .run(&mut w, |p| {
            messages.push(p.message());
        });
    assert_eq!(r.reason, StopReason::Success, "{:?}", r.reason);
    assert!(r.failed_planning.is_none());
    assert!(r.pushes >= 3, "{} pushes", r.pushes);
    let weight = cfg.rrt.angle_weight_m_per_rad;
    let metric = |p: &PlanarPose| {
        let g = &task.goal[0];
        (p.x_m - g.x_m)
            .hypot(p.y_m - g.y_m)
            .hypot(weight * (p.theta_rad - g.theta_rad))
    };
    for h in &r.history {
        assert!(metric(&h.after[0]) < metric(&h.before[0]), "{h:?}");
    }
    assert!(
        messages.iter().any(|m| m.contains("toward the goal")),
        "{messages:?}"
    );
}

#[test]
fn bad_observations_are_stop_reasons_not_panics() {
    let task = three_boxes();
    let mut nan: Vec<Option<PlanarPose>> = task.start.iter().copied().map(Some).collect();
    nan[1] = Some(PlanarPose::new(f64::NAN, 0.0, 0.0));
    let mut short = nan.clone();
    short.pop();
    let mut far = task.start.clone();
    far[0].x_m = 1e300;
    let far: Vec<_> = far.into_iter().map(Some).collect();
    let mut overlapping: Vec<Option<PlanarPose>> = task.start.iter().copied().map(Some).collect();
    overlapping[1] = overlapping[0];
    for (first, want) in [
        (nan, "fault"),
        (short, "fault"),
        (far, "no_plan"),
        (overlapping, "no_plan"),
    ] {
        let mut w = Scripted::new(&task.start, vec![], vec![]);
        w.first = Some(first);
        let r = run(&mut w, &ExecConfig::default());
        let tag = serde_json::to_value(&r.reason).expect("json")["reason"].clone();
        assert_eq!(tag, want, "{:?}", r.reason);
        assert_eq!(r.pushes, 0);
    }
    // A NaN after a push, and a bogus force.
    let mut nan: Vec<Option<PlanarPose>> = task.start.iter().copied().map(Some).collect();
    nan[0] = Some(PlanarPose::new(0.4, f64::INFINITY, 0.0));
    let mut w = Scripted::new(&task.start, vec![Obs::Fixed(nan)], vec![]);
    let r = run(&mut w, &ExecConfig::default());
    assert!(matches!(r.reason, StopReason::Fault { .. }));
    assert_eq!(r.pushes, 1);
}

#[test]
fn the_push_budget_is_respected() {
    let task = three_boxes();
    let mut w = Scripted::new(&task.start, vec![], vec![]);
    let cfg = ExecConfig {
        max_pushes: 3,
        ..ExecConfig::default()
    };
    let r = run(&mut w, &cfg);
    assert_eq!(r.reason, StopReason::PushBudget);
    assert_eq!(r.pushes, 3);
    assert_eq!(w.pushes, 3);
}

#[test]
fn coulomb_world_reaches_the_goals_and_learns_c() {
    let task = three_boxes();
    let seeds = 12u64;
    let mut ok = 0;
    let mut c_errors = Vec::new();
    for seed in 0..seeds {
        let mut w = coulomb_world(seed, seed % 2 == 0);
        let cfg = ExecConfig {
            rrt: slp_planner::RrtConfig {
                seed,
                ..Default::default()
            },
            ..ExecConfig::default()
        };
        let r = Executor::builder(&task, &REACH)
            .config(&cfg)
            .build()
            .run(&mut w, |_| {});
        let worst = r
            .boxes
            .iter()
            .map(|b| (b.final_error_m * 1e3, b.final_error_rad.to_degrees()))
            .fold((0.0_f64, 0.0_f64), |a, e| (a.0.max(e.0), a.1.max(e.1)));
        eprintln!(
            "seed {seed}: {:?}, {} pushes, {} replans, worst error {:.1} mm {:.1} deg",
            r.reason, r.pushes, r.replans, worst.0, worst.1
        );
        if r.success {
            ok += 1;
            // The truth agrees: every box within the tolerance (the camera noise aside).
            for (i, p) in w.truth.iter().enumerate() {
                let (e, a) = slp_planner::pose_error(p, &task.goal[i], task.sizes[i]);
                assert!(
                    e < task.tolerance.position_m + 0.004 && a < task.tolerance.angle_rad + 0.03
                );
            }
        }
        for (b, phys) in r.boxes.iter().zip(&w.physics) {
            if b.learning.len() >= 3 {
                let size = task.sizes[b.id];
                let c_eq = phys
                    .patch(size.length_m, size.width_m)
                    .expect("patch")
                    .equivalent_c_m();
                c_errors.push((b.c_m - c_eq).abs() / c_eq);
            }
        }
    }
    c_errors.sort_by(f64::total_cmp);
    let worst_c = c_errors.last().copied().unwrap_or(0.0);
    eprintln!(
        "{ok} of {seeds} reached the goals; c within {:.1} % (median {:.1} %) of the Coulomb-equivalent over {} boxes",
        worst_c * 100.0,
        c_errors.get(c_errors.len() / 2).copied().unwrap_or(0.0) * 100.0,
        c_errors.len()
    );
    assert!(ok * 100 >= 75 * seeds, "{ok} of {seeds}");
    assert!(!c_errors.is_empty());
    assert!(worst_c < 0.15, "c off by {:.1} %", worst_c * 100.0);
}

#[test]
fn same_world_seed_same_report() {
    let task = three_boxes();
    let cfg = ExecConfig::default();
    let a = Executor::builder(&task, &REACH)
        .config(&cfg)
        .build()
        .run(&mut coulomb_world(5, true), |_| {});
    let b = Executor::builder(&task, &REACH)
        .config(&cfg)
        .build()
        .run(&mut coulomb_world(5, true), |_| {});
    assert_eq!(a, b);
    assert!(a.pushes > 0);
    // The report serialises with the reason as a tag.
    let json = serde_json::to_value(&a).expect("json");
    assert!(json["reason"]["reason"].is_string());
}

/// The executor with the friction estimator: it plans with the viscous model each box's
/// `LearnedFriction` fit is equivalent to and learns along the commanded pusher paths. The
/// Coulomb world's pushes are the planned primitives (no pusher friction), so this checks the
/// plumbing and that the learned model keeps the mission on course, not the pusher friction.
#[test]
fn coulomb_world_reaches_the_goals_with_the_friction_estimator() {
    let task = three_boxes();
    let seeds = 3u64;
    let mut ok = 0;
    for seed in 0..seeds {
        let mut w = coulomb_world(seed, false);
        let cfg = ExecConfig {
            rrt: slp_planner::RrtConfig {
                seed,
                ..Default::default()
            },
            estimator: slp_planner::EstimatorKind::Friction,
            ..ExecConfig::default()
        };
        let r = Executor::builder(&task, &REACH)
            .config(&cfg)
            .model::<slp_planner::LearnedFriction>()
            .build()
            .run(&mut w, |_| {});
        eprintln!(
            "seed {seed}: {:?}, {} pushes, {} replans",
            r.reason, r.pushes, r.replans
        );
        if r.success {
            ok += 1;
            for (i, p) in w.truth.iter().enumerate() {
                let (e, a) = slp_planner::pose_error(p, &task.goal[i], task.sizes[i]);
                assert!(
                    e < task.tolerance.position_m + 0.004 && a < task.tolerance.angle_rad + 0.03
                );
            }
        }
    }
    assert!(ok + 1 >= seeds, "{ok} of {seeds}");
}

/// An arm that can only push along world y (its reach refuses any pusher path that runs more
/// along x than along y).
struct SidewaysOnly;

impl slp_planner::Reach for SidewaysOnly {
    fn reachable(&self, path_m: &[[f64; 2]]) -> bool {
        match (path_m.first(), path_m.last()) {
            (Some(a), Some(z)) => {
                REACH.reachable(path_m) && (z[0] - a[0]).abs() <= (z[1] - a[1]).abs()
            }
            _ => false,
        }
    }
}

/// The tipping guard keeps a narrow box's long faces free, but where only they can move the
/// box (here the arm pushes along y only, and the box's long faces face y), the executor plans
/// again without the guard instead of ending the run.
#[test]
fn a_narrow_box_only_its_long_faces_can_move_is_planned_without_the_guard() {
    let size = BoxSize::new(0.098, 0.042);
    let task = Problem {
        sizes: vec![size],
        start: vec![PlanarPose::new(0.45, -0.10, 0.0)],
        goal: vec![PlanarPose::new(0.45, 0.0, 0.0)],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    };
    let mut cfg = ExecConfig::default();
    cfg.rrt.min_push_depth_m = 0.05;
    cfg.rrt.max_iterations = 2000;
    let mut w = Scripted::new(&task.start, vec![], vec![]);
    let r = Executor::builder(&task, &SidewaysOnly)
        .config(&cfg)
        .build()
        .run(&mut w, |_| {});
    assert!(r.success, "{:?}", r.reason);
    assert!(r.pushes >= 1);
    assert!(r.history.iter().all(|h| matches!(
        h.step.push.edge,
        slp_planner::Edge::PosY | slp_planner::Edge::NegY
    )));
}
