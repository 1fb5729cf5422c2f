//! The acceptance for hinges (issue 8), over whole missions in the simulator: 30 generated
//! scenarios with one hinge among 2-3 boxes (`slp gen --hinges 1 --boxes 2..3 --seed 8`), and
//! the same 30 with the hinge taken out (the boxes then start 15 mm apart, so the executor's
//! exploratory pushes move them next to each other, and the detector must not see a hinge).
//!
//! - the hinge is detected in at least 95 % of the hinged ones, its anchor within 1 cm of the
//!   simulator's, within the first 4 pushes that moved the pair;
//! - at least 80 % of the hinged ones succeed;
//! - no hinge is reported in the unhinged ones.
//!
//! About 60 missions of 1-50 minutes each on two threads, too long for CI: a survey, not a test.
//! `cargo bench --bench hinge_survey` prints the table and the verdict of each criterion (exit 1
//! if one is not met); `cargo bench --bench hinge_survey -- --detection` runs the detection half
//! alone (every mission stopped after 4 pushes, the exploratory ones: about 45 minutes).
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::sync::Mutex;

use slp::cli::generate::{BoxRange, GenConfig, generate};
use slp::runtime::nodes::mission::MissionOutcome;
use slp::runtime::run::{RunOptions, RunReport, run};
use slp_hal::math::wrap_angle;
use slp_sim::scenario::Scenario;

const COUNT: usize = 30;
const SEED: u64 = 8;
const THREADS: usize = 2;

/// One mission's figures.
#[derive(Debug, Clone)]
struct Row {
    name: String,
    hinged: bool,
    boxes: usize,
    success: bool,
    stop: String,
    pushes: u32,
    /// Hinges reported between pairs the scenario does not hinge.
    false_hinges: usize,
    /// Detected (the true pair in `hinges_detected`).
    detected: bool,
    anchor_error_m: Option<f64>,
    pair_pushes_to_detect: Option<u32>,
    /// The span of the hinged pair's relative angle over the executor's observations (the
    /// first and after every push), degrees: what the detector had to work with.
    bend_span_deg: Option<f64>,
    /// The lowest confidence among the hinges reported (true or false).
    min_confidence: Option<f64>,
    wall_s: f64,
}

fn row(s: &Scenario, r: &RunReport, m: &MissionOutcome) -> Row {
    let truth = r.truth.as_ref().unwrap();
    let true_pairs: Vec<[usize; 2]> = s
        .hinges
        .iter()
        .map(|h| [h.boxes[0].min(h.boxes[1]), h.boxes[0].max(h.boxes[1])])
        .collect();
    let h = truth.hinges.first();
    Row {
        name: s.name.clone(),
        hinged: !s.hinges.is_empty(),
        boxes: s.boxes.len(),
        success: r.success,
        stop: format!("{:?}", r.stop),
        pushes: r.pushes,
        false_hinges: r
            .hinges_detected
            .iter()
            .filter(|d| !true_pairs.contains(&d.boxes))
            .count(),
        detected: h.is_some_and(|h| h.detected_anchor_error_m.is_some()),
        anchor_error_m: h.and_then(|h| h.detected_anchor_error_m),
        pair_pushes_to_detect: h.and_then(|h| h.pair_pushes_to_detect),
        bend_span_deg: s.hinges.first().and_then(|h| {
            let [a, b] = h.boxes;
            let e = &m.exec;
            let bends: Vec<f64> = std::iter::once(&e.first_observation)
                .chain(e.history.iter().map(|p| &p.after))
                .filter(|c| c.len() > a.max(b))
                .map(|c| c[b].theta_rad - c[a].theta_rad)
                .collect();
            let first = *bends.first()?;
            let rel = bends.iter().map(|x| wrap_angle(x - first));
            let (lo, hi) = rel.fold((0.0f64, 0.0f64), |(l, h), x| (l.min(x), h.max(x)));
            Some((hi - lo).to_degrees())
        }),
        min_confidence: r
            .hinges_detected
            .iter()
            .map(|d| d.confidence)
            .reduce(f64::min),
        wall_s: r.wall_time_s,
    }
}

/// The 30 generated hinged scenarios and, after each, the same without its hinge; every
/// mission limited to `max_pushes` when given.
fn jobs(max_pushes: Option<u32>) -> Vec<Scenario> {
    let files = generate(&GenConfig {
        count: COUNT,
        boxes: BoxRange { min: 2, max: 3 },
        seed: SEED,
        hinges: 1,
    })
    .unwrap();
    let mut jobs: Vec<Scenario> = Vec::new();
    for (name, text) in &files {
        let mut s = Scenario::from_toml_str(text, name).unwrap();
        if let Some(m) = max_pushes {
            s.limits.max_pushes = m;
        }
        let mut free = s.clone();
        free.name = format!("{name}-unhinged");
        free.hinges.clear();
        jobs.push(s);
        jobs.push(free);
    }
    jobs
}

/// Runs every job in-process on [`THREADS`] threads; rows sorted by name.
fn survey(jobs: Vec<Scenario>) -> Vec<Row> {
    slp::runtime::nodes::set_quiet(true);
    let queue = Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>());
    let rows = Mutex::new(Vec::new());
    std::thread::scope(|sc| {
        for _ in 0..THREADS {
            sc.spawn(|| {
                loop {
                    let Some((k, s)) = queue.lock().unwrap().pop() else {
                        break;
                    };
                    let r = run(slp::runtime::run::Site::World(&s), &RunOptions::default());
                    let row = match r {
                        Ok((report, m)) => row(&s, &report, &m),
                        Err(e) => Row {
                            name: s.name.clone(),
                            hinged: !s.hinges.is_empty(),
                            boxes: s.boxes.len(),
                            success: false,
                            stop: format!("error: {e}"),
                            pushes: 0,
                            false_hinges: 0,
                            detected: false,
                            anchor_error_m: None,
                            pair_pushes_to_detect: None,
                            bend_span_deg: None,
                            min_confidence: None,
                            wall_s: 0.0,
                        },
                    };
                    eprintln!("{k:>3} {row:?}");
                    rows.lock().unwrap().push(row);
                }
            });
        }
    });
    let mut rows = rows.into_inner().unwrap();
    rows.sort_by(|a, b| a.name.cmp(&b.name));
    rows
}

/// A row counts as a good detection: the true pair reported, anchor within 1 cm, within the
/// first 4 pushes that moved the pair.
fn good(r: &Row) -> bool {
    r.detected
        && r.anchor_error_m.is_some_and(|e| e <= 0.01)
        && r.pair_pushes_to_detect.is_some_and(|p| p <= 4)
}

/// The detection half of the acceptance only, fast: every mission stops after 4 pushes, the
/// exploratory pushes, which come before the first plan (so no RRT runs).
/// Says nothing about success or about false hinges later in a mission.
fn detection_only() -> bool {
    let rows = survey(jobs(Some(4)));
    print_table(&rows);
    let hinged: Vec<&Row> = rows.iter().filter(|r| r.hinged).collect();
    let detected = hinged.iter().filter(|r| good(r)).count();
    let false_runs = rows.iter().filter(|r| r.false_hinges > 0).count();
    println!("first 4 pushes:");
    [
        verdict(
            "runs",
            hinged.len() == COUNT,
            &format!("{} hinged", hinged.len()),
        ),
        verdict(
            "detected (anchor <= 1 cm, <= 4 pair pushes) >= 95 %",
            detected * 100 >= 95 * hinged.len(),
            &format!("{detected}/{}", hinged.len()),
        ),
        verdict(
            "runs with a false hinge = 0",
            false_runs == 0,
            &false_runs.to_string(),
        ),
    ]
    .iter()
    .all(|&ok| ok)
}

/// Prints one criterion's figure and whether it is met.
fn verdict(what: &str, ok: bool, figure: &str) -> bool {
    println!(
        "  {what}: {figure} ({})",
        if ok { "met" } else { "NOT met" }
    );
    ok
}

fn print_table(rows: &[Row]) {
    println!(
        "| scenario | boxes | success | stop | pushes | detected | anchor error mm | pair pushes to detect | bend span deg | confidence | false hinges | wall s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for r in rows {
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} |",
            r.name,
            r.boxes,
            r.success,
            r.stop.chars().take(60).collect::<String>(),
            r.pushes,
            if r.hinged {
                r.detected.to_string()
            } else {
                "-".into()
            },
            r.anchor_error_m
                .map_or("-".into(), |e| format!("{:.1}", e * 1e3)),
            r.pair_pushes_to_detect
                .map_or("-".into(), |p| p.to_string()),
            r.bend_span_deg.map_or("-".into(), |b| format!("{b:.1}")),
            r.min_confidence.map_or("-".into(), |c| format!("{c:.3}")),
            r.false_hinges,
            r.wall_s
        );
    }
}

/// The whole acceptance: every mission to its end.
fn whole_missions() -> bool {
    let rows = survey(jobs(None));
    print_table(&rows);
    let hinged: Vec<&Row> = rows.iter().filter(|r| r.hinged).collect();
    let free: Vec<&Row> = rows.iter().filter(|r| !r.hinged).collect();
    let good_detection = hinged.iter().filter(|r| good(r)).count();
    let hinged_success = hinged.iter().filter(|r| r.success).count();
    let free_success = free.iter().filter(|r| r.success).count();
    let false_runs = rows.iter().filter(|r| r.false_hinges > 0).count();
    println!("unhinged: success {free_success}/{}", free.len());
    [
        verdict(
            "runs",
            hinged.len() == COUNT,
            &format!("{} hinged", hinged.len()),
        ),
        verdict(
            "hinged: detected (anchor <= 1 cm, <= 4 pair pushes) >= 95 %",
            good_detection * 100 >= 95 * hinged.len(),
            &format!("{good_detection}/{}", hinged.len()),
        ),
        verdict(
            "hinged: success >= 80 %",
            hinged_success * 100 >= 80 * hinged.len(),
            &format!("{hinged_success}/{}", hinged.len()),
        ),
        verdict(
            "runs with a false hinge = 0",
            false_runs == 0,
            &false_runs.to_string(),
        ),
    ]
    .iter()
    .all(|&ok| ok)
}

fn main() -> std::process::ExitCode {
    let ok = if std::env::args().any(|a| a == "--detection") {
        detection_only()
    } else {
        whole_missions()
    };
    if ok {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}
