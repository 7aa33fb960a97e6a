//! Integration tests of bench_can: one binary, one module per area, shared helpers.

mod bus_load;
mod common;
mod dbc;
mod faults;
mod log;
mod protocol;
mod protocol_pins;
mod socketcan;
mod socketcand;
mod vcan;
mod virtual_bus;
