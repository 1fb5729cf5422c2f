//! Orderly shutdown: SIGINT and SIGTERM set a process-wide flag that every node polls; a
//! [`Shutdown`] handle adds a flag of its own so one stack can be stopped without a signal (tests
//! run several stacks in one process).
//!
//! A signal that comes [`KILL_AFTER_NS`] (one second) or more after the first kills the process
//! the default way, should a node hang; one that comes sooner is the same request again and is
//! absorbed. That matters under `timeout(1)`, which sends its TERM to the child and then to the
//! child's whole process group, so the child gets two TERMs microseconds apart: a handler that
//! reset itself on the first (`SA_RESETHAND`) was killed by the second before it wrote its report.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicI64, Ordering};

static SIGNALLED: AtomicBool = AtomicBool::new(false);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);
/// `CLOCK_MONOTONIC` nanoseconds of the first signal; `NO_SIGNAL_YET` before it.
static FIRST_SIGNAL_NS: AtomicI64 = AtomicI64::new(NO_SIGNAL_YET);
const NO_SIGNAL_YET: i64 = i64::MIN;

/// How long after the first signal a further one kills instead of repeating the request.
pub const KILL_AFTER_NS: i64 = 1_000_000_000;

/// Whether a signal at `now_ns` kills, the first having come at `first_ns` (monotonic clock).
#[must_use]
pub const fn repeat_kills(first_ns: i64, now_ns: i64) -> bool {
    now_ns.saturating_sub(first_ns) >= KILL_AFTER_NS
}

fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write; CLOCK_MONOTONIC always exists on Linux.
    // clock_gettime is async-signal-safe (POSIX.1-2008).
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &raw mut ts);
    }
    ts.tv_sec
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec)
}

extern "C" fn on_signal(sig: libc::c_int) {
    // Only async-signal-safe work here: clock_gettime, atomics, and for a late repeat sigaction
    // and raise.
    let now = monotonic_ns();
    LAST_SIGNAL.store(sig, Ordering::SeqCst);
    SIGNALLED.store(true, Ordering::SeqCst);
    if let Err(first) =
        FIRST_SIGNAL_NS.compare_exchange(NO_SIGNAL_YET, now, Ordering::SeqCst, Ordering::SeqCst)
        && repeat_kills(first, now)
    {
        // SAFETY: restoring the default disposition and re-raising: the signal is blocked while
        // its handler runs, so it is delivered, and kills, when the handler returns.
        unsafe {
            let mut act: libc::sigaction = std::mem::zeroed();
            act.sa_sigaction = libc::SIG_DFL;
            libc::sigemptyset(&raw mut act.sa_mask);
            libc::sigaction(sig, &raw const act, std::ptr::null_mut());
            libc::raise(sig);
        }
    }
}

/// Installs the SIGINT / SIGTERM handlers (idempotent).
///
/// # Errors
/// The OS error when `sigaction` fails.
pub fn install_signal_handlers() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction is a valid value; we set the handler, and the handler only
        // does async-signal-safe work.
        unsafe {
            let mut act: libc::sigaction = std::mem::zeroed();
            act.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&raw mut act.sa_mask);
            if libc::sigaction(sig, &raw const act, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
    }
    Ok(())
}

/// The signal that requested the shutdown, if any (2 = SIGINT, 15 = SIGTERM).
#[must_use]
pub fn signal_received() -> Option<i32> {
    match LAST_SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// A shutdown flag: set by a signal (for every handle in the process) or by [`Shutdown::request`]
/// (for this handle and its clones).
///
/// # Real-time
/// [`Shutdown::is_requested`] is two atomic loads.
#[derive(Debug, Clone, Default)]
pub struct Shutdown {
    local: Arc<AtomicBool>,
}

impl Shutdown {
    /// A new flag, not set.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks every holder of this handle to shut down.
    pub fn request(&self) {
        self.local.store(true, Ordering::SeqCst);
    }

    /// Whether a shutdown was requested, by a signal or by [`Shutdown::request`].
    #[must_use]
    pub fn is_requested(&self) -> bool {
        SIGNALLED.load(Ordering::Relaxed) || self.local.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_repeat_a_second_or_more_after_the_first_kills() {
        let first = 5_000_000_000;
        assert!(!repeat_kills(first, first));
        assert!(!repeat_kills(first, first + 20_000));
        assert!(!repeat_kills(first, first + KILL_AFTER_NS - 1));
        assert!(repeat_kills(first, first + KILL_AFTER_NS));
        assert!(repeat_kills(first, first + 30 * KILL_AFTER_NS));
        // A clock that reads earlier (it cannot, it is monotonic) does not kill.
        assert!(!repeat_kills(first, first - 1));
    }

    #[test]
    fn the_monotonic_clock_moves_forward() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a, "{a} {b}");
    }
}
