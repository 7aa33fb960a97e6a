//! Rerun recordings of harness runs: the plant in 3D and every signal on the simulated-time
//! timeline, streamed live to a viewer or saved to `.rrd`, from a running harness or from a
//! finished run's files.
//!
//! The crate knows nothing about the harness: it logs what it is given, in the shapes of the
//! run directory's files. A run is
//!
//! * a [`Layout`]: the run's name, the `signals.csv` columns after `t_s,safe_state`, and the
//!   [`Scene`] to draw (a URDF robot with its cylinders, the bench-cylinder rig, or nothing);
//! * a stream of [`Batch`]es: rows of `signals.csv` (flat, as written), rows of `timing.csv`,
//!   the frames on the bus (time and bits), and the run's events;
//! * a [`RunEnd`]: the verdict.
//!
//! The harness feeds the same [`Logger`] from both ends: live, through a [`LiveRecorder`]
//! (one thread and one bounded queue per sink, so a slow or absent viewer never blocks the
//! control loop: full queues drop batches and count them), and after the fact, from the
//! files (`hil view`). Same rows in, same recording out.
//!
//! High-rate signals go as columns ([`rerun::RecordingStream::send_columns`], one chunk per
//! entity and batch), never one log call per sample: a 60 s run at 500 Hz is ~120 batches.
//! Entity paths are stable and listed in [`paths`].
//!
//! ```no_run
//! use hil_rerun::{Batch, Layout, Logger, RunEnd, Scene};
//! let layout = Layout {
//!     run_name: "bucket_step".into(),
//!     columns: vec!["bucket_pos_m".into()],
//!     scene: Scene::None,
//!     bitrate_bps: 1e6,
//! };
//! let rec = rerun::RecordingStreamBuilder::new("hil").save("run.rrd")?;
//! let mut logger = Logger::new(&rec, layout)?;
//! let mut batch = Batch::default();
//! batch.ticks.extend([0.0, 0.0, 0.010]); // t_s, safe_state, bucket_pos_m
//! logger.log_batch(&batch)?;
//! logger.finish(&RunEnd { t_s: 0.002, passed: true, text: "pass".into() })?;
//! rec.flush_blocking()?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

mod blueprint;
pub mod kinematics;
mod live;
mod logger;
pub mod paths;
mod scene;
mod sink;

pub use kinematics::CylinderMount;
pub use live::{Backpressure, DEFAULT_FILE, LiveRecorder, LiveReport, OpenError, SinkReport};
pub use logger::{Batch, Event, FrameBits, Layout, Level, LogStats, Logger, RunEnd, TimingRow};
pub use scene::{BenchRig, Ground, RobotScene, Scene};
pub use sink::{SinkSpec, SinkSpecError};

/// Re-exported so that callers name the same `urdf_rs::Robot` type.
pub use urdf_rs;

/// The timeline every temporal entity is logged on: the run's simulated time, in seconds
/// (a duration timeline, so the viewer shows it as time).
pub const TIMELINE: &str = "sim_time";

/// Ticks per batch: 0.5 s of a 2 ms run. Big enough that a chunk per entity and batch is
/// cheap (~120 batches for a 60 s run), small enough that a live viewer lags by half a
/// second.
pub const BATCH_TICKS: usize = 250;

/// Why something could not be logged.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The rerun SDK refused (serialisation, a closed stream).
    #[error("rerun: {0}")]
    Rerun(#[from] rerun::RecordingStreamError),
    /// Building columns failed.
    #[error("rerun: {0}")]
    Serialization(#[from] rerun::SerializationError),
    /// The scene's description is inconsistent (a pin on no link, a cylinder across no joint).
    #[error("scene: {0}")]
    Scene(String),
}
