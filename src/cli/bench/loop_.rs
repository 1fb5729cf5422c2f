//! `slp bench loop`: the control thread alone over the simulator at its rate, holding position,
//! paced by the wall clock, optionally with every other core kept busy (`--stress`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;
use slp_control::Controller;
use slp_control::controller::ControllerConfig;
use slp_control::rt::RtRequest;
use slp_control::runner::{Pacing, Runner, RunnerCommand, RunnerConfig};
use slp_hal::{Arm, Limited};

use super::error::{BenchError, setup_err};
use super::hist::{Distribution, write_report};
use super::stamped::{StampedArm, Stamps, arm_setup};

/// `slp bench loop` on the command line: the benchmark's arguments and where to put pictures.
#[derive(clap::Args, Debug, Clone)]
pub struct LoopCmd {
    /// The benchmark's arguments.
    #[command(flatten)]
    pub args: LoopArgs,
    /// Write the histograms of the period error and the compute time (PNG) into this directory.
    #[arg(long)]
    pub report: Option<PathBuf>,
}
/// `slp bench loop`.
#[derive(clap::Args, Debug, Clone)]
pub struct LoopArgs {
    /// How long to run, seconds of wall clock.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Keep the other cores busy with spinning threads while the loop runs.
    #[arg(long)]
    pub stress: bool,
    /// Do not ask for SCHED_FIFO, mlockall and core pinning.
    #[arg(long)]
    pub no_rt: bool,
    /// Sleep until this many microseconds before each deadline, then spin.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=100_000))]
    pub spin_us: u64,
    /// A scenario file, or the name of a built-in scenario (the arm starts as in `slp track`).
    #[arg(long, default_value = "three-boxes")]
    pub scenario: String,
    /// Print one JSON object on stdout and nothing else.
    #[arg(long)]
    pub json: bool,
}

/// What `slp bench loop` measured.
#[derive(Debug, Clone, Serialize)]
pub struct LoopReport {
    /// Seconds asked for.
    pub seconds: f64,
    /// Whether the other cores were kept busy.
    pub stress: bool,
    /// Spinning threads started for the stress.
    pub stress_threads: usize,
    /// Ticks run.
    pub ticks: u64,
    /// Loop period, us.
    pub period_us: f64,
    /// Deadline overruns.
    pub overruns: u64,
    /// |period - nominal| by the wall clock, us.
    pub period_error: slp_control::runner::Percentiles,
    /// read + step + write per tick, us.
    pub compute: slp_control::runner::Percentiles,
    /// What the OS granted the control thread.
    pub rt: String,
}

struct Discard;

impl slp_control::runner::StatusSink for Discard {
    fn publish(&mut self, _status: &slp_control::runner::RunnerStatus) -> bool {
        true
    }
}

/// Runs the control loop alone, holding position, paced by the wall clock.
///
/// # Errors
/// [`BenchError::Setup`] when the scenario or the simulator cannot be set up.
pub fn run_loop(a: &LoopArgs) -> Result<LoopReport, BenchError> {
    run_loop_with_samples(a).map(|(r, _)| r)
}

/// [`run_loop`], with the per-tick period error and compute time as measured at the HAL
/// ([`StampedArm`]: the wall clock at the start of each read and the end of each write) for
/// the histograms.
///
/// # Errors
/// As [`run_loop`].
pub fn run_loop_with_samples(a: &LoopArgs) -> Result<(LoopReport, Vec<Distribution>), BenchError> {
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        return Err(setup_err(&format!(
            "--seconds must be > 0, not {}",
            a.seconds
        )));
    }
    let scenario = slp_sim::scenario::Scenario::resolve(&a.scenario).map_err(|e| setup_err(&e))?;
    let (model, ik, q_home) = arm_setup(&scenario)?;
    let sim = slp_sim::Sim::new(&model, &scenario, &slp_sim::SimConfig::default(), &q_home)
        .map_err(|e| setup_err(&e))?;
    let clock = sim.clock();
    let mut arm = Limited::new(slp_sim::SimArm::new(sim));
    arm.configure().map_err(|e| setup_err(&e))?;
    arm.activate().map_err(|e| setup_err(&e))?;
    let period_ns = arm.info().period_ns();
    let max_ticks = (a.seconds * 1e9 / period_ns.max(1) as f64) as u64;
    // One slot per tick: the ring never wraps.
    let stamps = Stamps::new(usize::try_from(max_ticks).unwrap_or(0).saturating_add(4));
    let arm = StampedArm::new(arm, stamps.clone());
    let cfg = RunnerConfig {
        pacing: Pacing::Realtime {
            spin_ns: a.spin_us * 1_000,
            rt: if a.no_rt {
                RtRequest::none()
            } else {
                RtRequest::full()
            },
        },
        period_ns,
        status_every: 1_000,
        max_ticks,
        settle_ticks: 0,
    };
    let controller = Controller::new(ik, ControllerConfig::default(), &q_home);
    let stop = Arc::new(AtomicBool::new(false));
    let hogs = if a.stress {
        start_hogs(&stop)
    } else {
        Vec::new()
    };
    let (_keep, commands) = crossbeam_channel::bounded::<RunnerCommand>(1);
    let result = Runner::new(arm, clock, controller, cfg).run(&mut { commands }, &mut Discard);
    stop.store(true, Ordering::Relaxed);
    let stress_threads = hogs.len();
    for h in hogs {
        let _ = h.join();
    }
    let (_, summary) = result.map_err(|e| setup_err(&e))?;
    let dists = distributions(&stamps, summary.ticks, period_ns);
    let report = LoopReport {
        seconds: a.seconds,
        stress: a.stress,
        stress_threads,
        ticks: summary.ticks,
        period_us: period_ns as f64 / 1e3,
        overruns: summary.overruns,
        period_error: summary.period_error,
        compute: summary.compute,
        rt: summary.rt.summary(),
    };
    Ok((report, dists))
}

/// One spinning thread per other core (at least one), until `stop`.
fn start_hogs(stop: &Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    let n = std::thread::available_parallelism()
        .map_or(1, usize::from)
        .saturating_sub(1)
        .max(1);
    (0..n)
        .filter_map(|_| {
            let stop = stop.clone();
            // The stress is a spinning thread by definition.
            std::thread::Builder::new()
                .name("slp-bench-hog".into())
                .spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
                .ok()
        })
        .collect()
}

/// The period error (HAL read to read against `period_ns`) and the compute time (HAL read to
/// write) of ticks 1 to `ticks`, us.
fn distributions(stamps: &Stamps, ticks: u64, period_ns: u64) -> Vec<Distribution> {
    let mut period_error = Vec::new();
    let mut compute = Vec::new();
    let mut prev_read: Option<u64> = None;
    for t in 1..=ticks {
        let Some((r, w)) = stamps.tick(t) else {
            prev_read = None;
            continue;
        };
        compute.push(w.saturating_sub(r) as f64 / 1e3);
        if let Some(p) = prev_read {
            period_error.push(r.saturating_sub(p).abs_diff(period_ns) as f64 / 1e3);
        }
        prev_read = Some(r);
    }
    vec![
        Distribution::new(
            "loop-period-error",
            "control loop: abs(period - nominal), HAL read to read",
            period_error,
        ),
        Distribution::new(
            "loop-compute",
            "control loop: HAL read -> HAL write per tick",
            compute,
        ),
    ]
}

/// `slp bench loop` as the CLI runs it: 0, 2 when it cannot run, 3 when the pictures cannot
/// be written.
#[must_use]
pub fn main(cmd: &LoopCmd) -> ExitCode {
    let a = &cmd.args;
    match run_loop_with_samples(a) {
        Ok((r, dists)) => {
            if let Err(code) = write_report(cmd.report.as_deref(), &dists, a.json, "loop") {
                return code;
            }
            if a.json {
                if let Err(code) = crate::cli::print_json(&r) {
                    return code;
                }
            } else {
                print_table(&r);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slp bench loop: {e}");
            ExitCode::from(2)
        }
    }
}

/// Prints the table of `r`.
fn print_table(r: &LoopReport) {
    let p = |x: &slp_control::runner::Percentiles| {
        format!(
            "p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1} us",
            x.p50_us, x.p99_us, x.p999_us, x.max_us
        )
    };
    println!(
        "control loop alone, {} s at {:.0} Hz{}",
        r.seconds,
        1e6 / r.period_us,
        if r.stress {
            format!(", {} spinning threads beside it", r.stress_threads)
        } else {
            String::new()
        }
    );
    println!("ticks          {}", r.ticks);
    println!("overruns       {}", r.overruns);
    println!("period error   {}", p(&r.period_error));
    println!("compute        {}", p(&r.compute));
    println!("scheduling     {}", r.rt);
}
