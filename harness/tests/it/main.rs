//! End-to-end tests of the `hil` binary: one test binary, one module per area.

mod bus;
mod check;
mod common;
mod decode;
mod faults;
mod run;
