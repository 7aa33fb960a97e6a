//! Integration tests of bench_can: one binary, one module per area, shared helpers.

mod common;
mod dbc;
mod faults;
mod log;
mod protocol;
mod virtual_bus;
