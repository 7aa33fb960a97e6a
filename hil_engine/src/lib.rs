//! # hil_engine — runs one HIL scenario
//!
//! The engine below every application of the harness (`hil run`, tune, paper, campaign):
//! it loads and checks a scenario, runs it against a controller process over a CAN bus in
//! lockstep or in real time, and hands back a typed outcome. It writes the run's live
//! evidence as it goes (candump log, `signals.csv`, `timing.csv`: a crash must not lose
//! them) and nothing else: report files, plots and tables are the applications' (crate
//! `harness`).
//!
//! * [`scenario`] — TOML scenario files: plant, bus, controller, references,
//!   disturbances, faults, pass criteria; checked before anything runs, errors with
//!   file:line:field.
//! * [`runner`] — the tick loop over any bench_can bus (a hosted virtual bus or a
//!   SocketCAN interface): publishes the plant's frames each tick, waits for the
//!   controller's command, steps the plant; watchdog, safe state, E-stop.
//! * [`realtime`] — real-time mode: absolute-deadline pacing, `SCHED_FIFO`, CPU pinning,
//!   locked memory, per-tick timing.
//! * [`supervise`] — the controller process: its own process group, output to files,
//!   always stopped and reaped.
//! * [`record`] — the candump log of every frame, `signals.csv`, `timing.csv`, and the
//!   [`record::Observer`] that watches them live.
//! * [`metrics`] — the paper's tracking metrics, step metrics, ITAE, latency percentiles.
//! * [`report`] — the verdict and [`report::Report`] (what `report.json` holds).
//! * [`types`] — the plain data the others share (events, rows, steps), at the bottom.
//!
//! Data flows one way per tick (`ARCHITECTURE.md`): scenario → reference + disturbance →
//! plant → sensor frames → bus → controller → bus → command → plant; the recorders and
//! metrics listen and never steer.
#![warn(missing_docs)]

pub mod metrics;
pub mod realtime;
pub mod record;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod supervise;
pub mod types;
