//! The verdict and its evidence as data: [`Report`] (what `report.json` holds), the
//! criteria evaluated against the scenario, and the in-memory [`Evidence`] a caller gets
//! with it. Writing the files (`report.json`, `junit.xml`, `report.md`) is the
//! applications' job (crate `harness`): the engine hands back types, not files.
//!
//! `report.json` is an interface (CI scripts, dashboards and campaign merges read it),
//! so it is versioned ([`SCHEMA_VERSION`]) and documented field by field in
//! `docs/scenario.md`; fields are only ever added within a major version.
//!
//! The verdict, in order of precedence: `aborted` (SIGINT/SIGTERM), `controller_fault`
//! (crash, exit, no heartbeat, safe-state trip), `fail` (a criterion failed), `pass`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::metrics::{Latency, LatencyRecorder, PeriodStats, TrackingMetrics, TrackingRecorder};
use crate::scenario::{Mode, Scenario};
use crate::types::{BadFrames, FaultEvent};

/// Version of the `report.json` schema. 1.5 added `controller_preload` (a controller run
/// under the CAN preload library). 1.4 added `realtime.controller_processes[]` and
/// the per-message CRC and counter errors of `can.periods[]`. 1.3 added the per-id cycle times, gaps and
/// timeouts of `can.periods[]`. 1.1 added (additively) per-step metrics
/// (`steps[]`, `rise_time_s`, `overshoot_mm`), `command_total_variation_v_per_s`,
/// `can.periods[]`, `can.periods_untracked_frames`, `can.safe_state_trips` and the
/// criteria on them.
pub const SCHEMA_VERSION: &str = "1.5";

/// How a controller under the CAN preload library was started.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreloadReport {
    /// The interface name it opens.
    pub interface: String,
    /// `HIL_CAN_MAP` as it got it.
    pub map: String,
    /// The library (`LD_PRELOAD`'s first entry).
    pub library: PathBuf,
}

/// What a run gives back: its [`Report`] (what `report.json` holds), the in-memory
/// [`Evidence`] behind it, and where its files are. Callers take what they need from
/// these types; nothing they need is left to be read back from the run's files.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The verdict and the figures.
    pub report: Report,
    /// The recorded series (per cylinder, per answered tick).
    pub evidence: Evidence,
    /// The run directory (`bus.log`, `signals.csv`, `timing.csv`, the controller's output).
    pub out_dir: PathBuf,
}

/// What the run recorded beyond its figures: the time series the human report's charts
/// are drawn from and the tuner's ITAE is taken from. Kept in memory by the runner (not
/// read back from `signals.csv`); not part of `report.json`.
#[derive(Debug, Clone, Default)]
pub struct Evidence {
    /// Per cylinder, in bus order: its name and samples.
    pub cylinders: Vec<(String, TrackingRecorder)>,
    /// Controller latencies, µs, one per answered tick (summarised: percentiles and the
    /// distribution, in bounded memory).
    pub latency_us: LatencyRecorder,
}

/// The outcome of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every criterion passed.
    Pass,
    /// A criterion failed.
    Fail,
    /// Stopped by a signal.
    Aborted,
    /// The controller crashed, exited, never started or went silent.
    ControllerFault,
    /// The harness could not go on: the plant failed to integrate a step (its parameters
    /// make it diverge). The report says where and why, up to that tick.
    InternalError,
}

impl Verdict {
    /// The exit code of `hil run` for this verdict.
    pub fn exit_code(self) -> u8 {
        match self {
            Verdict::Pass => 0,
            Verdict::Fail => 1,
            Verdict::ControllerFault => 3,
            Verdict::InternalError => 4,
            Verdict::Aborted => 130,
        }
    }
    /// As in the report.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
            Verdict::Aborted => "aborted",
            Verdict::ControllerFault => "controller_fault",
            Verdict::InternalError => "internal_error",
        }
    }
}

/// Bus and timing figures.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CanReport {
    /// Ticks without a `Valve_Cmd` within the response timeout.
    pub deadline_misses: u64,
    /// Frames inferred lost from alive counters, plus frames the bus dropped.
    pub frames_lost: u64,
    /// CRC errors in the controller's frames.
    pub crc_errors: u64,
    /// Wire busy time over bus time, % (the wire model's, stuff bits included).
    pub bus_load_percent: f64,
    /// Wall-clock time from sending `Sync` to receiving `Valve_Cmd`, µs.
    pub latency_us: Latency,
    /// Frames in the candump log (both directions).
    pub frames_total: u64,
    /// Frames the controller sent (`Valve_Cmd`, `Heartbeat`, an `EStop_Req` it says is its
    /// own).
    pub frames_from_controller: u64,
    /// Frames other nodes sent (an operator's or a monitor's `EStop_Req`, unknown ids).
    pub frames_from_others: u64,
    /// Alive-counter gaps in the controller's frames.
    pub alive_gaps: u64,
    /// Bad frames by kind.
    pub bad_frames: BadFrames,
    /// Frames the harness could not send (its side bus-off, an injected `bus_off`).
    pub send_errors: u64,
    /// Sensor frames the harness did not send because a reading was invalid (NaN: a
    /// plant `dropout` fault in mode `nan`).
    pub sensor_frames_withheld: u64,
    /// Times the plant entered its safe state (watchdog trip or E-stop).
    pub safe_state_trips: u64,
    /// Period and jitter per CAN id, for the plant's and the controller's frames.
    pub periods: Vec<PeriodStats>,
    /// Frames of ids beyond the tracked 64 per sender (not in `periods`).
    pub periods_untracked_frames: u64,
}

/// One cylinder's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CylinderReport {
    /// The metrics, flattened into the cylinder's object.
    #[serde(flatten)]
    pub metrics: TrackingMetrics,
}

/// One evaluated criterion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriterionResult {
    /// `bucket.max_abs_error_mm`, `can.deadline_misses`, ...
    pub name: String,
    /// The limit (value must be <= limit).
    pub limit: f64,
    /// The measured value (`null`: not measurable, e.g. a step that never settled).
    pub value: Option<f64>,
    /// Whether it passed.
    pub passed: bool,
}

/// How one `--rerun` destination did (`report.json`'s `rerun`). The serialisable twin of
/// `hil_rerun::SinkReport`: the report's schema is the same whether or not this `hil` was
/// built with the `rerun` feature (which alone pulls in `hil_rerun`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RerunSinkReport {
    /// `spawn`, `connect URL` or `save FILE`.
    pub sink: String,
    /// Batches (about 0.5 s of run each) handed to its logging thread.
    pub batches_sent: u64,
    /// Batches dropped because its queue was full (a slow or absent viewer).
    pub batches_dropped: u64,
    /// Ticks in the dropped batches.
    pub ticks_dropped: u64,
    /// Whether all of the run reached it and was flushed.
    pub complete: bool,
    /// What went wrong (a viewer that could not be started or reached).
    pub error: Option<String>,
}

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// [`SCHEMA_VERSION`] for the reports this build writes; what a report read back
    /// says it is.
    pub schema_version: String,
    /// Scenario name.
    pub scenario: String,
    /// Scenario file.
    pub scenario_file: String,
    /// The verdict.
    pub verdict: Verdict,
    /// Why, in words.
    pub reason: String,
    /// `lockstep` or `realtime`.
    pub mode: Mode,
    /// Seed.
    pub seed: u64,
    /// Control period, s.
    pub period_s: f64,
    /// Simulated time reached, s.
    pub sim_time_s: f64,
    /// Wall time of the whole run (start-up included), s.
    pub wall_time_s: f64,
    /// Simulated seconds per wall second of the tick loop.
    pub realtime_factor: f64,
    /// The bus string.
    pub bus: String,
    /// The controller's argv.
    pub controller: Vec<String>,
    /// The controller's pid (its process group id), for post-mortems.
    pub controller_pid: Option<u32>,
    /// How the controller ended.
    pub controller_end: Option<String>,
    /// The controller ran under the CAN preload library (`[controller.preload]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_preload: Option<PreloadReport>,
    /// Per cylinder.
    pub cylinders: BTreeMap<String, CylinderReport>,
    /// Bus and timing.
    pub can: CanReport,
    /// Criteria, evaluated.
    pub criteria: Vec<CriterionResult>,
    /// Events (at most 50 per kind; the counts in `can` and `fault_counts` are complete).
    pub faults: Vec<FaultEvent>,
    /// Every event kind of `faults` and how many times it happened (uncapped).
    pub fault_counts: BTreeMap<String, u64>,
    /// Real-time runs only: pacing, scheduling granted, cycle lateness, plant step times
    /// (`docs/realtime.md`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<crate::realtime::RealtimeReport>,
    /// Runs with `--rerun` only: how each recording destination did (`docs/rerun.md`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rerun: Vec<RerunSinkReport>,
}

impl Report {
    /// Builds the report and its verdict. `end` is the verdict forced by how the run
    /// ended (abort, controller fault), if any.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scenario: &Scenario,
        end: Option<(Verdict, String)>,
        sim_time_s: f64,
        wall_time_s: f64,
        loop_wall_s: f64,
        cylinders: BTreeMap<String, CylinderReport>,
        can: CanReport,
        faults: Vec<FaultEvent>,
        fault_counts: BTreeMap<String, u64>,
    ) -> Report {
        let criteria = evaluate(scenario, &cylinders, &can);
        let failed: Vec<&str> = criteria
            .iter()
            .filter(|c| !c.passed)
            .map(|c| c.name.as_str())
            .collect();
        let (verdict, reason) = match end {
            Some(v) => v,
            None if failed.is_empty() => (Verdict::Pass, "all criteria passed".to_string()),
            None => (Verdict::Fail, format!("failed: {}", failed.join(", "))),
        };
        let f = &scenario.file;
        Report {
            schema_version: SCHEMA_VERSION.to_string(),
            scenario: f.name.clone(),
            scenario_file: scenario.path.display().to_string(),
            verdict,
            reason,
            mode: f.mode,
            seed: f.seed,
            period_s: f.period,
            sim_time_s,
            wall_time_s,
            realtime_factor: if loop_wall_s > 0.0 {
                sim_time_s / loop_wall_s
            } else {
                0.0
            },
            bus: String::new(),
            controller: Vec::new(),
            controller_pid: None,
            controller_end: None,
            controller_preload: None,
            cylinders,
            can,
            criteria,
            faults,
            fault_counts,
            realtime: None,
            rerun: Vec::new(),
        }
    }

    /// The report without its wall-clock figures: what two runs with the same seed must
    /// have in common, bit for bit.
    pub fn reproducible_part(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            for k in [
                "wall_time_s",
                "realtime_factor",
                "bus",
                "controller",
                "controller_pid",
            ] {
                o.remove(k);
            }
            if let Some(can) = o.get_mut("can").and_then(|c| c.as_object_mut()) {
                can.remove("latency_us");
            }
        }
        v
    }
}

/// The measured value of a cylinder criterion (see [`CylinderCriteria::limits`]); step
/// criteria take the worst step (`None`: no step, or a step without the value).
///
/// [`CylinderCriteria::limits`]: crate::scenario::CylinderCriteria::limits
fn cylinder_value(m: &TrackingMetrics, field: &str) -> Option<f64> {
    match field {
        "max_abs_error_mm" => Some(m.max_abs_error_mm),
        "mean_abs_error_mm" => Some(m.mean_abs_error_mm),
        "std_error_mm" => Some(m.std_error_mm),
        "rmse_mm" => Some(m.rmse_mm),
        "overshoot_percent" => m.worst_step(|s| Some(s.overshoot_percent)),
        "overshoot_mm" => m.worst_step(|s| Some(s.overshoot_mm)),
        "rise_time_s" => m.worst_step(|s| s.rise_time_s),
        "settling_time_s" => m.worst_step(|s| s.settling_time_s),
        "steady_state_error_mm" => m.worst_step(|s| Some(s.steady_state_error_mm)),
        "command_total_variation_v" => Some(m.command_total_variation_v),
        "command_total_variation_v_per_s" => Some(m.command_total_variation_v_per_s),
        _ => None,
    }
}

fn evaluate(
    scenario: &Scenario,
    cylinders: &BTreeMap<String, CylinderReport>,
    can: &CanReport,
) -> Vec<CriterionResult> {
    let mut out = Vec::new();
    let mut check = |name: String, limit: Option<f64>, value: Option<f64>| {
        if let Some(limit) = limit {
            out.push(CriterionResult {
                passed: value.is_some_and(|v| v <= limit),
                name,
                limit,
                value,
            });
        }
    };
    for (cyl, c) in &scenario.cylinder_criteria {
        let Some(m) = cylinders.get(cyl).map(|r| &r.metrics) else {
            continue;
        };
        for (field, limit) in c.limits() {
            check(format!("{cyl}.{field}"), limit, cylinder_value(m, field));
        }
    }
    let cc = &scenario.can_criteria;
    let counts: [(&str, Option<u64>, u64); 6] = [
        ("deadline_misses", cc.deadline_misses, can.deadline_misses),
        ("bad_frames", cc.bad_frames, can.bad_frames.total()),
        ("alive_gaps", cc.alive_gaps, can.alive_gaps),
        ("frames_lost", cc.frames_lost, can.frames_lost),
        ("crc_errors", cc.crc_errors, can.crc_errors),
        // `no_safe_state_trip = true`: at most 0 trips.
        (
            "no_safe_state_trip",
            cc.no_safe_state_trip.filter(|on| *on).map(|_| 0),
            can.safe_state_trips,
        ),
    ];
    for (field, limit, value) in counts {
        check(
            format!("can.{field}"),
            limit.map(|l| l as f64),
            Some(value as f64),
        );
    }
    // No latency sample (no answered tick): not measurable, the limit fails.
    let p99 = (can.latency_us.samples > 0).then_some(can.latency_us.p99);
    check("can.latency_p99_us".into(), cc.latency_p99_us, p99);
    check(
        "can.bus_load_percent".into(),
        cc.bus_load_percent,
        Some(can.bus_load_percent),
    );
    out
}
