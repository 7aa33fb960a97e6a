//! What a run leaves behind while it runs: the candump log and `signals.csv`.
//!
//! Both are written as the run goes (buffered) and flushed at the end *and* on every
//! abnormal end (controller crash, SIGINT, an internal error), so that the evidence of a
//! failed run is complete up to its last tick. The candump log holds every frame on the
//! bus in both directions, in wire order, with the bus's (virtual) timestamps — it is
//! the same file bit for bit when a lockstep run is repeated with the same seed, which
//! is what the reproducibility test compares.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use bench_can::Received;
use bench_can::log::{LogError, LogWriter};

/// Why a record could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The candump log.
    #[error(transparent)]
    Log(#[from] LogError),
    /// Another file of the run directory.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// One row of `signals.csv` for one cylinder.
#[derive(Debug, Clone, Copy, Default)]
pub struct CylinderRow {
    /// Reference position, m.
    pub reference: f64,
    /// True position, m.
    pub position: f64,
    /// Velocity, m/s.
    pub velocity: f64,
    /// Cap-side pressure, Pa.
    pub pressure_cap: f64,
    /// Rod-side pressure, Pa.
    pub pressure_rod: f64,
    /// Valve command applied in the step that follows, V.
    pub command: f64,
    /// Load disturbance, N.
    pub disturbance: f64,
}

/// The run's recorders.
pub struct Recorder {
    log: LogWriter<File>,
    interface: String,
    csv: BufWriter<File>,
    csv_path: PathBuf,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("log", &self.log).finish()
    }
}

/// The candump log's file name in the run directory.
pub const LOG_FILE: &str = "bus.log";
/// The signals file's name.
pub const SIGNALS_FILE: &str = "signals.csv";

impl Recorder {
    /// Creates `bus.log` and `signals.csv` (header for `cylinders`) in `dir`; frames are
    /// logged on `interface`.
    pub fn create(
        dir: &Path,
        interface: &str,
        cylinders: &[String],
    ) -> Result<Recorder, RecordError> {
        let log = LogWriter::create(dir.join(LOG_FILE))?;
        let csv_path = dir.join(SIGNALS_FILE);
        let file = File::create(&csv_path).map_err(|source| RecordError::Io {
            path: csv_path.clone(),
            source,
        })?;
        let mut r = Recorder {
            log,
            interface: interface.to_string(),
            csv: BufWriter::new(file),
            csv_path,
        };
        let mut header = String::from("t_s,safe_state");
        for c in cylinders {
            for col in [
                "ref_m", "pos_m", "vel_m_s", "p_cap_pa", "p_rod_pa", "cmd_v", "error_mm", "load_n",
            ] {
                header.push_str(&format!(",{c}_{col}"));
            }
        }
        r.line(&header)?;
        Ok(r)
    }

    fn line(&mut self, s: &str) -> Result<(), RecordError> {
        writeln!(self.csv, "{s}").map_err(|source| RecordError::Io {
            path: self.csv_path.clone(),
            source,
        })
    }

    /// Logs one frame as the bus carried it.
    pub fn frame(&mut self, rx: &Received) -> Result<(), RecordError> {
        Ok(self.log.write_received(&self.interface, rx)?)
    }

    /// Appends one row of signals.
    pub fn signals(
        &mut self,
        t: f64,
        safe_state: bool,
        rows: &[CylinderRow],
    ) -> Result<(), RecordError> {
        // `{}` of an f64 is the shortest text that reads back to the same bits.
        let mut s = format!("{t},{}", u8::from(safe_state));
        for r in rows {
            s.push_str(&format!(
                ",{},{},{},{},{},{},{},{}",
                r.reference,
                r.position,
                r.velocity,
                r.pressure_cap,
                r.pressure_rod,
                r.command,
                (r.reference - r.position) * 1e3,
                r.disturbance
            ));
        }
        self.line(&s)
    }

    /// Frames logged so far.
    pub fn frames(&self) -> u64 {
        self.log.frames_written()
    }

    /// Pushes everything to the files.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.log.flush()?;
        self.csv.flush().map_err(|source| RecordError::Io {
            path: self.csv_path.clone(),
            source,
        })
    }
}
