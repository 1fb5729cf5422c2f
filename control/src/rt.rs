//! Real-time setup of the calling thread: SCHED_FIFO, locked memory, a pinned core and 1 ns timer
//! slack, each where the OS permits, with a report of what was granted.

use serde::Serialize;

/// What to ask the OS for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1-99), or `None` to stay SCHED_OTHER.
    pub fifo_priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults in the loop.
    pub lock_memory: bool,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
}

impl RtRequest {
    /// Everything: FIFO priority 80, locked memory, the last CPU.
    #[must_use]
    pub fn full() -> Self {
        let cpus = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        Self {
            fifo_priority: Some(80),
            lock_memory: true,
            cpu: Some(cpus - 1),
        }
    }

    /// Nothing: an ordinary thread (lockstep simulation, tests).
    #[must_use]
    pub fn none() -> Self {
        Self {
            fifo_priority: None,
            lock_memory: false,
            cpu: None,
        }
    }
}

/// What the OS granted. Each field is `None` when not requested, or the outcome.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize)]
pub struct RtReport {
    /// SCHED_FIFO: `Ok(priority)` or the OS error.
    pub fifo: Option<Result<i32, String>>,
    /// mlockall.
    pub memory_locked: Option<Result<(), String>>,
    /// CPU pinning.
    pub pinned_cpu: Option<Result<usize, String>>,
    /// Timer slack set to 1 ns.
    pub timer_slack_1ns: bool,
}

impl RtReport {
    /// One line for the log: what was granted and what was refused.
    #[must_use]
    pub fn summary(&self) -> String {
        fn part<T: core::fmt::Debug>(name: &str, r: &Option<Result<T, String>>) -> String {
            match r {
                None => format!("{name}: not requested"),
                Some(Ok(v)) => format!("{name}: ok ({v:?})"),
                Some(Err(e)) => format!("{name}: refused ({e})"),
            }
        }
        format!(
            "{}; {}; {}; timer slack 1 ns: {}",
            part("SCHED_FIFO", &self.fifo),
            part("mlockall", &self.memory_locked),
            part("pinning", &self.pinned_cpu),
            if self.timer_slack_1ns { "ok" } else { "no" }
        )
    }
}

fn os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Applies `req` to the calling thread. Never fails: what is refused is reported.
#[must_use]
pub fn configure_current_thread(req: &RtRequest) -> RtReport {
    let mut report = RtReport::default();
    if req.lock_memory {
        // SAFETY: plain syscall without pointers.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        report.memory_locked = Some(if rc == 0 { Ok(()) } else { Err(os_error()) });
    }
    if let Some(cpu) = req.cpu {
        // SAFETY: `set` is a zeroed, properly sized cpu_set_t on our stack.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &raw const set)
        };
        report.pinned_cpu = Some(if rc == 0 { Ok(cpu) } else { Err(os_error()) });
    }
    if let Some(priority) = req.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `param` is a valid sched_param; 0 means the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &raw const param) };
        report.fifo = Some(if rc == 0 {
            Ok(priority)
        } else {
            Err(os_error())
        });
    }
    // SAFETY: PR_SET_TIMERSLACK takes an integer argument.
    report.timer_slack_1ns = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64) } == 0;
    report
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC`: an absolute `clock_nanosleep` to `spin_ns`
/// before the deadline, then a busy-wait. Absolute deadlines do not drift.
///
/// # Real-time
/// One `clock_nanosleep` syscall, then vDSO clock reads; no allocation.
pub fn sleep_until_ns(deadline_ns: u64, spin_ns: u64) {
    let wake = deadline_ns.saturating_sub(spin_ns);
    let ts = libc::timespec {
        tv_sec: (wake / 1_000_000_000) as libc::time_t,
        tv_nsec: (wake % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &raw const ts,
                core::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            break;
        }
    }
    while slp_hal::MonotonicClock::read_ns() < deadline_ns {
        core::hint::spin_loop();
    }
}
