//! The run as a rerun recording: live while it runs (`hil run --rerun`), or rebuilt from a
//! finished run's files (`hil view`), through the same [`RunRecording`] so that both give
//! the same recording.
//!
//! What goes in is what the run directory holds: `signals.csv` rows, `timing.csv` rows, the
//! frames of `bus.log` (time from tick 0 in whole microseconds, as the log keeps it, and
//! bits on the wire), and `report.json`'s events and verdict (as JSON, so that the text of an
//! event is the same whether it comes from memory or from the file). Batches are cut at every
//! [`hil_rerun::BATCH_TICKS`]-th `Sync` frame, a place both ends see.
//!
//! The 3D scene is the scenario's plant: the excavator from its URDF and parameter file
//! (cylinder pins, bores, strokes, ground, soil edge), the bench cylinder as its rig.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use bench_can::frame::id_word;
use bench_can::{CanAnyFrame, Received};
use can_matrix::protocol::{MessageKind, Protocol};
use hil_rerun::{
    Backpressure, BenchRig, CylinderMount, Event, FrameBits, Ground, Layout, Level, LiveRecorder,
    LiveReport, RobotScene, RunEnd, Scene, SinkSpec,
};
use plant_models::{BenchCylinderParams, ExcavatorParams, ParamDoc};

use hil_engine::record::{Observer, TimingRow};
use hil_engine::report::{Report, RerunSinkReport, Verdict};
use hil_engine::scenario::{Mode, Scenario};
use hil_engine::types::FaultEvent;

/// Why a recording could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// A sink's file cannot be written (refused before the run starts).
    #[error(transparent)]
    Open(#[from] hil_rerun::OpenError),
    /// A file of the run directory is missing or malformed.
    #[error("{path}: {message}")]
    RunFile {
        /// The file (with `:line` where known).
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The plant's parameters or URDF could not be read for the scene.
    #[error("scene: {0}")]
    Scene(String),
}

/// The id word of `Sync` (the first frame of every tick).
fn sync_word() -> Option<u32> {
    Protocol::bench()
        .message(MessageKind::Sync)
        .map(|m| m.id_word())
        .ok()
}

/// A recording being made, from either end.
pub struct RunRecording {
    rec: LiveRecorder,
    /// Bus time of tick 0's `Sync`, µs.
    origin_us: Option<u64>,
    syncs: u64,
    /// [`sync_word`], looked up once.
    sync: Option<u32>,
}

impl std::fmt::Debug for RunRecording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunRecording")
            .field("syncs", &self.syncs)
            .finish()
    }
}

/// The recording's id for the run in `run_dir`: the same for `hil run --rerun` and a later
/// `hil view` of the same directory.
fn recording_id(run_dir: &Path) -> String {
    let name = run_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    format!("hil-{name}")
}

impl RunRecording {
    /// Opens the sinks for a run in `run_dir` (a file that cannot be written is an error;
    /// a viewer that cannot be reached is reported at the end). `wait_for_files`: files wait
    /// for room in their queue instead of dropping batches (lockstep, `hil view`).
    pub fn start(
        sinks: &[SinkSpec],
        run_dir: &Path,
        layout: &Layout,
        wait_for_files: bool,
    ) -> Result<RunRecording, ViewError> {
        let policy = |s: &SinkSpec| match s {
            SinkSpec::Save(_) if wait_for_files => Backpressure::Wait,
            _ => Backpressure::Drop,
        };
        let rec = LiveRecorder::start(sinks, run_dir, layout, &recording_id(run_dir), policy)?;
        Ok(RunRecording {
            rec,
            origin_us: None,
            syncs: 0,
            sync: sync_word(),
        })
    }

    /// One frame at bus time `t_ns`.
    pub fn frame(&mut self, t_ns: u64, frame: &CanAnyFrame) {
        let us = t_ns / 1000;
        if self.sync.is_some_and(|w| id_word(frame) == w) {
            self.origin_us.get_or_insert(us);
            if self.syncs > 0 && self.syncs.is_multiple_of(hil_rerun::BATCH_TICKS as u64) {
                self.rec.cut();
            }
            self.syncs += 1;
        }
        let t_s = match self.origin_us {
            Some(o) if us >= o => (us - o) as f64 * 1e-6,
            Some(o) => -((o - us) as f64 * 1e-6),
            None => -1.0,
        };
        self.rec.frame(FrameBits {
            t_s,
            bits: bench_can::wire_model::frame_bits(frame).total(),
        });
    }

    /// One `signals.csv` row.
    pub fn signals(&mut self, row: &[f64]) {
        self.rec.tick(row);
    }

    /// One `timing.csv` row.
    pub fn timing(&mut self, row: &TimingRow) {
        self.rec.timing(hil_rerun::TimingRow {
            t_s: row.t_s,
            latency_us: row.latency_us.unwrap_or(f64::NAN),
            deadline_misses: row.deadline_misses,
        });
    }

    /// One event of the report.
    pub fn event(&mut self, event: &FaultEvent) {
        self.rec.event(event_of(event));
    }

    /// The end, from the report; waits (bounded) for the sinks.
    pub fn finish(self, report: &Report) -> Vec<RerunSinkReport> {
        sink_reports(self.rec.finish(&end_of(report)))
    }
}

fn sink_reports(r: LiveReport) -> Vec<RerunSinkReport> {
    r.sinks
        .into_iter()
        .map(|s| RerunSinkReport {
            sink: s.sink,
            batches_sent: s.batches_sent,
            batches_dropped: s.batches_dropped,
            ticks_dropped: s.ticks_dropped,
            complete: s.complete,
            error: s.error,
        })
        .collect()
}

/// The live end: a [`RunRecording`] watching the recorder.
impl Observer for RunRecording {
    fn frame(&mut self, rx: &Received) {
        RunRecording::frame(self, rx.timestamp.as_nanos(), &rx.frame);
    }
    fn signals(&mut self, row: &[f64]) {
        RunRecording::signals(self, row);
    }
    fn timing(&mut self, row: &TimingRow) {
        RunRecording::timing(self, row);
    }
    fn event(&mut self, event: &FaultEvent) {
        RunRecording::event(self, event);
    }
}

/// An event as one line of text: `kind: detail`, then its other fields as `report.json`
/// names them (whichever the event has: layer, fault, id, target, source, ...).
fn event_of(e: &FaultEvent) -> Event {
    let mut text = format!("{}: {}", e.kind, e.detail);
    if let Ok(serde_json::Value::Object(map)) = serde_json::to_value(e) {
        for (k, v) in map {
            if ["t_s", "kind", "detail"].contains(&k.as_str()) || v.is_null() {
                continue;
            }
            match v {
                serde_json::Value::String(s) => text.push_str(&format!(" {k}={s}")),
                other => text.push_str(&format!(" {k}={other}")),
            }
        }
    }
    let level = match e.kind.as_str() {
        "safe_state" | "estop" | "controller_exit" => Level::Error,
        _ => Level::Warn,
    };
    Event {
        t_s: e.t_s,
        text,
        level,
    }
}

/// The verdict and each criterion.
fn end_of(r: &Report) -> RunEnd {
    let mut text = format!(
        "{}: {} ({})",
        r.scenario,
        r.verdict.as_str().to_uppercase(),
        r.reason
    );
    for c in &r.criteria {
        let value = c.value.map_or("n/a".to_owned(), |v| format!("{v:.4}"));
        // The limit as `report.json` prints it (shortest round trip).
        let limit = serde_json::to_string(&c.limit).unwrap_or_default();
        text.push_str(&format!(
            "\n{}: {value} (limit {limit}) {}",
            c.name,
            if c.passed { "pass" } else { "FAIL" }
        ));
    }
    RunEnd {
        t_s: r.sim_time_s,
        passed: r.verdict == Verdict::Pass,
        text,
    }
}

/// The recording's layout for a run of `scenario` with these `signals.csv` columns.
pub fn layout(scenario: &Scenario, columns: Vec<String>) -> Result<Layout, ViewError> {
    let (bitrate, _) = Protocol::bench().bitrates();
    Ok(Layout {
        run_name: scenario.file.name.clone(),
        columns,
        scene: scene_of(scenario)?,
        bitrate_bps: bitrate as f64,
    })
}

/// The layout of a run of `prepared`: its `signals.csv` columns as the runner records them.
pub fn layout_of(prepared: &hil_engine::scenario::Prepared) -> Result<Layout, ViewError> {
    let names: Vec<String> = prepared.cylinders.iter().map(|c| c.name.clone()).collect();
    let outputs: Vec<String> = hil_engine::runner::recorded_outputs(prepared)
        .into_iter()
        .map(|(_, n)| n)
        .collect();
    layout(
        &prepared.scenario,
        hil_engine::record::signal_columns(&names, &outputs),
    )
}

/// Whether files should wait for room rather than drop (lockstep: nothing is real time).
pub fn files_wait(scenario: &Scenario) -> bool {
    scenario.file.mode == Mode::Lockstep
}

/// The scene of the scenario's plant.
pub fn scene_of(scenario: &Scenario) -> Result<Scene, ViewError> {
    let plant = &scenario.file.plant;
    let params = plant.params.as_ref().map(|p| scenario.dir().join(p));
    let doc = match &params {
        Some(p) => ParamDoc::from_file(p),
        None => Ok(ParamDoc::defaults()),
    }
    .and_then(|d| d.with_overrides(&plant.overrides))
    .map_err(|e| ViewError::Scene(e.to_string()))?;
    Ok(match plant.name.as_str() {
        "excavator" => {
            let p: ExcavatorParams = doc
                .deserialize()
                .map_err(|e| ViewError::Scene(e.to_string()))?;
            let text = match &p.urdf {
                None => excavator_urdf::URDF.to_owned(),
                Some(u) => {
                    let dir = params
                        .as_deref()
                        .and_then(Path::parent)
                        .map(Path::to_path_buf)
                        .unwrap_or_default();
                    let path = dir.join(u);
                    std::fs::read_to_string(&path)
                        .map_err(|e| ViewError::Scene(format!("{}: {e}", path.display())))?
                }
            };
            let robot = hil_rerun::urdf_rs::read_from_string(&text)
                .map_err(|e| ViewError::Scene(format!("URDF: {e}")))?;
            let cylinders = p
                .cylinders
                .iter()
                .filter(|(_, c)| c.enabled)
                .map(|(name, c)| CylinderMount {
                    name: name.clone(),
                    base_pin: c.base_pin.clone(),
                    rod_pin: c.rod_pin.clone(),
                    closed_length: c.dead_length + c.cylinder.stroke,
                    stroke: c.cylinder.stroke,
                    bore: c.cylinder.piston_diameter,
                    rod_diameter: c.cylinder.rod_diameter,
                })
                .collect();
            Scene::Robot(Box::new(RobotScene {
                robot,
                cylinders,
                tip_link: Some(p.soil.edge_link.clone()),
                ground: Some(Ground {
                    height: p.ground.height,
                    dig_zone: p.ground.dig_zone,
                }),
                pressure_full_scale_pa: p.supply.pressure,
            }))
        }
        "bench_cylinder" => {
            let p: BenchCylinderParams = doc
                .deserialize()
                .map_err(|e| ViewError::Scene(e.to_string()))?;
            Scene::BenchRig(BenchRig {
                piston_diameter: p.cylinder.piston_diameter,
                rod_diameter: p.cylinder.rod_diameter,
                stroke: p.cylinder.stroke,
                pressure_full_scale_pa: p.supply.pressure,
            })
        }
        _ => Scene::None,
    })
}

/// The observer cell `hil run` hands the runner.
pub type LiveCell = RefCell<RunRecording>;

// ---------------------------------------------------------------------------------------
// From the files (`hil view`)

fn run_file_error(path: &Path, line: Option<u64>, message: impl Into<String>) -> ViewError {
    ViewError::RunFile {
        path: match line {
            Some(l) => format!("{}:{l}", path.display()),
            None => path.display().to_string(),
        },
        message: message.into(),
    }
}

/// Reads a CSV of numbers: its header and rows (an empty field is NaN).
fn read_numbers(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>), ViewError> {
    let mut reader =
        csv::Reader::from_path(path).map_err(|e| run_file_error(path, None, e.to_string()))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| run_file_error(path, Some(1), e.to_string()))?
        .iter()
        .map(str::to_owned)
        .collect();
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map(|p| p.line());
            run_file_error(path, line, e.to_string())
        })?;
        let line = record.position().map(|p| p.line());
        let row = record
            .iter()
            .zip(&header)
            .map(|(f, h)| match f {
                "" => Ok(f64::NAN),
                f => f.parse::<f64>().map_err(|_| {
                    run_file_error(path, line, format!("column {h}: not a number: {f:?}"))
                }),
            })
            .collect::<Result<Vec<f64>, _>>()?;
        if row.len() != header.len() {
            return Err(run_file_error(
                path,
                line,
                format!("{} fields, the header has {}", row.len(), header.len()),
            ));
        }
        rows.push(row);
    }
    Ok((header, rows))
}

/// Rebuilds the recording of the finished run in `run_dir` and sends it to `sinks` (a
/// missing scenario file leaves the 3D scene out, with a warning on stderr).
pub fn rebuild(run_dir: &Path, sinks: &[SinkSpec]) -> Result<Vec<RerunSinkReport>, ViewError> {
    let report_path = run_dir.join(crate::report::REPORT_FILE);
    let text = std::fs::read_to_string(&report_path)
        .map_err(|e| run_file_error(&report_path, None, e.to_string()))?;
    let report: Report = serde_json::from_str(&text)
        .map_err(|e| run_file_error(&report_path, Some(e.line() as u64), e.to_string()))?;
    let signals_path = run_dir.join(hil_engine::record::SIGNALS_FILE);
    let (header, rows) = read_numbers(&signals_path)?;
    if header.len() < 2 || header[0] != "t_s" || header[1] != "safe_state" {
        return Err(run_file_error(
            &signals_path,
            Some(1),
            "the header must start with t_s,safe_state",
        ));
    }
    let timing_path = run_dir.join(hil_engine::record::TIMING_FILE);
    let timing = if timing_path.exists() {
        read_numbers(&timing_path)?.1
    } else {
        Vec::new()
    };
    let scenario_file = PathBuf::from(&report.scenario_file);
    let scenario = Scenario::load(&scenario_file);
    let mut layout = match &scenario {
        Ok(s) => layout(s, header[2..].to_vec())?,
        Err(e) => {
            eprintln!("hil: warning: no 3D scene: {e}");
            Layout {
                columns: header[2..].to_vec(),
                bitrate_bps: Protocol::bench().bitrates().0 as f64,
                ..Layout::default()
            }
        }
    };
    layout.run_name.clone_from(&report.scenario);
    let mut rec = RunRecording::start(sinks, run_dir, &layout, true)?;

    let log_path = run_dir.join(hil_engine::record::LOG_FILE);
    let mut log = bench_can::log::LogReader::open(&log_path)
        .map_err(|e| run_file_error(&log_path, None, e.to_string()))?;
    let events = &report.faults;
    let (mut row, mut event) = (0usize, 0usize);
    // Everything of the ticks before tick `k`, in the order the run made it.
    let mut until_tick = |rec: &mut RunRecording, k: usize| {
        while row < k.min(rows.len()) {
            rec.signals(&rows[row]);
            if let Some(t) = timing.get(row) {
                rec.timing(&TimingRow {
                    t_s: t[0],
                    latency_us: (!t[1].is_nan()).then_some(t[1]),
                    deadline_misses: t[2] as u64,
                });
            }
            let next_t = rows.get(row + 1).map_or(f64::INFINITY, |r| r[0]);
            while let Some(e) = events.get(event) {
                if e.t_s >= next_t {
                    break;
                }
                rec.event(e);
                event += 1;
            }
            row += 1;
        }
    };
    let mut syncs = 0usize;
    let sync = sync_word();
    loop {
        let record = log
            .next_record()
            .map_err(|e| run_file_error(&log_path, Some(log.line()), e.to_string()))?;
        let Some(record) = record else { break };
        if sync.is_some_and(|w| id_word(&record.frame) == w) {
            // Tick `syncs` starts: the rows before it were recorded before this frame.
            until_tick(&mut rec, syncs);
            syncs += 1;
        }
        rec.frame(record.timestamp.as_nanos(), &record.frame);
    }
    until_tick(&mut rec, usize::MAX);
    while let Some(e) = events.get(event) {
        rec.event(e);
        event += 1;
    }
    Ok(rec.finish(&report))
}
