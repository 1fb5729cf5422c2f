//! `slp`: the command-line entry point.
//!
//! Exit status: 0 success, 1 goal not reached, 2 bad input, 3 hardware or runtime fault.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use slp::track::{TrackOptions, track};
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
    /// Run the mission on a scenario in the simulator (today: the scripted push of `track`; the
    /// planner arrives with its issue).
    Run(TrackArgs),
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
    /// Latency benchmarks (`slp bench ipc`, `slp bench loop`).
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

fn run_track(args: &TrackArgs, is_run: bool) -> ExitCode {
    let scenario = match Scenario::resolve(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("slp: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    if is_run && !args.json {
        eprintln!(
            "slp run: control, planner and perception nodes over iceoryx2; the planner is still the scripted push of `slp track` (box 0 of {}) and perception publishes nothing yet",
            scenario.name
        );
    }
    let opts = TrackOptions {
        realtime: args.realtime,
        seed: args.seed,
        request_rt: !args.no_rt,
        spin_us: args.spin_us,
        backend: match args.backend {
            BackendArg::Sim => slp::track::TrackBackend::Sim,
            BackendArg::Lwa3 => slp::track::TrackBackend::Lwa3 {
                can: args.can.clone(),
            },
        },
    };
    let result = if is_run {
        slp::nodes::run_threads(&scenario, &slp::nodes::NodeOptions::for_run(opts.clone()))
            .map_err(anyhow::Error::from)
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
        Command::Run(args) => run_track(&args, true),
        Command::Track(args) => run_track(&args, false),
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
