//! The can-utils text syntaxes: a frame as `ID#DATA` (cansend, candump -L, canplayer)
//! and a receive filter as `ID:MASK` (candump).
//!
//! One parser serves both `hil bus send` and the log reader, so a frame that can be typed
//! can be logged and read back, and the errors are the same everywhere. The forms are
//! listed at [`parse_frame`].

use std::fmt;

use thiserror::Error;

use crate::filter::CanFilter;
use crate::frame::{
    self, CanAnyFrame, EFF_FLAG, EFF_MASK, ERR_FLAG, RTR_FLAG, RawFrameError, SFF_MASK,
};

/// What is wrong with an `ID#DATA` frame (or a filter). The message names the part.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameSyntaxError {
    /// Nothing was given.
    #[error("empty frame: expected ID#DATA (e.g. 123#DEADBEEF)")]
    Empty,
    /// No `#` between id and data.
    #[error(
        "\"{0}\": no '#' between id and data: expected ID#DATA (e.g. 123#DEADBEEF, 123#R, 123##1DEADBEEF)"
    )]
    NoSeparator(String),
    /// The id is not hexadecimal.
    #[error("id \"{id}\": '{ch}' is not a hex digit")]
    IdNotHex {
        /// The id as written.
        id: String,
        /// The first offending character.
        ch: char,
    },
    /// The id has neither 3 nor 8 digits.
    #[error(
        "id \"{0}\": {n} hex digits; write 3 for a standard id (123) or 8 for an extended id (00000123)",
        n = .0.len()
    )]
    IdWidth(String),
    /// A 3-digit id above 0x7FF.
    #[error(
        "id 0x{0:03X} does not fit 11 bits (standard ids go up to 0x7FF); write 8 digits for an extended id"
    )]
    StandardIdRange(u32),
    /// An id above 0x1FFFFFFF.
    #[error("id 0x{0:X} is over 29 bits (extended ids go up to 0x1FFFFFFF)")]
    IdOver29Bits(u64),
    /// A character in the data that is not a hex digit.
    #[error("data \"{data}\": '{ch}' is not a hex digit")]
    DataNotHex {
        /// The data as written.
        data: String,
        /// The first offending character.
        ch: char,
    },
    /// An odd number of hex digits in the data.
    #[error("data \"{0}\": odd number of hex digits")]
    OddHex(String),
    /// A `.` inside a byte.
    #[error("data \"{0}\": '.' may only separate whole bytes (DE.AD, not D.EAD)")]
    MisplacedDot(String),
    /// More than 8 bytes on classical CAN.
    #[error(
        "{0} data bytes: classical CAN carries at most 8 (DLC over 8); for CAN FD write ID##<flags digit><data>, e.g. 123##1DEADBEEF"
    )]
    ClassicTooLong(usize),
    /// `R` followed by something other than one digit 0-8.
    #[error("remote frame length \"{0}\": expected one digit 0-8 after R (e.g. 123#R4)")]
    RemoteLength(String),
    /// `##` without a valid flags digit.
    #[error(
        "CAN FD flags \"{0}\": expected one hex digit after ## (1 = BRS, 2 = ESI), e.g. 123##1DEADBEEF"
    )]
    FdFlags(String),
    /// A CAN FD payload length the DLC cannot encode.
    #[error(
        "CAN FD payload of {0} bytes: valid CAN FD lengths are 0-8, 12, 16, 20, 24, 32, 48, 64"
    )]
    FdLength(usize),
    /// An error-flag id with `##` or `R`.
    #[error("id \"{id}\" is an error frame (bit 0x20000000 set): error frames cannot be {what}")]
    ErrorFrameForm {
        /// The id as written.
        id: String,
        /// `CAN FD` or `remote`.
        what: &'static str,
    },
    /// The `_DLC` suffix of classical frames with a raw DLC above 8.
    #[error("\"{0}\": the _DLC suffix (a raw DLC of 9-15 on an 8-byte frame) is not supported")]
    Len8Dlc(String),
    /// A filter that is not `ID:MASK`, `ID~MASK` or `#ERRMASK`.
    #[error(
        "filter \"{0}\": expected ID:MASK, ID~MASK (inverted) or #ERROR_MASK, in hex (e.g. 123:7FF)"
    )]
    Filter(String),
    /// The frame layer refused the frame (should not happen after the checks above).
    #[error("{0}")]
    Frame(#[from] RawFrameError),
}

fn hex_value(text: &str) -> Result<u64, char> {
    let mut v: u64 = 0;
    for c in text.chars() {
        let d = c.to_digit(16).ok_or(c)?;
        v = v.saturating_mul(16).saturating_add(u64::from(d));
    }
    Ok(v)
}

/// Parses an id: returns the id word (with `CAN_EFF_FLAG` or `CAN_ERR_FLAG`).
fn parse_id(id: &str) -> Result<u32, FrameSyntaxError> {
    let value = hex_value(id).map_err(|ch| FrameSyntaxError::IdNotHex {
        id: id.to_string(),
        ch,
    })?;
    match id.len() {
        3 if value > u64::from(SFF_MASK) => Err(FrameSyntaxError::StandardIdRange(value as u32)),
        3 => Ok(value as u32),
        // Bits 30 and 31 (RTR and EFF in the id word) cannot be written.
        8 if value > u64::from(EFF_MASK | ERR_FLAG) => Err(FrameSyntaxError::IdOver29Bits(value)),
        8 if value as u32 & ERR_FLAG != 0 => Ok(value as u32),
        8 => Ok(value as u32 | EFF_FLAG),
        _ if id.is_empty() => Err(FrameSyntaxError::IdWidth(String::new())),
        _ if value > u64::from(EFF_MASK) => Err(FrameSyntaxError::IdOver29Bits(value)),
        _ => Err(FrameSyntaxError::IdWidth(id.to_string())),
    }
}

/// Parses hex data with optional `.` between bytes.
fn parse_data(data: &str) -> Result<Vec<u8>, FrameSyntaxError> {
    let mut out = Vec::with_capacity(data.len() / 2);
    let mut high: Option<u8> = None;
    for c in data.chars() {
        if c == '.' {
            if high.is_some() {
                return Err(FrameSyntaxError::MisplacedDot(data.to_string()));
            }
            continue;
        }
        let Some(d) = c.to_digit(16) else {
            return Err(FrameSyntaxError::DataNotHex {
                data: data.to_string(),
                ch: c,
            });
        };
        match high.take() {
            Some(h) => out.push(h << 4 | d as u8),
            None => high = Some(d as u8),
        }
    }
    if high.is_some() {
        return Err(FrameSyntaxError::OddHex(data.to_string()));
    }
    Ok(out)
}

/// Parses a frame in cansend's `ID#DATA` syntax.
///
/// | text                      | frame                                               |
/// |---------------------------|-----------------------------------------------------|
/// | `123#DEADBEEF`            | standard id 0x123, 4 data bytes                     |
/// | `123#DE.AD.BE.EF`         | the same (`.` may separate bytes, as for cansend)  |
/// | `00000123#01`             | extended id 0x123 (8 digits make an id extended)    |
/// | `123#`                    | no data                                             |
/// | `123#R`, `123#R4`         | remote frame, requested length 0 or 4               |
/// | `123##1DEADBEEF`          | CAN FD, flags 1 (BRS), 4 bytes                      |
/// | `20000080#0000000000000000` | error frame (id has `CAN_ERR_FLAG` 0x20000000) |
///
/// The id's *width* decides its format, as in can-utils: 3 hex digits for a standard id,
/// 8 for an extended one. An 8-digit id with bit 29 (`0x20000000`, `CAN_ERR_FLAG`) set is
/// an error frame whose other bits are the error classes — that is how `candump -L`
/// prints error frames, so `hil bus send` sends such a line as an error frame too.
/// Hex digits may be upper or lower case; surrounding whitespace is ignored. Anything
/// else is a [`FrameSyntaxError`] naming the part that is wrong: a missing `#`, an id of
/// the wrong width, over 11 bits in 3 digits or over 29 bits, non-hex digits, an odd
/// number of them, more than 8 bytes on classical CAN, a CAN FD length the DLC cannot
/// encode (0-8, 12, 16, 20, 24, 32, 48, 64), a remote length over 8.
///
/// ```
/// use bench_can::{frame, log::parse_frame};
/// let f = parse_frame("123#DE.AD.BE.EF").unwrap();
/// assert_eq!((frame::raw_id(&f), frame::payload(&f)), (0x123, &[0xDE, 0xAD, 0xBE, 0xEF][..]));
/// let e = parse_frame("123#0102030405060708090A").unwrap_err();
/// assert!(e.to_string().contains("at most 8"));
/// ```
pub fn parse_frame(text: &str) -> Result<CanAnyFrame, FrameSyntaxError> {
    let text = text.trim();
    if text.is_empty() {
        return Err(FrameSyntaxError::Empty);
    }
    let Some((id_text, rest)) = text.split_once('#') else {
        return Err(FrameSyntaxError::NoSeparator(text.to_string()));
    };
    let word = parse_id(id_text)?;
    let is_error = word & ERR_FLAG != 0;
    let error_form = |what| FrameSyntaxError::ErrorFrameForm {
        id: id_text.to_string(),
        what,
    };
    if let Some(fd) = rest.strip_prefix('#') {
        if is_error {
            return Err(error_form("CAN FD"));
        }
        let mut chars = fd.chars();
        let flags = match chars.next() {
            Some(c) => c
                .to_digit(16)
                .ok_or_else(|| FrameSyntaxError::FdFlags(c.to_string()))?,
            None => return Err(FrameSyntaxError::FdFlags(String::new())),
        };
        let data = parse_data(chars.as_str())?;
        if !frame::is_valid_fd_len(data.len()) {
            return Err(FrameSyntaxError::FdLength(data.len()));
        }
        // Bit 2 (FDF) only marks the frame as FD, which `##` already says; bit 3 is
        // unassigned. Neither changes the frame.
        return Ok(frame::build(word, &data, true, flags as u8 & 0b11)?);
    }
    if rest.contains('_') {
        return Err(FrameSyntaxError::Len8Dlc(text.to_string()));
    }
    if let Some(len) = rest.strip_prefix(['R', 'r']) {
        if is_error {
            return Err(error_form("remote"));
        }
        let n = match len {
            "" => 0,
            d if d.len() == 1 && matches!(d.as_bytes()[0], b'0'..=b'8') => {
                usize::from(d.as_bytes()[0] - b'0')
            }
            _ => return Err(FrameSyntaxError::RemoteLength(len.to_string())),
        };
        return Ok(frame::build(word | RTR_FLAG, &[0u8; 8][..n], false, 0)?);
    }
    let data = parse_data(rest)?;
    if data.len() > 8 {
        return Err(FrameSyntaxError::ClassicTooLong(data.len()));
    }
    Ok(frame::build(word, &data, false, 0)?)
}

/// A frame in `candump -L` syntax, for `format!`/`write!` without an intermediate string.
///
/// Standard ids are written with 3 digits, extended with 8, error frames as their id
/// word with `CAN_ERR_FLAG` and the 8 class bytes, CAN FD frames with `##` and the flags
/// nibble as the kernel reports it (`CANFD_FDF` 0x4 included, so `##5` is BRS), remote
/// frames as `R` and their length when it is not 0. Data in upper-case hex, no
/// separators.
#[derive(Debug, Clone, Copy)]
pub struct FrameText<'a>(pub &'a CanAnyFrame);

fn write_hex(f: &mut fmt::Formatter<'_>, data: &[u8]) -> fmt::Result {
    data.iter().try_for_each(|b| write!(f, "{b:02X}"))
}

impl fmt::Display for FrameText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let frame = self.0;
        let word = frame::id_word(frame);
        if let CanAnyFrame::Error(_) = frame {
            write!(f, "{:08X}#", word & (EFF_MASK | ERR_FLAG))?;
            return write_hex(f, frame::payload(frame));
        }
        if frame::is_extended(frame) {
            write!(f, "{:08X}#", frame::raw_id(frame))?;
        } else {
            write!(f, "{:03X}#", frame::raw_id(frame))?;
        }
        match frame {
            CanAnyFrame::Remote(_) => match frame::len_field(frame) {
                0 => f.write_str("R"),
                n => write!(f, "R{n:X}"),
            },
            CanAnyFrame::Fd(fd) => {
                write!(f, "#{:X}", fd.flags().bits() & 0x0F)?;
                write_hex(f, frame::payload(frame))
            }
            _ => write_hex(f, frame::payload(frame)),
        }
    }
}

/// A frame in `candump -L` syntax (see [`FrameText`]).
pub fn format_frame(frame: &CanAnyFrame) -> String {
    FrameText(frame).to_string()
}

/// One receive filter in candump's syntax.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterText {
    /// `ID:MASK` or `ID~MASK`: an id/mask filter.
    Id(CanFilter),
    /// `#MASK`: receive the error frames of these classes.
    ErrorMask(u32),
}

/// Parses a candump filter: `ID:MASK` (match), `ID~MASK` (inverted match) or `#MASK`
/// (error classes), all in hex.
///
/// As in candump, an 8-digit id is extended (`CAN_EFF_FLAG` is set in the filter id),
/// and the mask is taken as written: `123:7FF` compares 11 bits only, so it matches the
/// standard *and* the extended frame 0x123. To match the standard frame only, put the
/// EFF flag in the mask: `123:C00007FF`.
pub fn parse_filter(text: &str) -> Result<FilterText, FrameSyntaxError> {
    let text = text.trim();
    let bad = || FrameSyntaxError::Filter(text.to_string());
    let hex32 = |s: &str| -> Result<u32, FrameSyntaxError> {
        if s.is_empty() || s.len() > 8 {
            return Err(bad());
        }
        hex_value(s).map(|v| v as u32).map_err(|_| bad())
    };
    if let Some(mask) = text.strip_prefix('#') {
        return Ok(FilterText::ErrorMask(hex32(mask)? & EFF_MASK));
    }
    let (id, mask, inverted) = if let Some((id, mask)) = text.split_once(':') {
        (id, mask, false)
    } else if let Some((id, mask)) = text.split_once('~') {
        (id, mask, true)
    } else {
        return Err(bad());
    };
    let mut id_word = hex32(id)?;
    if id.len() == 8 {
        id_word |= EFF_FLAG;
    }
    // The error flag has no meaning in a filter (candump clears it too).
    let mask = hex32(mask)? & !ERR_FLAG;
    let id_word = id_word & !ERR_FLAG;
    Ok(FilterText::Id(if inverted {
        CanFilter::new_inverted(id_word, mask)
    } else {
        CanFilter::new(id_word, mask)
    }))
}
