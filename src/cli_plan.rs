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
        if v.is_empty() {
            return Self {
                p50: 0.0,
                p90: 0.0,
                max: 0.0,
            };
        }
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Self {
            p50: at(0.5),
            p90: at(0.9),
            max: at(1.0),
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
    /// The model's `alpha1`.
    pub alpha1: f64,
    /// The model's `alpha2`.
    pub alpha2: f64,
    /// `c = sqrt(alpha2 / alpha1)`, m.
    pub c_m: f64,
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
    let (mut time, mut nodes, mut props, mut pushes) = (vec![], vec![], vec![], vec![]);
    let mut failures = Vec::new();
    for seed in 0..args.seeds {
        let cfg = RrtConfig { seed, ..base };
        let t0 = Instant::now();
        let result = if hinges.is_empty() {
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
        };
        let dt = t0.elapsed().as_secs_f64() * 1e3;
        match result {
            Ok(p) => {
                time.push(dt);
                nodes.push(p.stats.nodes as f64);
                props.push(p.stats.propagations as f64);
                pushes.push(p.steps.len() as f64);
            }
            Err(e) => failures.push(Failure {
                seed,
                error: e.to_string(),
            }),
        }
    }
    let solved = time.len() as u64;
    Ok(BenchPlanReport {
        scenario: scenario.name,
        boxes: problem.sizes.len(),
        hinges: hinges.len(),
        alpha1: viscous.alpha1,
        alpha2: viscous.alpha2,
        c_m: viscous.c_m(),
        seeds: args.seeds,
        solved,
        success_rate: solved as f64 / args.seeds as f64,
        time_ms: Quantiles::of(time),
        nodes: Quantiles::of(nodes),
        propagations: Quantiles::of(props),
        pushes: Quantiles::of(pushes),
        failures,
        rrt: base,
    })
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
    println!(
        "slp bench plan: {}, {} boxes, {} hinges, alpha1 {} alpha2 {} (c = {:.1} mm), {} seeds",
        r.scenario,
        r.boxes,
        r.hinges,
        r.alpha1,
        r.alpha2,
        r.c_m * 1e3,
        r.seeds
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

    fn args() -> BenchPlanArgs {
        BenchPlanArgs {
            scenario: "three-boxes".into(),
            alpha1: 200.0,
            alpha2: 0.3,
            seeds: 3,
            prefer_steps: None,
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
