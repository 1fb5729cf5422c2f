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

    /// For a clock paced by the wall: how many of its nanoseconds pass in one of
    /// `CLOCK_MONOTONIC` (1 for the wall clock itself; less for a slowed lab's
    /// [`ScaledClock`]). A real-time loop on this clock paces itself at this rate.
    fn wall_rate(&self) -> f64 {
        1.0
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

/// The wall clock slowed by a factor: `CLOCK_MONOTONIC` times `rate` (0 < rate <= 1, no epoch
/// of its own, so every process reading it with the same rate reads the same time). For a
/// simulated lab on a machine too slow to step its world in real time (software emulation): the
/// world's server and the whole stack beside it run on it, so the physics, the bus, the control
/// loop's pacing and the camera's stamps agree on one slowed time. Never for a real arm, whose
/// modules keep real time. At rate 1 it reads `CLOCK_MONOTONIC` exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaledClock {
    rate: f64,
}

impl ScaledClock {
    /// The wall clock at `rate` times real time; `None` unless 0 < `rate` <= 1.
    #[must_use]
    pub fn new(rate: f64) -> Option<Self> {
        (rate > 0.0 && rate <= 1.0).then_some(Self { rate })
    }

    /// How many of its nanoseconds pass in one of `CLOCK_MONOTONIC`.
    #[must_use]
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// The `CLOCK_MONOTONIC` time at which this clock reads `t_ns`.
    #[must_use]
    pub fn to_wall_ns(&self, t_ns: TimestampNs) -> TimestampNs {
        if self.rate == 1.0 {
            t_ns
        } else {
            (t_ns as f64 / self.rate).ceil() as TimestampNs
        }
    }

    /// `dt_ns` of this clock as a `CLOCK_MONOTONIC` duration.
    #[must_use]
    pub fn to_wall_duration_ns(&self, dt_ns: u64) -> u64 {
        self.to_wall_ns(dt_ns)
    }
}

impl Clock for ScaledClock {
    fn now_ns(&self) -> TimestampNs {
        let wall = MonotonicClock::read_ns();
        if self.rate == 1.0 {
            wall
        } else {
            (wall as f64 * self.rate) as TimestampNs
        }
    }

    fn wall_rate(&self) -> f64 {
        self.rate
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
    fn a_slowed_clock_reads_the_wall_times_its_rate_and_maps_its_instants_back() {
        for bad in [0.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
            assert!(ScaledClock::new(bad).is_none(), "{bad}");
        }
        let c = ScaledClock::new(0.25).unwrap();
        assert_eq!(c.wall_rate(), 0.25);
        let (w0, t, w1) = (
            MonotonicClock::read_ns(),
            c.now_ns(),
            MonotonicClock::read_ns(),
        );
        assert!(t >= w0 / 4 && t <= w1 / 4 + 1, "{w0} {t} {w1}");
        // An instant of its time is reached on the wall at four times it, never earlier.
        assert_eq!(c.to_wall_ns(1_000), 4_000);
        assert!(c.to_wall_ns(t) >= w0 - 4);
        let one = ScaledClock::new(1.0).unwrap();
        assert_eq!(one.to_wall_ns(123_456_789), 123_456_789);
        assert_eq!(MonotonicClock.wall_rate(), 1.0);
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
