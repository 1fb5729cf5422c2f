//! Orderly shutdown: SIGINT and SIGTERM set a process-wide flag that every node polls; a
//! [`Shutdown`] handle adds a flag of its own so one stack can be stopped without a signal (tests
//! run several stacks in one process).
//!
//! The handlers are installed with `SA_RESETHAND`: a second Ctrl-C kills the process the default
//! way, should a node hang.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static SIGNALLED: AtomicBool = AtomicBool::new(false);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // Only async-signal-safe work here: two atomic stores.
    LAST_SIGNAL.store(sig, Ordering::SeqCst);
    SIGNALLED.store(true, Ordering::SeqCst);
}

/// Installs the SIGINT / SIGTERM handlers (idempotent).
///
/// # Errors
/// The OS error when `sigaction` fails.
pub fn install_signal_handlers() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction is a valid value; we set the handler and flags, and the
        // handler only stores atomics (async-signal-safe).
        unsafe {
            let mut act: libc::sigaction = std::mem::zeroed();
            act.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            act.sa_flags = libc::SA_RESETHAND;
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
