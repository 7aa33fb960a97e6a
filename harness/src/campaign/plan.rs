//! Expanding a campaign into runs, checking each as a scenario, and sharding.
//!
//! Runs are the cartesian product of the list axes (the first axis outermost), crossed with
//! the draws (innermost). A run's id is its labels joined with `-` (`pid-drop_cmd-d007`):
//! readable in a directory listing, and stable, because labels cannot contain `-`. A run's
//! assignments become `path = value` overrides of the base scenario
//! ([`overrides`]), which [`Scenario::load_with`] merges into the scenario's TOML before
//! checking it; the plan keeps those strings, so a run directory can be rebuilt (and a
//! resumed run compared) without the campaign file.
//!
//! The plan is written as `plan.json` into every output directory; its fingerprint (a hash
//! of the base scenario's text and every run's id and overrides) is what a resume and a
//! merge compare, so that runs of different campaigns are never mixed.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use plant_models::Registry;
use serde::{Deserialize, Serialize};

use super::spec::{
    APPEND_FAULT, Assignment, AxisKind, AxisValues, Campaign, CampaignCriteria, PLANT_PARAMS,
    label_of, number_value,
};
use super::{CampaignError, stable_hash};
use hil_engine::scenario::{Scenario, ScenarioError};

/// Version of `plan.json` and `campaign.json`.
pub const SCHEMA_VERSION: &str = "1.0";
/// The plan's file name in an output directory.
pub const PLAN_FILE: &str = "plan.json";

/// One axis as the results need it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisInfo {
    /// Name (CSV column).
    pub name: String,
    /// What it varies.
    pub kind: AxisKind,
    /// The path of a parameter axis.
    pub path: Option<String>,
    /// Whether its values are numbers (plots).
    pub numeric: bool,
    /// Whether it is a Monte Carlo axis.
    pub draw: bool,
    /// The labels of a list axis, in file order (empty for draws).
    pub labels: Vec<String>,
}

/// One run of the campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedRun {
    /// Stable id: the run directory's name.
    pub id: String,
    /// Per axis (plan order): the value shown in results (a number, or the label).
    pub values: Vec<serde_json::Value>,
    /// Per axis: the label (draw axes: the draw's label, `d007`).
    pub labels: Vec<String>,
    /// The scenario overrides (`path = value`) that make this run.
    pub overrides: Vec<String>,
    /// The draw index, for campaigns with draws.
    pub draw: Option<u64>,
    /// Campaign-file fields of the values, for error messages (not saved).
    #[serde(skip)]
    pub fields: Vec<String>,
}

/// The expanded campaign (`plan.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// [`SCHEMA_VERSION`].
    pub schema_version: String,
    /// Campaign name.
    pub campaign: String,
    /// The campaign file, as given.
    pub campaign_file: String,
    /// The base scenario's path.
    pub scenario_file: String,
    /// Free text.
    pub description: Option<String>,
    /// The campaign seed.
    pub seed: u64,
    /// Monte Carlo draws.
    pub draws: Option<u64>,
    /// Hash of the base scenario and every run (16 hex digits).
    pub fingerprint: String,
    /// Campaign-level criteria.
    pub criteria: CampaignCriteria,
    /// The axes.
    pub axes: Vec<AxisInfo>,
    /// Every run, sorted by id.
    pub runs: Vec<PlannedRun>,
}

/// `--shard I/N`: run `I` of `N` (0-based), by a stable hash of the run id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, `0 <= index < count`.
    pub index: u64,
    /// Number of shards.
    pub count: u64,
}

/// Environment variables a shard index is taken from, in order, with `--shard env`.
pub const SHARD_INDEX_VARS: [&str; 3] = [
    "HIL_SHARD_INDEX",
    "JOB_COMPLETION_INDEX",
    "SLURM_ARRAY_TASK_ID",
];
/// Environment variables the number of shards is taken from, in order.
pub const SHARD_COUNT_VARS: [&str; 2] = ["HIL_SHARD_COUNT", "SLURM_ARRAY_TASK_COUNT"];

impl Shard {
    /// Parses `I/N`; either side may be `env` (then read through `var` from
    /// [`SHARD_INDEX_VARS`] / [`SHARD_COUNT_VARS`]), and `env` alone is `env/env`. A Slurm
    /// index is made 0-based with `SLURM_ARRAY_TASK_MIN`.
    pub fn parse(text: &str, var: impl Fn(&str) -> Option<String>) -> Result<Shard, String> {
        let (i, n) = match text.split_once('/') {
            Some(p) => p,
            None if text == "env" => ("env", "env"),
            None => {
                return Err(format!(
                    "`{text}`: expected I/N (0 <= I < N), e.g. 0/3, or `env`"
                ));
            }
        };
        let from_env = |vars: &[&str]| -> Result<u64, String> {
            for v in vars {
                if let Some(s) = var(v) {
                    let x: u64 = s
                        .trim()
                        .parse()
                        .map_err(|_| format!("{v}={s}: not a non-negative integer"))?;
                    if *v == "SLURM_ARRAY_TASK_ID"
                        && let Some(min) =
                            var("SLURM_ARRAY_TASK_MIN").and_then(|m| m.trim().parse::<u64>().ok())
                    {
                        return Ok(x.saturating_sub(min));
                    }
                    return Ok(x);
                }
            }
            Err(format!("none of {} is set", vars.join(", ")))
        };
        let index = if i == "env" {
            from_env(&SHARD_INDEX_VARS)?
        } else {
            i.parse()
                .map_err(|_| format!("`{text}`: shard index `{i}` is not a number"))?
        };
        let count = if n == "env" {
            from_env(&SHARD_COUNT_VARS)?
        } else {
            n.parse()
                .map_err(|_| format!("`{text}`: shard count `{n}` is not a number"))?
        };
        if count == 0 {
            return Err(format!(
                "`{index}/{count}`: the number of shards must be >= 1"
            ));
        }
        if index >= count {
            return Err(format!(
                "`{index}/{count}`: shard index out of range: shards are numbered 0 to {} (0-based, as JOB_COMPLETION_INDEX)",
                count - 1
            ));
        }
        Ok(Shard { index, count })
    }

    /// Whether run `id` belongs to this shard.
    pub fn contains(&self, id: &str) -> bool {
        stable_hash(id.as_bytes()) % self.count == self.index
    }
}

/// A TOML value written inline, as the right-hand side of an override.
pub fn inline(v: &toml::Value) -> String {
    match v {
        toml::Value::Array(a) => {
            format!("[{}]", a.iter().map(inline).collect::<Vec<_>>().join(", "))
        }
        toml::Value::Table(t) => {
            let items: Vec<String> = t
                .iter()
                .map(|(k, v)| format!("{} = {}", key(k), inline(v)))
                .collect();
            format!("{{ {} }}", items.join(", "))
        }
        toml::Value::Float(f) if f.is_finite() && f.fract() == 0.0 && f.abs() < 1e15 => {
            format!("{f:.1}")
        }
        v => v.to_string(),
    }
}

fn key(k: &str) -> String {
    if !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        k.to_string()
    } else {
        toml::Value::String(k.to_string()).to_string()
    }
}

/// Sets `path` (with `[i]` indices) inside `table`; the arrays must already exist.
fn set_indexed(table: &mut toml::Table, path: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<(String, Vec<usize>)> = Vec::new();
    for part in path.split('.') {
        let (k, rest) = part.split_at(part.find('[').unwrap_or(part.len()));
        let mut idx = Vec::new();
        for i in rest.split('[').skip(1) {
            let i = i
                .strip_suffix(']')
                .ok_or(format!("`{path}`: malformed index"))?;
            idx.push(
                i.parse()
                    .map_err(|_| format!("`{path}`: index `{i}` is not a number"))?,
            );
        }
        parts.push((k.to_string(), idx));
    }
    let mut value = Some(value);
    // Work on a copy, so that a failure leaves `table` as it was.
    let mut root = toml::Value::Table(table.clone());
    {
        let mut cur = &mut root;
        let n = parts.len();
        for (pi, (k, idx)) in parts.iter().enumerate() {
            let last = pi + 1 == n;
            let t = cur
                .as_table_mut()
                .ok_or_else(|| format!("`{path}`: `{k}` is not inside a table"))?;
            if last && idx.is_empty() {
                t.insert(
                    k.clone(),
                    value.take().unwrap_or(toml::Value::Boolean(false)),
                );
                break;
            }
            cur = t
                .get_mut(k)
                .ok_or_else(|| format!("`{path}`: the scenario has no `{k}`"))?;
            for &i in idx {
                let a = cur
                    .as_array_mut()
                    .ok_or_else(|| format!("`{path}`: `{k}` is not an array"))?;
                let len = a.len();
                cur = a
                    .get_mut(i)
                    .ok_or_else(|| format!("`{path}`: `{k}` has {len} entries (indices from 0)"))?;
            }
            if last {
                *cur = value.take().unwrap_or(toml::Value::Boolean(false));
            }
        }
    }
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    Ok(())
}

/// The overrides of [`Scenario::load_with`] that make `assignments` on a scenario whose
/// TOML is `base`: plain paths as they are; appended faults and indexed paths as the whole
/// array they change; plant parameters appended to `plant.overrides`.
pub fn overrides(base: &toml::Table, assignments: &[Assignment]) -> Result<Vec<String>, String> {
    let mut work = base.clone();
    let mut out = Vec::new();
    let mut arrays = BTreeSet::new();
    let mut plant = Vec::new();
    for a in assignments {
        if let Some(p) = a.path.strip_prefix(PLANT_PARAMS) {
            plant.push(toml::Value::String(format!("{p} = {}", inline(&a.value))));
        } else if a.path == APPEND_FAULT {
            let faults = work
                .entry("faults")
                .or_insert_with(|| toml::Value::Array(Vec::new()));
            match faults.as_array_mut() {
                Some(f) => f.push(a.value.clone()),
                None => return Err("the scenario's `faults` is not an array".into()),
            }
            arrays.insert("faults".to_string());
        } else if let Some(i) = a.path.find('[') {
            set_indexed(&mut work, &a.path, a.value.clone())?;
            arrays.insert(a.path[..i].to_string());
        } else {
            out.push(format!("{} = {}", a.path, inline(&a.value)));
        }
    }
    for p in arrays {
        let mut v: Option<&toml::Value> = None;
        for (i, k) in p.split('.').enumerate() {
            v = if i == 0 {
                work.get(k)
            } else {
                v.and_then(|v| v.get(k))
            };
        }
        if let Some(v) = v {
            out.push(format!("{p} = {}", inline(v)));
        }
    }
    if !plant.is_empty() {
        let mut all: Vec<toml::Value> = work
            .get("plant")
            .and_then(|p| p.get("overrides"))
            .and_then(|o| o.as_array())
            .cloned()
            .unwrap_or_default();
        all.extend(plant);
        out.push(format!(
            "plant.overrides = {}",
            inline(&toml::Value::Array(all))
        ));
    }
    Ok(out)
}

/// Why a set of assignments does not make a valid scenario.
enum Invalid {
    Apply(String),
    Bus(String),
    Scenario(ScenarioError),
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Invalid::Apply(m) | Invalid::Bus(m) => f.write_str(m),
            Invalid::Scenario(e) => write!(f, "{e}"),
        }
    }
}

struct Checker<'a> {
    scenario: &'a Path,
    base: toml::Table,
    registry: Registry,
    probe: PathBuf,
}

impl Checker<'_> {
    /// Both stages of the scenario checks on the base with `assignments`.
    fn check(&self, assignments: &[Assignment]) -> Result<Vec<String>, Invalid> {
        let ov = overrides(&self.base, assignments).map_err(Invalid::Apply)?;
        let s = Scenario::load_with(self.scenario, &ov).map_err(Invalid::Scenario)?;
        if s.file.bus != "virtual:" {
            // Runs go in parallel and each must own its bus.
            return Err(Invalid::Bus(format!(
                "bus `{}`: campaign runs each need a private bus: use bus = \"virtual:\"",
                s.file.bus
            )));
        }
        s.prepare(&self.registry, &self.probe, false)
            .map_err(Invalid::Scenario)?;
        Ok(ov)
    }
}

impl Drop for Checker<'_> {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.probe);
    }
}

impl Plan {
    /// Expands `c` into its runs and checks every one of them as a scenario (both stages;
    /// nothing is spawned). Errors name the campaign field whose value made it invalid.
    pub fn expand(c: &Campaign) -> Result<Plan, CampaignError> {
        let scenario_text =
            std::fs::read_to_string(&c.scenario).map_err(CampaignError::io(&c.scenario))?;
        let scenario_name = c.scenario.display().to_string();
        // A scenario that does not parse is reported by its own load below, with its line.
        let base: toml::Table = scenario_text.parse().unwrap_or_default();
        let checker = Checker {
            scenario: &c.scenario,
            base,
            registry: Registry::with_builtins(),
            probe: std::env::temp_dir().join(format!(
                "hil-campaign-check-{}-{:x}",
                std::process::id(),
                stable_hash(c.path.display().to_string().as_bytes())
            )),
        };
        let set: Vec<Assignment> = c.set.iter().map(|(a, _)| a.clone()).collect();
        let draws = c.draws.unwrap_or(0);
        let width = draws.saturating_sub(1).max(1).to_string().len().max(3);
        // Every axis's values as assignments; draws sampled here, one stream per axis.
        let mut drawn: Vec<Option<Vec<toml::Value>>> = Vec::new();
        let mut choices: Vec<Vec<(Vec<Assignment>, String)>> = Vec::new();
        for axis in &c.axes {
            match &axis.values {
                AxisValues::List(values) => {
                    choices.push(
                        values
                            .iter()
                            .map(|v| (v.assignments.clone(), v.field.clone()))
                            .collect(),
                    );
                    drawn.push(None);
                }
                AxisValues::Draw(d) => {
                    let mut rng = super::draw::stream(c.seed, &axis.name);
                    let path = axis.path.clone().unwrap_or_default();
                    let vals: Vec<toml::Value> = d
                        .sample(&mut rng, draws)
                        .into_iter()
                        .map(|x| number_value(x, axis.integer))
                        .collect();
                    choices.push(
                        vals.iter()
                            .enumerate()
                            .map(|(k, v)| {
                                let a = Assignment {
                                    path: path.clone(),
                                    value: v.clone(),
                                };
                                (vec![a], format!("{}.draw[{k}]", axis.field))
                            })
                            .collect(),
                    );
                    drawn.push(Some(vals));
                }
            }
        }
        // The reference run: every axis at its first value. Then each value of each axis
        // is checked on it, one axis varied at a time, so that a failure is that value's.
        let with = |replace: Option<(usize, usize)>| -> Vec<Assignment> {
            let mut a = set.clone();
            for (i, ch) in choices.iter().enumerate() {
                let j = match replace {
                    Some((ri, rj)) if ri == i => rj,
                    _ => 0,
                };
                a.extend(ch[j].0.iter().cloned());
            }
            a
        };
        if let Err(e) = checker.check(&with(None)) {
            return Err(reference_blame(
                c,
                &checker,
                &set,
                &choices,
                &scenario_name,
                e,
            ));
        }
        for (i, axis) in c.axes.iter().enumerate() {
            for (j, (assign, field)) in choices[i].iter().enumerate().skip(1) {
                if let Err(e) = checker.check(&with(Some((i, j)))) {
                    let (f, msg) = axis_blame(axis, field, &scenario_name, assign, &e);
                    if f.contains(".draw[") {
                        let v = label_of(&assign[0].value);
                        return Err(c.error(
                            &format!("{}.draw", axis.field),
                            format!("draw {j} = {v}: {msg}"),
                        ));
                    }
                    return Err(c.error(&f, msg));
                }
            }
        }

        // The product of the list axes, crossed with the draws.
        let mut combos: Vec<Vec<usize>> = vec![Vec::new()];
        for axis in &c.axes {
            if let AxisValues::List(values) = &axis.values {
                combos = combos
                    .into_iter()
                    .flat_map(|p| {
                        (0..values.len()).map(move |i| {
                            let mut q = p.clone();
                            q.push(i);
                            q
                        })
                    })
                    .collect();
            }
        }
        let draw_ids: Vec<Option<u64>> = if draws > 0 {
            (0..draws).map(Some).collect()
        } else {
            vec![None]
        };
        let mut runs = Vec::new();
        for combo in &combos {
            for &k in &draw_ids {
                let mut assignments = set.clone();
                let mut values = Vec::new();
                let mut labels = Vec::new();
                let mut fields = Vec::new();
                let mut id_parts = Vec::new();
                let mut li = 0;
                for (ai, axis) in c.axes.iter().enumerate() {
                    match (&axis.values, &drawn[ai], k) {
                        (AxisValues::List(vs), _, _) => {
                            let v = &vs[combo[li]];
                            li += 1;
                            assignments.extend(v.assignments.iter().cloned());
                            values.push(serde_json::to_value(&v.shown).unwrap_or_default());
                            labels.push(v.label.clone());
                            fields.push(v.field.clone());
                            id_parts.push(v.label.clone());
                        }
                        (AxisValues::Draw(_), Some(vals), Some(k)) => {
                            let v = &vals[k as usize];
                            assignments.push(Assignment {
                                path: axis.path.clone().unwrap_or_default(),
                                value: v.clone(),
                            });
                            values.push(serde_json::to_value(v).unwrap_or_default());
                            labels.push(format!("d{k:0width$}"));
                            fields.push(format!("{}.draw", axis.field));
                        }
                        _ => {}
                    }
                }
                if let Some(k) = k {
                    id_parts.push(format!("d{k:0width$}"));
                }
                let id = if id_parts.is_empty() {
                    "base".to_string()
                } else {
                    id_parts.join("-")
                };
                let ov = match checker.check(&assignments) {
                    Ok(ov) => ov,
                    Err(e) => {
                        return Err(c.error(
                            fields.last().map_or("axis", String::as_str),
                            format!(
                                "run `{id}` (the combination of {}) makes an invalid scenario: {e}",
                                fields.join(", ")
                            ),
                        ));
                    }
                };
                runs.push(PlannedRun {
                    id,
                    values,
                    labels,
                    overrides: ov,
                    draw: k,
                    fields,
                });
            }
        }
        runs.sort_by(|a, b| a.id.cmp(&b.id));
        let mut fp = scenario_text.clone();
        for r in &runs {
            fp.push('\n');
            fp.push_str(&r.id);
            for o in &r.overrides {
                fp.push('\n');
                fp.push_str(o);
            }
        }
        let axes = c
            .axes
            .iter()
            .map(|a| {
                let (labels, numeric, draw) = match &a.values {
                    AxisValues::List(v) => (
                        v.iter().map(|x| x.label.clone()).collect(),
                        v.iter().all(|x| {
                            matches!(x.shown, toml::Value::Float(_) | toml::Value::Integer(_))
                        }) && a.kind == AxisKind::Param,
                        false,
                    ),
                    AxisValues::Draw(_) => (Vec::new(), true, true),
                };
                AxisInfo {
                    name: a.name.clone(),
                    kind: a.kind,
                    path: a.path.clone(),
                    numeric,
                    draw,
                    labels,
                }
            })
            .collect();
        Ok(Plan {
            schema_version: SCHEMA_VERSION.into(),
            campaign: c.name.clone(),
            campaign_file: c.path.display().to_string(),
            scenario_file: scenario_name,
            description: c.description.clone(),
            seed: c.seed,
            draws: c.draws,
            fingerprint: format!("{:016x}", stable_hash(fp.as_bytes())),
            criteria: c.criteria.clone(),
            axes,
            runs,
        })
    }

    /// The runs of `shard` (all without one).
    pub fn runs_of(&self, shard: Option<Shard>) -> Vec<&PlannedRun> {
        self.runs
            .iter()
            .filter(|r| shard.is_none_or(|s| s.contains(&r.id)))
            .collect()
    }

    /// Reads `DIR/plan.json`.
    pub fn read(dir: &Path) -> Result<Option<Plan>, CampaignError> {
        let path = dir.join(PLAN_FILE);
        if !path.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(CampaignError::io(&path))?;
        serde_json::from_str(&text).map(Some).map_err(|e| {
            CampaignError::Input(format!("{}: not a campaign plan: {e}", path.display()))
        })
    }

    /// Writes `DIR/plan.json`, refusing a directory that holds another campaign's plan.
    pub fn write(&self, dir: &Path) -> Result<(), CampaignError> {
        if let Some(old) = Self::read(dir)? {
            if old.fingerprint != self.fingerprint {
                return Err(CampaignError::Input(format!(
                    "{}: holds the runs of another campaign (`{}`, fingerprint {}; this one is `{}`, {}): \
                     use another --out, or delete it",
                    dir.display(),
                    old.campaign,
                    old.fingerprint,
                    self.campaign,
                    self.fingerprint
                )));
            }
            return Ok(());
        }
        std::fs::create_dir_all(dir).map_err(CampaignError::io(dir))?;
        let path = dir.join(PLAN_FILE);
        let mut text = serde_json::to_string_pretty(self).unwrap_or_default();
        text.push('\n');
        std::fs::write(&path, text).map_err(CampaignError::io(&path))
    }
}

/// Who is to blame when the reference run (every axis at its first value) is invalid: a
/// fixed assignment, the base scenario, or an axis's first value.
fn reference_blame(
    c: &Campaign,
    checker: &Checker<'_>,
    set: &[Assignment],
    choices: &[Vec<(Vec<Assignment>, String)>],
    scenario: &str,
    e: Invalid,
) -> CampaignError {
    let base_ok = checker.check(&[]).is_ok();
    if checker.check(set).is_err() {
        if base_ok {
            for (a, field) in &c.set {
                if let Err(e) = checker.check(std::slice::from_ref(a)) {
                    return c.error(field, blame(a, scenario, &e));
                }
            }
            return c.error(
                "set",
                format!("together these make an invalid scenario: {e}"),
            );
        }
    } else {
        for (axis, ch) in c.axes.iter().zip(choices) {
            let mut a = set.to_vec();
            a.extend(ch[0].0.iter().cloned());
            if let Err(e) = checker.check(&a) {
                let (f, msg) = axis_blame(axis, &ch[0].1, scenario, &ch[0].0, &e);
                let f = if f.contains(".draw[") {
                    format!("{}.draw", axis.field)
                } else {
                    f
                };
                return c.error(&f, msg);
            }
        }
    }
    let what = if base_ok {
        "the first value of every axis together make an invalid scenario"
    } else {
        "the base scenario is invalid"
    };
    c.error("scenario", format!("{what}: {e}"))
}

/// The message for an invalid assignment.
fn blame(a: &Assignment, scenario: &str, e: &Invalid) -> String {
    if a.path == APPEND_FAULT {
        return format!(
            "the fault {} makes scenario {scenario} invalid: {e}",
            inline(&a.value)
        );
    }
    format!(
        "`{} = {}` makes scenario {scenario} invalid: {e}",
        a.path,
        inline(&a.value)
    )
}

/// Which field of an axis to blame, and the message: an unknown field is the path's fault.
fn axis_blame(
    axis: &super::spec::Axis,
    value_field: &str,
    scenario: &str,
    assignments: &[Assignment],
    e: &Invalid,
) -> (String, String) {
    let text = e.to_string();
    if let Some(p) = &axis.path
        && (text.contains("unknown field") || matches!(e, Invalid::Apply(_)))
    {
        return (
            format!("{}.path", axis.field),
            format!("`{p}` does not exist in scenario {scenario}: {text}"),
        );
    }
    let what = assignments
        .first()
        .map_or("no change".to_string(), |a| blame(a, scenario, e));
    (value_field.to_string(), what)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(s: &str) -> toml::Table {
        s.parse().unwrap()
    }

    #[test]
    fn overrides_append_faults_and_plant_params() {
        let base = t(
            "duration = 1.0\n[plant]\nname = \"x\"\noverrides = [\"a = 1\"]\n[[faults]]\nlayer = \"bus\"\nkind = \"drop\"\n",
        );
        let ov = overrides(
            &base,
            &[
                Assignment {
                    path: "duration".into(),
                    value: toml::Value::Float(2.0),
                },
                Assignment {
                    path: "plant.params.cylinder.bulk_modulus".into(),
                    value: toml::Value::Float(1.5e9),
                },
                Assignment {
                    path: APPEND_FAULT.into(),
                    value: toml::Value::Table(t("layer = \"plant\"\nkind = \"bias\"")),
                },
                Assignment {
                    path: "faults[0].probability".into(),
                    value: toml::Value::Float(0.5),
                },
            ],
        )
        .unwrap();
        assert_eq!(ov[0], "duration = 2.0");
        assert_eq!(
            ov[1],
            "faults = [{ kind = \"drop\", layer = \"bus\", probability = 0.5 }, { kind = \"bias\", layer = \"plant\" }]"
        );
        assert_eq!(
            ov[2],
            "plant.overrides = [\"a = 1\", \"cylinder.bulk_modulus = 1500000000.0\"]"
        );
        // Each is a TOML assignment.
        for o in &ov {
            o.parse::<toml::Table>().unwrap();
        }
        let e = overrides(
            &base,
            &[Assignment {
                path: "faults[3].x".into(),
                value: toml::Value::Integer(1),
            }],
        )
        .unwrap_err();
        assert!(e.contains("has 1 entries"), "{e}");
    }

    #[test]
    fn shards_parse_and_partition() {
        let none = |_: &str| None;
        assert_eq!(
            Shard::parse("1/3", none).unwrap(),
            Shard { index: 1, count: 3 }
        );
        assert!(
            Shard::parse("3/3", none)
                .unwrap_err()
                .contains("out of range")
        );
        assert!(
            Shard::parse("4/3", none)
                .unwrap_err()
                .contains("out of range")
        );
        assert!(
            Shard::parse("env", none)
                .unwrap_err()
                .contains("JOB_COMPLETION_INDEX")
        );
        let env = |v: &str| match v {
            "SLURM_ARRAY_TASK_ID" => Some("5".to_string()),
            "SLURM_ARRAY_TASK_MIN" => Some("4".to_string()),
            "SLURM_ARRAY_TASK_COUNT" => Some("3".to_string()),
            _ => None,
        };
        assert_eq!(
            Shard::parse("env", env).unwrap(),
            Shard { index: 1, count: 3 }
        );
        let ids: Vec<String> = (0..60).map(|i| format!("run{i}")).collect();
        let mut seen = 0;
        for i in 0..3 {
            let s = Shard { index: i, count: 3 };
            let n = ids.iter().filter(|id| s.contains(id)).count();
            assert!(n > 5, "shard {i} got {n} of 60");
            seen += n;
        }
        assert_eq!(seen, 60);
    }
}
