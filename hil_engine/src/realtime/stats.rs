//! Per-tick timing of a real-time run and its summary in `report.json` (`realtime`).
//!
//! Samples are kept whole (one `f64` per tick and figure, allocated before the tick loop
//! and so locked by `mlockall`): percentiles are then exact, not estimated from
//! buckets, and the buckets of [`Histogram`] are for plots and eyes. Percentiles are
//! nearest-rank, [`Latency`]'s.

use serde::{Deserialize, Serialize};

use crate::metrics::Latency;

use super::sched::{Granted, Refusal};

/// Bucket upper bounds of [`Histogram`], µs: 1-2-5 steps from 10 µs to 100 ms.
pub const BUCKETS_US: [f64; 13] = [
    10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 50000.0,
    100000.0,
];

/// Counts of samples per bucket: `le_us[i]` is bucket i's upper bound (inclusive),
/// `counts[i]` the samples above the previous bound and at most it, `above` those over
/// the last bound.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Upper bounds, µs.
    pub le_us: Vec<f64>,
    /// Samples per bucket.
    pub counts: Vec<u64>,
    /// Samples above the last bound.
    pub above: u64,
}

impl Histogram {
    /// The histogram of `samples` (µs) over [`BUCKETS_US`].
    pub fn from_samples(samples: &[f64]) -> Histogram {
        let mut counts = vec![0u64; BUCKETS_US.len()];
        let mut above = 0;
        for &s in samples {
            match BUCKETS_US.iter().position(|&b| s <= b) {
                Some(i) => counts[i] += 1,
                None => above += 1,
            }
        }
        Histogram {
            le_us: BUCKETS_US.to_vec(),
            counts,
            above,
        }
    }
}

/// What a real-time run records per tick.
#[derive(Debug, Clone, Default)]
pub struct TickTimes {
    /// Wake-up time minus deadline, µs (>= 0).
    pub lateness_us: Vec<f64>,
    /// The plant's step, µs.
    pub step_us: Vec<f64>,
    /// Steps that started before the next tick's deadline and ended after it.
    pub overruns: u64,
    /// `Valve_Cmd`s that arrived after their tick's window (found at the next tick).
    pub late_commands: u64,
    /// Ticks that started more than one period late.
    pub ticks_late_by_a_period: u64,
}

impl TickTimes {
    /// Room for `ticks` ticks, so that the loop never allocates.
    pub fn with_capacity(ticks: usize) -> TickTimes {
        TickTimes {
            lateness_us: Vec::with_capacity(ticks),
            step_us: Vec::with_capacity(ticks),
            ..TickTimes::default()
        }
    }
}

/// `report.json`'s `realtime` object (absent in lockstep runs).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RealtimeReport {
    /// The spin window before each deadline, µs.
    pub spin_us: f64,
    /// What the system granted.
    pub granted: Granted,
    /// What it refused, with errno.
    pub refused: Vec<Refusal>,
    /// Per process of the controller's group: the CPUs and `SCHED_FIFO` priority it had
    /// once it answered, read back from the kernel (what really reached the process
    /// that controls, also behind a launcher).
    #[serde(default)]
    pub controller_processes: Vec<super::group::ProcessGrant>,
    /// Harness cycle lateness: wake-up minus deadline, µs.
    pub cycle_lateness_us: Latency,
    /// Ticks that started more than one period after their deadline.
    pub ticks_late_by_a_period: u64,
    /// The plant's own step time, µs.
    pub plant_step_us: Latency,
    /// Plant steps that started before the next tick's deadline and ended after it.
    pub plant_overruns: u64,
    /// Controller latency (sensor frames sent -> `Valve_Cmd` received), bucketed; the
    /// percentiles are `can.latency_us`.
    pub controller_latency_histogram: Histogram,
    /// Harness cycle lateness, bucketed.
    pub cycle_lateness_histogram: Histogram,
    /// `Valve_Cmd`s that arrived after the next tick's deadline (each also a deadline
    /// miss of its tick); the latest is applied, like a command that arrived in time.
    pub late_commands: u64,
}

impl RealtimeReport {
    /// The summary of a run's tick times; `latency_us` are the controller latencies.
    pub fn new(
        spin_us: f64,
        granted: Granted,
        refused: Vec<Refusal>,
        t: &TickTimes,
        latency_us: &[f64],
    ) -> RealtimeReport {
        RealtimeReport {
            spin_us,
            granted,
            refused,
            controller_processes: Vec::new(),
            cycle_lateness_us: Latency::from_samples(&t.lateness_us),
            ticks_late_by_a_period: t.ticks_late_by_a_period,
            plant_step_us: Latency::from_samples(&t.step_us),
            plant_overruns: t.overruns,
            controller_latency_histogram: Histogram::from_samples(latency_us),
            cycle_lateness_histogram: Histogram::from_samples(&t.lateness_us),
            late_commands: t.late_commands,
        }
    }

    /// Lines for the terminal summary.
    pub fn summary(&self, deadline_misses: u64, latency: &Latency) -> String {
        let g = &self.granted;
        let opt = |o: Option<usize>| o.map_or("-".to_string(), |c| c.to_string());
        let mut s = format!(
            "  realtime: SCHED_FIFO {}, cpu {}, controller cpu {}, mlock {}, spin {:.0} us\n",
            g.priority
                .filter(|_| g.sched_fifo)
                .map_or("no".to_string(), |p| format!("yes (priority {p})")),
            opt(g.cpu),
            opt(g.controller_cpu),
            if g.mlock { "yes" } else { "no" },
            self.spin_us
        );
        for r in &self.refused {
            s.push_str(&format!("  realtime: {r}\n"));
        }
        let l = &self.cycle_lateness_us;
        s.push_str(&format!(
            "  realtime: deadline misses {deadline_misses}, late commands {}; cycle lateness p50/p99/p99.9/max {:.1}/{:.1}/{:.1}/{:.1} us\n",
            self.late_commands, l.p50, l.p99, l.p999, l.max
        ));
        let p = &self.plant_step_us;
        s.push_str(&format!(
            "  realtime: controller latency p50/p99/p99.9/max {:.0}/{:.0}/{:.0}/{:.0} us; plant step p50/p99/max {:.1}/{:.1}/{:.1} us, overruns {}\n",
            latency.p50, latency.p99, latency.p999, latency.max, p.p50, p.p99, p.max, self.plant_overruns
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_inclusive_upper_bounds() {
        let h = Histogram::from_samples(&[0.0, 10.0, 10.5, 20.0, 99.0, 150_000.0]);
        assert_eq!(h.le_us.len(), h.counts.len());
        assert_eq!(&h.counts[..4], &[2, 2, 0, 1]);
        assert_eq!(h.above, 1);
        assert_eq!(h.counts.iter().sum::<u64>() + h.above, 6);
    }

    #[test]
    fn report_summarises_the_tick_times() {
        let t = TickTimes {
            lateness_us: (1..=1000).map(f64::from).collect(),
            step_us: vec![5.0; 1000],
            overruns: 2,
            late_commands: 1,
            ticks_late_by_a_period: 0,
        };
        let r = RealtimeReport::new(200.0, Granted::default(), Vec::new(), &t, &[100.0, 3000.0]);
        assert_eq!(r.cycle_lateness_us.p99, 990.0);
        assert_eq!(r.cycle_lateness_us.p999, 999.0);
        assert_eq!(r.cycle_lateness_us.max, 1000.0);
        assert_eq!(r.plant_step_us.p50, 5.0);
        assert_eq!((r.plant_overruns, r.late_commands), (2, 1));
        assert_eq!(r.controller_latency_histogram.counts.iter().sum::<u64>(), 2);
        let s = r.summary(3, &Latency::from_samples(&[100.0, 3000.0]));
        assert!(s.contains("deadline misses 3"), "{s}");
        assert!(s.contains("SCHED_FIFO no"), "{s}");
    }
}
