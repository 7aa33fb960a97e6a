//! End-to-end protection: counters and CRCs in the payload, as a bench's own nodes add
//! them and check them.
//!
//! CAN's own 15-bit CRC protects a frame on the wire, not the path through gateways,
//! drivers, buffers and the user-space virtual bus, and it cannot see a frame that was
//! lost, repeated or delivered late. Real benches add an application checksum and a
//! sequence counter for exactly that, each matrix in its own way: a binding names, per
//! message, one of the [`profile`]s (none, a counter, a catalogued CRC, the project's
//! `hil` scheme, AUTOSAR profiles 1 and 2), and the interaction layer applies it.

mod catalogue;
mod counter;
mod profile;

pub use catalogue::CrcAlgorithm;
pub use counter::{CounterEvent, CounterStats, CounterTracker};
pub use profile::{
    Checked, DataId, DerivedDataId, E2eError, P1Mode, ProfileSpec, Protection, can_id_data_id,
};
