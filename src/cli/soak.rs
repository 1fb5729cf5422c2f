//! `slp soak --minutes M`: generated scenarios back to back, each with a random injected fault
//! (see [`crate::runtime::faults`]), through the whole stack in this process, and what survived.
//!
//! A run *survived* its fault when it ended on its own (no panic, no node stuck past the
//! wall-clock limit), the arm was left safe (the control loop ended by its orderly stop or by a
//! halt, and the pusher never went below the table), and the stack reacted as specified: a
//! fault that [`FaultSpec::stops_the_run`] ended the run with a fault (exit status 3), any
//! other let the mission go on (it may still miss its goals: exit status 0 or 1, never 3).
//! Memory: the process's resident set after each run; growth is measured from the end of the
//! warm-up runs.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use serde::Serialize;
use slp_hal::math::SplitMix64;
use slp_sim::scenario::Scenario;

use crate::cli::generate::{BoxRange, GenConfig, generate, parse_box_range};
use crate::runtime::faults::{BadTrajectoryKind, FaultSpec};
use crate::runtime::ipc::Shutdown;
use crate::runtime::run::{RunOptions, run};

/// Arguments of `slp soak`.
#[derive(clap::Args, Debug, Clone)]
pub struct SoakArgs {
    /// How long to soak, minutes (runs start until then; the last one finishes).
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    /// Seed of the scenario generator and of the fault draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Boxes per scenario, as `slp gen --boxes`.
    #[arg(long, default_value = "1..3", value_parser = parse_box_range)]
    pub boxes: BoxRange,
    /// A run that has not ended after this many wall-clock seconds is stuck: the soak asks it
    /// to stop and counts it.
    #[arg(long, default_value_t = 600)]
    pub run_timeout_s: u64,
    /// Runs before the memory baseline is taken.
    #[arg(long, default_value_t = 2)]
    pub warmup: u32,
    /// Print one JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write soak.json here.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
}

/// One run of the soak.
#[derive(Debug, Clone, Serialize)]
pub struct SoakRun {
    /// Run number, from 1.
    pub run: u32,
    /// Generated scenario.
    pub scenario: String,
    /// Boxes.
    pub boxes: usize,
    /// The fault injected.
    pub fault: String,
    /// Exit status the run would have had (0 success, 1 not reached, 3 fault); `None` when it
    /// panicked, was stuck or could not start.
    pub exit: Option<u8>,
    /// Why it ended, in words.
    pub ended: String,
    /// See the module docs.
    pub survived: bool,
    /// Why it did not survive, when it did not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// Control deadlines missed (real-time pacing only; 0 in lockstep).
    pub overruns: u64,
    /// Resident memory after the run, KiB.
    pub rss_kib: u64,
    /// Wall time, s.
    pub wall_s: f64,
}

/// The soak's totals.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// Runs started.
    pub runs: u32,
    /// Runs that reached every goal.
    pub successes: u32,
    /// Faults injected (one per run).
    pub faults_injected: u32,
    /// Runs that survived their fault.
    pub faults_survived: u32,
    /// Runs that panicked.
    pub panics: u32,
    /// Runs stuck past the timeout.
    pub stuck: u32,
    /// Control deadlines missed over all runs.
    pub missed_deadlines: u64,
    /// Resident memory after the warm-up, KiB.
    pub rss_after_warmup_kib: u64,
    /// Resident memory at the end, KiB.
    pub rss_end_kib: u64,
    /// Largest resident memory seen, KiB.
    pub rss_max_kib: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Every run.
    pub per_run: Vec<SoakRun>,
}

/// Resident set size of this process, KiB (0 where /proc is not there).
#[must_use]
pub fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|p| p.parse::<u64>().ok())
        })
        .map_or(0, |pages| pages * 4)
}

/// The faults the soak draws from (the simulator can take them all; the CAN faults need the
/// emulated LWA3 and are tested on their own).
#[must_use]
pub fn draw_fault(rng: &mut SplitMix64, boxes: usize) -> FaultSpec {
    // Simulated seconds, 0.1 s steps: from the calibration (the first ~20 s) to late pushes.
    let t = (50.0 + 1450.0 * rng.next_f64()).round() / 10.0;
    match rng.below(8) {
        0 => FaultSpec::CameraDrop {
            every: 2 + rng.below(4) as u32,
        },
        1 => FaultSpec::CameraNoise {
            sigma: 4.0 + 12.0 * rng.next_f64(),
        },
        2 => FaultSpec::CameraOcclude {
            every: 3 + rng.below(4) as u32,
        },
        3 => FaultSpec::Knock {
            box_index: rng.below(boxes),
            at_s: t,
        },
        4 => FaultSpec::HalStall { at_s: t },
        5 => FaultSpec::ModuleError {
            module: 1 + rng.below(7) as u8,
            at_s: t,
        },
        6 => FaultSpec::CpuHog { threads: 1 },
        _ => FaultSpec::BadTrajectory {
            kind: if rng.below(2) == 0 {
                BadTrajectoryKind::Table
            } else {
                BadTrajectoryKind::Joint
            },
        },
    }
}

/// Runs one scenario with one fault on a thread, bounded by `timeout`; the run's record.
fn soak_one(
    k: u32,
    name: &str,
    scenario: &Scenario,
    fault: FaultSpec,
    timeout: Duration,
) -> SoakRun {
    let start = Instant::now();
    let shutdown = Shutdown::new();
    let opts = RunOptions {
        faults: vec![fault],
        shutdown: shutdown.clone(),
        ..RunOptions::default()
    };
    let s = scenario.clone();
    let (tx, rx) = crossbeam_channel::bounded(1);
    let worker = std::thread::Builder::new()
        .name(format!("slp-soak-{k}"))
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&s, &opts)));
            let _ = tx.send(());
            r
        });
    let mut record = SoakRun {
        run: k,
        scenario: name.to_string(),
        boxes: scenario.boxes.len(),
        fault: fault.to_string(),
        exit: None,
        ended: String::new(),
        survived: false,
        failure: None,
        overruns: 0,
        rss_kib: 0,
        wall_s: 0.0,
    };
    let worker = match worker {
        Ok(w) => w,
        Err(e) => {
            record.ended = format!("could not start: {e}");
            record.failure = Some(record.ended.clone());
            return record;
        }
    };
    let stuck = rx.recv_timeout(timeout).is_err();
    if stuck {
        shutdown.request();
        // One more chance to end after the stop request; a node that ignores it is stuck.
        if rx.recv_timeout(Duration::from_secs(60)).is_err() {
            record.ended = "stuck: did not end after a stop request".into();
            record.failure = Some(record.ended.clone());
            record.wall_s = start.elapsed().as_secs_f64();
            record.rss_kib = rss_kib();
            // The thread is abandoned; the soak goes on.
            return record;
        }
    }
    let outcome = worker.join();
    record.wall_s = start.elapsed().as_secs_f64();
    record.rss_kib = rss_kib();
    match outcome {
        Err(_) | Ok(Err(_)) => {
            record.ended = "panicked".into();
            record.failure = Some("panic".into());
        }
        Ok(Ok(Err(e))) => {
            // The stack could not start or a node failed before the mission: a clear error is
            // a survived fault only for faults that stop the run.
            record.ended = format!("error: {e}");
            record.exit = Some(crate::cli::EXIT_FAULT);
            if !fault.stops_the_run() {
                record.failure = Some(format!("the run failed on a fault it should carry: {e}"));
            }
        }
        Ok(Ok(Ok((report, _outcome)))) => {
            let exit = crate::cli::run::exit_code(&report);
            record.exit = Some(exit);
            record.ended = crate::cli::run::stop_sentence(&report.stop);
            record.overruns = report.control.overruns;
            // The table top is z = 0: the pusher's centre must stay a radius above it.
            let floor_m = scenario.pusher.radius_m - 1e-3;
            if report.control.min_pusher_height_m < floor_m {
                record.failure = Some(format!(
                    "the pusher went down to {:.1} mm",
                    report.control.min_pusher_height_m * 1e3
                ));
            } else if let Some(f) = &report.control.fault
                && !f.contains("halted")
            {
                record.failure = Some(format!("the control loop ended without a halt: {f}"));
            } else if fault.stops_the_run() && exit != crate::cli::EXIT_FAULT {
                record.failure = Some(format!(
                    "{fault} should stop the run with a fault, it ended with status {exit}"
                ));
            } else if !fault.stops_the_run() && exit == crate::cli::EXIT_FAULT {
                record.failure = Some(format!(
                    "{fault} should be carried, the run stopped: {}",
                    record.ended
                ));
            }
        }
    }
    if stuck && record.failure.is_none() {
        record.failure = Some(format!("stuck: not ended after {} s", timeout.as_secs()));
    }
    record.survived = record.failure.is_none();
    record
}

/// `slp soak`. Exit status 0 when every fault was survived, 1 when one was not, 2 for bad
/// flags, 3 when no scenario could be generated.
#[must_use]
pub fn run_soak(args: &SoakArgs) -> ExitCode {
    if !(args.minutes.is_finite() && args.minutes > 0.0 && args.minutes <= 24.0 * 60.0) {
        eprintln!(
            "slp soak: --minutes must be in (0, 1440], got {}",
            args.minutes
        );
        return ExitCode::from(2);
    }
    if args.run_timeout_s == 0 {
        eprintln!("slp soak: --run-timeout-s must be at least 1");
        return ExitCode::from(2);
    }
    crate::runtime::nodes::set_quiet(true);
    let start = Instant::now();
    let deadline = Duration::from_secs_f64(args.minutes * 60.0);
    let mut rng = SplitMix64::new(args.seed ^ 0x50AC_50AC);
    let mut report = SoakReport {
        runs: 0,
        successes: 0,
        faults_injected: 0,
        faults_survived: 0,
        panics: 0,
        stuck: 0,
        missed_deadlines: 0,
        rss_after_warmup_kib: 0,
        rss_end_kib: 0,
        rss_max_kib: 0,
        wall_s: 0.0,
        per_run: Vec::new(),
    };
    let mut k = 0u32;
    if !args.json {
        println!(
            "{:>4} {:<12} {:>5} {:<22} {:>4} {:>8} {:>7} {:>9}  ended",
            "run", "scenario", "boxes", "fault", "exit", "survived", "wall s", "rss KiB"
        );
    }
    while start.elapsed() < deadline {
        let cfg = GenConfig {
            count: 1,
            boxes: args.boxes,
            seed: args.seed.wrapping_mul(1_000_003).wrapping_add(u64::from(k)),
            hinges: 0,
        };
        let (name, text) = match generate(&cfg).map(|mut v| v.pop()) {
            Ok(Some(s)) => s,
            Ok(None) => {
                eprintln!("slp soak: the generator returned nothing");
                return ExitCode::from(3);
            }
            Err(e) => {
                eprintln!("slp soak: {e}");
                return ExitCode::from(3);
            }
        };
        let scenario = match Scenario::from_toml_str(&text, &name) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("slp soak: generated scenario {name} does not parse: {e}");
                return ExitCode::from(3);
            }
        };
        k += 1;
        let fault = draw_fault(&mut rng, scenario.boxes.len());
        let r = soak_one(
            k,
            &name,
            &scenario,
            fault,
            Duration::from_secs(args.run_timeout_s),
        );
        report.runs += 1;
        report.faults_injected += 1;
        report.successes += u32::from(r.exit == Some(0));
        report.faults_survived += u32::from(r.survived);
        report.panics += u32::from(r.ended == "panicked");
        report.stuck += u32::from(r.ended.starts_with("stuck"));
        report.missed_deadlines += r.overruns;
        report.rss_max_kib = report.rss_max_kib.max(r.rss_kib);
        if k == args.warmup.max(1) {
            report.rss_after_warmup_kib = r.rss_kib;
        }
        report.rss_end_kib = r.rss_kib;
        if !args.json {
            println!(
                "{:>4} {:<12} {:>5} {:<22} {:>4} {:>8} {:>7.1} {:>9}  {}{}",
                r.run,
                r.scenario,
                r.boxes,
                r.fault,
                r.exit.map_or_else(|| "-".to_string(), |e| e.to_string()),
                if r.survived { "yes" } else { "NO" },
                r.wall_s,
                r.rss_kib,
                r.ended,
                r.failure
                    .as_ref()
                    .map_or_else(String::new, |f| format!(" [{f}]"))
            );
            let _ = std::io::stdout().flush();
        }
        report.per_run.push(r);
    }
    report.wall_s = start.elapsed().as_secs_f64();
    let json = serde_json::to_string_pretty(&report).unwrap_or_default();
    if let Some(path) = &args.report
        && let Err(e) = std::fs::write(path, &json)
    {
        eprintln!("slp soak: cannot write {}: {e}", path.display());
    }
    if args.json {
        println!("{json}");
    } else {
        println!(
            "runs {}, successes {}, faults injected {}, survived {}, panics {}, stuck {}, \
             missed deadlines {}, rss after warm-up {} KiB, at the end {} KiB (max {} KiB), {:.0} s",
            report.runs,
            report.successes,
            report.faults_injected,
            report.faults_survived,
            report.panics,
            report.stuck,
            report.missed_deadlines,
            report.rss_after_warmup_kib,
            report.rss_end_kib,
            report.rss_max_kib,
            report.wall_s
        );
    }
    if report.faults_survived == report.faults_injected {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
