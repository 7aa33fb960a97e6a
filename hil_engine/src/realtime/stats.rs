//! Per-tick timing of a real-time run and its summary in `report.json` (`realtime`).
//!
//! Samples are summarised as they come, in tables allocated before the tick loop (and so
//! locked by `mlockall`): memory does not grow with the run's length, and the loop never
//! allocates. Percentiles are nearest-rank to three significant digits, the coarse
//! [`Histogram`]s exact ([`LatencyRecorder`]).

use serde::{Deserialize, Serialize};

pub use crate::metrics::{BUCKETS_US, Histogram};
use crate::metrics::{Latency, LatencyRecorder};

use super::sched::{Granted, Refusal};

/// What a real-time run records per tick.
#[derive(Debug, Clone, Default)]
pub struct TickTimes {
    /// Wake-up time minus deadline, µs (>= 0).
    pub lateness_us: LatencyRecorder,
    /// The plant's step, µs.
    pub step_us: LatencyRecorder,
    /// Steps that started before the next tick's deadline and ended after it.
    pub overruns: u64,
    /// `Valve_Cmd`s that arrived after their tick's window (found at the next tick).
    pub late_commands: u64,
    /// Ticks that started more than one period late.
    pub ticks_late_by_a_period: u64,
    /// Ticks whose tick message the harness sent so late that the controller had less
    /// than half a period to answer: a missing answer there is the harness's miss.
    pub starved_ticks: u64,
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
    /// Ticks whose tick message went out so late (the harness or its machine stalled)
    /// that the controller had less than half a period to answer. A missing answer in
    /// such a tick is not the controller's deadline miss (not in `can.deadline_misses`,
    /// not towards `max_consecutive_misses`): it is counted here and as a
    /// `harness_late` event.
    #[serde(default)]
    pub starved_ticks: u64,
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
        latency_us: &LatencyRecorder,
    ) -> RealtimeReport {
        RealtimeReport {
            spin_us,
            granted,
            refused,
            controller_processes: Vec::new(),
            cycle_lateness_us: t.lateness_us.latency(),
            ticks_late_by_a_period: t.ticks_late_by_a_period,
            starved_ticks: t.starved_ticks,
            plant_step_us: t.step_us.latency(),
            plant_overruns: t.overruns,
            controller_latency_histogram: latency_us.histogram().clone(),
            cycle_lateness_histogram: t.lateness_us.histogram().clone(),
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
            "  realtime: deadline misses {deadline_misses}, late commands {}, ticks the harness was late for {}; cycle lateness p50/p99/p99.9/max {:.1}/{:.1}/{:.1}/{:.1} us\n",
            self.late_commands, self.starved_ticks, l.p50, l.p99, l.p999, l.max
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
    fn report_summarises_the_tick_times() {
        let mut t = TickTimes {
            overruns: 2,
            late_commands: 1,
            ..TickTimes::default()
        };
        for k in 1..=1000 {
            t.lateness_us.record(f64::from(k));
            t.step_us.record(5.0);
        }
        let mut latency = LatencyRecorder::default();
        latency.record(100.0);
        latency.record(3000.0);
        let r = RealtimeReport::new(200.0, Granted::default(), Vec::new(), &t, &latency);
        // Three significant digits, rounded up; the maximum exact.
        let l = &r.cycle_lateness_us;
        assert!((990.0..=990.0 * 1.001).contains(&l.p99), "{l:?}");
        assert!((999.0..=999.0 * 1.001).contains(&l.p999), "{l:?}");
        assert_eq!(l.max, 1000.0);
        assert!((5.0..=5.0 * 1.001).contains(&r.plant_step_us.p50));
        assert_eq!((r.plant_overruns, r.late_commands), (2, 1));
        assert_eq!(r.controller_latency_histogram.counts.iter().sum::<u64>(), 2);
        let s = r.summary(3, &Latency::from_samples(&[100.0, 3000.0]));
        assert!(s.contains("deadline misses 3"), "{s}");
        assert!(s.contains("SCHED_FIFO no"), "{s}");
    }
}
