//! The controllers crate's integration tests: one binary, one module per subject.
//!
//! Run with `cargo test -p controllers --test it -- --nocapture` to see the measured
//! numbers each test prints.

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
