//! Integration tests of bench_can: one binary, one module per area, shared helpers.

mod common;
mod faults;
mod log;
mod props;
mod socketcan;
mod socketcand;
mod vcan;
mod virtual_bus;
