//! End-to-end tests of the `hil` binary: one test binary, one module per area.

mod bus;
mod bus_hardening;
mod campaign;
mod check;
mod common;
mod decode;
mod deploy;
mod estop;
mod faults;
mod golden;
mod identify;
mod interop;
mod limits;
mod mobile;
mod paper;
mod preload;
mod realtime;
mod report_md;
#[cfg(feature = "rerun")]
mod rerun;
mod run;
mod socketcand;
mod tune;
