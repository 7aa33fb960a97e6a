//! The runner: one tick loop, the controller in another process, over any bench_can bus,
//! in lockstep (virtual time) or in real time.
//!
//! # Buses and modes
//!
//! The loop is generic over [`RunBus`] (a [`CanBus`](bench_can::CanBus) with a clock to
//! set and wire figures), chosen by the scenario's `bus`:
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
//! 2. the plant's frames go out: the binding's messages due at this tick, in the binding's
//!    order, the tick message first under pacing (with the default bench binding:
//!    `Sync`, `Plant_Status`, each cylinder's `Motion` and `Pressure` from
//!    `plant.outputs()`, the sensor view, then the reference of tick `k`);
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
//! `cansend`, `hil bus send` from a third process) latches the plant's E-stop at once.
//! The promise is stated in the bus's order: a request that precedes tick `k`'s `Sync`
//! on the bus shows in tick `k`'s `Plant_Status`, one that follows it in tick `k + 1`'s
//! (mode `EStop`, `Plant_EStop = 1`, `Plant_SafeState = 1`: valves centred, commands
//! ignored), and the valves are centred from tick `k`'s step either way. On a bus whose
//! order is made elsewhere (SocketCAN) the runner reads up to its `Sync`'s echo before it
//! composes the status ([`RunBus::orders_by_echo`]). The report gets an event of
//! kind `estop` with the request's `source` and `reason` decoded; the run holds the
//! E-stop for 0.1 s of run time (no longer waiting for the controller) so that the log
//! shows it, then ends as `controller_fault` (exit 3): a safety function ended the run
//! before its end, so its criteria cannot be judged — the same verdict as the
//! watchdog's safe state, the event saying who pressed the button and why. Further
//! requests while latched change nothing; the latch lasts until the run ends.
//!
//! # Stages
//!
//! A run is one `Run` (its state, named fields) taken through three stages, a module
//! each, so that each can be read (and changed) without the others:
//!
//! * `startup` — the bus and the recorders, the controller spawned and given its CPU and
//!   priority, the first heartbeat awaited, the real-time clock started;
//! * `tick` — one tick: the leftovers of the last one, plant faults, the plant's frames,
//!   the controller's answer, the watchdog, the command applied and the step recorded;
//! * `finish` — the controller told and stopped, the recorders flushed, the metrics and
//!   the [`Outcome`].
//!
//! Under them, `inbound` checks every frame received (the same checks in all three
//! stages), `plant_faults` switches the scenario's plant faults, and `bus` is the
//! [`RunBus`] the loop is generic over.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use bench_can::faults::FaultyBus;
use bench_can::virtual_bus::{Host, HostConfig, fresh_name};
use bench_can::wire_model::WireConfig;
use bench_can::{BusError, BusSpec, OpenError};
use can_matrix::binding::Binding;
use can_matrix::dbc::DbcError;
use can_matrix::interaction::TxSchedule;
use plant_models::{FaultError, OutputPort, StepError};

use crate::metrics::{PeriodRecorder, TrackingRecorder};
use crate::realtime::{self, RealtimeOptions};
use crate::record::{Observer, RecordError, Recorder};
use crate::report::Outcome;
use crate::scenario::{FaultSchedule, Mode, Prepared};
use crate::supervise::{SuperviseError, Supervised};
use crate::types::CylinderRow;
use can_matrix::protocol::ReferenceMsg;

mod bus;
mod finish;
mod inbound;
mod plant_faults;
mod publish;
mod startup;
mod tick;

pub use bus::{Joined, RunBus};

use inbound::{Counters, Watch};
use startup::Grants;

/// Why a run could not be carried out at all (as opposed to a run that ended badly,
/// which is an [`Outcome`] whose report has its verdict).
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
    /// A frame could not be encoded (a bug: the harness's values are checked, NaN
    /// withheld, out-of-range clamped).
    #[error("cannot encode a frame: {0}")]
    Encode(#[from] DbcError),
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

/// How the run loop ended.
enum End {
    Completed,
    Aborted,
    ControllerFault(String),
    /// The plant failed to step: the run stops there, its report says why.
    PlantFailed(String),
}

/// Runs a prepared scenario in its mode (real time with its `[realtime]` settings); writes
/// the logs into `prepared.out_dir` and returns the [`Outcome`] (also for runs that ended
/// badly). The report is not written here (the applications write it: `harness::report::write`).
pub fn run(prepared: Prepared, opts: &RunOptions<'_>) -> Result<Outcome, RunError> {
    // The scenario's `[realtime]` table over the defaults (ignored in lockstep).
    let rt = prepared.scenario.file.realtime.settings().options();
    run_with(prepared, opts, &rt)
}

/// [`run`] with the pacing and scheduling of a real-time run (ignored in lockstep).
pub fn run_with(
    prepared: Prepared,
    opts: &RunOptions<'_>,
    rt: &RealtimeOptions,
) -> Result<Outcome, RunError> {
    let sc = &prepared.scenario.file;
    let wire = wire_config(&prepared.bus.loaded.binding);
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

/// The loop over a bus `bus` the caller opened, named `bus_name` (what `{bus}` becomes in
/// the controller's command line), logged as interface `interface`: the three stages.
/// [`run`] opens the scenario's bus and calls this; a caller with a bus of its own (a
/// backend of its own, a test that scripts the bus's order) calls it directly.
pub fn run_on<B: RunBus>(
    bus: B,
    bus_name: String,
    interface: String,
    prepared: Prepared,
    opts: &RunOptions<'_>,
    rt_opts: &RealtimeOptions,
) -> Result<Outcome, RunError> {
    let (mut run, ended_early) = Run::start(bus, bus_name, interface, prepared, opts, rt_opts)?;
    let end = match ended_early {
        Some(end) => end,
        None => run.tick_loop()?,
    };
    run.finish(end)
}

/// One run's state, from the controller's start to the report: what the stages share.
///
/// The fields that own something with a `Drop` are declared in the order they must go
/// when a stage fails (`?`): the real-time clock first (the normal scheduler back before
/// anything waits), then the controller (stopped and reaped), the recorders (what was put
/// off written), the bus last.
struct Run<'a, B: RunBus> {
    /// Real time: the pacing clock, from tick 0 on (`None` in lockstep, and when the run
    /// ended before tick 0).
    clock: Option<realtime::Clock>,
    /// The controller process.
    ctrl: Supervised,
    /// The candump log, `signals.csv`, `timing.csv`, and the observer.
    rec: Recorder<'a>,
    /// The harness's side of the bus, through the scenario's bus faults.
    bus: FaultyBus<B>,

    // What the run is: set at the start, read by the stages.
    /// The scenario, its cylinders and the plant (which the ticks step).
    prepared: Prepared,
    /// The scenario's fault schedule (bus and plant faults).
    schedule: FaultSchedule,
    /// Set by a signal handler: stop and report `aborted`.
    stop: Option<&'a AtomicBool>,
    /// Called after every tick with (ticks done, ticks in all).
    progress: Option<&'a dyn Fn(u64, u64)>,
    /// The bus: the binding and its signals wired to this run (shared with `prepared`).
    wiring: std::sync::Arc<crate::scenario::wiring::BusWiring>,
    /// The bus's name as given to the controller (`{bus}`), for the report.
    bus_name: String,
    /// The controller's command line as run (`{bus}` replaced), for the report.
    controller_argv: Vec<String>,
    /// How the controller was put under the CAN preload library, if it was.
    preload: Option<crate::report::PreloadReport>,
    /// The cylinders' names, in `prepared.cylinders` order.
    names: Vec<String>,
    /// The plant outputs recorded besides the cylinders' ([`recorded_outputs`]).
    outputs: Vec<(OutputPort, String)>,
    /// The scenario's mode is real time.
    realtime: bool,
    /// The control period, s and ns.
    period: f64,
    period_ns: u64,
    /// Ticks in the run.
    ticks: u64,
    /// Lockstep: how long to wait for the controller's answer, wall clock.
    response: Duration,
    /// The deadline of an answer in words, for the `deadline_miss` events.
    miss_window: String,
    /// What the controller process was granted in real time.
    grants: Grants,
    /// When the run started (before the handshake) and when tick 0 did.
    wall_start: Instant,
    tick_loop_start: Instant,

    // What the ticks change.
    /// The next tick.
    k: u64,
    /// When each sent message is due, and its counters.
    tx: TxSchedule,
    /// One value per bound signal of the message being encoded (reused every frame).
    tx_values: Vec<f64>,
    /// Counts and events for the report.
    counters: Counters,
    /// Heartbeat, safe state, E-stop.
    watch: Watch,
    /// Which of `schedule.plant` are on.
    plant_on: Vec<bool>,
    /// Period and jitter per id of every frame logged in the tick loop.
    periods: PeriodRecorder,
    /// Tracking metrics per cylinder.
    trackers: Vec<TrackingRecorder>,
    /// Commanded inputs on their way to the plant (`command_delay_ticks` of them), each
    /// a full input vector (only the commanded entries are set).
    pipeline: VecDeque<Vec<f64>>,
    /// The latest commanded inputs from the controller (held when a frame is missing).
    last_cmd: Vec<f64>,
    /// The references of the current tick, per cylinder.
    refs: Vec<ReferenceMsg>,
    /// The plant's inputs, each tick.
    inputs: Vec<f64>,
    /// One `signals.csv` row per cylinder, each tick.
    rows: Vec<CylinderRow>,
    /// The values of `outputs`, each tick.
    output_values: Vec<f64>,
    /// Events shown to the observer so far (it sees each once, at the end of its tick).
    events_shown: usize,
}

impl<B: RunBus> Run<'_, B> {
    /// A signal asked the run to stop.
    fn stopped(&self) -> bool {
        self.stop.is_some_and(|s| s.load(Ordering::Relaxed))
    }
}

/// The bus bit rates of a binding's DBC (`Baudrate`, `BaudrateCANFD`), the wire model's
/// defaults where it has none.
fn wire_config(binding: &Binding) -> WireConfig {
    let d = WireConfig::default();
    WireConfig {
        bitrate: binding.dbc.bitrate().unwrap_or(d.bitrate),
        data_bitrate: binding.dbc.data_bitrate().unwrap_or(d.data_bitrate),
    }
}

/// The plant outputs `signals.csv` records besides the cylinders' (joint angles, soil,
/// collisions, ...): every output no cylinder of the run reads, with its port name.
pub fn recorded_outputs(prepared: &Prepared) -> Vec<(OutputPort, String)> {
    let used: Vec<OutputPort> = prepared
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
        .output_ports()
        .filter(|(i, _)| !used.contains(i))
        .map(|(i, p)| (i, p.name.clone()))
        .collect()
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
