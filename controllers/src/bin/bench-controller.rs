//! `bench-controller`: the paper's controllers as a real controller process that speaks
//! only CAN, the way the industrial PC of the paper's bench talks to its RC28-14.
//!
//! ```text
//! bench-controller --bus virtual:NAME --algo pid|smbc|nndo-smbc [--gains FILE]
//!                  [--cylinders bucket[,arm,boom]] [--fault-limit N]
//! ```
//!
//! Per tick the bench sends `Sync` (tick, period), then the sensor frames (`<Cyl>_Motion`,
//! `<Cyl>_Pressure`) and the reference (`<Cyl>_Ref` + `<Cyl>_RefDyn`, or `Ref_All`). Once
//! every frame the configured cylinders need has arrived after a `Sync`, the controller
//! computes with the bench's period as `dt` — never the wall clock, so it behaves the
//! same in lockstep and in real time — and sends one `Valve_Cmd` for that tick, last (a
//! heartbeat due on that tick goes before it). A tick
//! whose frames are still incomplete when the next `Sync` comes is skipped rather than
//! answered late: the bench must never mistake an old answer for a new one.
//!
//! Every frame's CRC and alive counter are checked. Corrupt or lost sensor frames on more
//! than `--fault-limit` consecutive ticks latch a fault: the controller commands 0 V with
//! the valves disabled, says so on stderr and in its heartbeat (`Ctrl_State = Fault`), and
//! recovers after 50 consecutive good ticks. A heartbeat goes out when it joins and on every
//! tick divisible by 10. SIGTERM or SIGINT: it commands 0 V once more and exits 0.
//!
//! Exit codes: 0 stopped by a signal, 1 bus failure, 2 invalid arguments or gains file.

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use bench_can::CanBus;
use can_matrix::protocol::{
    AliveMonitor, BenchMessage, CtrlState, Cylinder, DecodedFrame, Encoder, HeartbeatMsg,
    PlantMode, Protocol, ReferenceAssembler, ValveCmdMsg,
};
use clap::Parser;
use controllers::{Algorithm, Controller, Gains, Measurement, Reference};

/// Consecutive good ticks that clear a latched sensor fault.
const RECOVERY_TICKS: u32 = 50;
/// Ticks without any sensor frame of a configured cylinder before the run is refused.
const CARRIAGE_TICKS: u32 = 50;

#[derive(Debug, Parser)]
#[command(
    name = "bench-controller",
    version,
    about = "The paper's bucket controllers as a CAN controller process"
)]
struct Args {
    /// The bus: virtual:NAME or socketcan:IFACE.
    #[arg(long)]
    bus: String,
    /// Control algorithm: pid, smbc or nndo-smbc.
    #[arg(long, default_value = "nndo-smbc")]
    algo: String,
    /// Gains file (TOML); default: the paper's gains for the algorithm.
    #[arg(long)]
    gains: Option<std::path::PathBuf>,
    /// Cylinders to control, comma-separated: bucket, arm, boom.
    #[arg(long, default_value = "bucket", value_delimiter = ',')]
    cylinders: Vec<String>,
    /// Consecutive ticks with lost or corrupt sensor frames before 0 V is commanded.
    #[arg(long, default_value_t = 5)]
    fault_limit: u32,
    /// The bench protocol's DBC, read through the project's DBC layer (default:
    /// `$HIL_BENCH_DBC`, else this build's `fixtures/bench.dbc`).
    #[arg(long)]
    dbc: Option<std::path::PathBuf>,
}

/// The DBC a bench-controller without `--dbc` reads.
fn default_dbc() -> std::path::PathBuf {
    std::env::var_os("HIL_BENCH_DBC")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/bench.dbc")
        })
}

/// What one cylinder has received since the last `Sync`.
#[derive(Debug, Clone, Copy, Default)]
struct Seen {
    motion: bool,
    pressure: bool,
    reference: bool,
}

struct Loop {
    cylinders: Vec<Cylinder>,
    laws: Vec<Box<dyn Controller>>,
    meas: [Measurement; 3],
    seen: [Seen; 3],
    ever_seen: [bool; 3],
    refs: ReferenceAssembler,
    alive: AliveMonitor,
    encoder: Encoder<'static>,
    /// The tick being collected, with its period.
    tick: Option<(u32, f64)>,
    bad_this_tick: bool,
    bad_ticks: u32,
    good_ticks: u32,
    faulted: bool,
    ticks_seen: u32,
    counter: u16,
}

fn parse_cylinder(name: &str) -> Result<Cylinder> {
    Cylinder::ALL
        .into_iter()
        .find(|c| c.name().eq_ignore_ascii_case(name.trim()))
        .ok_or_else(|| anyhow!("--cylinders: unknown cylinder '{name}'; valid: bucket, arm, boom"))
}

impl Loop {
    fn new(args: &Args, protocol: &'static Protocol) -> Result<Loop> {
        let algo: Algorithm = args.algo.parse().map_err(|_| {
            anyhow!(
                "--algo: unknown algorithm '{}'; valid: {}",
                args.algo,
                Algorithm::NAMES.join(", ")
            )
        })?;
        let gains = match &args.gains {
            None => algo.paper_gains(),
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("--gains: cannot read {}", path.display()))?;
                Gains::from_toml_str_for(algo, &text, &path.display().to_string())?
            }
        };
        let mut cylinders = Vec::new();
        for name in &args.cylinders {
            let c = parse_cylinder(name)?;
            if !cylinders.contains(&c) {
                cylinders.push(c);
            }
        }
        let laws = cylinders
            .iter()
            .map(|_| gains.build())
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Loop {
            cylinders,
            laws,
            meas: [Measurement::default(); 3],
            seen: [Seen::default(); 3],
            ever_seen: [false; 3],
            refs: ReferenceAssembler::new(),
            alive: AliveMonitor::new(),
            encoder: Encoder::new(protocol),
            tick: None,
            bad_this_tick: false,
            bad_ticks: 0,
            good_ticks: 0,
            faulted: false,
            ticks_seen: 0,
            counter: 0,
        })
    }

    fn state(&self) -> CtrlState {
        if self.faulted {
            CtrlState::Fault
        } else {
            CtrlState::Active
        }
    }

    fn heartbeat(&mut self, bus: &mut dyn CanBus, state: CtrlState) -> Result<()> {
        self.counter = self.counter.wrapping_add(1);
        let hb = HeartbeatMsg {
            state,
            counter: self.counter,
        };
        let f = self.encoder.encode(&BenchMessage::Heartbeat(hb))?;
        bus.send(&f.frame)?;
        Ok(())
    }

    fn send_command(
        &mut self,
        bus: &mut dyn CanBus,
        volts: [f64; 3],
        enable: [bool; 3],
    ) -> Result<()> {
        let f = self
            .encoder
            .encode(&BenchMessage::ValveCmd(ValveCmdMsg { volts, enable }))?;
        bus.send(&f.frame)?;
        Ok(())
    }

    /// Ends the current tick's bookkeeping: counts it good or bad, latches or clears the fault.
    fn close_tick(&mut self, complete: bool) {
        if complete && !self.bad_this_tick {
            self.bad_ticks = 0;
            self.good_ticks += 1;
            if self.faulted && self.good_ticks >= RECOVERY_TICKS {
                self.faulted = false;
                eprintln!(
                    "bench-controller: sensor frames good again for {RECOVERY_TICKS} ticks: control resumed"
                );
            }
        } else {
            self.good_ticks = 0;
            self.bad_ticks += 1;
        }
        self.bad_this_tick = false;
    }

    fn complete(&self) -> bool {
        self.cylinders.iter().all(|c| {
            let s = self.seen[c.index()];
            s.motion && s.pressure && s.reference
        })
    }

    fn on_sync(&mut self, tick: u32, period: f64, fault_limit: u32) -> Result<()> {
        if let Some((old, _)) = self.tick.take() {
            // The previous tick never completed: skip it, never answer late.
            self.close_tick(false);
            if self.bad_ticks == fault_limit + 1 && !self.faulted {
                self.faulted = true;
                eprintln!(
                    "bench-controller: sensor frames lost or corrupt on {} consecutive ticks (last: tick {old}): commanding 0 V",
                    self.bad_ticks
                );
            }
        }
        self.seen = [Seen::default(); 3];
        self.tick = Some((tick, period));
        self.ticks_seen += 1;
        if self.ticks_seen == CARRIAGE_TICKS
            && let Some(c) = self.cylinders.iter().find(|c| !self.ever_seen[c.index()])
        {
            return Err(anyhow!(
                "--cylinders: the bus does not carry cylinder '{}' (no {}_Motion frame in {CARRIAGE_TICKS} ticks)",
                c.name().to_lowercase(),
                c.name()
            ));
        }
        Ok(())
    }

    fn on_frame(&mut self, frame: DecodedFrame) {
        if self.alive.observe(&frame).is_error() {
            self.bad_this_tick = true;
        }
        if self.refs.update(&frame) {
            match frame.message {
                BenchMessage::Ref(c, _) | BenchMessage::RefDyn(c, _) => {
                    self.seen[c.index()].reference = true
                }
                BenchMessage::RefAll(_) => self.seen.iter_mut().for_each(|s| s.reference = true),
                _ => {}
            }
        }
        match frame.message {
            BenchMessage::Motion(c, m) => {
                let i = c.index();
                self.meas[i].position = m.position;
                self.meas[i].velocity = m.velocity;
                self.meas[i].load_force = m.force;
                self.seen[i].motion = true;
                self.ever_seen[i] = true;
            }
            BenchMessage::Pressure(c, m) => {
                let i = c.index();
                self.meas[i].p_cap = m.cap;
                self.meas[i].p_rod = m.rod;
                self.seen[i].pressure = true;
            }
            _ => {}
        }
    }

    /// Computes and sends this tick's command.
    fn control(&mut self, bus: &mut dyn CanBus, tick: u32, period: f64) -> Result<()> {
        self.close_tick(true);
        let mut volts = [0.0; 3];
        let mut enable = [false; 3];
        if !self.faulted {
            for (k, c) in self.cylinders.iter().enumerate() {
                let i = c.index();
                let Some(r) = self.refs.reference(*c) else {
                    continue;
                };
                let reference = Reference {
                    pos: r.position,
                    vel: r.velocity,
                    acc: r.acceleration,
                    jerk: r.jerk,
                };
                let cmd = self.laws[k].update(period, &self.meas[i], &reference);
                volts[i] = cmd.volts;
                enable[i] = true;
            }
        }
        // The heartbeat goes first: the bench takes Valve_Cmd as the end of our answer,
        // and anything sent after it would land in the next tick (docs/scenario.md).
        if tick.is_multiple_of(10) {
            let state = self.state();
            self.heartbeat(bus, state)?;
        }
        self.send_command(bus, volts, enable)
    }
}

fn run(args: &Args, stop: &AtomicBool) -> Result<()> {
    let path = args.dbc.clone().unwrap_or_else(default_dbc);
    // One protocol for the process's life: leaked, so frames and encoders can hold it.
    let protocol: &'static Protocol =
        Box::leak(Box::new(Protocol::from_file(&path).map_err(|e| {
            anyhow::anyhow!("{}: {e}", path.display()).context(Invalid)
        })?));
    let mut lp = Loop::new(args, protocol).map_err(|e| e.context(Invalid))?;
    let mut bus = bench_can::open(&args.bus)?;
    lp.heartbeat(bus.as_mut(), CtrlState::Ready)?;
    let mut corrupt_reported = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let Some(rx) = bus.recv(Some(Instant::now() + Duration::from_millis(100)))? else {
            continue;
        };
        let decoded = match protocol.decode(&rx.frame) {
            Ok(d) => d,
            Err(e) => {
                // Frames of other nodes we do not know are none of our business; bad
                // frames of the bench protocol are.
                if !matches!(e, can_matrix::protocol::ProtocolError::UnknownId { .. }) {
                    lp.bad_this_tick = true;
                    corrupt_reported += 1;
                    if corrupt_reported <= 10 {
                        eprintln!("bench-controller: bad frame {}: {e}", rx.frame_id_hex());
                    }
                }
                continue;
            }
        };
        match decoded.message {
            BenchMessage::Sync(s) => lp
                .on_sync(s.tick, s.period, args.fault_limit)
                .map_err(|e| e.context(Invalid))?,
            // The bench ends the test run: nothing more to control (the harness would
            // otherwise wait for us, then stop us).
            BenchMessage::PlantStatus(s) if s.mode == PlantMode::Finished => {
                eprintln!("bench-controller: the bench reports the run finished; stopping");
                break;
            }
            _ => lp.on_frame(decoded),
        }
        if let Some((tick, period)) = lp.tick
            && lp.complete()
        {
            lp.tick = None;
            lp.control(bus.as_mut(), tick, period)?;
        }
    }
    // Leave the valves centred.
    lp.send_command(bus.as_mut(), [0.0; 3], [false; 3])?;
    lp.heartbeat(bus.as_mut(), CtrlState::Stopping)?;
    Ok(())
}

/// Marks an error as bad input (exit 2).
#[derive(Debug)]
struct Invalid;

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("invalid input")
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            eprintln!("bench-controller: cannot install signal handler: {e}");
            return ExitCode::from(1);
        }
    }
    match run(&args, &stop) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("bench-controller: {e:#}");
            ExitCode::from(if e.downcast_ref::<Invalid>().is_some() {
                2
            } else {
                1
            })
        }
    }
}
