//! Writing logs.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use super::reader::LogError;
use super::syntax::FrameText;
use super::{Direction, Record};
use crate::bus::{Received, Timestamp};
use crate::frame::CanAnyFrame;

/// Writes a candump log, buffered.
///
/// Lines are written into a buffer and reach the file on [`flush`](Self::flush), when
/// the buffer fills, and when the writer is dropped. Dropping cannot report an error:
/// call `flush` (or [`finish`](Self::finish)) where a lost log must not go unnoticed.
pub struct LogWriter<W: Write> {
    out: Option<BufWriter<W>>,
    name: String,
    direction: bool,
    frames: u64,
}

impl<W: Write> std::fmt::Debug for LogWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("file", &self.name)
            .field("frames", &self.frames)
            .finish()
    }
}

impl LogWriter<File> {
    /// Creates (or truncates) a log file.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|error| LogError::Open {
            path: path.to_path_buf(),
            error,
        })?;
        Ok(LogWriter::new(file, path.display().to_string()))
    }
}

impl<W: Write> LogWriter<W> {
    /// Writes to `out`; `name` is what errors call it.
    pub fn new(out: W, name: impl Into<String>) -> Self {
        LogWriter {
            out: Some(BufWriter::new(out)),
            name: name.into(),
            direction: false,
            frames: 0,
        }
    }

    /// Appends ` R`/` T` to each line written from a [`Received`] (`candump -x` style;
    /// `T` for the node's own frames). Off by default, as with `candump -L`.
    pub fn set_direction(&mut self, on: bool) {
        self.direction = on;
    }

    /// Frames written so far.
    pub fn frames_written(&self) -> u64 {
        self.frames
    }

    fn write_line(
        &mut self,
        timestamp: Timestamp,
        interface: &str,
        frame: &CanAnyFrame,
        direction: Option<Direction>,
    ) -> Result<(), LogError> {
        if interface.is_empty() || interface.chars().any(char::is_whitespace) {
            return Err(LogError::Interface(interface.to_string()));
        }
        let out = self.out.as_mut().expect("writer present until finish");
        let result = match direction {
            Some(d) => writeln!(out, "({timestamp}) {interface} {} {d}", FrameText(frame)),
            None => writeln!(out, "({timestamp}) {interface} {}", FrameText(frame)),
        };
        result.map_err(|error| LogError::Write {
            file: self.name.clone(),
            error,
        })?;
        self.frames += 1;
        Ok(())
    }

    /// Writes one frame seen at `timestamp` on `interface`.
    pub fn write(
        &mut self,
        timestamp: Timestamp,
        interface: &str,
        frame: &CanAnyFrame,
    ) -> Result<(), LogError> {
        self.write_line(timestamp, interface, frame, None)
    }

    /// Writes a received frame with its bus timestamp.
    pub fn write_received(&mut self, interface: &str, rx: &Received) -> Result<(), LogError> {
        let dir = self.direction.then_some(if rx.own {
            Direction::Transmitted
        } else {
            Direction::Received
        });
        self.write_line(rx.timestamp, interface, &rx.frame, dir)
    }

    /// Writes a record as it is (with its direction, if it has one).
    pub fn write_record(&mut self, record: &Record) -> Result<(), LogError> {
        self.write_line(
            record.timestamp,
            &record.interface,
            &record.frame,
            record.direction,
        )
    }

    /// Pushes everything written so far to the underlying writer.
    pub fn flush(&mut self) -> Result<(), LogError> {
        let out = self.out.as_mut().expect("writer present until finish");
        out.flush().map_err(|error| LogError::Write {
            file: self.name.clone(),
            error,
        })
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(mut self) -> Result<W, LogError> {
        let out = self.out.take().expect("writer present until finish");
        out.into_inner().map_err(|e| LogError::Write {
            file: self.name.clone(),
            error: io::Error::new(e.error().kind(), e.error().to_string()),
        })
    }
}

impl<W: Write> Drop for LogWriter<W> {
    fn drop(&mut self) {
        if let Some(out) = self.out.as_mut() {
            let _ = out.flush();
        }
    }
}
