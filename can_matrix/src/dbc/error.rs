//! Errors of the DBC layer.
//!
//! Every error that comes from a file names the file and, where the text has one, the
//! line (and column) of the offending statement, in the `file:line:column` form that
//! editors and terminals turn into links. Errors of the codec name the message and the
//! signal.

use std::fmt;
use std::path::PathBuf;

use thiserror::Error;

/// A position in a DBC text: 1-based line and column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Position {
    /// 1-based line number.
    pub line: usize,
    /// 1-based column (in characters).
    pub column: usize,
}

impl fmt::Display for Position {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// Where an error is: the DBC's source name and, if known, the position in it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// The file name (or the name given to [`crate::dbc::Dbc::parse`]).
    pub source: String,
    /// Line and column, when the error belongs to one statement.
    pub position: Option<Position>,
}

impl Location {
    /// The 1-based line, if known.
    pub fn line(&self) -> Option<usize> {
        self.position.map(|p| p.line)
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.position {
            Some(p) => write!(f, "{}:{}", self.source, p),
            None => write!(f, "{}", self.source),
        }
    }
}

/// What is wrong with a DBC or with a request to encode or decode through it.
#[derive(Debug, Error)]
pub enum DbcError {
    /// The file could not be read.
    #[error("cannot read DBC file {}: {source}", path.display())]
    Io {
        /// The path given.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },

    /// The text is not DBC syntax (from the pest grammar of `can-dbc`).
    #[error("{at}: DBC syntax error: {message}\n  | {line_text}{}", note.as_ref().map(|n| format!("\n  = note: {n}")).unwrap_or_default())]
    Syntax {
        /// File and position of the first character the grammar could not accept.
        at: Location,
        /// What the grammar expected.
        message: String,
        /// The offending line, for the reader.
        line_text: String,
        /// A likelier cause, when one is evident (a string that runs across lines).
        note: Option<String>,
    },

    /// The syntax is fine but a statement is not: a value `can-dbc` cannot convert, an
    /// id out of range, a bad size or range, a duplicate, a reference to a message or
    /// signal that does not exist.
    #[error("{at}: {message}")]
    Invalid {
        /// File and position of the statement.
        at: Location,
        /// What is wrong, naming the message and signal.
        message: String,
    },

    /// A signal does not fit in its message.
    #[error(
        "{at}: signal {signal} of message {message} ({start_bit}|{size}) needs bit {bit}, \
         but the message has only {message_size} bytes (bits 0..{})",
        message_size * 8
    )]
    SignalOverflow {
        /// File and position of the signal.
        at: Location,
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// The signal's start bit.
        start_bit: u32,
        /// The signal's size in bits.
        size: u32,
        /// The first bit position outside the payload that the signal would occupy.
        bit: u32,
        /// The message's size in bytes.
        message_size: usize,
    },

    /// Two signals of one message share a bit.
    #[error("{at}: signals {first} and {second} of message {message} overlap at bit {bit}")]
    SignalOverlap {
        /// File and position of the second signal.
        at: Location,
        /// Message name.
        message: String,
        /// The signal defined first.
        first: String,
        /// The signal defined second.
        second: String,
        /// The first shared bit.
        bit: u32,
    },

    /// No message of that name.
    #[error("{source_name}: no message named {name:?}")]
    UnknownMessage {
        /// The DBC's source name.
        source_name: String,
        /// The name asked for.
        name: String,
    },

    /// No message with that CAN id.
    #[error("{source_name}: no message with id {id}")]
    UnknownMessageId {
        /// The DBC's source name.
        source_name: String,
        /// The id asked for, formatted as in candump (`123`, `1ABCDE00` for extended).
        id: String,
    },

    /// The message has no signal of that name.
    #[error("message {message} has no signal named {signal:?} (it has: {known})")]
    UnknownSignal {
        /// Message name.
        message: String,
        /// The name asked for.
        signal: String,
        /// The signals it has, comma separated.
        known: String,
    },

    /// The same signal was given twice to one encode call.
    #[error("signal {signal} of message {message} given twice")]
    DuplicateValue {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
    },

    /// A payload to decode is not as long as the message.
    #[error("message {message} is {expected} bytes, payload has {actual}")]
    PayloadLength {
        /// Message name.
        message: String,
        /// The DBC size.
        expected: usize,
        /// The payload's length.
        actual: usize,
    },

    /// A NaN cannot be clamped to anything meaningful.
    #[error("signal {signal} of message {message}: value is NaN")]
    NotANumber {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
    },

    /// Multiplexed signals of different multiplexor values in one payload, or one that
    /// disagrees with the multiplexor value given.
    #[error(
        "message {message}: signal {signal} is sent when {multiplexor} = {expected}, but the payload has {multiplexor} = {actual}"
    )]
    MultiplexMismatch {
        /// Message name.
        message: String,
        /// The multiplexed signal.
        signal: String,
        /// The multiplexor signal.
        multiplexor: String,
        /// The multiplexor value the signal belongs to.
        expected: u64,
        /// The value the payload has (or the other values asked for).
        actual: u64,
    },

    /// A multiplexed signal read from a payload whose multiplexor selects other signals.
    #[error("message {message}: signal {signal} is not in this payload ({multiplexor} = {actual})")]
    NotInPayload {
        /// Message name.
        message: String,
        /// The multiplexed signal.
        signal: String,
        /// The multiplexor signal.
        multiplexor: String,
        /// The payload's multiplexor value.
        actual: u64,
    },

    /// The codec does not handle this message (extended multiplexing).
    #[error("message {message}: {what} is not supported by this codec")]
    Unsupported {
        /// Message name.
        message: String,
        /// What is not supported.
        what: String,
    },
}
