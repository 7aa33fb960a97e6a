//! # bench_can — the bench's CAN bus
//!
//! Everything the harness does crosses a CAN bus: the real 2 t bench exchanges sensor
//! and valve frames with its controller every 2 ms. This crate is the bus and nothing
//! else, so that a controller process can depend on it without pulling in the harness:
//!
//! * [`CanBus`] — one trait for every backend: send, receive with a deadline,
//!   SocketCAN-style id/mask filters, receive-own-messages, bus state, timestamps.
//! * [`open`] — a backend chosen by one string, as python-can does with
//!   `interface`/`channel`: `socketcan:vcan0`, `socketcan:can0`, `virtual:NAME`.
//! * [`socketcan_bus`] — Linux SocketCAN through the `socketcan` crate.
//! * [`virtual_bus`] — a real multi-process, user-space bus for kernels without CAN
//!   (containers, WSL, CI machines), with a wire model (bit stuffing, arbitration,
//!   bus load) and virtual time for reproducible lockstep runs.
//! * [`log`] — candump logs (`(sec.usec) iface id#data`), read and written, so runs open
//!   in canplayer, python-can and cantools.
//! * [`socketcand`] — a socketcand (raw mode) server on any bus, for python-can clients.
//! * [`faults`] — bus faults as decorators on any bus (drop, delay, duplicate, reorder,
//!   corrupt, freeze, silence, flood, bus-off), scheduled by time window, seeded.
//!
//! Frames are the `socketcan` crate's types, re-exported here so that users need not
//! depend on it directly. What the frames mean (DBC files, the bench protocol) is crate
//! `can_matrix`'s.
//!
//! ```no_run
//! use bench_can::{open, CanBus, CanAnyFrame, CanDataFrame, EmbeddedFrame, StandardId};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut bus = open("virtual:bench")?;
//! let frame = CanDataFrame::new(StandardId::new(0x123).unwrap(), &[1, 2, 3]).unwrap();
//! bus.send(&CanAnyFrame::Normal(frame))?;
//! if let Some(rx) = bus.recv_timeout(std::time::Duration::from_millis(10))? {
//!     println!("{} at {}", rx.frame_id_hex(), rx.timestamp);
//! }
//! # Ok(()) }
//! ```
#![warn(missing_docs)]

pub mod bus;
pub mod error;
pub mod faults;
pub mod filter;
pub mod frame;
pub mod log;
pub mod registry;
pub mod socketcan_bus;
pub mod socketcand;
mod sys;
pub mod virtual_bus;
pub mod wire_model;

pub use bus::{BusState, CanBus, Received, Timestamp};
pub use error::{BusError, OpenError};
pub use filter::{CanFilter, FilterSet};
pub use frame::{
    CanAnyFrame, CanDataFrame, CanErrorFrame, CanFdFrame, CanFrame, CanRemoteFrame, EmbeddedFrame,
    ExtendedId, Frame, Id, StandardId,
};
pub use registry::{BusSpec, backends, open};
