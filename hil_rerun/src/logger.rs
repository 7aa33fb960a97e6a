//! The run as rerun entities: one [`Logger`] per recording, fed [`Batch`]es in run order.

use rerun::{RecordingStream, TimeColumn};

use crate::scene::{SceneColumns, SceneLogger};
use crate::{Error, Scene, TIMELINE, paths};

/// What the run records, known before its first tick.
#[derive(Debug, Clone, Default)]
pub struct Layout {
    /// The run's name (the recording's name in the viewer).
    pub run_name: String,
    /// The `signals.csv` columns after `t_s,safe_state`, in order.
    pub columns: Vec<String>,
    /// What to draw.
    pub scene: Scene,
    /// The bus's nominal bit rate, bit/s (bus load).
    pub bitrate_bps: f64,
}

/// One row of `timing.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingRow {
    /// Simulated time of the tick, s.
    pub t_s: f64,
    /// Controller latency of the tick (sensor frames out to its `Valve_Cmd` in, wall clock),
    /// µs; NaN when no command came in time.
    pub latency_us: f64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
}

/// One frame on the bus: when (bus clock, s from tick 0) and how many bits it took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameBits {
    /// Time on the bus clock, s from tick 0.
    pub t_s: f64,
    /// Bits on the wire, stuff bits included.
    pub bits: u32,
}

/// Severity of an [`Event`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Information.
    Info,
    /// Something injected or unusual (a fault, a miss).
    Warn,
    /// The machine stopped (safe state, E-stop, a failed verdict).
    Error,
}

impl Level {
    fn rerun(self) -> &'static str {
        match self {
            Level::Info => rerun::TextLogLevel::INFO,
            Level::Warn => rerun::TextLogLevel::WARN,
            Level::Error => rerun::TextLogLevel::ERROR,
        }
    }
}

/// An event of the run (`report.json`'s `faults`).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Simulated time, s.
    pub t_s: f64,
    /// One line of text.
    pub text: String,
    /// Severity.
    pub level: Level,
}

/// A stretch of the run, in order: signals rows, timing rows, frames and events.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// `signals.csv` rows, flat: `t_s, safe_state, columns...` per tick.
    pub ticks: Vec<f64>,
    /// `timing.csv` rows.
    pub timing: Vec<TimingRow>,
    /// Frames on the bus.
    pub frames: Vec<FrameBits>,
    /// Events.
    pub events: Vec<Event>,
}

impl Batch {
    /// Ticks in the batch, for rows of `stride` values.
    pub fn tick_count(&self, stride: usize) -> usize {
        self.ticks.len() / stride.max(1)
    }

    /// Whether the batch holds nothing.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
            && self.timing.is_empty()
            && self.frames.is_empty()
            && self.events.is_empty()
    }
}

/// The end of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEnd {
    /// Simulated time of the end, s.
    pub t_s: f64,
    /// Whether the verdict is a pass.
    pub passed: bool,
    /// The verdict and its criteria, one per line.
    pub text: String,
}

/// Sizes of what a [`Logger`] sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogStats {
    /// Ticks.
    pub ticks: u64,
    /// Batches.
    pub batches: u64,
    /// Events (faults, safe-state transitions, the verdict).
    pub events: u64,
}

/// The simulated-time column of `t_s`.
pub(crate) fn sim_time(t_s: &[f64]) -> TimeColumn {
    TimeColumn::new_duration_secs(TIMELINE, t_s.iter().copied())
}

/// Width of a bus-load window, s.
const BUS_LOAD_WINDOW_S: f64 = 0.1;

/// Logs a run to one recording stream.
pub struct Logger<'a> {
    rec: &'a RecordingStream,
    layout: Layout,
    /// Entity of each column (`None`: not logged).
    entities: Vec<Option<String>>,
    scene: SceneLogger,
    /// Bus load: the open window and its bits.
    window: u64,
    window_bits: u64,
    safe_state: f64,
    stats: LogStats,
}

impl<'a> Logger<'a> {
    /// Logs the static part (series names, the scene's geometry).
    pub fn new(rec: &'a RecordingStream, layout: Layout) -> Result<Logger<'a>, Error> {
        let entities: Vec<Option<String>> =
            layout.columns.iter().map(|c| paths::of_column(c)).collect();
        for (column, entity) in layout.columns.iter().zip(&entities) {
            if let Some(entity) = entity {
                rec.log_static(
                    entity.as_str(),
                    &rerun::SeriesLines::new().with_names([column.as_str()]),
                )?;
            }
        }
        for (entity, name) in [
            (paths::SAFE_STATE, "safe state"),
            (paths::CAN_LATENCY, "controller latency [us]"),
            (paths::CAN_DEADLINE_MISSES, "deadline misses"),
            (paths::CAN_BUS_LOAD, "bus load [%]"),
        ] {
            rec.log_static(entity, &rerun::SeriesLines::new().with_names([name]))?;
        }
        let scene = SceneLogger::new(rec, &layout.scene)?;
        Ok(Logger {
            rec,
            layout,
            entities,
            scene,
            window: 0,
            window_bits: 0,
            safe_state: 0.0,
            stats: LogStats::default(),
        })
    }

    /// Values per row of `signals.csv` (`t_s`, `safe_state`, the columns).
    pub fn stride(&self) -> usize {
        2 + self.layout.columns.len()
    }

    /// Logs one batch.
    pub fn log_batch(&mut self, batch: &Batch) -> Result<(), Error> {
        let rec = self.rec;
        let stride = self.stride();
        let n = batch.tick_count(stride);
        let rows = || batch.ticks.chunks_exact(stride);
        if n > 0 {
            let t: Vec<f64> = rows().map(|r| r[0]).collect();
            let time = [sim_time(&t)];
            let series = |entity: &str, values: Vec<f64>| -> Result<(), Error> {
                rec.send_columns(
                    entity,
                    time.clone(),
                    rerun::Scalars::new(values).columns_of_unit_batches()?,
                )?;
                Ok(())
            };
            series(paths::SAFE_STATE, rows().map(|r| r[1]).collect())?;
            for (i, entity) in self.entities.iter().enumerate() {
                if let Some(entity) = entity {
                    series(entity, rows().map(|r| r[2 + i]).collect())?;
                }
            }
            // Safe-state transitions as events.
            let mut transitions = Vec::new();
            for r in rows() {
                if r[1] != self.safe_state {
                    let (text, level) = if r[1] != 0.0 {
                        ("safe state entered (valves centred)", Level::Error)
                    } else {
                        ("safe state left", Level::Info)
                    };
                    transitions.push(Event {
                        t_s: r[0],
                        text: text.into(),
                        level,
                    });
                    self.safe_state = r[1];
                }
            }
            self.text_events(paths::EVENTS_SAFE_STATE, &transitions)?;
            let columns = &self.layout.columns;
            let column = |name: &str| -> Option<Vec<f64>> {
                let i = columns.iter().position(|c| c == name)?;
                Some(rows().map(|r| r[2 + i]).collect())
            };
            let first_cylinder = columns.iter().find_map(|c| c.strip_suffix("_ref_m"));
            self.scene.log(
                rec,
                &SceneColumns {
                    t_s: &t,
                    column: &column,
                    first_cylinder,
                },
            )?;
            self.stats.ticks += n as u64;
        }
        if !batch.timing.is_empty() {
            let answered: Vec<&TimingRow> = batch
                .timing
                .iter()
                .filter(|r| !r.latency_us.is_nan())
                .collect();
            if !answered.is_empty() {
                let t: Vec<f64> = answered.iter().map(|r| r.t_s).collect();
                rec.send_columns(
                    paths::CAN_LATENCY,
                    [sim_time(&t)],
                    rerun::Scalars::new(answered.iter().map(|r| r.latency_us))
                        .columns_of_unit_batches()?,
                )?;
            }
            let t: Vec<f64> = batch.timing.iter().map(|r| r.t_s).collect();
            rec.send_columns(
                paths::CAN_DEADLINE_MISSES,
                [sim_time(&t)],
                rerun::Scalars::new(batch.timing.iter().map(|r| r.deadline_misses as f64))
                    .columns_of_unit_batches()?,
            )?;
        }
        self.bus_load(&batch.frames)?;
        self.text_events(paths::EVENTS_FAULTS, &batch.events)?;
        self.stats.batches += 1;
        Ok(())
    }

    /// Bus load per window: the windows the batch's frames close.
    fn bus_load(&mut self, frames: &[FrameBits]) -> Result<(), Error> {
        let (mut t, mut load) = (Vec::new(), Vec::new());
        let capacity = BUS_LOAD_WINDOW_S * self.layout.bitrate_bps.max(1.0);
        for f in frames.iter().filter(|f| f.t_s >= 0.0) {
            let w = (f.t_s / BUS_LOAD_WINDOW_S).floor() as u64;
            while w > self.window {
                self.window += 1;
                t.push(self.window as f64 * BUS_LOAD_WINDOW_S);
                load.push(100.0 * self.window_bits as f64 / capacity);
                self.window_bits = 0;
            }
            self.window_bits += u64::from(f.bits);
        }
        if !t.is_empty() {
            self.rec.send_columns(
                paths::CAN_BUS_LOAD,
                [sim_time(&t)],
                rerun::Scalars::new(load).columns_of_unit_batches()?,
            )?;
        }
        Ok(())
    }

    fn text_events(&mut self, entity: &str, events: &[Event]) -> Result<(), Error> {
        if events.is_empty() {
            return Ok(());
        }
        let t: Vec<f64> = events.iter().map(|e| e.t_s).collect();
        self.rec.send_columns(
            entity,
            [sim_time(&t)],
            rerun::TextLog::update_fields()
                .with_many_text(events.iter().map(|e| e.text.clone()))
                .with_many_level(events.iter().map(|e| e.level.rerun()))
                .columns_of_unit_batches()?,
        )?;
        self.stats.events += events.len() as u64;
        Ok(())
    }

    /// Logs the verdict and what only the end knows (the tip paths).
    pub fn finish(&mut self, end: &RunEnd) -> Result<LogStats, Error> {
        let level = if end.passed {
            Level::Info
        } else {
            Level::Error
        };
        self.text_events(
            paths::EVENTS_VERDICT,
            &[Event {
                t_s: end.t_s,
                text: end.text.clone(),
                level,
            }],
        )?;
        self.scene.finish(self.rec)?;
        Ok(self.stats)
    }
}
