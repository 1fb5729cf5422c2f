//! `slp replay`'s command line: its arguments, its terminal report and its exit status.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::runtime::replay::{Part, ReplayError, ReplayReport, replay};

/// Exit status: an output differs from the recording.
pub const EXIT_DIVERGED: u8 = 1;
/// Exit status: the file is not a readable slp recording.
pub const EXIT_BAD_FILE: u8 = 2;
/// Exit status: the replay could not run (services, threads).
pub const EXIT_FAILED: u8 = 3;

/// `slp replay` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct ReplayArgs {
    /// The recording (`slp run --record FILE.mcap`).
    pub file: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Replay only one node.
    #[arg(long, value_enum, default_value_t = Part::Both)]
    pub only: Part,
    /// The scenario file, when the recording names a file it does not hold (checked against the
    /// recorded scenario).
    #[arg(long, value_name = "FILE|NAME")]
    pub scenario: Option<String>,
}

/// The terminal form of a report.
#[must_use]
pub fn format_text(r: &ReplayReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "replay of {} ({}, {} messages{})",
        r.file.display(),
        r.scenario,
        r.messages,
        match r.recorded_lost {
            Some(0) => ", none lost in recording".to_owned(),
            Some(n) => format!(", WARNING: {n} lost in recording"),
            None => ", no recorder summary (cut short?)".to_owned(),
        }
    );
    for p in [&r.perception, &r.planner].into_iter().flatten() {
        let _ = writeln!(
            out,
            "{:<11} {} outputs compared, {} recorded inputs published, {:.1} s: {}",
            p.part,
            p.compared,
            p.published,
            p.wall_s,
            if p.divergence.is_none() {
                "MATCH"
            } else {
                "DIVERGED"
            }
        );
        let _ = writeln!(out, "{:<11} {}", "", p.result);
        if let Some(d) = &p.divergence {
            let _ = writeln!(
                out,
                "{:<11} first divergence: {} (recorded message {}, {})",
                "",
                d.what,
                d.index.map_or("-".to_owned(), |i| i.to_string()),
                d.topic
            );
            for f in &d.fields {
                let _ = writeln!(
                    out,
                    "{:<13} {}: recorded {}, replayed {}",
                    "", f.field, f.recorded, f.replayed
                );
            }
        }
    }
    let _ = writeln!(out, "{}", if r.matched { "MATCH" } else { "DIVERGED" });
    out
}

/// `slp replay`.
#[must_use]
pub fn run(args: &ReplayArgs) -> ExitCode {
    crate::runtime::nodes::set_quiet(true);
    match replay(&args.file, args.only, args.scenario.as_deref()) {
        Ok(r) => {
            if args.json {
                if let Err(code) = crate::cli::print_json(&r) {
                    return code;
                }
            } else {
                print!("{}", format_text(&r));
            }
            if r.matched {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_DIVERGED)
            }
        }
        Err(e @ ReplayError::BadFile { .. }) => {
            eprintln!("slp replay: {e}");
            ExitCode::from(EXIT_BAD_FILE)
        }
        Err(e) => {
            eprintln!("slp replay: {e}");
            ExitCode::from(EXIT_FAILED)
        }
    }
}
