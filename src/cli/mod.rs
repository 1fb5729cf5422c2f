//! The command-line layer: one file per command (arguments, printing, exit codes, pictures),
//! over the runtime layer (`crate::runtime`), which never depends on it.
//!
//! Exit status: 0 success, 1 goal not reached, 2 bad input, 3 hardware or runtime fault.

pub mod bench;
pub mod can;
pub mod generate;
pub mod learn;
pub mod learn_from;
pub mod logging;
pub mod node;
pub mod perceive;
pub mod plan;
pub mod plot;
pub mod pushes_png;
pub mod replay;
pub mod report_png;
pub mod run;
pub mod sim;
pub mod soak;
pub mod survey;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use slp_sim::scenario::{LabScenario, Scenario};

use crate::runtime::config::StackConfig;

/// Exit status: the goal was not reached.
pub const EXIT_NOT_REACHED: u8 = 1;
/// Exit status: bad input (arguments, files).
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit status: a hardware or runtime fault.
pub const EXIT_FAULT: u8 = 3;
/// Exit status of a command stopped by SIGINT (130) or SIGTERM (143): this plus the signal's
/// number, as a shell reports a process that a signal ended, but given after the command's
/// orderly stop (the arm halted, the nodes stopped, the report printed).
pub const EXIT_SIGNAL_BASE: u8 = 128;

/// `code`, unless a SIGINT or SIGTERM asked the process to stop: then [`EXIT_SIGNAL_BASE`] plus
/// that signal's number, whatever the command made of the stop (a stopped mission's report says
/// `stopped`).
#[must_use]
pub fn exit_after_signal(code: ExitCode, signal: Option<i32>) -> ExitCode {
    signal
        .and_then(|s| u8::try_from(s).ok())
        .and_then(|s| s.checked_add(EXIT_SIGNAL_BASE))
        .map_or(code, ExitCode::from)
}

/// The exit status of a mission that ended with `stop` (`slp run` and `slp node planner
/// --mission` alike): 0 when it succeeded, [`EXIT_FAULT`] when a fault or a stop request ended
/// it (or the control loop faulted), otherwise [`EXIT_NOT_REACHED`].
#[must_use]
pub fn mission_exit_code(
    stop: &slp_planner::executor::StopReason,
    success: bool,
    control_faulted: bool,
) -> u8 {
    use slp_planner::executor::StopReason;
    match (stop, success) {
        (_, true) => 0,
        (StopReason::Fault { .. } | StopReason::Stopped { .. }, _) => EXIT_FAULT,
        _ if control_faulted => EXIT_FAULT,
        _ => EXIT_NOT_REACHED,
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "slp",
    version,
    about = "Simultaneous learning and planning: push boxes with a Schunk LWA3"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// More diagnostics on stderr: -v debug, -vv trace (and iceoryx2's warnings, info, debug).
    /// `RUST_LOG` (e.g. `RUST_LOG=slp::planner=debug`), when set, decides instead.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Fewer diagnostics: -q warnings and errors only, -qq errors only.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    quiet: u8,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the mission on a scenario in the simulator: calibrate the camera, then observe, plan,
    /// push and learn until every box is at its goal (control, perception and planner nodes over
    /// iceoryx2).
    Run(run::RunArgs),
    /// One scripted push with the real control stack: approach, descend, push 5 cm, retreat.
    Track(run::TrackArgs),
    /// List the built-in scenarios.
    Scenarios,
    /// Validate a scenario file (or with --lab a lab file): exit 0, or 2 with the error (field
    /// and line) on stderr.
    Check {
        /// The scenario file.
        file: std::path::PathBuf,
        /// Check it as a lab file: each box's start, mass and friction may be left out (what
        /// `slp run --lab` reads).
        #[arg(long)]
        lab: bool,
    },
    /// The stack's configuration file (`--config FILE` of `slp run`, `track`, `node`, `learn`
    /// and `survey`): print every key at its default with its documentation, or check a file.
    Config {
        /// Write a complete configuration file of the defaults, every key documented, on stdout.
        #[arg(long, conflicts_with = "check", required_unless_present = "check")]
        print_defaults: bool,
        /// Check a configuration file: exit 0, or 2 with the error (key and line) on stderr.
        #[arg(long, value_name = "FILE")]
        check: Option<std::path::PathBuf>,
    },
    /// Run one node of the stack (control, planner or perception) in this process; the others
    /// run in their own, linked by iceoryx2 under slp/<instance>/.
    Node {
        #[command(subcommand)]
        which: node::NodeCommand,
    },
    /// Calibrate the overhead camera with the arm, identify the boxes and compare with the
    /// simulator's truth (or run on an image file with a saved calibration).
    Perceive(perceive::PerceiveArgs),
    /// The Schunk LWA3 over CAN: emulate the modules, probe a bus, benchmark the driver.
    #[command(subcommand)]
    Can(can::CanCommand),
    /// The simulated lab as its own process: a scenario's world as LWA3 modules on a CAN
    /// interface and its camera's frames, for a mission run as on a lab machine.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Push one box K times with the full stack and learn its motion model: per push the
    /// estimates, their uncertainty and the prediction error of the model learned so far.
    Learn(learn::LearnArgs),
    /// Re-run the planner and perception on a `slp run --record` file and check that their
    /// outputs match the recording (exit 1 on a divergence, 2 for a bad file).
    Replay(replay::ReplayArgs),
    /// Generated scenarios back to back with random injected faults, for M minutes: runs,
    /// successes, faults survived, missed deadlines, memory.
    Soak(soak::SoakArgs),
    /// Generate random scenario files (1-4 boxes, sizes 4-12 cm, friction 0.2-0.8, pushable
    /// starts and goals on the table; --wide for a held-out distribution, --touching for
    /// boxes that start in contact).
    Gen(generate::GenArgs),
    /// Run the mission on a set of scenarios (a directory's `*.toml`, or generated with
    /// --gen), one `slp run` process each, several at once, and print a table: solved or why
    /// not, pushes, replans, wall time, and a summary.
    Survey(survey::SurveyArgs),
    /// Benchmarks (`slp bench ipc`, `slp bench loop`, `slp bench plan`).
    Bench {
        #[command(subcommand)]
        cmd: bench::BenchCommand,
    },
}

/// Prints `report` on stdout as pretty JSON; when it cannot be encoded, says so on stderr and
/// gives the fault exit status.
///
/// # Errors
/// The exit status to return when the report cannot be encoded.
pub fn print_json(report: &impl serde::Serialize) -> Result<(), ExitCode> {
    match serde_json::to_string_pretty(report) {
        Ok(s) => {
            println!("{s}");
            Ok(())
        }
        Err(e) => {
            eprintln!("slp: cannot encode the report: {e}");
            Err(ExitCode::from(EXIT_FAULT))
        }
    }
}

/// `slp check [--lab] FILE`.
fn check(file: &std::path::Path, lab: bool) -> ExitCode {
    let summary = if lab {
        LabScenario::load(file).map(|s| {
            let starts = s.boxes.iter().filter(|b| b.start.is_some()).count();
            format!("lab file, {} box(es), {starts} with a start", s.boxes.len())
        })
    } else {
        Scenario::load(file)
            .map(|s| format!("{} box(es), {} hinge(s)", s.boxes.len(), s.hinges.len()))
    };
    match summary {
        Ok(summary) => {
            println!("{}: ok ({summary})", file.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slp: {e}");
            ExitCode::from(EXIT_BAD_INPUT)
        }
    }
}

/// `slp config --check FILE`.
fn check_config(file: &std::path::Path) -> ExitCode {
    match StackConfig::load(file) {
        Ok(cfg) => {
            let changed = changed_keys(&cfg);
            println!(
                "{}: ok ({} key(s) off their defaults{}{})",
                file.display(),
                changed.len(),
                if changed.is_empty() { "" } else { ": " },
                changed.join(", ")
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slp: {e}");
            ExitCode::from(EXIT_BAD_INPUT)
        }
    }
}

/// The `section.key`s of `cfg` that differ from the defaults.
fn changed_keys(cfg: &StackConfig) -> Vec<String> {
    let (Ok(serde_json::Value::Object(now)), Ok(serde_json::Value::Object(default))) = (
        serde_json::to_value(cfg),
        serde_json::to_value(StackConfig::default()),
    ) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (section, values) in &now {
        let (Some(values), Some(defaults)) = (values.as_object(), default[section].as_object())
        else {
            continue;
        };
        for (key, v) in values {
            if defaults.get(key) != Some(v) {
                out.push(format!("{section}.{key}"));
            }
        }
    }
    out
}

/// `--config FILE` of the commands that run the stack.
///
/// # Errors
/// The file's error (its line and key), as clap prints it.
pub(crate) fn parse_config(s: &str) -> Result<Box<StackConfig>, String> {
    StackConfig::load(std::path::Path::new(s))
        .map(Box::new)
        .map_err(|e| e.to_string())
}

/// Parses the command line and runs the command: what the `slp` binary does.
#[must_use]
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_BAD_INPUT } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    logging::init(cli.verbose, cli.quiet);
    let code = match cli.command {
        Command::Run(args) if args.scripted => run::run_track(&args.track, true, &args.faults),
        Command::Run(args) => run::run_mission(&args),
        Command::Track(args) => run::run_track(&args, false, &[]),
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
        Command::Node { which } => node::node_main(&which),
        Command::Bench { cmd } => bench::run(cmd),
        Command::Gen(args) => generate::run(&args),
        Command::Soak(args) => soak::run_soak(&args),
        Command::Survey(args) => survey::run(&args),
        Command::Learn(args) => learn::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Can(c) => can::run(c),
        Command::Sim(c) => sim::run(&c),
        Command::Perceive(args) => perceive::run(&args),
        Command::Check { file, lab } => check(&file, lab),
        Command::Config {
            print_defaults: _,
            check: Some(file),
        } => check_config(&file),
        Command::Config { .. } => {
            print!("{}", StackConfig::defaults_toml());
            ExitCode::SUCCESS
        }
    };
    exit_after_signal(code, crate::runtime::ipc::shutdown::signal_received())
}

#[cfg(test)]
mod tests {
    use super::*;
    use slp_planner::executor::StopReason;

    /// SIGINT and SIGTERM give 130 and 143 whatever the command made of the stop; without a
    /// signal the command's own status stands, and so it does for a number that cannot be one.
    #[test]
    fn a_command_stopped_by_sigint_or_sigterm_exits_130_or_143() {
        let fault = ExitCode::from(EXIT_FAULT);
        assert_eq!(
            exit_after_signal(fault, Some(libc::SIGINT)),
            ExitCode::from(130)
        );
        assert_eq!(
            exit_after_signal(ExitCode::SUCCESS, Some(libc::SIGTERM)),
            ExitCode::from(143)
        );
        assert_eq!(exit_after_signal(fault, None), fault);
        assert_eq!(exit_after_signal(fault, Some(200)), fault);
        assert_eq!(exit_after_signal(fault, Some(-1)), fault);
    }

    /// `slp run` and `slp node planner --mission` give a mission the same status: a fault or a
    /// stop is 3 whichever process reports it, a goal not reached 1.
    #[test]
    fn a_mission_ended_by_a_fault_exits_3_from_either_command() {
        let fault = StopReason::Fault {
            message: "perception is gone".into(),
        };
        assert_eq!(mission_exit_code(&fault, false, false), EXIT_FAULT);
        let stopped = StopReason::Stopped {
            message: "SIGTERM".into(),
        };
        assert_eq!(mission_exit_code(&stopped, false, false), EXIT_FAULT);
        assert_eq!(
            mission_exit_code(&StopReason::PushBudget, false, false),
            EXIT_NOT_REACHED
        );
        assert_eq!(
            mission_exit_code(&StopReason::PushBudget, false, true),
            EXIT_FAULT
        );
        assert_eq!(
            mission_exit_code(&StopReason::LostBox { id: 2 }, false, false),
            EXIT_NOT_REACHED
        );
        assert_eq!(mission_exit_code(&StopReason::Success, true, false), 0);
    }
}
