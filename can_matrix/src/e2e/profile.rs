//! The profiles: which signals of a message hold its counter and CRC, what the CRC is
//! computed over, and the AUTOSAR layouts.
//!
//! A profile is named in a binding ([`ProfileSpec`], TOML tagged by `profile`) and
//! resolved against the message's DBC definition ([`Protection::resolve`]), which checks
//! once that the signals exist and that the layout is one the profile can have (the
//! AUTOSAR profiles fix where the CRC and the counter sit). At run time a sender calls
//! [`Protection::protect`] on each payload it has encoded and a receiver
//! [`Protection::check`] on each it receives.
//!
//! | profile | counter | CRC over | CRC |
//! |---|---|---|---|
//! | `none` | — | — | — |
//! | `counter` | any signal, modulo 2^bits (or `modulus`) | — | — |
//! | `crc` | optional, as `counter` | the data id (if any, little endian), then every payload byte the CRC signal does not touch | any catalogue algorithm whose width fits the signal |
//! | `hil` | `<Message>_Alive`, 4 bits | the CAN id folded to 16 bits (little endian), then every byte but the CRC's | CRC-8/SAE-J1850 in `<Message>_CRC` (the project's bench scheme) |
//! | `autosar_p1` | 4 bits on a nibble, 0..=14 | data id per mode (both, alt, low, nibble), then every byte but the CRC's | CRC-8/SAE-J1850's polynomial with start 0 and no final XOR (CRC-8/GSM-A), 8 bits on a byte |
//! | `autosar_p2` | low nibble of byte 1, 0..=15 | bytes 1.., then `data_id_list[counter]` | CRC-8/AUTOSAR (0x2F) in byte 0 |
//!
//! The AUTOSAR rows follow the E2E library specification's profiles 1 and 2 as CAN
//! nodes use them (AUTOSAR_SWS_E2ELibrary); `can_matrix/tests/it/e2e.rs` checks them
//! against an independent implementation (the `autosar-e2e` Python package).

use serde::{Deserialize, Serialize};
use socketcan::Id;

use super::catalogue::CrcAlgorithm;
use crate::dbc::{MessageDef, SignalDef};

/// A message's end-to-end protection, as a binding names it.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(tag = "profile", rename_all = "snake_case", deny_unknown_fields)]
pub enum ProfileSpec {
    /// No protection.
    #[default]
    None,
    /// A rolling counter only.
    Counter {
        /// The counter signal.
        counter: String,
        /// The modulus it counts in (default 2^bits of the signal).
        #[serde(default)]
        modulus: Option<u64>,
    },
    /// A CRC from the catalogue, with an optional counter and data id.
    Crc {
        /// The CRC signal.
        crc: String,
        /// The algorithm's catalogue name (`CRC-8/SAE-J1850`, `CRC-16/IBM-3740`, ...).
        algorithm: String,
        /// The counter signal, if any.
        #[serde(default)]
        counter: Option<String>,
        /// The counter's modulus (default 2^bits of the signal).
        #[serde(default)]
        modulus: Option<u64>,
        /// The data id the CRC starts with: a number, `"can_id"` (the CAN id folded to
        /// 16 bits), or none.
        #[serde(default)]
        data_id: Option<DataId>,
        /// Bytes of a numeric data id fed to the CRC, little endian (1, 2 or 4; default 2).
        #[serde(default)]
        data_id_bytes: Option<u8>,
    },
    /// The project's bench scheme: CRC-8/SAE-J1850 in `<Message>_CRC` over the folded
    /// CAN id and every other byte, a 4-bit counter in `<Message>_Alive`.
    Hil,
    /// AUTOSAR E2E profile 1.
    AutosarP1 {
        /// The CRC signal (8 bits on a byte boundary).
        crc: String,
        /// The counter signal (4 bits on a nibble).
        counter: String,
        /// The 16-bit data id.
        data_id: u16,
        /// How the data id enters the CRC.
        #[serde(default)]
        data_id_mode: P1Mode,
        /// Data id mode `nibble`: the signal (4 bits) that carries the data id's high
        /// byte's low nibble.
        #[serde(default)]
        data_id_nibble: Option<String>,
    },
    /// AUTOSAR E2E profile 2.
    AutosarP2 {
        /// The CRC signal (byte 0).
        crc: String,
        /// The counter signal (low nibble of byte 1).
        counter: String,
        /// The 16 data ids, one per counter value.
        data_id_list: Vec<u8>,
    },
}

/// A data id: a number, or derived from the message's CAN id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum DataId {
    /// This value.
    Value(u32),
    /// `"can_id"`: the CAN id folded to 16 bits ([`can_id_data_id`]).
    Derived(DerivedDataId),
}

/// A data id derived from the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DerivedDataId {
    /// The CAN id folded to 16 bits.
    CanId,
}

/// How AUTOSAR profile 1 puts its 16-bit data id into the CRC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum P1Mode {
    /// Low byte, then high byte.
    #[default]
    Both,
    /// The low byte when the counter is even, the high byte when odd.
    Alt,
    /// The low byte only.
    Low,
    /// The low byte, then a zero byte; the high byte's low nibble is sent in the payload.
    Nibble,
}

/// The 16 bits of a CAN id a CRC starts with: the 11-bit id itself, or a 29-bit id
/// folded (`(id ^ (id >> 16)) & 0xFFFF`), so that a payload that turns up under
/// another id fails its check.
pub fn can_id_data_id(id: Id) -> u16 {
    match id {
        Id::Standard(s) => s.as_raw(),
        Id::Extended(e) => {
            let raw = e.as_raw();
            ((raw ^ (raw >> 16)) & 0xFFFF) as u16
        }
    }
}

/// A profile that cannot apply to a message, and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("message {message}: end-to-end profile {profile}: {what}")]
pub struct E2eError {
    /// The message.
    pub message: String,
    /// The profile's name.
    pub profile: &'static str,
    /// What does not fit.
    pub what: String,
}

/// What a receiver's check found in one payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Checked {
    /// The counter value, if the profile has a counter.
    pub counter: Option<u64>,
    /// Whether the CRC matched, if the profile has a CRC (a counter outside its range,
    /// e.g. 15 under profile 1, or a wrong data id nibble, counts as a mismatch).
    pub crc_ok: Option<bool>,
}

#[derive(Debug, Clone)]
struct Slot {
    signal: SignalDef,
    modulus: u64,
}

#[derive(Debug, Clone)]
enum Scheme {
    None,
    Generic {
        algorithm: CrcAlgorithm,
        data_id: Vec<u8>,
    },
    P1 {
        data_id: u16,
        mode: P1Mode,
        nibble: Option<Box<SignalDef>>,
    },
    P2 {
        list: Box<[u8; 16]>,
    },
}

/// A profile resolved against one message: the signals, the bytes the CRC covers.
#[derive(Debug, Clone)]
pub struct Protection {
    profile: &'static str,
    counter: Option<Slot>,
    crc: Option<SignalDef>,
    /// The payload bytes the CRC covers, in order.
    covered: Vec<usize>,
    scheme: Scheme,
}

// Statics, not consts: the engines' tables exist once (see catalogue.rs).
static P1_CRC_ENGINE: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_GSM_A);
static P2_CRC_ENGINE: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_AUTOSAR);
static HIL_CRC_ENGINE: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);
const P1_CRC: CrcAlgorithm = CrcAlgorithm::W8(&P1_CRC_ENGINE);
const P2_CRC: CrcAlgorithm = CrcAlgorithm::W8(&P2_CRC_ENGINE);
const HIL_CRC: CrcAlgorithm = CrcAlgorithm::W8(&HIL_CRC_ENGINE);

impl ProfileSpec {
    /// The profile's name in bindings.
    pub fn name(&self) -> &'static str {
        match self {
            ProfileSpec::None => "none",
            ProfileSpec::Counter { .. } => "counter",
            ProfileSpec::Crc { .. } => "crc",
            ProfileSpec::Hil => "hil",
            ProfileSpec::AutosarP1 { .. } => "autosar_p1",
            ProfileSpec::AutosarP2 { .. } => "autosar_p2",
        }
    }
}

impl Protection {
    /// Resolves `spec` against `msg`: its signals found and their layout checked.
    pub fn resolve(spec: &ProfileSpec, msg: &MessageDef) -> Result<Protection, E2eError> {
        let profile = spec.name();
        let err = |what: String| E2eError {
            message: msg.name().to_string(),
            profile,
            what,
        };
        let signal = |name: &str| -> Result<SignalDef, E2eError> {
            msg.signal(name)
                .cloned()
                .map_err(|_| err(format!("the message has no signal {name}")))
        };
        let slot = |name: &str, modulus: Option<u64>| -> Result<Slot, E2eError> {
            let s = signal(name)?;
            let full = 1u64.checked_shl(s.size()).unwrap_or(u64::MAX);
            let modulus = modulus.unwrap_or(full);
            if modulus < 2 || modulus > full {
                return Err(err(format!(
                    "counter {name} of {} bits cannot count modulo {modulus}",
                    s.size()
                )));
            }
            Ok(Slot { signal: s, modulus })
        };
        let (counter, crc, scheme) = match spec {
            ProfileSpec::None => (None, None, Scheme::None),
            ProfileSpec::Counter { counter, modulus } => {
                (Some(slot(counter, *modulus)?), None, Scheme::None)
            }
            ProfileSpec::Crc {
                crc,
                algorithm,
                counter,
                modulus,
                data_id,
                data_id_bytes,
            } => {
                let algo = CrcAlgorithm::by_name(algorithm).ok_or_else(|| {
                    err(format!(
                        "unknown CRC algorithm {algorithm}; known: {}",
                        CrcAlgorithm::names().collect::<Vec<_>>().join(", ")
                    ))
                })?;
                let crc_signal = signal(crc)?;
                if crc_signal.size() < algo.width() {
                    return Err(err(format!(
                        "signal {crc} has {} bits, too few for {algorithm} ({} bits)",
                        crc_signal.size(),
                        algo.width()
                    )));
                }
                let bytes = data_id_bytes.unwrap_or(2);
                if ![1, 2, 4].contains(&bytes) {
                    return Err(err(format!("data_id_bytes must be 1, 2 or 4, got {bytes}")));
                }
                let id = match data_id {
                    None => Vec::new(),
                    Some(DataId::Derived(DerivedDataId::CanId)) => {
                        can_id_data_id(msg.id()).to_le_bytes().to_vec()
                    }
                    Some(DataId::Value(v)) => {
                        if bytes < 4 && u64::from(*v) >> (8 * bytes) != 0 {
                            return Err(err(format!(
                                "data id {v:#X} does not fit in {bytes} bytes"
                            )));
                        }
                        v.to_le_bytes()[..usize::from(bytes)].to_vec()
                    }
                };
                let counter = counter.as_deref().map(|c| slot(c, *modulus)).transpose()?;
                (
                    counter,
                    Some(crc_signal),
                    Scheme::Generic {
                        algorithm: algo,
                        data_id: id,
                    },
                )
            }
            ProfileSpec::Hil => {
                let crc = signal(&format!("{}_CRC", msg.name()))?;
                let counter = slot(&format!("{}_Alive", msg.name()), Some(16))?;
                (
                    Some(counter),
                    Some(crc),
                    Scheme::Generic {
                        algorithm: HIL_CRC,
                        data_id: can_id_data_id(msg.id()).to_le_bytes().to_vec(),
                    },
                )
            }
            ProfileSpec::AutosarP1 {
                crc,
                counter,
                data_id,
                data_id_mode,
                data_id_nibble,
            } => {
                let crc = signal(crc)?;
                byte_aligned(&crc).map_err(|w| err(w.to_string()))?;
                let counter = slot(counter, Some(15))?;
                nibble_aligned(&counter.signal).map_err(|w| err(w.to_string()))?;
                let nibble = match (data_id_mode, data_id_nibble) {
                    (P1Mode::Nibble, Some(n)) => {
                        let n = signal(n)?;
                        nibble_aligned(&n).map_err(|w| err(w.to_string()))?;
                        Some(Box::new(n))
                    }
                    (P1Mode::Nibble, None) => {
                        return Err(err(
                            "data id mode nibble needs data_id_nibble, the signal carrying it"
                                .into(),
                        ));
                    }
                    _ => None,
                };
                (
                    Some(counter),
                    Some(crc),
                    Scheme::P1 {
                        data_id: *data_id,
                        mode: *data_id_mode,
                        nibble,
                    },
                )
            }
            ProfileSpec::AutosarP2 {
                crc,
                counter,
                data_id_list,
            } => {
                let crc = signal(crc)?;
                let counter = slot(counter, Some(16))?;
                if crc.bit_positions() != (0..8).collect::<Vec<u32>>() {
                    return Err(err(format!("CRC signal {} must be byte 0", crc.name())));
                }
                if counter.signal.bit_positions() != (8..12).collect::<Vec<u32>>() {
                    return Err(err(format!(
                        "counter signal {} must be the low nibble of byte 1",
                        counter.signal.name()
                    )));
                }
                let list: [u8; 16] = data_id_list.as_slice().try_into().map_err(|_| {
                    err(format!(
                        "data_id_list must have 16 entries, has {}",
                        data_id_list.len()
                    ))
                })?;
                (
                    Some(counter),
                    Some(crc),
                    Scheme::P2 {
                        list: Box::new(list),
                    },
                )
            }
        };
        let covered = match &crc {
            None => Vec::new(),
            Some(c) => {
                let crc_bytes: Vec<usize> =
                    c.bit_positions().iter().map(|b| *b as usize / 8).collect();
                (0..msg.size()).filter(|b| !crc_bytes.contains(b)).collect()
            }
        };
        Ok(Protection {
            profile,
            counter,
            crc,
            covered,
            scheme,
        })
    }

    /// The profile's name.
    pub fn profile(&self) -> &'static str {
        self.profile
    }

    /// The modulus of the counter, if the profile has one.
    pub fn counter_modulus(&self) -> Option<u64> {
        self.counter.as_ref().map(|c| c.modulus)
    }

    /// Whether the profile has a CRC.
    pub fn has_crc(&self) -> bool {
        self.crc.is_some()
    }

    /// Protects a payload the sender has encoded: writes `counter` (modulo the
    /// modulus) into the counter signal, then the CRC into the CRC signal.
    pub fn protect(&self, payload: &mut [u8], counter: u64) {
        let mut value = None;
        if let Some(c) = &self.counter {
            let v = counter % c.modulus;
            c.signal.insert_bits(payload, v);
            value = Some(v);
        }
        if let Scheme::P1 {
            mode: P1Mode::Nibble,
            nibble: Some(n),
            data_id,
        } = &self.scheme
        {
            n.insert_bits(payload, u64::from(data_id >> 8) & 0xF);
        }
        if let Some(crc) = &self.crc {
            let v = self.crc_of(payload, value.unwrap_or(0));
            crc.insert_bits(payload, v);
        }
    }

    /// Checks a received payload (of the message's size).
    pub fn check(&self, payload: &[u8]) -> Checked {
        let counter = self
            .counter
            .as_ref()
            .and_then(|c| c.signal.extract_bits(payload));
        let crc_ok = self.crc.as_ref().map(|crc| {
            let in_range = match (&self.counter, counter) {
                (Some(c), Some(v)) => v < c.modulus,
                _ => true,
            };
            let nibble_ok = match &self.scheme {
                Scheme::P1 {
                    mode: P1Mode::Nibble,
                    nibble: Some(n),
                    data_id,
                } => n.extract_bits(payload) == Some(u64::from(data_id >> 8) & 0xF),
                _ => true,
            };
            in_range
                && nibble_ok
                && crc.extract_bits(payload) == Some(self.crc_of(payload, counter.unwrap_or(0)))
        });
        Checked { counter, crc_ok }
    }

    /// The CRC of a payload whose counter is `counter`.
    fn crc_of(&self, payload: &[u8], counter: u64) -> u64 {
        // The covered bytes, on the stack: at most a CAN FD payload's 64.
        let mut buf = [0u8; 64];
        let mut n = 0;
        for (d, b) in buf
            .iter_mut()
            .zip(self.covered.iter().filter_map(|&i| payload.get(i)))
        {
            *d = *b;
            n += 1;
        }
        let body = &buf[..n];
        match &self.scheme {
            Scheme::None => 0,
            Scheme::Generic { algorithm, data_id } => algorithm.checksum(&[data_id, body]),
            Scheme::P1 { data_id, mode, .. } => {
                let [lo, hi] = data_id.to_le_bytes();
                let id: Vec<u8> = match mode {
                    P1Mode::Both => vec![lo, hi],
                    P1Mode::Low => vec![lo],
                    P1Mode::Alt if counter.is_multiple_of(2) => vec![lo],
                    P1Mode::Alt => vec![hi],
                    P1Mode::Nibble => vec![lo, 0],
                };
                P1_CRC.checksum(&[&id, body])
            }
            Scheme::P2 { list } => {
                let id = list[(counter % 16) as usize];
                P2_CRC.checksum(&[body, &[id]])
            }
        }
    }
}

/// 8 bits filling one byte (Intel or Motorola: the same bits).
fn byte_aligned(s: &SignalDef) -> Result<(), String> {
    let b = s.bit_positions();
    if b.len() == 8 && b[0].is_multiple_of(8) && b.windows(2).all(|w| w[1] == w[0] + 1) {
        Ok(())
    } else {
        Err(format!(
            "signal {} must be 8 bits filling one byte",
            s.name()
        ))
    }
}

/// 4 bits filling a nibble.
fn nibble_aligned(s: &SignalDef) -> Result<(), String> {
    let b = s.bit_positions();
    if b.len() == 4 && b[0].is_multiple_of(4) && b.windows(2).all(|w| w[1] == w[0] + 1) {
        Ok(())
    } else {
        Err(format!(
            "signal {} must be 4 bits filling a nibble",
            s.name()
        ))
    }
}
