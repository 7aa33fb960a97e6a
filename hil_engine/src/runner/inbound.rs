//! What comes in: every frame the runner receives from someone else on the bus, checked
//! and counted, and what it means for the supervision (a command, a heartbeat, an E-stop).
//!
//! Why a module of its own: the same checks run in three places (the start-up handshake,
//! the frames left over from the last tick, the wait for this tick's answer) and must
//! agree to the frame. A bad frame from the controller (unknown id, wrong length, bad
//! CRC, a value out of range, a message it should not send) is counted and becomes a
//! report event, never an error: the run survives a misbehaving controller and says what
//! it did.

use std::collections::BTreeMap;
use std::time::Duration;

use bench_can::CanBus;
use bench_can::Received;
use bench_can::faults::FaultyBus;
use can_matrix::binding::{Binding, RxRole};
use can_matrix::interaction::{self, RxError, RxEvent, RxFrame, RxMonitor};

use super::MAX_EVENTS_PER_KIND;
use crate::metrics::LatencyRecorder;
use crate::scenario::wiring::{BusWiring, SinkKind};
use crate::types::{BadFrames, EStopInfo, FaultEvent, Layer};

/// The run's counts and events, for the report's `can` section and `faults[]`.
pub(super) struct Counters {
    pub(super) deadline_misses: u64,
    pub(super) consecutive_misses: u32,
    pub(super) frames_from_controller: u64,
    /// Frames from other nodes on the bus (an operator's E-stop, a bus monitor, ...).
    pub(super) frames_from_others: u64,
    pub(super) bad: BadFrames,
    /// CRC mismatches per received message (index into the binding's `rx`), for the
    /// report's `can.periods[]`; grown as messages show up.
    crc_errors_by_rx: Vec<u64>,
    pub(super) latency_us: LatencyRecorder,
    /// Per received message: its counter, when it last came, whether it is stale.
    pub(super) monitor: RxMonitor,
    pub(super) events: Vec<FaultEvent>,
    /// Every event kind and its uncapped count.
    pub(super) counts: BTreeMap<String, u64>,
    pub(super) send_errors: u64,
    pub(super) sensor_withheld: u64,
}

impl Counters {
    /// Nothing counted yet.
    pub(super) fn new(monitor: RxMonitor) -> Counters {
        Counters {
            deadline_misses: 0,
            consecutive_misses: 0,
            frames_from_controller: 0,
            frames_from_others: 0,
            bad: BadFrames::default(),
            crc_errors_by_rx: Vec::new(),
            latency_us: LatencyRecorder::default(),
            monitor,
            events: Vec::new(),
            counts: BTreeMap::new(),
            send_errors: 0,
            sensor_withheld: 0,
        }
    }

    /// CRC mismatches of received message `m`.
    pub(super) fn crc_errors_of(&self, m: usize) -> u64 {
        self.crc_errors_by_rx.get(m).copied().unwrap_or(0)
    }

    /// Records an event of `kind` at `t_s` with nothing but its detail.
    pub(super) fn event(&mut self, t_s: f64, kind: &str, detail: String) {
        self.push(FaultEvent {
            t_s,
            kind: kind.to_string(),
            detail,
            ..FaultEvent::default()
        });
    }

    /// Records an event: counted always, kept while fewer than [`MAX_EVENTS_PER_KIND`]
    /// of its kind are.
    pub(super) fn push(&mut self, e: FaultEvent) {
        let n = self.counts.entry(e.kind.clone()).or_insert(0);
        *n += 1;
        if *n as usize <= MAX_EVENTS_PER_KIND {
            self.events.push(e);
        }
    }

    /// Moves the bus faults' events into the report's; `index` maps plan order to
    /// `[[faults]]` order.
    pub(super) fn take_bus_events<B: CanBus>(&mut self, bus: &mut FaultyBus<B>, index: &[usize]) {
        for e in bus.take_events() {
            self.push(FaultEvent {
                t_s: e.at.as_secs_f64(),
                kind: e.kind.name().to_string(),
                detail: e.detail,
                layer: Some(Layer::Bus),
                fault: index.get(e.fault).copied(),
                direction: e.direction.map(|d| d.to_string()),
                id: e.id.map(|id| format!("0x{id:03X}")),
                ..FaultEvent::default()
            });
        }
    }

    /// Checks one frame from someone else at run time `t` through the binding; returns
    /// it decoded if it is good. A bad frame is counted and becomes an event.
    pub(super) fn check(&mut self, binding: &Binding, rx: &Received, t: f64) -> Option<RxFrame> {
        let decoded = interaction::decode(binding, &rx.frame);
        // Whose frame: what the binding receives is the controller's (also when
        // corrupted: the id tells), but an E-stop says who asks; anything else is
        // another node's.
        let received = binding.rx_by_id(bench_can::frame::id_word(&rx.frame));
        let controllers = match (&decoded, received) {
            (Ok(f), _) => match binding.rx[f.message].role {
                Some(RxRole::Estop) => estop_info(binding, f).source == "controller",
                _ => true,
            },
            (Err(_), Some(m)) => binding.rx[m].role != Some(RxRole::Estop),
            (Err(_), None) => false,
        };
        if controllers {
            self.frames_from_controller += 1;
        } else {
            self.frames_from_others += 1;
        }
        match decoded {
            Ok(f) => {
                let now = Duration::from_secs_f64(t.max(0.0));
                for e in self.monitor.observe(f.message, &f.checked, now) {
                    if let RxEvent::Counter(_) = e {
                        self.bad.alive_gaps += 1;
                    }
                }
                Some(f)
            }
            Err(e) => {
                let kind = match e {
                    RxError::UnknownId { .. } => {
                        self.bad.unknown_id += 1;
                        "unknown_id"
                    }
                    RxError::Unexpected { .. } => {
                        self.bad.unexpected += 1;
                        "unexpected_frame"
                    }
                    RxError::WrongFormat { .. } | RxError::WrongLength { .. } => {
                        self.bad.wrong_dlc += 1;
                        "wrong_dlc"
                    }
                    RxError::Crc { .. } => {
                        self.bad.crc_errors += 1;
                        if let Some(m) = received {
                            if self.crc_errors_by_rx.len() <= m {
                                self.crc_errors_by_rx.resize(m + 1, 0);
                            }
                            self.crc_errors_by_rx[m] += 1;
                        }
                        "crc_error"
                    }
                    RxError::OutOfRange { .. } => {
                        self.bad.out_of_range += 1;
                        "out_of_range"
                    }
                };
                self.event(t, kind, e.to_string());
                None
            }
        }
    }

    /// Handles one frame from someone else on the bus (already logged) at tick `k`, time
    /// `t`: checks it, puts what it commands into `commands` (the plant's inputs), feeds
    /// the watchdog, latches an E-stop. Returns whether it is the paced controller's
    /// answer of the tick.
    pub(super) fn inbound(
        &mut self,
        wiring: &BusWiring,
        rx: &Received,
        t: f64,
        k: u64,
        watch: &mut Watch,
        commands: &mut [f64],
    ) -> bool {
        let binding = &wiring.loaded.binding;
        let Some(f) = self.check(binding, rx, t) else {
            return false;
        };
        let msg = &binding.rx[f.message];
        match msg.role {
            Some(RxRole::Heartbeat) => watch.last_heartbeat_tick = k,
            Some(RxRole::Estop) => {
                if watch.estop.is_none() {
                    let info = estop_info(binding, &f);
                    self.push(FaultEvent {
                        t_s: t,
                        kind: "estop".to_string(),
                        detail: format!(
                            "{} from {} ({}): E-stop latched, valves centred",
                            binding.rx_def(msg).name(),
                            info.source,
                            info.reason
                        ),
                        id: Some(format!("0x{:03X}", rx.id())),
                        estop: Some(info.clone()),
                        ..FaultEvent::default()
                    });
                    watch.estop = Some(EStopLatch {
                        tick: k,
                        t_s: t,
                        info,
                    });
                }
            }
            None => {}
        }
        for (sink, v) in wiring.rx[f.message].sinks.iter().zip(&f.values) {
            if let (SinkKind::Input(i), Some(v)) = (sink.kind, v) {
                commands[i] = (v - sink.offset) / sink.scale;
            }
        }
        wiring.pacing.is_some_and(|(_, answer)| answer == f.message)
    }
}

/// An E-stop request's source and reason, by the names of its signals' value tables
/// (`unknown` where the message has no such signal or the value no name).
fn estop_info(binding: &Binding, f: &RxFrame) -> EStopInfo {
    let msg = &binding.rx[f.message];
    let name = |port: &str| {
        msg.signals
            .iter()
            .zip(&f.raws)
            .find(|(s, _)| s.port == port)
            .and_then(|(s, raw)| raw.and_then(|r| s.state_name(r)))
            .unwrap_or("unknown")
            .to_string()
    };
    EStopInfo {
        source: name("estop.source"),
        reason: name("estop.reason"),
    }
}

/// What the supervision knows of the controller and the bench: its last heartbeat, and
/// whether the run is halted (safe state or E-stop), and since when.
#[derive(Default)]
pub(super) struct Watch {
    /// The tick of the controller's last heartbeat (0 until tick 0: the start-up
    /// handshake's counts as tick 0's).
    pub(super) last_heartbeat_tick: u64,
    /// The tick the watchdog put the plant in its safe state.
    pub(super) safe_since: Option<u64>,
    /// Why (the watchdog's words), for the run's end.
    pub(super) safe_reason: String,
    /// The E-stop, once latched.
    pub(super) estop: Option<EStopLatch>,
}

impl Watch {
    /// Safe state or E-stop: valves centred, commands no longer waited for nor applied.
    pub(super) fn halted(&self) -> bool {
        self.safe_since.is_some() || self.estop.is_some()
    }
}

/// An E-stop as latched: when, and what the request said.
pub(super) struct EStopLatch {
    pub(super) tick: u64,
    pub(super) t_s: f64,
    pub(super) info: EStopInfo,
}
