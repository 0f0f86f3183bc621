//! The loop's statistics: histograms of the tick period and of the tick's own compute time, and
//! counters, written by the servo thread with relaxed atomics and read from any thread without
//! disturbing it (no lock, no allocation on the writing side).

use std::sync::atomic::{AtomicU64, Ordering};

/// A histogram of durations in fixed-width buckets, with an overflow bucket and the maximum.
#[derive(Debug)]
pub struct Histogram {
    bucket_ns: u64,
    buckets: Box<[AtomicU64]>,
    overflow: AtomicU64,
    max_ns: AtomicU64,
    count: AtomicU64,
    sum_ns: AtomicU64,
}

impl Histogram {
    /// `buckets` buckets of `bucket_ns` each; longer durations go to the overflow bucket.
    pub fn new(bucket_ns: u64, buckets: usize) -> Self {
        Self {
            bucket_ns: bucket_ns.max(1),
            buckets: (0..buckets).map(|_| AtomicU64::new(0)).collect(),
            overflow: AtomicU64::new(0),
            max_ns: AtomicU64::new(0),
            count: AtomicU64::new(0),
            sum_ns: AtomicU64::new(0),
        }
    }

    /// Records one duration.
    pub fn record(&self, ns: u64) {
        let i = (ns / self.bucket_ns) as usize;
        match self.buckets.get(i) {
            Some(b) => b.fetch_add(1, Ordering::Relaxed),
            None => self.overflow.fetch_add(1, Ordering::Relaxed),
        };
        self.max_ns.fetch_max(ns, Ordering::Relaxed);
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum_ns.fetch_add(ns, Ordering::Relaxed);
    }

    /// How many durations were recorded.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// Every bucket's count now (the last entry is the overflow), for differences between two
    /// moments ([`quantile_of_counts`]).
    pub fn counts(&self) -> Vec<u64> {
        self.buckets
            .iter()
            .chain(std::iter::once(&self.overflow))
            .map(|b| b.load(Ordering::Relaxed))
            .collect()
    }

    /// The bucket width, ns.
    pub fn bucket_ns(&self) -> u64 {
        self.bucket_ns
    }

    /// The sum of every duration recorded, ns.
    pub fn sum_ns(&self) -> u64 {
        self.sum_ns.load(Ordering::Relaxed)
    }

    /// How many durations were at most `ns`, to the histogram's resolution (whole buckets whose
    /// upper edge is at or below `ns`).
    pub fn count_at_most(&self, ns: u64) -> u64 {
        let buckets = (ns / self.bucket_ns) as usize;
        self.buckets
            .iter()
            .take(buckets)
            .map(|b| b.load(Ordering::Relaxed))
            .sum()
    }

    /// The longest duration recorded, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns.load(Ordering::Relaxed)
    }

    /// The `q` quantile (0..1), ns: the middle of the bucket that holds it (the maximum if it is
    /// in the overflow, or if the maximum is lower). `None` before anything is recorded.
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        let counts: Vec<u64> = self
            .buckets
            .iter()
            .map(|b| b.load(Ordering::Relaxed))
            .collect();
        let total: u64 = counts.iter().sum::<u64>() + self.overflow.load(Ordering::Relaxed);
        if total == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some((i as u64 * self.bucket_ns + self.bucket_ns / 2).min(self.max_ns()));
            }
        }
        Some(self.max_ns())
    }

    /// How many durations fell in buckets at or above `ns` (exact when `ns` is a bucket edge).
    pub fn count_above(&self, ns: u64) -> u64 {
        let first = ns.div_ceil(self.bucket_ns) as usize;
        self.buckets
            .iter()
            .skip(first)
            .map(|b| b.load(Ordering::Relaxed))
            .sum::<u64>()
            + self.overflow.load(Ordering::Relaxed)
    }
}

/// The `q` quantile, ns (bucket middles), of counts taken with [`Histogram::counts`] (or the
/// difference of two such readings); `None` if they are all zero. The overflow bucket reads as
/// the end of the range.
pub fn quantile_of_counts(counts: &[u64], bucket_ns: u64, q: f64) -> Option<u64> {
    let total: u64 = counts.iter().sum();
    if total == 0 {
        return None;
    }
    let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
    let mut seen = 0;
    for (i, c) in counts.iter().enumerate() {
        seen += c;
        if seen >= rank {
            return Some(i as u64 * bucket_ns + bucket_ns / 2);
        }
    }
    None
}

/// Everything the loop counts, shared between the servo thread and its readers.
#[derive(Debug)]
pub struct LoopStats {
    /// The time between consecutive ticks' starts, 1 us buckets up to 20 ms.
    pub period: Histogram,
    /// The tick's own work (read, model, render, publish), 100 ns buckets up to 1 ms.
    pub compute: Histogram,
    /// Ticks run.
    pub ticks: AtomicU64,
    /// Ticks whose period exceeded the late threshold.
    pub late_ticks: AtomicU64,
    /// Samples the async side had no room for.
    pub dropped_samples: AtomicU64,
    /// Times the safety layer cut the force (faults of any kind).
    pub faults: AtomicU64,
    /// Ticks whose force was limited by the device's maximum (or the derated limit).
    pub clamped_ticks: AtomicU64,
}

impl Default for LoopStats {
    fn default() -> Self {
        Self {
            period: Histogram::new(1_000, 20_000),
            compute: Histogram::new(100, 10_000),
            ticks: AtomicU64::new(0),
            late_ticks: AtomicU64::new(0),
            dropped_samples: AtomicU64::new(0),
            faults: AtomicU64::new(0),
            clamped_ticks: AtomicU64::new(0),
        }
    }
}

/// A reading of [`LoopStats`] at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatsSnapshot {
    /// Ticks run.
    pub ticks: u64,
    /// Median period, us.
    pub period_p50_us: f64,
    /// 99th percentile period, us.
    pub period_p99_us: f64,
    /// 99.9th percentile period, us.
    pub period_p999_us: f64,
    /// Longest period, us.
    pub period_max_us: f64,
    /// 99th percentile compute time, us.
    pub compute_p99_us: f64,
    /// Longest compute time, us.
    pub compute_max_us: f64,
    /// Late ticks.
    pub late_ticks: u64,
    /// Dropped samples.
    pub dropped_samples: u64,
    /// Safety faults.
    pub faults: u64,
    /// Ticks with the force limited.
    pub clamped_ticks: u64,
}

impl LoopStats {
    /// Reads every figure (from any thread).
    pub fn snapshot(&self) -> StatsSnapshot {
        let us = |ns: Option<u64>| ns.unwrap_or(0) as f64 / 1_000.0;
        StatsSnapshot {
            ticks: self.ticks.load(Ordering::Relaxed),
            period_p50_us: us(self.period.quantile_ns(0.5)),
            period_p99_us: us(self.period.quantile_ns(0.99)),
            period_p999_us: us(self.period.quantile_ns(0.999)),
            period_max_us: self.period.max_ns() as f64 / 1_000.0,
            compute_p99_us: us(self.compute.quantile_ns(0.99)),
            compute_max_us: self.compute.max_ns() as f64 / 1_000.0,
            late_ticks: self.late_ticks.load(Ordering::Relaxed),
            dropped_samples: self.dropped_samples.load(Ordering::Relaxed),
            faults: self.faults.load(Ordering::Relaxed),
            clamped_ticks: self.clamped_ticks.load(Ordering::Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_overflow() {
        let h = Histogram::new(1_000, 10);
        assert_eq!(h.quantile_ns(0.5), None);
        for ns in [500, 1_500, 1_600, 2_500, 9_999] {
            h.record(ns);
        }
        h.record(50_000);
        assert_eq!(h.count(), 6);
        assert_eq!(h.quantile_ns(0.5), Some(1_500));
        assert_eq!(h.quantile_ns(1.0), Some(50_000));
        assert_eq!(h.max_ns(), 50_000);
        assert_eq!(h.count_above(2_000), 3);
    }
}
