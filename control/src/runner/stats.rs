//! The loop's timing statistics: the period error, the compute time per tick and the overruns,
//! in histograms allocated before the loop.

use serde::Serialize;
use slp_hal::TimestampNs;

use super::RunSummary;

/// Percentiles of a distribution, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest sample.
    pub max_us: f64,
}

/// A fixed histogram with 1 us bins, allocated before the loop.
#[derive(Debug, Clone)]
struct Histogram {
    bins: Box<[u32]>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

impl Histogram {
    const BIN_NS: u64 = 1_000;

    fn new(range_ns: u64) -> Self {
        let n = usize::try_from(range_ns / Self::BIN_NS)
            .unwrap_or(20_000)
            .max(1);
        Self {
            bins: vec![0; n].into_boxed_slice(),
            overflow: 0,
            count: 0,
            max_ns: 0,
        }
    }

    fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        let i = usize::try_from(ns / Self::BIN_NS).unwrap_or(usize::MAX);
        match self.bins.get_mut(i) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
    }

    fn percentiles(&self) -> Percentiles {
        let q = |p: f64| -> f64 {
            if self.count == 0 {
                return 0.0;
            }
            let want = ((self.count as f64) * p).ceil().max(1.0) as u64;
            let mut seen = 0u64;
            for (i, b) in self.bins.iter().enumerate() {
                seen += u64::from(*b);
                if seen >= want {
                    // Upper edge of the bin (a conservative figure), but never above the max.
                    let upper = (i as u64 + 1) * Self::BIN_NS;
                    return upper.min(self.max_ns) as f64 / 1e3;
                }
            }
            self.max_ns as f64 / 1e3
        };
        Percentiles {
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: self.max_ns as f64 / 1e3,
        }
    }
}

/// What the loop measures of its own timing. The period is measured on the injected clock in
/// lockstep and on the wall clock with real-time pacing; the compute time always on the wall
/// clock.
#[derive(Debug, Clone)]
pub(crate) struct LoopStats {
    period_ns: TimestampNs,
    realtime: bool,
    period_hist: Histogram,
    compute_hist: Histogram,
    compute_max_tick: u64,
    overruns: u64,
    clock_start_ns: TimestampNs,
    last_tick_clock_ns: TimestampNs,
    last_tick_wall_ns: TimestampNs,
}

impl LoopStats {
    /// Statistics of a loop of period `period_ns` starting at `clock_start_ns` on the injected
    /// clock and `wall_start_ns` on the wall clock. Allocates its histograms (1 us bins up to
    /// 20 periods, at least 20 ms).
    pub(crate) fn new(
        period_ns: TimestampNs,
        realtime: bool,
        clock_start_ns: TimestampNs,
        wall_start_ns: TimestampNs,
    ) -> Self {
        let range_ns = 20 * period_ns.max(1_000_000);
        Self {
            period_ns,
            realtime,
            period_hist: Histogram::new(range_ns),
            compute_hist: Histogram::new(range_ns),
            compute_max_tick: 0,
            overruns: 0,
            clock_start_ns,
            last_tick_clock_ns: clock_start_ns,
            last_tick_wall_ns: wall_start_ns,
        }
    }

    /// Tick `tick` (0-based) starts at `clock_ns` and `wall_ns`: from the second tick on, the
    /// period since the last one is recorded as its error from the nominal period.
    pub(crate) fn tick_started(&mut self, tick: u64, clock_ns: TimestampNs, wall_ns: TimestampNs) {
        if tick > 0 {
            let period = if self.realtime {
                wall_ns.saturating_sub(self.last_tick_wall_ns)
            } else {
                clock_ns.saturating_sub(self.last_tick_clock_ns)
            };
            self.period_hist.record(period.abs_diff(self.period_ns));
        }
        self.last_tick_clock_ns = clock_ns;
        self.last_tick_wall_ns = wall_ns;
    }

    /// Tick `tick` took `compute_ns` of wall time from its start to after its write.
    pub(crate) fn record_compute(&mut self, tick: u64, compute_ns: TimestampNs) {
        if compute_ns > self.compute_hist.max_ns {
            self.compute_max_tick = tick;
        }
        self.compute_hist.record(compute_ns);
    }

    /// Counts a tick that ended past its deadline.
    pub(crate) fn record_overrun(&mut self) {
        self.overruns += 1;
    }

    /// Overruns so far.
    pub(crate) fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Writes the timing fields of `summary` (whose `ticks` is the ticks run).
    pub(crate) fn finish(&self, summary: &mut RunSummary) {
        summary.overruns = self.overruns;
        summary.compute_max_tick = self.compute_max_tick;
        summary.clock_elapsed_s =
            self.last_tick_clock_ns.saturating_sub(self.clock_start_ns) as f64 * 1e-9;
        summary.loop_rate_hz = if summary.ticks > 1 && summary.clock_elapsed_s > 0.0 {
            (summary.ticks - 1) as f64 / summary.clock_elapsed_s
        } else {
            0.0
        };
        summary.period_error = self.period_hist.percentiles();
        summary.compute = self.compute_hist.percentiles();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: TimestampNs = 1_000_000;

    #[test]
    fn overruns_are_counted() {
        let mut s = LoopStats::new(MS, true, 0, 0);
        assert_eq!(s.overruns(), 0);
        s.record_overrun();
        s.record_overrun();
        assert_eq!(s.overruns(), 2);
    }

    #[test]
    fn the_period_is_the_wall_clock_s_in_realtime_and_the_injected_clock_s_in_lockstep() {
        // Injected clock: exact 1 ms ticks; wall clock: 1.5 ms.
        for (realtime, want_us) in [(true, 500.0), (false, 0.0)] {
            let mut s = LoopStats::new(MS, realtime, 0, 0);
            for k in 0..4u64 {
                s.tick_started(k, k * MS, k * 3 * MS / 2);
            }
            let mut summary = empty_summary(4);
            s.finish(&mut summary);
            assert_eq!(summary.period_error.max_us, want_us, "realtime {realtime}");
            assert!((summary.clock_elapsed_s - 3e-3).abs() < 1e-15);
            assert!((summary.loop_rate_hz - 1000.0).abs() < 1e-9);
        }
    }

    #[test]
    fn the_longest_compute_names_its_tick() {
        let mut s = LoopStats::new(MS, false, 0, 0);
        for (k, c) in [100_000u64, 300_000, 200_000, 300_000]
            .into_iter()
            .enumerate()
        {
            s.record_compute(k as u64, c);
        }
        let mut summary = empty_summary(4);
        s.finish(&mut summary);
        assert_eq!(summary.compute_max_tick, 1, "the first of the longest");
        assert_eq!(summary.compute.max_us, 300.0);
    }

    fn empty_summary(ticks: u64) -> RunSummary {
        RunSummary {
            ticks,
            ..RunSummary::before_the_first_tick(crate::rt::RtReport::default())
        }
    }
}
