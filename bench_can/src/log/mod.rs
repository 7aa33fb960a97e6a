//! candump logs: the can-utils log format, written and read.
//!
//! Every frame the harness sees is logged in the format `candump -L` writes, because
//! that is what the people debugging a bench already have tools for: `canplayer`
//! replays it onto an interface, python-can's `can.LogReader` opens it by its `.log`
//! extension, cantools decodes it against a DBC, and it is plain text a diff can read.
//! One line per frame:
//!
//! ```text
//! (1700000000.000100) vcan0 123#DEADBEEF
//! (1700000000.000250) vcan0 18FF1234#0102
//! (1700000000.000400) vcan0 123#R4
//! (1700000000.000550) vcan0 7F0##5000102030405060708090A0B
//! (1700000000.000700) vcan0 20000080#0000000000000000
//! ```
//!
//! * the timestamp in seconds with exactly six decimals (a [`Timestamp`] is in
//!   nanoseconds; the log keeps microseconds, as candump does);
//! * the interface name (no spaces; keep it alphanumeric, `vcan0`, `bench`, for cantools,
//!   whose pattern accepts nothing else — [`interface_name`] turns a bus string into one);
//! * the frame in cansend's `ID#DATA` syntax ([`parse_frame`], [`FrameText`]): 3 hex
//!   digits for a standard id, 8 for an extended one, `R` for remote frames, `##` and a
//!   flags digit for CAN FD, error frames with `CAN_ERR_FLAG` in the id;
//! * optionally ` R` or ` T` (received / transmitted), which `candump -x` appends. The
//!   reader accepts it; the writer adds it only when asked ([`LogWriter::set_direction`]).
//!
//! [`LogWriter`] is buffered (a lockstep run logs far faster than one `write` per frame
//! allows) and flushes on [`LogWriter::flush`] and when dropped. [`LogReader`] yields
//! [`Record`]s; its errors name the file and line and what is wrong, e.g.
//! `run.log:17: data "ABC": odd number of hex digits`.
//!
//! What is not supported: the `_DLC` suffix (a raw DLC of 9–15 on an 8-byte classical
//! frame, `123#1122334455667788_E`), because the frame types have no place for it; such
//! a line is an error, not silently changed.

mod reader;
mod syntax;
mod writer;

use std::fmt;

pub use reader::{LineError, LogError, LogReader};
pub use syntax::{
    FilterText, FrameSyntaxError, FrameText, format_frame, parse_filter, parse_frame,
};
pub use writer::LogWriter;

use crate::bus::Timestamp;
use crate::frame::CanAnyFrame;

/// Which way a frame went on the interface that logged it (`candump -x`'s last field).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// `R`: received from the bus.
    Received,
    /// `T`: transmitted by the logging node.
    Transmitted,
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::Received => "R",
            Direction::Transmitted => "T",
        })
    }
}

/// One line of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// When the frame was on the bus (the log keeps whole microseconds).
    pub timestamp: Timestamp,
    /// The interface name as logged.
    pub interface: String,
    /// The frame.
    pub frame: CanAnyFrame,
    /// `R`/`T`, when the log has it.
    pub direction: Option<Direction>,
}

impl fmt::Display for Record {
    /// The log line, without the newline.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "({}) {} {}",
            self.timestamp,
            self.interface,
            FrameText(&self.frame)
        )?;
        match self.direction {
            Some(d) => write!(f, " {d}"),
            None => Ok(()),
        }
    }
}

impl Record {
    /// Parses one log line (without its newline).
    pub fn parse(line: &str) -> Result<Record, LineError> {
        reader::parse_line(line)
    }
}

/// The interface name to log for a bus string: the part after the backend, so
/// `socketcan:vcan0` logs as `vcan0` (what candump would write) and `virtual:bench` as
/// `bench` (replay it with `canplayer -I run.log vcan0=bench`).
pub fn interface_name(bus: &str) -> &str {
    bus.split_once(':').map_or(bus, |(_, channel)| channel)
}
