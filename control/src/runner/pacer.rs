//! Real-time pacing: absolute deadlines on an injected wall clock, a sleep to shortly before
//! each deadline and a spin up to it, missed deadlines skipped.

use slp_hal::{Clock, MonotonicClock, TimestampNs};

/// The wall clock the runner paces and times itself by: a [`Clock`] that can also wait for one
/// of its own instants. [`MonotonicClock`] in production; a test can drive the loop's pacing and
/// watchdog by a clock it controls.
///
/// # Real-time
/// `now_ns` and `sleep_until_ns` must not allocate or lock.
pub trait WallClock: Clock {
    /// Returns once the clock reads `deadline_ns` or later: sleeps until `spin_ns` before it,
    /// then spins. A deadline already past returns at once.
    fn sleep_until_ns(&self, deadline_ns: TimestampNs, spin_ns: u64);
}

impl WallClock for MonotonicClock {
    fn sleep_until_ns(&self, deadline_ns: TimestampNs, spin_ns: u64) {
        crate::rt::sleep_until_ns(deadline_ns, spin_ns);
    }
}

/// A slowed lab's clock: the deadline in its time is slept for on `CLOCK_MONOTONIC` (the spin
/// stays real time: it is the wake-up's jitter that it absorbs).
impl WallClock for slp_hal::ScaledClock {
    fn sleep_until_ns(&self, deadline_ns: TimestampNs, spin_ns: u64) {
        crate::rt::sleep_until_ns(self.to_wall_ns(deadline_ns), spin_ns);
    }
}

/// Absolute deadlines, one period apart from the loop's start: a late tick shortens the next
/// wait instead of shifting every later deadline, so the rate does not drift.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Pacer {
    period_ns: TimestampNs,
    spin_ns: u64,
    deadline_ns: TimestampNs,
}

impl Pacer {
    /// Deadlines every `period_ns` (positive) after `start_ns`, waited for with the last
    /// `spin_ns` spun.
    pub(crate) fn new(start_ns: TimestampNs, period_ns: TimestampNs, spin_ns: u64) -> Self {
        Self {
            period_ns,
            spin_ns,
            deadline_ns: start_ns + period_ns,
        }
    }

    /// The deadline the next [`Pacer::wait`] waits for (unless the tick overruns it).
    #[cfg(test)]
    pub(crate) fn deadline_ns(&self) -> TimestampNs {
        self.deadline_ns
    }

    /// Ends a tick: waits on `clock` until the current deadline and moves it one period on.
    /// Returns true when the tick ended past its deadline (an overrun); the deadlines it missed
    /// are skipped rather than burst through, so the wait is for the first deadline still
    /// ahead.
    ///
    /// # Real-time
    /// One clock read and the clock's wait; no allocation.
    pub(crate) fn wait<W: WallClock>(&mut self, clock: &W) -> bool {
        let now_ns = clock.now_ns();
        let overrun = now_ns > self.deadline_ns;
        if overrun {
            let missed = (now_ns - self.deadline_ns) / self.period_ns + 1;
            self.deadline_ns += missed * self.period_ns;
        }
        clock.sleep_until_ns(self.deadline_ns, self.spin_ns);
        self.deadline_ns += self.period_ns;
        overrun
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};

    use super::*;

    /// A wall clock the test moves: it stands still until `advance_ns`, and `sleep_until_ns`
    /// jumps to the deadline (never back), plus a late wake-up if one is set. Clones share the
    /// time.
    #[derive(Debug, Clone, Default)]
    pub(crate) struct MockWall {
        now: Arc<AtomicU64>,
        /// Wall time every `sleep_until_ns` call adds after reaching its deadline (a late
        /// wake-up), ns.
        wake_late_ns: Arc<AtomicU64>,
        /// Calls to `sleep_until_ns`, and the last one's deadline.
        sleeps: Arc<AtomicU64>,
        last_deadline: Arc<AtomicU64>,
    }

    impl MockWall {
        pub(crate) fn at(t_ns: TimestampNs) -> Self {
            let c = Self::default();
            c.now.store(t_ns, Ordering::SeqCst);
            c
        }
        pub(crate) fn advance_ns(&self, dt_ns: TimestampNs) {
            self.now.fetch_add(dt_ns, Ordering::SeqCst);
        }
        pub(crate) fn set_wake_late_ns(&self, ns: TimestampNs) {
            self.wake_late_ns.store(ns, Ordering::SeqCst);
        }
        pub(crate) fn sleeps(&self) -> u64 {
            self.sleeps.load(Ordering::SeqCst)
        }
        pub(crate) fn last_deadline_ns(&self) -> TimestampNs {
            self.last_deadline.load(Ordering::SeqCst)
        }
    }

    impl Clock for MockWall {
        fn now_ns(&self) -> TimestampNs {
            self.now.load(Ordering::SeqCst)
        }
    }

    impl WallClock for MockWall {
        fn sleep_until_ns(&self, deadline_ns: TimestampNs, _spin_ns: u64) {
            self.sleeps.fetch_add(1, Ordering::SeqCst);
            self.last_deadline.store(deadline_ns, Ordering::SeqCst);
            self.now.fetch_max(deadline_ns, Ordering::SeqCst);
            self.now
                .fetch_add(self.wake_late_ns.load(Ordering::SeqCst), Ordering::SeqCst);
        }
    }

    const MS: TimestampNs = 1_000_000;

    #[test]
    fn deadlines_are_absolute_and_do_not_drift() {
        let clock = MockWall::at(10 * MS);
        let mut pacer = Pacer::new(clock.now_ns(), MS, 200_000);
        for k in 1..=5u64 {
            // Each tick's work takes a different share of the period.
            clock.advance_ns(k * 100_000);
            assert!(!pacer.wait(&clock), "tick {k}");
            assert_eq!(
                clock.now_ns(),
                (10 + k) * MS,
                "tick {k} ends on its deadline"
            );
            assert_eq!(pacer.deadline_ns(), (11 + k) * MS);
        }
        assert_eq!(clock.sleeps(), 5);
    }

    #[test]
    fn a_late_wake_up_shortens_the_next_wait_instead_of_shifting_the_deadlines() {
        let clock = MockWall::at(0);
        let mut pacer = Pacer::new(0, MS, 0);
        clock.set_wake_late_ns(300_000);
        assert!(!pacer.wait(&clock));
        assert_eq!(clock.now_ns(), MS + 300_000);
        clock.set_wake_late_ns(0);
        assert!(!pacer.wait(&clock));
        assert_eq!(clock.now_ns(), 2 * MS, "back on the grid");
    }

    #[test]
    fn a_clock_jump_over_several_deadlines_is_one_overrun_and_skips_them() {
        let clock = MockWall::at(0);
        let mut pacer = Pacer::new(0, MS, 0);
        assert!(!pacer.wait(&clock));
        assert_eq!(clock.now_ns(), MS);
        // The clock jumps 3.5 periods within one tick: deadlines 2 ms, 3 ms and 4 ms are past.
        clock.advance_ns(3 * MS + MS / 2);
        assert!(pacer.wait(&clock), "the tick overran");
        assert_eq!(
            clock.last_deadline_ns(),
            5 * MS,
            "the first deadline still ahead"
        );
        assert_eq!(clock.now_ns(), 5 * MS);
        assert_eq!(pacer.deadline_ns(), 6 * MS);
        // And the next tick is on time again.
        clock.advance_ns(MS / 10);
        assert!(!pacer.wait(&clock));
        assert_eq!(clock.now_ns(), 6 * MS);
    }

    #[test]
    fn ending_exactly_on_the_deadline_is_not_an_overrun() {
        let clock = MockWall::at(0);
        let mut pacer = Pacer::new(0, MS, 0);
        clock.advance_ns(MS);
        assert!(!pacer.wait(&clock));
        assert_eq!(clock.now_ns(), MS);
        clock.advance_ns(MS + 1);
        assert!(pacer.wait(&clock), "1 ns past is an overrun");
        assert_eq!(clock.now_ns(), 3 * MS);
    }
}
