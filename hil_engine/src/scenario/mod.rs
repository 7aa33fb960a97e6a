//! Scenario files: what to run, against what, and what counts as a pass.
//!
//! A scenario is TOML (schema: `docs/scenario.md`), read with the same machinery the
//! plants use for their parameter files ([`plant_models::ParamDoc`]): every struct
//! denies unknown fields, and every error names the file, the line and the dotted field,
//! `fixtures/bad/scenarios/negative_period.toml:4: period: must be > 0, got -0.002`.
//!
//! Checking happens in two stages, both before anything is spawned:
//!
//! 1. [`Scenario::load`]: syntax, types, unknown and missing fields, values (period > 0,
//!    duration > 0, timeouts > 0, finite reference parameters), the mode (`lockstep`
//!    or `realtime`), the real-time settings (`[realtime]`: priorities, CPUs; see
//!    [`realtime`]), the fault schedule
//!    (`[[faults]]`: layer, kind, each kind's fields, windows; see [`faults`]).
//! 2. [`Scenario::prepare`]: the things that need the world — the plant is built from the
//!    registry with its parameter file, the wiring is checked (every referenced cylinder
//!    has its ports on the plant), the binding is loaded and wired to the plant
//!    ([`wiring`]: each signal's port found, converted, able to carry it; each
//!    controlled valve driven; each cycle time one the period serves), each reference
//!    stays inside the plant's declared `<cyl>.position` range over the whole run, the
//!    controller's program exists (resolved through `PATH` like a shell), and the output
//!    directory can be written; each plant fault's target exists on the plant and takes
//!    its kind ([`faults`]).
//!
//! Why refuse early: a HIL run that fails after 40 minutes because of a typo in a field
//! name, or one that silently ignores a misspelt criterion and passes, is worse than no
//! run. A CI job should get exit 2 and a line it can click.

pub mod faults;
pub mod realtime;
pub mod signal;
pub mod wiring;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use can_matrix::binding::{self, LoadError};
use plant_models::config::{FieldError, Validator};
use plant_models::{ConfigError, ParamDoc, Plant, Registry, RegistryError};

pub use faults::{FaultSchedule, PlantFault};
pub use realtime::RealtimeSection;
pub use signal::{CsvError, CsvTrajectory, Disturbance, Reference, Sample, StepPoint};

/// Why a scenario cannot run. Every variant is the user's input (exit 2).
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// A field of the scenario file: `FILE:LINE: FIELD: MESSAGE`.
    #[error(transparent)]
    Field(#[from] ConfigError),
    /// The plant could not be built (unknown plant, bad parameter file or override).
    #[error("{file}: plant: {source}")]
    Plant {
        /// The scenario file.
        file: String,
        /// What the registry said (its parameter errors name their own file and line).
        source: RegistryError,
    },
    /// A command-line override is invalid.
    #[error("{flag}: {message}")]
    Flag {
        /// The flag, e.g. `--duration`.
        flag: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The file of a `csv` reference: `FILE:LINE: MESSAGE (the file of FIELD)`.
    #[error(transparent)]
    Csv(#[from] signal::CsvError),
    /// The binding (or its DBC) cannot be loaded, or does not fit its DBC.
    #[error(transparent)]
    Binding(#[from] LoadError),
    /// The binding does not fit this run (its plant, references, period or mode):
    /// `BINDING:LINE: FIELD: MESSAGE`, one line each.
    #[error("{}", .errors.join("\n"))]
    Wiring {
        /// Each error, on its line of the binding file.
        errors: Vec<String>,
    },
    /// The output directory cannot be created or written.
    #[error("output directory {}: cannot be written: {message}", path.display())]
    OutputDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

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

/// Command-line overrides of `hil run`.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `--controller CMD` (split on whitespace).
    pub controller: Option<String>,
    /// `--bus BUS`.
    pub bus: Option<String>,
    /// `--seed N`.
    pub seed: Option<u64>,
    /// `--duration S`.
    pub duration: Option<f64>,
}

/// A loaded, checked scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file it came from, as given.
    pub path: PathBuf,
    /// The file's parsed fields (with overrides applied).
    pub file: ScenarioFile,
    /// Per-cylinder criteria.
    pub cylinder_criteria: BTreeMap<String, CylinderCriteria>,
    /// Bus criteria.
    pub can_criteria: CanCriteria,
    /// The fault schedule (`[[faults]]`).
    pub faults: FaultSchedule,
    doc: ParamDoc,
}

/// One cylinder of the run: its plant ports, reference and load.
#[derive(Debug, Clone)]
pub struct CylinderWiring {
    /// Name in the scenario and the plant (`bucket`).
    pub name: String,
    /// Its place in the run's order (the bench's bucket, arm, boom first, then the
    /// plant's other cylinders in its order), which also seeds its random load.
    pub order: u64,
    /// The reference.
    pub reference: Reference,
    /// The load disturbance, if any.
    pub disturbance: Option<Disturbance>,
    /// Input index of `<cyl>.valve_command`.
    pub valve_command: usize,
    /// Input index of `<cyl>.external_force`, if the plant has it.
    pub external_force: Option<usize>,
    /// Output index of `<cyl>.position`.
    pub position: usize,
    /// Output indices of velocity, cap and rod pressure, load force, spool (if present).
    pub velocity: Option<usize>,
    /// `<cyl>.pressure_cap`.
    pub pressure_cap: Option<usize>,
    /// `<cyl>.pressure_rod`.
    pub pressure_rod: Option<usize>,
    /// `<cyl>.load_force`.
    pub load_force: Option<usize>,
    /// `<cyl>.spool_position`.
    pub spool: Option<usize>,
}

/// A scenario ready to run: plant built, wiring checked, controller resolved.
pub struct Prepared {
    /// The scenario.
    pub scenario: Scenario,
    /// The plant, reset and seeded.
    pub plant: Box<dyn Plant>,
    /// The cylinders, in the run's order (bucket, arm, boom, then any other).
    pub cylinders: Vec<CylinderWiring>,
    /// The bus: the binding and its signals wired to this run.
    pub bus: wiring::BusWiring,
    /// The controller's argv with `{bus}` still in it; `argv[0]` resolved to a path.
    pub controller_argv: Vec<String>,
    /// The controller's working directory.
    pub controller_cwd: Option<PathBuf>,
    /// The output directory (created, writable).
    pub out_dir: PathBuf,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared")
            .field("scenario", &self.scenario.file.name)
            .field("cylinders", &self.cylinders)
            .field("controller_argv", &self.controller_argv)
            .field("out_dir", &self.out_dir)
            .finish()
    }
}

impl Scenario {
    /// Reads, parses and checks a scenario file (stage 1).
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Self::load_with::<&str>(path, &[])
    }

    /// [`Scenario::load`] with `path.to.field = value` assignments (TOML, as in
    /// `plant.overrides`) merged onto the file's TOML before any check, so every check of
    /// stage 1 applies to the result; an error a value introduces names the assignment
    /// (``override `duration = -1`: duration: ...``). Campaigns build their runs this way.
    pub fn load_with<S: AsRef<str>>(
        path: &Path,
        assignments: &[S],
    ) -> Result<Scenario, ScenarioError> {
        let doc = ParamDoc::from_file(path)
            .map_err(|mut e| {
                e.message = e.message.replace("parameter file", "scenario file");
                e
            })?
            .with_overrides(assignments)?;
        let mut file: ScenarioFile = doc.deserialize().map_err(missing_field_path)?;
        let mut v = Validator::new();
        if file.name.trim().is_empty()
            || file.name.contains('/')
            || file.name.contains('\0')
            || file.name.chars().any(char::is_whitespace)
        {
            v.fail("name", "must be a non-empty name without spaces or `/`");
        } else if file.name.len() > MAX_NAME_BYTES {
            // The default run directory is `<name>-<UTC time>`: within NAME_MAX (255).
            v.fail(
                "name",
                format!(
                    "{} bytes: at most {MAX_NAME_BYTES} (the run directory's name holds it and a time stamp)",
                    file.name.len()
                ),
            );
        }
        v.positive("period", file.period);
        v.positive("duration", file.duration);
        let ticks = (file.duration / file.period).round();
        if file.period > 0.0 && file.duration > 0.0 && ticks > MAX_TICKS {
            v.fail(
                "duration",
                format!(
                    "{} s at a period of {} s is {ticks:.3e} ticks; a run has at most {MAX_TICKS:.0e} (shorten it or lengthen the period)",
                    file.duration, file.period
                ),
            );
        }
        if file.period > 1.048_575 {
            v.fail(
                "period",
                "must be at most 1.048575 s (the Sync frame's range)",
            );
        }
        v.section("controller", |v| {
            if file.controller.command.is_empty() || file.controller.command[0].is_empty() {
                v.fail("command", "must name a program: [\"prog\", \"arg\", ...]");
            }
            timeout(v, "startup_timeout_s", file.controller.startup_timeout_s);
            timeout(v, "response_timeout_s", file.controller.response_timeout_s);
            timeout(
                v,
                "heartbeat_timeout_s",
                file.controller.heartbeat_timeout_s,
            );
            if file.controller.command_delay_ticks > MAX_COMMAND_DELAY_TICKS {
                v.fail(
                    "command_delay_ticks",
                    format!(
                        "{} ticks: at most {MAX_COMMAND_DELAY_TICKS}",
                        file.controller.command_delay_ticks
                    ),
                );
            }
            // exec(2) takes C strings: a NUL would end the run as a spawn failure.
            for (i, a) in file.controller.command.iter().enumerate() {
                if a.contains('\0') {
                    v.fail(&format!("command[{i}]"), "contains a NUL byte");
                }
            }
            for (k, val) in &file.controller.env {
                if k.is_empty() || k.contains('=') || k.contains('\0') {
                    v.fail(
                        &format!("env.{k}"),
                        "an environment variable's name must be non-empty, without `=` or NUL",
                    );
                } else if val.contains('\0') {
                    v.fail(&format!("env.{k}"), "the value contains a NUL byte");
                }
            }
            if file.controller.max_consecutive_misses == 0 {
                v.fail("max_consecutive_misses", "must be >= 1");
            }
        });
        if file.reference.is_empty() {
            v.fail(
                "reference",
                "needs at least one cylinder, e.g. [reference.bucket]",
            );
        }
        v.section("reference", |v| {
            for (name, r) in &file.reference {
                v.section(name, |v| r.validate(v));
            }
        });
        v.section("disturbance", |v| {
            for (name, d) in &file.disturbance {
                if !file.reference.contains_key(name) {
                    v.fail(
                        name,
                        format!("no [reference.{name}]: a disturbance needs a controlled cylinder"),
                    );
                }
                v.section(name, |v| {
                    d.validate(v);
                    let nyquist = 0.5 / file.period;
                    // At Nyquist a sine is sampled at its zeros (or not at all told apart
                    // from its alias): the band must lie below it.
                    if d.max_frequency_hz() >= nyquist {
                        v.fail(
                            "high_hz",
                            format!(
                                "{} Hz: must be below the Nyquist frequency of the control period, {nyquist} Hz",
                                d.max_frequency_hz()
                            ),
                        );
                    }
                });
            }
        });
        v.section("realtime", |v| file.realtime.validate(v));
        v.finish().map_err(|e| doc.field_error(e))?;
        // Files a reference reads (`kind = "csv"`), relative to the scenario file.
        let dir = scenario_dir(path);
        for (name, r) in file.reference.iter_mut() {
            r.load_files(&dir, &format!("reference.{name}"))?;
        }

        let mut cylinder_criteria = BTreeMap::new();
        let mut can_criteria = CanCriteria::default();
        for (key, table) in &file.criteria {
            let value = toml::Value::Table(table.clone());
            let fail = |m: String| {
                doc.field_error(FieldError {
                    field: format!("criteria.{key}"),
                    message: m,
                })
            };
            // A limit is a bound the value must not exceed: finite, >= 0.
            let check_limits = |limits: &[(&str, Option<f64>)]| {
                for (field, limit) in limits {
                    if let Some(l) = limit.filter(|l| !(l.is_finite() && *l >= 0.0)) {
                        return Err(doc.field_error(FieldError {
                            field: format!("criteria.{key}.{field}"),
                            message: format!("must be a finite limit >= 0, got {l}"),
                        }));
                    }
                }
                Ok(())
            };
            if key == "can" {
                can_criteria = value
                    .try_into()
                    .map_err(|e: toml::de::Error| fail(e.message().to_string()))?;
                check_limits(&can_criteria.float_limits())?;
            } else {
                if !file.reference.contains_key(key) {
                    return Err(fail(format!(
                        "no [reference.{key}]: criteria apply to controlled cylinders or `can`"
                    ))
                    .into());
                }
                let c: CylinderCriteria = value
                    .try_into()
                    .map_err(|e: toml::de::Error| fail(e.message().to_string()))?;
                check_limits(&c.limits())?;
                cylinder_criteria.insert(key.clone(), c);
            }
        }
        let faults = faults::parse(path, &file.faults)?;
        Ok(Scenario {
            path: path.to_path_buf(),
            file,
            cylinder_criteria,
            can_criteria,
            faults,
            doc,
        })
    }

    /// The scenario file's directory (relative paths inside it are relative to this).
    pub fn dir(&self) -> PathBuf {
        scenario_dir(&self.path)
    }

    fn field(&self, field: &str, message: impl Into<String>) -> ScenarioError {
        self.doc
            .field_error(FieldError {
                field: field.to_string(),
                message: message.into(),
            })
            .into()
    }

    /// Applies command-line overrides, checking each.
    pub fn apply(&mut self, o: &Overrides) -> Result<(), ScenarioError> {
        if let Some(c) = &o.controller {
            let argv: Vec<String> = c.split_whitespace().map(str::to_string).collect();
            if argv.is_empty() {
                return Err(ScenarioError::Flag {
                    flag: "--controller",
                    message: "must name a program".into(),
                });
            }
            self.file.controller.command = argv;
        }
        if let Some(b) = &o.bus {
            self.file.bus = b.clone();
        }
        if let Some(s) = o.seed {
            self.file.seed = s;
        }
        if let Some(d) = o.duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(ScenarioError::Flag {
                    flag: "--duration",
                    message: format!("must be > 0, got {d}"),
                });
            }
            let ticks = (d / self.file.period).round();
            if ticks > MAX_TICKS {
                return Err(ScenarioError::Flag {
                    flag: "--duration",
                    message: format!(
                        "{d} s at the scenario's period of {} s is {ticks:.3e} ticks; a run has at most {MAX_TICKS:.0e}",
                        self.file.period
                    ),
                });
            }
            self.file.duration = d;
        }
        Ok(())
    }

    /// Number of control ticks: `round(duration / period)`, at least 1.
    pub fn ticks(&self) -> u64 {
        ((self.file.duration / self.file.period).round() as u64).max(1)
    }

    /// Builds the scenario's plant from the registry (name, parameter file, overrides),
    /// reset and seeded with the scenario's seed. Part of [`Scenario::prepare`]; also what
    /// `hil identify` excites.
    pub fn build_plant(&self, registry: &Registry) -> Result<Box<dyn Plant>, ScenarioError> {
        let params = self.file.plant.params.as_ref().map(|p| self.dir().join(p));
        if let Some(p) = params.as_ref().filter(|p| !p.is_file()) {
            return Err(self.field(
                "plant.params",
                format!("no such parameter file {}", p.display()),
            ));
        }
        let mut plant = registry
            .create_from_file(
                &self.file.plant.name,
                params.as_deref(),
                &self.file.plant.overrides,
            )
            .map_err(|source| self.plant_error(source))?;
        plant.reseed(self.file.seed);
        Ok(plant)
    }

    /// A registry's refusal of `[plant]` on the scenario file's line where it can be
    /// placed: an unknown name on `plant.name`, a bad override on its entry of
    /// `plant.overrides`; an error in the parameter file keeps that file's own line.
    fn plant_error(&self, source: RegistryError) -> ScenarioError {
        match source {
            RegistryError::UnknownPlant { .. } => self.field("plant.name", source.to_string()),
            RegistryError::Config(e) => {
                let overrides = &self.file.plant.overrides;
                match overrides.iter().position(|o| {
                    e.file == format!("override `{}`", o.trim())
                        || e.file == format!("override `{o}`")
                }) {
                    Some(i) => {
                        let what = match e.field.as_str() {
                            "" => e.message.clone(),
                            f => format!("{f}: {}", e.message),
                        };
                        self.field(
                            &format!("plant.overrides[{i}]"),
                            format!("`{}`: {what}", overrides[i]),
                        )
                    }
                    None => ScenarioError::Plant {
                        file: self.path.display().to_string(),
                        source: RegistryError::Config(e),
                    },
                }
            }
            source => ScenarioError::Plant {
                file: self.path.display().to_string(),
                source,
            },
        }
    }

    /// Stage 2: builds the plant, checks wiring, stroke, controller and output directory.
    /// `controller_from_flag` says the command came from `--controller` (errors then name
    /// the flag, not the file).
    pub fn prepare(
        self,
        registry: &Registry,
        out_dir: &Path,
        controller_from_flag: bool,
    ) -> Result<Prepared, ScenarioError> {
        let plant = self.build_plant(registry)?;
        let cylinders = self.wire(plant.as_ref())?;
        faults::check_targets(&self.path, &self.faults, plant.as_ref())?;
        self.check_bus()?;
        let bus = self.wire_bus(plant.as_ref(), &cylinders)?;

        let cwd = self
            .file
            .controller
            .cwd
            .as_ref()
            .map(|c| self.dir().join(c));
        if let Some(c) = cwd.as_ref().filter(|c| !c.is_dir()) {
            return Err(self.field(
                "controller.cwd",
                format!("no such directory {}", c.display()),
            ));
        }
        let mut argv = self.file.controller.command.clone();
        match resolve_program(&argv[0], cwd.as_deref()) {
            Some(p) => argv[0] = p.display().to_string(),
            None => {
                let msg = format!(
                    "program `{}` not found (not a file, not beside hil, not on PATH) or not executable",
                    argv[0]
                );
                return Err(if controller_from_flag {
                    ScenarioError::Flag {
                        flag: "--controller",
                        message: msg,
                    }
                } else {
                    self.field("controller.command", msg)
                });
            }
        }
        check_out_dir(out_dir)?;
        Ok(Prepared {
            cylinders,
            bus,
            plant,
            controller_argv: argv,
            controller_cwd: cwd,
            out_dir: out_dir.to_path_buf(),
            scenario: self,
        })
    }

    fn check_bus(&self) -> Result<(), ScenarioError> {
        let bus = &self.file.bus;
        if bus == "virtual:" {
            return Ok(());
        }
        bench_can::BusSpec::parse(bus).map(|_| ()).map_err(|e| {
            self.field(
                "bus",
                format!(
                    "{e}; use `virtual:` (a fresh private bus), `virtual:NAME` or \
                     `socketcan:IFACE`"
                ),
            )
        })
    }

    /// The binding file: the scenario's `binding`, or the shipped bench protocol.
    pub fn binding_path(&self) -> PathBuf {
        match &self.file.binding {
            Some(b) => self.dir().join(b),
            None => default_binding(),
        }
    }

    /// Loads the binding and wires it to this run.
    fn wire_bus(
        &self,
        plant: &dyn Plant,
        cylinders: &[CylinderWiring],
    ) -> Result<wiring::BusWiring, ScenarioError> {
        let path = self.binding_path();
        if self.file.binding.is_some() && !path.is_file() {
            return Err(self.field(
                "binding",
                format!("no such binding file {}", path.display()),
            ));
        }
        let loaded = std::sync::Arc::new(binding::load(&path)?);
        let names: Vec<String> = cylinders.iter().map(|c| c.name.clone()).collect();
        let facts = wiring::RunFacts {
            plant,
            plant_name: &self.file.plant.name,
            cylinders: &names,
            period: self.file.period,
            mode: self.file.mode,
        };
        wiring::wire(std::sync::Arc::clone(&loaded), &facts).map_err(|errors| {
            ScenarioError::Wiring {
                errors: errors
                    .iter()
                    .map(|e| {
                        format!(
                            "{}:{}: {}: {}",
                            path.display(),
                            loaded.line_of(&e.field),
                            e.field,
                            e.message
                        )
                    })
                    .collect(),
            }
        })
    }

    fn wire(&self, plant: &dyn Plant) -> Result<Vec<CylinderWiring>, ScenarioError> {
        let ports = plant.ports();
        let mut out = Vec::new();
        for (name, reference) in &self.file.reference {
            let field = format!("reference.{name}");
            let order = cylinder_order(name, ports);
            let input = |p: &str| ports.input_index(&format!("{name}.{p}"));
            let output = |p: &str| ports.output_index(&format!("{name}.{p}"));
            let (Some(valve_command), Some(position)) =
                (input("valve_command"), output("position"))
            else {
                return Err(self.field(
                    &field,
                    format!(
                        "plant `{}` has no ports {name}.valve_command and {name}.position; its ports: {}",
                        self.file.plant.name,
                        ports
                            .inputs()
                            .iter()
                            .chain(ports.outputs())
                            .map(|p| p.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            };
            // Random parts drawn from the seed, one stream per cylinder.
            let disturbance = self
                .file
                .disturbance
                .get(name)
                .cloned()
                .map(|d| d.seeded(self.file.seed, order));
            let external_force = input("external_force");
            if disturbance.is_some() && external_force.is_none() {
                return Err(self.field(
                    &format!("disturbance.{name}"),
                    format!(
                        "plant `{}` has no input {name}.external_force",
                        self.file.plant.name
                    ),
                ));
            }
            // The reference must stay inside the declared stroke for the whole run.
            if let Some((lo, hi)) = ports.outputs()[position].range {
                let period = self.file.period;
                for k in 0..=self.ticks() {
                    let t = k as f64 * period;
                    let p = reference.sample(t).position;
                    if !(lo..=hi).contains(&p) {
                        return Err(self.field(
                            &field,
                            format!(
                                "reaches {p:.4} m at t = {t:.3} s, outside {name}.position's range \
                                 [{lo}, {hi}] m (the plant's stroke)"
                            ),
                        ));
                    }
                }
            }
            out.push(CylinderWiring {
                name: name.clone(),
                order,
                reference: reference.clone(),
                disturbance,
                valve_command,
                external_force,
                position,
                velocity: output("velocity"),
                pressure_cap: output("pressure_cap"),
                pressure_rod: output("pressure_rod"),
                load_force: output("load_force"),
                spool: output("spool_position"),
            });
        }
        out.sort_by_key(|c| c.order);
        Ok(out)
    }
}

/// The bench's cylinders, in the order its protocol, `signals.csv` and the random loads'
/// streams have always had them.
const BENCH_CYLINDERS: [&str; 3] = ["bucket", "arm", "boom"];

/// The longest scenario name, bytes.
pub const MAX_NAME_BYTES: usize = 200;

/// The longest timeout a scenario may set, s (one day): a wait must be representable as
/// a `Duration` after an `Instant`, and a run that waits longer hangs in all but name.
pub const MAX_TIMEOUT_S: f64 = 86_400.0;

/// The most ticks one run may have (10^8: 55.6 h of simulated time at the bench's 2 ms).
/// A run sizes per-tick buffers by its ticks, and `hil check` walks them.
pub const MAX_TICKS: f64 = 1e8;

/// The longest command delay, ticks: each tick in flight is a buffered command.
pub const MAX_COMMAND_DELAY_TICKS: u32 = 10_000;

/// Checks a timeout field: > 0 and at most [`MAX_TIMEOUT_S`].
fn timeout(v: &mut Validator, field: &str, value: f64) {
    v.positive(field, value);
    if value.is_finite() && value > MAX_TIMEOUT_S {
        v.fail(
            field,
            format!("{value:e} s: a timeout must be at most {MAX_TIMEOUT_S} s (one day)"),
        );
    }
}

/// A cylinder's place in a run: the bench's three first, in their order, then the
/// plant's others in the order it declares their valve commands.
fn cylinder_order(name: &str, ports: &plant_models::PortSpec) -> u64 {
    if let Some(i) = BENCH_CYLINDERS.iter().position(|c| *c == name) {
        return i as u64;
    }
    let declared = ports
        .inputs()
        .iter()
        .position(|p| p.name == format!("{name}.valve_command"))
        .unwrap_or(usize::MAX / 2);
    (BENCH_CYLINDERS.len() + declared) as u64
}

/// The binding a scenario that names none uses: `$HIL_DEFAULT_BINDING` if set, else the
/// project's bench protocol, `fixtures/bindings/bench.toml` of this build's workspace.
pub fn default_binding() -> PathBuf {
    std::env::var_os("HIL_DEFAULT_BINDING")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/bindings/bench.toml")
        })
}

/// The directory of the scenario file `path` (`.` for a bare file name).
fn scenario_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Sections of the file: a serde error placed on one of these is inside it.
const SECTIONS: [&str; 7] = [
    "plant",
    "controller",
    "reference",
    "disturbance",
    "criteria",
    "faults",
    "realtime",
];

/// Serde reports a missing field at the span of the table that lacks it, which the
/// span lookup names by that table (or, for the top level, by its first key): name
/// the missing field itself, `plant.name` rather than `plant`.
fn missing_field_path(mut e: ConfigError) -> ConfigError {
    let missing = e
        .message
        .strip_prefix("missing field `")
        .and_then(|r| r.split('`').next())
        .map(str::to_string);
    if let Some(m) = missing {
        let top = e.field.split('.').next().unwrap_or("");
        e.field = if SECTIONS.contains(&top) {
            format!("{}.{m}", e.field)
        } else {
            m
        };
    }
    e
}

/// Finds a program: a name with a `/` is a path (relative to `cwd`); a bare name is looked
/// up first beside the running `hil` (so the `bench-controller` built with it is found on a
/// fresh machine, in its matching version), then on `PATH` as a shell would. Only
/// executable regular files count.
pub fn resolve_program(program: &str, cwd: Option<&Path>) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let executable = |p: &Path| {
        std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if program.contains('/') {
        let p = Path::new(program);
        let full = match cwd {
            Some(c) if p.is_relative() => c.join(p),
            _ => p.to_path_buf(),
        };
        return executable(&full).then_some(full);
    }
    let beside = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|d| d.join(program)));
    if let Some(p) = beside.filter(|p| executable(p)) {
        return Some(p);
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join(program))
        .find(|p| executable(p))
}

/// Creates the output directory and proves it writable (a probe file).
pub fn check_out_dir(dir: &Path) -> Result<(), ScenarioError> {
    let fail = |e: std::io::Error| ScenarioError::OutputDir {
        path: dir.to_path_buf(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(fail)?;
    let probe = dir.join(".hil-write-probe");
    std::fs::write(&probe, b"").map_err(fail)?;
    std::fs::remove_file(&probe).map_err(fail)?;
    Ok(())
}
