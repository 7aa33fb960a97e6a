//! The messages between broker and participants.
//!
//! Each message is one `SOCK_SEQPACKET` record, so boundaries are kept by the kernel and
//! a reader never sees half a frame. Layout (little-endian integers; the frame itself in
//! the kernel's native-endian `can_frame`/`canfd_frame` layout):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 1 | magic `0xCB` |
//! | 1 | 1 | kind ([`Kind`]) |
//! | 2 | 1 | flags (Frame: bit 0 own message echoed back; Hello: bit 0 one frame per record, bit 1 no CAN FD frames until asked; Welcome: bit 0 virtual time) |
//! | 3 | 1 | reserved, 0 |
//! | 4 | 4 | aux: filter count, error mask, switch value, participant id |
//! | 8 | 8 | timestamp, ns of bus time |
//! | 16 | … | body: a 16- or 72-byte frame, filters, text, statistics, or a batch of frames |
//!
//! A **frame batch** ([`Kind::FrameBatch`], broker to participant only) carries several
//! frames in one record, so that the frames a lockstep tick puts on the bus reach a
//! participant in one `send(2)`/`recv(2)` pair instead of one pair per frame (see
//! `Host`'s `HostConfig::batch_sends`). `aux` is the number of frames; the body is one
//! entry per frame, in wire order, each a 16-byte entry header followed by the frame:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | timestamp, ns of bus time |
//! | 8 | 1 | flags (bit 0: own message echoed back) |
//! | 9 | 1 | frame size: 16 (`can_frame`) or 72 (`canfd_frame`) |
//! | 10 | 6 | reserved, 0 |
//! | 16 | 16 or 72 | the frame |
//!
//! Everything read from a socket is validated ([`decode`]): bytes from another process
//! are untrusted, and garbage produces a [`MessageError`] naming what is wrong.

use thiserror::Error;

use crate::filter::CanFilter;
use crate::frame::{self, CANFD_MTU, CanAnyFrame, RawFrameError};

/// First byte of every message.
pub const MAGIC: u8 = 0xCB;
/// Header length.
pub const HEADER: usize = 16;
/// Largest message: header plus the largest body (a full frame batch; a filter list of
/// 64 entries is smaller).
pub const MAX_MESSAGE: usize = HEADER + MAX_BATCH_BODY;
/// Most filters one participant may set (the kernel allows more; 64 is plenty here).
pub const MAX_FILTERS: usize = 64;
/// Most frames in one [`Kind::FrameBatch`] record (a lockstep tick sends six to ten).
pub const MAX_BATCH_FRAMES: usize = 32;
/// Size of the entry header before each frame of a batch.
pub const BATCH_ENTRY_HEADER: usize = 16;
/// Largest batch body: [`MAX_BATCH_FRAMES`] CAN FD frames with their entry headers.
pub const MAX_BATCH_BODY: usize = MAX_BATCH_FRAMES * (BATCH_ENTRY_HEADER + CANFD_MTU);
/// Longest text (Hello label, Error) a message carries; longer text is cut.
const MAX_TEXT: usize = 8 * MAX_FILTERS;

/// Message kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// A frame (both directions).
    Frame = 1,
    /// Replace the receive filters.
    SetFilters = 2,
    /// Set the error-frame mask.
    SetErrorMask = 3,
    /// Switch receive-own-messages.
    SetRecvOwn = 4,
    /// Set the virtual clock (switches the bus to virtual time).
    SetTime = 5,
    /// Ask for wire statistics.
    StatsRequest = 6,
    /// Wire statistics.
    StatsReply = 7,
    /// First message of a participant: a label.
    Hello = 8,
    /// The broker's answer to Hello.
    Welcome = 9,
    /// The broker refused a message.
    Error = 10,
    /// Several frames in one record (broker to participant).
    FrameBatch = 11,
    /// Switch the delivery of CAN FD frames (SocketCAN's `CAN_RAW_FD_FRAMES`).
    SetFdFrames = 12,
}

impl Kind {
    fn from_u8(b: u8) -> Option<Kind> {
        Some(match b {
            1 => Kind::Frame,
            2 => Kind::SetFilters,
            3 => Kind::SetErrorMask,
            4 => Kind::SetRecvOwn,
            5 => Kind::SetTime,
            6 => Kind::StatsRequest,
            7 => Kind::StatsReply,
            8 => Kind::Hello,
            9 => Kind::Welcome,
            10 => Kind::Error,
            11 => Kind::FrameBatch,
            12 => Kind::SetFdFrames,
            _ => return None,
        })
    }
}

/// Wire statistics as the broker reports them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Frames carried.
    pub frames: u64,
    /// Bits on the wire, stuff bits included.
    pub bits: u64,
    /// Time the wire was busy, ns.
    pub busy_ns: u64,
    /// Start of the first frame, ns (0 if none).
    pub first_ns: u64,
    /// Bus time when the statistics were taken, ns.
    pub now_ns: u64,
    /// Frames dropped because a participant did not read (receive overflow).
    pub dropped: u64,
}

impl Stats {
    /// Bus load in percent from the first frame to `now_ns`.
    pub fn load_percent(&self) -> f64 {
        if self.frames == 0 || self.now_ns <= self.first_ns {
            0.0
        } else {
            100.0 * self.busy_ns as f64 / (self.now_ns - self.first_ns) as f64
        }
    }
}

/// What the broker tells a participant that joined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Welcome {
    /// This participant's number on the bus.
    pub participant: u32,
    /// Bus time now.
    pub now_ns: u64,
    /// The bus runs on virtual time.
    pub virtual_time: bool,
    /// Nominal bit rate.
    pub bitrate: u32,
    /// CAN FD data bit rate.
    pub data_bitrate: u32,
}

/// A decoded message.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// A frame; `timestamp` and `own` are meaningful from the broker only.
    Frame {
        /// The frame.
        frame: CanAnyFrame,
        /// End of frame on the wire.
        timestamp: u64,
        /// Echo of the receiver's own frame.
        own: bool,
    },
    /// New filters.
    SetFilters(Vec<CanFilter>),
    /// New error mask.
    SetErrorMask(u32),
    /// Receive own messages on/off.
    SetRecvOwn(bool),
    /// Virtual clock, ns.
    SetTime(u64),
    /// Statistics, please.
    StatsRequest,
    /// Statistics.
    StatsReply(Stats),
    /// A participant's label and how it wants its frames.
    Hello(Hello),
    /// Join accepted.
    Welcome(Welcome),
    /// A refusal, with the reason.
    Error(String),
    /// Several frames, in wire order ([`Kind::FrameBatch`]).
    FrameBatch(Vec<BatchedFrame>),
    /// CAN FD frames delivered or not.
    SetFdFrames(bool),
}

/// A participant's first message.
///
/// The two options exist for participants that hand the socket itself to a program
/// (the preload library): there one record must be one frame, so that `poll(2)` on the
/// socket means "a frame is ready", and a program that never enabled
/// `CAN_RAW_FD_FRAMES` must not see FD frames, as with the kernel.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Hello {
    /// Who this is (shown in the broker's events).
    pub label: String,
    /// Every frame in its own [`Kind::Frame`] record, never a [`Kind::FrameBatch`].
    pub one_frame_per_record: bool,
    /// No CAN FD frames until [`Message::SetFdFrames`] asks for them.
    pub classic_only: bool,
}

impl Hello {
    /// A participant that takes the broker's defaults (batches, FD frames).
    pub fn new(label: impl Into<String>) -> Hello {
        Hello {
            label: label.into(),
            ..Hello::default()
        }
    }
}

const HELLO_ONE_FRAME_PER_RECORD: u8 = 1;
const HELLO_CLASSIC_ONLY: u8 = 2;

/// One frame of a [`Message::FrameBatch`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchedFrame {
    /// The frame.
    pub frame: CanAnyFrame,
    /// End of frame on the wire.
    pub timestamp: u64,
    /// Echo of the receiver's own frame.
    pub own: bool,
}

/// Why bytes are not a message.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum MessageError {
    /// Shorter than the header.
    #[error("message of {0} bytes is shorter than the 16-byte header")]
    Short(usize),
    /// Longer than any valid message (it was truncated on receipt).
    #[error("message of {0} bytes is longer than any valid message ({MAX_MESSAGE} bytes)")]
    Long(usize),
    /// Wrong first byte.
    #[error("bad magic byte {0:#04x} (expected 0xcb): not a virtual-bus message")]
    Magic(u8),
    /// Unknown kind.
    #[error("unknown message kind {0}")]
    Kind(u8),
    /// The body has the wrong size for the kind.
    #[error("{kind:?} message with a {len}-byte body")]
    Body {
        /// The kind.
        kind: Kind,
        /// Body length.
        len: usize,
    },
    /// The frame in a Frame message is invalid.
    #[error("invalid frame: {0}")]
    Frame(#[from] RawFrameError),
    /// Text that is not UTF-8.
    #[error("text is not UTF-8")]
    Text,
    /// A frame batch whose entries do not add up to its body.
    #[error("frame batch: {0}")]
    Batch(String),
}

fn header(out: &mut Vec<u8>, kind: Kind, flags: u8, aux: u32, ts: u64) {
    out.clear();
    out.push(MAGIC);
    out.push(kind as u8);
    out.push(flags);
    out.push(0);
    out.extend_from_slice(&aux.to_le_bytes());
    out.extend_from_slice(&ts.to_le_bytes());
}

/// Encodes a message into `out` (cleared first).
pub fn encode(msg: &Message, out: &mut Vec<u8>) {
    match msg {
        Message::Frame {
            frame,
            timestamp,
            own,
        } => {
            header(out, Kind::Frame, u8::from(*own), 0, *timestamp);
            let mut raw = [0u8; CANFD_MTU];
            let n = frame::to_raw_bytes(frame, &mut raw);
            out.extend_from_slice(&raw[..n]);
        }
        Message::SetFilters(fs) => {
            header(out, Kind::SetFilters, 0, fs.len() as u32, 0);
            for f in fs {
                out.extend_from_slice(&f.id.to_le_bytes());
                out.extend_from_slice(&f.mask.to_le_bytes());
            }
        }
        Message::SetErrorMask(m) => header(out, Kind::SetErrorMask, 0, *m, 0),
        Message::SetRecvOwn(on) => header(out, Kind::SetRecvOwn, 0, u32::from(*on), 0),
        Message::SetTime(t) => header(out, Kind::SetTime, 0, 0, *t),
        Message::StatsRequest => header(out, Kind::StatsRequest, 0, 0, 0),
        Message::StatsReply(s) => {
            header(out, Kind::StatsReply, 0, 0, s.now_ns);
            for v in [s.frames, s.bits, s.busy_ns, s.first_ns, s.dropped] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        Message::Hello(h) => {
            let flags = if h.one_frame_per_record {
                HELLO_ONE_FRAME_PER_RECORD
            } else {
                0
            } | if h.classic_only {
                HELLO_CLASSIC_ONLY
            } else {
                0
            };
            header(out, Kind::Hello, flags, 0, 0);
            out.extend_from_slice(text_prefix(&h.label).as_bytes());
        }
        Message::SetFdFrames(on) => header(out, Kind::SetFdFrames, 0, u32::from(*on), 0),
        Message::Welcome(w) => {
            header(
                out,
                Kind::Welcome,
                u8::from(w.virtual_time),
                w.participant,
                w.now_ns,
            );
            out.extend_from_slice(&w.bitrate.to_le_bytes());
            out.extend_from_slice(&w.data_bitrate.to_le_bytes());
        }
        Message::Error(text) => {
            header(out, Kind::Error, 0, 0, 0);
            out.extend_from_slice(text_prefix(text).as_bytes());
        }
        Message::FrameBatch(frames) => {
            begin_batch(out);
            for f in frames.iter().take(MAX_BATCH_FRAMES) {
                push_batch_entry(out, &f.frame, f.timestamp, f.own);
            }
        }
    }
}

/// The longest prefix of `text` of at most [`MAX_TEXT`] bytes that ends on a character
/// boundary: a label cut inside a character would not be UTF-8 on the other side.
fn text_prefix(text: &str) -> &str {
    let mut end = text.len().min(MAX_TEXT);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

/// Starts a [`Kind::FrameBatch`] record in `out` (cleared first), with no frames yet.
pub fn begin_batch(out: &mut Vec<u8>) {
    header(out, Kind::FrameBatch, 0, 0, 0);
}

/// Frames in the batch record `out` (started by [`begin_batch`]).
pub fn batch_len(out: &[u8]) -> usize {
    u32_at(out, 4) as usize
}

/// Appends one frame to the batch record `out` and counts it in the header. The caller
/// keeps a batch at [`MAX_BATCH_FRAMES`] or fewer (see [`batch_is_full`]).
pub fn push_batch_entry(out: &mut Vec<u8>, frame: &CanAnyFrame, timestamp: u64, own: bool) {
    let mut raw = [0u8; CANFD_MTU];
    let n = frame::to_raw_bytes(frame, &mut raw);
    out.extend_from_slice(&timestamp.to_le_bytes());
    out.push(u8::from(own));
    out.push(n as u8);
    out.extend_from_slice(&[0u8; 6]);
    out.extend_from_slice(&raw[..n]);
    let count = batch_len(out) as u32 + 1;
    out[4..8].copy_from_slice(&count.to_le_bytes());
}

/// Whether the batch record `out` holds [`MAX_BATCH_FRAMES`] frames.
pub fn batch_is_full(out: &[u8]) -> bool {
    batch_len(out) >= MAX_BATCH_FRAMES
}

/// Whether `bytes` is a [`Kind::FrameBatch`] record (by its header; [`decode_batch`]
/// validates the rest).
pub fn is_batch(bytes: &[u8]) -> bool {
    bytes.len() >= HEADER && bytes[0] == MAGIC && bytes[1] == Kind::FrameBatch as u8
}

/// Decodes and validates a [`Kind::FrameBatch`] record, handing each frame to `each` in
/// order, without allocating. Nothing is handed over unless the whole record is valid.
pub fn decode_batch(
    bytes: &[u8],
    mut each: impl FnMut(BatchedFrame),
) -> Result<usize, MessageError> {
    let count = check_batch(bytes)?;
    let mut at = HEADER;
    for _ in 0..count {
        let size = usize::from(bytes[at + 9]);
        let body = &bytes[at + BATCH_ENTRY_HEADER..at + BATCH_ENTRY_HEADER + size];
        each(BatchedFrame {
            // Valid: check_batch has decoded every frame once already.
            frame: frame::from_raw_bytes(body)?,
            timestamp: u64_at(bytes, at),
            own: bytes[at + 8] & 1 != 0,
        });
        at += BATCH_ENTRY_HEADER + size;
    }
    Ok(count)
}

/// Checks a batch record's framing and every frame in it; returns the frame count.
fn check_batch(bytes: &[u8]) -> Result<usize, MessageError> {
    check_header(bytes)?;
    if bytes[1] != Kind::FrameBatch as u8 {
        return Err(MessageError::Batch(format!(
            "a record of kind {} is not a frame batch",
            bytes[1]
        )));
    }
    let count = u32_at(bytes, 4) as usize;
    if count == 0 || count > MAX_BATCH_FRAMES {
        return Err(MessageError::Batch(format!(
            "{count} frames; a batch holds 1 to {MAX_BATCH_FRAMES}"
        )));
    }
    let mut at = HEADER;
    for i in 0..count {
        if at + BATCH_ENTRY_HEADER > bytes.len() {
            return Err(MessageError::Batch(format!(
                "entry {i} of {count} starts past the end of the {}-byte record",
                bytes.len()
            )));
        }
        let size = usize::from(bytes[at + 9]);
        if size != frame::CAN_MTU && size != CANFD_MTU {
            return Err(MessageError::Batch(format!(
                "entry {i}: frame size {size}, expected {} or {CANFD_MTU}",
                frame::CAN_MTU
            )));
        }
        let end = at + BATCH_ENTRY_HEADER + size;
        if end > bytes.len() {
            return Err(MessageError::Batch(format!(
                "entry {i} of {count} runs past the end of the {}-byte record",
                bytes.len()
            )));
        }
        frame::from_raw_bytes(&bytes[at + BATCH_ENTRY_HEADER..end])?;
        at = end;
    }
    if at != bytes.len() {
        return Err(MessageError::Batch(format!(
            "{} bytes after the last of {count} entries",
            bytes.len() - at
        )));
    }
    Ok(count)
}

/// The checks every record passes first, whatever its kind: its length against the
/// header and the largest message, then the magic byte.
fn check_header(bytes: &[u8]) -> Result<(), MessageError> {
    if bytes.len() < HEADER {
        return Err(MessageError::Short(bytes.len()));
    }
    if bytes.len() > MAX_MESSAGE {
        return Err(MessageError::Long(bytes.len()));
    }
    if bytes[0] != MAGIC {
        return Err(MessageError::Magic(bytes[0]));
    }
    Ok(())
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

/// Decodes and validates one message.
pub fn decode(bytes: &[u8]) -> Result<Message, MessageError> {
    check_header(bytes)?;
    let kind = Kind::from_u8(bytes[1]).ok_or(MessageError::Kind(bytes[1]))?;
    let flags = bytes[2];
    let aux = u32_at(bytes, 4);
    let ts = u64_at(bytes, 8);
    let body = &bytes[HEADER..];
    let need = |ok: bool| {
        if ok {
            Ok(())
        } else {
            Err(MessageError::Body {
                kind,
                len: body.len(),
            })
        }
    };
    Ok(match kind {
        Kind::Frame => {
            need(body.len() == frame::CAN_MTU || body.len() == CANFD_MTU)?;
            Message::Frame {
                frame: frame::from_raw_bytes(body)?,
                timestamp: ts,
                own: flags & 1 != 0,
            }
        }
        Kind::SetFilters => {
            let n = aux as usize;
            need(n <= MAX_FILTERS && body.len() == 8 * n)?;
            let fs = (0..n).map(|i| CanFilter {
                id: u32_at(body, 8 * i),
                mask: u32_at(body, 8 * i + 4),
            });
            Message::SetFilters(fs.collect())
        }
        Kind::SetErrorMask => {
            need(body.is_empty())?;
            Message::SetErrorMask(aux)
        }
        Kind::SetRecvOwn => {
            need(body.is_empty() && aux <= 1)?;
            Message::SetRecvOwn(aux == 1)
        }
        Kind::SetTime => {
            need(body.is_empty())?;
            Message::SetTime(ts)
        }
        Kind::SetFdFrames => {
            need(body.is_empty() && aux <= 1)?;
            Message::SetFdFrames(aux == 1)
        }
        Kind::StatsRequest => {
            need(body.is_empty())?;
            Message::StatsRequest
        }
        Kind::StatsReply => {
            need(body.len() == 40)?;
            Message::StatsReply(Stats {
                frames: u64_at(body, 0),
                bits: u64_at(body, 8),
                busy_ns: u64_at(body, 16),
                first_ns: u64_at(body, 24),
                dropped: u64_at(body, 32),
                now_ns: ts,
            })
        }
        Kind::Hello => {
            need(body.len() <= MAX_TEXT)?;
            Message::Hello(Hello {
                label: String::from_utf8(body.to_vec()).map_err(|_| MessageError::Text)?,
                one_frame_per_record: flags & HELLO_ONE_FRAME_PER_RECORD != 0,
                classic_only: flags & HELLO_CLASSIC_ONLY != 0,
            })
        }
        Kind::Welcome => {
            need(body.len() == 8)?;
            Message::Welcome(Welcome {
                participant: aux,
                now_ns: ts,
                virtual_time: flags & 1 != 0,
                bitrate: u32_at(body, 0),
                data_bitrate: u32_at(body, 4),
            })
        }
        Kind::Error => {
            need(body.len() <= MAX_TEXT)?;
            Message::Error(String::from_utf8_lossy(body).into_owned())
        }
        Kind::FrameBatch => {
            let mut frames = Vec::new();
            decode_batch(bytes, |f| frames.push(f))?;
            Message::FrameBatch(frames)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression (found by the `vbus_message` fuzz target): texts were cut at
    /// `MAX_TEXT` bytes inside a character, so a long non-ASCII `Hello` label reached the
    /// broker as invalid UTF-8 ("text is not UTF-8"), and bodies longer than any encoder
    /// writes were accepted. Now: cut on a character boundary; longer bodies refused.
    #[test]
    fn long_texts_are_cut_on_a_character_boundary_and_longer_bodies_refused() {
        // Characters of 2, 3 and 4 bytes after 0 to 3 ASCII bytes: for each, the limit
        // falls inside a character at some offset (a test of "ä" alone would not: the
        // limit is even).
        let mut cut_inside = 0;
        for ch in ['ä', '€', '😀'] {
            for pad in 0..4 {
                let label = "a".repeat(pad) + &ch.to_string().repeat(MAX_TEXT);
                cut_inside += usize::from(!label.is_char_boundary(MAX_TEXT));
                let mut out = Vec::new();
                for msg in [
                    Message::Hello(Hello::new(label.clone())),
                    Message::Error(label.clone()),
                ] {
                    encode(&msg, &mut out);
                    assert!(out.len() - HEADER <= MAX_TEXT);
                    let back = decode(&out).unwrap();
                    let text = match &back {
                        Message::Hello(h) => &h.label,
                        Message::Error(text) => text,
                        _ => panic!("{back:?}"),
                    };
                    assert!(label.starts_with(text.as_str()) && text.len() + 3 >= MAX_TEXT);
                    assert!(!text.contains('\u{FFFD}'), "no replacement character");
                }
            }
        }
        assert!(cut_inside >= 6, "{cut_inside}");
        for kind in [Kind::Hello, Kind::Error] {
            let mut b = vec![MAGIC, kind as u8];
            b.resize(HEADER + MAX_TEXT + 1, b'x');
            assert!(
                matches!(decode(&b), Err(MessageError::Body { .. })),
                "{kind:?}"
            );
        }
    }

    #[test]
    fn every_kind_roundtrips() {
        let frame = frame::build(0x123, &[1, 2, 3], false, 0).unwrap();
        let fd = frame::build(0x1ABC_DEF0 | frame::EFF_FLAG, &[7; 48], true, 1).unwrap();
        let msgs = vec![
            Message::Frame {
                frame,
                timestamp: 42,
                own: true,
            },
            Message::Frame {
                frame: fd,
                timestamp: u64::MAX,
                own: false,
            },
            Message::SetFilters(vec![
                CanFilter::new(0x100, 0x700),
                CanFilter::new_inverted(1, 2),
            ]),
            Message::SetErrorMask(0x40),
            Message::SetRecvOwn(true),
            Message::SetTime(2_000_000),
            Message::StatsRequest,
            Message::StatsReply(Stats {
                frames: 1,
                bits: 2,
                busy_ns: 3,
                first_ns: 4,
                now_ns: 5,
                dropped: 6,
            }),
            Message::Hello(Hello::new("pid 12 bench-controller")),
            Message::Hello(Hello {
                label: "pid 13 candump".into(),
                one_frame_per_record: true,
                classic_only: true,
            }),
            Message::Hello(Hello {
                label: String::new(),
                one_frame_per_record: false,
                classic_only: true,
            }),
            Message::SetFdFrames(true),
            Message::SetFdFrames(false),
            Message::Welcome(Welcome {
                participant: 3,
                now_ns: 9,
                virtual_time: true,
                bitrate: 1,
                data_bitrate: 2,
            }),
            Message::Error("no".into()),
            Message::FrameBatch(vec![
                BatchedFrame {
                    frame,
                    timestamp: 7,
                    own: false,
                },
                BatchedFrame {
                    frame: fd,
                    timestamp: 8,
                    own: true,
                },
            ]),
        ];
        let mut buf = Vec::new();
        for m in msgs {
            encode(&m, &mut buf);
            assert_eq!(decode(&buf).unwrap(), m);
        }
    }

    #[test]
    fn garbage_is_named() {
        assert_eq!(decode(b"hello"), Err(MessageError::Short(5)));
        assert_eq!(decode(&[0u8; 32]), Err(MessageError::Magic(0)));
        let mut b = vec![MAGIC, 99];
        b.resize(16, 0);
        assert_eq!(decode(&b), Err(MessageError::Kind(99)));
        let mut b = vec![MAGIC, 1];
        b.resize(16 + 5, 0);
        assert!(matches!(
            decode(&b),
            Err(MessageError::Body {
                kind: Kind::Frame,
                len: 5
            })
        ));
        let mut b = vec![MAGIC, 1];
        b.resize(16 + 16, 0);
        b[16 + 4] = 12; // classical frame claiming 12 bytes
        assert!(matches!(
            decode(&b),
            Err(MessageError::Frame(RawFrameError::ClassicLength(12)))
        ));
    }

    #[test]
    fn a_record_of_any_kind_gets_the_same_header_checks_first() {
        let long = vec![MAGIC; MAX_MESSAGE + 1];
        let mut magic = vec![0u8; HEADER];
        magic[1] = Kind::FrameBatch as u8;
        let cases: [(&[u8], &str); 3] = [
            (
                b"short",
                "message of 5 bytes is shorter than the 16-byte header",
            ),
            (
                &long,
                "message of 2833 bytes is longer than any valid message (2832 bytes)",
            ),
            (
                &magic,
                "bad magic byte 0x00 (expected 0xcb): not a virtual-bus message",
            ),
        ];
        for (bytes, text) in cases {
            assert_eq!(decode(bytes).unwrap_err().to_string(), text);
            assert_eq!(decode_batch(bytes, |_| {}).unwrap_err().to_string(), text);
        }
    }

    #[test]
    fn batch_framing_errors_are_named_and_nothing_is_handed_over() {
        let f = frame::build(0x123, &[1, 2, 3], false, 0).unwrap();
        let mut b = Vec::new();
        begin_batch(&mut b);
        for i in 0..3 {
            push_batch_entry(&mut b, &f, i, false);
        }
        assert_eq!(batch_len(&b), 3);
        assert!(is_batch(&b));
        let mut seen = Vec::new();
        assert_eq!(decode_batch(&b, |x| seen.push(x.timestamp)), Ok(3));
        assert_eq!(seen, [0, 1, 2]);

        // One byte short: the last entry runs past the end; no frame is handed over.
        let mut handed = 0;
        let e = decode_batch(&b[..b.len() - 1], |_| handed += 1).unwrap_err();
        assert!(
            e.to_string().contains("entry 2 of 3 runs past the end"),
            "{e}"
        );
        assert_eq!(handed, 0);
        // A count that claims more entries than there are.
        let mut more = b.clone();
        more[4] = 4;
        assert!(
            decode(&more)
                .unwrap_err()
                .to_string()
                .contains("entry 3 of 4")
        );
        // Trailing bytes, a bad size byte, an empty batch.
        let mut tail = b.clone();
        tail.push(0);
        assert!(
            decode(&tail)
                .unwrap_err()
                .to_string()
                .contains("1 bytes after")
        );
        let mut size = b.clone();
        size[HEADER + 9] = 20;
        assert!(
            decode(&size)
                .unwrap_err()
                .to_string()
                .contains("frame size 20")
        );
        let mut empty = Vec::new();
        begin_batch(&mut empty);
        assert!(decode(&empty).unwrap_err().to_string().contains("0 frames"));
    }

    #[test]
    fn a_full_batch_of_fd_frames_fits_the_largest_message() {
        let fd = frame::build(0x7FF, &[0xFF; 64], true, 1).unwrap();
        let mut b = Vec::new();
        begin_batch(&mut b);
        while !batch_is_full(&b) {
            push_batch_entry(&mut b, &fd, u64::MAX, true);
        }
        assert_eq!(b.len(), MAX_MESSAGE);
        assert_eq!(decode_batch(&b, |_| {}), Ok(MAX_BATCH_FRAMES));
    }
}
