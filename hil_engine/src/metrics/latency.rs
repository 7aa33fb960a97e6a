//! Durations summarised as they come: the controller's latency and a real-time run's
//! cycle lateness and plant step times, one sample per tick.
//!
//! A run of a day at 1 kHz has 86 million ticks; keeping every sample (as this module
//! did once) made memory grow with the run's length. [`LatencyRecorder`] keeps an
//! HdrHistogram instead: a fixed table of ~250 kB allocated when the recorder is made
//! (before the tick loop, so `mlockall` locks it and the loop never allocates), with
//! percentiles to three significant digits (0.1 %, far below the timing noise of any
//! machine) and the exact count, minimum and maximum beside it. The coarse
//! [`Histogram`] of `report.json` is counted exactly, sample by sample.

use serde::{Deserialize, Serialize};

/// Percentiles of a latency sample, µs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Samples.
    pub samples: u64,
}

impl Latency {
    /// From samples in µs (nearest-rank percentiles, see [`LatencyRecorder`]).
    pub fn from_samples(samples: &[f64]) -> Latency {
        let mut r = LatencyRecorder::default();
        samples.iter().for_each(|&s| r.record(s));
        r.latency()
    }
}

/// Bucket upper bounds of [`Histogram`], µs: 1-2-5 steps from 10 µs to 100 ms.
pub const BUCKETS_US: [f64; 13] = [
    10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 50000.0,
    100000.0,
];

/// Counts of samples per bucket: `le_us[i]` is bucket i's upper bound (inclusive),
/// `counts[i]` the samples above the previous bound and at most it, `above` those over
/// the last bound.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Upper bounds, µs.
    pub le_us: Vec<f64>,
    /// Samples per bucket.
    pub counts: Vec<u64>,
    /// Samples above the last bound.
    pub above: u64,
}

impl Default for Histogram {
    /// No samples yet, over [`BUCKETS_US`].
    fn default() -> Histogram {
        Histogram {
            le_us: BUCKETS_US.to_vec(),
            counts: vec![0; BUCKETS_US.len()],
            above: 0,
        }
    }
}

impl Histogram {
    /// The histogram of `samples` (µs) over [`BUCKETS_US`].
    pub fn from_samples(samples: &[f64]) -> Histogram {
        let mut h = Histogram::default();
        samples.iter().for_each(|&s| h.record(s));
        h
    }

    /// Counts one sample, µs.
    pub fn record(&mut self, us: f64) {
        match self.le_us.iter().position(|&b| us <= b) {
            Some(i) => self.counts[i] += 1,
            None => self.above += 1,
        }
    }
}

/// The longest duration told apart from longer ones, ns: an hour. Longer samples are
/// counted as an hour in the percentiles (the exact maximum is kept beside them).
const HIGHEST_NS: u64 = 3_600_000_000_000;

/// Durations in µs, summarised in bounded memory (see the module's docs).
#[derive(Debug, Clone)]
pub struct LatencyRecorder {
    /// Nanoseconds, three significant digits.
    hdr: hdrhistogram::Histogram<u64>,
    /// The exact extremes, µs (`max` bounds the percentiles, which the table rounds up).
    min_us: f64,
    max_us: f64,
    buckets: Histogram,
}

impl Default for LatencyRecorder {
    fn default() -> LatencyRecorder {
        LatencyRecorder {
            hdr: hdrhistogram::Histogram::new_with_bounds(1, HIGHEST_NS, 3)
                .expect("constant, valid bounds"),
            min_us: f64::INFINITY,
            max_us: f64::NEG_INFINITY,
            buckets: Histogram::default(),
        }
    }
}

impl LatencyRecorder {
    /// Notes one sample, µs; a sample that is not finite is left out (durations come from
    /// clocks: there are none).
    pub fn record(&mut self, us: f64) {
        if !us.is_finite() {
            return;
        }
        // `as` saturates: a negative sample counts as 0, a huge one as the highest.
        self.hdr.saturating_record((us * 1e3).round() as u64);
        self.min_us = self.min_us.min(us);
        self.max_us = self.max_us.max(us);
        self.buckets.record(us);
    }

    /// Samples noted.
    pub fn len(&self) -> u64 {
        self.hdr.len()
    }

    /// Whether no sample was noted.
    pub fn is_empty(&self) -> bool {
        self.hdr.is_empty()
    }

    /// The smallest and largest sample, µs (`None`: no samples).
    pub fn range(&self) -> Option<(f64, f64)> {
        (!self.is_empty()).then_some((self.min_us, self.max_us))
    }

    /// The percentiles: nearest rank (the sample at rank `ceil(q n)`), to three
    /// significant digits, rounded up (HdrHistogram's convention: a percentile is never
    /// below the sample it stands for, and at most 0.1 % above it) and never above the
    /// exact maximum.
    pub fn latency(&self) -> Latency {
        let Some((_, max)) = self.range() else {
            return Latency::default();
        };
        let at = |q: f64| (self.hdr.value_at_quantile(q) as f64 / 1e3).min(max);
        Latency {
            p50: at(0.50),
            p99: at(0.99),
            p999: at(0.999),
            max,
            samples: self.len(),
        }
    }

    /// The coarse histogram of `report.json`, counted exactly.
    pub fn histogram(&self) -> &Histogram {
        &self.buckets
    }

    /// Every distinct value (µs, to three significant digits) and how many samples it
    /// stands for, in ascending order: what a chart of the distribution is drawn from.
    pub fn values(&self) -> impl Iterator<Item = (f64, u64)> + '_ {
        self.hdr
            .iter_recorded()
            .map(|v| (v.value_iterated_to() as f64 / 1e3, v.count_at_value()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `got` stands for the sample `want`: not below it, at most 0.1 % above.
    fn stands_for(got: f64, want: f64) {
        assert!(got >= want && got <= want * 1.001, "{got} for {want}");
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let l = Latency::from_samples(&v);
        stands_for(l.p50, 50.0);
        stands_for(l.p99, 99.0);
        stands_for(l.p999, 100.0);
        assert_eq!((l.max, l.samples), (100.0, 100));
        // Below 2 µs (2048 ns) every nanosecond is its own value: exact.
        let l = Latency::from_samples(&[0.25, 0.5, 1.0, 1.5]);
        assert_eq!((l.p50, l.p99), (0.5, 1.5));
        assert_eq!(Latency::from_samples(&[]), Latency::default());
    }

    #[test]
    fn percentiles_keep_three_significant_digits_and_the_exact_maximum() {
        let mut r = LatencyRecorder::default();
        for us in [123.456, 1234.567, 98765.4321] {
            r.record(us);
        }
        let l = r.latency();
        assert!((l.p50 - 1234.567).abs() / 1234.567 < 1e-3, "{l:?}");
        assert_eq!(l.max, 98765.4321);
        // The table rounds up; the percentile never passes the largest sample.
        assert!(l.p999 <= l.max);
        assert_eq!(r.range(), Some((123.456, 98765.4321)));
    }

    #[test]
    fn memory_does_not_grow_with_the_samples() {
        let mut r = LatencyRecorder::default();
        let before = r.hdr.distinct_values();
        // Up to far beyond the table's highest value (an hour): saturated, not grown.
        for k in 0..2_000_000u64 {
            r.record((k % 50_000) as f64 * 0.37 * if k % 1000 == 0 { 1e6 } else { 1.0 });
        }
        assert_eq!(r.hdr.distinct_values(), before);
        assert_eq!(r.len(), 2_000_000);
        let total: u64 = r.values().map(|(_, n)| n).sum();
        assert_eq!(total, 2_000_000);
    }

    #[test]
    fn histogram_buckets_are_inclusive_upper_bounds() {
        let h = Histogram::from_samples(&[0.0, 10.0, 10.5, 20.0, 99.0, 150_000.0]);
        assert_eq!(&h.counts[..4], &[2, 2, 0, 1]);
        assert_eq!(h.above, 1);
        let mut r = LatencyRecorder::default();
        [0.0, 10.0, 10.5, 20.0, 99.0, 150_000.0, f64::NAN]
            .into_iter()
            .for_each(|s| r.record(s));
        assert_eq!(r.histogram(), &h);
        assert_eq!(r.len(), 6);
    }
}
