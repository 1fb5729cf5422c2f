//! The stack's diagnostics: `tracing` events with a target per node (`slp::control`,
//! `slp::perception`, `slp::planner`, ...), iceoryx2's own log forwarded to target `iceoryx2`,
//! and the quiet switch of commands whose stdout is a report (`--json`).
//!
//! The runtime only emits; the binary decides where events go (`cli::logging`, filtered by
//! `RUST_LOG`, `-v` and `-q`). Nothing here is called from the control thread's loop: its
//! events are counted into its summary and reported by the io thread after the fact.

use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};

use iceoryx2_log::{Log, LogLevel};

/// An info line of a node (or a command), target `slp::<node>`: `node_log!("planner", "x {}",
/// y)`.
macro_rules! node_log {
    ($node:literal, $($arg:tt)+) => {
        ::tracing::info!(target: concat!("slp::", $node), $($arg)+)
    };
}
pub(crate) use node_log;

/// Whether the nodes' info lines are suppressed (`slp run --json`: the report is the output).
static QUIET: AtomicBool = AtomicBool::new(false);

/// The nodes' targets, which [`set_quiet`] silences.
const NODE_TARGETS: [&str; 3] = ["slp::control", "slp::perception", "slp::planner"];

/// Suppresses (or restores) the nodes' info lines in this process (their warnings and errors
/// still show, and so do the commands' own lines, such as the recorder's summary).
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// Whether [`set_quiet`] silences an info-or-lower event of `target` now.
#[must_use]
pub fn quieted(target: &str) -> bool {
    QUIET.load(Ordering::Relaxed) && NODE_TARGETS.contains(&target)
}

/// iceoryx2's log level when `IOX2_LOG_LEVEL` does not say: errors only unless the binary asks
/// for more (iceoryx2 warns about its missing configuration file otherwise).
static ICEORYX2_LEVEL: AtomicU8 = AtomicU8::new(LogLevel::Error as u8);

/// Sets the level iceoryx2 logs at from now on ([`apply_iceoryx2_level`]), unless
/// `IOX2_LOG_LEVEL` says otherwise.
pub fn set_iceoryx2_level(level: LogLevel) {
    ICEORYX2_LEVEL.store(level as u8, Ordering::Relaxed);
    apply_iceoryx2_level();
}

/// Gives iceoryx2 its log level (`IOX2_LOG_LEVEL` from the environment, else the one set with
/// [`set_iceoryx2_level`], else errors only); called before each node is created.
pub fn apply_iceoryx2_level() {
    let level = match ICEORYX2_LEVEL.load(Ordering::Relaxed) {
        0 => LogLevel::Trace,
        1 => LogLevel::Debug,
        2 => LogLevel::Info,
        3 => LogLevel::Warn,
        4 => LogLevel::Error,
        _ => LogLevel::Fatal,
    };
    iceoryx2_log::set_log_level_from_env_or(level);
}

/// iceoryx2's log as `tracing` events of target `iceoryx2`.
struct ToTracing;

impl Log for ToTracing {
    fn log(&self, level: LogLevel, origin: core::fmt::Arguments, message: core::fmt::Arguments) {
        match level {
            LogLevel::Trace => tracing::trace!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Debug => tracing::debug!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Info => tracing::info!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Warn => tracing::warn!(target: "iceoryx2", "{origin}: {message}"),
            LogLevel::Error | LogLevel::Fatal => {
                tracing::error!(target: "iceoryx2", "{origin}: {message}");
            }
        }
    }
}

/// Routes iceoryx2's log into `tracing` (once per process; later calls change nothing).
/// Returns whether this call installed it.
pub fn route_iceoryx2_to_tracing() -> bool {
    static LOGGER: ToTracing = ToTracing;
    iceoryx2_log::set_logger(&LOGGER)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--json` silences the nodes' lines only: the recorder's summary (`slp::run`) and the other
    /// commands' lines still show, as they did before the stack logged through `tracing`.
    #[test]
    fn regression_the_json_quiet_switch_keeps_the_recorders_summary() {
        set_quiet(true);
        let quiet = (
            quieted("slp::planner"),
            quieted("slp::control"),
            quieted("slp::run"),
        );
        set_quiet(false);
        assert_eq!(quiet, (true, true, false));
        assert!(!quieted("slp::planner"));
    }
}
