//! # can_matrix — what the bytes on the bus mean
//!
//! A CAN matrix is the contract between the nodes of a bus: which ids exist, which
//! signals each carries at which bits, their scaling, ranges and value tables, and how
//! often each message goes. This crate reads that contract and applies it, so that the
//! bus (crate `bench_can`) can stay a carrier of frames and the plant side never knows
//! a particular matrix:
//!
//! * [`dbc`] — DBC files parsed through `can-dbc`, with line-numbered errors and a codec
//!   that clamps instead of wrapping (both byte orders, signed, float and multiplexed
//!   signals, CAN FD);
//! * [`binding`] — a DBC connected to a plant's ports and the harness's signals, with
//!   each message's timing and protection;
//! * [`e2e`] — end-to-end protection per message: counters and catalogued CRCs, the
//!   project's `hil` scheme, AUTOSAR profiles 1 and 2;
//! * [`interaction`] — the plant side's node: sending by send type and cycle time,
//!   checking and decoding what arrives, monitoring counters and timeouts;
//! * [`protocol`] — the bench protocol of `fixtures/bench.dbc` as typed messages in SI
//!   units, with its alive counters and CRC-8 (what `bench-controller` speaks).
#![warn(missing_docs)]

pub mod binding;
pub mod dbc;
pub mod e2e;
pub mod interaction;
pub mod protocol;
