//! Real-time mode: the tick loop paced by the wall clock instead of the controller.
//!
//! In lockstep the plant waits for the controller; in real time it does not. Tick `k`
//! starts at its absolute deadline `t0 + k * period` ([`pacing`]); the plant publishes
//! its frames, the controller has until the *next* tick's deadline to answer (a command
//! not there by then is a deadline miss, the last one is held), the plant steps, and the
//! harness sleeps until the next deadline. To make that schedule hold on a general-purpose
//! kernel the harness asks for `SCHED_FIFO`, a CPU of its own (the controller pinned to
//! another) and locked memory ([`sched`]), and reports what it got. Per tick it records
//! how late it woke, when the sensors left and the command came back, and how long the
//! plant's step took ([`stats`]); the summary goes into `report.json` as `realtime`.
//!
//! User documentation: `docs/realtime.md`.

pub mod pacing;
pub mod sched;
pub mod stats;

use std::time::Duration;

pub use pacing::{Pacer, Schedule};
pub use sched::{Granted, Refusal, Request};
pub use stats::{Histogram, RealtimeReport, TickTimes};

/// Default spin window before each deadline.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(200);

/// How a real-time run paces and schedules itself (ignored in lockstep).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealtimeOptions {
    /// Spin this long before each deadline instead of sleeping ([`pacing`]).
    pub spin: Duration,
    /// Scheduler, CPUs and memory to ask for.
    pub request: Request,
}

impl Default for RealtimeOptions {
    fn default() -> Self {
        RealtimeOptions {
            spin: DEFAULT_SPIN,
            request: Request::default(),
        }
    }
}

/// The real-time side of one run: the settings in force, the schedule, the tick times.
///
/// Created right before tick 0 (after the controller is up, so nothing it starts
/// inherits the harness's scheduling), finished right after the last tick (which
/// restores the normal scheduler before the controller is stopped).
#[derive(Debug)]
pub struct Clock {
    applied: sched::Applied,
    pacer: Pacer,
    schedule: Schedule,
    /// Wall-clock (`CLOCK_REALTIME`) time of tick 0's deadline, ns.
    origin_wall_ns: u64,
    /// What each tick recorded.
    pub times: TickTimes,
}

impl Clock {
    /// Applies `opts.request` (the harness thread's part) and schedules tick 0 one period
    /// from now.
    pub fn start(opts: &RealtimeOptions, period_ns: u64, ticks: u64) -> Clock {
        let applied = sched::apply(&opts.request);
        let times = TickTimes::with_capacity(ticks as usize);
        let (mono, wall) = (pacing::mono_now_ns(), bench_can::Timestamp::wall_now().0);
        Clock {
            applied,
            pacer: Pacer::new(opts.spin),
            schedule: Schedule {
                t0: mono + period_ns,
                period: period_ns,
            },
            origin_wall_ns: wall + period_ns,
            times,
        }
    }

    /// Tick 0's deadline on the wall clock (the bus clock of SocketCAN and of a virtual
    /// bus in real time): where fault windows count from.
    pub fn origin(&self) -> bench_can::Timestamp {
        bench_can::Timestamp(self.origin_wall_ns)
    }

    /// Waits for tick `k`'s deadline and records how late it woke.
    pub fn wait_tick(&mut self, k: u64) {
        let deadline = self.schedule.deadline(k);
        let woke = self.pacer.wait_until(deadline);
        let late = woke.saturating_sub(deadline);
        if late > self.schedule.period {
            self.times.ticks_late_by_a_period += 1;
        }
        self.times.lateness_us.push(late as f64 * 1e-3);
    }

    /// Tick `k`'s deadline as an `Instant` (for the bus's receive deadline).
    pub fn deadline_instant(&self, k: u64) -> std::time::Instant {
        pacing::instant_at(self.schedule.deadline(k))
    }

    /// Where the spin window before tick `k`'s deadline starts, as an `Instant`.
    pub fn spin_start(&self, k: u64) -> std::time::Instant {
        let d = self.schedule.deadline(k);
        pacing::instant_at(d.saturating_sub(self.pacer.spin().as_nanos() as u64))
    }

    /// Runs tick `k`'s plant step, recording its duration and whether the step itself
    /// crossed the next tick's deadline (an overrun: started before it, ended after it; a
    /// step that starts late because the answer came late is the controller's miss).
    pub fn time_step<R>(&mut self, k: u64, step: impl FnOnce() -> R) -> R {
        let start = pacing::mono_now_ns();
        let r = step();
        let end = pacing::mono_now_ns();
        self.times
            .step_us
            .push(end.saturating_sub(start) as f64 * 1e-3);
        let next = self.schedule.deadline(k + 1);
        if start < next && end > next {
            self.times.overruns += 1;
        }
        r
    }

    /// Counts a `Valve_Cmd` that arrived after its tick's window.
    pub fn late_command(&mut self) {
        self.times.late_commands += 1;
    }

    /// Restores the normal scheduling and summarises the run: `controller_cpu`,
    /// `controller_priority` and `refused` are the supervisor's part (pinning and
    /// prioritising the controller), `latency_us` the controller latencies.
    pub fn finish(
        self,
        controller_cpu: Option<usize>,
        controller_priority: Option<i32>,
        mut refused: Vec<Refusal>,
        latency_us: &[f64],
    ) -> RealtimeReport {
        let mut granted = self.applied.granted.clone();
        granted.controller_cpu = controller_cpu;
        granted.controller_priority = controller_priority;
        refused.extend(self.applied.refused.iter().cloned());
        let spin_us = self.pacer.spin().as_secs_f64() * 1e6;
        let times = self.times;
        drop(self.applied);
        RealtimeReport::new(spin_us, granted, refused, &times, latency_us)
    }
}
