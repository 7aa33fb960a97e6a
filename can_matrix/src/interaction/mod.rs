//! The interaction layer: what a bench's own nodes do with a matrix, on the plant's
//! side of the bus. [`tx`] sends each bound message when its send type and cycle time
//! say, protected by its end-to-end profile; [`rx`] checks and decodes what arrives and
//! monitors each received message's counter and timeout. Values cross as plain `f64`s
//! per bound signal: which port they belong to is the caller's business.

pub mod rx;
pub mod tx;

pub use rx::{RxCounts, RxError, RxEvent, RxFrame, RxMonitor, decode};
pub use tx::{TxFrame, TxSchedule, encode};
