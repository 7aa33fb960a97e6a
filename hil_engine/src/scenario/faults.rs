//! The fault schedule of a scenario: `[[faults]]`, bus faults and plant faults, each with
//! a time window on the virtual clock.
//!
//! ```toml
//! [[faults]]                 # a bus fault: exactly a bench_can::faults::FaultSpec
//! layer = "bus"
//! kind = "drop"
//! ids = "0x020"              # Valve_Cmd
//! direction = "recv"         # frames the harness receives (from the controller)
//! probability = 1.0
//! start_s = 0.2
//! end_s = 0.216
//!
//! [[faults]]                 # a plant fault: a plant_models::FaultKind on a target
//! layer = "plant"
//! target = "bucket.position" # an output port, `bucket.valve`, `bucket.cylinder`, `supply`
//! kind = "bias"
//! bias = 0.005
//! start_s = 0.3              # default 0
//! end_s = 0.5                # default: until the end of the run
//! ```
//!
//! Bus faults act on the harness's own side of the virtual bus ([`bench_can::faults::FaultyBus`]
//! around the runner's `Host`): `direction = "send"` (the default) is what the harness
//! sends to the controller (Sync, sensors, references), `recv` what it receives back
//! (Valve_Cmd, heartbeats). Their random choices are seeded with the scenario's `seed`.
//! Plant faults are switched on at the first tick at or after `start_s` and off at the
//! first tick at or after `end_s`, between plant steps.
//!
//! Checks: stage 1 ([`parse`]) — the layer, the kind, the fields each kind takes, values
//! and windows (`bench_can`'s [`FaultSpecError`] and `plant_models`' `FaultKind::validate`);
//! stage 2 ([`check_targets`]) — each plant fault's target exists on the built plant and
//! takes that kind, and two faults of one kind on one target do not overlap. Errors name
//! `FILE:LINE: faults[i].FIELD`.

use std::path::Path;

use bench_can::faults::{Fault, FaultPlan, FaultSpec, FaultSpecError};
use plant_models::{ConfigError, FaultClass, FaultKind, Plant};

/// The bus fault kinds, as written.
const BUS_KINDS: [&str; 9] = [
    "drop",
    "delay",
    "duplicate",
    "reorder",
    "corrupt",
    "freeze",
    "silence",
    "flood",
    "bus_off",
];

/// The plant fault kinds, as written.
const PLANT_KINDS: [FaultClass; 10] = [
    FaultClass::Bias,
    FaultClass::Drift,
    FaultClass::Noise,
    FaultClass::Stuck,
    FaultClass::Dropout,
    FaultClass::ValveStuck,
    FaultClass::ValveOffset,
    FaultClass::ValveGain,
    FaultClass::SupplyPressureDrop,
    FaultClass::LeakageIncrease,
];

/// One plant fault of the schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantFault {
    /// Index in `[[faults]]` (from 0).
    pub index: usize,
    /// Fault target on the plant (`bucket.position`, `bucket.valve`, `supply`, ...).
    pub target: String,
    /// The fault and its parameters.
    pub kind: FaultKind,
    /// Switched on at this virtual time, s.
    pub start_s: f64,
    /// Switched off at this virtual time, s (`None`: stays on).
    pub end_s: Option<f64>,
    /// Line of `target` in the file (for stage-2 errors).
    target_line: Option<usize>,
}

/// The checked schedule.
#[derive(Debug, Clone, Default)]
pub struct FaultSchedule {
    /// Bus faults in file order, for [`bench_can::faults::FaultyBus`] (seed: the scenario's).
    pub bus: Vec<Fault>,
    /// `[[faults]]` index of each bus fault (`bus[j]` is entry `bus_index[j]`).
    pub bus_index: Vec<usize>,
    /// Plant faults in file order.
    pub plant: Vec<PlantFault>,
}

impl FaultSchedule {
    /// Whether there is nothing to inject.
    pub fn is_empty(&self) -> bool {
        self.bus.is_empty() && self.plant.is_empty()
    }

    /// The bus faults as a plan seeded with `seed`.
    pub fn bus_plan(&self, seed: u64) -> FaultPlan {
        FaultPlan {
            seed,
            faults: self.bus.clone(),
        }
    }
}

/// Where fields of `[[faults]]` entries are in the file: the config layer's locator,
/// asked by entry index and field.
struct Locator(hil_config::Locator);

fn entry_path(i: usize, field: Option<&str>) -> String {
    match field {
        Some(f) => format!("faults[{i}].{f}"),
        None => format!("faults[{i}]"),
    }
}

impl Locator {
    /// The line of `faults[i].field` (or of the entry when the field is absent).
    fn line(&self, i: usize, field: Option<&str>) -> Option<usize> {
        self.0.line(&entry_path(i, field))
    }

    /// Deserialises what is left of entry `i` into `T`; serde's complaint is reported at
    /// the field it names.
    fn deserialize<T: serde::de::DeserializeOwned>(
        &self,
        i: usize,
        t: toml::Table,
    ) -> Result<T, ConfigError> {
        toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| {
                let m = e.message().to_string();
                self.error(i, field_in_message(&m).as_deref(), m)
            })
    }

    /// `kind` is not a fault of `layer`: the valid kinds, and a hint when it is one of
    /// the other layer's.
    fn unknown_kind(
        &self,
        i: usize,
        kind: &str,
        layer: &str,
        valid: &[&str],
        other_layer: &str,
        other_kinds: &[&str],
    ) -> ConfigError {
        let hint = if other_kinds.contains(&kind) {
            format!(" (a {other_layer} fault: layer = \"{other_layer}\")")
        } else {
            String::new()
        };
        self.error(
            i,
            Some("kind"),
            format!(
                "unknown {layer} fault kind `{kind}`{hint}; valid: {}",
                valid.join(", ")
            ),
        )
    }

    fn error(&self, i: usize, field: Option<&str>, message: impl Into<String>) -> ConfigError {
        self.0.error(entry_path(i, field), message)
    }
}

/// The field a serde message is about (`unknown field `x``, `missing field `x``).
fn field_in_message(message: &str) -> Option<String> {
    for p in ["unknown field `", "missing field `"] {
        if let Some(rest) = message.split(p).nth(1) {
            return rest.split('`').next().map(str::to_string);
        }
    }
    None
}

/// The field a bus fault spec error is about.
fn spec_error_field(e: &FaultSpecError) -> Option<&'static str> {
    match e {
        FaultSpecError::Probability(_) => Some("probability"),
        FaultSpecError::Time { field, .. } => Some(field),
        FaultSpecError::Window { .. } => Some("end_s"),
        FaultSpecError::Ids { .. } => Some("ids"),
        FaultSpecError::Missing { .. } => Some("kind"),
        FaultSpecError::NotApplicable { field, .. } => Some(field),
        FaultSpecError::Invalid { field, .. } => Some(field),
    }
}

/// Stage 1: parses and checks the `[[faults]]` entries of `file` (already read as TOML
/// tables by the scenario's deserialiser; the file's text places the errors).
pub fn parse(
    file: hil_config::Locator,
    entries: &[toml::Table],
) -> Result<FaultSchedule, ConfigError> {
    let mut out = FaultSchedule::default();
    if entries.is_empty() {
        return Ok(out);
    }
    let loc = Locator(file);
    let plant_kinds = PLANT_KINDS.map(|c| c.name());
    for (i, entry) in entries.iter().enumerate() {
        let mut t = entry.clone();
        let layer = match t.remove("layer") {
            None => {
                return Err(loc.error(
                    i,
                    None,
                    "missing field `layer`: \"bus\" (a bench_can bus fault) or \"plant\" (a plant fault)",
                ));
            }
            Some(toml::Value::String(s)) => s,
            Some(v) => {
                return Err(loc.error(
                    i,
                    Some("layer"),
                    format!("must be \"bus\" or \"plant\", got {v}"),
                ));
            }
        };
        let kind = match t.get("kind") {
            None => return Err(loc.error(i, None, "missing field `kind`")),
            Some(toml::Value::String(s)) => s.clone(),
            Some(v) => {
                return Err(loc.error(i, Some("kind"), format!("must be a string, got {v}")));
            }
        };
        match layer.as_str() {
            "bus" => {
                if !BUS_KINDS.contains(&kind.as_str()) {
                    return Err(loc.unknown_kind(
                        i,
                        &kind,
                        "bus",
                        &BUS_KINDS,
                        "plant",
                        &plant_kinds,
                    ));
                }
                let spec: FaultSpec = loc.deserialize(i, t)?;
                let fault = spec
                    .validate()
                    .map_err(|e| loc.error(i, spec_error_field(&e), e.to_string()))?;
                out.bus.push(fault);
                out.bus_index.push(i);
            }
            "plant" => {
                if !plant_kinds.contains(&kind.as_str()) {
                    return Err(loc.unknown_kind(
                        i,
                        &kind,
                        "plant",
                        &plant_kinds,
                        "bus",
                        &BUS_KINDS,
                    ));
                }
                let target = match t.remove("target") {
                    Some(toml::Value::String(s)) if !s.is_empty() => s,
                    None => {
                        return Err(loc.error(
                            i,
                            None,
                            "missing field `target` (a plant output port such as \
                             `bucket.position`, or `bucket.valve`, `bucket.cylinder`, `supply`)",
                        ));
                    }
                    Some(v) => {
                        return Err(loc.error(
                            i,
                            Some("target"),
                            format!("must be a non-empty string, got {v}"),
                        ));
                    }
                };
                let time = |t: &mut toml::Table, field: &'static str| match t.remove(field) {
                    None => Ok(None),
                    Some(toml::Value::Float(x)) => Ok(Some(x)),
                    Some(toml::Value::Integer(x)) => Ok(Some(x as f64)),
                    Some(v) => Err(loc.error(
                        i,
                        Some(field),
                        format!("must be a number of seconds, got {v}"),
                    )),
                };
                let start = time(&mut t, "start_s")?;
                let end = time(&mut t, "end_s")?;
                let start_s = start.unwrap_or(0.0);
                for (field, v) in [("start_s", Some(start_s)), ("end_s", end)] {
                    if let Some(v) = v
                        && !(v.is_finite() && v >= 0.0)
                    {
                        let e = FaultSpecError::Time { field, value: v };
                        return Err(loc.error(i, Some(field), e.to_string()));
                    }
                }
                if let Some(e) = end
                    && e <= start_s
                {
                    let err = FaultSpecError::Window { start_s, end_s: e };
                    return Err(loc.error(i, Some("end_s"), err.to_string()));
                }
                let kind: FaultKind = loc.deserialize(i, t)?;
                kind.validate().map_err(|e| {
                    let field = match &e {
                        plant_models::FaultError::InvalidValue { field, .. } => Some(*field),
                        _ => None,
                    };
                    loc.error(i, field, e.to_string())
                })?;
                out.plant.push(PlantFault {
                    index: i,
                    target_line: loc.line(i, Some("target")),
                    target,
                    kind,
                    start_s,
                    end_s: end,
                });
            }
            other => {
                return Err(loc.error(
                    i,
                    Some("layer"),
                    format!("must be \"bus\" or \"plant\", got \"{other}\""),
                ));
            }
        }
    }
    Ok(out)
}

/// Stage 2: every plant fault's target exists on `plant` and takes its kind; faults of
/// one kind on one target do not overlap in time.
pub fn check_targets(
    file: &Path,
    schedule: &FaultSchedule,
    plant: &dyn Plant,
) -> Result<(), ConfigError> {
    let targets = plant.fault_targets();
    let err = |f: &PlantFault, message: String| ConfigError {
        file: file.display().to_string(),
        line: f.target_line,
        field: format!("faults[{}].target", f.index),
        message,
    };
    for f in &schedule.plant {
        let class = f.kind.class();
        match targets.iter().find(|t| t.name == f.target) {
            None => {
                return Err(err(
                    f,
                    format!(
                        "plant `{}` has no fault target `{}`; its targets: {}",
                        plant.type_name(),
                        f.target,
                        targets
                            .iter()
                            .map(|t| t.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            Some(t) if !t.classes.contains(&class) => {
                return Err(err(
                    f,
                    format!(
                        "`{}` does not take fault `{class}`; it takes: {}",
                        f.target,
                        t.classes
                            .iter()
                            .map(|c| c.name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            Some(_) => {}
        }
    }
    for (a_i, a) in schedule.plant.iter().enumerate() {
        for b in &schedule.plant[a_i + 1..] {
            if a.target != b.target || a.kind.class() != b.kind.class() {
                continue;
            }
            let a_end = a.end_s.unwrap_or(f64::INFINITY);
            let b_end = b.end_s.unwrap_or(f64::INFINITY);
            if a.start_s < b_end && b.start_s < a_end {
                return Err(err(
                    b,
                    format!(
                        "overlaps faults[{}]: one `{}` fault on `{}` at a time",
                        a.index,
                        a.kind.class(),
                        a.target
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_text(text: &str) -> Result<FaultSchedule, ConfigError> {
        #[derive(serde::Deserialize)]
        struct F {
            faults: Vec<toml::Table>,
        }
        let f: F = toml::from_str(text).unwrap();
        parse(hil_config::Locator::new("f.toml", text), &f.faults)
    }

    #[test]
    fn both_layers_parse() {
        let s = parse_text(
            "[[faults]]\nlayer = \"bus\"\nkind = \"drop\"\nprobability = 0.5\nstart_s = 0.1\nend_s = 0.2\n\n\
             [[faults]]\nlayer = \"plant\"\ntarget = \"bucket.position\"\nkind = \"bias\"\nbias = 0.005\nstart_s = 1\n",
        )
        .unwrap();
        assert_eq!(s.bus.len(), 1);
        assert_eq!(s.bus_index, vec![0]);
        assert_eq!(s.plant[0].kind, FaultKind::Bias { bias: 0.005 });
        assert_eq!(s.plant[0].start_s, 1.0);
        assert_eq!(s.plant[0].target_line, Some(10));
    }

    #[test]
    fn errors_name_line_and_field() {
        let e = parse_text("[[faults]]\nlayer = \"bus\"\nkind = \"drop\"\nprobability = 1.5\n")
            .unwrap_err();
        assert_eq!(e.line, Some(4));
        assert_eq!(e.field, "faults[0].probability");
        let e = parse_text(
            "[[faults]]\nlayer = \"bus\"\nkind = \"drop\"\nevery = 2\n[[faults]]\nlayer = \"plant\"\n\
             target = \"supply\"\nkind = \"supply_pressure_drop\"\ndrop = 1e6\nstart_s = 0.5\nend_s = 0.2\n",
        )
        .unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (Some(11), "faults[1].end_s"));
        let e = parse_text("[[faults]]\nlayer = \"bus\"\nkind = \"jam\"\n").unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (Some(3), "faults[0].kind"));
        let e =
            parse_text("[[faults]]\nlayer = \"bus\"\nkind = \"bus_off\"\nbogus = 1\n").unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (Some(4), "faults[0].bogus"));
        let e = parse_text(
            "[[faults]]\nlayer = \"plant\"\ntarget = \"x\"\nkind = \"noise\"\nstd_dev = -1.0\n",
        )
        .unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (Some(5), "faults[0].std_dev"));
    }
}
