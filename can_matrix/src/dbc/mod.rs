//! DBC files: load, validate, look up, and a generic signal codec.
//!
//! A DBC is the single source of truth of a CAN protocol: ids, signal positions,
//! scaling, ranges. This module parses it with the `can-dbc` crate (its pest grammar)
//! and never writes a bit offset a second time: every position, factor and limit the
//! codec uses comes from the parsed file. On top of what `can-dbc` gives it adds what a
//! user of the file needs and `can-dbc` leaves out:
//!
//! * **errors with lines** — a syntax error carries the grammar's line and column; a
//!   statement that parses but is wrong (a signal past the end of its message, two
//!   signals sharing bits, a standard id over 11 bits, a classical message over
//!   8 bytes, `[min|max]` reversed, a comment or attribute about a signal that does not
//!   exist) is reported with the line of the statement, found by walking the same
//!   grammar again (module `source_map`);
//! * **resolved attributes** — cycle time (`GenMsgCycleTime`), CAN FD and bit-rate
//!   switching (`VFrameFormat`, `CANFD_BRS`, the conventions of Vector tools and
//!   cantools), bus bit rates (`Baudrate`, `BaudrateCANFD`), enumeration attributes
//!   resolved to their names;
//! * **a codec that clamps** — [`MessageDef::encode`] puts physical values into a
//!   payload, clamping anything outside the DBC range (or outside what the bits can
//!   hold) to the limit and reporting it, never wrapping: a wrapped rod position of
//!   -1 µm read as 1.048575 m is how rigs get damaged. [`MessageDef::decode`] reads
//!   every signal back and flags values outside the range. Both byte orders, signed
//!   and unsigned integers and IEEE float signals are handled, and simply multiplexed
//!   messages (one multiplexor `M`, signals `mN`): decoding gives the signals the
//!   payload's multiplexor selects, encoding sets the multiplexor from the signals given.
//!
//! ```
//! use can_matrix::dbc::Dbc;
//! let dbc = Dbc::parse(
//!     "BO_ 291 Demo: 2 Node\n SG_ Speed : 0|16@1- (0.01,0) [-100|100] \"m/s\" Node\n",
//!     "demo.dbc",
//! )?;
//! let msg = dbc.message("Demo")?;
//! let enc = msg.encode(&[("Speed", 250.0)])?; // out of range: clamped to 100
//! assert_eq!(enc.clamped.len(), 1);
//! assert!((msg.decode(&enc.payload)?.get("Speed").unwrap() - 100.0).abs() < 1e-9);
//! # Ok::<(), can_matrix::dbc::DbcError>(())
//! ```

mod error;
mod message;
mod signal;
pub(crate) mod source_map;

use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

use can_dbc::{AttributeDefinition, AttributeValue, AttributeValueType, Comment};
use socketcan::{ExtendedId, Id, StandardId};

pub use error::{DbcError, Location, Position};
pub(crate) use message::id_word;
pub use message::{Decoded, Encoded, MessageDef, SignalValue, format_id};
pub use signal::{ByteOrder, Clamped, Limit, Multiplexing, SignalDef, ValueKind};

use source_map::SourceMap;

/// The valid CAN FD payload lengths.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// An attribute value with enumerations resolved to their names.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    /// `INT` or `HEX`.
    Int(i64),
    /// `FLOAT`.
    Float(f64),
    /// `STRING`, or an `ENUM` resolved to the name of its value.
    Str(String),
}

impl AttrValue {
    /// The value as an integer (floats truncated, strings parsed).
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            AttrValue::Int(i) => Some(*i),
            AttrValue::Float(f) if f.is_finite() => Some(*f as i64),
            AttrValue::Float(_) => None,
            AttrValue::Str(s) => s.trim().parse().ok(),
        }
    }
    /// The value as a string, if it is one.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            AttrValue::Str(s) => Some(s),
            _ => None,
        }
    }
}

/// A parsed and validated DBC.
#[derive(Debug, Clone)]
pub struct Dbc {
    source: String,
    messages: Vec<MessageDef>,
    by_name: HashMap<String, usize>,
    by_id: HashMap<u32, usize>,
    nodes: Vec<String>,
    comment: Option<String>,
    raw: can_dbc::Dbc,
}

impl Dbc {
    /// Reads and parses a DBC file. The file may be UTF-8 or Windows-1252 (what
    /// Vector tools write).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Dbc, DbcError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| DbcError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let name = path.display().to_string();
        match std::str::from_utf8(&bytes) {
            Ok(text) => Dbc::parse(text, &name),
            Err(_) => match can_dbc::decode_cp1252(&bytes) {
                Some(text) => Dbc::parse(&text, &name),
                None => Err(DbcError::Invalid {
                    at: Location {
                        source: name,
                        position: None,
                    },
                    message: "neither UTF-8 nor Windows-1252 text".to_string(),
                }),
            },
        }
    }

    /// Parses DBC text; `source_name` is what errors call it (a file name).
    pub fn parse(text: &str, source_name: &str) -> Result<Dbc, DbcError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let raw = can_dbc::Dbc::try_from(text).map_err(|e| convert_error(e, text, source_name))?;
        let map = source_map::build(text).unwrap_or_default();
        Loader {
            source: source_name,
            raw: &raw,
            map: &map,
        }
        .load()
        .map(|(messages, nodes, comment)| {
            let by_name = messages
                .iter()
                .enumerate()
                .map(|(i, m)| (m.name.clone(), i))
                .collect();
            let by_id = messages
                .iter()
                .enumerate()
                .map(|(i, m)| (m.id_word(), i))
                .collect();
            Dbc {
                source: source_name.to_string(),
                messages,
                by_name,
                by_id,
                nodes,
                comment,
                raw,
            }
        })
    }

    /// The name errors use for this DBC (usually its path).
    pub fn source_name(&self) -> &str {
        &self.source
    }

    /// All messages, in file order.
    pub fn messages(&self) -> &[MessageDef] {
        &self.messages
    }

    /// The message of that name.
    pub fn message(&self, name: &str) -> Result<&MessageDef, DbcError> {
        self.by_name
            .get(name)
            .map(|&i| &self.messages[i])
            .ok_or_else(|| DbcError::UnknownMessage {
                source_name: self.source.clone(),
                name: name.to_string(),
            })
    }

    /// The message with that id.
    pub fn message_by_id(&self, id: Id) -> Result<&MessageDef, DbcError> {
        self.by_id
            .get(&message::id_word(id))
            .map(|&i| &self.messages[i])
            .ok_or_else(|| DbcError::UnknownMessageId {
                source_name: self.source.clone(),
                id: format_id(id),
            })
    }

    /// Index of the message with that id in [`messages`](Self::messages), if any.
    pub fn index_of_id(&self, id: Id) -> Option<usize> {
        self.by_id.get(&message::id_word(id)).copied()
    }

    /// Encodes physical values of the named message (see [`MessageDef::encode`]).
    pub fn encode(&self, message: &str, values: &[(&str, f64)]) -> Result<Encoded, DbcError> {
        self.message(message)?.encode(values)
    }

    /// Decodes a payload of the named message (see [`MessageDef::decode`]).
    pub fn decode(&self, message: &str, payload: &[u8]) -> Result<Decoded, DbcError> {
        self.message(message)?.decode(payload)
    }

    /// Node names (`BU_`).
    pub fn nodes(&self) -> &[String] {
        &self.nodes
    }

    /// The file's own comment (`CM_ "..."`), if any.
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }

    /// A database attribute (`BA_ "name" value;`), or its default.
    pub fn attribute(&self, name: &str) -> Option<AttrValue> {
        let value = self
            .raw
            .attribute_values_database
            .iter()
            .find(|a| a.name == name)
            .map(|a| &a.value)
            .or_else(|| self.raw.attribute_default(name))?;
        Some(resolve(&self.raw, name, value))
    }

    /// A message attribute (`BA_ "name" BO_ id value;`), or its default.
    pub fn message_attribute(&self, message: &MessageDef, name: &str) -> Option<AttrValue> {
        message_attribute(&self.raw, dbc_message_id(message.id), name)
    }

    /// Nominal bit rate from the database attribute `Baudrate`, bit/s.
    pub fn bitrate(&self) -> Option<u32> {
        self.attribute("Baudrate")?
            .as_i64()
            .and_then(|v| u32::try_from(v).ok())
    }

    /// CAN FD data-phase bit rate from the database attribute `BaudrateCANFD`, bit/s.
    pub fn data_bitrate(&self) -> Option<u32> {
        self.attribute("BaudrateCANFD")?
            .as_i64()
            .and_then(|v| u32::try_from(v).ok())
    }

    /// Everything `can-dbc` parsed, for what this type does not expose.
    pub fn raw(&self) -> &can_dbc::Dbc {
        &self.raw
    }
}

/// A pest error carries its position; a conversion error of `can-dbc` does not, so the
/// statement is found by converting statements one at a time.
fn convert_error(e: can_dbc::DbcError, text: &str, source: &str) -> DbcError {
    match e {
        can_dbc::DbcError::Pest(pe) => {
            let (line, column) = match pe.line_col {
                pest::error::LineColLocation::Pos(p) => p,
                pest::error::LineColLocation::Span(p, _) => p,
            };
            let offset = match pe.location {
                pest::error::InputLocation::Pos(p) => p,
                pest::error::InputLocation::Span((p, _)) => p,
            };
            DbcError::Syntax {
                at: Location {
                    source: source.to_string(),
                    position: Some(Position { line, column }),
                },
                message: pe.variant.message().into_owned(),
                line_text: pe.line().trim_end().to_string(),
                note: multiline_string_before(text, offset, line).map(|start| {
                    format!(
                        "the string opened on line {start} runs across lines up to here; \
                         is its closing quote missing?"
                    )
                }),
            }
        }
        other => {
            let located = source_map::locate_conversion_error(text);
            DbcError::Invalid {
                at: Location {
                    source: source.to_string(),
                    position: located.as_ref().map(|(p, _)| *p),
                },
                message: located.map(|(_, m)| m).unwrap_or_else(|| other.to_string()),
            }
        }
    }
}

/// If the last string literal before `offset` started on an earlier line and ended
/// (or is still open) on `error_line`, its first line: DBC strings may span lines, so
/// a missing closing quote shows up as an error further down.
fn multiline_string_before(text: &str, offset: usize, error_line: usize) -> Option<usize> {
    let mut line = 1;
    let mut open: Option<usize> = None;
    let mut last: Option<(usize, usize)> = None;
    let mut prev = ' ';
    for (i, ch) in text.char_indices() {
        if i >= offset {
            break;
        }
        match ch {
            '\n' => line += 1,
            // The grammar's only escape inside a string is \".
            '"' if !(open.is_some() && prev == '\\') => match open.take() {
                Some(start) => last = Some((start, line)),
                None => open = Some(line),
            },
            _ => {}
        }
        prev = ch;
    }
    let (start, end) = match open {
        Some(start) => (start, error_line),
        None => last?,
    };
    (start < end && end == error_line).then_some(start)
}

fn dbc_message_id(id: Id) -> can_dbc::MessageId {
    match id {
        Id::Standard(s) => can_dbc::MessageId::Standard(s.as_raw()),
        Id::Extended(e) => can_dbc::MessageId::Extended(e.as_raw()),
    }
}

fn attribute_type<'a>(raw: &'a can_dbc::Dbc, name: &str) -> Option<&'a AttributeValueType> {
    raw.attribute_definitions.iter().find_map(|d| match d {
        AttributeDefinition::Message(n, t)
        | AttributeDefinition::Node(n, t)
        | AttributeDefinition::Signal(n, t)
        | AttributeDefinition::EnvironmentVariable(n, t)
        | AttributeDefinition::Plain(n, t)
            if n == name =>
        {
            Some(t)
        }
        _ => None,
    })
}

/// Resolves an attribute value through its definition: an `ENUM` value is an index.
fn resolve(raw: &can_dbc::Dbc, name: &str, value: &AttributeValue) -> AttrValue {
    let choices = match attribute_type(raw, name) {
        Some(AttributeValueType::Enum(choices)) => Some(choices),
        _ => None,
    };
    let index = |i: i128| -> Option<AttrValue> {
        let c = choices?;
        usize::try_from(i)
            .ok()
            .and_then(|i| c.get(i))
            .map(|s| AttrValue::Str(s.clone()))
    };
    match value {
        AttributeValue::Uint(u) => {
            index(i128::from(*u)).unwrap_or(AttrValue::Int(i64::try_from(*u).unwrap_or(i64::MAX)))
        }
        AttributeValue::Int(i) => index(i128::from(*i)).unwrap_or(AttrValue::Int(*i)),
        AttributeValue::Double(d) => AttrValue::Float(*d),
        AttributeValue::String(s) => AttrValue::Str(s.clone()),
    }
}

fn message_attribute(raw: &can_dbc::Dbc, id: can_dbc::MessageId, name: &str) -> Option<AttrValue> {
    let value = raw.resolved_message_attribute(id, name)?;
    Some(resolve(raw, name, value))
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

struct Loader<'a> {
    source: &'a str,
    raw: &'a can_dbc::Dbc,
    map: &'a SourceMap,
}

type Loaded = (Vec<MessageDef>, Vec<String>, Option<String>);

impl Loader<'_> {
    fn at(&self, position: Option<Position>) -> Location {
        Location {
            source: self.source.to_string(),
            position,
        }
    }

    fn invalid(&self, position: Option<Position>, message: String) -> DbcError {
        DbcError::Invalid {
            at: self.at(position),
            message,
        }
    }

    fn load(&self) -> Result<Loaded, DbcError> {
        let mut messages = Vec::with_capacity(self.raw.messages.len());
        let mut names: HashMap<&str, Option<Position>> = HashMap::new();
        let mut ids: HashMap<u32, (&str, Option<Position>)> = HashMap::new();
        for (i, m) in self.raw.messages.iter().enumerate() {
            let src = self.map.messages.get(i);
            let pos = src.map(|s| s.pos);
            if let Some(first) = names.insert(&m.name, pos) {
                return Err(self.invalid(
                    pos,
                    format!(
                        "message name {} defined twice (first{})",
                        m.name,
                        first
                            .map(|p| format!(" on line {}", p.line))
                            .unwrap_or_default()
                    ),
                ));
            }
            let def = self.message(m, src)?;
            if let Some((other, _)) = ids.insert(def.id_word(), (&m.name, pos)) {
                return Err(self.invalid(
                    pos,
                    format!(
                        "message {} has id {}, already used by message {other}",
                        m.name,
                        format_id(def.id)
                    ),
                ));
            }
            messages.push(def);
        }
        self.check_references(&messages)?;
        let nodes = self.raw.nodes.iter().map(|n| n.0.clone()).collect();
        let comment = self.raw.comments.iter().find_map(|c| match c {
            Comment::Plain { comment } => Some(comment.clone()),
            _ => None,
        });
        Ok((messages, nodes, comment))
    }

    fn id(
        &self,
        m: &can_dbc::Message,
        src: Option<&source_map::MessageSource>,
    ) -> Result<Id, DbcError> {
        let pos = src.map(|s| s.pos);
        // The text, not can-dbc's value: can-dbc truncates a standard id to 16 bits
        // and drops bits 29 and 30 of an extended one.
        let written: Option<u64> = src.and_then(|s| s.id_text.parse().ok());
        let word = match written {
            Some(w) => w,
            None => u64::from(m.id.raw()),
        };
        let bad = |why: String| self.invalid(pos, format!("message {}: {why}", m.name));
        if word & 0x8000_0000 != 0 {
            let ext = word & !0x8000_0000;
            if ext > 0x1FFF_FFFF {
                return Err(bad(format!(
                    "id {word} has bit 31 (extended) set but {ext:#x} does not fit in 29 bits"
                )));
            }
            ExtendedId::new(ext as u32)
                .map(Id::Extended)
                .ok_or_else(|| bad(format!("extended id {ext:#x} out of range")))
        } else if word > 0x7FF {
            Err(bad(format!(
                "standard id {word} ({word:#x}) does not fit in 11 bits; an extended id is \
                 written with bit 31 set ({} for {word:#x})",
                word | 0x8000_0000
            )))
        } else {
            StandardId::new(word as u16)
                .map(Id::Standard)
                .ok_or_else(|| bad(format!("standard id {word:#x} out of range")))
        }
    }

    fn message(
        &self,
        m: &can_dbc::Message,
        src: Option<&source_map::MessageSource>,
    ) -> Result<MessageDef, DbcError> {
        let pos = src.map(|s| s.pos);
        let id = self.id(m, src)?;
        let attr = |name: &str| message_attribute(self.raw, m.id, name);
        let is_fd = attr("VFrameFormat")
            .and_then(|v| match v {
                AttrValue::Str(s) => Some(s.ends_with("CAN_FD")),
                // An INT VFrameFormat uses cantools' numbering: 14, 15 are FD.
                AttrValue::Int(i) => Some(i == 14 || i == 15),
                AttrValue::Float(_) => None,
            })
            .unwrap_or(false);
        let brs = attr("CANFD_BRS")
            .map(|v| v.as_i64() != Some(0))
            .unwrap_or(true);
        let cycle_time = attr("GenMsgCycleTime")
            .and_then(|v| v.as_i64())
            .filter(|&ms| ms > 0)
            .map(|ms| Duration::from_millis(ms as u64));
        let send_type = attr("GenMsgSendType").map(|v| match v {
            AttrValue::Str(s) => s,
            AttrValue::Int(i) => i.to_string(),
            AttrValue::Float(f) => f.to_string(),
        });

        let size = usize::try_from(m.size).unwrap_or(usize::MAX);
        if is_fd {
            if !FD_LENGTHS.contains(&size) {
                return Err(self.invalid(
                    pos,
                    format!(
                        "CAN FD message {} is {} bytes; CAN FD lengths are 0-8, 12, 16, 20, \
                         24, 32, 48, 64",
                        m.name, m.size
                    ),
                ));
            }
        } else if size > 8 {
            return Err(self.invalid(
                pos,
                format!(
                    "classical CAN message {} is {} bytes (at most 8); declare it CAN FD with \
                     BA_ \"VFrameFormat\" BO_ {} 14;",
                    m.name,
                    m.size,
                    m.id.raw()
                ),
            ));
        }

        let mut transmitters: Vec<String> = m.transmitter.iter().cloned().collect();
        for t in self
            .raw
            .message_transmitters
            .iter()
            .filter(|t| t.message_id == m.id)
        {
            for name in &t.transmitter {
                if !transmitters.contains(name) && name != "Vector__XXX" {
                    transmitters.push(name.clone());
                }
            }
        }

        let mut signals = Vec::with_capacity(m.signals.len());
        for (j, s) in m.signals.iter().enumerate() {
            let spos = src
                .and_then(|src| src.signals.get(j))
                .filter(|(n, _)| *n == s.name)
                .map(|(_, p)| *p);
            if signals.iter().any(|x: &SignalDef| x.name == s.name) {
                return Err(self.invalid(
                    spos,
                    format!("message {} has two signals named {}", m.name, s.name),
                ));
            }
            signals.push(self.signal(m, s, spos, size)?);
        }
        self.check_overlap(&m.name, &signals, size)?;

        Ok(MessageDef {
            name: m.name.clone(),
            id,
            size,
            is_fd,
            brs,
            cycle_time,
            send_type,
            transmitters,
            comment: self.raw.message_comment(m.id).map(str::to_string),
            signals,
            line: pos.map(|p| p.line),
        })
    }

    fn signal(
        &self,
        m: &can_dbc::Message,
        s: &can_dbc::Signal,
        pos: Option<Position>,
        size: usize,
    ) -> Result<SignalDef, DbcError> {
        let bad = |why: String| {
            self.invalid(
                pos,
                format!("signal {} of message {}: {why}", s.name, m.name),
            )
        };
        let byte_order = match s.byte_order {
            can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
            can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
        };
        let signed = matches!(s.value_type, can_dbc::ValueType::Signed);
        let kind = match self.raw.extended_value_type_for_signal(m.id, &s.name) {
            Some(can_dbc::SignalExtendedValueType::IEEEfloat32Bit) => ValueKind::Float32,
            Some(can_dbc::SignalExtendedValueType::IEEEdouble64bit) => ValueKind::Float64,
            _ => ValueKind::Integer { signed },
        };
        let bits = u32::try_from(s.size).unwrap_or(u32::MAX);
        let start = u32::try_from(s.start_bit).unwrap_or(u32::MAX);
        if bits == 0 || bits > 64 {
            return Err(bad(format!(
                "size {} bits; a signal has 1 to 64 bits",
                s.size
            )));
        }
        match kind {
            ValueKind::Float32 if bits != 32 => {
                return Err(bad(format!(
                    "IEEE float signal of {bits} bits (must be 32)"
                )));
            }
            ValueKind::Float64 if bits != 64 => {
                return Err(bad(format!(
                    "IEEE double signal of {bits} bits (must be 64)"
                )));
            }
            _ => {}
        }
        // Fit: every bit of the walk inside the payload.
        let total = (size as u64) * 8;
        let overflow = |bit: u32| DbcError::SignalOverflow {
            at: self.at(pos),
            message: m.name.clone(),
            signal: s.name.clone(),
            start_bit: start,
            size: bits,
            bit,
            message_size: size,
        };
        if u64::from(start) >= total {
            return Err(overflow(start));
        }
        if let Some(&bit) = signal::bit_positions(start, bits, byte_order)
            .iter()
            .find(|&&b| u64::from(b) >= total)
        {
            return Err(overflow(bit));
        }
        if !s.factor.is_finite() || s.factor == 0.0 || !s.offset.is_finite() {
            return Err(bad(format!(
                "factor {} and offset {} must be finite and the factor non-zero",
                s.factor, s.offset
            )));
        }
        let (dmin, dmax) = (numeric(&s.min), numeric(&s.max));
        if dmin > dmax {
            return Err(bad(format!("range [{dmin}|{dmax}] has min > max")));
        }
        let has_range = dmin < dmax;
        let (min, max, raw_lo, raw_hi) = match kind {
            ValueKind::Integer { signed } => {
                let (blo, bhi) = signal::bit_range(bits, signed);
                let (rlo, rhi) = if has_range {
                    // Raw values whose physical value is in [min, max], with a
                    // millionth of a step of slack for the binary rounding of decimal
                    // factors (1.048575 / 1e-6 is 1048574.9999999999).
                    let a = (dmin - s.offset) / s.factor;
                    let b = (dmax - s.offset) / s.factor;
                    let (a, b) = if a <= b { (a, b) } else { (b, a) };
                    let lo = (a - 1e-6).ceil();
                    let hi = (b + 1e-6).floor();
                    ((lo as i128).max(blo), (hi as i128).min(bhi))
                } else {
                    (blo, bhi)
                };
                if rlo > rhi {
                    return Err(bad(format!(
                        "range [{dmin}|{dmax}] contains no value the {bits}-bit raw integer \
                         can carry with factor {} and offset {}",
                        s.factor, s.offset
                    )));
                }
                let (min, max) = if has_range {
                    (dmin, dmax)
                } else {
                    let a = blo as f64 * s.factor + s.offset;
                    let b = bhi as f64 * s.factor + s.offset;
                    (a.min(b), a.max(b))
                };
                (min, max, rlo, rhi)
            }
            _ => {
                let (min, max) = if has_range {
                    (dmin, dmax)
                } else {
                    (f64::MIN, f64::MAX)
                };
                (min, max, 0, 0)
            }
        };
        let multiplexing = match s.multiplexer_indicator {
            can_dbc::MultiplexIndicator::Plain => Multiplexing::Plain,
            can_dbc::MultiplexIndicator::Multiplexor => Multiplexing::Multiplexor,
            can_dbc::MultiplexIndicator::MultiplexedSignal(v)
            | can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => {
                Multiplexing::Multiplexed(v)
            }
        };
        let value_table = self
            .raw
            .value_descriptions_for_signal(m.id, &s.name)
            .map(|v| v.iter().map(|d| (d.id, d.description.clone())).collect())
            .unwrap_or_default();
        Ok(SignalDef {
            name: s.name.clone(),
            start_bit: start,
            size: bits,
            byte_order,
            kind,
            factor: s.factor,
            offset: s.offset,
            min,
            max,
            unit: s.unit.clone(),
            comment: self.raw.signal_comment(m.id, &s.name).map(str::to_string),
            value_table,
            multiplexing,
            receivers: s.receivers.clone(),
            line: pos.map(|p| p.line),
            raw_lo,
            raw_hi,
        })
    }

    fn check_overlap(
        &self,
        message: &str,
        signals: &[SignalDef],
        size: usize,
    ) -> Result<(), DbcError> {
        let mut owner: Vec<Option<usize>> = vec![None; size * 8];
        for (i, s) in signals.iter().enumerate() {
            // Multiplexed signals share bits by design.
            if matches!(s.multiplexing, Multiplexing::Multiplexed(_)) {
                continue;
            }
            for b in s.bit_positions() {
                let Some(slot) = owner.get_mut(b as usize) else {
                    continue;
                };
                if let Some(first) = *slot {
                    return Err(DbcError::SignalOverlap {
                        at: self.at(s.line.map(|line| Position { line, column: 1 })),
                        message: message.to_string(),
                        first: signals[first].name.clone(),
                        second: s.name.clone(),
                        bit: b,
                    });
                }
                *slot = Some(i);
            }
        }
        Ok(())
    }

    /// Comments, attributes, value tables, transmitters and value types that name a
    /// message or a signal that does not exist are typos; say so.
    fn check_references(&self, messages: &[MessageDef]) -> Result<(), DbcError> {
        for r in &self.map.references {
            let Ok(word) = r.id_text.parse::<u64>() else {
                continue;
            };
            // Ids in these statements use the same bit-31 convention as BO_.
            let Some(m) = messages.iter().find(|m| u64::from(m.id_word()) == word) else {
                return Err(self.invalid(
                    Some(r.pos),
                    format!(
                        "{} refers to message id {word}, which no BO_ defines",
                        r.what
                    ),
                ));
            };
            if let Some(sig) = &r.signal
                && m.signals.iter().all(|s| &s.name != sig)
            {
                return Err(self.invalid(
                    Some(r.pos),
                    format!(
                        "{} refers to signal {sig} of message {} (id {word}), which has no \
                         such signal",
                        r.what, m.name
                    ),
                ));
            }
        }
        Ok(())
    }
}
