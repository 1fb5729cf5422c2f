//! Clocks. Time enters slp only through a [`Clock`], so lockstep simulation runs faster than real
//! time and repeats bit for bit.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::TimestampNs;

/// A monotonic source of nanosecond timestamps.
///
/// # Real-time
/// `now_ns` must not allocate, lock or block.
pub trait Clock: Send {
    /// Nanoseconds since the clock's epoch. Never decreases.
    fn now_ns(&self) -> TimestampNs;

    /// True when the clock is driven by a simulator rather than by the wall: such a clock does
    /// not advance while the caller sleeps, so pacing by it makes no sense.
    fn is_simulated(&self) -> bool {
        false
    }
}

/// The wall clock: `CLOCK_MONOTONIC`, read with `clock_gettime` (a vDSO call, no syscall on x86).
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// Reads `CLOCK_MONOTONIC` in nanoseconds.
    #[must_use]
    pub fn read_ns() -> TimestampNs {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
        unsafe {
            libc::clock_gettime(libc::CLOCK_MONOTONIC, &raw mut ts);
        }
        // tv_sec and tv_nsec are non-negative for CLOCK_MONOTONIC.
        (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> TimestampNs {
        Self::read_ns()
    }
}

/// A simulated clock: a shared counter advanced by the simulator, one physics step at a time.
/// Clones share the same time.
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    now: Arc<AtomicU64>,
}

impl SimClock {
    /// A clock at time zero.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Advances the clock by `dt_ns`. Called by the simulator after each physics step.
    pub fn advance_ns(&self, dt_ns: TimestampNs) {
        self.now.fetch_add(dt_ns, Ordering::AcqRel);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> TimestampNs {
        self.now.load(Ordering::Acquire)
    }

    fn is_simulated(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_clones_share_time() {
        let a = SimClock::new();
        let b = a.clone();
        a.advance_ns(1_000_000);
        assert_eq!(b.now_ns(), 1_000_000);
        assert!(b.is_simulated());
    }

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let c = MonotonicClock;
        let t0 = c.now_ns();
        let t1 = c.now_ns();
        assert!(t1 >= t0);
        assert!(t0 > 0);
        assert!(!c.is_simulated());
    }
}
