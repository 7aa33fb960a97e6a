//! The scenario file's sections as serde types: what `docs/scenario.md` documents, with
//! every struct denying unknown fields and every default named.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

use super::{Disturbance, RealtimeSection, Reference};

/// How time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Virtual time: each tick waits for the controller; reproducible, faster than real time.
    Lockstep,
    /// Wall-clock pacing: absolute deadlines, the controller must keep up (`docs/realtime.md`).
    Realtime,
}

impl Mode {
    /// The name in files and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

/// `[plant]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// Registry name, e.g. `bench_cylinder`.
    pub name: String,
    /// Parameter file, relative to the scenario file; absent: the built-in defaults.
    #[serde(default)]
    pub params: Option<PathBuf>,
    /// `path.to.param = value` overrides applied on top of the file.
    #[serde(default)]
    pub overrides: Vec<String>,
}

fn default_startup() -> f64 {
    10.0
}
fn default_response() -> f64 {
    0.5
}
fn default_delay() -> u32 {
    1
}
fn default_misses() -> u32 {
    10
}
fn default_hb_timeout() -> f64 {
    0.1
}

/// `[controller]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// argv; `{bus}` in any element is replaced by the bus string.
    pub command: Vec<String>,
    /// Extra environment variables.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Working directory, relative to the scenario file (default: hil's own).
    #[serde(default)]
    pub cwd: Option<PathBuf>,
    /// Wall-clock time allowed from spawn to the first `Ctrl_Heartbeat`, s.
    #[serde(default = "default_startup")]
    pub startup_timeout_s: f64,
    /// Wall-clock time the runner waits for each tick's `Valve_Cmd`, s.
    #[serde(default = "default_response")]
    pub response_timeout_s: f64,
    /// Ticks between the tick a command answers and the first step it drives (default 1:
    /// the command computed from tick k's sensors applies from tick k+1).
    #[serde(default = "default_delay")]
    pub command_delay_ticks: u32,
    /// Consecutive deadline misses that put the plant in its safe state.
    #[serde(default = "default_misses")]
    pub max_consecutive_misses: u32,
    /// Virtual time without a heartbeat that puts the plant in its safe state, s.
    #[serde(default = "default_hb_timeout")]
    pub heartbeat_timeout_s: f64,
    /// Run the controller under the CAN preload library: an unmodified SocketCAN program
    /// whose sockets join this run's virtual bus (docs/preload.md).
    #[serde(default)]
    pub preload: Option<PreloadSection>,
}

/// `[controller.preload]`: the SocketCAN interface the controller opens, which the
/// preload library maps to the run's virtual bus.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PreloadSection {
    /// The interface name (default `vcan0`).
    #[serde(default = "default_preload_interface")]
    pub interface: String,
}

fn default_preload_interface() -> String {
    "vcan0".into()
}

/// `[criteria.<cylinder>]`: limits on the tracking error, mm (absent: not checked).
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CylinderCriteria {
    /// Limit on max |e|.
    pub max_abs_error_mm: Option<f64>,
    /// Limit on mean |e|.
    pub mean_abs_error_mm: Option<f64>,
    /// Limit on the standard deviation of |e| (the paper's sigma_e).
    pub std_error_mm: Option<f64>,
    /// Limit on the RMS error.
    pub rmse_mm: Option<f64>,
    /// Limit on the overshoot of a step, % of the step.
    pub overshoot_percent: Option<f64>,
    /// Limit on the 2 % settling time of a step, s after the step.
    pub settling_time_s: Option<f64>,
    /// Limit on the 10-90 % rise time of a step, s.
    pub rise_time_s: Option<f64>,
    /// Limit on the overshoot of a step, mm (the paper's maximum step error).
    pub overshoot_mm: Option<f64>,
    /// Limit on the steady-state error of a step, mm.
    pub steady_state_error_mm: Option<f64>,
    /// Limit on the total variation of the valve command, V (control-input smoothness).
    pub command_total_variation_v: Option<f64>,
    /// Limit on the total variation of the valve command per second, V/s.
    pub command_total_variation_v_per_s: Option<f64>,
}

impl CylinderCriteria {
    /// Every limit by its field name (also the metric's name in `report.json` and the
    /// criterion's, `<cylinder>.<field>`), in the order criteria are reported.
    pub fn limits(&self) -> [(&'static str, Option<f64>); 11] {
        [
            ("max_abs_error_mm", self.max_abs_error_mm),
            ("mean_abs_error_mm", self.mean_abs_error_mm),
            ("std_error_mm", self.std_error_mm),
            ("rmse_mm", self.rmse_mm),
            ("overshoot_percent", self.overshoot_percent),
            ("overshoot_mm", self.overshoot_mm),
            ("rise_time_s", self.rise_time_s),
            ("settling_time_s", self.settling_time_s),
            ("steady_state_error_mm", self.steady_state_error_mm),
            ("command_total_variation_v", self.command_total_variation_v),
            (
                "command_total_variation_v_per_s",
                self.command_total_variation_v_per_s,
            ),
        ]
    }
}

/// `[criteria.can]`: limits on the bus and the controller's timing.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CanCriteria {
    /// Most deadline misses allowed.
    pub deadline_misses: Option<u64>,
    /// Most bad frames (unknown id, wrong length, CRC, out of range) allowed.
    pub bad_frames: Option<u64>,
    /// Most alive-counter gaps in the controller's frames allowed.
    pub alive_gaps: Option<u64>,
    /// Limit on the 99th percentile of the controller latency (`Sync` sent to
    /// `Valve_Cmd` received, wall clock), µs.
    pub latency_p99_us: Option<f64>,
    /// Most frames lost allowed (alive-counter losses plus frames the bus dropped).
    pub frames_lost: Option<u64>,
    /// Most CRC errors in the controller's frames allowed.
    pub crc_errors: Option<u64>,
    /// Limit on the bus load, %.
    pub bus_load_percent: Option<f64>,
    /// `true`: the plant must never enter its safe state (watchdog trip or E-stop).
    pub no_safe_state_trip: Option<bool>,
}

impl CanCriteria {
    /// The limits that are real numbers, by field name (checked to be finite and >= 0).
    pub fn float_limits(&self) -> [(&'static str, Option<f64>); 2] {
        [
            ("latency_p99_us", self.latency_p99_us),
            ("bus_load_percent", self.bus_load_percent),
        ]
    }
}

/// The scenario file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Scenario name (output directory, reports).
    pub name: String,
    /// Optional free text.
    #[serde(default)]
    pub description: Option<String>,
    /// `[plant]`.
    pub plant: PlantSection,
    /// Bus string: `virtual:` (a fresh private bus per run), `virtual:NAME` or
    /// `socketcan:IFACE`.
    #[serde(default = "default_bus")]
    pub bus: String,
    /// The binding (a DBC connected to the plant), relative to the scenario file;
    /// absent: the project's bench protocol ([`default_binding`]).
    #[serde(default)]
    pub binding: Option<PathBuf>,
    /// `lockstep` (default) or `realtime`.
    #[serde(default = "default_mode")]
    pub mode: Mode,
    /// Control period, s.
    #[serde(default = "default_period")]
    pub period: f64,
    /// Simulated time, s.
    pub duration: f64,
    /// Seed of everything random (plant sensor noise).
    #[serde(default)]
    pub seed: u64,
    /// `[controller]`.
    pub controller: ControllerSection,
    /// `[reference.<cylinder>]`.
    pub reference: BTreeMap<String, Reference>,
    /// `[disturbance.<cylinder>]`.
    #[serde(default)]
    pub disturbance: BTreeMap<String, Disturbance>,
    /// `[criteria.<cylinder>]` and `[criteria.can]`.
    #[serde(default)]
    pub criteria: BTreeMap<String, toml::Table>,
    /// `[[faults]]`: the fault schedule, checked into [`Scenario::faults`].
    #[serde(default)]
    pub faults: Vec<toml::Table>,
    /// `[realtime]`: scheduling and pacing of a real-time run (`hil run`'s flags override
    /// it; ignored in lockstep).
    #[serde(default)]
    pub realtime: RealtimeSection,
}

fn default_bus() -> String {
    "virtual:".to_string()
}
fn default_mode() -> Mode {
    Mode::Lockstep
}
fn default_period() -> f64 {
    0.002
}
