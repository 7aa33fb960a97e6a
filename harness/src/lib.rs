//! # harness — the applications of the excavator HIL harness, and the `hil` binary
//!
//! Built on [`hil_engine`], which runs one scenario and returns a typed outcome; this
//! crate is what is made of such runs, usable from other programs:
//!
//! * `view` (feature `rerun`) — the run as a rerun recording, live or rebuilt from its files.
//! * [`plot`] — SVG line, scatter and histogram charts (no system fonts needed).
//! * [`identify`] — excite a plant open loop, fit the paper's G1 and G2, compare.
//! * [`report`] — `report.json`, `junit.xml`, `report.md` and the terminal summary, written
//!   from the engine's typed report.
//! * [`tune`] — the paper's PSO over a controller's gains, one lockstep run per particle.
//! * [`paper`] — the paper's comparison (PID, PSO-SMBC, PSO-NNDO-SMBC) on its four cases.
//! * [`campaign`] — many runs of a scenario (fault matrices, sweeps, Monte Carlo) in
//!   parallel or sharded, with merged results.
#![warn(missing_docs)]

pub mod campaign;
pub mod identify;
pub mod paper;
pub mod plot;
mod pool;
pub mod report;
pub mod tune;
#[cfg(feature = "rerun")]
pub mod view;
