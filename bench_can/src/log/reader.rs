//! Reading logs, with errors that say where and what.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::syntax::{FrameSyntaxError, parse_frame};
use super::{Direction, Record};
use crate::bus::Timestamp;

/// Longest line accepted; a real candump line is under 200 bytes. Past this the input is
/// not a log (a binary file, say) and reading it whole would only waste memory.
const MAX_LINE: usize = 4096;

/// What is wrong with one line of a log.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LineError {
    /// The line has the wrong number of fields.
    #[error("expected \"(SECONDS.MICROSECONDS) INTERFACE ID#DATA\", found {0} field(s)")]
    Fields(usize),
    /// The timestamp is not `(seconds.microseconds)`.
    #[error(
        "timestamp \"{0}\": expected (SECONDS.MICROSECONDS) with six digits after the point, e.g. (1700000000.000100)"
    )]
    Timestamp(String),
    /// The direction field is neither `R` nor `T`.
    #[error("direction \"{0}\": expected R (received) or T (transmitted)")]
    Direction(String),
    /// The frame field is malformed.
    #[error(transparent)]
    Frame(#[from] FrameSyntaxError),
    /// The line is not UTF-8 text.
    #[error("not UTF-8 text")]
    NotUtf8,
    /// The line is longer than any log line.
    #[error("line longer than {MAX_LINE} bytes: not a candump log")]
    TooLong,
}

/// An error reading or writing a log. Messages start with `FILE:LINE:` where there is
/// a line.
#[derive(Debug, Error)]
pub enum LogError {
    /// The file could not be opened or created.
    #[error("{}: {error}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: io::Error,
    },
    /// Reading failed.
    #[error("{file}:{line}: {error}")]
    Read {
        /// The file.
        file: String,
        /// The line being read.
        line: u64,
        /// The OS error.
        error: io::Error,
    },
    /// A line is malformed.
    #[error("{file}:{line}: {error}")]
    Line {
        /// The file.
        file: String,
        /// The line, counted from 1.
        line: u64,
        /// What is wrong with it.
        error: LineError,
    },
    /// Writing failed.
    #[error("{file}: cannot write: {error}")]
    Write {
        /// The file.
        file: String,
        /// The OS error.
        error: io::Error,
    },
    /// An interface name that would make the line unreadable.
    #[error("interface name \"{0}\": must be non-empty and contain no whitespace")]
    Interface(String),
}

fn parse_timestamp(field: &str) -> Result<Timestamp, LineError> {
    let bad = || LineError::Timestamp(field.to_string());
    let inner = field
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(bad)?;
    let (secs, micros) = inner.split_once('.').ok_or_else(bad)?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !digits(secs) || micros.len() != 6 || !digits(micros) {
        return Err(bad());
    }
    let secs: u64 = secs.parse().map_err(|_| bad())?;
    let micros: u64 = micros.parse().map_err(|_| bad())?;
    secs.checked_mul(1_000_000_000)
        .and_then(|ns| ns.checked_add(micros * 1_000))
        .map(Timestamp)
        .ok_or_else(bad)
}

pub(super) fn parse_line(line: &str) -> Result<Record, LineError> {
    let fields: Vec<&str> = line.split_ascii_whitespace().collect();
    let (ts, interface, frame, direction) = match fields[..] {
        [ts, iface, frame] => (ts, iface, frame, None),
        [ts, iface, frame, dir] => (ts, iface, frame, Some(dir)),
        _ => return Err(LineError::Fields(fields.len())),
    };
    let timestamp = parse_timestamp(ts)?;
    let frame = parse_frame(frame)?;
    let direction = match direction {
        None => None,
        Some("R" | "r") => Some(Direction::Received),
        Some("T" | "t") => Some(Direction::Transmitted),
        Some(other) => return Err(LineError::Direction(other.to_string())),
    };
    Ok(Record {
        timestamp,
        interface: interface.to_string(),
        frame,
        direction,
    })
}

/// Reads a candump log record by record.
///
/// Blank lines are skipped, as python-can does. A malformed line is an error naming the
/// file and line; iteration may go on past it (the next call reads the next line). An
/// I/O error ends the iteration.
pub struct LogReader<R> {
    input: R,
    file: String,
    line: u64,
    buf: Vec<u8>,
    done: bool,
}

impl<R> std::fmt::Debug for LogReader<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogReader")
            .field("file", &self.file)
            .field("line", &self.line)
            .finish()
    }
}

impl LogReader<BufReader<File>> {
    /// Opens a log file. Errors call it by `path` as given.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|error| LogError::Open {
            path: path.to_path_buf(),
            error,
        })?;
        Ok(LogReader::new(
            BufReader::new(file),
            path.display().to_string(),
        ))
    }
}

impl<R: BufRead> LogReader<R> {
    /// Reads from `input`; `name` is what errors call it.
    pub fn new(input: R, name: impl Into<String>) -> Self {
        LogReader {
            input,
            file: name.into(),
            line: 0,
            buf: Vec::with_capacity(128),
            done: false,
        }
    }

    /// The number of the line read last (1-based; 0 before the first).
    pub fn line(&self) -> u64 {
        self.line
    }

    /// What errors call the input.
    pub fn name(&self) -> &str {
        &self.file
    }

    /// Reads one line into `buf` (without the newline); false at the end. An over-long
    /// line is consumed to its end and reported.
    fn read_line(&mut self) -> Result<Option<bool>, io::Error> {
        self.buf.clear();
        let n = (&mut self.input)
            .take(MAX_LINE as u64 + 1)
            .read_until(b'\n', &mut self.buf)?;
        if n == 0 {
            return Ok(None);
        }
        self.line += 1;
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
            return Ok(Some(true));
        }
        if self.buf.len() <= MAX_LINE {
            return Ok(Some(true)); // the last line, without a newline
        }
        // Skip the rest of the over-long line.
        loop {
            let chunk = self.input.fill_buf()?;
            if chunk.is_empty() {
                break;
            }
            match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => {
                    self.input.consume(i + 1);
                    break;
                }
                None => {
                    let len = chunk.len();
                    self.input.consume(len);
                }
            }
        }
        Ok(Some(false))
    }

    /// The next record, `Ok(None)` at the end of the log.
    pub fn next_record(&mut self) -> Result<Option<Record>, LogError> {
        loop {
            if self.done {
                return Ok(None);
            }
            let fits = match self.read_line() {
                Ok(Some(fits)) => fits,
                Ok(None) => {
                    self.done = true;
                    return Ok(None);
                }
                Err(error) => {
                    self.done = true;
                    return Err(LogError::Read {
                        file: self.file.clone(),
                        line: self.line + 1,
                        error,
                    });
                }
            };
            let at = |error| LogError::Line {
                file: self.file.clone(),
                line: self.line,
                error,
            };
            if !fits {
                return Err(at(LineError::TooLong));
            }
            let Ok(text) = std::str::from_utf8(&self.buf) else {
                return Err(at(LineError::NotUtf8));
            };
            let text = text.trim();
            if text.is_empty() {
                continue;
            }
            return parse_line(text).map(Some).map_err(at);
        }
    }
}

impl<R: BufRead> Iterator for LogReader<R> {
    type Item = Result<Record, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}
