//! Errors of the typed bench layer.

use thiserror::Error;

use crate::dbc::DbcError;

/// What went wrong binding a DBC, encoding or decoding a bench frame.
///
/// Decoding errors are ordered as the checks are made — id, frame kind, frame format,
/// length, CRC, ranges — so a corrupted frame is reported as a CRC mismatch, never as
/// the nonsense values its corrupted bits would decode to.
#[derive(Debug, Error)]
pub enum ProtocolError {
    /// The DBC itself (parse, lookup, encode). Boxed: a DBC error carries file
    /// positions and names, and would make every `Result` of this layer large.
    #[error(transparent)]
    Dbc(Box<DbcError>),

    /// A bench message in the DBC does not have what the typed layer needs.
    #[error("{source_name}: message {message}: {why}")]
    Binding {
        /// The DBC's source name.
        source_name: String,
        /// Message name.
        message: String,
        /// What is missing or wrong.
        why: String,
    },

    /// The DBC defines none of the bench messages.
    #[error("{source_name} defines none of the bench messages (Sync, Valve_Cmd, ...)")]
    NoBenchMessages {
        /// The DBC's source name.
        source_name: String,
    },

    /// Encoding a message the loaded DBC does not define.
    #[error("message {message} is not defined in {source_name}")]
    NotInDbc {
        /// Message name.
        message: &'static str,
        /// The DBC's source name.
        source_name: String,
    },

    /// No bench message has this id.
    #[error("no bench message has id {id}")]
    UnknownId {
        /// The id, candump style (`123`, `1ABCDE00`).
        id: String,
    },

    /// A remote or error frame where a data frame was expected.
    #[error("frame {id} is a {what} frame, not a data frame")]
    NotDataFrame {
        /// The id, candump style.
        id: String,
        /// `"remote"` or `"error"`.
        what: &'static str,
    },

    /// A classical frame for an FD message or the other way round.
    #[error("message {message} is a {expected} frame but arrived as {actual}")]
    WrongFormat {
        /// Message name.
        message: String,
        /// `"CAN FD"` or `"classical CAN"`.
        expected: &'static str,
        /// What arrived.
        actual: &'static str,
    },

    /// The data length is not the DBC's message size.
    #[error("message {message}: {actual} data bytes, the DBC says {expected}")]
    WrongLength {
        /// Message name.
        message: String,
        /// DBC size.
        expected: usize,
        /// Received length.
        actual: usize,
    },

    /// The CRC byte does not match the payload.
    #[error(
        "message {message}: CRC mismatch: payload and data id give {expected:#04x}, \
         the frame carries {actual:#04x}"
    )]
    CrcMismatch {
        /// Message name.
        message: String,
        /// The CRC computed over the received data id and payload.
        expected: u8,
        /// The CRC byte received.
        actual: u8,
    },

    /// A decoded value outside the range the DBC gives it.
    #[error("message {message}: signal {signal} = {value} is outside its DBC range [{min}, {max}]")]
    OutOfRange {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// Decoded physical value.
        value: f64,
        /// DBC minimum.
        min: f64,
        /// DBC maximum.
        max: f64,
    },

    /// A decoded value that is not one of its enumeration's.
    #[error("message {message}: signal {signal} = {value} is not a value of its table")]
    InvalidEnum {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// The raw value.
        value: i64,
    },

    /// The frame could not be built (socketcan refused the id or length).
    #[error("message {message}: cannot build a frame: {why}")]
    Frame {
        /// Message name.
        message: String,
        /// Why.
        why: String,
    },
}

impl From<DbcError> for ProtocolError {
    fn from(e: DbcError) -> Self {
        ProtocolError::Dbc(Box::new(e))
    }
}
