//! The campaign file: base scenario, fixed assignments, axes, criteria.
//!
//! Read with the machinery of scenario and plant files ([`ParamDoc`]): unknown fields are
//! errors and serde's errors carry the line. The checks that need more than types (an empty
//! axis, a distribution's bounds, duplicate labels) are done here and placed with
//! the config layer's [`Locator`], which finds the line of a path with array indices
//! (`axis[2].values[1]`).
//! Whether a path exists in the scenario is not known here: [`super::plan`] checks every
//! value against the scenario itself.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use hil_config::{Locator, ParamDoc};
use serde::{Deserialize, Serialize};

use super::CampaignError;
use super::draw::Draw;

/// One assignment onto the base scenario: a dotted path and a TOML value.
///
/// Paths are scenario fields (`duration`, `controller.response_timeout_s`,
/// `reference.bucket.to`), array elements (`faults[0].probability`), plant parameters
/// (`plant.params.cylinder.bulk_modulus`, added to `plant.overrides`), or [`APPEND_FAULT`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Assignment {
    /// The dotted path.
    pub path: String,
    /// The value.
    pub value: toml::Value,
}

/// The path of an assignment that appends its value (a table) to `[[faults]]`.
pub const APPEND_FAULT: &str = "faults[+]";
/// The prefix of plant-parameter paths.
pub const PLANT_PARAMS: &str = "plant.params.";

/// What an axis varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisKind {
    /// A scenario field or plant parameter (`path`), by list, grid or draw.
    Param,
    /// `[[faults]]` entries appended to the scenario's.
    Faults,
    /// Controller command lines.
    Controllers,
    /// The scenario seed.
    Seeds,
}

/// One value of a list axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisValue {
    /// Its label: part of the run id, the CSV cell of non-numeric axes.
    pub label: String,
    /// What the CSV and the plots show (a number for numeric values, else the label).
    pub shown: toml::Value,
    /// What it sets on the scenario.
    pub assignments: Vec<Assignment>,
    /// Where it is in the campaign file, e.g. `axis[1].values[2]`.
    pub field: String,
}

/// An axis's values.
#[derive(Debug, Clone)]
pub enum AxisValues {
    /// Explicit values (lists, grids, faults, controllers, seeds).
    List(Vec<AxisValue>),
    /// Monte Carlo: one draw per campaign draw.
    Draw(Draw),
}

/// One `[[axis]]`.
#[derive(Debug, Clone)]
pub struct Axis {
    /// Its name: a CSV column, a section of the summary.
    pub name: String,
    /// What it varies.
    pub kind: AxisKind,
    /// For [`AxisKind::Param`]: the path it sets.
    pub path: Option<String>,
    /// Its values.
    pub values: AxisValues,
    /// Draws are rounded to integers (written as TOML integers).
    pub integer: bool,
    /// `axis[i]`.
    pub field: String,
}

/// `[campaign_criteria]`: what the campaign as a whole must achieve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignCriteria {
    /// Fraction of runs that must pass, 0..=1 (default 1: every run).
    #[serde(default = "one")]
    pub min_pass_rate: f64,
    /// No run may trip the safe state.
    #[serde(default)]
    pub no_safe_state: bool,
    /// Most runs allowed to end in a controller fault.
    #[serde(default)]
    pub max_controller_faults: Option<u64>,
}

fn one() -> f64 {
    1.0
}

impl Default for CampaignCriteria {
    fn default() -> Self {
        CampaignCriteria {
            min_pass_rate: 1.0,
            no_safe_state: false,
            max_controller_faults: None,
        }
    }
}

/// A campaign file, read and checked (not yet against its scenario).
#[derive(Debug, Clone)]
pub struct Campaign {
    /// The file, as given.
    pub path: PathBuf,
    /// Campaign name (results, JUnit suite).
    pub name: String,
    /// Free text.
    pub description: Option<String>,
    /// The base scenario, resolved against the campaign file's directory.
    pub scenario: PathBuf,
    /// Seed of the draws (and of derived seeds).
    pub seed: u64,
    /// Number of Monte Carlo draws (with draw axes).
    pub draws: Option<u64>,
    /// Fixed assignments (`[set]`, then `[criteria]` as `criteria.*`), with their fields.
    pub set: Vec<(Assignment, String)>,
    /// The axes, in file order.
    pub axes: Vec<Axis>,
    /// Campaign-level criteria.
    pub criteria: CampaignCriteria,
    locator: Locator,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: String,
    #[serde(default)]
    description: Option<String>,
    scenario: PathBuf,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    draws: Option<u64>,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    criteria: toml::Table,
    #[serde(default)]
    campaign_criteria: CampaignCriteria,
    #[serde(default)]
    axis: Vec<RawAxis>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAxis {
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    path: Option<String>,
    #[serde(default)]
    values: Option<Vec<toml::Value>>,
    #[serde(default)]
    labels: Option<Vec<String>>,
    #[serde(default)]
    grid: Option<Grid>,
    #[serde(default)]
    draw: Option<Draw>,
    #[serde(default)]
    integer: bool,
    #[serde(default)]
    faults: Option<Vec<toml::Table>>,
    #[serde(default)]
    controllers: Option<Vec<RawController>>,
    #[serde(default)]
    seeds: Option<Seeds>,
}

/// `grid = { from, to, steps, scale }`: `steps` points from `from` to `to`, both included.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct Grid {
    from: f64,
    to: f64,
    steps: u64,
    #[serde(default)]
    scale: GridScale,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
enum GridScale {
    #[default]
    Linear,
    Log,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawController {
    label: String,
    command: Command,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Command {
    Line(String),
    Argv(Vec<String>),
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Seeds {
    List(Vec<u64>),
    Count { count: u64 },
}

/// Flattens `[set]`: nested tables and dotted keys become dotted paths to leaves.
fn flatten(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in table {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(&path, t, out),
            v => out.push((path, v.clone())),
        }
    }
}

/// A label for a scalar value: run ids are made of labels, so only `[A-Za-z0-9_.+=]`.
pub fn label_of(value: &toml::Value) -> String {
    let raw = match value {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(f) => format_number(*f),
        v => v.to_string(),
    };
    sanitize(&raw.replace('-', "m"))
}

/// A number as written in labels: short, exact enough (`1.5e9`, `0.25`, `12`).
pub fn format_number(x: f64) -> String {
    let plain = format!("{x}");
    let sci = format!("{x:e}");
    if sci.len() < plain.len() { sci } else { plain }
}

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "_.+=".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn valid_label(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_.+=".contains(c))
}

impl Campaign {
    /// Reads and checks a campaign file.
    pub fn load(path: &Path) -> Result<Campaign, CampaignError> {
        let doc = ParamDoc::from_file(path).map_err(|mut e| {
            e.message = e.message.replace("parameter file", "campaign file");
            e
        })?;
        let raw: RawCampaign = doc.deserialize()?;
        let loc = doc.locator();
        if !valid_label(&raw.name) || raw.name.contains('=') {
            return Err(loc
                .error(
                    "name",
                    "must be a non-empty name of letters, digits, `_`, `.`, `+`",
                )
                .into());
        }
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let scenario = dir.join(&raw.scenario);
        if !scenario.is_file() {
            return Err(loc
                .error(
                    "scenario",
                    format!("no such scenario file {}", scenario.display()),
                )
                .into());
        }
        let c = &raw.campaign_criteria;
        if !(0.0..=1.0).contains(&c.min_pass_rate) {
            return Err(loc
                .error(
                    "campaign_criteria.min_pass_rate",
                    format!(
                        "must be a fraction within [0, 1] (0.95 = 95 %), got {}",
                        c.min_pass_rate
                    ),
                )
                .into());
        }

        let mut set = Vec::new();
        let mut flat = Vec::new();
        flatten("", &raw.set, &mut flat);
        for (p, v) in flat {
            if p == "name" {
                return Err(loc
                    .error("set.name", "the scenario's name cannot be set")
                    .into());
            }
            set.push((
                Assignment {
                    path: p.clone(),
                    value: v,
                },
                format!("set.{p}"),
            ));
        }
        let mut flat = Vec::new();
        flatten("criteria", &raw.criteria, &mut flat);
        for (p, v) in flat {
            set.push((
                Assignment {
                    path: p.clone(),
                    value: v,
                },
                p,
            ));
        }

        let mut axes = Vec::new();
        let mut names = BTreeSet::new();
        for (i, a) in raw.axis.into_iter().enumerate() {
            let axis = parse_axis(&loc, i, a, raw.seed)?;
            if !names.insert(axis.name.clone()) {
                return Err(loc
                    .error(
                        format!("axis[{i}].name"),
                        format!("axis `{}` is defined twice", axis.name),
                    )
                    .into());
            }
            axes.push(axis);
        }
        let has_draws = axes.iter().any(|a| matches!(a.values, AxisValues::Draw(_)));
        match (has_draws, raw.draws) {
            (true, None) => {
                return Err(loc
                    .error(
                        "draws",
                        "missing: an axis draws values (`draw = {...}`), so the campaign needs \
                     `draws = N`, the number of Monte Carlo draws",
                    )
                    .into());
            }
            (true, Some(0)) => return Err(loc.error("draws", "must be >= 1").into()),
            (false, Some(_)) => {
                return Err(loc
                    .error(
                        "draws",
                        "no axis draws values: `draws` needs an axis with `draw = {...}`",
                    )
                    .into());
            }
            _ => {}
        }
        Ok(Campaign {
            path: path.to_path_buf(),
            name: raw.name,
            description: raw.description,
            scenario,
            seed: raw.seed,
            draws: raw.draws,
            set,
            axes,
            criteria: raw.campaign_criteria,
            locator: loc,
        })
    }

    /// An error at `field` of the campaign file.
    pub fn error(&self, field: &str, message: impl Into<String>) -> CampaignError {
        self.locator.error(field, message).into()
    }
}

fn parse_axis(loc: &Locator, i: usize, a: RawAxis, seed: u64) -> Result<Axis, CampaignError> {
    let f = format!("axis[{i}]");
    let given: Vec<&str> = [
        ("values", a.values.is_some()),
        ("grid", a.grid.is_some()),
        ("draw", a.draw.is_some()),
        ("faults", a.faults.is_some()),
        ("controllers", a.controllers.is_some()),
        ("seeds", a.seeds.is_some()),
    ]
    .into_iter()
    .filter_map(|(n, g)| g.then_some(n))
    .collect();
    if given.len() != 1 {
        return Err(loc
            .error(
                &f,
                format!(
                    "an axis has exactly one of `values`, `grid`, `draw` (with `path`), `faults`, \
                 `controllers`, `seeds`; this one has {}",
                    if given.is_empty() {
                        "none".to_string()
                    } else {
                        given.join(", ")
                    }
                ),
            )
            .into());
    }
    let what = given[0];
    let param = matches!(what, "values" | "grid" | "draw");
    match (&a.path, param) {
        (None, true) => {
            return Err(loc
                .error(
                    &f,
                    format!(
                        "missing field `path`: the scenario field or plant parameter `{what}` sets"
                    ),
                )
                .into());
        }
        (Some(_), false) => {
            return Err(loc
                .error(
                    format!("{f}.path"),
                    format!("`{what}` axes set their own fields: no `path`"),
                )
                .into());
        }
        _ => {}
    }
    if let Some(p) = &a.path
        && (p.trim().is_empty() || p.contains(' ') || p == "name" || p.starts_with("faults[+]"))
    {
        return Err(loc.error(
            format!("{f}.path"),
            format!("`{p}` is not a settable dotted path (e.g. `duration`, `plant.params.cylinder.bulk_modulus`)"),
        ).into());
    }
    if a.labels.is_some() && what != "values" {
        return Err(loc
            .error(
                format!("{f}.labels"),
                "`labels` name the entries of `values`",
            )
            .into());
    }
    if a.integer && !matches!(what, "grid" | "draw") {
        return Err(loc
            .error(
                format!("{f}.integer"),
                "`integer` rounds `grid` and `draw` values",
            )
            .into());
    }
    let kind = match what {
        "faults" => AxisKind::Faults,
        "controllers" => AxisKind::Controllers,
        "seeds" => AxisKind::Seeds,
        _ => AxisKind::Param,
    };
    let name = a.name.clone().unwrap_or_else(|| match kind {
        AxisKind::Param => a.path.clone().unwrap_or_default(),
        AxisKind::Faults => "fault".into(),
        AxisKind::Controllers => "controller".into(),
        AxisKind::Seeds => "seed".into(),
    });
    if !valid_label(&name) || name.contains('=') {
        return Err(loc
            .error(
                format!("{f}.name"),
                format!("`{name}`: names are letters, digits, `_`, `.`, `+`"),
            )
            .into());
    }
    let path = a.path.clone();
    let assign = |value: toml::Value| {
        vec![Assignment {
            path: path.clone().unwrap_or_default(),
            value,
        }]
    };
    let numeric = |v: &toml::Value| matches!(v, toml::Value::Float(_) | toml::Value::Integer(_));
    let values: AxisValues = match what {
        "values" => {
            let vals = a.values.unwrap_or_default();
            if let Some(l) = &a.labels
                && l.len() != vals.len()
            {
                return Err(loc
                    .error(
                        format!("{f}.labels"),
                        format!("{} labels for {} values", l.len(), vals.len()),
                    )
                    .into());
            }
            let mut out = Vec::new();
            for (j, v) in vals.into_iter().enumerate() {
                let label = match &a.labels {
                    Some(l) => l[j].clone(),
                    None if numeric(&v) || matches!(v, toml::Value::Boolean(_)) => {
                        format!("{name}={}", label_of(&v))
                    }
                    None if matches!(v, toml::Value::String(_)) => label_of(&v),
                    None => {
                        return Err(loc
                            .error(
                                format!("{f}.values[{j}]"),
                                "arrays and tables need `labels = [...]` (one label per value)",
                            )
                            .into());
                    }
                };
                let shown = if numeric(&v) {
                    v.clone()
                } else {
                    toml::Value::String(label.clone())
                };
                out.push(AxisValue {
                    label,
                    shown,
                    assignments: assign(v),
                    field: format!("{f}.values[{j}]"),
                });
            }
            AxisValues::List(out)
        }
        "grid" => {
            let g = a.grid.clone().unwrap_or(Grid {
                from: 0.0,
                to: 0.0,
                steps: 0,
                scale: GridScale::Linear,
            });
            let gf = format!("{f}.grid");
            if !(g.from.is_finite() && g.to.is_finite()) {
                return Err(loc
                    .error(&gf, "`from` and `to` must be finite numbers")
                    .into());
            }
            if g.steps == 0 {
                return Err(loc.error(format!("{gf}.steps"), "must be >= 1").into());
            }
            if g.scale == GridScale::Log && (g.from <= 0.0 || g.to <= 0.0) {
                return Err(loc
                    .error(
                        format!("{gf}.scale"),
                        format!("`log` needs from and to > 0, got {} and {}", g.from, g.to),
                    )
                    .into());
            }
            let mut out = Vec::new();
            for k in 0..g.steps {
                let t = if g.steps == 1 {
                    0.0
                } else {
                    k as f64 / (g.steps - 1) as f64
                };
                let x = match g.scale {
                    GridScale::Linear => g.from + (g.to - g.from) * t,
                    GridScale::Log => (g.from.ln() + (g.to.ln() - g.from.ln()) * t).exp(),
                };
                let v = number_value(x, a.integer);
                out.push(AxisValue {
                    label: format!("{name}={}", label_of(&v)),
                    shown: v.clone(),
                    assignments: assign(v),
                    field: gf.clone(),
                });
            }
            AxisValues::List(out)
        }
        "draw" => {
            let d = a.draw.clone().expect("checked above");
            d.check()
                .map_err(|(field, m)| loc.error(format!("{f}.draw.{field}"), m))?;
            AxisValues::Draw(d)
        }
        "faults" => {
            let mut out = Vec::new();
            for (j, mut t) in a.faults.unwrap_or_default().into_iter().enumerate() {
                let vf = format!("{f}.faults[{j}]");
                let label = match t.remove("label") {
                    Some(toml::Value::String(s)) => s,
                    Some(v) => {
                        return Err(loc
                            .error(format!("{vf}.label"), format!("must be a string, got {v}"))
                            .into());
                    }
                    None => match t.get("kind") {
                        Some(toml::Value::String(k)) => k.clone(),
                        _ if t.is_empty() => "none".into(),
                        _ => {
                            return Err(loc.error(&vf, "needs a `label` (or a `kind`)").into());
                        }
                    },
                };
                // An entry with nothing but its label is the fault-free baseline.
                let assignments = if t.is_empty() {
                    Vec::new()
                } else {
                    vec![Assignment {
                        path: APPEND_FAULT.into(),
                        value: toml::Value::Table(t),
                    }]
                };
                out.push(AxisValue {
                    shown: toml::Value::String(label.clone()),
                    label,
                    assignments,
                    field: vf,
                });
            }
            AxisValues::List(out)
        }
        "controllers" => {
            let mut out = Vec::new();
            for (j, c) in a.controllers.unwrap_or_default().into_iter().enumerate() {
                let vf = format!("{f}.controllers[{j}]");
                let argv: Vec<String> = match c.command {
                    Command::Line(s) => s.split_whitespace().map(str::to_string).collect(),
                    Command::Argv(v) => v,
                };
                if argv.is_empty() || argv[0].is_empty() {
                    return Err(loc
                        .error(format!("{vf}.command"), "must name a program")
                        .into());
                }
                out.push(AxisValue {
                    shown: toml::Value::String(c.label.clone()),
                    label: c.label,
                    assignments: vec![Assignment {
                        path: "controller.command".into(),
                        value: toml::Value::Array(
                            argv.into_iter().map(toml::Value::String).collect(),
                        ),
                    }],
                    field: vf,
                });
            }
            AxisValues::List(out)
        }
        _ => {
            let seeds = match a.seeds.expect("checked above") {
                Seeds::List(l) => l,
                Seeds::Count { count } => super::draw::derived_seeds(seed, &name, count),
            };
            let mut out = Vec::new();
            for (j, s) in seeds.into_iter().enumerate() {
                if s > i64::MAX as u64 {
                    return Err(loc
                        .error(format!("{f}.seeds[{j}]"), "must fit a TOML integer")
                        .into());
                }
                out.push(AxisValue {
                    label: format!("{name}={s}"),
                    shown: toml::Value::Integer(s as i64),
                    assignments: vec![Assignment {
                        path: "seed".into(),
                        value: toml::Value::Integer(s as i64),
                    }],
                    field: format!("{f}.seeds[{j}]"),
                });
            }
            AxisValues::List(out)
        }
    };
    if let AxisValues::List(l) = &values {
        if l.is_empty() {
            return Err(loc
                .error(
                    format!("{f}.{what}"),
                    format!("axis `{name}` is empty: it needs at least one value"),
                )
                .into());
        }
        let mut seen = BTreeSet::new();
        for v in l {
            if !valid_label(&v.label) {
                return Err(loc.error(
                    &v.field,
                    format!(
                        "label `{}`: labels are letters, digits, `_`, `.`, `+`, `=` (they make the run ids)",
                        v.label
                    ),
                ).into());
            }
            if !seen.insert(v.label.clone()) {
                return Err(loc
                    .error(
                        &v.field,
                        format!("label `{}` appears twice in axis `{name}`", v.label),
                    )
                    .into());
            }
        }
    }
    Ok(Axis {
        name,
        kind,
        path: a.path,
        values,
        integer: a.integer,
        field: f,
    })
}

/// A number as a TOML value: an integer when asked for (rounded), else a float.
pub fn number_value(x: f64, integer: bool) -> toml::Value {
    if integer {
        toml::Value::Integer(x.round() as i64)
    } else {
        toml::Value::Float(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locator_follows_indices() {
        let text = "name = \"x\"\n[[axis]]\npath = \"a\"\nvalues = [1]\n[[axis]]\npath = \"b\"\nvalues = [\n  1,\n  2,\n]\n";
        let l = Locator::new("c.toml", text);
        assert_eq!(l.line("axis[1].values[1]"), Some(9));
        assert_eq!(l.line("axis[1].path"), Some(6));
        assert_eq!(l.line("axis[0].nothing"), Some(2));
        assert_eq!(l.line("nothing"), None);
    }

    #[test]
    fn labels_are_safe_for_paths() {
        assert_eq!(label_of(&toml::Value::Float(-1.5)), "m1.5");
        assert_eq!(label_of(&toml::Value::Float(1.5e9)), "1.5e9");
        assert_eq!(label_of(&toml::Value::String("a b/c".into())), "a_b_c");
    }
}
