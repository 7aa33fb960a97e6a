//! Integration tests of the engine through its library API: one test binary, one module
//! per area. (The `hil` binary's end-to-end tests are the `harness` crate's.)

mod common;
mod estop_order;
