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

use bench_can::CanBus;
use bench_can::Received;
use bench_can::faults::FaultyBus;
use can_matrix::protocol::{
    AliveMonitor, BenchMessage, DecodedFrame, EStopMsg, EStopSource, MessageKind, Protocol,
    ProtocolError, ValveCmdMsg,
};

use super::MAX_EVENTS_PER_KIND;
use crate::types::{BadFrames, EStopInfo, FaultEvent, Layer};

/// The run's counts and events, for the report's `can` section and `faults[]`.
pub(super) struct Counters {
    pub(super) deadline_misses: u64,
    pub(super) consecutive_misses: u32,
    pub(super) frames_from_controller: u64,
    /// Frames from other nodes on the bus (an operator's E-stop, a bus monitor, ...).
    pub(super) frames_from_others: u64,
    pub(super) bad: BadFrames,
    pub(super) latency_us: Vec<f64>,
    pub(super) alive: AliveMonitor,
    pub(super) events: Vec<FaultEvent>,
    /// Every event kind and its uncapped count.
    pub(super) counts: BTreeMap<String, u64>,
    pub(super) send_errors: u64,
    pub(super) sensor_withheld: u64,
}

impl Counters {
    /// Nothing counted yet, room for one latency sample per tick.
    pub(super) fn new(ticks: u64) -> Counters {
        Counters {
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
        }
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

    /// Checks one frame from the controller; returns it if it decoded.
    pub(super) fn check(
        &mut self,
        protocol: &Protocol,
        rx: &Received,
        t: f64,
    ) -> Option<DecodedFrame> {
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

    /// Handles one frame from someone else on the bus (already logged) at tick `k`, time
    /// `t`: checks it, feeds the watchdog, latches an E-stop. Returns the command if it is
    /// a `Valve_Cmd`.
    pub(super) fn inbound(
        &mut self,
        protocol: &Protocol,
        rx: &Received,
        t: f64,
        k: u64,
        watch: &mut Watch,
    ) -> Option<ValveCmdMsg> {
        match self.check(protocol, rx, t).map(|d| d.message) {
            Some(BenchMessage::ValveCmd(cmd)) => Some(cmd),
            Some(BenchMessage::Heartbeat(_)) => {
                watch.last_heartbeat_tick = k;
                None
            }
            Some(BenchMessage::EStop(msg)) => {
                if watch.estop.is_none() {
                    let info = EStopInfo::of(&msg);
                    self.push(FaultEvent {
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
                    watch.estop = Some(EStopLatch {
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
    pub(super) msg: EStopMsg,
}
