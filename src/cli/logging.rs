//! Where the stack's `tracing` events go: stderr, one line each, `slp <node>: message` for
//! information and `slp <node> LEVEL: message` otherwise; filtered by `RUST_LOG` when it is set
//! (`RUST_LOG=slp::planner=debug`), else by `-v` and `-q`. iceoryx2's own log comes through the
//! same filter as target `iceoryx2` (errors only by default).

use std::fmt;

use iceoryx2_log::LogLevel;
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::filter::{DynFilterFn, EnvFilter};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::util::SubscriberInitExt;

/// One line per event: `slp planner: ...`, `slp planner WARN: ...`, `iceoryx2 ERROR: ...`.
struct Line;

impl<S, N> FormatEvent<S, N> for Line
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        let meta = event.metadata();
        let target = meta.target();
        match target.strip_prefix("slp::") {
            Some(node) => write!(writer, "slp {node}")?,
            None => write!(writer, "{target}")?,
        }
        if *meta.level() != Level::INFO {
            write!(writer, " {}", meta.level())?;
        }
        write!(writer, ": ")?;
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// The filter of `-v` (`verbose` times) and `-q` (`quiet` times) when `RUST_LOG` is not set:
/// the stack's targets at info (warn, error with `-q`, `-qq`; debug, trace with `-v`, `-vv`),
/// iceoryx2 errors only (warnings with `-v`, info with `-vv`, debug with `-vvv`).
fn directives(verbose: u8, quiet: u8) -> (String, LogLevel) {
    let v = i16::from(verbose) - i16::from(quiet);
    let level = match v {
        i16::MIN..=-2 => "error",
        -1 => "warn",
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let (iox, iox_level) = match v {
        i16::MIN..=0 => ("error", LogLevel::Error),
        1 => ("warn", LogLevel::Warn),
        2 => ("info", LogLevel::Info),
        _ => ("debug", LogLevel::Debug),
    };
    (format!("{level},iceoryx2={iox}"), iox_level)
}

/// Installs the subscriber for this process (once; a second call changes nothing) and routes
/// iceoryx2's log into it.
pub fn init(verbose: u8, quiet: u8) {
    let (filter, iox_level) = match std::env::var("RUST_LOG") {
        Ok(spec) if !spec.trim().is_empty() => {
            // iceoryx2 formats only what its own level lets through: as much as the spec may
            // want, when it names iceoryx2.
            let iox = if spec.contains("iceoryx2") {
                LogLevel::Trace
            } else {
                LogLevel::Error
            };
            (
                EnvFilter::try_new(&spec).unwrap_or_else(|e| {
                    eprintln!("slp: RUST_LOG={spec} is not a filter ({e}); using info");
                    EnvFilter::new("info,iceoryx2=error")
                }),
                iox,
            )
        }
        _ => {
            let (d, iox) = directives(verbose, quiet);
            (EnvFilter::new(d), iox)
        }
    };
    // `set_quiet` (a command whose stdout is its report) silences the nodes' information,
    // asked again at every event: it changes after the subscriber is installed.
    let not_quieted = DynFilterFn::new(|meta, _| {
        !(*meta.level() >= Level::INFO && crate::runtime::logs::quieted(meta.target()))
    });
    let layer = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .event_format(Line)
        .with_filter(not_quieted)
        .with_filter(filter);
    if tracing_subscriber::registry()
        .with(layer)
        .try_init()
        .is_ok()
    {
        crate::runtime::logs::route_iceoryx2_to_tracing();
    }
    crate::runtime::logs::set_iceoryx2_level(iox_level);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verbosity_moves_both_levels_and_quiet_moves_them_back() {
        assert_eq!(
            directives(0, 0),
            ("info,iceoryx2=error".into(), LogLevel::Error)
        );
        assert_eq!(
            directives(1, 0),
            ("debug,iceoryx2=warn".into(), LogLevel::Warn)
        );
        assert_eq!(
            directives(2, 0),
            ("trace,iceoryx2=info".into(), LogLevel::Info)
        );
        assert_eq!(
            directives(5, 0),
            ("trace,iceoryx2=debug".into(), LogLevel::Debug)
        );
        assert_eq!(
            directives(0, 1),
            ("warn,iceoryx2=error".into(), LogLevel::Error)
        );
        assert_eq!(
            directives(0, 3),
            ("error,iceoryx2=error".into(), LogLevel::Error)
        );
        assert_eq!(directives(1, 1), directives(0, 0));
    }
}
