//! `slp bench plan`: the RRT push planner alone on a scenario's starts and goals, over K seeds,
//! with one fixed viscous model for every box and the annulus reach (0.2 to 0.78 m): success
//! rate, time to the first solution, tree nodes, model propagations and pushes in the plan
//! (p50, p90, max over the solved seeds). No simulator, no IPC: the planner library only.
//!
//! A scenario with `[[hinge]]`s is planned with them, as the executor plans once it knows them:
//! each pair built at the start from the scenario's true anchor ([`hinge_at`], bend limits
//! within the start's and the goal's bends), the goals moved onto the pairs, restarts with
//! doubling budgets ([`plan_retrying`]; `--prefer-steps` for its search for a shorter plan). Chains (a box in two hinges) are refused, as the
//! planner refuses them.

use std::process::ExitCode;
use std::time::Instant;

use serde::Serialize;
use slp_planner::executor::{hinge_at, plan_retrying};
use slp_planner::problem::Hinge;
use slp_planner::{
    Annulus, BoxSize, PlanningModel, Problem, RrtConfig, Table, Tolerance, Viscous, plan,
};
use slp_sim::scenario::Scenario;

use crate::cli::bench::hist::percentile;

/// `slp bench plan`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchPlanArgs {
    /// A scenario file, or the name of a built-in scenario.
    #[arg(long, default_value = "three-boxes")]
    pub scenario: String,
    /// Translational damping of every box's viscous model, N s/m.
    #[arg(long, default_value_t = 200.0)]
    pub alpha1: f64,
    /// Rotational damping of every box's viscous model, N m s/rad.
    #[arg(long, default_value_t = 0.3)]
    pub alpha2: f64,
    /// Planner seeds to run (0..K).
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// Hinged scenarios: a plan longer than this many pushes is compared with more attempts
    /// and the shortest kept, as the executor does with half its pushes left (default: the
    /// first plan found).
    #[arg(long)]
    pub prefer_steps: Option<usize>,
    /// Plan the planning problem a run ended on instead of a scenario: a `report.json` of
    /// `slp run --report` (or `slp run --json`'s output) whose run ended on "no plan" (its
    /// `failed_planning`), with the run's reach, models, hinges and refused pushes. Seed k of
    /// `--seeds` is the run's planner seed plus k, so seed 0 repeats the run's own attempt.
    #[arg(long, value_name = "REPORT", conflicts_with_all = ["scenario", "alpha1", "alpha2", "prefer_steps"])]
    pub case: Option<std::path::PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// p50, p90 and max of a sample (nearest rank); zeros for an empty one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// Largest.
    pub max: f64,
}

impl Quantiles {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        Self {
            p50: percentile(&v, 0.5),
            p90: percentile(&v, 0.9),
            max: percentile(&v, 1.0),
        }
    }
}

/// A seed the planner failed on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    /// The seed.
    pub seed: u64,
    /// The planner's error.
    pub error: String,
}

/// The result of `slp bench plan` (its `--json` output).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchPlanReport {
    /// Scenario name.
    pub scenario: String,
    /// Boxes in it.
    pub boxes: usize,
    /// Its hinges (planned with as known).
    pub hinges: usize,
    /// The model's `alpha1` (null with `--case`: the run's learned models).
    pub alpha1: Option<f64>,
    /// The model's `alpha2` (null with `--case`).
    pub alpha2: Option<f64>,
    /// `c = sqrt(alpha2 / alpha1)`, m (null with `--case`).
    pub c_m: Option<f64>,
    /// Seeds run.
    pub seeds: u64,
    /// Seeds that found a plan.
    pub solved: u64,
    /// `solved / seeds`.
    pub success_rate: f64,
    /// Wall-clock time to the first solution, ms (solved seeds).
    pub time_ms: Quantiles,
    /// Tree nodes at the solution.
    pub nodes: Quantiles,
    /// Motion-model calls to the solution.
    pub propagations: Quantiles,
    /// Pushes in the plan.
    pub pushes: Quantiles,
    /// The seeds without a plan.
    pub failures: Vec<Failure>,
    /// The planner's settings (the seed aside).
    pub rrt: RrtConfig,
}

/// The planning problem of a scenario: footprints from `size_m[0..2]`, its table, tolerance and
/// pusher radius.
#[must_use]
pub fn problem_of(s: &Scenario) -> Problem {
    Problem {
        sizes: s
            .boxes
            .iter()
            .map(|b| BoxSize::new(b.size_m[0], b.size_m[1]))
            .collect(),
        start: s.boxes.iter().map(|b| b.start).collect(),
        goal: s.boxes.iter().map(|b| b.goal).collect(),
        table: Table {
            center_m: s.table.center,
            size_m: s.table.size,
        },
        tolerance: Tolerance {
            position_m: s.goal_tolerance.position_m,
            angle_rad: s.goal_tolerance.angle_rad,
        },
        pusher_radius_m: s.pusher.radius_m,
    }
}

/// Runs the benchmark.
///
/// # Errors
/// A sentence for bad flags or a scenario that cannot be loaded.
pub fn bench_plan_report(args: &BenchPlanArgs) -> Result<BenchPlanReport, String> {
    for (name, v) in [("--alpha1", args.alpha1), ("--alpha2", args.alpha2)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(format!("{name} must be a positive number, not {v}"));
        }
    }
    if args.seeds == 0 {
        return Err("--seeds must be at least 1".to_owned());
    }
    if let Some(path) = &args.case {
        return case_report(path, args.seeds);
    }
    let scenario = Scenario::resolve(&args.scenario)
        .map_err(|e| format!("cannot load scenario {:?}: {e}", args.scenario))?;
    let viscous = Viscous::new(args.alpha1, args.alpha2).map_err(|e| e.to_string())?;
    let problem = problem_of(&scenario);
    let models = vec![PlanningModel::fixed(viscous); problem.sizes.len()];
    let hinges = scenario
        .hinges
        .iter()
        .map(|h| {
            hinge_at(
                &problem.start,
                &[problem.start.as_slice()],
                h.boxes,
                h.anchor_m,
                &problem,
                [viscous; 2],
            )
            .ok_or_else(|| format!("hinge {:?}: the pair cannot be modelled", h.boxes))
        })
        .collect::<Result<Vec<Hinge>, String>>()?;
    let reach = Annulus {
        inner_m: 0.2,
        outer_m: 0.78,
    };
    let base = RrtConfig::default();
    let m = measure(0..args.seeds, |seed| {
        let cfg = RrtConfig { seed, ..base };
        if hinges.is_empty() {
            plan(&problem, &models, &reach, &cfg)
        } else {
            plan_retrying(
                &problem,
                &hinges,
                &models,
                &reach,
                &cfg,
                args.prefer_steps.unwrap_or(usize::MAX),
                &|| false,
            )
        }
    });
    Ok(m.report(
        scenario.name,
        problem.sizes.len(),
        hinges.len(),
        Some(viscous),
        base,
    ))
}

/// The figures of the solved seeds, and the failures.
struct Measured {
    seeds: u64,
    time: Vec<f64>,
    nodes: Vec<f64>,
    props: Vec<f64>,
    pushes: Vec<f64>,
    failures: Vec<Failure>,
}

/// Plans once per seed, timing each.
fn measure(
    seeds: std::ops::Range<u64>,
    mut plan_with: impl FnMut(u64) -> Result<slp_planner::Plan, slp_planner::PlanError>,
) -> Measured {
    let mut m = Measured {
        seeds: seeds.end - seeds.start,
        time: vec![],
        nodes: vec![],
        props: vec![],
        pushes: vec![],
        failures: vec![],
    };
    for seed in seeds {
        let t0 = Instant::now();
        let result = plan_with(seed);
        let dt = t0.elapsed().as_secs_f64() * 1e3;
        match result {
            Ok(p) => {
                m.time.push(dt);
                m.nodes.push(p.stats.nodes as f64);
                m.props.push(p.stats.propagations as f64);
                m.pushes.push(p.steps.len() as f64);
            }
            Err(e) => m.failures.push(Failure {
                seed,
                error: e.to_string(),
            }),
        }
    }
    m
}

impl Measured {
    fn report(
        self,
        scenario: String,
        boxes: usize,
        hinges: usize,
        viscous: Option<Viscous>,
        rrt: RrtConfig,
    ) -> BenchPlanReport {
        let solved = self.time.len() as u64;
        BenchPlanReport {
            scenario,
            boxes,
            hinges,
            alpha1: viscous.map(|v| v.alpha1),
            alpha2: viscous.map(|v| v.alpha2),
            c_m: viscous.map(|v| v.c_m()),
            seeds: self.seeds,
            solved,
            success_rate: solved as f64 / self.seeds as f64,
            time_ms: Quantiles::of(self.time),
            nodes: Quantiles::of(self.nodes),
            propagations: Quantiles::of(self.props),
            pushes: Quantiles::of(self.pushes),
            failures: self.failures,
            rrt,
        }
    }
}

/// `--case`: the planning problem a run's report ended on, planned with seeds `rrt.seed + k`.
fn case_report(path: &std::path::Path, seeds: u64) -> Result<BenchPlanReport, String> {
    let shown = path.display();
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {shown}: {e}"))?;
    let json: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| format!("{shown} is not JSON (a run's report.json): {e}"))?;
    // report.json holds the run under "run"; `slp run --json` prints it bare.
    let run = json.get("run").unwrap_or(&json);
    let Some(failed) = run.get("failed_planning") else {
        return Err(format!(
            "{shown} has no `failed_planning`: only the report of a run that ended on \"no plan\" holds one"
        ));
    };
    let failed: crate::runtime::run::FailedPlanning = serde_json::from_value(failed.clone())
        .map_err(|e| format!("{shown}: `failed_planning` is not a planning case: {e}"))?;
    // The run's IK (its configuration, the defaults in a report without one).
    let config: crate::runtime::config::StackConfig = match run.get("config") {
        Some(c) => serde_json::from_value(c.clone())
            .map_err(|e| format!("{shown}: `config` is not a stack configuration: {e}"))?,
        None => crate::runtime::config::StackConfig::default(),
    };
    let reach = failed
        .reach
        .build(&config)
        .map_err(|e| format!("{shown}: {e}"))?;
    let case = &failed.case;
    let first = case.rrt.seed;
    let m = measure(0..seeds, |k| {
        case.replan(&reach, Some(first.wrapping_add(k)), &|| false)
    });
    Ok(m.report(
        format!("{shown}"),
        case.problem.sizes.len(),
        case.hinges.len(),
        None,
        case.rrt,
    ))
}

/// `slp bench plan`: prints the report as a table, or as one JSON object with `--json`. Exit 0
/// after a measurement (whatever the success rate), 2 for bad flags or an unknown scenario, 3
/// when the report cannot be encoded.
#[must_use]
pub fn bench_plan(args: &BenchPlanArgs) -> ExitCode {
    let report = match bench_plan_report(args) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("slp bench plan: {e}");
            return ExitCode::from(2);
        }
    };
    if args.json {
        match serde_json::to_string(&report) {
            Ok(s) => println!("{s}"),
            Err(e) => {
                eprintln!("slp: cannot encode the report: {e}");
                return ExitCode::from(3);
            }
        }
        return ExitCode::SUCCESS;
    }
    let r = &report;
    let model = match (r.alpha1, r.alpha2, r.c_m) {
        (Some(a1), Some(a2), Some(c)) => {
            format!("alpha1 {a1} alpha2 {a2} (c = {:.1} mm)", c * 1e3)
        }
        _ => "the run's learned models".to_owned(),
    };
    println!(
        "slp bench plan: {}, {} boxes, {} hinges, {model}, {} seeds",
        r.scenario, r.boxes, r.hinges, r.seeds
    );
    println!(
        "solved {} of {} ({:.0} %)",
        r.solved,
        r.seeds,
        100.0 * r.success_rate
    );
    println!("{:<14} {:>10} {:>10} {:>10}", "", "p50", "p90", "max");
    for (name, q, prec) in [
        ("time ms", r.time_ms, 2),
        ("nodes", r.nodes, 0),
        ("propagations", r.propagations, 0),
        ("pushes", r.pushes, 0),
    ] {
        println!(
            "{name:<14} {:>10.prec$} {:>10.prec$} {:>10.prec$}",
            q.p50, q.p90, q.max
        );
    }
    for f in &r.failures {
        println!("seed {}: {}", f.seed, f.error);
    }
    ExitCode::SUCCESS
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::nodes::mission::ReachSpec;
    use crate::runtime::run::FailedPlanning;
    use slp_planner::PlanningCase;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("slp-plan-case-{}-{name}", std::process::id()))
    }

    /// The three-box scenario's problem as a run's failed planning case, with `max_iterations`.
    fn case_file(name: &str, max_iterations: u64, wrap_in_run: bool) -> std::path::PathBuf {
        let problem = problem_of(&Scenario::resolve("three-boxes").unwrap());
        let viscous = Viscous::new(200.0, 0.3).unwrap();
        let failed = FailedPlanning {
            reach: ReachSpec {
                push_z_m: 0.035,
                safe_z_m: 0.15,
                seed: 7,
            },
            case: PlanningCase {
                models: vec![PlanningModel::fixed(viscous); problem.sizes.len()],
                problem,
                hinges: vec![],
                refused_paths_m: vec![],
                rrt: RrtConfig {
                    max_iterations,
                    seed: 40,
                    ..RrtConfig::default()
                },
                prefer_steps: usize::MAX,
            },
        };
        let report = serde_json::json!({ "stop": "no_plan", "failed_planning": failed });
        let json = if wrap_in_run {
            serde_json::json!({ "run": report })
        } else {
            report
        };
        let p = tmp(name);
        std::fs::write(&p, serde_json::to_string(&json).unwrap()).unwrap();
        p
    }

    fn case_args(path: &std::path::Path, seeds: u64) -> BenchPlanArgs {
        BenchPlanArgs {
            case: Some(path.to_path_buf()),
            seeds,
            ..args()
        }
    }

    #[test]
    fn a_runs_failed_planning_case_is_planned_again_with_its_reach() {
        // Seed 0 is the run's own attempt: with 2 iterations, the run's "no plan" again, word
        // for word, on every seed.
        let p = case_file("tight", 2, true);
        let r = bench_plan_report(&case_args(&p, 2)).unwrap();
        assert_eq!(
            (r.solved, r.failures.len(), r.boxes, r.hinges),
            (0, 2, 3, 0)
        );
        assert_eq!(r.failures[0].seed, 0);
        assert!(
            r.failures[0].error.contains("no plan within"),
            "{:?}",
            r.failures
        );
        assert_eq!(r.rrt.seed, 40);
        assert_eq!(r.alpha1, None);
        // The same problem with the planner's budget (and `slp run --json`'s bare report) plans.
        let q = case_file("roomy", RrtConfig::default().max_iterations, false);
        let r = bench_plan_report(&case_args(&q, 1)).unwrap();
        assert_eq!(r.solved, 1, "{:?}", r.failures);
        assert!(r.pushes.max >= 3.0);
        for f in [p, q] {
            let _ = std::fs::remove_file(f);
        }
    }

    #[test]
    fn case_files_that_are_not_failed_runs_are_refused_with_a_sentence() {
        let garbage = tmp("garbage");
        std::fs::write(&garbage, b"\x89PNG not json").unwrap();
        let succeeded = tmp("succeeded");
        std::fs::write(&succeeded, r#"{"run": {"success": true}}"#).unwrap();
        let mangled = tmp("mangled");
        std::fs::write(&mangled, r#"{"failed_planning": {"reach": 3}}"#).unwrap();
        let bad_reach = case_file("bad-reach", 2, false);
        let text = std::fs::read_to_string(&bad_reach)
            .unwrap()
            .replace("0.035", "-0.035");
        std::fs::write(&bad_reach, text).unwrap();
        for (path, want) in [
            (tmp("missing"), "cannot read"),
            (garbage.clone(), "is not JSON"),
            (succeeded.clone(), "has no `failed_planning`"),
            (mangled.clone(), "is not a planning case"),
            (bad_reach.clone(), "reach heights: push -0.035 m"),
        ] {
            let a = case_args(&path, 1);
            let e = bench_plan_report(&a).unwrap_err();
            assert!(e.contains(want), "{}: {e}", path.display());
            assert_eq!(bench_plan(&a), ExitCode::from(2));
        }
        for f in [garbage, succeeded, mangled, bad_reach] {
            let _ = std::fs::remove_file(f);
        }
    }

    fn args() -> BenchPlanArgs {
        BenchPlanArgs {
            scenario: "three-boxes".into(),
            alpha1: 200.0,
            alpha2: 0.3,
            seeds: 3,
            prefer_steps: None,
            case: None,
            json: false,
        }
    }

    #[test]
    fn bad_flags_are_errors() {
        for a in [
            BenchPlanArgs {
                alpha1: 0.0,
                ..args()
            },
            BenchPlanArgs {
                alpha2: -1.0,
                ..args()
            },
            BenchPlanArgs {
                alpha1: f64::NAN,
                ..args()
            },
            BenchPlanArgs { seeds: 0, ..args() },
            BenchPlanArgs {
                scenario: "no-such-scenario".into(),
                ..args()
            },
        ] {
            assert!(bench_plan_report(&a).is_err());
            assert_eq!(bench_plan(&a), ExitCode::from(2));
        }
    }

    #[test]
    fn three_boxes_plans() {
        let r = bench_plan_report(&args()).expect("report");
        assert_eq!(r.boxes, 3);
        assert_eq!(r.solved, 3, "{:?}", r.failures);
        assert!(r.pushes.p50 >= 3.0);
    }

    /// The built-in pair is planned with its hinge (the executor's planning, from the true
    /// anchor) on every seed.
    #[test]
    fn the_hinged_pair_plans_with_its_hinge() {
        let r = bench_plan_report(&BenchPlanArgs {
            scenario: "hinged-pair".into(),
            ..args()
        })
        .expect("report");
        assert_eq!((r.boxes, r.hinges), (2, 1));
        assert_eq!(r.solved, 3, "{:?}", r.failures);
        assert!(r.pushes.p50 >= 2.0);
    }
}
