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
mod file;
mod prepare;
pub mod realtime;
pub mod signal;
pub mod wiring;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use can_matrix::binding::LoadError;
use plant_models::config::{FieldError, Validator};
use plant_models::{ConfigError, ParamDoc, RegistryError};

pub use faults::{FaultSchedule, PlantFault};
pub use file::{
    CanCriteria, ControllerSection, CylinderCriteria, Mode, PlantSection, ScenarioFile,
};
pub use prepare::{CylinderWiring, Prepared};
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
            if let Some(p) = &file.controller.preload {
                let name = &p.interface;
                if name.is_empty()
                    || name.len() > 15
                    || name.bytes().any(|b| b"/:=,".contains(&b) || b <= b' ')
                {
                    v.fail(
                        "preload.interface",
                        format!(
                            "'{name}' is no interface name: 1 to 15 bytes, without '/', ':', \
                             '=', ',' or white space"
                        ),
                    );
                }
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
        let faults = faults::parse(doc.locator(), &file.faults)?;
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
}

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
