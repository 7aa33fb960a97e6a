//! The codec: the DBC bound to the typed bench messages.
//!
//! Binding happens once, when the DBC is loaded: each bench message is looked up by
//! name and each of its fields by signal name ([`MessageKind::field_names`]), and the
//! E2E layout is checked, so a DBC the typed layer cannot serve is refused with the
//! name at load, and encoding or decoding a frame never searches for a signal. A
//! [`Protocol`] holds no per-frame state, so one (`&'static`) serves every sender and
//! receiver of a process; what a sender or receiver remembers lives in `session.rs`.

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;
use std::time::Duration;

use socketcan::{CanAnyFrame, EmbeddedFrame, Id};

use super::e2e::{ALIVE_MODULUS, crc8};
use super::error::ProtocolError;
use super::kind::MessageKind;
use super::message::{BenchMessage, DecodedFrame, EncodeMessage, EncodedFrame};
use super::profile::{self, BusProfile, ProfileEntry};
use super::types::{
    Cylinder, EStopMsg, HeartbeatMsg, MotionMsg, PlantStatusMsg, PressureMsg, ReferenceMsg,
    SyncMsg, ValveCmdMsg,
};
use crate::dbc::{ByteOrder, Dbc, MessageDef, ValueKind, format_id, id_word};

/// The bench DBC, compiled in from `fixtures/bench.dbc`.
pub const BENCH_DBC: &str = include_str!("../../../fixtures/bench.dbc");

/// The source name errors give the compiled-in DBC.
pub const BENCH_DBC_NAME: &str = "fixtures/bench.dbc";

/// One bench message bound to the DBC: indices into the DBC's message list and that
/// message's signals, found by name once at load so that a frame is coded by index.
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
    /// loads it (`protocol::codec::tests::bench_dbc_binds`); a broken file fails that
    /// test, not a user's run.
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

    /// The bound messages with their DBC definitions, in [`MessageKind::ALL`] order.
    fn bound(&self) -> impl Iterator<Item = (MessageKind, &MessageDef)> + '_ {
        self.bindings
            .iter()
            .flatten()
            .map(|b| (b.kind, &self.dbc.messages()[b.message]))
    }

    /// The messages of a bus profile and their periods, in id order, as the DBC's
    /// `HilProfiles` attribute declares them.
    pub fn profile(&self, profile: BusProfile) -> Result<Vec<ProfileEntry>, ProtocolError> {
        profile::entries(&self.dbc, self.bound(), profile)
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
    /// ([`ReferenceAssembler`](super::ReferenceAssembler)).
    pub fn encode_reference(
        &self,
        cylinder: Cylinder,
        m: &ReferenceMsg,
        alive: u8,
    ) -> Result<[EncodedFrame; 2], ProtocolError> {
        EncodeMessage::encode_reference(self, cylinder, m, alive)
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
        let message = BenchMessage::from_field_values(kind, &values).map_err(|i| {
            ProtocolError::InvalidEnum {
                message: def.name().to_string(),
                signal: def.signals()[b.fields[i]].name().to_string(),
                value: values[i].round() as i64,
            }
        })?;
        Ok(DecodedFrame { message, alive })
    }
}

impl EncodeMessage for Protocol {
    fn encode(&self, message: &BenchMessage, alive: u8) -> Result<EncodedFrame, ProtocolError> {
        Protocol::encode(self, message, alive)
    }
}

fn build_frame(def: &MessageDef, payload: &[u8]) -> Result<CanAnyFrame, ProtocolError> {
    def.frame(payload).map_err(|e| ProtocolError::Frame {
        message: def.name().to_string(),
        why: e.to_string(),
    })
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
    if !(is_counter(crc, 8) && s.start_bit() == 0 && s.byte_order() == ByteOrder::Intel) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_dbc_binds() {
        let p = Protocol::parse(BENCH_DBC, BENCH_DBC_NAME).expect("bench.dbc binds");
        assert_eq!(p.kinds().count(), MessageKind::COUNT);
    }
}
