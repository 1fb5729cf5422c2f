//! The control thread's watchdog on the HAL: a joint state whose stamp stops advancing, and, with
//! real-time pacing, a HAL whose read + write keeps taking longer than its budget.

use slp_hal::TimestampNs;

/// The control thread's watchdog on the HAL: when the arm stops answering, the loop halts it
/// (the fault is [`slp_hal::ErrorKind::Timeout`], reported as
/// [`RunnerEvent::Fault`](super::RunnerEvent::Fault), and
/// [`RunSummary::fault`](super::RunSummary::fault) says which check tripped).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watchdog {
    /// Halt when this many consecutive reads return a joint state whose stamp did not advance
    /// (the device stopped answering while the link still returns data). 0 disables.
    pub stale_ticks: u32,
    /// Real-time pacing only: a tick's `read` plus `write` longer than this is a budget miss,
    /// ns; 0 means one control period.
    pub hal_budget_ns: TimestampNs,
    /// Real-time pacing only: halt after this many consecutive budget misses (a single late
    /// tick is the host's scheduling, several in a row are a HAL that answers too slowly).
    /// 0 disables.
    pub budget_misses: u32,
}

impl Default for Watchdog {
    fn default() -> Self {
        Self {
            stale_ticks: 5,
            hal_budget_ns: 0,
            budget_misses: 3,
        }
    }
}

/// Which watchdog check halted the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum WatchdogTrip {
    /// The joint state's stamp did not advance for `ticks` reads in a row.
    Stale { ticks: u32 },
    /// `misses` ticks in a row took longer than `budget_ns` in the HAL, the last `ns`.
    OverBudget {
        ns: TimestampNs,
        budget_ns: TimestampNs,
        misses: u32,
    },
}

impl core::fmt::Display for WatchdogTrip {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::Stale { ticks } => write!(
                f,
                "watchdog: the arm's joint state did not advance for {ticks} ticks \
                 (the HAL stopped answering); the arm was halted"
            ),
            Self::OverBudget {
                ns,
                budget_ns,
                misses,
            } => write!(
                f,
                "watchdog: the HAL's read + write took longer than its budget of {} us \
                 {misses} ticks in a row (last {} us); the arm was halted",
                budget_ns / 1000,
                ns / 1000
            ),
        }
    }
}

/// The watchdog's counters over a run: fed each tick's joint-state stamp and, when it times the
/// HAL, each tick's read + write time on the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct WatchdogMonitor {
    cfg: Watchdog,
    budget_ns: TimestampNs,
    times_hal: bool,
    last_stamp_ns: TimestampNs,
    stale: u32,
    over_budget: u32,
}

impl WatchdogMonitor {
    /// The checks of `cfg` for a loop of period `period_ns` whose first read was stamped
    /// `first_stamp_ns`; the HAL's time is checked only with `realtime` pacing.
    pub(crate) fn new(
        cfg: Watchdog,
        period_ns: TimestampNs,
        realtime: bool,
        first_stamp_ns: TimestampNs,
    ) -> Self {
        Self {
            cfg,
            budget_ns: if cfg.hal_budget_ns == 0 {
                period_ns
            } else {
                cfg.hal_budget_ns
            },
            times_hal: realtime && cfg.budget_misses > 0,
            last_stamp_ns: first_stamp_ns,
            stale: 0,
            over_budget: 0,
        }
    }

    /// True when [`WatchdogMonitor::check_hal_time`] is to be fed (real-time pacing with the
    /// budget check on): the loop reads the wall clock after `write` only then.
    pub(crate) fn times_hal(&self) -> bool {
        self.times_hal
    }

    /// After a read stamped `stamp_ns`: trips after `stale_ticks` reads in a row whose stamp did
    /// not advance.
    ///
    /// # Errors
    /// [`WatchdogTrip::Stale`] when it trips.
    pub(crate) fn check_stamp(&mut self, stamp_ns: TimestampNs) -> Result<(), WatchdogTrip> {
        if stamp_ns > self.last_stamp_ns {
            self.last_stamp_ns = stamp_ns;
            self.stale = 0;
            return Ok(());
        }
        self.stale += 1;
        if self.cfg.stale_ticks > 0 && self.stale >= self.cfg.stale_ticks {
            return Err(WatchdogTrip::Stale { ticks: self.stale });
        }
        Ok(())
    }

    /// After a write, with `hal_ns` this tick's read + write time: trips after `budget_misses`
    /// ticks in a row over the budget; never when [`WatchdogMonitor::times_hal`] is false.
    ///
    /// # Errors
    /// [`WatchdogTrip::OverBudget`] when it trips.
    pub(crate) fn check_hal_time(&mut self, hal_ns: TimestampNs) -> Result<(), WatchdogTrip> {
        if !self.times_hal || hal_ns <= self.budget_ns {
            self.over_budget = 0;
            return Ok(());
        }
        self.over_budget += 1;
        if self.over_budget >= self.cfg.budget_misses {
            return Err(WatchdogTrip::OverBudget {
                ns: hal_ns,
                budget_ns: self.budget_ns,
                misses: self.over_budget,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::pacer::tests::MockWall;
    use super::*;
    use slp_hal::Clock;

    const MS: TimestampNs = 1_000_000;

    /// One tick's HAL calls timed on `clock`, the way the runner times them: `read_ns` spent in
    /// the read, `write_ns` in the write.
    fn timed_tick(
        wd: &mut WatchdogMonitor,
        clock: &MockWall,
        read_ns: TimestampNs,
        write_ns: TimestampNs,
    ) -> Result<(), WatchdogTrip> {
        let t0 = clock.now_ns();
        clock.advance_ns(read_ns);
        let read = clock.now_ns() - t0;
        let w0 = clock.now_ns();
        clock.advance_ns(write_ns);
        wd.check_hal_time(read + clock.now_ns() - w0)
    }

    #[test]
    fn trips_after_exactly_n_consecutive_over_budget_ticks() {
        let cfg = Watchdog::default();
        let clock = MockWall::at(0);
        let mut wd = WatchdogMonitor::new(cfg, MS, true, 0);
        assert!(wd.times_hal());
        // Two misses, then a tick within budget resets the count.
        for _ in 0..cfg.budget_misses - 1 {
            assert_eq!(timed_tick(&mut wd, &clock, 600_000, 600_000), Ok(()));
        }
        assert_eq!(
            timed_tick(&mut wd, &clock, 500_000, 500_000),
            Ok(()),
            "at budget"
        );
        for _ in 0..cfg.budget_misses - 1 {
            assert_eq!(timed_tick(&mut wd, &clock, 700_000, 400_000), Ok(()));
        }
        assert_eq!(
            timed_tick(&mut wd, &clock, 900_000, 900_000),
            Err(WatchdogTrip::OverBudget {
                ns: 1_800_000,
                budget_ns: MS,
                misses: cfg.budget_misses,
            })
        );
    }

    #[test]
    fn an_explicit_budget_replaces_the_period() {
        let cfg = Watchdog {
            hal_budget_ns: 3 * MS,
            budget_misses: 1,
            ..Watchdog::default()
        };
        let clock = MockWall::at(5 * MS);
        let mut wd = WatchdogMonitor::new(cfg, MS, true, 0);
        assert_eq!(timed_tick(&mut wd, &clock, 2 * MS, MS), Ok(()));
        assert_eq!(
            timed_tick(&mut wd, &clock, 2 * MS, MS + 1),
            Err(WatchdogTrip::OverBudget {
                ns: 3 * MS + 1,
                budget_ns: 3 * MS,
                misses: 1,
            })
        );
    }

    #[test]
    fn the_budget_is_checked_only_with_realtime_pacing_and_when_enabled() {
        let lockstep = WatchdogMonitor::new(Watchdog::default(), MS, false, 0);
        assert!(!lockstep.times_hal());
        let off = Watchdog {
            budget_misses: 0,
            ..Watchdog::default()
        };
        assert!(!WatchdogMonitor::new(off, MS, true, 0).times_hal());
    }

    #[test]
    fn trips_after_exactly_n_stale_reads() {
        let cfg = Watchdog::default();
        let mut wd = WatchdogMonitor::new(cfg, MS, false, 7);
        assert_eq!(wd.check_stamp(8), Ok(()));
        for _ in 0..cfg.stale_ticks - 1 {
            assert_eq!(wd.check_stamp(8), Ok(()));
        }
        // A fresh stamp resets the count.
        assert_eq!(wd.check_stamp(9), Ok(()));
        for _ in 0..cfg.stale_ticks - 1 {
            assert_eq!(wd.check_stamp(9), Ok(()));
        }
        assert_eq!(
            wd.check_stamp(3),
            Err(WatchdogTrip::Stale {
                ticks: cfg.stale_ticks
            }),
            "a stamp going back is stale too"
        );
    }

    #[test]
    fn zero_stale_ticks_disables_the_stale_check() {
        let cfg = Watchdog {
            stale_ticks: 0,
            ..Watchdog::default()
        };
        let mut wd = WatchdogMonitor::new(cfg, MS, false, 7);
        for _ in 0..1000 {
            assert_eq!(wd.check_stamp(7), Ok(()));
        }
    }

    #[test]
    fn the_trip_messages_say_which_check_and_the_figures() {
        let stale = WatchdogTrip::Stale { ticks: 5 }.to_string();
        assert_eq!(
            stale,
            "watchdog: the arm's joint state did not advance for 5 ticks (the HAL stopped \
             answering); the arm was halted"
        );
        let slow = WatchdogTrip::OverBudget {
            ns: 2_500_000,
            budget_ns: 1_000_000,
            misses: 3,
        }
        .to_string();
        assert_eq!(
            slow,
            "watchdog: the HAL's read + write took longer than its budget of 1000 us 3 ticks in \
             a row (last 2500 us); the arm was halted"
        );
    }
}
