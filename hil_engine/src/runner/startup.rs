//! Stage 1, start-up: everything before tick 0.
//!
//! The bus goes behind the scenario's bus faults, the recorders open, the controller is
//! spawned (in real time given a CPU of its own and a `SCHED_FIFO` priority below the
//! harness's), the run's state is built, and the controller's first `Ctrl_Heartbeat` is
//! awaited within the start-up timeout. Then the clock starts: in real time tick 0's
//! deadline is one period from now; in lockstep the bus clock is set to tick 0.
//!
//! Why the handshake before the clock: a controller that takes seconds to start (a
//! model loaded, a JIT) must not turn its first ticks into deadline misses, and one that
//! never starts must end the run as `controller_fault` before the harness takes a
//! real-time priority it would then hold for nothing. The handshake goes to the bus
//! directly, past the bus faults: they act from tick 0 on.

use std::time::{Duration, Instant};

use bench_can::faults::FaultyBus;
use can_matrix::interaction::{RxMonitor, TxSchedule};

use super::inbound::{Counters, Watch};
use super::{End, Run, RunBus, RunError, RunOptions, recorded_outputs};
use crate::metrics::{PeriodRecorder, TrackingRecorder};
use crate::realtime::group::{self, ProcessGrant};
use crate::realtime::{self, RealtimeOptions, Refusal};
use crate::record::Recorder;
use crate::scenario::{Mode, Prepared};
use crate::supervise::{ControllerSpec, Supervised, preload};
use crate::types::CylinderRow;

/// What the controller was granted in real time (`None`: not asked for, or refused),
/// what was refused, and what each process of its group has, for the report's
/// `realtime` section.
#[derive(Default)]
pub(super) struct Grants {
    /// The CPU its processes are pinned to.
    pub(super) cpu: Option<usize>,
    /// Their `SCHED_FIFO` priority.
    pub(super) priority: Option<i32>,
    /// The requests the kernel refused, with why.
    pub(super) refused: Vec<Refusal>,
    /// Per process of the controller's group, what it has.
    pub(super) processes: Vec<ProcessGrant>,
}

impl Grants {
    /// In real time, gives every process of the controller's group (led by `ctrl`) the
    /// CPU and priority of `rt_opts` ([`group`]); in lockstep asks for nothing.
    fn ask(ctrl: &Supervised, rt_opts: &RealtimeOptions, realtime: bool) -> Grants {
        if !realtime {
            return Grants::default();
        }
        // The controller gets a CPU of its own (the harness takes another) and a real-time
        // priority below the harness's: on a loaded machine a controller on the normal
        // scheduler misses deadlines whatever the harness does.
        let (cpu, prio) = (
            rt_opts.request.controller_cpu,
            rt_opts.request.controller_priority,
        );
        let (processes, refused) = group::apply(ctrl.pid() as i32, cpu, prio);
        let got = |what: &str| !refused.iter().any(|r| r.what == what);
        Grants {
            cpu: cpu.filter(|_| got("controller_cpu")),
            priority: prio.filter(|_| {
                got("controller_sched_fifo")
                    && processes.iter().all(|p| p.fifo_threads == p.threads)
            }),
            refused,
            processes,
        }
    }
}

impl<'a, B: RunBus> Run<'a, B> {
    /// Starts a run over `bus` (see [`super::run_on`]): up to tick 0, clock started.
    /// `Some(end)` with it if the run ended before tick 0 (no heartbeat, the controller
    /// exited, a signal); the finish still has to be done.
    pub(super) fn start(
        mut bus: B,
        bus_name: String,
        interface: String,
        prepared: Prepared,
        opts: &RunOptions<'a>,
        rt_opts: &RealtimeOptions,
    ) -> Result<(Self, Option<End>), RunError> {
        let sc = &prepared.scenario.file;
        let wiring = std::sync::Arc::new(prepared.bus.clone());
        let realtime = sc.mode == Mode::Realtime;
        bus.set_recv_own(true)?;
        // The harness's side of the bus goes through the scenario's bus faults (an empty
        // plan passes every frame untouched); windows count from tick 0.
        let schedule = prepared.scenario.faults.clone();
        let bus = FaultyBus::new(bus, schedule.bus_plan(sc.seed));
        let names: Vec<String> = prepared.cylinders.iter().map(|c| c.name.clone()).collect();
        let outputs = recorded_outputs(&prepared);
        let output_names: Vec<String> = outputs.iter().map(|(_, n)| n.clone()).collect();
        let mut rec = Recorder::create(&prepared.out_dir, &interface, &names, &output_names)?;
        rec.observe(opts.observer);
        let mut env = sc.controller.env.clone();
        let argv: Vec<String> = prepared
            .controller_argv
            .iter()
            .map(|a| a.replace("{bus}", &bus_name))
            .collect();
        let mut preload_report = None;
        if let Some(p) = &sc.controller.preload {
            // The program was checked in preparation (scenario/prepare.rs).
            let library = preload::library()?;
            let vars = preload::environment(&library, &p.interface, &bus_name, &env)?;
            preload_report = Some(crate::report::PreloadReport {
                interface: p.interface.clone(),
                map: vars
                    .iter()
                    .find(|(k, _)| k == "HIL_CAN_MAP")
                    .map(|(_, v)| v.clone())
                    .unwrap_or_default(),
                library,
            });
            env.extend(vars);
        }
        let spec = ControllerSpec {
            argv,
            env,
            cwd: prepared.controller_cwd.clone(),
            output_limit: crate::supervise::output::DEFAULT_OUTPUT_LIMIT,
        };
        let ctrl = Supervised::spawn(&spec, &prepared.out_dir)?;

        let period = sc.period;
        let ticks = prepared.scenario.ticks();
        let binding = &wiring.loaded.binding;
        let n_inputs = prepared.plant.ports().inputs().len();
        let response = Duration::from_secs_f64(sc.controller.response_timeout_s);
        let delay = sc.controller.command_delay_ticks as usize;
        let miss_window = if realtime {
            "by the next tick's deadline".to_string()
        } else {
            format!("within {response:?}")
        };
        let now = Instant::now();
        let mut run = Run {
            clock: None,
            ctrl,
            rec,
            bus,
            plant_on: vec![false; schedule.plant.len()],
            schedule,
            stop: opts.stop,
            progress: opts.progress,
            tx: TxSchedule::new(binding),
            tx_values: Vec::new(),
            bus_name,
            controller_argv: spec.argv,
            preload: preload_report,
            output_values: vec![0.0; outputs.len()],
            outputs,
            realtime,
            period,
            period_ns: (period * 1e9).round() as u64,
            ticks,
            response,
            miss_window,
            grants: Grants::default(),
            wall_start: now,
            tick_loop_start: now,
            k: 0,
            counters: Counters::new(monitor(&wiring)),
            watch: Watch::default(),
            periods: PeriodRecorder::with_cycles(
                binding
                    .tx
                    .iter()
                    .map(|m| binding.tx_def(m))
                    .chain(binding.rx.iter().map(|m| binding.rx_def(m)))
                    .filter_map(|d| Some((d.id_word(), d.cycle_time()?.as_secs_f64() * 1e6))),
            ),
            trackers: prepared
                .cylinders
                .iter()
                .map(|c| TrackingRecorder::with_steps(&c.reference.steps()))
                .collect(),
            pipeline: std::iter::repeat_n(vec![0.0; n_inputs], delay).collect(),
            last_cmd: vec![0.0; n_inputs],
            refs: Vec::with_capacity(prepared.cylinders.len()),
            inputs: vec![0.0; n_inputs],
            wiring,
            rows: vec![CylinderRow::default(); prepared.cylinders.len()],
            events_shown: 0,
            names,
            prepared,
        };
        let end = run.handshake()?;
        // Once it answered, its processes exist: each gets the grants.
        if end.is_none() {
            run.grants = Grants::ask(&run.ctrl, rt_opts, realtime);
        }
        run.start_clock(rt_opts, end.is_none());
        run.tick_loop_start = Instant::now();
        Ok((run, end))
    }

    /// Waits for the controller's first heartbeat, within the start-up timeout. `Some(end)`
    /// if the run ends here.
    fn handshake(&mut self) -> Result<Option<End>, RunError> {
        let timeout =
            Duration::from_secs_f64(self.prepared.scenario.file.controller.startup_timeout_s);
        let deadline = Instant::now() + timeout;
        loop {
            if self.stopped() {
                return Ok(Some(End::Aborted));
            }
            if let Some(e) = self.ctrl.poll() {
                let what = format!("controller {e} before its first heartbeat");
                self.counters.event(0.0, "controller_exit", what.clone());
                return Ok(Some(End::ControllerFault(what)));
            }
            let now = Instant::now();
            if now >= deadline {
                let what =
                    format!("no heartbeat from the controller within {timeout:?} of its start");
                self.counters.event(0.0, "no_heartbeat", what.clone());
                return Ok(Some(End::ControllerFault(what)));
            }
            let wait = (now + Duration::from_millis(20)).min(deadline);
            // Past the bus faults: they act from tick 0 on.
            if let Some(rx) = self.bus.inner_mut().recv(Some(wait))? {
                self.rec.frame(&rx)?;
                if rx.own {
                    continue;
                }
                // The first heartbeat (or, with a binding that has none, the first valid
                // frame of anything the controller sends) says it is up.
                let binding = &self.wiring.loaded.binding;
                if let Some(f) = self.counters.check(binding, &rx, 0.0)
                    && self.wiring.heartbeat.is_none_or(|h| h == f.message)
                {
                    return Ok(None);
                }
            }
        }
    }

    /// Starts the clock of tick 0. Real time (`run_ticks`: the handshake went well): the
    /// scheduling applied, tick 0's deadline one period from now, the bus faults' windows
    /// counted from it. Otherwise the bus clock at tick 0: 0 on virtual time, tick 0's
    /// wall time on a bus with a clock of its own (see [`super::Joined`]).
    fn start_clock(&mut self, rt_opts: &RealtimeOptions, run_ticks: bool) {
        self.clock =
            (self.realtime && run_ticks).then(|| realtime::Clock::start(rt_opts, self.period_ns));
        match &self.clock {
            Some(clock) => self.bus.set_origin(clock.origin()),
            None => {
                self.bus.inner_mut().set_tick_time(0);
                let origin = self.bus.inner().now();
                self.bus.set_origin(origin);
            }
        }
    }
}

/// The receive monitor of a run. Under pacing the answer and the heartbeat are watched
/// tick by tick (deadline misses, the heartbeat timeout), not by their binding timeouts.
fn monitor(wiring: &crate::scenario::wiring::BusWiring) -> RxMonitor {
    let mut m = RxMonitor::new(&wiring.loaded.binding);
    if let Some((_, answer)) = wiring.pacing {
        m = m.without_timeout(answer);
        if let Some(h) = wiring.heartbeat {
            m = m.without_timeout(h);
        }
    }
    m
}
