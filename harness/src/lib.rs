//! # harness — the excavator HIL harness as a library
//!
//! What `hil run` is made of, usable from other programs (campaign runners, tests):
//!
//! * [`scenario`] — TOML scenario files: plant, bus, controller, references,
//!   disturbances, pass criteria; checked before anything runs, errors with
//!   file:line:field.
//! * [`runner`] — the lockstep loop: hosts the virtual bus, publishes the plant's frames
//!   each tick, waits for the controller's command, steps the plant; watchdog and safe
//!   state.
//! * [`supervise`] — the controller process: its own process group, output to files,
//!   always stopped and reaped.
//! * [`record`] — the candump log of every frame and `signals.csv`.
//! * [`metrics`] — the paper's tracking metrics, step metrics, latency percentiles.
//! * [`report`] — the verdict, `report.json`, `junit.xml`, the terminal summary.
//!
//! Data flows one way per tick (`ARCHITECTURE.md`): scenario → reference + disturbance →
//! plant → sensor frames → bus → controller → bus → command → plant; the recorders and
//! metrics listen and never steer.
#![warn(missing_docs)]

pub mod metrics;
pub mod record;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod supervise;
