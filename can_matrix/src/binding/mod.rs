//! Bindings: a DBC connected to a plant's ports and the harness's own signals.
//!
//! A controller under test speaks its bench's CAN matrix — its DBC, its ids, scaling,
//! cycle times and checksums. The plant speaks ports (`bucket.position` in m). A
//! binding file says, per message of the DBC, which port each signal carries and how
//! the message is sent, received and protected; the plant never learns the matrix, and
//! a new matrix is a new binding file, not new code. The project's own bench protocol
//! is one such file (`fixtures/bindings/bench.toml`).
//!
//! * [`spec`] — the file as written (serde types);
//! * [`resolve`] — the file resolved against its DBC ([`Binding`]);
//! * [`units`] — the conversions between SI ports and a DBC's units.

pub mod resolve;
pub mod spec;
pub mod units;

pub use resolve::{
    Binding, BoundSignal, FieldError, Pacing, Profile, RxMessage, STATE_PORTS, Timing, TxMessage,
};
pub use spec::{BindingFile, OnTimeout, RxRole, SendType};
