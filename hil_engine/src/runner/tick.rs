//! Stage 2, the ticks: one tick of the protocol (module [`super`]) per call of
//! [`Run::tick`], in both modes.
//!
//! Why one method per step of the protocol: each step is short and has one reason to
//! change (the frames the plant sends, how long the answer is waited for, when the
//! watchdog trips, what the valves get), and the order between them is the contract the
//! controller relies on; [`Run::tick`] shows that order on one screen. The steps share
//! the run's state ([`Run`]) and nothing else: a tick in lockstep and one in real time
//! differ only where the real-time clock is asked (`self.clock`).

use std::time::Instant;

use bench_can::faults::FaultyBus;
use bench_can::frame::CanAnyFrame;
use bench_can::{BusError, CanBus, Received};

use can_matrix::binding::OnTimeout;
use plant_models::OutputPort;

use super::inbound::Counters;
use super::{End, Run, RunBus, RunError, SAFE_STATE_HOLD_S, plant_faults};
use crate::record::TimingRow;
use crate::scenario::wiring::{BusWiring, SinkKind};
use crate::types::CylinderRow;

impl<B: RunBus> Run<'_, B> {
    /// Ticks from `self.k` to the last, or until the run ends early.
    pub(super) fn tick_loop(&mut self) -> Result<End, RunError> {
        while self.k < self.ticks {
            match self.tick() {
                Ok(Some(end)) => return Ok(end),
                Ok(None) => {}
                // A plant that diverges (its parameters, not the harness) still gets its
                // run written: the logs up to this tick, the report with the reason.
                Err(RunError::Plant(e)) => {
                    let t = self.k as f64 * self.period;
                    let what = format!("the plant failed to step at t = {t:.3} s: {e}");
                    self.counters.event(t, "plant_failure", what.clone());
                    return Ok(End::PlantFailed(what));
                }
                Err(e) => return Err(e),
            }
        }
        Ok(End::Completed)
    }

    /// Tick `self.k`: `Some(end)` if the run ends in it (a signal, the controller's exit,
    /// the end of a safe state's or an E-stop's hold), before the plant steps.
    fn tick(&mut self) -> Result<Option<End>, RunError> {
        let k = self.k;
        if self.stopped() {
            return Ok(Some(End::Aborted));
        }
        if let Some(e) = self.ctrl.poll() {
            let what = format!("controller {e} at tick {k}");
            self.counters
                .event(k as f64 * self.period, "controller_exit", what.clone());
            return Ok(Some(End::ControllerFault(what)));
        }
        let t = k as f64 * self.period;
        match self.clock.as_mut() {
            Some(clock) => clock.wait_tick(k),
            None => self.bus.inner_mut().set_tick_time(k * self.period_ns),
        }
        self.bus.pump();
        self.leftovers()?;
        // Plant faults whose window opens or closes at this tick (they show in the
        // outputs after this tick's step).
        plant_faults::switch(
            self.prepared.plant.as_mut(),
            &self.schedule.plant,
            &mut self.plant_on,
            t,
            self.period,
            &mut self.counters,
        )?;
        // The references of tick k, per cylinder (sent, and recorded with the step).
        self.refs.clear();
        self.refs.extend(
            self.prepared
                .cylinders
                .iter()
                .map(|c| c.reference.sample(t)),
        );
        // 1. The plant's frames for tick k: the tick message (`Sync`), and once
        // everything that preceded it on the bus is read (an E-stop among it shows in
        // this tick), the rest.
        let sync_sent = self.send_sync(t)?;
        let safe = self.watch.safe_since.is_some();
        let estopped = self.watch.estop.is_some();
        self.publish(t, safe, estopped)?;
        // What the faults did to this tick's frames, before what the controller makes of it.
        self.take_bus_events();
        // 2. The controller's answer (not waited for in the safe state or E-stop).
        let halted = safe || estopped;
        let (answer, latency) = self.answer(t, halted, sync_sent)?;
        self.take_bus_events();
        // Real time: a tick message sent too late left the controller no fair window.
        let starved =
            !answer && !halted && self.clock.as_mut().is_some_and(|c| c.starved(k, sync_sent));
        if let Some(end) = self.watchdog(t, safe, answer, starved) {
            return Ok(Some(end));
        }
        // 3. The command that drives this step.
        self.apply(t, latency)?;
        self.k += 1;
        if let Some(p) = self.progress {
            p(self.k, self.ticks);
        }
        Ok(None)
    }

    /// What came after the last tick's window belongs to it: a late Valve_Cmd (held as
    /// the latest command), heartbeats, E-stop requests from a third node. In lockstep
    /// too, so an E-stop sent between two ticks shows in the very next `Plant_Status`,
    /// and a stale command is not taken for this tick's answer. (A controller that keeps
    /// the contract sends nothing after `Valve_Cmd`, so this reads nothing and lockstep
    /// logs stay reproducible.)
    fn leftovers(&mut self) -> Result<(), RunError> {
        while let Some(rx) = self.bus.try_recv()? {
            self.take_bus_events();
            self.log(&rx)?;
            self.leftover(&rx);
        }
        Ok(())
    }

    /// One frame (logged) that belongs to the last tick: see [`Self::leftovers`].
    fn leftover(&mut self, rx: &Received) {
        if rx.own {
            return;
        }
        let seen = self.k.saturating_sub(1);
        let prev = seen as f64 * self.period;
        // Halted (safe state, E-stop), commands are not waited for: none is late.
        let halted = self.watch.halted();
        let answer = self.counters.inbound(
            &self.wiring,
            rx,
            prev,
            seen,
            &mut self.watch,
            &mut self.last_cmd,
        );
        if answer
            && !halted
            && let Some(clock) = self.clock.as_mut()
        {
            clock.late_command();
        }
    }

    /// Sends tick `self.k`'s tick message (`Sync`; nothing without pacing) and returns
    /// when it left (where the controller's latency counts from). On a bus whose order is
    /// made elsewhere ([`RunBus::orders_by_echo`]: SocketCAN, a broker in another
    /// process) it then reads up to the tick message's own echo: a frame that reached
    /// the bus after the drain but before it (an operator's `EStop_Req`, a late command)
    /// is the last tick's, and an E-stop among them shows in this tick's status, as the
    /// bus order says it must. The wait is bounded ([`echo_wait`]): a receive fault that
    /// swallows the echo costs that, not the run.
    fn send_sync(&mut self, t: f64) -> Result<Instant, RunError> {
        let sent = Instant::now();
        let Some((pos, _)) = self.wiring.pacing else {
            return Ok(sent);
        };
        let status = self.status(self.watch.safe_since.is_some(), self.watch.estop.is_some());
        let on_wire = self.publish_message(pos, t, status, false)?;
        if on_wire > 0 && self.bus.inner().orders_by_echo() {
            let deadline = sent + echo_wait(self.period);
            let binding = &self.wiring.loaded.binding;
            let tick_id = binding
                .tx_def(&binding.tx[self.wiring.tx[pos].message])
                .id_word();
            while let Some(rx) = self.bus.recv(Some(deadline))? {
                self.take_bus_events();
                self.log(&rx)?;
                if rx.own && bench_can::frame::id_word(&rx.frame) == tick_id {
                    break;
                }
                self.leftover(&rx);
            }
        }
        Ok(sent)
    }

    /// Sends the plant's frames of tick `self.k` at time `t` after the tick message:
    /// every other message of the run that is due, in the binding's order, its status
    /// signals from `safe` and `estopped`.
    fn publish(&mut self, t: f64, safe: bool, estopped: bool) -> Result<(), RunError> {
        let status = self.status(safe, estopped);
        let tick = self.wiring.pacing.map(|(pos, _)| pos);
        for pos in 0..self.wiring.tx.len() {
            if Some(pos) != tick {
                self.publish_message(pos, t, status, false)?;
            }
        }
        Ok(())
    }

    /// Waits for the paced controller's answer for tick `self.k` (time `t`): in lockstep up
    /// to the response timeout after `sync_sent`, in real time up to the next tick's
    /// deadline, not at all when `halted` (what is there is still read). A free-running
    /// controller is not waited for: what it sends until the deadline is read. Returns
    /// whether the answer came, and its latency, µs (not when halted).
    fn answer(
        &mut self,
        t: f64,
        halted: bool,
        sync_sent: Instant,
    ) -> Result<(bool, Option<f64>), RunError> {
        let k = self.k;
        let deadline = match &self.clock {
            _ if halted => sync_sent,
            Some(clock) => clock.deadline_instant(k + 1),
            None => sync_sent + self.response,
        };
        // Real time: block until the spin window before the deadline, then poll up to it,
        // so that a missing answer does not make the next tick wake late.
        let spin_from = self
            .clock
            .as_ref()
            .filter(|_| !halted)
            .map(|clock| clock.spin_start(k + 1));
        let mut answer = false;
        let mut latency = None;
        loop {
            let wait = match spin_from {
                Some(s) if Instant::now() < s => s,
                _ => deadline,
            };
            let Some(rx) = self.bus.recv(Some(wait))? else {
                if wait == deadline {
                    break;
                }
                continue;
            };
            self.take_bus_events();
            self.log(&rx)?;
            if rx.own {
                continue;
            }
            if self
                .counters
                .inbound(&self.wiring, &rx, t, k, &mut self.watch, &mut self.last_cmd)
            {
                answer = true;
                if !halted {
                    let us = sync_sent.elapsed().as_secs_f64() * 1e6;
                    self.counters.latency_us.record(us);
                    latency = Some(us);
                    break;
                }
            }
        }
        Ok((answer, latency))
    }

    /// The supervision after the answer of tick `self.k` (time `t`; `safe`: the safe state
    /// held at the top of the tick): an E-stop or a safe state held long enough ends the
    /// run; otherwise the answer is taken or the miss counted, and too many misses in a
    /// row or a silent heartbeat trip the safe state. A tick `starved` of its window by
    /// the harness's own lateness (real time) is no miss of the controller's.
    fn watchdog(&mut self, t: f64, safe: bool, answer: bool, starved: bool) -> Option<End> {
        let (k, period) = (self.k, self.period);
        let limits = &self.prepared.scenario.file.controller;
        if let Some(e) = &self.watch.estop {
            // Latched (in this tick or before): held, then the run ends.
            if (k - e.tick) as f64 * period >= SAFE_STATE_HOLD_S - 1e-12 {
                return Some(End::ControllerFault(format!(
                    "E-stop: EStop_Req from {} ({}) at t = {:.3} s",
                    e.info.source, e.info.reason, e.t_s
                )));
            }
        } else if !safe {
            let counters = &mut self.counters;
            match answer {
                // The command is already the latest (received into `last_cmd`).
                true => counters.consecutive_misses = 0,
                false if self.wiring.pacing.is_none() => {}
                false if starved => {
                    counters.event(
                        t,
                        "harness_late",
                        format!(
                            "tick {k}: the harness sent its tick message too late for the \
                             controller to answer by the next deadline (not the controller's miss)"
                        ),
                    );
                    // Nor does it count towards the heartbeat's silence: the ticks the
                    // harness then sends back to back take no time the controller had.
                    self.watch.last_heartbeat_tick += 1;
                }
                false => {
                    counters.deadline_misses += 1;
                    counters.consecutive_misses += 1;
                    counters.event(
                        t,
                        "deadline_miss",
                        format!("no Valve_Cmd for tick {k} {}", self.miss_window),
                    );
                }
            }
            let silent = k.saturating_sub(self.watch.last_heartbeat_tick) as f64 * period;
            let stale = stale_messages(
                &self.wiring,
                counters,
                k * self.period_ns,
                t,
                &mut self.last_cmd,
            );
            let why = if counters.consecutive_misses >= limits.max_consecutive_misses {
                Some(format!(
                    "{} consecutive deadline misses",
                    counters.consecutive_misses
                ))
            } else if self.wiring.pacing.is_some()
                && self.wiring.heartbeat.is_some()
                && silent > limits.heartbeat_timeout_s + 1e-12
            {
                // Paced: the heartbeat is watched tick by tick. A free-running controller's
                // heartbeat message times out by its binding timeout (`stale` above), as
                // its cycle time may well exceed `heartbeat_timeout_s`.
                Some(format!("no heartbeat for {silent:.3} s"))
            } else {
                stale
            };
            if let Some(why) = why {
                counters.event(t, "safe_state", format!("watchdog: {why}; valves centred"));
                self.watch.safe_since = Some(k);
                self.watch.safe_reason = format!("{why} at t = {t:.3} s");
            }
        } else if self
            .watch
            .safe_since
            .is_some_and(|s| (k - s) as f64 * period >= SAFE_STATE_HOLD_S)
        {
            return Some(End::ControllerFault(format!(
                "safe state: {}",
                self.watch.safe_reason
            )));
        }
        None
    }

    /// Applies the command due at tick `self.k` (time `t`; centred valves when halted)
    /// with the load disturbances, records the tick (`signals.csv` with the references
    /// `refs`, `timing.csv` with the answer's `latency`, the events), and steps the plant
    /// one period (timed in real time).
    fn apply(&mut self, t: f64, latency: Option<f64>) -> Result<(), RunError> {
        // The commands through their delay: the latest in, the oldest out.
        self.pipeline.push_back(self.last_cmd.clone());
        let applied = self.pipeline.pop_front().unwrap_or_default();
        self.inputs.iter_mut().for_each(|x| *x = 0.0);
        // Halted (safe state, E-stop): nothing the controller commands gets through.
        if !self.watch.halted() {
            for &i in &self.wiring.commanded {
                self.inputs[i] = applied[i];
            }
        }
        let truth = self.prepared.plant.true_outputs();
        for (i, c) in self.prepared.cylinders.iter().enumerate() {
            let u = self.inputs[c.valve_command];
            let load = c.disturbance.as_ref().map_or(0.0, |d| d.force(t));
            if let Some(f) = c.external_force {
                self.inputs[f] = load;
            }
            let tv = |i: Option<OutputPort>| i.map_or(0.0, |i| truth[i]);
            self.rows[i] = CylinderRow {
                reference: self.refs[i].position,
                position: truth[c.position],
                velocity: tv(c.velocity),
                pressure_cap: tv(c.pressure_cap),
                pressure_rod: tv(c.pressure_rod),
                command: u,
                disturbance: load,
                spool: tv(c.spool),
            };
            self.trackers[i].push_row(t, &self.rows[i]);
        }
        for (v, (i, _)) in self.output_values.iter_mut().zip(&self.outputs) {
            *v = truth[*i];
        }
        self.rec
            .signals(t, self.watch.halted(), &self.rows, &self.output_values)?;
        self.rec.timing(TimingRow {
            t_s: t,
            latency_us: latency,
            deadline_misses: self.counters.deadline_misses,
        })?;
        self.show_events();
        let (plant, period, inputs) = (&mut self.prepared.plant, self.period, &self.inputs);
        match self.clock.as_mut() {
            Some(clock) => clock.time_step(self.k, || plant.step(period, inputs))?,
            None => plant.step(period, inputs)?,
        }
        Ok(())
    }

    /// Logs a frame received in the tick loop (the candump log, the per-id periods).
    pub(super) fn log(&mut self, rx: &Received) -> Result<(), RunError> {
        self.rec.frame(rx)?;
        self.periods.observe(rx);
        Ok(())
    }

    /// Moves the bus faults' events into the report's.
    pub(super) fn take_bus_events(&mut self) {
        self.counters
            .take_bus_events(&mut self.bus, &self.schedule.bus_index);
    }

    /// Shows the observer the events recorded since the last call.
    pub(super) fn show_events(&mut self) {
        for e in &self.counters.events[self.events_shown..] {
            self.rec.event(e);
        }
        self.events_shown = self.counters.events.len();
    }
}

/// Sends one of the harness's frames through the bus faults; returns how many frames
/// went on the wire now (0: a fault dropped or holds it, see [`FaultyBus::send_through`]).
/// A refusal because the harness's side is bus-off (an injected `bus_off`) is counted,
/// not fatal.
pub(super) fn send<B: CanBus>(
    bus: &mut FaultyBus<B>,
    frame: &CanAnyFrame,
    counters: &mut Counters,
) -> Result<usize, RunError> {
    match bus.send_through(frame) {
        Ok(n) => Ok(n),
        Err(BusError::BusOff { .. }) => {
            counters.send_errors += 1;
            Ok(0)
        }
        Err(e) => Err(e.into()),
    }
}

/// The received messages that went stale at tick time `now_ns` (run time `t`), each an
/// `rx_timeout` event, their inputs handled as the binding says: held, zeroed (in
/// `commands`), or the safe state (the reason, returned). Under pacing the answer and the
/// heartbeat are not among them (the monitor does not time them out): the deadline misses
/// and the heartbeat timeout watch those, tick by tick.
fn stale_messages(
    wiring: &BusWiring,
    counters: &mut Counters,
    now_ns: u64,
    t: f64,
    commands: &mut [f64],
) -> Option<String> {
    let binding = &wiring.loaded.binding;
    let now = std::time::Duration::from_nanos(now_ns);
    let mut trip = None;
    for m in counters
        .monitor
        .timeouts(binding, now, std::time::Duration::ZERO)
    {
        let msg = &binding.rx[m];
        let name = binding.rx_def(msg).name();
        let timeout_ms = msg.timeout.map_or(0.0, |d| d.as_secs_f64() * 1e3);
        let what = match msg.on_timeout {
            OnTimeout::SafeState => {
                trip.get_or_insert_with(|| format!("{name} not received for {timeout_ms} ms"));
                "safe state"
            }
            OnTimeout::Hold => "its values held",
            OnTimeout::Zero => {
                for sink in &wiring.rx[m].sinks {
                    if let SinkKind::Input(i) = sink.kind {
                        commands[i] = 0.0;
                    }
                }
                "its values zeroed"
            }
        };
        counters.event(
            t,
            "rx_timeout",
            format!("{name}: nothing received for its timeout of {timeout_ms} ms; {what}"),
        );
    }
    trip
}

/// How long [`Run::send_sync`] waits at most for the `Sync`'s echo: a quarter period, at
/// most 1 ms. The echo takes microseconds on vcan or the virtual bus, and on a real
/// interface comes when the frame won arbitration (about 250 us at 500 kbit/s behind a
/// frame in progress); the bound matters only when a fault swallows the echo, and leaves
/// a real-time tick most of its answer window.
fn echo_wait(period: f64) -> std::time::Duration {
    std::time::Duration::from_secs_f64((period / 4.0).min(1e-3))
}
