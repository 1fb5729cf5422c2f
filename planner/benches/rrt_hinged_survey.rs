//! Survey: the iterations the hinged RRT needs on the `hinged-pair` problem with a third box
//! (the fixture of `tests/rrt_hinged.rs`), over 30 seeds, within a budget, each plan put through
//! the tests' independent check. A heavy tail (most seeds quick, some never within the budget)
//! says restarts with short budgets beat one long search.
//!
//! `cargo bench -p slp-planner --bench rrt_hinged_survey [-- BUDGET]` (default 5000 iterations).
//! Prints one line per seed and the summary; exits 1 if no seed found a plan.
#![allow(clippy::unwrap_used)]

#[path = "../tests/common/mod.rs"]
#[allow(dead_code)] // the hinged fixture uses its table only
mod common;
#[path = "../tests/common/hinged_check.rs"]
mod hinged_check;
use hinged_check::{REACH, check_hinged_plan, models, problem};

use slp_planner::RrtConfig;
use slp_planner::rrt::plan_hinged;

const SEEDS: u64 = 30;

fn main() -> std::process::ExitCode {
    // `cargo bench` passes `--bench`; the budget is the first argument that is a number.
    let budget = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<u64>().ok())
        .unwrap_or(5000);
    let (problem, hinge) = problem();
    let models = models(&problem);
    let mut found = Vec::new();
    for seed in 1..=SEEDS {
        let cfg = RrtConfig {
            seed,
            max_iterations: budget,
            ..RrtConfig::default()
        };
        match plan_hinged(
            &problem,
            std::slice::from_ref(&hinge),
            &models,
            &REACH,
            &cfg,
        ) {
            Ok(p) => {
                let check = match check_hinged_plan(&problem, &hinge, &p) {
                    Ok(gap) => format!("anchor gap at most {:.2} mm", gap * 1e3),
                    Err(e) => format!("CHECK FAILED: {e}"),
                };
                println!(
                    "seed {seed}: {} iterations, {} pushes, {check}",
                    p.stats.iterations,
                    p.steps.len()
                );
                found.push(p.stats.iterations);
            }
            Err(e) => println!("seed {seed}: {e}"),
        }
    }
    found.sort_unstable();
    println!(
        "{} of {SEEDS} within {budget} iterations: {found:?}",
        found.len()
    );
    if found.is_empty() {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    }
}
