//! The controllers crate's integration tests: one binary, one module per subject.
//!
//! Run with `cargo test -p controllers --test it -- --nocapture` to see the measured
//! numbers each test prints.

// Runs the `bench-controller` binary over the virtual bus: needs the `cli` feature (the
// binary and its bench_can dependency); the algorithms' tests do not.
#[cfg(feature = "cli")]
mod bench_controller;
mod common;
mod gains;
mod identify;
mod model;
mod nndo;
mod pid;
mod pid_stability;
mod pso;
mod smbc;
