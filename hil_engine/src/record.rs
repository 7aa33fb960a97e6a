//! What a run leaves behind while it runs: the candump log, `signals.csv` and `timing.csv`,
//! and whatever watches the run live (an [`Observer`]: the rerun viewer).
//!
//! Both are written as the run goes (buffered) and flushed at the end *and* on every
//! abnormal end (controller crash, SIGINT, an internal error), so that the evidence of a
//! failed run is complete up to its last tick. The candump log holds every frame on the
//! bus in both directions, in wire order, with the bus's (virtual) timestamps — it is
//! the same file bit for bit when a lockstep run is repeated with the same seed, which
//! is what the reproducibility test compares.
//!
//! # Formatting off the critical path
//!
//! In lockstep the tick's critical path is: plant frames out, controller answers, the
//! runner decodes the answer, records, steps the plant, sends the next tick. Formatting
//! text (a candump line, a `signals.csv` row of a dozen shortest-round-trip floats) in
//! the middle of that path costs microseconds per tick for nothing: the runner idles
//! anyway while the controller computes. So the recorder *puts off* the work that comes
//! at the end of a tick — the controller's frames and the tick's signals row — and does
//! it at the next of its own frames (the echo of the next tick's `Sync`, which it logs
//! right after handing the frames to the controller), at [`Recorder::flush`], or when
//! dropped. The files' bytes and order are exactly what immediate writing gives; only
//! the moment the text is made moves, bounded to a tick (or [`MAX_DEFERRED_FRAMES`]).

use std::cell::RefCell;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use bench_can::Received;
use bench_can::log::{LogError, LogWriter};

use crate::types::{CylinderRow, FaultEvent};

/// Watches a run as it is recorded: every frame, `signals.csv` and `timing.csv` row and
/// event, in the order the run makes them. Called inside the tick loop: it must be cheap
/// and never block (hand the work to another thread).
pub trait Observer {
    /// A frame on the bus, as logged.
    fn frame(&mut self, rx: &Received);
    /// One `signals.csv` row: `t_s`, `safe_state` (0 / 1), then the columns.
    fn signals(&mut self, row: &[f64]);
    /// One `timing.csv` row.
    fn timing(&mut self, row: &TimingRow);
    /// An event of the report (as kept there).
    fn event(&mut self, event: &FaultEvent);
}

/// One row of `timing.csv`: what the wall clock saw of a tick (so not reproducible, unlike
/// `signals.csv`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingRow {
    /// Simulated time of the tick, s.
    pub t_s: f64,
    /// Sensor frames out to the controller's `Valve_Cmd` in, µs; `None` when none came in
    /// time (a deadline miss, or the safe state, where none is waited for).
    pub latency_us: Option<f64>,
    /// Deadline misses so far.
    pub deadline_misses: u64,
}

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

/// Most received frames put off before they are written anyway (a controller that
/// floods the bus must not grow memory).
pub const MAX_DEFERRED_FRAMES: usize = 64;

/// The run's recorders.
pub struct Recorder<'a> {
    log: LogWriter<File>,
    interface: String,
    csv: BufWriter<File>,
    csv_path: PathBuf,
    /// One row of `signals.csv`, reused: a row per tick must not allocate.
    row: String,
    /// Frames from others, in order, not yet written (see the module docs).
    deferred_frames: Vec<Received>,
    /// The signals row not yet written: time, safe state, and the cylinders' values
    /// in [`CYLINDER_COLUMNS`] order (reused).
    deferred_row: Option<(f64, bool)>,
    deferred_values: Vec<f64>,
    timing: BufWriter<File>,
    timing_path: PathBuf,
    /// One row of `timing.csv` (reused).
    timing_line: String,
    observer: Option<&'a RefCell<dyn Observer + 'a>>,
    /// The observer's signals row (reused).
    observer_row: Vec<f64>,
}

impl std::fmt::Debug for Recorder<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("log", &self.log).finish()
    }
}

/// The candump log's file name in the run directory.
pub const LOG_FILE: &str = "bus.log";
/// The signals file's name.
pub const SIGNALS_FILE: &str = "signals.csv";
/// The per-tick timing file's name.
pub const TIMING_FILE: &str = "timing.csv";

/// The columns of `signals.csv` per cylinder, in order, each prefixed `<cyl>_`
/// (docs/scenario.md). New columns go at the end of the group.
pub const CYLINDER_COLUMNS: [&str; 9] = [
    "ref_m", "pos_m", "vel_m_s", "p_cap_pa", "p_rod_pa", "cmd_v", "error_mm", "load_n", "spool",
];

/// The columns of `signals.csv` after `t_s,safe_state`: per cylinder the
/// [`CYLINDER_COLUMNS`] prefixed `<cyl>_`, then the plant's other outputs by port name.
pub fn signal_columns(cylinders: &[String], outputs: &[String]) -> Vec<String> {
    cylinders
        .iter()
        .flat_map(|c| CYLINDER_COLUMNS.iter().map(move |col| format!("{c}_{col}")))
        .chain(outputs.iter().cloned())
        .collect()
}

fn create_file(path: PathBuf) -> Result<(BufWriter<File>, PathBuf), RecordError> {
    match File::create(&path) {
        Ok(f) => Ok((BufWriter::new(f), path)),
        Err(source) => Err(RecordError::Io { path, source }),
    }
}

impl<'a> Recorder<'a> {
    /// Creates `bus.log`, `signals.csv` (header for `cylinders` and the plant's other
    /// `outputs`) and `timing.csv` in `dir`; frames are logged on `interface`.
    pub fn create(
        dir: &Path,
        interface: &str,
        cylinders: &[String],
        outputs: &[String],
    ) -> Result<Recorder<'a>, RecordError> {
        let log = LogWriter::create(dir.join(LOG_FILE))?;
        let (csv, csv_path) = create_file(dir.join(SIGNALS_FILE))?;
        let (mut timing, timing_path) = create_file(dir.join(TIMING_FILE))?;
        timing
            .write_all(b"t_s,latency_us,deadline_misses\n")
            .map_err(|source| RecordError::Io {
                path: timing_path.clone(),
                source,
            })?;
        let columns = signal_columns(cylinders, outputs);
        let mut r = Recorder {
            log,
            interface: interface.to_string(),
            csv,
            csv_path,
            row: String::with_capacity(256),
            deferred_frames: Vec::with_capacity(MAX_DEFERRED_FRAMES),
            deferred_row: None,
            deferred_values: Vec::with_capacity(columns.len()),
            timing,
            timing_path,
            timing_line: String::with_capacity(64),
            observer: None,
            observer_row: Vec::with_capacity(columns.len() + 2),
        };
        r.row.push_str("t_s,safe_state");
        for c in &columns {
            r.row.push(',');
            r.row.push_str(c);
        }
        r.write_row()?;
        Ok(r)
    }

    /// Shows everything recorded from now on to `observer` as well.
    pub fn observe(&mut self, observer: Option<&'a RefCell<dyn Observer + 'a>>) {
        self.observer = observer;
    }

    /// Appends one row of `timing.csv`.
    pub fn timing(&mut self, row: TimingRow) -> Result<(), RecordError> {
        use std::fmt::Write as _;
        if let Some(o) = self.observer {
            o.borrow_mut().timing(&row);
        }
        let line = &mut self.timing_line;
        line.clear();
        let _ = write!(line, "{},", row.t_s);
        if let Some(l) = row.latency_us {
            let _ = write!(line, "{l}");
        }
        let _ = writeln!(line, ",{}", row.deadline_misses);
        self.timing
            .write_all(line.as_bytes())
            .map_err(|source| RecordError::Io {
                path: self.timing_path.clone(),
                source,
            })
    }

    /// Shows an event to the observer (events are written to `report.json`, not here).
    pub fn event(&mut self, event: &FaultEvent) {
        if let Some(o) = self.observer {
            o.borrow_mut().event(event);
        }
    }

    /// Writes `self.row` as one line and clears it.
    fn write_row(&mut self) -> Result<(), RecordError> {
        self.row.push('\n');
        let result = self.csv.write_all(self.row.as_bytes());
        self.row.clear();
        result.map_err(|source| RecordError::Io {
            path: self.csv_path.clone(),
            source,
        })
    }

    /// Logs one frame as the bus carried it. The recorder's own frames (echoes) are
    /// written at once, after whatever was put off; others' frames are put off until
    /// then (see the module docs).
    pub fn frame(&mut self, rx: &Received) -> Result<(), RecordError> {
        if let Some(o) = self.observer {
            o.borrow_mut().frame(rx);
        }
        if rx.own {
            self.catch_up()?;
            Ok(self.log.write_received(&self.interface, rx)?)
        } else {
            if self.deferred_frames.len() >= MAX_DEFERRED_FRAMES {
                self.write_deferred_frames()?;
            }
            self.deferred_frames.push(*rx);
            Ok(())
        }
    }

    /// Appends one row of signals: the cylinders' values and the plant's other `outputs`
    /// (written with the recorder's next own frame, see the module docs).
    pub fn signals(
        &mut self,
        t: f64,
        safe_state: bool,
        rows: &[CylinderRow],
        outputs: &[f64],
    ) -> Result<(), RecordError> {
        self.write_deferred_row()?;
        self.deferred_values.clear();
        for r in rows {
            self.deferred_values.extend_from_slice(&[
                r.reference,
                r.position,
                r.velocity,
                r.pressure_cap,
                r.pressure_rod,
                r.command,
                (r.reference - r.position) * 1e3,
                r.disturbance,
                r.spool,
            ]);
        }
        self.deferred_values.extend_from_slice(outputs);
        if let Some(o) = self.observer {
            self.observer_row.clear();
            self.observer_row.push(t);
            self.observer_row.push(f64::from(u8::from(safe_state)));
            self.observer_row.extend_from_slice(&self.deferred_values);
            o.borrow_mut().signals(&self.observer_row);
        }
        self.deferred_row = Some((t, safe_state));
        Ok(())
    }

    /// Writes everything put off, in order.
    fn catch_up(&mut self) -> Result<(), RecordError> {
        self.write_deferred_frames()?;
        self.write_deferred_row()
    }

    fn write_deferred_frames(&mut self) -> Result<(), RecordError> {
        // Taken out first: after a write error the rest is dropped, never written twice.
        let mut frames = std::mem::take(&mut self.deferred_frames);
        let result = frames
            .iter()
            .try_for_each(|rx| self.log.write_received(&self.interface, rx));
        frames.clear();
        self.deferred_frames = frames;
        Ok(result?)
    }

    fn write_deferred_row(&mut self) -> Result<(), RecordError> {
        use std::fmt::Write as _;
        let Some((t, safe_state)) = self.deferred_row.take() else {
            return Ok(());
        };
        // `{}` of an f64 is the shortest text that reads back to the same bits. Written
        // into the reused row buffer (writing to a String cannot fail): no allocation.
        let s = &mut self.row;
        let _ = write!(s, "{t},{}", u8::from(safe_state));
        for v in &self.deferred_values {
            let _ = write!(s, ",{v}");
        }
        self.write_row()
    }

    /// Frames logged so far (including those put off).
    pub fn frames(&self) -> u64 {
        self.log.frames_written() + self.deferred_frames.len() as u64
    }

    /// Writes what was put off and pushes everything to the files.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.catch_up()?;
        self.log.flush()?;
        self.csv.flush().map_err(|source| RecordError::Io {
            path: self.csv_path.clone(),
            source,
        })?;
        self.timing.flush().map_err(|source| RecordError::Io {
            path: self.timing_path.clone(),
            source,
        })
    }
}

impl Drop for Recorder<'_> {
    /// Writes what was put off (the writers flush themselves when dropped after this);
    /// errors cannot be reported here: call [`Recorder::flush`] where they matter.
    fn drop(&mut self) {
        let _ = self.catch_up();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bench_can::Timestamp;
    use bench_can::frame;

    fn rx(id: u32, t_us: u64, own: bool) -> Received {
        Received {
            frame: frame::build(id, &[id as u8], false, 0).unwrap(),
            timestamp: Timestamp(t_us * 1000),
            own,
        }
    }

    fn row(x: f64) -> CylinderRow {
        CylinderRow {
            reference: x,
            position: x / 2.0,
            spool: -0.25,
            ..CylinderRow::default()
        }
    }

    fn read(dir: &Path) -> (String, String) {
        (
            std::fs::read_to_string(dir.join(LOG_FILE)).unwrap(),
            std::fs::read_to_string(dir.join(SIGNALS_FILE)).unwrap(),
        )
    }

    #[test]
    fn put_off_work_is_written_in_order_at_the_next_own_frame_and_at_flush() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::create(dir.path(), "vbus", &["bucket".to_string()], &[]).unwrap();
        // Tick 0: our frame, the controller's answer, the row.
        r.frame(&rx(0x010, 1, true)).unwrap();
        r.frame(&rx(0x020, 2, false)).unwrap();
        r.signals(0.0, false, &[row(0.1)], &[]).unwrap();
        assert_eq!(r.frames(), 2, "the put-off frame counts");
        r.log.flush().unwrap();
        r.csv.flush().unwrap();
        let (log, csv) = read(dir.path());
        assert_eq!(log.lines().count(), 1, "the answer waits: {log}");
        assert_eq!(csv.lines().count(), 1, "only the header: {csv}");
        // Tick 1's first own frame writes tick 0's answer and row first.
        r.frame(&rx(0x010, 3, true)).unwrap();
        r.frame(&rx(0x020, 4, false)).unwrap();
        r.signals(0.002, true, &[row(0.2)], &[]).unwrap();
        r.flush().unwrap();
        let (log, csv) = read(dir.path());
        let ts: Vec<&str> = log.lines().filter_map(|l| l.split(' ').next()).collect();
        assert_eq!(ts, ["(0.000001)", "(0.000002)", "(0.000003)", "(0.000004)"]);
        assert_eq!(
            csv.lines().collect::<Vec<_>>(),
            [
                "t_s,safe_state,bucket_ref_m,bucket_pos_m,bucket_vel_m_s,bucket_p_cap_pa,\
                 bucket_p_rod_pa,bucket_cmd_v,bucket_error_mm,bucket_load_n,bucket_spool",
                "0,0,0.1,0.05,0,0,0,0,50,0,-0.25",
                "0.002,1,0.2,0.1,0,0,0,0,100,0,-0.25",
            ]
        );
        assert_eq!(r.frames(), 4);
    }

    #[test]
    fn put_off_work_is_written_when_dropped() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut r = Recorder::create(dir.path(), "vbus", &["arm".to_string()], &[]).unwrap();
            r.frame(&rx(0x020, 2, false)).unwrap();
            r.signals(0.0, false, &[row(0.3)], &[]).unwrap();
        }
        let (log, csv) = read(dir.path());
        assert_eq!(log, "(0.000002) vbus 020#20\n");
        assert_eq!(csv.lines().count(), 2);
    }

    #[derive(Default)]
    struct Seen {
        frames: Vec<u32>,
        rows: Vec<Vec<f64>>,
        timing: Vec<TimingRow>,
        events: Vec<String>,
    }

    impl Observer for Seen {
        fn frame(&mut self, rx: &Received) {
            self.frames.push(bench_can::frame::raw_id(&rx.frame));
        }
        fn signals(&mut self, row: &[f64]) {
            self.rows.push(row.to_vec());
        }
        fn timing(&mut self, row: &TimingRow) {
            self.timing.push(*row);
        }
        fn event(&mut self, event: &FaultEvent) {
            self.events.push(event.kind.clone());
        }
    }

    #[test]
    fn the_observer_sees_what_the_files_get_and_timing_csv_has_empty_latency_for_a_miss() {
        let dir = tempfile::tempdir().unwrap();
        let seen = RefCell::new(Seen::default());
        {
            let mut r = Recorder::create(
                dir.path(),
                "vbus",
                &["bucket".to_string()],
                &["boom_joint.angle".to_string()],
            )
            .unwrap();
            r.observe(Some(&seen));
            r.frame(&rx(0x010, 1, true)).unwrap();
            r.frame(&rx(0x020, 2, false)).unwrap();
            r.signals(0.0, true, &[row(0.1)], &[0.5]).unwrap();
            r.timing(TimingRow {
                t_s: 0.0,
                latency_us: Some(12.5),
                deadline_misses: 0,
            })
            .unwrap();
            r.timing(TimingRow {
                t_s: 0.002,
                latency_us: None,
                deadline_misses: 1,
            })
            .unwrap();
            r.event(&FaultEvent {
                kind: "deadline_miss".into(),
                ..FaultEvent::default()
            });
            r.flush().unwrap();
        }
        let seen = seen.into_inner();
        assert_eq!(seen.frames, [0x010, 0x020]);
        assert_eq!(
            seen.rows,
            [vec![
                0.0, 1.0, 0.1, 0.05, 0.0, 0.0, 0.0, 0.0, 50.0, 0.0, -0.25, 0.5
            ]]
        );
        assert_eq!(seen.events, ["deadline_miss"]);
        assert_eq!(seen.timing.len(), 2);
        let csv = std::fs::read_to_string(dir.path().join(SIGNALS_FILE)).unwrap();
        assert!(csv.starts_with("t_s,safe_state,bucket_ref_m,"), "{csv}");
        assert!(
            csv.lines()
                .next()
                .unwrap()
                .ends_with(",bucket_spool,boom_joint.angle"),
            "{csv}"
        );
        assert_eq!(
            csv.lines().nth(1),
            Some("0,1,0.1,0.05,0,0,0,0,50,0,-0.25,0.5")
        );
        let timing = std::fs::read_to_string(dir.path().join(TIMING_FILE)).unwrap();
        assert_eq!(
            timing,
            "t_s,latency_us,deadline_misses\n0,12.5,0\n0.002,,1\n"
        );
    }

    #[test]
    fn a_flooding_sender_does_not_grow_the_put_off_frames() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::create(dir.path(), "vbus", &[], &[]).unwrap();
        for i in 0..(3 * MAX_DEFERRED_FRAMES as u64) {
            r.frame(&rx(0x7FF, i, false)).unwrap();
            assert!(r.deferred_frames.len() <= MAX_DEFERRED_FRAMES);
        }
        assert_eq!(r.frames(), 3 * MAX_DEFERRED_FRAMES as u64);
    }
}
