//! Stage 3, the finish: however the run ended, the controller is stopped and reaped,
//! the recorders flushed, and the [`Report`] made from what was counted.
//!
//! Why in this order: the real-time scheduling goes first (the harness must not wait on
//! the controller's exit at `SCHED_FIFO`), a completed run tells the controller
//! `Finished` so that a polite one leaves by itself, and the logs are flushed before any
//! figure is computed, so that a report never describes more than the logs show.

use super::publish::Status;
use super::{End, FINISH_WAIT, Run, RunBus, RunError, STOP_GRACE};
use crate::report::{CanReport, CylinderReport, Evidence, Outcome, Report, Verdict};
use crate::scenario::wiring::SourceKind;
use crate::supervise::Ended;
use bench_can::CanBus;
use std::time::{Duration, Instant};

/// How long a controller killed by a termination signal may precede hil's own stop and
/// still count as part of it (the two are signalled together; the order is the kernel's).
const SHARED_STOP_WINDOW: Duration = Duration::from_millis(500);

impl<B: RunBus> Run<'_, B> {
    /// A batch engine signals every process of a job at once (Slurm's requeue, preemption
    /// and `scancel` send SIGTERM to the whole job step; a terminal's Ctrl-C reaches the
    /// whole foreground group): the controller may die of it a moment before hil's own
    /// handler runs. Such a run was stopped, not failed by its controller — recorded as a
    /// controller fault it would be kept by a campaign's resume as complete. A controller
    /// killed by SIGTERM, SIGINT or SIGHUP (not by us) whose end is followed within
    /// [`SHARED_STOP_WINDOW`] by hil's stop makes the run [`End::Aborted`].
    fn stop_that_reached_the_controller_first(
        &self,
        end: End,
        ended: &Ended,
        stopped_by_us: bool,
    ) -> End {
        let termination = matches!(ended, Ended::Signalled(s)
            if [libc::SIGTERM, libc::SIGINT, libc::SIGHUP].contains(s));
        if !matches!(end, End::ControllerFault(_)) || !termination || stopped_by_us {
            return end;
        }
        let until = Instant::now() + SHARED_STOP_WINDOW;
        while !self.stopped() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        if self.stopped() { End::Aborted } else { end }
    }

    /// Ends the run that ended as `end`: stops the controller, flushes the recorders,
    /// returns the report and the evidence.
    pub(super) fn finish(mut self, end: End) -> Result<Outcome, RunError> {
        let loop_wall = self.tick_loop_start.elapsed().as_secs_f64();
        // The normal scheduler again before anything waits on the controller.
        let realtime_report = self.clock.take().map(|clock| {
            clock.finish(
                self.grants.cpu,
                self.grants.priority,
                std::mem::take(&mut self.grants.refused),
                std::mem::take(&mut self.grants.processes),
                &self.counters.latency_us,
            )
        });
        if matches!(end, End::Completed) {
            self.tell_finished()?;
        }
        self.show_events();
        let (ended, stopped_by_us) = match end {
            // Told `Finished`: a polite controller leaves by itself.
            End::Completed => self.ctrl.finish(FINISH_WAIT, STOP_GRACE),
            _ => self.ctrl.stop(STOP_GRACE),
        };
        let end = self.stop_that_reached_the_controller_first(end, &ended, stopped_by_us);
        self.rec.flush()?;
        let wall = self.wall_start.elapsed().as_secs_f64();
        let sim = self.k as f64 * self.period;

        let verdict_hint = match &end {
            // A controller that crashed on its way out after a complete run still
            // crashed: a CI job must see it, not a pass.
            End::Completed => match &ended {
                Ended::Signalled(_) if !stopped_by_us => Some((
                    Verdict::ControllerFault,
                    format!("the controller was {ended} after the run finished"),
                )),
                _ => None,
            },
            End::Aborted => Some((Verdict::Aborted, "aborted by a signal".to_string())),
            End::ControllerFault(why) => Some((Verdict::ControllerFault, why.clone())),
            End::PlantFailed(why) => Some((Verdict::InternalError, why.clone())),
        };
        let cylinders = self
            .prepared
            .cylinders
            .iter()
            .zip(&self.trackers)
            .map(|(c, t)| {
                (
                    c.name.clone(),
                    CylinderReport {
                        metrics: t.metrics(),
                    },
                )
            })
            .collect();
        let can = self.can_report();
        let mut report = Report::new(
            &self.prepared.scenario,
            verdict_hint,
            sim,
            wall,
            loop_wall,
            cylinders,
            can,
            self.counters.events,
            self.counters.counts,
        );
        report.bus = self.bus_name;
        report.realtime = realtime_report;
        report.controller = self.controller_argv;
        report.controller_pid = Some(self.ctrl.pid());
        report.controller_end = Some(describe(&ended, stopped_by_us));
        report.controller_preload = self.preload;
        Ok(Outcome {
            report,
            evidence: Evidence {
                cylinders: self.names.into_iter().zip(self.trackers).collect(),
                latency_us: self.counters.latency_us,
            },
            out_dir: self.prepared.out_dir.clone(),
        })
    }

    /// A completed run: the status messages once more, in mode `finished` (stamped at the
    /// end of the last tick in lockstep), and their echoes logged. What the controller
    /// sends after the end is not part of the run.
    fn tell_finished(&mut self) -> Result<(), RunError> {
        if !self.realtime {
            self.bus.inner_mut().set_tick_time(self.k * self.period_ns);
        }
        let status = Status {
            finished: true,
            ..Status::default()
        };
        let t = self.k as f64 * self.period;
        for pos in 0..self.wiring.tx.len() {
            if self.wiring.tx[pos]
                .sources
                .iter()
                .any(|s| matches!(s.kind, SourceKind::Mode { .. }))
            {
                self.publish_message(pos, t, status, true)?;
            }
        }
        // Only our own echo.
        while let Some(rx) = self.bus.try_recv()? {
            if rx.own {
                self.log(&rx)?;
            }
        }
        self.take_bus_events();
        Ok(())
    }

    /// The per-id figures, with each received message's timeouts, CRC and counter errors.
    fn period_stats(&self) -> Vec<crate::metrics::PeriodStats> {
        let binding = &self.wiring.loaded.binding;
        let mut stats = self.periods.stats(&binding.dbc);
        for s in stats
            .iter_mut()
            .filter(|s| s.source == crate::metrics::FrameSource::Controller)
        {
            if let Some(m) = binding
                .rx
                .iter()
                .position(|m| s.name.as_deref() == Some(binding.rx_def(m).name()))
            {
                let counts = self.counters.monitor.counts(m);
                s.timeouts = counts.timeouts;
                s.counter_errors = counts.counter_errors;
                s.lost = counts.lost;
                s.crc_errors = self.counters.crc_errors_of(m);
            }
        }
        stats
    }

    /// The report's `can` section from the counts, the wire figures and the log.
    fn can_report(&self) -> CanReport {
        let counters = &self.counters;
        let stats = self.bus.inner().wire_stats();
        let alive_lost: u64 = (0..self.wiring.rx.len())
            .map(|m| counters.monitor.counts(m).lost)
            .sum();
        CanReport {
            deadline_misses: counters.deadline_misses,
            frames_lost: alive_lost + stats.dropped,
            crc_errors: counters.bad.crc_errors,
            bus_load_percent: stats.load_percent(),
            latency_us: counters.latency_us.latency(),
            frames_total: self.rec.frames(),
            frames_from_controller: counters.frames_from_controller,
            frames_from_others: counters.frames_from_others,
            alive_gaps: counters.bad.alive_gaps,
            bad_frames: counters.bad.clone(),
            send_errors: counters.send_errors,
            sensor_frames_withheld: counters.sensor_withheld,
            safe_state_trips: ["safe_state", "estop"]
                .iter()
                .filter_map(|k| counters.counts.get(*k))
                .sum(),
            periods: self.period_stats(),
            periods_untracked_frames: self.periods.untracked(),
        }
    }
}

/// How the controller ended, in words (the report's `controller_end`).
fn describe(ended: &Ended, stopped_by_us: bool) -> String {
    let by_us = if stopped_by_us {
        " (stopped by hil)"
    } else {
        ""
    };
    match ended {
        Ended::Exited(c) => format!("exited with status {c}{by_us}"),
        Ended::Signalled(s) => format!("killed by signal {s}{by_us}"),
    }
}
