//! `slp`: the command-line entry point.
//!
//! Exit status: 0 success, 1 goal not reached, 2 bad input, 3 hardware or runtime fault.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use slp::runtime::rig::{BackendSpec, RigOptions};
use slp::track::track;
use slp_sim::scenario::Scenario;

#[derive(Parser, Debug)]
#[command(
    name = "slp",
    version,
    about = "Simultaneous learning and planning: push boxes with a Schunk LWA3"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the mission on a scenario in the simulator: calibrate the camera, then observe, plan,
    /// push and learn until every box is at its goal (control, perception and planner nodes over
    /// iceoryx2).
    Run(RunArgs),
    /// One scripted push with the real control stack: approach, descend, push 5 cm, retreat.
    Track(TrackArgs),
    /// List the built-in scenarios.
    Scenarios,
    /// Validate a scenario file: exit 0, or 2 with the error (field and line) on stderr.
    Check {
        /// The scenario file.
        file: std::path::PathBuf,
    },
    /// Run one node of the stack (control, planner or perception) in this process; the others
    /// run in their own, linked by iceoryx2 under slp/<instance>/.
    Node {
        #[command(subcommand)]
        which: slp::nodes::NodeCommand,
    },
    /// Calibrate the overhead camera with the arm, identify the boxes and compare with the
    /// simulator's truth (or run on an image file with a saved calibration).
    Perceive(slp::cli_perceive::PerceiveArgs),
    /// The Schunk LWA3 over CAN: emulate the modules, probe a bus, benchmark the driver.
    #[command(subcommand)]
    Can(slp::cli_can::CanCommand),
    /// Push one box K times with the full stack and learn its motion model: per push the
    /// estimates, their uncertainty and the prediction error of the model learned so far.
    Learn(slp::cli_learn::LearnArgs),
    /// Re-run the planner and perception on a `slp run --record` file and check that their
    /// outputs match the recording (exit 1 on a divergence, 2 for a bad file).
    Replay(slp::replay::ReplayArgs),
    /// Generated scenarios back to back with random injected faults, for M minutes: runs,
    /// successes, faults survived, missed deadlines, memory.
    Soak(slp::cli_soak::SoakArgs),
    /// Generate random scenario files (1-4 boxes, sizes 4-12 cm, friction 0.2-0.8, pushable
    /// starts and goals on the table).
    Gen(slp::cli_gen::GenArgs),
    /// Benchmarks (`slp bench ipc`, `slp bench loop`, `slp bench plan`).
    Bench {
        #[command(subcommand)]
        cmd: slp::cli_bench::BenchCommand,
    },
}

#[derive(clap::Args, Debug)]
struct TrackArgs {
    /// A scenario file, or the name of a built-in scenario.
    #[arg(long, default_value = "three-boxes")]
    scenario: String,
    /// Print one JSON object on stdout and nothing else.
    #[arg(long)]
    json: bool,
    /// Pace the control loop by the wall clock (default: lockstep with the simulator).
    #[arg(long)]
    realtime: bool,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// With --realtime: do not ask for SCHED_FIFO, mlockall and core pinning.
    #[arg(long)]
    no_rt: bool,
    /// With --realtime: sleep until this many microseconds before each deadline, then spin.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=100_000))]
    spin_us: u64,
    /// Which arm: the rapier simulator, or the Schunk LWA3 over CAN (see --can).
    #[arg(long, value_enum, default_value_t = BackendArg::Sim)]
    backend: BackendArg,
    /// With --backend lwa3: the CAN interface (e.g. can0), or `emulated` for the in-process
    /// module emulator.
    #[arg(long, default_value = "emulated")]
    can: String,
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    track: TrackArgs,
    /// Write report.json, start.png, final.png, paths.png and learning.png to this directory
    /// (default: slp-report/<scenario>).
    #[arg(long, value_name = "DIR")]
    report: Option<std::path::PathBuf>,
    /// Write no report directory.
    #[arg(long, conflicts_with = "report")]
    no_report: bool,
    /// Bring-up: one scripted push through the nodes (no camera, no planner), e.g. on a new arm
    /// with --backend lwa3.
    #[arg(long)]
    scripted: bool,
    /// Record every iceoryx2 message of the run to this MCAP file (replay it with `slp replay`).
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "scripted")]
    record: Option<std::path::PathBuf>,
    /// Inject a fault: NAME[:PARAM], several allowed (camera-drop, camera-noise,
    /// camera-occlude, knock, hal-stall, module-error, can-ack-lost, can-ack-late, can-corrupt,
    /// cpu-hog, bad-trajectory; see the README's operations section).
    /// With --scripted only the control node's faults apply (HAL, CAN, knock).
    #[arg(long = "fault", value_name = "NAME[:PARAM]", value_parser = parse_fault)]
    faults: Vec<slp::faults::FaultSpec>,
}

/// Refuses faults the run's backend cannot take (exit status 2), before anything starts.
fn check_faults(faults: &[slp::faults::FaultSpec], t: &TrackArgs, boxes: usize) -> bool {
    use slp::faults::Target;
    let target = match t.backend {
        BackendArg::Sim => Target::Sim { boxes },
        BackendArg::Lwa3 if t.can == "emulated" => Target::EmulatedLwa3,
        BackendArg::Lwa3 => Target::RealArm,
    };
    match slp::faults::check_target(faults, target) {
        Ok(()) => true,
        Err(e) => {
            eprintln!("slp: {e}");
            false
        }
    }
}

fn parse_fault(s: &str) -> Result<slp::faults::FaultSpec, String> {
    slp::faults::FaultSpec::parse(s).map_err(|e| e.why)
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum BackendArg {
    /// The rapier simulator.
    Sim,
    /// The Schunk LWA3 over CAN.
    Lwa3,
}

const EXIT_NOT_REACHED: u8 = 1;
const EXIT_BAD_INPUT: u8 = 2;
const EXIT_FAULT: u8 = 3;

fn run_track(args: &TrackArgs, is_run: bool, faults: &[slp::faults::FaultSpec]) -> ExitCode {
    let scenario = match Scenario::resolve(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("slp: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    if !check_faults(faults, args, scenario.boxes.len()) {
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    if is_run && !args.json {
        eprintln!(
            "slp run --scripted: one scripted push of box 0 of {} through the control node (no camera, no planner)",
            scenario.name
        );
    }
    let opts = track_options(args);
    let result = if is_run {
        let node_opts = slp::nodes::NodeOptions {
            faults: faults.to_vec(),
            ..slp::nodes::NodeOptions::for_run(opts.clone())
        };
        slp::nodes::run_threads(&scenario, &node_opts).map_err(anyhow::Error::from)
    } else {
        track(&scenario, &opts)
    };
    match result {
        Ok((report, summary)) => {
            if args.json {
                match serde_json::to_string_pretty(&report) {
                    Ok(s) => println!("{s}"),
                    Err(e) => {
                        eprintln!("slp: cannot encode the report: {e}");
                        return ExitCode::from(EXIT_FAULT);
                    }
                }
            } else {
                println!("scenario            {}", report.scenario);
                println!("backend             {}", report.backend);
                println!("pacing              {}", report.pacing);
                println!("pushed edge         {}", report.pushed_edge);
                println!(
                    "max tracking error  {:.3} mm",
                    report.max_tracking_error_m * 1e3
                );
                println!(
                    "min pusher height   {:.2} mm",
                    report.min_pusher_height_m * 1e3
                );
                if let (Some(d), Some(r)) = (report.box_displacement_m, report.box_rotation_rad) {
                    println!("box displacement    {:.1} mm", d * 1e3);
                    println!("box rotation        {:.2} deg", r.to_degrees());
                }
                println!("loop rate           {:.1} Hz", report.loop_rate_hz);
                println!("overruns            {}", report.overruns);
                println!(
                    "period error p99    {:.1} us (max {:.1} us)",
                    report.p99_period_error_us, report.max_period_error_us
                );
                println!(
                    "compute per tick    p50 {:.1} us, p99 {:.1} us, max {:.1} us (tick {})",
                    summary.compute.p50_us,
                    summary.compute.p99_us,
                    summary.compute.max_us,
                    summary.compute_max_tick
                );
                println!("time scale          {:.3}", report.time_scale);
                println!("sim time            {:.3} s", report.sim_time_s);
                println!("wall time           {:.3} s", report.wall_time_s);
                println!("real-time settings  {}", report.rt);
            }
            if let Some(fault) = &summary.fault {
                eprintln!("slp: {fault}");
                return ExitCode::from(EXIT_FAULT);
            }
            if summary.trajectories_done == 0 {
                eprintln!(
                    "slp: the push did not complete: {}",
                    summary
                        .last_rejection
                        .as_deref()
                        .unwrap_or("no trajectory finished")
                );
                return ExitCode::from(EXIT_NOT_REACHED);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slp: {e:#}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}

fn track_options(args: &TrackArgs) -> RigOptions {
    RigOptions {
        realtime: args.realtime,
        seed: args.seed,
        request_rt: !args.no_rt,
        spin_us: args.spin_us,
        backend: match args.backend {
            BackendArg::Sim => BackendSpec::Sim,
            BackendArg::Lwa3 => BackendSpec::Lwa3 {
                can: args.can.clone(),
            },
        },
    }
}

fn run_mission(args: &RunArgs) -> ExitCode {
    let t = &args.track;
    if t.backend != BackendArg::Sim {
        eprintln!(
            "slp: the mission needs the overhead camera, which only the simulator has here; on an LWA3 use `slp run --scripted --backend lwa3` (one push through the nodes) or `slp track --backend lwa3`"
        );
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    let scenario = match Scenario::resolve(&t.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("slp: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    if !check_faults(&args.faults, t, scenario.boxes.len()) {
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    let report_dir = if args.no_report {
        None
    } else {
        Some(args.report.clone().unwrap_or_else(|| {
            std::path::Path::new("slp-report").join(scenario.name.replace(['/', '\\'], "_"))
        }))
    };
    if let Some(dir) = &report_dir
        && let Err(e) = std::fs::create_dir_all(dir)
    {
        eprintln!(
            "slp: cannot create the report directory {}: {e}",
            dir.display()
        );
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    // With --json the report is the output: no node log lines, no progress.
    slp::nodes::set_quiet(t.json);
    if !t.json {
        eprintln!(
            "slp run: {} ({} boxes) in the simulator: calibrate, observe, plan, push, learn",
            scenario.name,
            scenario.boxes.len()
        );
    }
    let opts = slp::run::RunOptions {
        rig: track_options(t),
        progress: !t.json,
        report_dir: report_dir.clone(),
        record: args
            .record
            .as_deref()
            .map(|p| slp::record::RecordSpec::for_cli(p, &t.scenario)),
        faults: args.faults.clone(),
        ..slp::run::RunOptions::default()
    };
    match slp::run::run(&scenario, &opts) {
        Ok((report, outcome)) => {
            let mut report_failed = false;
            if let Some(dir) = &report_dir
                && let Err(e) = slp::run::write_report_dir(dir, &scenario, &report, &outcome)
            {
                // The run's result is still printed below: a report that could not be drawn
                // must not lose it.
                eprintln!("slp: writing the report to {}: {e:#}", dir.display());
                report_failed = true;
            }
            if t.json {
                match serde_json::to_string_pretty(&report) {
                    Ok(s) => println!("{s}"),
                    Err(e) => {
                        eprintln!("slp: cannot encode the report: {e}");
                        return ExitCode::from(EXIT_FAULT);
                    }
                }
            } else {
                print!("{}", slp::run::format_text(&report));
            }
            if report_failed {
                return ExitCode::from(EXIT_FAULT);
            }
            ExitCode::from(report.exit_code())
        }
        Err(e) => {
            eprintln!("slp: {e}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_BAD_INPUT } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match cli.command {
        Command::Run(args) if args.scripted => run_track(&args.track, true, &args.faults),
        Command::Run(args) => run_mission(&args),
        Command::Track(args) => run_track(&args, false, &[]),
        Command::Scenarios => {
            for name in Scenario::builtin_names() {
                match Scenario::builtin(name) {
                    Ok(s) => println!(
                        "{name:<14} {} box(es), {} hinge(s)",
                        s.boxes.len(),
                        s.hinges.len()
                    ),
                    Err(e) => println!("{name:<14} INVALID: {e}"),
                }
            }
            ExitCode::SUCCESS
        }
        Command::Node { which } => slp::nodes::node_main(&which),
        Command::Bench { cmd } => slp::cli_bench::run(cmd),
        Command::Gen(args) => slp::cli_gen::run(&args),
        Command::Soak(args) => slp::cli_soak::run_soak(&args),
        Command::Learn(args) => slp::cli_learn::run(&args),
        Command::Replay(args) => slp::replay::run(&args),
        Command::Can(c) => slp::cli_can::run(c),
        Command::Perceive(args) => slp::cli_perceive::run(&args),
        Command::Check { file } => match Scenario::load(&file) {
            Ok(s) => {
                println!(
                    "{}: ok ({} box(es), {} hinge(s))",
                    file.display(),
                    s.boxes.len(),
                    s.hinges.len()
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("slp: {e}");
                ExitCode::from(EXIT_BAD_INPUT)
            }
        },
    }
}
