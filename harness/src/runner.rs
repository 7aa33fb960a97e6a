//! The runner: one tick loop, the controller in another process, over any bench_can bus,
//! in lockstep (virtual time) or in real time.
//!
//! # Buses and modes
//!
//! The loop is generic over [`RunBus`] (a [`CanBus`] with a clock to set and wire
//! figures), chosen by the scenario's `bus`:
//!
//! * `virtual:` / `virtual:NAME` — the runner hosts the virtual bus ([`Host`]). In
//!   lockstep it runs on virtual time: runs are reproducible bit for bit. In real time
//!   the `Host` runs on the wall clock.
//! * `socketcan:IFACE` — the runner joins a kernel interface (`vcan0`, `can0`) opened
//!   with [`bench_can::open`] ([`Joined`]), and so does the controller. Frames carry the
//!   kernel's timestamps; a lockstep run over SocketCAN is paced by the controller's
//!   answers like any lockstep run but is **not** reproducible bit for bit (timestamps,
//!   and whatever else is on the interface). Fault windows still count ticks: the bus
//!   clock the faults see is tick 0's wall time plus `k * period`.
//!
//! In lockstep, a tick starts as soon as the last one is done. In real time
//! ([`crate::realtime`]) tick `k` starts at its absolute deadline `t0 + k * period`, the
//! controller has until the next tick's deadline to answer, and the tick's timing is
//! recorded (report `realtime`). Everything else below is the same in both.
//!
//!
//! # The tick protocol
//!
//! The runner hosts the virtual bus itself ([`Host`]: broker and participant in one,
//! driven from this thread), so a frame reaches the controller in one socket hop each
//! way. Before tick 0 it spawns the controller and waits, up to the start-up timeout,
//! for its first `Ctrl_Heartbeat`. Then, for tick `k = 0 .. N-1`:
//!
//! 1. the bus clock is set to `k * period` (virtual time: every frame of the tick is
//!    stamped from it plus its modelled wire time, so logs repeat bit for bit);
//! 2. the plant's frames go out, `Sync` first (tick `k`, period), then `Plant_Status`,
//!    each cylinder's `Motion` and `Pressure` (from `plant.outputs()`, the sensor view),
//!    then the reference of tick `k` (`Ref` + `RefDyn`, or `Ref_All` with three
//!    cylinders);
//! 3. the runner waits, up to the response timeout on the wall clock, for the
//!    controller's `Valve_Cmd`, decoded through the DBC with its CRC, length and ranges
//!    checked. Everything else the controller sends on the way is logged and checked
//!    (heartbeats feed the watchdog; bad frames are counted, never fatal). No command
//!    in time is a *deadline miss*: the last command is held and the miss counted;
//! 4. the command answering tick `k` is applied from tick `k + command_delay_ticks`
//!    (default 1, as on the bench: a command computed from tick k's sensors reaches the
//!    valve for the next period); the plant steps one period with it and the load
//!    disturbance at `k * period`.
//!
//! **The controller's side of the contract** (see `docs/scenario.md`): join the bus,
//! send a `Ctrl_Heartbeat`, then on each tick, once it has that tick's `Sync`, sensors
//! and reference, send its frames for the tick with `Valve_Cmd` *last* (a heartbeat at
//! least every 20 ms goes before it). Frames after `Valve_Cmd` arrive after the runner
//! has moved the clock and would be stamped in the next tick.
//!
//! # Faults
//!
//! The scenario's bus faults wrap the runner's own side of the bus: the `Host` sits inside
//! a [`FaultyBus`] (an empty plan passes everything), so what the runner sends and what it
//! receives pass through the faults on the virtual clock; the start-up handshake and the
//! clock itself go to the `Host` directly (`inner_mut`). A `bus_off` refusal of a send is
//! counted (`can.send_errors`), not fatal. Plant faults are switched on and off at the top
//! of the tick their window opens or closes, before the sensor frames are read. Every
//! injection becomes a report event (`layer` `bus` or `plant`). A NaN sensor reading (a
//! `dropout` fault) has no encoding: that frame is withheld and counted.
//!
//! # Supervision and the safe state
//!
//! Every tick the controller process is polled (`try_wait`); an exit or a signal ends
//! the run at once with the verdict `controller_fault`, the logs complete up to that
//! tick. `max_consecutive_misses` misses in a row, or no heartbeat for
//! `heartbeat_timeout_s` of virtual time, trips the safe state: valves centred,
//! `Plant_Status` in mode `SafeState` with `safe_state` and `ctrl_timeout` set, an event
//! in the report; the run then holds the safe state for 0.1 s of virtual time (no longer
//! waiting for the controller) so the log shows it, and ends as `controller_fault`.
//! SIGINT/SIGTERM end the run as `aborted`. In every case the controller's process
//! group is stopped and reaped, and the recorders are flushed.
//!
//! # E-stop
//!
//! An `EStop_Req` frame from anyone on the bus (the controller, an operator's
//! `cansend`, `hil bus send` from a third process) latches the plant's E-stop at once:
//! the valves are centred from the step of the tick it arrived in, and from the next
//! tick's `Plant_Status` the mode is `EStop` with `Plant_EStop = 1` (and
//! `Plant_SafeState = 1`: valves centred, commands ignored). The report gets an event of
//! kind `estop` with the request's `source` and `reason` decoded; the run holds the
//! E-stop for 0.1 s of run time (no longer waiting for the controller) so that the log
//! shows it, then ends as `controller_fault` (exit 3): a safety function ended the run
//! before its end, so its criteria cannot be judged — the same verdict as the
//! watchdog's safe state, the event saying who pressed the button and why. Further
//! requests while latched change nothing; the latch lasts until the run ends.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use bench_can::faults::FaultyBus;
use bench_can::frame::CanAnyFrame;
use bench_can::protocol::{
    AliveMonitor, BenchMessage, BusProfile, Cylinder, DecodedFrame, EStopMsg, EStopSource, Encoder,
    HeartbeatMsg, MessageKind, MotionMsg, PlantFaults, PlantMode, PlantStatusMsg, PressureMsg,
    Protocol, ProtocolError, ReferenceMsg, SyncMsg, ValveCmdMsg,
};
use bench_can::virtual_bus::{Host, HostConfig, fresh_name};
use bench_can::wire_model::WireConfig;
use bench_can::{BusError, BusSpec, CanBus, OpenError, Received};
use plant_models::{FaultClass, FaultError, StepError};

use crate::metrics::{Latency, PeriodRecorder, TrackingRecorder};
use crate::realtime::{self, RealtimeOptions, Refusal};
use crate::record::{CylinderRow, Observer, RecordError, Recorder, TimingRow};
use crate::report::{BadFrames, CanReport, CylinderReport, Evidence, FaultEvent, Report, Verdict};
use crate::scenario::{Mode, PlantFault, Prepared};
use crate::supervise::{ControllerSpec, Ended, SuperviseError, Supervised};

mod bus;

pub use bus::{Joined, RunBus};

/// Why a run could not be carried out at all (as opposed to a run that ended badly,
/// which is a [`Report`] with its verdict).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The bus could not be hosted (virtual) or opened (SocketCAN): invalid input, the
    /// message says what to do (`hil run` exits 2).
    #[error("cannot open the bus: {0}")]
    Bus(#[from] OpenError),
    /// The bus failed during the run.
    #[error("bus failure: {0}")]
    BusIo(#[from] BusError),
    /// A recorder failed.
    #[error("cannot record: {0}")]
    Record(#[from] RecordError),
    /// The controller could not be started.
    #[error(transparent)]
    Supervise(#[from] SuperviseError),
    /// A frame could not be encoded (a bug: the harness's own values are in range).
    #[error("cannot encode a frame: {0}")]
    Encode(#[from] ProtocolError),
    /// The plant refused a step.
    #[error("plant step failed: {0}")]
    Plant(#[from] StepError),
    /// The plant refused a scheduled fault (a bug: the schedule was checked against it).
    #[error("plant fault could not be switched: {0}")]
    PlantFault(#[from] FaultError),
}

/// Virtual time the safe state is held (and logged) before the run ends, s.
const SAFE_STATE_HOLD_S: f64 = 0.1;
/// Events of one kind kept in the report (the counts are always complete).
const MAX_EVENTS_PER_KIND: usize = 50;
/// How long a controller told `Finished` has to exit by itself before it is stopped.
const FINISH_WAIT: Duration = Duration::from_millis(500);
/// Grace the controller gets between SIGTERM and SIGKILL.
const STOP_GRACE: Duration = Duration::from_millis(1000);

/// Options of one run that are not in the scenario.
#[derive(Default)]
pub struct RunOptions<'a> {
    /// Set by a signal handler: stop and report `aborted`.
    pub stop: Option<&'a AtomicBool>,
    /// Called after every tick with (ticks done, ticks in all), e.g. for a progress bar.
    /// It must be cheap: it runs inside the tick loop.
    pub progress: Option<&'a dyn Fn(u64, u64)>,
    /// Sees everything the run records as it records it (the rerun viewer). It must be
    /// cheap and never block: it runs inside the tick loop.
    pub observer: Option<&'a std::cell::RefCell<dyn Observer + 'a>>,
}

impl std::fmt::Debug for RunOptions<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOptions")
            .field("stop", &self.stop)
            .field("progress", &self.progress.is_some())
            .field("observer", &self.observer.is_some())
            .finish()
    }
}

struct Counters {
    deadline_misses: u64,
    consecutive_misses: u32,
    frames_from_controller: u64,
    /// Frames from other nodes on the bus (an operator's E-stop, a bus monitor, ...).
    frames_from_others: u64,
    bad: BadFrames,
    latency_us: Vec<f64>,
    alive: AliveMonitor,
    events: Vec<FaultEvent>,
    /// Every event kind and its uncapped count.
    counts: BTreeMap<String, u64>,
    send_errors: u64,
    sensor_withheld: u64,
}

impl Counters {
    fn event(&mut self, t_s: f64, kind: &str, detail: String) {
        self.push(FaultEvent {
            t_s,
            kind: kind.to_string(),
            detail,
            ..FaultEvent::default()
        });
    }

    /// Records an event: counted always, kept while fewer than [`MAX_EVENTS_PER_KIND`]
    /// of its kind are.
    fn push(&mut self, e: FaultEvent) {
        let n = self.counts.entry(e.kind.clone()).or_insert(0);
        *n += 1;
        if *n as usize <= MAX_EVENTS_PER_KIND {
            self.events.push(e);
        }
    }

    /// Moves the bus faults' events into the report's; `index` maps plan order to
    /// `[[faults]]` order.
    fn take_bus_events<B: CanBus>(&mut self, bus: &mut FaultyBus<B>, index: &[usize]) {
        for e in bus.take_events() {
            self.push(FaultEvent {
                t_s: e.at.as_secs_f64(),
                kind: e.kind.name().to_string(),
                detail: e.detail,
                layer: Some("bus"),
                fault: index.get(e.fault).copied(),
                direction: e.direction.map(|d| d.to_string()),
                id: e.id.map(|id| format!("0x{id:03X}")),
                ..FaultEvent::default()
            });
        }
    }

    /// Checks one frame from the controller; returns it if it decoded.
    fn check(&mut self, protocol: &Protocol, rx: &Received, t: f64) -> Option<DecodedFrame> {
        let decoded = protocol.decode(&rx.frame);
        // Whose frame: the controller sends Valve_Cmd and Heartbeat (also when corrupted:
        // the id tells), an E-stop says who asks; anything else is another node's.
        let controllers = match &decoded {
            Ok(d) => match &d.message {
                BenchMessage::EStop(m) => m.source == EStopSource::Controller,
                m => matches!(m, BenchMessage::ValveCmd(_) | BenchMessage::Heartbeat(_)),
            },
            Err(_) => [MessageKind::ValveCmd, MessageKind::Heartbeat]
                .iter()
                .filter_map(|k| protocol.message(*k).ok())
                .any(|m| m.id_word() == bench_can::frame::id_word(&rx.frame)),
        };
        if controllers {
            self.frames_from_controller += 1;
        } else {
            self.frames_from_others += 1;
        }
        match decoded {
            Ok(d) => {
                if matches!(
                    d.message,
                    BenchMessage::ValveCmd(_) | BenchMessage::Heartbeat(_) | BenchMessage::EStop(_)
                ) {
                    if self.alive.observe(&d).is_error() {
                        self.bad.alive_gaps += 1;
                    }
                    Some(d)
                } else {
                    self.bad.unexpected += 1;
                    self.event(
                        t,
                        "unexpected_frame",
                        format!("{} from the controller", d.kind().dbc_name()),
                    );
                    None
                }
            }
            Err(e) => {
                let kind = match e {
                    ProtocolError::UnknownId { .. } => {
                        self.bad.unknown_id += 1;
                        "unknown_id"
                    }
                    ProtocolError::WrongLength { .. }
                    | ProtocolError::WrongFormat { .. }
                    | ProtocolError::NotDataFrame { .. } => {
                        self.bad.wrong_dlc += 1;
                        "wrong_dlc"
                    }
                    ProtocolError::CrcMismatch { .. } => {
                        self.bad.crc_errors += 1;
                        "crc_error"
                    }
                    _ => {
                        self.bad.out_of_range += 1;
                        "out_of_range"
                    }
                };
                self.event(t, kind, e.to_string());
                None
            }
        }
    }
}

/// How the run loop ended.
enum End {
    Completed,
    Aborted,
    ControllerFault(String),
}

/// Runs a prepared scenario in its mode (real time with its `[realtime]` settings); writes the logs into `prepared.out_dir` and
/// returns the report (also for runs that ended badly). The report is not written here
/// (see [`crate::report::write`]).
pub fn run(prepared: Prepared, opts: &RunOptions<'_>) -> Result<Report, RunError> {
    // The scenario's `[realtime]` table over the defaults (ignored in lockstep).
    let rt = prepared.scenario.file.realtime.settings().options();
    run_with(prepared, opts, &rt)
}

/// [`run`] with the pacing and scheduling of a real-time run (ignored in lockstep).
pub fn run_with(
    prepared: Prepared,
    opts: &RunOptions<'_>,
    rt: &RealtimeOptions,
) -> Result<Report, RunError> {
    let sc = &prepared.scenario.file;
    let (bitrate, data_bitrate) = Protocol::bench().bitrates();
    let wire = WireConfig {
        bitrate,
        data_bitrate,
    };
    // `virtual:` alone is a fresh private bus (the parser wants a name).
    let spec = match sc.bus.as_str() {
        "virtual:" => None,
        bus => Some(BusSpec::parse(bus)?),
    };
    match spec {
        Some(BusSpec::SocketCan { iface }) => {
            let bus = sc.bus.clone();
            let joined = Joined::new(bench_can::open(&bus)?, wire);
            run_on(joined, bus, iface, prepared, opts, rt)
        }
        // Hosted here: `virtual:NAME`, or `virtual:` under a fresh name.
        virtual_bus => {
            let (name, interface) = match virtual_bus {
                Some(BusSpec::Virtual { name }) => (name.clone(), name),
                _ => (fresh_name("hil-run"), "vbus".to_string()),
            };
            let host = Host::bind(
                &name,
                HostConfig {
                    // Virtual time in lockstep (reproducible); the wall clock in real time.
                    virtual_time: sc.mode == Mode::Lockstep,
                    // Lockstep sends a tick's frames, then waits for the answer: one
                    // socket record per tick to the controller (HostConfig::batch_sends).
                    batch_sends: sc.mode == Mode::Lockstep,
                    wire,
                    ..HostConfig::default()
                },
            )?;
            run_on(
                host,
                format!("virtual:{name}"),
                interface,
                prepared,
                opts,
                rt,
            )
        }
    }
}

/// An E-stop as latched: when, and what the request said.
struct EStopLatch {
    tick: u64,
    t_s: f64,
    msg: EStopMsg,
}

/// An `EStop_Req`'s decoded source and reason, in the report's `faults[]` event (kind
/// `estop`): `source` `controller`, `operator`, `harness` or `unknown`; `reason`
/// `button`, `controller_fault`, `tracking_error`, `comm_loss`, `watchdog` or
/// `unspecified` (the DBC's value tables, in snake case).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct EStopInfo {
    /// Who asked.
    pub source: String,
    /// Why.
    pub reason: String,
}

impl EStopInfo {
    fn of(m: &EStopMsg) -> EStopInfo {
        EStopInfo {
            source: snake(m.source.name()),
            reason: snake(m.reason.name()),
        }
    }
}

/// `ControllerFault` -> `controller_fault`.
fn snake(name: &str) -> String {
    let mut out = String::with_capacity(name.len() + 4);
    for (i, c) in name.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// Handles one frame from someone else on the bus (already logged): checks it, feeds
/// the watchdog, latches an E-stop. Returns the command if it is a `Valve_Cmd`.
fn inbound(
    counters: &mut Counters,
    protocol: &Protocol,
    rx: &Received,
    t: f64,
    k: u64,
    last_heartbeat_tick: &mut u64,
    estop: &mut Option<EStopLatch>,
) -> Option<ValveCmdMsg> {
    match counters.check(protocol, rx, t).map(|d| d.message) {
        Some(BenchMessage::ValveCmd(cmd)) => Some(cmd),
        Some(BenchMessage::Heartbeat(_)) => {
            *last_heartbeat_tick = k;
            None
        }
        Some(BenchMessage::EStop(msg)) => {
            if estop.is_none() {
                let info = EStopInfo::of(&msg);
                counters.push(FaultEvent {
                    t_s: t,
                    kind: "estop".to_string(),
                    detail: format!(
                        "EStop_Req from {} ({}): E-stop latched, valves centred",
                        info.source, info.reason
                    ),
                    id: Some(format!("0x{:03X}", rx.id())),
                    estop: Some(info),
                    ..FaultEvent::default()
                });
                *estop = Some(EStopLatch {
                    tick: k,
                    t_s: t,
                    msg,
                });
            }
            None
        }
        _ => None,
    }
}

/// The loop over a bus `bus`, named `bus_name` (what `{bus}` becomes in the controller's
/// command line), logged as interface `interface`.
fn run_on<B: RunBus>(
    mut bus: B,
    bus_name: String,
    interface: String,
    mut prepared: Prepared,
    opts: &RunOptions<'_>,
    rt_opts: &RealtimeOptions,
) -> Result<Report, RunError> {
    let sc = &prepared.scenario.file;
    let protocol = Protocol::bench();
    let realtime = sc.mode == Mode::Realtime;
    bus.set_recv_own(true)?;
    // The harness's side of the bus goes through the scenario's bus faults (an empty
    // plan passes every frame untouched); windows count from tick 0.
    let schedule = prepared.scenario.faults.clone();
    let mut bus_faults = FaultyBus::new(bus, schedule.bus_plan(sc.seed));
    let names: Vec<String> = prepared.cylinders.iter().map(|c| c.name.clone()).collect();
    let outputs = recorded_outputs(&prepared);
    let output_names: Vec<String> = outputs.iter().map(|(_, n)| n.clone()).collect();
    let mut output_values = vec![0.0; outputs.len()];
    let mut rec = Recorder::create(&prepared.out_dir, &interface, &names, &output_names)?;
    rec.observe(opts.observer);
    // Events shown to the observer so far (it sees each once, at the end of its tick).
    let mut events_shown = 0;
    let spec = ControllerSpec {
        argv: prepared
            .controller_argv
            .iter()
            .map(|a| a.replace("{bus}", &bus_name))
            .collect(),
        env: sc.controller.env.clone(),
        cwd: prepared.controller_cwd.clone(),
    };
    let mut ctrl = Supervised::spawn(&spec, &prepared.out_dir)?;
    // In real time, the controller gets a CPU of its own (the harness takes another).
    let mut rt_refused: Vec<Refusal> = Vec::new();
    let mut controller_cpu = None;
    if let Some(cpu) = rt_opts.request.controller_cpu.filter(|_| realtime) {
        match ctrl.pin(cpu) {
            Ok(()) => controller_cpu = Some(cpu),
            Err(e) => rt_refused.push(Refusal::from_io("controller_cpu", e)),
        }
    }
    // ... and a real-time priority below the harness's: on a loaded machine a controller
    // on the normal scheduler misses deadlines whatever the harness does.
    let mut controller_priority = None;
    if let Some(prio) = rt_opts.request.controller_priority.filter(|_| realtime) {
        match ctrl.set_fifo(prio) {
            Ok(()) => controller_priority = Some(prio),
            Err(e) => rt_refused.push(Refusal::from_io("controller_sched_fifo", e)),
        }
    }
    let stop = || opts.stop.is_some_and(|s| s.load(Ordering::Relaxed));

    let period = sc.period;
    let period_ns = (period * 1e9).round() as u64;
    let ticks = prepared.scenario.ticks();
    let profile = if prepared
        .cylinders
        .iter()
        .all(|c| c.cylinder == Cylinder::Bucket)
    {
        BusProfile::BucketOnly
    } else {
        BusProfile::ThreeCylinders
    };
    let mut enc = Encoder::new(protocol);
    let mut counters = Counters {
        deadline_misses: 0,
        consecutive_misses: 0,
        frames_from_controller: 0,
        frames_from_others: 0,
        bad: BadFrames::default(),
        latency_us: Vec::with_capacity(ticks as usize),
        alive: AliveMonitor::new(),
        events: Vec::new(),
        counts: BTreeMap::new(),
        send_errors: 0,
        sensor_withheld: 0,
    };
    let mut plant_on = vec![false; schedule.plant.len()];
    // Period and jitter per id of every frame logged in the tick loop.
    let mut periods = PeriodRecorder::default();
    let mut trackers: Vec<TrackingRecorder> =
        vec![TrackingRecorder::default(); prepared.cylinders.len()];
    let wall_start = Instant::now();

    // Start-up: the first heartbeat, within the start-up timeout. The handshake bypasses
    // the bus faults: they act from tick 0 on.
    let mut end = startup(
        bus_faults.inner_mut(),
        &mut ctrl,
        &mut rec,
        &mut counters,
        protocol,
        Duration::from_secs_f64(sc.controller.startup_timeout_s),
        &stop,
    )?;

    let response = Duration::from_secs_f64(sc.controller.response_timeout_s);
    let delay = sc.controller.command_delay_ticks as usize;
    let mut pipeline: VecDeque<ValveCmdMsg> =
        std::iter::repeat_n(ValveCmdMsg::default(), delay).collect();
    let mut last_cmd = ValveCmdMsg::default();
    let mut last_heartbeat_tick: u64 = 0;
    let mut safe_since: Option<u64> = None;
    let n_inputs = prepared.plant.ports().inputs().len();
    let mut inputs = vec![0.0; n_inputs];
    let mut rows = vec![CylinderRow::default(); prepared.cylinders.len()];
    let mut estop: Option<EStopLatch> = None;
    // Real time: scheduling applied, tick 0 one period from now.
    let mut rt =
        (realtime && end.is_none()).then(|| realtime::Clock::start(rt_opts, period_ns, ticks));
    match &rt {
        Some(clock) => bus_faults.set_origin(clock.origin()),
        // Lockstep: the bus clock at tick 0 (0 on virtual time; tick 0's wall time on a
        // bus with a clock of its own, see `Joined`).
        None => {
            bus_faults.inner_mut().set_tick_time(0);
            let origin = bus_faults.inner().now();
            bus_faults.set_origin(origin);
        }
    }
    let miss_window = if realtime {
        "by the next tick's deadline".to_string()
    } else {
        format!("within {response:?}")
    };
    let tick_loop_start = Instant::now();
    let mut k: u64 = 0;
    while end.is_none() && k < ticks {
        if stop() {
            end = Some(End::Aborted);
            break;
        }
        if let Some(e) = ctrl.poll() {
            let what = format!("controller {e} at tick {k}");
            counters.event(k as f64 * period, "controller_exit", what.clone());
            end = Some(End::ControllerFault(what));
            break;
        }
        let t = k as f64 * period;
        match rt.as_mut() {
            Some(clock) => clock.wait_tick(k),
            None => bus_faults.inner_mut().set_tick_time(k * period_ns),
        }
        bus_faults.pump();
        {
            // What came after the last tick's window belongs to it: a late Valve_Cmd (held
            // as the latest command), heartbeats, E-stop requests from a third node. In
            // lockstep too, so an E-stop sent between two ticks shows in the very next
            // `Plant_Status`, and a stale command is not taken for this tick's answer. (A
            // controller that keeps the contract sends nothing after `Valve_Cmd`, so this
            // reads nothing and lockstep logs stay reproducible.)
            while let Some(rx) = bus_faults.try_recv()? {
                counters.take_bus_events(&mut bus_faults, &schedule.bus_index);
                rec.frame(&rx)?;
                periods.observe(&rx);
                if rx.own {
                    continue;
                }
                let seen = k.saturating_sub(1);
                let prev = seen as f64 * period;
                // Halted (safe state, E-stop), commands are not waited for: none is late.
                let halted = safe_since.is_some() || estop.is_some();
                if let Some(cmd) = inbound(
                    &mut counters,
                    protocol,
                    &rx,
                    prev,
                    seen,
                    &mut last_heartbeat_tick,
                    &mut estop,
                ) && !halted
                {
                    if let Some(clock) = rt.as_mut() {
                        clock.late_command();
                    }
                    last_cmd = cmd;
                }
            }
        }
        let safe = safe_since.is_some();
        let estopped = estop.is_some();
        // Plant faults whose window opens or closes at this tick (they show in the
        // outputs after this tick's step).
        switch_plant_faults(
            prepared.plant.as_mut(),
            &schedule.plant,
            &mut plant_on,
            t,
            period,
            &mut counters,
        )?;
        let active = |sensor: bool| {
            schedule
                .plant
                .iter()
                .zip(&plant_on)
                .any(|(f, on)| *on && f.kind.class().is_sensor() == sensor)
        };

        // 1. The plant's frames for tick k.
        let status = PlantStatusMsg {
            mode: if estopped {
                PlantMode::EStop
            } else if safe {
                PlantMode::SafeState
            } else {
                PlantMode::Running
            },
            faults: PlantFaults {
                sensor: active(true),
                valve: active(false),
                ctrl_timeout: safe,
                ctrl_crc: counters.bad.crc_errors > 0,
                ..PlantFaults::default()
            },
            safe_state: safe || estopped,
            estop: estopped,
        };
        let sync_sent = Instant::now();
        let sync = enc.encode(&BenchMessage::Sync(SyncMsg {
            tick: k as u32,
            period,
        }))?;
        send(&mut bus_faults, &sync.frame, &mut counters)?;
        let status = enc.encode(&BenchMessage::PlantStatus(status))?;
        send(&mut bus_faults, &status.frame, &mut counters)?;
        let out = prepared.plant.outputs();
        let get = |i: Option<usize>| i.map_or(0.0, |i| out[i]);
        let mut refs = [ReferenceMsg::default(); 3];
        for c in &prepared.cylinders {
            let motion = MotionMsg {
                position: out[c.position],
                velocity: get(c.velocity),
                force: get(c.load_force),
            };
            let pressure = PressureMsg {
                cap: get(c.pressure_cap),
                rod: get(c.pressure_rod),
                spool: get(c.spool),
            };
            // A NaN reading (sensor dropout) has no encoding: that sensor frame is not sent.
            for (valid, msg) in [
                (
                    [motion.position, motion.velocity, motion.force]
                        .iter()
                        .all(|v| !v.is_nan()),
                    BenchMessage::Motion(c.cylinder, motion),
                ),
                (
                    [pressure.cap, pressure.rod, pressure.spool]
                        .iter()
                        .all(|v| !v.is_nan()),
                    BenchMessage::Pressure(c.cylinder, pressure),
                ),
            ] {
                if valid {
                    let f = enc.encode(&msg)?;
                    send(&mut bus_faults, &f.frame, &mut counters)?;
                } else {
                    counters.sensor_withheld += 1;
                    counters.event(
                        t,
                        "sensor_invalid",
                        format!(
                            "{} not sent: a reading is NaN (sensor dropout)",
                            msg.kind().dbc_name()
                        ),
                    );
                }
            }
            refs[c.cylinder.index()] = c.reference.sample(t);
        }
        match profile {
            BusProfile::BucketOnly => {
                for f in enc.encode_reference(Cylinder::Bucket, &refs[0])? {
                    send(&mut bus_faults, &f.frame, &mut counters)?;
                }
            }
            BusProfile::ThreeCylinders => {
                let f = enc.encode(&BenchMessage::RefAll(refs))?;
                send(&mut bus_faults, &f.frame, &mut counters)?;
            }
        }

        // What the faults did to this tick's frames, before what the controller makes of it.
        counters.take_bus_events(&mut bus_faults, &schedule.bus_index);

        // 2. The controller's answer (not waited for in the safe state or E-stop): in
        // lockstep up to the response timeout, in real time up to the next deadline.
        let halted = safe || estopped;
        let deadline = match &rt {
            _ if halted => sync_sent,
            Some(clock) => clock.deadline_instant(k + 1),
            None => sync_sent + response,
        };
        // Real time: block until the spin window before the deadline, then poll up to it,
        // so that a missing answer does not make the next tick wake late.
        let spin_from = rt
            .as_ref()
            .filter(|_| !halted)
            .map(|clock| clock.spin_start(k + 1));
        let mut answer = None;
        let mut tick_latency = None;
        loop {
            let wait = match spin_from {
                Some(s) if Instant::now() < s => s,
                _ => deadline,
            };
            let Some(rx) = bus_faults.recv(Some(wait))? else {
                if wait == deadline {
                    break;
                }
                continue;
            };
            counters.take_bus_events(&mut bus_faults, &schedule.bus_index);
            rec.frame(&rx)?;
            periods.observe(&rx);
            if rx.own {
                continue;
            }
            if let Some(cmd) = inbound(
                &mut counters,
                protocol,
                &rx,
                t,
                k,
                &mut last_heartbeat_tick,
                &mut estop,
            ) {
                answer = Some(cmd);
                if !halted {
                    let latency = sync_sent.elapsed().as_secs_f64() * 1e6;
                    counters.latency_us.push(latency);
                    tick_latency = Some(latency);
                    break;
                }
            }
        }
        counters.take_bus_events(&mut bus_faults, &schedule.bus_index);
        if let Some(e) = &estop {
            // Latched (in this tick or before): held, then the run ends.
            if (k - e.tick) as f64 * period >= SAFE_STATE_HOLD_S - 1e-12 {
                let info = EStopInfo::of(&e.msg);
                end = Some(End::ControllerFault(format!(
                    "E-stop: EStop_Req from {} ({}) at t = {:.3} s",
                    info.source, info.reason, e.t_s
                )));
                break;
            }
        } else if !safe {
            match answer {
                Some(cmd) => {
                    last_cmd = cmd;
                    counters.consecutive_misses = 0;
                }
                None => {
                    counters.deadline_misses += 1;
                    counters.consecutive_misses += 1;
                    counters.event(
                        t,
                        "deadline_miss",
                        format!("no Valve_Cmd for tick {k} {miss_window}"),
                    );
                }
            }
            let silent = (k - last_heartbeat_tick) as f64 * period;
            let why = if counters.consecutive_misses >= sc.controller.max_consecutive_misses {
                Some(format!(
                    "{} consecutive deadline misses",
                    counters.consecutive_misses
                ))
            } else if silent > sc.controller.heartbeat_timeout_s + 1e-12 {
                Some(format!("no heartbeat for {silent:.3} s"))
            } else {
                None
            };
            if let Some(why) = why {
                counters.event(t, "safe_state", format!("watchdog: {why}; valves centred"));
                safe_since = Some(k);
            }
        } else if safe_since.is_some_and(|s| (k - s) as f64 * period >= SAFE_STATE_HOLD_S) {
            end = Some(End::ControllerFault(
                "safe state: the controller went silent".into(),
            ));
            break;
        }

        // 3. The command that drives this step.
        pipeline.push_back(last_cmd);
        let mut applied = pipeline.pop_front().unwrap_or_default();
        if safe_since.is_some() || estop.is_some() {
            applied = ValveCmdMsg::default();
        }
        inputs.iter_mut().for_each(|x| *x = 0.0);
        let truth = prepared.plant.true_outputs();
        for (i, c) in prepared.cylinders.iter().enumerate() {
            let j = c.cylinder.index();
            let u = if applied.enable[j] {
                applied.volts[j]
            } else {
                0.0
            };
            let load = c.disturbance.as_ref().map_or(0.0, |d| d.force(t));
            inputs[c.valve_command] = u;
            if let Some(f) = c.external_force {
                inputs[f] = load;
            }
            let tv = |i: Option<usize>| i.map_or(0.0, |i| truth[i]);
            rows[i] = CylinderRow {
                reference: refs[j].position,
                position: truth[c.position],
                velocity: tv(c.velocity),
                pressure_cap: tv(c.pressure_cap),
                pressure_rod: tv(c.pressure_rod),
                command: u,
                disturbance: load,
                spool: tv(c.spool),
            };
            trackers[i].push_row(t, &rows[i]);
        }
        for (v, (i, _)) in output_values.iter_mut().zip(&outputs) {
            *v = truth[*i];
        }
        rec.signals(
            t,
            safe_since.is_some() || estop.is_some(),
            &rows,
            &output_values,
        )?;
        rec.timing(TimingRow {
            t_s: t,
            latency_us: tick_latency,
            deadline_misses: counters.deadline_misses,
        })?;
        show_events(&mut rec, &counters.events, &mut events_shown);
        match rt.as_mut() {
            Some(clock) => clock.time_step(k, || prepared.plant.step(period, &inputs))?,
            None => prepared.plant.step(period, &inputs)?,
        }
        k += 1;
        if let Some(p) = opts.progress {
            p(k, ticks);
        }
    }
    let loop_wall = tick_loop_start.elapsed().as_secs_f64();
    let end = end.unwrap_or(End::Completed);
    // The normal scheduler again before anything waits on the controller.
    let realtime_report = rt.map(|clock| {
        clock.finish(
            controller_cpu,
            controller_priority,
            rt_refused,
            &counters.latency_us,
        )
    });

    // The end: tell the controller, stop it, flush.
    if matches!(end, End::Completed) {
        if !realtime {
            bus_faults.inner_mut().set_tick_time(k * period_ns);
        }
        let fin = PlantStatusMsg {
            mode: PlantMode::Finished,
            ..PlantStatusMsg::default()
        };
        let fin = enc.encode(&BenchMessage::PlantStatus(fin))?;
        send(&mut bus_faults, &fin.frame, &mut counters)?;
        // Only our own echo: what the controller sends after the end is not part of the run.
        while let Some(rx) = bus_faults.try_recv()? {
            if rx.own {
                rec.frame(&rx)?;
                periods.observe(&rx);
            }
        }
        counters.take_bus_events(&mut bus_faults, &schedule.bus_index);
    }
    show_events(&mut rec, &counters.events, &mut events_shown);
    let (ended, stopped_by_us) = match end {
        // Told `Finished`: a polite controller leaves by itself.
        End::Completed => ctrl.finish(FINISH_WAIT, STOP_GRACE),
        _ => ctrl.stop(STOP_GRACE),
    };
    rec.flush()?;
    let wall = wall_start.elapsed().as_secs_f64();
    let sim = k as f64 * period;

    let stats = bus_faults.inner().wire_stats();
    let alive_lost: u64 = [MessageKind::ValveCmd, MessageKind::Heartbeat]
        .iter()
        .filter_map(|kind| counters.alive.tracker(*kind))
        .map(|t| t.stats().lost)
        .sum();
    let verdict_hint = match &end {
        End::Completed => None,
        End::Aborted => Some((Verdict::Aborted, "aborted by a signal".to_string())),
        End::ControllerFault(why) => Some((Verdict::ControllerFault, why.clone())),
    };
    let cylinders = prepared
        .cylinders
        .iter()
        .zip(&trackers)
        .map(|(c, t)| {
            (
                c.name.clone(),
                CylinderReport {
                    metrics: t.metrics_for(&c.reference.steps()),
                },
            )
        })
        .collect();
    let can = CanReport {
        deadline_misses: counters.deadline_misses,
        frames_lost: alive_lost + stats.dropped,
        crc_errors: counters.bad.crc_errors,
        bus_load_percent: stats.load_percent(),
        latency_us: Latency::from_samples(&counters.latency_us),
        frames_total: rec.frames(),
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
        periods: periods.stats(),
        periods_untracked_frames: periods.untracked(),
    };
    let mut report = Report::new(
        &prepared.scenario,
        verdict_hint,
        sim,
        wall,
        loop_wall,
        cylinders,
        can,
        counters.events,
        counters.counts,
    );
    report.bus = bus_name;
    report.realtime = realtime_report;
    report.controller = spec.argv.clone();
    report.controller_pid = Some(ctrl.pid());
    report.controller_end = Some(match ended {
        Ended::Exited(c) => format!(
            "exited with status {c}{}",
            if stopped_by_us {
                " (stopped by hil)"
            } else {
                ""
            }
        ),
        Ended::Signalled(s) => format!(
            "killed by signal {s}{}",
            if stopped_by_us {
                " (stopped by hil)"
            } else {
                ""
            }
        ),
    });
    report.out_dir = prepared.out_dir.clone();
    report.evidence = Evidence {
        cylinders: names.into_iter().zip(trackers).collect(),
        latency_us: counters.latency_us,
    };
    Ok(report)
}

/// The plant outputs `signals.csv` records besides the cylinders' (joint angles, soil,
/// collisions, ...): every output no cylinder of the run reads, by index and port name.
pub fn recorded_outputs(prepared: &Prepared) -> Vec<(usize, String)> {
    let used: Vec<usize> = prepared
        .cylinders
        .iter()
        .flat_map(|c| {
            [
                Some(c.position),
                c.velocity,
                c.pressure_cap,
                c.pressure_rod,
                c.spool,
                c.load_force,
            ]
        })
        .flatten()
        .collect();
    prepared
        .plant
        .ports()
        .outputs()
        .iter()
        .enumerate()
        .filter(|(i, _)| !used.contains(i))
        .map(|(i, p)| (i, p.name.clone()))
        .collect()
}

/// Shows the observer the events recorded since the last call.
fn show_events(rec: &mut Recorder<'_>, events: &[FaultEvent], shown: &mut usize) {
    for e in &events[*shown..] {
        rec.event(e);
    }
    *shown = events.len();
}

/// Sends one of the harness's frames through the bus faults. A refusal because the
/// harness's side is bus-off (an injected `bus_off`) is counted, not fatal.
fn send<B: CanBus>(
    bus: &mut FaultyBus<B>,
    frame: &CanAnyFrame,
    counters: &mut Counters,
) -> Result<(), RunError> {
    match bus.send(frame) {
        Ok(()) => Ok(()),
        Err(BusError::BusOff { .. }) => {
            counters.send_errors += 1;
            Ok(())
        }
        Err(e) => Err(e.into()),
    }
}

/// The fault's parameters in words: `bias = 0.005`.
fn plant_fault_params(f: &PlantFault) -> String {
    let v = serde_json::to_value(f.kind).unwrap_or_default();
    v.as_object()
        .map(|o| {
            o.iter()
                .filter(|(k, _)| *k != "kind")
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default()
}

/// Switches plant faults on at the first tick at or after `start_s` and off at the first
/// tick at or after `end_s`, recording each switch.
fn switch_plant_faults(
    plant: &mut dyn plant_models::Plant,
    faults: &[PlantFault],
    on: &mut [bool],
    t: f64,
    period: f64,
    counters: &mut Counters,
) -> Result<(), RunError> {
    // Half a period of tolerance: `start_s = 0.3` is tick 150 at 2 ms, however 0.3 rounds.
    let eps = 0.5 * period;
    for (i, f) in faults.iter().enumerate() {
        let want = t + eps >= f.start_s && f.end_s.is_none_or(|e| t + eps < e);
        if want == on[i] {
            continue;
        }
        let class: FaultClass = f.kind.class();
        let params = plant_fault_params(f);
        if want {
            plant.set_fault(&f.target, f.kind)?;
        } else {
            plant.clear_fault(&f.target, class)?;
        }
        on[i] = want;
        let state = if want { "on" } else { "off" };
        counters.push(FaultEvent {
            t_s: t,
            kind: class.name().to_string(),
            detail: format!("{class} {state} on {} ({params})", f.target),
            layer: Some("plant"),
            fault: Some(f.index),
            target: Some(f.target.clone()),
            state: Some(state),
            ..FaultEvent::default()
        });
    }
    Ok(())
}

/// Waits for the controller's first heartbeat. `Some(end)` if the run ends here.
fn startup<B: CanBus>(
    host: &mut B,
    ctrl: &mut Supervised,
    rec: &mut Recorder<'_>,
    counters: &mut Counters,
    protocol: &Protocol,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<Option<End>, RunError> {
    let deadline = Instant::now() + timeout;
    loop {
        if stop() {
            return Ok(Some(End::Aborted));
        }
        if let Some(e) = ctrl.poll() {
            let what = format!("controller {e} before its first heartbeat");
            counters.event(0.0, "controller_exit", what.clone());
            return Ok(Some(End::ControllerFault(what)));
        }
        let now = Instant::now();
        if now >= deadline {
            let what = format!("no heartbeat from the controller within {timeout:?} of its start");
            counters.event(0.0, "no_heartbeat", what.clone());
            return Ok(Some(End::ControllerFault(what)));
        }
        let wait = (now + Duration::from_millis(20)).min(deadline);
        if let Some(rx) = host.recv(Some(wait))? {
            rec.frame(&rx)?;
            if rx.own {
                continue;
            }
            if let Some(BenchMessage::Heartbeat(HeartbeatMsg { .. })) =
                counters.check(protocol, &rx, 0.0).map(|d| d.message)
            {
                return Ok(None);
            }
        }
    }
}

/// The run directory's default name: `runs/<scenario>-<UTC timestamp>`.
pub fn default_out_dir(scenario: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    PathBuf::from("runs").join(format!(
        "{scenario}-{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    ))
}
