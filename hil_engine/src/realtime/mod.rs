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
//! What to ask for comes from two places, merged as [`Settings`]: the scenario's
//! `[realtime]` table (a bench's timing set-up belongs with the test it was tuned for) and
//! `hil run`'s flags, which override it field by field; what neither sets keeps the
//! defaults of [`RealtimeOptions::default`].
//!
//! User documentation: `docs/realtime.md`.

pub mod group;
pub mod pacing;
pub mod sched;
pub mod stats;

use std::time::Duration;

pub use pacing::{Pacer, Schedule};
pub use sched::{Granted, Refusal, Request};
pub use stats::{Histogram, RealtimeReport, TickTimes};

/// Default spin window before each deadline.
///
/// Why 1 ms: the wake-up of a `SCHED_FIFO` thread from `clock_nanosleep` is not bounded by
/// the harness. On the 2-vCPU VM the README's figures come from, `cyclictest -m -p80 -a1
/// -i2000` (nothing else running) shows a 25 us mean but outliers of 0.4-0.8 ms within a
/// minute, and the 500 Hz bench woke up to 1.8 ms late with a 200 us window (one deadline
/// miss in 30 000 ticks) against at most 0.4 ms and no miss with 1 ms. The cost is CPU: a
/// window of `w` keeps the harness's core busy `w / period` of the time. It is capped at
/// half the period ([`effective_spin`]).
pub const DEFAULT_SPIN: Duration = Duration::from_micros(1000);

/// The spin window actually used for a period: `spin`, at most half the period.
///
/// Why the cap: a `SCHED_FIFO` thread that never sleeps trips the kernel's real-time
/// throttling (`sched_rt_runtime_us`, by default 950 ms of every second), which then
/// stops it for 50 ms at a time: with a window of a whole period the bench's lateness went
/// from under 1 ms to 49 ms.
pub fn effective_spin(spin: Duration, period: Duration) -> Duration {
    spin.min(period / 2)
}

/// The `SCHED_FIFO` priorities Linux offers (`sched_get_priority_min/max`).
pub const PRIORITIES: std::ops::RangeInclusive<i32> = 1..=99;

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

/// Real-time settings of which any may be left unset, so that layers can be merged: the
/// scenario's `[realtime]` table, then the command-line flags over it ([`Settings::over`]),
/// then the defaults for what is still unset ([`Settings::options`]). Each field is named
/// after its `hil run` flag. `Some(None)` is an explicit `none` (do not ask for it),
/// `None` is "not set here".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Settings {
    /// `--spin-us`: the spin window before each deadline, µs.
    pub spin_us: Option<u64>,
    /// `--rt-priority`: the harness's `SCHED_FIFO` priority, or `none`.
    pub rt_priority: Option<Option<i32>>,
    /// `--cpu`: the harness's CPU, or `none`.
    pub cpu: Option<Option<usize>>,
    /// `--controller-cpu`: the controller's CPU, or `none`.
    pub controller_cpu: Option<Option<usize>>,
    /// `--controller-rt-priority`: the controller's `SCHED_FIFO` priority, or `none`.
    pub controller_rt_priority: Option<Option<i32>>,
    /// `--no-mlock` (`false`): whether to lock memory.
    pub mlock: Option<bool>,
}

impl Settings {
    /// These settings over `base`: each field set here wins, the others are `base`'s.
    pub fn over(self, base: Settings) -> Settings {
        Settings {
            spin_us: self.spin_us.or(base.spin_us),
            rt_priority: self.rt_priority.or(base.rt_priority),
            cpu: self.cpu.or(base.cpu),
            controller_cpu: self.controller_cpu.or(base.controller_cpu),
            controller_rt_priority: self.controller_rt_priority.or(base.controller_rt_priority),
            mlock: self.mlock.or(base.mlock),
        }
    }

    /// The options to run with: what is set here, [`RealtimeOptions::default`] for the rest.
    pub fn options(&self) -> RealtimeOptions {
        let mut o = RealtimeOptions::default();
        if let Some(us) = self.spin_us {
            o.spin = Duration::from_micros(us);
        }
        let r = &mut o.request;
        r.priority = self.rt_priority.unwrap_or(r.priority);
        r.cpu = self.cpu.unwrap_or(r.cpu);
        r.controller_cpu = self.controller_cpu.unwrap_or(r.controller_cpu);
        r.controller_priority = self.controller_rt_priority.unwrap_or(r.controller_priority);
        r.mlock = self.mlock.unwrap_or(r.mlock);
        o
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
    pub fn start(opts: &RealtimeOptions, period_ns: u64) -> Clock {
        // Before `apply`: its `mlockall` then locks the tables the loop writes.
        let times = TickTimes::default();
        let applied = sched::apply(&opts.request);
        let (mono, wall) = (pacing::mono_now_ns(), bench_can::Timestamp::wall_now().0);
        Clock {
            applied,
            pacer: Pacer::new(effective_spin(opts.spin, Duration::from_nanos(period_ns))),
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
        self.times.lateness_us.record(late as f64 * 1e-3);
    }

    /// Whether the controller had less than half a period to answer tick `k`, whose
    /// tick message left at `sent` (the harness woke or sent late); counted if so.
    pub fn starved(&mut self, k: u64, sent: std::time::Instant) -> bool {
        let window = self.deadline_instant(k + 1).saturating_duration_since(sent);
        let starved = window.as_nanos() < u128::from(self.schedule.period / 2);
        self.times.starved_ticks += u64::from(starved);
        starved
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
            .record(end.saturating_sub(start) as f64 * 1e-3);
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
        controller_processes: Vec<group::ProcessGrant>,
        latency_us: &crate::metrics::LatencyRecorder,
    ) -> RealtimeReport {
        let mut granted = self.applied.granted.clone();
        granted.controller_cpu = controller_cpu;
        granted.controller_priority = controller_priority;
        refused.extend(self.applied.refused.iter().cloned());
        let spin_us = self.pacer.spin().as_secs_f64() * 1e6;
        let times = self.times;
        drop(self.applied);
        let mut report = RealtimeReport::new(spin_us, granted, refused, &times, latency_us);
        report.controller_processes = controller_processes;
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_layer_field_by_field_over_the_defaults() {
        let file = Settings {
            spin_us: Some(50),
            rt_priority: Some(None),
            cpu: Some(Some(3)),
            mlock: Some(false),
            ..Settings::default()
        };
        let flags = Settings {
            spin_us: Some(70),
            cpu: Some(None),
            controller_rt_priority: Some(Some(60)),
            ..Settings::default()
        };
        let o = flags.over(file).options();
        let d = RealtimeOptions::default();
        assert_eq!(o.spin, Duration::from_micros(70), "the flag wins");
        assert_eq!(o.request.priority, None, "the file's `none`, no flag");
        assert_eq!(o.request.cpu, None, "the flag's `none` over the file's 3");
        assert_eq!(o.request.controller_priority, Some(60));
        assert!(!o.request.mlock, "the file's");
        assert_eq!(
            o.request.controller_cpu, d.request.controller_cpu,
            "neither"
        );
        assert_eq!(Settings::default().options(), d);
    }

    #[test]
    fn the_spin_window_is_capped_at_half_the_period() {
        let ms = Duration::from_millis;
        assert_eq!(
            effective_spin(DEFAULT_SPIN, ms(2)),
            ms(1),
            "500 Hz: the default"
        );
        assert_eq!(
            effective_spin(DEFAULT_SPIN, ms(1)),
            Duration::from_micros(500)
        );
        assert_eq!(
            effective_spin(ms(5), ms(2)),
            ms(1),
            "a whole period is refused"
        );
        assert_eq!(effective_spin(Duration::ZERO, ms(2)), Duration::ZERO);
    }
}
