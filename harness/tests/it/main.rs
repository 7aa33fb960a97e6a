//! End-to-end tests of the `hil` binary: one test binary, one module per area.

mod bus;
mod common;
mod decode;
