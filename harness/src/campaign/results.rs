//! Campaign results: `campaign.json`, `campaign.csv`, `summary.md`, `junit.xml`, plots;
//! the campaign verdict; merging shard directories.
//!
//! Everything here is built from the run directories' `report.json` files and the plan,
//! so a single-machine campaign and merged shards give the same files: rows sorted by run
//! id, numbers printed in Rust's shortest round-trip form, no wall-clock figures (they
//! differ between machines; they stay in each `report.json` and in `junit.xml`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use quick_junit::{TestCase, TestCaseStatus, TestSuite};

use serde::{Deserialize, Serialize};

use super::plan::{AxisInfo, Plan, PlannedRun, SCHEMA_VERSION, Shard};
use super::spec::{AxisKind, format_number};
use super::{CampaignError, exec};
use crate::plot::{Series, scatter_chart};
use crate::report::{self, REPORT_FILE};
use hil_engine::report::Report;

/// The directory of the runs inside an output directory.
pub const RUNS_DIR: &str = "runs";
/// Worst runs listed in the summary.
const WORST_RUNS: usize = 10;

/// One run's outcome, as the results show it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// Run id.
    pub id: String,
    /// `pass`, `fail`, `controller_fault`, `aborted` (from `report.json`), or `error` (the
    /// run could not be carried out).
    pub verdict: String,
    /// Why, in words.
    pub reason: String,
    /// Whether the safe state was tripped.
    pub safe_state: bool,
    /// Main metrics: `<cyl>.max_abs_error_mm`, `.mean_abs_error_mm`, `.std_error_mm`,
    /// `.rmse_mm`, `can.deadline_misses`, `can.bad_frames`, `can.frames_lost`.
    pub metrics: BTreeMap<String, f64>,
    /// Wall time of the run, s (not in the merged results).
    #[serde(skip)]
    pub wall_time_s: f64,
    /// Wall time of the tick loop alone, s.
    #[serde(skip)]
    pub loop_time_s: f64,
}

impl RunResult {
    /// From a run's report (in memory, or `report.json` read back on a resume or merge).
    pub fn from_report(id: &str, r: &Report) -> RunResult {
        let mut metrics = BTreeMap::new();
        for (name, c) in &r.cylinders {
            let m = &c.metrics;
            for (k, v) in [
                ("max_abs_error_mm", m.max_abs_error_mm),
                ("mean_abs_error_mm", m.mean_abs_error_mm),
                ("std_error_mm", m.std_error_mm),
                ("rmse_mm", m.rmse_mm),
            ] {
                metrics.insert(format!("{name}.{k}"), v);
            }
        }
        for (k, v) in [
            ("deadline_misses", r.can.deadline_misses),
            ("frames_lost", r.can.frames_lost),
            ("bad_frames", r.can.bad_frames.total()),
        ] {
            metrics.insert(format!("can.{k}"), v as f64);
        }
        let safe_state = r.fault_counts.get("safe_state").is_some_and(|n| *n > 0);
        RunResult {
            id: id.to_string(),
            verdict: r.verdict.as_str().to_string(),
            reason: r.reason.clone(),
            safe_state,
            metrics,
            wall_time_s: r.wall_time_s,
            loop_time_s: if r.realtime_factor > 0.0 {
                r.sim_time_s / r.realtime_factor
            } else {
                0.0
            },
        }
    }

    /// Whether the run passed.
    pub fn passed(&self) -> bool {
        self.verdict == "pass"
    }

    /// The largest `max_abs_error_mm` over the cylinders (plots).
    pub fn max_error_mm(&self) -> Option<f64> {
        self.worst_of("max_abs_error_mm")
    }

    /// The largest `mean_abs_error_mm` over the cylinders: the "worst runs" order (the
    /// max error of a step is the step itself, and says little).
    pub fn mean_error_mm(&self) -> Option<f64> {
        self.worst_of("mean_abs_error_mm")
    }

    fn worst_of(&self, metric: &str) -> Option<f64> {
        self.metrics
            .iter()
            .filter(|(k, _)| k.rsplit('.').next() == Some(metric))
            .map(|(_, v)| *v)
            .reduce(f64::max)
    }
}

/// The verdict of a campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CampaignVerdict {
    /// Every campaign criterion holds, every run was carried out.
    Pass,
    /// A campaign criterion failed.
    Fail,
    /// Runs are missing (interrupted, a shard not merged): the criteria cannot be judged.
    Incomplete,
}

/// As the summaries print it: `PASS`, `FAIL`, `INCOMPLETE`.
impl std::fmt::Display for CampaignVerdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CampaignVerdict::Pass => "PASS",
            CampaignVerdict::Fail => "FAIL",
            CampaignVerdict::Incomplete => "INCOMPLETE",
        })
    }
}

/// One campaign criterion, evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CriterionResult {
    /// `min_pass_rate`, `no_safe_state`, `max_controller_faults`.
    pub name: String,
    /// The limit.
    pub limit: f64,
    /// The measured value.
    pub value: f64,
    /// Whether it holds.
    pub passed: bool,
}

/// Counts and the verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Runs in the plan (of this shard, for a shard).
    pub runs_planned: usize,
    /// Runs with a result.
    pub runs_done: usize,
    /// Verdict `pass`.
    pub passed: usize,
    /// Verdict `fail`.
    pub failed: usize,
    /// Verdict `controller_fault`.
    pub controller_faults: usize,
    /// Verdict `error` (could not be carried out).
    pub errors: usize,
    /// Runs that tripped the safe state.
    pub safe_state_trips: usize,
    /// `passed / runs_done` (0 with no run).
    pub pass_rate: f64,
    /// The criteria.
    pub criteria: Vec<CriterionResult>,
    /// The verdict.
    pub verdict: CampaignVerdict,
}

impl Summary {
    /// The counts in a line, as the console and `campaign.md` give them: `N of M runs
    /// done: a pass, b fail, c controller fault, d error; pass rate x %`.
    pub fn counts(&self) -> impl std::fmt::Display + '_ {
        struct Counts<'a>(&'a Summary);
        impl std::fmt::Display for Counts<'_> {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                let s = self.0;
                write!(
                    f,
                    "{} of {} runs done: {} pass, {} fail, {} controller fault, {} error; \
                     pass rate {:.1} %",
                    s.runs_done,
                    s.runs_planned,
                    s.passed,
                    s.failed,
                    s.controller_faults,
                    s.errors,
                    100.0 * s.pass_rate
                )
            }
        }
        Counts(self)
    }
}

/// Counts the results and judges the campaign criteria.
pub fn summarize(plan: &Plan, planned: usize, results: &BTreeMap<String, RunResult>) -> Summary {
    let n = |v: &str| results.values().filter(|r| r.verdict == v).count();
    let done = results.len();
    let passed = n("pass");
    let pass_rate = if done > 0 {
        passed as f64 / done as f64
    } else {
        0.0
    };
    let safe = results.values().filter(|r| r.safe_state).count();
    let faults = n("controller_fault");
    let c = &plan.criteria;
    let mut criteria = vec![CriterionResult {
        name: "min_pass_rate".into(),
        limit: c.min_pass_rate,
        value: pass_rate,
        passed: pass_rate >= c.min_pass_rate,
    }];
    if c.no_safe_state {
        criteria.push(CriterionResult {
            name: "no_safe_state".into(),
            limit: 0.0,
            value: safe as f64,
            passed: safe == 0,
        });
    }
    if let Some(m) = c.max_controller_faults {
        criteria.push(CriterionResult {
            name: "max_controller_faults".into(),
            limit: m as f64,
            value: faults as f64,
            passed: faults as u64 <= m,
        });
    }
    let verdict = if done < planned {
        CampaignVerdict::Incomplete
    } else if criteria.iter().all(|c| c.passed) {
        CampaignVerdict::Pass
    } else {
        CampaignVerdict::Fail
    };
    Summary {
        runs_planned: planned,
        runs_done: done,
        passed,
        failed: n("fail"),
        controller_faults: faults,
        errors: n("error"),
        safe_state_trips: safe,
        pass_rate,
        criteria,
        verdict,
    }
}

#[derive(Serialize)]
struct RunRow<'a> {
    id: &'a str,
    dir: String,
    values: BTreeMap<&'a str, &'a serde_json::Value>,
    #[serde(flatten)]
    result: &'a RunResult,
}

#[derive(Serialize)]
struct CampaignJson<'a> {
    schema_version: &'static str,
    campaign: &'a str,
    campaign_file: &'a str,
    scenario_file: &'a str,
    description: &'a Option<String>,
    seed: u64,
    draws: Option<u64>,
    fingerprint: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    shard: Option<Shard>,
    verdict: CampaignVerdict,
    summary: &'a Summary,
    axes: &'a [AxisInfo],
    missing: Vec<&'a str>,
    runs: Vec<RunRow<'a>>,
}

/// Writes the result files into `dir`; `runs_prefix` is the relative path from `dir` to
/// the run directories' parent (`runs`, or `../../runs` for a shard's results).
pub fn write(
    dir: &Path,
    runs_prefix: &str,
    plan: &Plan,
    shard: Option<Shard>,
    results: &BTreeMap<String, RunResult>,
) -> Result<Summary, CampaignError> {
    std::fs::create_dir_all(dir).map_err(CampaignError::io(dir))?;
    let planned = plan.runs_of(shard);
    let summary = summarize(plan, planned.len(), results);
    let done: Vec<(&PlannedRun, &RunResult)> = planned
        .iter()
        .filter_map(|p| results.get(&p.id).map(|r| (*p, r)))
        .collect();
    let put = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(CampaignError::io(path))
    };

    let json = CampaignJson {
        schema_version: SCHEMA_VERSION,
        campaign: &plan.campaign,
        campaign_file: &plan.campaign_file,
        scenario_file: &plan.scenario_file,
        description: &plan.description,
        seed: plan.seed,
        draws: plan.draws,
        fingerprint: &plan.fingerprint,
        shard,
        verdict: summary.verdict,
        summary: &summary,
        axes: &plan.axes,
        missing: planned
            .iter()
            .filter(|p| !results.contains_key(&p.id))
            .map(|p| p.id.as_str())
            .collect(),
        runs: done
            .iter()
            .map(|(p, r)| RunRow {
                id: &p.id,
                dir: format!("{runs_prefix}/{}", p.id),
                values: plan
                    .axes
                    .iter()
                    .map(|a| a.name.as_str())
                    .zip(p.values.iter())
                    .collect(),
                result: r,
            })
            .collect(),
    };
    let mut text = serde_json::to_string_pretty(&json).unwrap_or_default();
    text.push('\n');
    put("campaign.json", text)?;
    put("campaign.csv", csv(plan, &done)?)?;
    put("junit.xml", junit(plan, &planned, results))?;
    let plots = plots(dir, plan, &done)?;
    put(
        "summary.md",
        markdown(plan, runs_prefix, &summary, &done, &plots),
    )?;
    Ok(summary)
}

fn cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Number(n) => n.as_f64().map_or(n.to_string(), |f| format!("{f}")),
        v => v.to_string(),
    }
}

fn csv(plan: &Plan, done: &[(&PlannedRun, &RunResult)]) -> Result<String, CampaignError> {
    let metric_names: Vec<String> = {
        let mut all: Vec<String> = done
            .iter()
            .flat_map(|(_, r)| r.metrics.keys().cloned())
            .collect();
        all.sort();
        all.dedup();
        all
    };
    let mut w = ::csv::Writer::from_writer(Vec::new());
    let mut header = vec!["run_id".to_string()];
    header.extend(plan.axes.iter().map(|a| a.name.clone()));
    header.extend(["verdict".into(), "safe_state".into()]);
    header.extend(metric_names.iter().cloned());
    header.push("reason".into());
    let fail = |e: ::csv::Error| CampaignError::Input(format!("campaign.csv: {e}"));
    w.write_record(&header).map_err(fail)?;
    for (p, r) in done {
        let mut row = vec![p.id.clone()];
        row.extend(p.values.iter().map(cell));
        row.push(r.verdict.clone());
        row.push(r.safe_state.to_string());
        row.extend(
            metric_names
                .iter()
                .map(|m| r.metrics.get(m).map_or(String::new(), |x| format!("{x}"))),
        );
        row.push(r.reason.clone());
        w.write_record(&row).map_err(fail)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| CampaignError::Input(format!("campaign.csv: {e}")))?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// `junit.xml`: one test case per planned run (a run not carried out is skipped).
fn junit(plan: &Plan, planned: &[&PlannedRun], results: &BTreeMap<String, RunResult>) -> String {
    let mut suite = TestSuite::new(plan.campaign.as_str());
    let time: f64 = results.values().map(|r| r.wall_time_s).sum();
    suite.set_time(Duration::from_secs_f64(time.max(0.0)));
    for p in planned {
        let mut case = match results.get(&p.id) {
            Some(r) => {
                let mut c = TestCase::new(
                    p.id.as_str(),
                    report::status(!r.passed(), &r.verdict, &r.reason),
                );
                c.set_time(Duration::from_secs_f64(r.wall_time_s.max(0.0)));
                c
            }
            None => {
                let mut s = TestCaseStatus::skipped();
                s.set_message("not run (interrupted or another shard)");
                TestCase::new(p.id.as_str(), s)
            }
        };
        case.set_classname(plan.campaign.as_str());
        suite.add_test_case(case);
    }
    report::junit_text(suite)
}

/// Pass counts per label of axis `ai`.
fn per_value<'a>(
    ai: usize,
    done: &[(&'a PlannedRun, &'a RunResult)],
) -> BTreeMap<&'a str, (usize, usize)> {
    let mut m: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for (p, r) in done {
        let e = m.entry(p.labels[ai].as_str()).or_default();
        e.0 += usize::from(r.passed());
        e.1 += 1;
    }
    m
}

fn rate(passed: usize, total: usize) -> String {
    if total == 0 {
        "-".into()
    } else {
        format!(
            "{passed}/{total} ({:.0} %)",
            100.0 * passed as f64 / total as f64
        )
    }
}

fn plots(
    dir: &Path,
    plan: &Plan,
    done: &[(&PlannedRun, &RunResult)],
) -> Result<Vec<(String, PathBuf)>, CampaignError> {
    let ctrl = plan
        .axes
        .iter()
        .position(|a| a.kind == AxisKind::Controllers);
    let mut out = Vec::new();
    for (ai, a) in plan.axes.iter().enumerate() {
        if !a.numeric {
            continue;
        }
        let mut groups: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
        for (p, r) in done {
            let (Some(x), Some(y)) = (p.values[ai].as_f64(), r.max_error_mm()) else {
                continue;
            };
            let g = ctrl.map_or("runs", |c| p.labels[c].as_str());
            groups.entry(g).or_default().push((x, y));
        }
        if groups.is_empty() {
            continue;
        }
        let series: Vec<Series<'_>> = groups
            .iter()
            .map(|(label, points)| Series { label, points })
            .collect();
        let rel = PathBuf::from("plots").join(format!("max_error_vs_{}.svg", a.name));
        let path = dir.join(&rel);
        std::fs::create_dir_all(dir.join("plots")).map_err(CampaignError::io(dir.join("plots")))?;
        scatter_chart(
            &path,
            &format!("{}: max |e| against {}", plan.campaign, a.name),
            a.path.as_deref().unwrap_or(&a.name),
            "max |e| over cylinders, mm",
            &series,
        )?;
        out.push((a.name.clone(), rel));
    }
    Ok(out)
}

fn markdown(
    plan: &Plan,
    runs_prefix: &str,
    s: &Summary,
    done: &[(&PlannedRun, &RunResult)],
    plots: &[(String, PathBuf)],
) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# Campaign `{}`\n", plan.campaign);
    if let Some(d) = &plan.description {
        let _ = writeln!(m, "{d}\n");
    }
    let _ = writeln!(
        m,
        "Base scenario `{}`, campaign file `{}`, seed {}, fingerprint `{}`.\n",
        plan.scenario_file, plan.campaign_file, plan.seed, plan.fingerprint
    );
    let _ = writeln!(
        m,
        "**Verdict: {}** — {}; {} safe-state trips.\n",
        s.verdict,
        s.counts(),
        s.safe_state_trips
    );
    m.push_str("| campaign criterion | limit | value | result |\n|---|---|---|---|\n");
    for c in &s.criteria {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} |",
            c.name,
            format_number(c.limit),
            format_number((c.value * 1e4).round() / 1e4),
            if c.passed { "pass" } else { "FAIL" }
        );
    }

    let faults = plan.axes.iter().position(|a| a.kind == AxisKind::Faults);
    let ctrl = plan
        .axes
        .iter()
        .position(|a| a.kind == AxisKind::Controllers);
    if let (Some(f), Some(c)) = (faults, ctrl) {
        let _ = writeln!(
            m,
            "\n## Pass rate: {} x {}\n",
            plan.axes[f].name, plan.axes[c].name
        );
        let cols = &plan.axes[c].labels;
        let _ = writeln!(m, "| {} | {} |", plan.axes[f].name, cols.join(" | "));
        let _ = writeln!(m, "|---|{}", "---|".repeat(cols.len()));
        for fl in &plan.axes[f].labels {
            let cells: Vec<String> = cols
                .iter()
                .map(|cl| {
                    let runs: Vec<&RunResult> = done
                        .iter()
                        .filter(|(p, _)| &p.labels[f] == fl && &p.labels[c] == cl)
                        .map(|(_, r)| *r)
                        .collect();
                    rate(runs.iter().filter(|r| r.passed()).count(), runs.len())
                })
                .collect();
            let _ = writeln!(m, "| {fl} | {} |", cells.join(" | "));
        }
    }

    m.push_str("\n## Pass rate per axis value\n");
    for (ai, a) in plan.axes.iter().enumerate() {
        if a.draw {
            continue;
        }
        let counts = per_value(ai, done);
        let _ = writeln!(m, "\n| {} | pass rate |\n|---|---|", a.name);
        for l in &a.labels {
            let (p, t) = counts.get(l.as_str()).copied().unwrap_or((0, 0));
            let _ = writeln!(m, "| {l} | {} |", rate(p, t));
        }
    }

    let mut worst: Vec<&(&PlannedRun, &RunResult)> = done.iter().collect();
    let rank = |r: &RunResult| match r.verdict.as_str() {
        "error" | "internal_error" => 0,
        "controller_fault" => 1,
        "aborted" => 2,
        "fail" => 3,
        _ => 4,
    };
    worst.sort_by(|(pa, a), (pb, b)| {
        rank(a)
            .cmp(&rank(b))
            .then(
                b.mean_error_mm()
                    .unwrap_or(f64::INFINITY)
                    .total_cmp(&a.mean_error_mm().unwrap_or(f64::INFINITY)),
            )
            .then(pa.id.cmp(&pb.id))
    });
    let _ = writeln!(
        m,
        "\n## Worst runs\n\nNot passed first, then by mean |e|.\n\n| run | verdict | mean \\|e\\| mm | max \\|e\\| mm | reason |\n|---|---|---|---|---|"
    );
    let mm = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.3}"));
    for (p, r) in worst.iter().take(WORST_RUNS) {
        let _ = writeln!(
            m,
            "| [{}]({runs_prefix}/{}/) | {} | {} | {} | {} |",
            p.id,
            p.id,
            r.verdict,
            mm(r.mean_error_mm()),
            mm(r.max_error_mm()),
            r.reason.replace('|', "\\|")
        );
    }
    if !plots.is_empty() {
        m.push_str("\n## Plots\n");
        for (name, rel) in plots {
            let _ = writeln!(m, "\n![max |e| against {name}]({})", rel.display());
        }
    }
    m
}

/// Reads the results of the run directories under `dir/runs` that belong to `runs` and
/// are complete.
pub fn collect(dir: &Path, runs: &[&PlannedRun]) -> BTreeMap<String, RunResult> {
    runs.iter()
        .filter_map(|p| match exec::status(&dir.join(RUNS_DIR).join(&p.id), p) {
            exec::Status::Complete(r) => Some((p.id.clone(), r)),
            _ => None,
        })
        .collect()
}

/// `hil campaign merge`: joins the output directories of shards (or of interrupted and
/// resumed runs) into `out`: checks that they hold the same campaign, copies each
/// complete run directory into `out/runs/` (unless `out` is that directory), writes
/// `out/plan.json` and the results. Returns the plan, the summary and the run directories
/// that were complete in none of `dirs`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<(Plan, Summary, Vec<String>), CampaignError> {
    let mut plan: Option<(Plan, PathBuf)> = None;
    let mut plans = Vec::new();
    for d in dirs {
        let p = Plan::read(d)?.ok_or_else(|| {
            CampaignError::Input(format!(
                "{}: no {} here: not the output directory of `hil campaign`",
                d.display(),
                super::plan::PLAN_FILE
            ))
        })?;
        if let Some((first, fd)) = &plan
            && first.fingerprint != p.fingerprint
        {
            return Err(CampaignError::Input(format!(
                "{} and {} hold different campaigns (`{}` fingerprint {}, `{}` fingerprint {}): \
                 only shards of one campaign merge",
                fd.display(),
                d.display(),
                first.campaign,
                first.fingerprint,
                p.campaign,
                p.fingerprint
            )));
        }
        if plan.is_none() {
            plan = Some((p.clone(), d.clone()));
        }
        plans.push(p);
    }
    let (plan, _) = plan.ok_or_else(|| {
        CampaignError::Input("nothing to merge: name at least one directory".into())
    })?;
    plan.write(out)?;
    let all = plan.runs_of(None);
    let mut results = BTreeMap::new();
    for d in dirs {
        let same = same_dir(d, out);
        for (id, r) in collect(d, &all) {
            if results.contains_key(&id) {
                continue;
            }
            if !same {
                let from = d.join(RUNS_DIR).join(&id);
                let to = out.join(RUNS_DIR).join(&id);
                let _ = std::fs::remove_dir_all(&to);
                copy_dir(&from, &to)?;
            }
            results.insert(id, r);
        }
    }
    let summary = write(out, RUNS_DIR, &plan, None, &results)?;
    let missing = all
        .iter()
        .filter(|p| !results.contains_key(&p.id))
        .map(|p| p.id.clone())
        .collect();
    Ok((plan, summary, missing))
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

fn copy_dir(from: &Path, to: &Path) -> Result<(), CampaignError> {
    std::fs::create_dir_all(to).map_err(CampaignError::io(to))?;
    for entry in std::fs::read_dir(from).map_err(CampaignError::io(from))? {
        let entry = entry.map_err(CampaignError::io(from))?;
        let src = entry.path();
        let dst = to.join(entry.file_name());
        if src.is_dir() {
            copy_dir(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst).map_err(CampaignError::io(&src))?;
        }
    }
    Ok(())
}

/// The report file of a run directory.
pub fn report_path(run_dir: &Path) -> PathBuf {
    run_dir.join(REPORT_FILE)
}
