//! # harness — the excavator HIL harness as a library
//!
//! What `hil run` is made of, usable from other programs (campaign runners, tests):
//!
//! * [`scenario`] — TOML scenario files: plant, bus, controller, references,
//!   disturbances, pass criteria; checked before anything runs, errors with
//!   file:line:field.
//! * [`runner`] — the tick loop over any bench_can bus (a hosted virtual bus or a
//!   SocketCAN interface), in lockstep or real time: publishes the plant's frames each
//!   tick, waits for the controller's command, steps the plant; watchdog, safe state,
//!   E-stop.
//! * [`realtime`] — real-time mode: absolute-deadline pacing, `SCHED_FIFO`, CPU pinning,
//!   locked memory, per-tick timing.
//! * [`supervise`] — the controller process: its own process group, output to files,
//!   always stopped and reaped.
//! * [`record`] — the candump log of every frame, `signals.csv`, `timing.csv`, and the
//!   [`record::Observer`] that watches them live.
//! * `view` (feature `rerun`) — the run as a rerun recording, live or rebuilt from its files.
//! * [`metrics`] — the paper's tracking metrics, step metrics, latency percentiles.
//! * [`plot`] — SVG line, scatter and histogram charts (no system fonts needed).
//! * [`identify`] — excite a plant open loop, fit the paper's G1 and G2, compare.
//! * [`report`] — the verdict, `report.json`, `junit.xml`, `report.md`, the terminal summary.
//! * [`tune`] — the paper's PSO over a controller's gains, one lockstep run per particle.
//! * [`paper`] — the paper's comparison (PID, PSO-SMBC, PSO-NNDO-SMBC) on its four cases.
//! * [`campaign`] — many runs of a scenario (fault matrices, sweeps, Monte Carlo) in
//!   parallel or sharded, with merged results.
//!
//! Data flows one way per tick (`ARCHITECTURE.md`): scenario → reference + disturbance →
//! plant → sensor frames → bus → controller → bus → command → plant; the recorders and
//! metrics listen and never steer.
#![warn(missing_docs)]

pub mod campaign;
pub mod identify;
pub mod metrics;
pub mod paper;
pub mod plot;
mod pool;
pub mod realtime;
pub mod record;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod supervise;
pub mod tune;
#[cfg(feature = "rerun")]
pub mod view;
