//! The socketcand wire protocol, raw mode: parsing what a client sends, formatting what
//! the server sends.
//!
//! Everything on the TCP stream is ASCII *elements* `< word args... >`. The client sends
//! commands (`< open vcan0 >`, `< rawmode >`, `< send 123 2 de ad >`, `< echo >`); the
//! server answers `< hi >` on connect, `< ok >` to a mode change, echoes `< echo >`, and
//! in raw mode writes every bus frame as `< frame ID SEC.USEC DATA >`.
//!
//! The formats are those of linux-can/socketcand (`state_raw.c`, `doc/protocol.md`)
//! and of python-can's `socketcand` interface (4.6), which is the client that matters
//! most:
//!
//! * ids are hex, 3 digits standard and 8 digits extended, and *the digit count* decides:
//!   `< send 00000123 ... >` is an extended frame (socketcand's `element_length == 8`),
//!   python-can likewise reads an id of other than 3 digits as extended;
//! * `send`'s length is decimal 0..8 (socketcand's `%hhu`; python-can writes it as hex,
//!   which is the same for 0..8), the bytes hex with 1 or 2 digits each (python-can
//!   writes `{x:x}`, without padding), separated by spaces;
//! * received data is written as upper-case hex *without* separators, and an empty
//!   payload still has its separating space (`< frame 123 1.000000  >`): python-can
//!   splits the element on spaces and reads the third field as the data;
//! * CAN FD: `< fdsend ID FLAGS LEN DATA >` and `< fdframe ID FLAGS SEC.USEC DATA >` as in
//!   socketcand's current raw mode. python-can 4.6's client knows neither (it logs and
//!   skips an `fdframe`), so a python-can controller sees classical frames only;
//! * errors are `< error TEXT >`, an unknown command `< error unknown command >` exactly
//!   as socketcand says it. Beware: python-can parses *every* `< error ... >` as an
//!   error frame `< error CLASS SEC.USEC >` and raises on other text, so a python-can
//!   client that provokes an error reply sees an exception — but python-can never sends
//!   a malformed command itself.
//!
//! [`Framer`] splits the byte stream into elements, whatever the TCP segmentation: an
//! element may arrive a byte at a time, and several may come in one read.

use std::fmt::Write as _;

use thiserror::Error;

use crate::bus::Timestamp;
use crate::frame::{self, CanAnyFrame, EFF_FLAG, EFF_MASK, RTR_FLAG};

/// The greeting the server sends on connect.
pub const HI: &str = "< hi >";
/// The answer to `open`, `rawmode` and `bcmmode`.
pub const OK: &str = "< ok >";
/// The echo command and its answer.
pub const ECHO: &str = "< echo >";
/// The longest element accepted (the longest legal one, an `fdsend` of 64 bytes written
/// with spaces, is about 230 characters).
pub const MAX_ELEMENT: usize = 512;
/// The longest channel name `open` accepts (socketcand's limit).
pub const MAX_CHANNEL: usize = 16;
/// The longest access token `open` accepts.
pub const MAX_TOKEN: usize = 64;

/// One command from a client.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// `< open CHANNEL >`: select the bus (only valid before one is open); `< open
    /// CHANNEL TOKEN >` with this server's access token (an extension of socketcand's
    /// protocol: python-can sends it as its channel, `channel="vcan0 TOKEN"`).
    Open {
        /// The channel name.
        channel: String,
        /// The access token, if one was given.
        token: Option<String>,
    },
    /// `< rawmode >`: receive every frame from now on.
    RawMode,
    /// `< bcmmode >`: back to the broadcast-manager mode (no frames are forwarded).
    BcmMode,
    /// `< echo >`: answered with `< echo >`.
    Echo,
    /// `< send ... >`, `< sendrtr ... >` or `< fdsend ... >`: one frame to transmit.
    Send(CanAnyFrame),
}

/// Why a client's element is not a command this server carries out.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CommandError {
    /// `< >`.
    #[error("empty command")]
    Empty,
    /// Not ASCII (the protocol is ASCII; the text is shown escaped).
    #[error("not ASCII text: {0}")]
    NotAscii(String),
    /// A word socketcand does not know.
    #[error("unknown command")]
    Unknown(String),
    /// A socketcand command this server does not implement (BCM jobs, ISO-TP, control
    /// mode): raw mode is what it serves.
    #[error(
        "'{0}' is not supported by this server (raw mode only: open, rawmode, bcmmode, echo, send, sendrtr, fdsend)"
    )]
    Unsupported(String),
    /// A known command with wrong arguments.
    #[error("syntax error in '{command}': {what}")]
    Syntax {
        /// The command word.
        command: String,
        /// What is wrong.
        what: String,
    },
}

impl CommandError {
    /// The `< error ... >` element the server answers with.
    pub fn reply(&self) -> String {
        error_element(&self.to_string())
    }
}

/// `< error TEXT >`, with any `<` or `>` in the text replaced (they would end the element
/// early in the client's parser) and the text cut to a sane length.
pub fn error_element(text: &str) -> String {
    let clean: String = text
        .chars()
        .map(|c| match c {
            '<' | '>' => '\'',
            c if c.is_ascii_graphic() || c == ' ' => c,
            _ => '?',
        })
        // Whole within the 256 bytes python-can reads its handshake answers with.
        .take(240)
        .collect();
    format!("< error {clean} >")
}

/// A printable, bounded rendering of bytes from a client, for logs.
pub fn show(bytes: &[u8]) -> String {
    let mut s: String = bytes
        .iter()
        .take(120)
        .flat_map(|b| std::ascii::escape_default(*b))
        .map(char::from)
        .collect();
    if bytes.len() > 120 {
        let _ = write!(s, "... ({} bytes)", bytes.len());
    }
    s
}

fn syntax(command: &str, what: impl Into<String>) -> CommandError {
    CommandError::Syntax {
        command: command.to_string(),
        what: what.into(),
    }
}

/// Parses a hex id the socketcand way: 1..8 hex digits; 8 digits make it extended.
/// Returns the id word with `CAN_EFF_FLAG` when extended.
fn parse_id(command: &str, text: &str) -> Result<u32, CommandError> {
    if text.is_empty() || text.len() > 8 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(syntax(
            command,
            format!("id '{text}': expected 1 to 8 hex digits (8 digits = extended id)"),
        ));
    }
    let id = u32::from_str_radix(text, 16).map_err(|e| syntax(command, e.to_string()))?;
    if text.len() == 8 {
        if id > EFF_MASK {
            return Err(syntax(
                command,
                format!("extended id {text} is above 1FFFFFFF"),
            ));
        }
        Ok(id | EFF_FLAG)
    } else if id > 0x7FF {
        Err(syntax(
            command,
            format!(
                "standard id {text} is above 7FF (write an extended id with 8 digits, e.g. {id:08X})"
            ),
        ))
    } else {
        Ok(id)
    }
}

fn parse_len(command: &str, text: &str, max: usize) -> Result<usize, CommandError> {
    match text.parse::<usize>() {
        Ok(n) if n <= max && text.len() <= 2 => Ok(n),
        _ => Err(syntax(
            command,
            format!("length '{text}': expected a decimal number 0..{max}"),
        )),
    }
}

fn parse_bytes(command: &str, words: &[&str], len: usize) -> Result<Vec<u8>, CommandError> {
    if words.len() != len {
        return Err(syntax(
            command,
            format!("length {len} but {} data bytes", words.len()),
        ));
    }
    words
        .iter()
        .map(|w| {
            if w.is_empty() || w.len() > 2 || !w.bytes().all(|b| b.is_ascii_hexdigit()) {
                Err(syntax(
                    command,
                    format!("data byte '{w}': expected 1 or 2 hex digits"),
                ))
            } else {
                u8::from_str_radix(w, 16).map_err(|e| syntax(command, e.to_string()))
            }
        })
        .collect()
}

fn built(
    command: &str,
    r: Result<CanAnyFrame, frame::RawFrameError>,
) -> Result<Command, CommandError> {
    r.map(Command::Send)
        .map_err(|e| syntax(command, e.to_string()))
}

fn no_args(word: &str, args: &[&str], cmd: Command) -> Result<Command, CommandError> {
    if args.is_empty() {
        Ok(cmd)
    } else {
        Err(syntax(
            word,
            format!("takes no arguments, got '{}'", args.join(" ")),
        ))
    }
}

/// Parses one element (`< ... >`, as [`Framer`] yields it) into a command.
pub fn parse_command(element: &[u8]) -> Result<Command, CommandError> {
    let Ok(text) = std::str::from_utf8(element) else {
        return Err(CommandError::NotAscii(show(element)));
    };
    if !text.is_ascii() {
        return Err(CommandError::NotAscii(show(element)));
    }
    let inner = text
        .strip_prefix('<')
        .and_then(|t| t.strip_suffix('>'))
        .unwrap_or(text);
    let words: Vec<&str> = inner.split_ascii_whitespace().collect();
    let Some((&word, args)) = words.split_first() else {
        return Err(CommandError::Empty);
    };
    match word {
        "open" => match args {
            [name, ..] if name.len() > MAX_CHANNEL => Err(syntax(
                word,
                format!("channel '{name}' is longer than {MAX_CHANNEL} characters"),
            )),
            [name] => Ok(Command::Open {
                channel: name.to_string(),
                token: None,
            }),
            [_, token] if token.len() > MAX_TOKEN => Err(syntax(
                word,
                format!("an access token is at most {MAX_TOKEN} characters"),
            )),
            [name, token] => Ok(Command::Open {
                channel: name.to_string(),
                token: Some(token.to_string()),
            }),
            _ => Err(syntax(
                word,
                "expected a channel name and perhaps an access token: < open vcan0 [TOKEN] >",
            )),
        },
        "rawmode" => no_args(word, args, Command::RawMode),
        "bcmmode" => no_args(word, args, Command::BcmMode),
        "echo" => no_args(word, args, Command::Echo),
        "send" => {
            let [id, len, data @ ..] = args else {
                return Err(syntax(word, "expected < send ID LEN [BYTE]... >"));
            };
            let id = parse_id(word, id)?;
            let len = parse_len(word, len, 8)?;
            let data = parse_bytes(word, data, len)?;
            built(word, frame::build(id, &data, false, 0))
        }
        "sendrtr" => {
            let [id, len] = args else {
                return Err(syntax(word, "expected < sendrtr ID LEN >"));
            };
            let id = parse_id(word, id)?;
            let len = parse_len(word, len, 8)?;
            built(word, frame::build(id | RTR_FLAG, &[0; 8][..len], false, 0))
        }
        "fdsend" => {
            let [id, flags, len, data @ ..] = args else {
                return Err(syntax(word, "expected < fdsend ID FLAGS LEN [BYTE]... >"));
            };
            let id = parse_id(word, id)?;
            let flags = match u8::from_str_radix(flags, 16) {
                // BRS 0x1, ESI 0x2, FDF 0x4 (the kernel's own marker of an FD frame).
                Ok(f) if f & !0x07 == 0 && flags.len() <= 2 => f,
                _ => {
                    return Err(syntax(
                        word,
                        format!("flags '{flags}': expected hex 0..7 (1 = BRS, 2 = ESI, 4 = FDF)"),
                    ));
                }
            };
            let len = parse_len(word, len, 64)?;
            if !frame::is_valid_fd_len(len) {
                return Err(syntax(
                    word,
                    format!("length {len}: CAN FD lengths are 0-8, 12, 16, 20, 24, 32, 48, 64"),
                ));
            }
            let data = parse_bytes(word, data, len)?;
            built(word, frame::build(id, &data, true, flags & 0x03))
        }
        "add" | "update" | "delete" | "filter" | "muxfilter" | "subscribe" | "unsubscribe"
        | "controlmode" | "statistics" | "isotpmode" | "isotpconf" | "sendpdu" => {
            Err(CommandError::Unsupported(word.to_string()))
        }
        other => Err(CommandError::Unknown(other.to_string())),
    }
}

/// The element the server writes for a frame received from the bus at `at`.
///
/// `< frame ID SEC.USEC DATA >` (classical), `< fdframe ID FLAGS SEC.USEC DATA >`
/// (CAN FD, flags as the kernel reports them: BRS 1, ESI 2, FDF 4), `< rtr ID SEC.USEC
/// LEN >` (remote, as socketcand's protocol document writes it) and `< error CLASS
/// SEC.USEC >` (error frames, class without the error flag).
pub fn format_frame(f: &CanAnyFrame, at: Timestamp) -> String {
    let mut s = String::with_capacity(48);
    let id = if frame::is_extended(f) {
        format!("{:08X}", frame::raw_id(f))
    } else {
        format!("{:03X}", frame::raw_id(f))
    };
    match f {
        CanAnyFrame::Error(_) => {
            let _ = write!(s, "< error {:03X} {at} >", frame::id_word(f) & EFF_MASK);
            return s;
        }
        CanAnyFrame::Remote(_) => {
            let _ = write!(s, "< rtr {id} {at} {} >", frame::len_field(f));
            return s;
        }
        CanAnyFrame::Fd(fd) => {
            let _ = write!(s, "< fdframe {id} {:02X} {at} ", fd.flags().bits() & 0x0F);
        }
        CanAnyFrame::Normal(_) => {
            let _ = write!(s, "< frame {id} {at} ");
        }
    }
    for b in frame::payload(f) {
        let _ = write!(s, "{b:02X}");
    }
    s.push_str(" >");
    s
}

/// What [`Framer`] found in the stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Piece {
    /// One complete element `< ... >`.
    Element(Vec<u8>),
    /// Bytes that cannot be (part of) an element: text outside `< >`, an element cut
    /// short by a new `<`, or one longer than [`MAX_ELEMENT`]. They are dropped.
    Garbage(Vec<u8>),
}

/// Splits a client's byte stream into elements, as socketcand's `receive_command` does
/// (from a `<` to the next `>`), but stricter about what it drops.
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
}

impl Framer {
    /// An empty framer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends bytes read from the stream.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete element or piece of garbage, if the buffer holds one.
    pub fn next_piece(&mut self) -> Option<Piece> {
        if self.buf.is_empty() {
            return None;
        }
        // Whitespace between elements is allowed; anything else before a '<' is not.
        let lead = self
            .buf
            .iter()
            .take_while(|b| b.is_ascii_whitespace())
            .count();
        if lead > 0 {
            self.buf.drain(..lead);
            return self.next_piece();
        }
        if self.buf[0] != b'<' {
            let end = self
                .buf
                .iter()
                .position(|&b| b == b'<')
                .unwrap_or(self.buf.len());
            return Some(Piece::Garbage(self.buf.drain(..end).collect()));
        }
        for (i, &b) in self.buf.iter().enumerate().skip(1) {
            match b {
                b'>' => return Some(Piece::Element(self.buf.drain(..=i).collect())),
                // A new element starts before this one ended: this one is garbage.
                b'<' => return Some(Piece::Garbage(self.buf.drain(..i).collect())),
                _ if i + 1 >= MAX_ELEMENT => {
                    return Some(Piece::Garbage(self.buf.drain(..=i).collect()));
                }
                _ => {}
            }
        }
        None
    }

    /// What is left of an element not yet complete (what a client leaving mid-command
    /// leaves behind).
    pub fn pending(&self) -> &[u8] {
        &self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::ERR_FLAG;

    fn frame(word: u32, data: &[u8]) -> CanAnyFrame {
        frame::build(word, data, false, 0).unwrap()
    }

    fn cmd(text: &str) -> Result<Command, CommandError> {
        parse_command(text.as_bytes())
    }

    #[test]
    fn parses_what_python_can_sends() {
        // python-can 4.6: f"< send {id:03X} {dlc:X} {' '.join(f'{x:x}' for x in data)} >"
        assert_eq!(
            cmd("< send 020 8 a2 1 0 0 0 0 0 10 >").unwrap(),
            Command::Send(frame(0x020, &[0xA2, 1, 0, 0, 0, 0, 0, 0x10]))
        );
        assert_eq!(
            cmd("< send 1AAAAAAA 2 1 F1 >").unwrap(),
            Command::Send(frame(0x1AAA_AAAA | EFF_FLAG, &[1, 0xF1]))
        );
        assert_eq!(
            cmd("< send 123 0  >").unwrap(),
            Command::Send(frame(0x123, &[]))
        );
        assert_eq!(
            cmd("< open vcan0 >").unwrap(),
            Command::Open {
                channel: "vcan0".into(),
                token: None
            }
        );
        assert_eq!(
            cmd("< open vcan0 0123abcd >").unwrap(),
            Command::Open {
                channel: "vcan0".into(),
                token: Some("0123abcd".into())
            }
        );
        assert_eq!(cmd("< rawmode >").unwrap(), Command::RawMode);
        assert_eq!(cmd("<bcmmode>").unwrap(), Command::BcmMode);
        assert_eq!(cmd("< echo >").unwrap(), Command::Echo);
    }

    #[test]
    fn eight_digits_make_an_extended_id() {
        assert_eq!(
            cmd("< send 00000123 1 ff >").unwrap(),
            Command::Send(frame(0x123 | EFF_FLAG, &[0xFF]))
        );
        let e = cmd("< send 800 0 >").unwrap_err().to_string();
        assert!(e.contains("above 7FF") && e.contains("00000800"), "{e}");
        let e = cmd("< send 3FFFFFFF 0 >").unwrap_err().to_string();
        assert!(e.contains("above 1FFFFFFF"), "{e}");
    }

    #[test]
    fn remote_and_fd_frames() {
        assert_eq!(
            cmd("< sendrtr 123 4 >").unwrap(),
            Command::Send(frame(0x123 | RTR_FLAG, &[0; 4]))
        );
        let data: Vec<String> = (0..12).map(|i| format!("{i:x}")).collect();
        let fd = cmd(&format!("< fdsend 230 1 12 {} >", data.join(" "))).unwrap();
        let want = frame::build(0x230, &(0u8..12).collect::<Vec<_>>(), true, 1).unwrap();
        assert_eq!(fd, Command::Send(want));
        let e = cmd("< fdsend 230 1 10 0 0 0 0 0 0 0 0 0 0 >")
            .unwrap_err()
            .to_string();
        assert!(e.contains("CAN FD lengths"), "{e}");
        let e = cmd("< fdsend 230 8 0 >").unwrap_err().to_string();
        assert!(e.contains("flags '8'"), "{e}");
    }

    #[test]
    fn malformed_commands_say_what_is_wrong() {
        for (text, want) in [
            ("< >", "empty command"),
            ("< frobnicate >", "unknown command"),
            ("< send >", "expected < send ID LEN"),
            ("< send 12G 0 >", "id '12G'"),
            ("< send 123 9 0 0 0 0 0 0 0 0 0 >", "length '9'"),
            ("< send 123 C 0 >", "length 'C'"),
            ("< send 123 2 11 >", "length 2 but 1 data bytes"),
            ("< send 123 1 100 >", "data byte '100'"),
            ("< send 123 1 zz >", "data byte 'zz'"),
            ("< open >", "a channel name and perhaps an access token"),
            (
                "< open a b c >",
                "a channel name and perhaps an access token",
            ),
            (
                "< open a 0123456789012345678901234567890123456789012345678901234567890123x >",
                "at most 64 characters",
            ),
            ("< open averyveryverylongname >", "longer than 16"),
            ("< rawmode now >", "takes no arguments"),
            ("< add 1 0 123 8 11 22 33 44 55 66 77 88 >", "not supported"),
            ("< subscribe 0 0 123 >", "not supported"),
        ] {
            let e = cmd(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
        let e = parse_command(b"< send \xff >").unwrap_err();
        assert!(matches!(e, CommandError::NotAscii(_)), "{e:?}");
    }

    #[test]
    fn error_replies_are_socketcand_elements() {
        assert_eq!(
            cmd("< frobnicate >").unwrap_err().reply(),
            "< error unknown command >"
        );
        // A '>' from the client must not end the reply early.
        let r = error_element("bad 'x>y' <z");
        assert_eq!(r, "< error bad 'x'y' 'z >");
        assert_eq!(r.matches('>').count(), 1);
    }

    #[test]
    fn formats_frames_as_socketcand_does() {
        let at = Timestamp(1_700_000_000_123_456_789);
        assert_eq!(
            format_frame(&frame(0x123, &[0x11, 0x22, 0x33, 0x44]), at),
            "< frame 123 1700000000.123456 11223344 >"
        );
        // An empty payload keeps its space: python-can reads the third field as data.
        assert_eq!(
            format_frame(&frame(0x7FF, &[]), Timestamp(2_000_001_000)),
            "< frame 7FF 2.000001  >"
        );
        assert_eq!(
            format_frame(&frame(0x1234 | EFF_FLAG, &[0xAB]), Timestamp(0)),
            "< frame 00001234 0.000000 AB >"
        );
        assert_eq!(
            format_frame(&frame(0x123 | RTR_FLAG, &[0; 3]), Timestamp(0)),
            "< rtr 123 0.000000 3 >"
        );
        let fd = frame::build(0x230, &[1, 2, 3], true, 1).unwrap();
        let line = format_frame(&fd, Timestamp(0));
        assert!(
            line.starts_with("< fdframe 230 ") && line.ends_with(" 0.000000 010203 >"),
            "{line}"
        );
        assert_eq!(
            format_frame(&frame(ERR_FLAG | 0x04, &[0; 8]), Timestamp(0)),
            "< error 004 0.000000 >"
        );
    }

    #[test]
    fn a_sent_frame_formats_back_to_itself() {
        for text in [
            "< send 123 3 1 2 3 >",
            "< send 1FFFFFFF 0 >",
            "< send 000 8 ff ff ff ff ff ff ff ff >",
        ] {
            let Command::Send(f) = cmd(text).unwrap() else {
                panic!()
            };
            let line = format_frame(&f, Timestamp(0));
            let parts: Vec<&str> = line.split(' ').collect();
            let data: Vec<String> = frame::payload(&f)
                .iter()
                .map(|b| format!("{b:02X}"))
                .collect();
            assert_eq!(parts[4], data.concat(), "{text} -> {line}");
            assert_eq!(
                u32::from_str_radix(parts[2], 16).unwrap(),
                frame::raw_id(&f)
            );
        }
    }

    fn pieces(chunks: &[&[u8]]) -> Vec<Piece> {
        let mut f = Framer::new();
        let mut out = Vec::new();
        for c in chunks {
            f.push(c);
            while let Some(p) = f.next_piece() {
                out.push(p);
            }
        }
        out
    }

    fn el(s: &str) -> Piece {
        Piece::Element(s.as_bytes().to_vec())
    }

    #[test]
    fn framer_reassembles_elements_across_reads() {
        let bytes = b"< open vcan0 >< rawmode >\n< send 123 1 ff >";
        let want = vec![
            el("< open vcan0 >"),
            el("< rawmode >"),
            el("< send 123 1 ff >"),
        ];
        assert_eq!(pieces(&[bytes]), want);
        // One byte at a time: the same elements.
        let singles: Vec<&[u8]> = bytes.chunks(1).collect();
        assert_eq!(pieces(&singles), want);
    }

    #[test]
    fn framer_drops_garbage_and_keeps_going() {
        let got = pieces(&[b"hello< echo >junk < send 1 < echo >"]);
        assert_eq!(
            got,
            vec![
                Piece::Garbage(b"hello".to_vec()),
                el("< echo >"),
                Piece::Garbage(b"junk ".to_vec()),
                Piece::Garbage(b"< send 1 ".to_vec()),
                el("< echo >"),
            ]
        );
        let long = vec![b'x'; MAX_ELEMENT * 2];
        let mut f = Framer::new();
        f.push(b"<");
        f.push(&long);
        let Some(Piece::Garbage(g)) = f.next_piece() else {
            panic!()
        };
        assert_eq!(g.len(), MAX_ELEMENT);
        f.push(b"< echo >");
        let mut rest = Vec::new();
        while let Some(p) = f.next_piece() {
            rest.push(p);
        }
        assert_eq!(rest.last(), Some(&el("< echo >")));
    }

    #[test]
    fn framer_keeps_an_incomplete_element_pending() {
        let mut f = Framer::new();
        f.push(b"< echo >< send 123 2 1");
        assert_eq!(f.next_piece(), Some(el("< echo >")));
        assert_eq!(f.next_piece(), None);
        assert_eq!(f.pending(), b"< send 123 2 1");
    }
}
