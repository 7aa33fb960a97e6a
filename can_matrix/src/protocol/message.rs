//! The vocabulary the codec and the per-session state share: every bench message as
//! one typed value ([`BenchMessage`]), the frames the codec hands out and takes in
//! ([`EncodedFrame`], [`DecodedFrame`]), and the one thing a sender's state needs of a
//! codec ([`EncodeMessage`]).
//!
//! It lives apart from both so that the session state needs nothing of the codec's
//! insides: the codec (`codec.rs`) turns these into frames through a DBC, the session
//! state (`session.rs`) counts and pairs them, and a codec bound at run time can take
//! the compiled-in one's place behind [`EncodeMessage`].

use socketcan::CanAnyFrame;

use super::error::ProtocolError;
use super::kind::MessageKind;
use super::types::{
    CtrlState, Cylinder, EStopMsg, EStopReason, EStopSource, HeartbeatMsg, MotionMsg, PlantFaults,
    PlantMode, PlantStatusMsg, PressureMsg, RefDynMsg, RefPosVelMsg, ReferenceMsg, SyncMsg,
    ValveCmdMsg,
};
use crate::dbc::Clamped;

/// Any bench message, typed.
///
/// # Messages
///
/// | message | id | bytes | period | from → to | content |
/// |---|---|---|---|---|---|
/// | `Sync` | 0x010 | 8 | 2 ms | plant → all | tick (u32), period |
/// | `EStop_Req` | 0x014 | 3 | 10 ms while active | any → plant | source, reason |
/// | `Valve_Cmd` | 0x020 | 8 | 2 ms | controller → plant | 3 × volts (±10 V, 1 mV), 3 × enable |
/// | `<Cyl>_Motion` | 0x100/0x110/0x120 | 8 | 2 ms | plant → controller | position (1 µm), velocity, force |
/// | `<Cyl>_Pressure` | 0x101/0x111/0x121 | 8 | 2 ms | plant → controller | cap, rod pressure (1 kPa), spool |
/// | `<Cyl>_Ref` | 0x200/0x210/0x220 | 8 | 2 ms | plant → controller | reference position, velocity |
/// | `<Cyl>_RefDyn` | 0x201/0x211/0x221 | 8 | 2 ms | plant → controller | reference acceleration, jerk |
/// | `Ref_All` | 0x230 | 48 (FD, BRS) | 2 ms | plant → controller | the three references |
/// | `Plant_Status` | 0x300 | 4 | 2 ms | plant → all | mode, 8 fault bits, safe state, E-stop |
/// | `Ctrl_Heartbeat` | 0x380 | 4 | 20 ms | controller → plant | state, counter |
///
/// Lower id wins arbitration: the tick's `Sync` first, then an E-stop request, then
/// the command, sensors, references, status, heartbeat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BenchMessage {
    /// `Sync`.
    Sync(SyncMsg),
    /// `EStop_Req`.
    EStop(EStopMsg),
    /// `Valve_Cmd`.
    ValveCmd(ValveCmdMsg),
    /// `<Cyl>_Motion`.
    Motion(Cylinder, MotionMsg),
    /// `<Cyl>_Pressure`.
    Pressure(Cylinder, PressureMsg),
    /// `<Cyl>_Ref`.
    Ref(Cylinder, RefPosVelMsg),
    /// `<Cyl>_RefDyn`.
    RefDyn(Cylinder, RefDynMsg),
    /// `Ref_All`, indexed by [`Cylinder::index`].
    RefAll([ReferenceMsg; 3]),
    /// `Plant_Status`.
    PlantStatus(PlantStatusMsg),
    /// `Ctrl_Heartbeat`.
    Heartbeat(HeartbeatMsg),
}

impl BenchMessage {
    /// Which message this is.
    pub fn kind(&self) -> MessageKind {
        match self {
            BenchMessage::Sync(_) => MessageKind::Sync,
            BenchMessage::EStop(_) => MessageKind::EStopReq,
            BenchMessage::ValveCmd(_) => MessageKind::ValveCmd,
            BenchMessage::Motion(c, _) => MessageKind::Motion(*c),
            BenchMessage::Pressure(c, _) => MessageKind::Pressure(*c),
            BenchMessage::Ref(c, _) => MessageKind::Ref(*c),
            BenchMessage::RefDyn(c, _) => MessageKind::RefDyn(*c),
            BenchMessage::RefAll(_) => MessageKind::RefAll,
            BenchMessage::PlantStatus(_) => MessageKind::PlantStatus,
            BenchMessage::Heartbeat(_) => MessageKind::Heartbeat,
        }
    }

    /// Representative mid-range values of a message: a bucket at mid-stroke under a
    /// load, the scenario running. For bus-load and codec measurements, where the
    /// frames' content (their stuff bits) should look like real traffic.
    pub fn sample(kind: MessageKind) -> BenchMessage {
        let reference = |c: Cylinder| ReferenceMsg {
            position: 0.2 + 0.05 * c.index() as f64,
            velocity: 0.0314,
            acceleration: -0.0987,
            jerk: 0.31,
        };
        match kind {
            MessageKind::Sync => BenchMessage::Sync(SyncMsg {
                tick: 12_345,
                period: 0.002,
            }),
            MessageKind::EStopReq => BenchMessage::EStop(EStopMsg {
                source: EStopSource::Operator,
                reason: EStopReason::Button,
            }),
            MessageKind::ValveCmd => BenchMessage::ValveCmd(ValveCmdMsg {
                volts: [1.234, -0.5, 0.0],
                enable: [true, true, false],
            }),
            MessageKind::Motion(c) => BenchMessage::Motion(
                c,
                MotionMsg {
                    position: 0.2 + 0.05 * c.index() as f64,
                    velocity: 0.031,
                    force: 12_340.0,
                },
            ),
            MessageKind::Pressure(c) => BenchMessage::Pressure(
                c,
                PressureMsg {
                    cap: 7.5e6,
                    rod: 3.2e6,
                    spool: 0.12,
                },
            ),
            MessageKind::Ref(c) => BenchMessage::Ref(c, reference(c).split().0),
            MessageKind::RefDyn(c) => BenchMessage::RefDyn(c, reference(c).split().1),
            MessageKind::RefAll => BenchMessage::RefAll(Cylinder::ALL.map(reference)),
            MessageKind::PlantStatus => BenchMessage::PlantStatus(PlantStatusMsg {
                mode: PlantMode::Running,
                ..PlantStatusMsg::default()
            }),
            MessageKind::Heartbeat => BenchMessage::Heartbeat(HeartbeatMsg {
                state: CtrlState::Active,
                counter: 617,
            }),
        }
    }

    /// The physical values of the data signals, in [`MessageKind::field_names`]
    /// order: SI units, booleans as 0/1, enumerations as their raw value. What a
    /// recorder writes as signal columns.
    pub fn field_values(&self) -> Vec<f64> {
        let b = |x: bool| if x { 1.0 } else { 0.0 };
        match self {
            BenchMessage::Sync(m) => vec![f64::from(m.tick), m.period],
            BenchMessage::EStop(m) => vec![m.source.raw() as f64, m.reason.raw() as f64],
            BenchMessage::ValveCmd(m) => {
                let mut v = m.volts.to_vec();
                v.extend(m.enable.iter().map(|&e| b(e)));
                v
            }
            BenchMessage::Motion(_, m) => vec![m.position, m.velocity, m.force],
            BenchMessage::Pressure(_, m) => vec![m.cap, m.rod, m.spool],
            BenchMessage::Ref(_, m) => vec![m.position, m.velocity],
            BenchMessage::RefDyn(_, m) => vec![m.acceleration, m.jerk],
            BenchMessage::RefAll(r) => r
                .iter()
                .flat_map(|r| [r.position, r.velocity, r.acceleration, r.jerk])
                .collect(),
            BenchMessage::PlantStatus(m) => {
                let mut v = vec![m.mode.raw() as f64];
                v.extend(m.faults.as_array().iter().map(|&f| b(f)));
                v.push(b(m.safe_state));
                v.push(b(m.estop));
                v
            }
            BenchMessage::Heartbeat(m) => vec![m.state.raw() as f64, f64::from(m.counter)],
        }
    }

    /// The inverse of [`field_values`](Self::field_values): the typed message of `kind`
    /// from its data signals' values, each already inside its DBC range. `Err(i)` names
    /// field `i` when it is not a value of its Rust type (an enumeration the Rust code
    /// does not know, a counter beyond its integer), for the codec to report with the
    /// signal's name.
    pub(super) fn from_field_values(kind: MessageKind, v: &[f64]) -> Result<BenchMessage, usize> {
        let flag = |i: usize| v[i] != 0.0;
        let int = |i: usize| v[i].round() as i64;
        Ok(match kind {
            MessageKind::Sync => BenchMessage::Sync(SyncMsg {
                tick: u32::try_from(int(0)).map_err(|_| 0usize)?,
                period: v[1],
            }),
            MessageKind::EStopReq => BenchMessage::EStop(EStopMsg {
                source: EStopSource::from_raw(int(0)).ok_or(0usize)?,
                reason: EStopReason::from_raw(int(1)).ok_or(1usize)?,
            }),
            MessageKind::ValveCmd => BenchMessage::ValveCmd(ValveCmdMsg {
                volts: [v[0], v[1], v[2]],
                enable: [flag(3), flag(4), flag(5)],
            }),
            MessageKind::Motion(c) => BenchMessage::Motion(
                c,
                MotionMsg {
                    position: v[0],
                    velocity: v[1],
                    force: v[2],
                },
            ),
            MessageKind::Pressure(c) => BenchMessage::Pressure(
                c,
                PressureMsg {
                    cap: v[0],
                    rod: v[1],
                    spool: v[2],
                },
            ),
            MessageKind::Ref(c) => BenchMessage::Ref(
                c,
                RefPosVelMsg {
                    position: v[0],
                    velocity: v[1],
                },
            ),
            MessageKind::RefDyn(c) => BenchMessage::RefDyn(
                c,
                RefDynMsg {
                    acceleration: v[0],
                    jerk: v[1],
                },
            ),
            MessageKind::RefAll => BenchMessage::RefAll(std::array::from_fn(|c| ReferenceMsg {
                position: v[4 * c],
                velocity: v[4 * c + 1],
                acceleration: v[4 * c + 2],
                jerk: v[4 * c + 3],
            })),
            MessageKind::PlantStatus => BenchMessage::PlantStatus(PlantStatusMsg {
                mode: PlantMode::from_raw(int(0)).ok_or(0usize)?,
                faults: PlantFaults::from_array(std::array::from_fn(|i| flag(1 + i))),
                safe_state: flag(9),
                estop: flag(10),
            }),
            MessageKind::Heartbeat => BenchMessage::Heartbeat(HeartbeatMsg {
                state: CtrlState::from_raw(int(0)).ok_or(0usize)?,
                counter: u16::try_from(int(1)).map_err(|_| 1usize)?,
            }),
        })
    }
}

/// A frame ready to send, with what the encoder had to clamp.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedFrame {
    /// The frame: classical, or CAN FD with BRS as the DBC says.
    pub frame: CanAnyFrame,
    /// Which message.
    pub kind: MessageKind,
    /// The alive counter it carries.
    pub alive: u8,
    /// Values that were out of range and were clamped to their limits. A sender
    /// should record these; they are not errors.
    pub clamped: Vec<Clamped>,
}

/// A received frame, checked and typed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedFrame {
    /// The message.
    pub message: BenchMessage,
    /// Its alive counter, for an [`AliveTracker`](super::AliveTracker).
    pub alive: u8,
}

impl DecodedFrame {
    /// Which message.
    pub fn kind(&self) -> MessageKind {
        self.message.kind()
    }
}

/// What a sender's state ([`Encoder`](super::Encoder)) needs of a codec: a message and
/// the alive counter it is to carry in, a frame out. The compiled-in
/// [`Protocol`](super::Protocol) is one; a codec bound to a DBC at run time can be
/// another, and the counters stay where they are.
pub trait EncodeMessage {
    /// Encodes `message` with the alive counter `alive` (its low 4 bits).
    fn encode(&self, message: &BenchMessage, alive: u8) -> Result<EncodedFrame, ProtocolError>;

    /// Encodes a reference as the two classical frames `<Cyl>_Ref` and `<Cyl>_RefDyn`,
    /// both with the same alive counter so that a receiver can pair them
    /// ([`ReferenceAssembler`](super::ReferenceAssembler)).
    fn encode_reference(
        &self,
        cylinder: Cylinder,
        m: &ReferenceMsg,
        alive: u8,
    ) -> Result<[EncodedFrame; 2], ProtocolError> {
        let (a, b) = m.split();
        Ok([
            self.encode(&BenchMessage::Ref(cylinder, a), alive)?,
            self.encode(&BenchMessage::RefDyn(cylinder, b), alive)?,
        ])
    }
}
