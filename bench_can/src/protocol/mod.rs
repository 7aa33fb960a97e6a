//! The bench protocol, typed, on top of the parsed DBC.
//!
//! `fixtures/bench.dbc` is the single source of truth of what crosses the bench's bus:
//! ids, bit positions, scaling, ranges, cycle times, which frames are CAN FD. This
//! module compiles that file in ([`BENCH_DBC`], parsed once by [`Protocol::bench`]),
//! binds each bench message to a Rust type by the *names* of its signals, and encodes
//! and decodes every frame through [`crate::dbc`]. Change a scale or a bit position in
//! the DBC and this layer follows; rename a signal and loading the DBC fails with the
//! name — there is no second copy of the layout here.
//!
//! The typed API speaks SI (m, m/s, m/s², m/s³, Pa, N, V, s), and so does the DBC, so
//! no value is rescaled between the two. Every frame carries the E2E header of
//! [`e2e`]: a CRC-8 in byte 0 and a 4-bit alive counter; [`Protocol::decode`] checks
//! the id, frame format, length, CRC and the DBC ranges, in that order, and the
//! [`AliveTracker`] / [`AliveMonitor`] turn counters into loss, repetition and
//! reordering events.
//!
//! # Messages
//!
//! | message | id | bytes | period | from → to | content |
//! |---|---|---|---|---|---|
//! | `Sync` | 0x010 | 8 | 2 ms | plant → all | tick (u32), period |
//! | `EStop_Req` | 0x014 | 3 | 10 ms while active | any → plant | source, reason |
//! | `Valve_Cmd` | 0x020 | 8 | 2 ms | controller → plant | 3 × volts (±10 V, 1 mV), 3 × enable |
//! | `<Cyl>_Motion` | 0x100/0x110/0x120 | 8 | 2 ms | plant → controller | position (1 µm), velocity, force |
//! | `<Cyl>_Pressure` | 0x101/0x111/0x121 | 8 | 2 ms | plant → controller | cap, rod pressure (1 kPa), spool |
//! | `<Cyl>_Ref` | 0x200/0x210/0x220 | 8 | 2 ms | plant → controller | reference position, velocity |
//! | `<Cyl>_RefDyn` | 0x201/0x211/0x221 | 8 | 2 ms | plant → controller | reference acceleration, jerk |
//! | `Ref_All` | 0x230 | 48 (FD, BRS) | 2 ms | plant → controller | the three references |
//! | `Plant_Status` | 0x300 | 4 | 2 ms | plant → all | mode, 8 fault bits, safe state, E-stop |
//! | `Ctrl_Heartbeat` | 0x380 | 4 | 20 ms | controller → plant | state, counter |
//!
//! Lower id wins arbitration: the tick's `Sync` first, then an E-stop request, then
//! the command, sensors, references, status, heartbeat.
//!
//! # Bus profiles
//!
//! Which frames a run puts on the bus is declared in the DBC (message attribute
//! `HilProfiles`) and read by [`Protocol::profile`]:
//!
//! * [`BusProfile::BucketOnly`] (the paper's bench, classical CAN): `Sync`,
//!   `Valve_Cmd`, `Bucket_Motion`, `Bucket_Pressure`, `Bucket_Ref`, `Bucket_RefDyn`,
//!   `Plant_Status` every 2 ms and `Ctrl_Heartbeat` every 20 ms. At 1 Mbit/s: 752.9 µs
//!   of every 2 ms without stuff bits (37.6 %), 914.5 µs with worst-case stuffing
//!   (45.7 %).
//! * [`BusProfile::ThreeCylinders`]: `Sync`, `Valve_Cmd`, the three `Motion` and three
//!   `Pressure` frames, `Ref_All` (CAN FD, 48 bytes, bit-rate switching to 4 Mbit/s),
//!   `Plant_Status` every 2 ms and `Ctrl_Heartbeat` every 20 ms: 55.5 % without stuff
//!   bits, 67.4 % worst case. With the six classical reference frames instead of
//!   `Ref_All` this set would need 82 % (99.7 % worst case) of a 1 Mbit/s bus — that is
//!   what `Ref_All` is for.
//!
//! (Classical frame: 47 + 8n bits, worst-case stuffing ⌊(34 + 8n − 1)/4⌋ more. FD frame:
//! 29 bits at the nominal rate, 38 + 8n at the data rate with a 21-bit CRC and its
//! fixed stuff bits, plus dynamic stuffing. The exact, content-dependent figure is the
//! wire model's, [`crate::wire_model`].)

pub mod e2e;
mod error;
mod kind;
mod types;

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;
use std::time::Duration;

use socketcan::{CanAnyFrame, CanDataFrame, CanFdFrame, EmbeddedFrame, Id};

use crate::dbc::{Clamped, Dbc, MessageDef, ValueKind, format_id};

pub use e2e::{ALIVE_MODULUS, AliveEvent, AliveStats, AliveTracker, CRC8, crc8, data_id};
pub use error::ProtocolError;
pub use kind::MessageKind;
pub use types::{
    CtrlState, Cylinder, EStopMsg, EStopReason, EStopSource, HeartbeatMsg, MotionMsg, PlantFaults,
    PlantMode, PlantStatusMsg, PressureMsg, RefDynMsg, RefPosVelMsg, ReferenceMsg, SyncMsg,
    ValveCmdMsg,
};

/// The bench DBC, compiled in from `fixtures/bench.dbc`.
pub const BENCH_DBC: &str = include_str!("../../../fixtures/bench.dbc");

/// The source name errors give the compiled-in DBC.
pub const BENCH_DBC_NAME: &str = "fixtures/bench.dbc";

/// Any bench message, typed.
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
    /// Its alive counter, for an [`AliveTracker`].
    pub alive: u8,
}

impl DecodedFrame {
    /// Which message.
    pub fn kind(&self) -> MessageKind {
        self.message.kind()
    }
}

/// The two bus configurations of the bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusProfile {
    /// Bucket cylinder only, classical CAN (the paper's bench).
    BucketOnly,
    /// All three cylinders; the references travel in one CAN FD frame.
    ThreeCylinders,
}

impl BusProfile {
    /// Both profiles.
    pub const ALL: [BusProfile; 2] = [BusProfile::BucketOnly, BusProfile::ThreeCylinders];

    /// The token in the DBC's `HilProfiles` attribute.
    pub fn dbc_name(self) -> &'static str {
        match self {
            BusProfile::BucketOnly => "BucketOnly",
            BusProfile::ThreeCylinders => "ThreeCylinders",
        }
    }

    /// The cylinders whose sensors and references the profile carries.
    pub fn cylinders(self) -> &'static [Cylinder] {
        match self {
            BusProfile::BucketOnly => &[Cylinder::Bucket],
            BusProfile::ThreeCylinders => &Cylinder::ALL,
        }
    }
}

/// One message of a bus profile: what a wire model needs to compute its load.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileEntry {
    /// Which message.
    pub kind: MessageKind,
    /// DBC name.
    pub name: &'static str,
    /// CAN id.
    pub id: Id,
    /// Payload bytes.
    pub size: usize,
    /// CAN FD frame.
    pub is_fd: bool,
    /// CAN FD with bit-rate switching.
    pub brs: bool,
    /// Transmission period (`GenMsgCycleTime`).
    pub period: Duration,
}

struct Binding {
    kind: MessageKind,
    message: usize,
    crc: usize,
    alive: usize,
    fields: Vec<usize>,
}

/// The bench protocol bound to a DBC.
pub struct Protocol {
    dbc: Dbc,
    bindings: Vec<Option<Binding>>,
    by_id: HashMap<u32, MessageKind>,
}

impl std::fmt::Debug for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Protocol")
            .field("dbc", &self.dbc.source_name())
            .field("messages", &self.kinds().collect::<Vec<_>>())
            .finish()
    }
}

impl Protocol {
    /// The bench protocol of the compiled-in `fixtures/bench.dbc`, parsed once.
    ///
    /// # Panics
    ///
    /// Never in practice: the compiled-in file is a build input, and the test suite
    /// loads it (`protocol::tests::bench_dbc_binds`); a broken file fails that test,
    /// not a user's run.
    pub fn bench() -> &'static Protocol {
        static BENCH: OnceLock<Protocol> = OnceLock::new();
        BENCH.get_or_init(|| match Protocol::parse(BENCH_DBC, BENCH_DBC_NAME) {
            Ok(p) => p,
            Err(e) => panic!("the compiled-in bench DBC is broken: {e}"),
        })
    }

    /// Binds DBC text (e.g. a bench variant with other ids or scaling).
    pub fn parse(text: &str, source_name: &str) -> Result<Protocol, ProtocolError> {
        Protocol::from_dbc(Dbc::parse(text, source_name)?)
    }

    /// Binds a DBC file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Protocol, ProtocolError> {
        Protocol::from_dbc(Dbc::from_file(path)?)
    }

    /// Binds a parsed DBC. Messages the DBC lacks are simply unavailable (encoding
    /// one is [`ProtocolError::NotInDbc`]); a message it has must have every signal of
    /// its kind and the E2E layout (8-bit CRC at byte 0, 4-bit alive counter), and a
    /// message in a profile must have a cycle time.
    pub fn from_dbc(dbc: Dbc) -> Result<Protocol, ProtocolError> {
        let mut bindings: Vec<Option<Binding>> = (0..MessageKind::COUNT).map(|_| None).collect();
        let mut by_id = HashMap::new();
        for kind in MessageKind::ALL {
            let Ok(def) = dbc.message(kind.dbc_name()) else {
                continue;
            };
            let Some(index) = dbc.index_of_id(def.id()) else {
                continue;
            };
            let binding = bind(&dbc, def, index, kind)?;
            by_id.insert(def.id_word(), kind);
            bindings[kind.index()] = Some(binding);
        }
        if by_id.is_empty() {
            return Err(ProtocolError::NoBenchMessages {
                source_name: dbc.source_name().to_string(),
            });
        }
        let protocol = Protocol {
            dbc,
            bindings,
            by_id,
        };
        for p in BusProfile::ALL {
            protocol.profile(p)?;
        }
        Ok(protocol)
    }

    /// The DBC.
    pub fn dbc(&self) -> &Dbc {
        &self.dbc
    }

    /// The bench messages this DBC defines.
    pub fn kinds(&self) -> impl Iterator<Item = MessageKind> + '_ {
        MessageKind::ALL
            .into_iter()
            .filter(|k| self.bindings[k.index()].is_some())
    }

    /// The DBC definition of a bench message.
    pub fn message(&self, kind: MessageKind) -> Result<&MessageDef, ProtocolError> {
        let b = self.binding(kind)?;
        Ok(&self.dbc.messages()[b.message])
    }

    /// Which bench message an id carries.
    pub fn kind_of(&self, id: Id) -> Option<MessageKind> {
        self.by_id.get(&id_word(id)).copied()
    }

    /// Nominal and CAN FD data bit rates from the DBC (`Baudrate`, `BaudrateCANFD`),
    /// defaulting to 1 and 4 Mbit/s.
    pub fn bitrates(&self) -> (u32, u32) {
        (
            self.dbc.bitrate().unwrap_or(1_000_000),
            self.dbc.data_bitrate().unwrap_or(4_000_000),
        )
    }

    fn binding(&self, kind: MessageKind) -> Result<&Binding, ProtocolError> {
        self.bindings[kind.index()]
            .as_ref()
            .ok_or_else(|| ProtocolError::NotInDbc {
                message: kind.dbc_name(),
                source_name: self.dbc.source_name().to_string(),
            })
    }

    /// The messages of a bus profile and their periods, in id order, as the DBC's
    /// `HilProfiles` attribute declares them.
    pub fn profile(&self, profile: BusProfile) -> Result<Vec<ProfileEntry>, ProtocolError> {
        let mut out = Vec::new();
        for kind in self.kinds() {
            let def = self.message(kind)?;
            let listed = self
                .dbc
                .message_attribute(def, "HilProfiles")
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default();
            if !listed
                .split(|c: char| c == ',' || c.is_whitespace())
                .any(|t| t == profile.dbc_name())
            {
                continue;
            }
            let period = def.cycle_time().ok_or_else(|| ProtocolError::Binding {
                source_name: self.dbc.source_name().to_string(),
                message: def.name().to_string(),
                why: format!(
                    "in bus profile {} but has no GenMsgCycleTime",
                    profile.dbc_name()
                ),
            })?;
            out.push(ProfileEntry {
                kind,
                name: kind.dbc_name(),
                id: def.id(),
                size: def.size(),
                is_fd: def.is_fd(),
                brs: def.brs(),
                period,
            });
        }
        out.sort_by_key(|e| id_word(e.id));
        Ok(out)
    }

    /// Frames of a profile with [`BenchMessage::sample`] content, each with its
    /// period: representative traffic for a bus-load measurement.
    pub fn profile_frames(
        &self,
        profile: BusProfile,
    ) -> Result<Vec<(CanAnyFrame, Duration)>, ProtocolError> {
        self.profile(profile)?
            .into_iter()
            .map(|e| {
                self.encode(&BenchMessage::sample(e.kind), 0)
                    .map(|f| (f.frame, e.period))
            })
            .collect()
    }

    /// Encodes a message with the given alive counter (low 4 bits), setting the CRC.
    pub fn encode(&self, message: &BenchMessage, alive: u8) -> Result<EncodedFrame, ProtocolError> {
        let kind = message.kind();
        let b = self.binding(kind)?;
        let def = &self.dbc.messages()[b.message];
        let mut payload = vec![0u8; def.size()];
        let mut clamped = Vec::new();
        for (&index, value) in b.fields.iter().zip(message.field_values()) {
            if let Some(c) = def.encode_signal(index, value, &mut payload)? {
                clamped.push(c);
            }
        }
        let alive = alive % ALIVE_MODULUS;
        def.encode_signal(b.alive, f64::from(alive), &mut payload)?;
        let crc = crc8(def.id(), &payload);
        def.encode_signal(b.crc, f64::from(crc), &mut payload)?;
        let frame = build_frame(def, &payload)?;
        Ok(EncodedFrame {
            frame,
            kind,
            alive,
            clamped,
        })
    }

    /// Encodes `Sync`.
    pub fn encode_sync(&self, m: &SyncMsg, alive: u8) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::Sync(*m), alive)
    }

    /// Encodes `EStop_Req`.
    pub fn encode_estop(&self, m: &EStopMsg, alive: u8) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::EStop(*m), alive)
    }

    /// Encodes `Valve_Cmd`.
    pub fn encode_valve_cmd(
        &self,
        m: &ValveCmdMsg,
        alive: u8,
    ) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::ValveCmd(*m), alive)
    }

    /// Encodes `<Cyl>_Motion`.
    pub fn encode_motion(
        &self,
        cylinder: Cylinder,
        m: &MotionMsg,
        alive: u8,
    ) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::Motion(cylinder, *m), alive)
    }

    /// Encodes `<Cyl>_Pressure`.
    pub fn encode_pressure(
        &self,
        cylinder: Cylinder,
        m: &PressureMsg,
        alive: u8,
    ) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::Pressure(cylinder, *m), alive)
    }

    /// Encodes a reference as the two classical frames `<Cyl>_Ref` and `<Cyl>_RefDyn`,
    /// both with the same alive counter so that a receiver can pair them
    /// ([`ReferenceAssembler`]).
    pub fn encode_reference(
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

    /// Encodes the three references as one CAN FD `Ref_All` frame.
    pub fn encode_reference_all(
        &self,
        m: &[ReferenceMsg; 3],
        alive: u8,
    ) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::RefAll(*m), alive)
    }

    /// Encodes `Plant_Status`.
    pub fn encode_plant_status(
        &self,
        m: &PlantStatusMsg,
        alive: u8,
    ) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::PlantStatus(*m), alive)
    }

    /// Encodes `Ctrl_Heartbeat`.
    pub fn encode_heartbeat(
        &self,
        m: &HeartbeatMsg,
        alive: u8,
    ) -> Result<EncodedFrame, ProtocolError> {
        self.encode(&BenchMessage::Heartbeat(*m), alive)
    }

    /// Checks and decodes a received frame: a known id, a data frame, the DBC's frame
    /// format (classical or FD) and length, the CRC, then every value inside its DBC
    /// range. The first check that fails is the error.
    pub fn decode(&self, frame: &CanAnyFrame) -> Result<DecodedFrame, ProtocolError> {
        let id = frame.id();
        let (data, is_fd) = match frame {
            CanAnyFrame::Normal(f) => (f.data(), false),
            CanAnyFrame::Fd(f) => (f.data(), true),
            CanAnyFrame::Remote(_) => {
                return Err(ProtocolError::NotDataFrame {
                    id: format_id(id),
                    what: "remote",
                });
            }
            CanAnyFrame::Error(_) => {
                return Err(ProtocolError::NotDataFrame {
                    id: format_id(id),
                    what: "error",
                });
            }
        };
        let kind = self
            .kind_of(id)
            .ok_or_else(|| ProtocolError::UnknownId { id: format_id(id) })?;
        let b = self.binding(kind)?;
        let def = &self.dbc.messages()[b.message];
        if def.is_fd() != is_fd {
            let name = |fd: bool| if fd { "CAN FD" } else { "classical CAN" };
            return Err(ProtocolError::WrongFormat {
                message: def.name().to_string(),
                expected: name(def.is_fd()),
                actual: name(is_fd),
            });
        }
        if data.len() != def.size() {
            return Err(ProtocolError::WrongLength {
                message: def.name().to_string(),
                expected: def.size(),
                actual: data.len(),
            });
        }
        let expected = crc8(id, data);
        let actual = def.decode_signal(b.crc, data)? as u8;
        if expected != actual {
            return Err(ProtocolError::CrcMismatch {
                message: def.name().to_string(),
                expected,
                actual,
            });
        }
        let alive = def.decode_signal(b.alive, data)? as u8;
        let mut values = Vec::with_capacity(b.fields.len());
        for &index in &b.fields {
            let value = def.decode_signal(index, data)?;
            let s = &def.signals()[index];
            if !s.in_range(value) {
                return Err(ProtocolError::OutOfRange {
                    message: def.name().to_string(),
                    signal: s.name().to_string(),
                    value,
                    min: s.min(),
                    max: s.max(),
                });
            }
            values.push(value);
        }
        let message = typed(kind, def, b, &values)?;
        Ok(DecodedFrame { message, alive })
    }
}

fn id_word(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw() | 0x8000_0000,
    }
}

fn build_frame(def: &MessageDef, payload: &[u8]) -> Result<CanAnyFrame, ProtocolError> {
    let err = |why: &str| ProtocolError::Frame {
        message: def.name().to_string(),
        why: why.to_string(),
    };
    if def.is_fd() {
        let mut f = CanFdFrame::new(def.id(), payload)
            .ok_or_else(|| err("CAN FD payload over 64 bytes"))?;
        f.set_brs(def.brs());
        Ok(CanAnyFrame::Fd(f))
    } else {
        CanDataFrame::new(def.id(), payload)
            .map(CanAnyFrame::Normal)
            .ok_or_else(|| err("classical payload over 8 bytes"))
    }
}

fn bind(
    dbc: &Dbc,
    def: &MessageDef,
    index: usize,
    kind: MessageKind,
) -> Result<Binding, ProtocolError> {
    let fail = |why: String| ProtocolError::Binding {
        source_name: dbc.source_name().to_string(),
        message: def.name().to_string(),
        why,
    };
    let find = |name: &str| {
        def.signal_index(name).map_err(|_| {
            fail(format!(
                "has no signal {name}, which the bench protocol needs"
            ))
        })
    };
    let crc = find(&kind.crc_signal())?;
    let alive = find(&kind.alive_signal())?;
    let is_counter = |i: usize, bits: u32| {
        let s = &def.signals()[i];
        s.size() == bits
            && s.value_kind() == (ValueKind::Integer { signed: false })
            && s.factor() == 1.0
            && s.offset() == 0.0
    };
    let s = &def.signals()[crc];
    if !(is_counter(crc, 8) && s.start_bit() == 0 && s.byte_order() == crate::dbc::ByteOrder::Intel)
    {
        return Err(fail(format!(
            "{} must be byte 0 (0|8@1+ (1,0)): the CRC covers every byte but byte 0",
            s.name()
        )));
    }
    if !is_counter(alive, 4) {
        return Err(fail(format!(
            "{} must be a 4-bit unsigned counter (|4@.+ (1,0))",
            def.signals()[alive].name()
        )));
    }
    let fields = kind
        .field_names()
        .iter()
        .map(|n| find(n))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Binding {
        kind,
        message: index,
        crc,
        alive,
        fields,
    })
}

/// Builds the typed message from decoded, range-checked values.
fn typed(
    kind: MessageKind,
    def: &MessageDef,
    b: &Binding,
    v: &[f64],
) -> Result<BenchMessage, ProtocolError> {
    debug_assert_eq!(b.kind, kind);
    let flag = |i: usize| v[i] != 0.0;
    let int = |i: usize| v[i].round() as i64;
    let table = |i: usize| ProtocolError::InvalidEnum {
        message: def.name().to_string(),
        signal: def.signals()[b.fields[i]].name().to_string(),
        value: int(i),
    };
    Ok(match kind {
        MessageKind::Sync => BenchMessage::Sync(SyncMsg {
            tick: u32::try_from(int(0)).map_err(|_| table(0))?,
            period: v[1],
        }),
        MessageKind::EStopReq => BenchMessage::EStop(EStopMsg {
            source: EStopSource::from_raw(int(0)).ok_or_else(|| table(0))?,
            reason: EStopReason::from_raw(int(1)).ok_or_else(|| table(1))?,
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
            mode: PlantMode::from_raw(int(0)).ok_or_else(|| table(0))?,
            faults: PlantFaults::from_array(std::array::from_fn(|i| flag(1 + i))),
            safe_state: flag(9),
            estop: flag(10),
        }),
        MessageKind::Heartbeat => BenchMessage::Heartbeat(HeartbeatMsg {
            state: CtrlState::from_raw(int(0)).ok_or_else(|| table(0))?,
            counter: u16::try_from(int(1)).map_err(|_| table(1))?,
        }),
    })
}

/// A sender's alive counters: one per message, +1 modulo 16 per frame.
#[derive(Debug)]
pub struct Encoder<'p> {
    protocol: &'p Protocol,
    counters: [u8; MessageKind::COUNT],
}

impl<'p> Encoder<'p> {
    /// An encoder whose counters all start at 0.
    pub fn new(protocol: &'p Protocol) -> Self {
        Encoder {
            protocol,
            counters: [0; MessageKind::COUNT],
        }
    }

    /// The protocol.
    pub fn protocol(&self) -> &'p Protocol {
        self.protocol
    }

    /// The counter the next frame of this message will carry.
    pub fn next_alive(&self, kind: MessageKind) -> u8 {
        self.counters[kind.index()]
    }

    fn advance(&mut self, kind: MessageKind) -> u8 {
        let c = &mut self.counters[kind.index()];
        let now = *c;
        *c = (now + 1) % ALIVE_MODULUS;
        now
    }

    /// Encodes a message with its next alive counter.
    pub fn encode(&mut self, message: &BenchMessage) -> Result<EncodedFrame, ProtocolError> {
        let kind = message.kind();
        let alive = self.next_alive(kind);
        let frame = self.protocol.encode(message, alive)?;
        self.advance(kind);
        Ok(frame)
    }

    /// Encodes a reference as `<Cyl>_Ref` and `<Cyl>_RefDyn` with one shared counter.
    pub fn encode_reference(
        &mut self,
        cylinder: Cylinder,
        m: &ReferenceMsg,
    ) -> Result<[EncodedFrame; 2], ProtocolError> {
        let alive = self.next_alive(MessageKind::Ref(cylinder));
        let frames = self.protocol.encode_reference(cylinder, m, alive)?;
        self.advance(MessageKind::Ref(cylinder));
        self.counters[MessageKind::RefDyn(cylinder).index()] =
            self.next_alive(MessageKind::Ref(cylinder));
        Ok(frames)
    }
}

/// A receiver's alive trackers: one per message.
#[derive(Debug, Clone, Default)]
pub struct AliveMonitor {
    trackers: HashMap<MessageKind, AliveTracker>,
}

impl AliveMonitor {
    /// Empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds a decoded frame to its message's tracker.
    pub fn observe(&mut self, frame: &DecodedFrame) -> AliveEvent {
        self.trackers
            .entry(frame.kind())
            .or_default()
            .observe(frame.alive)
    }

    /// The tracker of one message, if any frame of it was seen.
    pub fn tracker(&self, kind: MessageKind) -> Option<&AliveTracker> {
        self.trackers.get(&kind)
    }

    /// Resets one message's tracker (after its timeout).
    pub fn reset(&mut self, kind: MessageKind) {
        if let Some(t) = self.trackers.get_mut(&kind) {
            t.reset();
        }
    }
}

/// Pairs `<Cyl>_Ref` and `<Cyl>_RefDyn` into full references, and takes `Ref_All`.
///
/// The two classical halves of one tick carry the same alive counter; a reference is
/// available only when the halves held for a cylinder agree, so a lost half never
/// yields a position from one tick with an acceleration from another.
#[derive(Debug, Clone, Default)]
pub struct ReferenceAssembler {
    pos_vel: [Option<(u8, RefPosVelMsg)>; 3],
    dyn_: [Option<(u8, RefDynMsg)>; 3],
    full: [Option<ReferenceMsg>; 3],
}

impl ReferenceAssembler {
    /// Empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes a decoded frame; returns true if it completed a reference.
    pub fn update(&mut self, frame: &DecodedFrame) -> bool {
        match frame.message {
            BenchMessage::Ref(c, m) => {
                self.pos_vel[c.index()] = Some((frame.alive, m));
                self.pair(c)
            }
            BenchMessage::RefDyn(c, m) => {
                self.dyn_[c.index()] = Some((frame.alive, m));
                self.pair(c)
            }
            BenchMessage::RefAll(r) => {
                self.full = r.map(Some);
                true
            }
            _ => false,
        }
    }

    fn pair(&mut self, c: Cylinder) -> bool {
        let i = c.index();
        match (self.pos_vel[i], self.dyn_[i]) {
            (Some((a, pv)), Some((b, d))) if a == b => {
                self.full[i] = Some(ReferenceMsg::from_parts(pv, d));
                true
            }
            _ => false,
        }
    }

    /// The latest complete reference of a cylinder.
    pub fn reference(&self, cylinder: Cylinder) -> Option<ReferenceMsg> {
        self.full[cylinder.index()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_dbc_binds() {
        let p = Protocol::parse(BENCH_DBC, BENCH_DBC_NAME).expect("bench.dbc binds");
        assert_eq!(p.kinds().count(), MessageKind::COUNT);
    }

    #[test]
    fn every_kind_has_a_distinct_index_and_name() {
        for (i, k) in MessageKind::ALL.into_iter().enumerate() {
            assert_eq!(k.index(), i);
            assert_eq!(MessageKind::from_dbc_name(k.dbc_name()), Some(k));
        }
    }

    #[test]
    fn encoder_pairs_reference_halves() {
        let p = Protocol::bench();
        let mut enc = Encoder::new(p);
        let r = ReferenceMsg {
            position: 0.1,
            velocity: 0.01,
            acceleration: 0.5,
            jerk: 2.0,
        };
        let mut asm = ReferenceAssembler::new();
        for _ in 0..20 {
            let [a, b] = enc.encode_reference(Cylinder::Bucket, &r).unwrap();
            assert_eq!(a.alive, b.alive);
            assert!(!asm.update(&p.decode(&a.frame).unwrap()));
            assert!(asm.update(&p.decode(&b.frame).unwrap()));
        }
        let got = asm.reference(Cylinder::Bucket).unwrap();
        assert!((got.position - 0.1).abs() < 1e-6 && (got.jerk - 2.0).abs() < 1e-3);
    }
}
