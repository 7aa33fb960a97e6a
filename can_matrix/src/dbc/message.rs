//! One message: id, size, frame format, cycle time, signals, and the generic codec.

use std::time::Duration;

use socketcan::{CanAnyFrame, CanDataFrame, CanFdFrame, EmbeddedFrame, Id};

use super::error::DbcError;
use super::signal::{Clamped, Multiplexing, SignalDef};

/// A message as the DBC defines it.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    pub(crate) name: String,
    pub(crate) id: Id,
    pub(crate) size: usize,
    pub(crate) is_fd: bool,
    pub(crate) brs: bool,
    pub(crate) cycle_time: Option<Duration>,
    pub(crate) send_type: Option<String>,
    pub(crate) transmitters: Vec<String>,
    pub(crate) comment: Option<String>,
    pub(crate) signals: Vec<SignalDef>,
    pub(crate) line: Option<usize>,
}

/// The result of encoding: the payload and the signals that had to be clamped.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    /// The payload, exactly [`MessageDef::size`] bytes.
    pub payload: Vec<u8>,
    /// Every value that was out of range and was clamped (empty when all fitted).
    pub clamped: Vec<Clamped>,
}

/// One decoded signal.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalValue {
    /// Signal name.
    pub name: String,
    /// Raw integer (sign-extended); for float signals the bit pattern.
    pub raw: i128,
    /// Physical value, raw * factor + offset.
    pub value: f64,
    /// Whether the value lies in the DBC range (see [`SignalDef::in_range`]).
    pub in_range: bool,
}

/// The signals of one decoded payload, in DBC order.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// Message name.
    pub message: String,
    /// Every signal of the message.
    pub signals: Vec<SignalValue>,
}

impl Decoded {
    /// The physical value of the named signal.
    pub fn get(&self, signal: &str) -> Option<f64> {
        self.signals
            .iter()
            .find(|s| s.name == signal)
            .map(|s| s.value)
    }
}

impl MessageDef {
    /// Message name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// CAN id (standard or extended).
    pub fn id(&self) -> Id {
        self.id
    }
    /// The id as a SocketCAN id word: 11 or 29 bits, `CAN_EFF_FLAG` set if extended.
    pub fn id_word(&self) -> u32 {
        id_word(self.id)
    }
    /// Payload size in bytes.
    pub fn size(&self) -> usize {
        self.size
    }
    /// Sent as a CAN FD frame (`VFrameFormat` is `StandardCAN_FD` or `ExtendedCAN_FD`).
    pub fn is_fd(&self) -> bool {
        self.is_fd
    }
    /// CAN FD with bit-rate switching (`CANFD_BRS`, default on). False for classical.
    pub fn brs(&self) -> bool {
        self.is_fd && self.brs
    }
    /// `GenMsgCycleTime`, if the DBC gives one (0 means none).
    pub fn cycle_time(&self) -> Option<Duration> {
        self.cycle_time
    }
    /// `GenMsgSendType`, resolved to its enumeration name.
    pub fn send_type(&self) -> Option<&str> {
        self.send_type.as_deref()
    }
    /// Transmitting nodes (the `BO_` transmitter and any `BO_TX_BU_` ones).
    pub fn transmitters(&self) -> &[String] {
        &self.transmitters
    }
    /// The `CM_ BO_` comment.
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }
    /// Signals in DBC order.
    pub fn signals(&self) -> &[SignalDef] {
        &self.signals
    }
    /// Line of the `BO_` statement, when known.
    pub fn line(&self) -> Option<usize> {
        self.line
    }

    /// A frame of this message with `payload` (of [`size`](Self::size) bytes): CAN FD
    /// with the DBC's bit-rate switching when the message is FD, classical otherwise.
    pub fn frame(&self, payload: &[u8]) -> Result<CanAnyFrame, DbcError> {
        self.check_len(payload.len())?;
        let frame = if self.is_fd {
            CanFdFrame::new(self.id, payload).map(|mut f| {
                f.set_brs(self.brs());
                CanAnyFrame::Fd(f)
            })
        } else {
            CanDataFrame::new(self.id, payload).map(CanAnyFrame::Normal)
        };
        // The DBC check refused sizes no frame can carry.
        frame.ok_or_else(|| self.length_error(payload.len()))
    }

    /// The signal of that name.
    pub fn signal(&self, name: &str) -> Result<&SignalDef, DbcError> {
        self.signal_index(name).map(|i| &self.signals[i])
    }

    /// Index of the signal of that name in [`signals`](Self::signals).
    pub fn signal_index(&self, name: &str) -> Result<usize, DbcError> {
        self.signals
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| DbcError::UnknownSignal {
                message: self.name.clone(),
                signal: name.to_string(),
                known: self
                    .signals
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Whether the message has a multiplexor (and signals it selects).
    pub fn is_multiplexed(&self) -> bool {
        self.multiplexor().is_some()
    }

    /// The multiplexor signal's index, if the message is multiplexed.
    fn multiplexor(&self) -> Option<usize> {
        self.signals
            .iter()
            .position(|s| s.multiplexing == Multiplexing::Multiplexor)
    }

    /// The multiplexor value a payload carries (its raw integer), if multiplexed.
    pub fn multiplexor_value(&self, payload: &[u8]) -> Result<Option<u64>, DbcError> {
        let Some(m) = self.multiplexor() else {
            return Ok(None);
        };
        self.check_len(payload.len())?;
        let signal = &self.signals[m];
        let bits = signal
            .extract_bits(payload)
            .ok_or_else(|| self.length_error(payload.len()))?;
        // A multiplexor is an unsigned integer in practice; a negative raw is no value.
        Ok(u64::try_from(signal.bits_to_raw(bits)).ok())
    }

    /// Encodes physical values into a payload of [`size`](Self::size) bytes.
    ///
    /// Signals not named are encoded as raw 0. Values outside the DBC range (or the raw
    /// range, if narrower) are clamped to the limit and reported in
    /// [`Encoded::clamped`]; they are never wrapped. NaN, an unknown signal name or a
    /// name given twice is an error.
    ///
    /// Multiplexed messages: the multiplexed signals named must all belong to one
    /// multiplexor value; the multiplexor is set to it when not named (and must agree
    /// when it is).
    pub fn encode(&self, values: &[(&str, f64)]) -> Result<Encoded, DbcError> {
        let mut payload = vec![0u8; self.size];
        let mut clamped = Vec::new();
        let mut seen = vec![false; self.signals.len()];
        // (signal, value) of the first multiplexed signal named, to check the others.
        let mut mux: Option<(&str, u64)> = None;
        for &(name, value) in values {
            let index = self.signal_index(name)?;
            if std::mem::replace(&mut seen[index], true) {
                return Err(DbcError::DuplicateValue {
                    message: self.name.clone(),
                    signal: name.to_string(),
                });
            }
            if let Multiplexing::Multiplexed(v) = self.signals[index].multiplexing {
                match mux {
                    Some((first, m)) if m != v => {
                        return Err(self.mux_mismatch(first, m, v));
                    }
                    _ => mux = Some((name, v)),
                }
            }
            if let Some(c) = self.encode_signal(index, value, &mut payload)? {
                clamped.push(c);
            }
        }
        if let (Some((signal, v)), Some(m)) = (mux, self.multiplexor()) {
            if seen[m] {
                let given = self.multiplexor_value(&payload)?.unwrap_or(u64::MAX);
                if given != v {
                    return Err(self.mux_mismatch(signal, v, given));
                }
            } else {
                let bits = self.signals[m].raw_to_bits(i128::from(v));
                self.signals[m]
                    .insert_bits(&mut payload, bits)
                    .ok_or_else(|| self.length_error(payload.len()))?;
            }
        }
        Ok(Encoded { payload, clamped })
    }

    fn mux_mismatch(&self, signal: &str, expected: u64, actual: u64) -> DbcError {
        DbcError::MultiplexMismatch {
            message: self.name.clone(),
            signal: signal.to_string(),
            multiplexor: self
                .multiplexor()
                .map_or(String::new(), |m| self.signals[m].name.clone()),
            expected,
            actual,
        }
    }

    /// Encodes one signal, by index, into an existing payload; returns the clamp
    /// report if the value had to be clamped. (A multiplexed signal's multiplexor is the
    /// caller's to set: see [`encode`](Self::encode).)
    pub fn encode_signal(
        &self,
        index: usize,
        value: f64,
        payload: &mut [u8],
    ) -> Result<Option<Clamped>, DbcError> {
        let signal = self.signal_at(index)?;
        self.check_len(payload.len())?;
        let (bits, clamped) = signal.physical_to_bits(&self.name, value)?;
        signal
            .insert_bits(payload, bits)
            .ok_or_else(|| self.length_error(payload.len()))?;
        Ok(clamped)
    }

    /// Decodes every signal of a payload present in it: the plain signals, the
    /// multiplexor, and the multiplexed signals its value selects. The payload must be
    /// exactly [`size`](Self::size) bytes. Out-of-range values are decoded and flagged
    /// ([`SignalValue::in_range`]), not rejected: a log decoder wants to see them.
    pub fn decode(&self, payload: &[u8]) -> Result<Decoded, DbcError> {
        self.check_len(payload.len())?;
        let mux = self.multiplexor_value(payload)?;
        let mut signals = Vec::with_capacity(self.signals.len());
        for signal in &self.signals {
            if let Multiplexing::Multiplexed(v) = signal.multiplexing
                && mux != Some(v)
            {
                continue;
            }
            let bits = signal
                .extract_bits(payload)
                .ok_or_else(|| self.length_error(payload.len()))?;
            let value = signal.bits_to_physical(bits);
            let raw = match signal.kind {
                super::signal::ValueKind::Integer { .. } => signal.bits_to_raw(bits),
                _ => i128::from(bits),
            };
            signals.push(SignalValue {
                name: signal.name.clone(),
                raw,
                value,
                in_range: signal.in_range(value),
            });
        }
        Ok(Decoded {
            message: self.name.clone(),
            signals,
        })
    }

    /// Decodes one signal, by index, from a payload of the right length; a multiplexed
    /// signal the payload's multiplexor does not select is [`DbcError::NotInPayload`].
    pub fn decode_signal(&self, index: usize, payload: &[u8]) -> Result<f64, DbcError> {
        let signal = self.signal_at(index)?;
        self.check_len(payload.len())?;
        if let Multiplexing::Multiplexed(v) = signal.multiplexing {
            let mux = self.multiplexor_value(payload)?;
            if mux != Some(v) {
                return Err(DbcError::NotInPayload {
                    message: self.name.clone(),
                    signal: signal.name.clone(),
                    multiplexor: self
                        .multiplexor()
                        .map_or(String::new(), |m| self.signals[m].name.clone()),
                    actual: mux.unwrap_or(u64::MAX),
                });
            }
        }
        let bits = signal
            .extract_bits(payload)
            .ok_or_else(|| self.length_error(payload.len()))?;
        Ok(signal.bits_to_physical(bits))
    }

    fn signal_at(&self, index: usize) -> Result<&SignalDef, DbcError> {
        self.signals
            .get(index)
            .ok_or_else(|| DbcError::UnknownSignal {
                message: self.name.clone(),
                signal: format!("#{index}"),
                known: format!("{} signals", self.signals.len()),
            })
    }

    fn check_len(&self, len: usize) -> Result<(), DbcError> {
        if len == self.size {
            Ok(())
        } else {
            Err(self.length_error(len))
        }
    }

    fn length_error(&self, len: usize) -> DbcError {
        DbcError::PayloadLength {
            message: self.name.clone(),
            expected: self.size,
            actual: len,
        }
    }
}

/// SocketCAN id word of an id: `CAN_EFF_FLAG` (bit 31) set for extended ids.
pub(crate) fn id_word(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw() | 0x8000_0000,
    }
}

/// An id as candump writes it: 3 hex digits for standard, 8 for extended.
pub fn format_id(id: Id) -> String {
    match id {
        Id::Standard(s) => format!("{:03X}", s.as_raw()),
        Id::Extended(e) => format!("{:08X}", e.as_raw()),
    }
}
