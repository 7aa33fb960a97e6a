//! `hil paper`: the comparison of Tao et al. (2025), section 9, reproduced on
//! bench_cylinder — PID, PSO-SMBC and PSO-NNDO-SMBC on the step-extend, step-retract,
//! sine and ramp cases of `fixtures/paper/`, next to the paper's Tables 4 and 5.
//!
//! # What is compared
//!
//! Each of the 12 runs is a lockstep run of the case's scenario with the controller
//! command's `--algo` and `--gains` replaced ([`crate::tune::command`]) by the
//! controller's algorithm and its gains file (`<gains_dir>/{pid,smbc,nndo_smbc}_bench.toml`,
//! the gains `hil tune` found). The metrics are the run report's ([`hil_engine::metrics`]):
//!
//! | paper | here |
//! |---|---|
//! | `Me` | `max_abs_error_mm` |
//! | `mu_e` | `mean_abs_error_mm` |
//! | `sigma_e` | `std_error_mm` (std of \|e\| about its mean) |
//! | `Ms`, "maximum step error" | the overshoot beyond the target, mm (our reading: the paper's Ms of 2-4 mm on a 100 mm step cannot be the error at the step itself) |
//! | `se` | `steady_state_error_mm` (\|e\| at the last sample) |
//! | `ts` | `settling_time_s` (2 % band, after the step) |
//! | — | `input_total_variation` = sum \|u_k - u_k-1\|, V: the paper's "smoother input", as a number |
//!
//! The paper gives one step table; both step cases are shown against it.
//!
//! # The claims
//!
//! [`claims`] checks, from the measured numbers only, the orderings the paper reports
//! (issue 5's "Must show"): on the sine and ramp, PSO-NNDO-SMBC below PSO-SMBC below PID
//! on max, mean and std of the error; PSO-NNDO-SMBC with the lowest input total variation.
//! Each claim is printed as holding or not; nothing is tuned or chosen here.
//!
//! # Failed runs
//!
//! A run that ends in a controller fault (the controller exits at start, crashes, trips
//! the safe state) has no tracking to compare: whatever the report measured before the
//! end would read as near-perfect (a rod at rest on a step's start is 0.000 mm off).
//! Such an [`Entry`] has no metrics; its table cells read "failed" with the verdict and
//! reason below the table, `comparison.json` has `null` for its numbers, and every claim
//! that needs it is not decidable ("n/a", `holds: null`), its evidence naming the
//! failure. `hil paper` then exits 1.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use controllers::{Algorithm, Gains, GainsError};
use plant_models::Registry;
use serde::Serialize;

use crate::report;
use crate::tune::command::{CommandError, Substitution, substitute};
use hil_engine::metrics::TrackingMetrics;
use hil_engine::report::Verdict;
use hil_engine::runner::{self, RunError, RunOptions};
use hil_engine::scenario::{Overrides, Scenario, ScenarioError};

/// The cylinder the paper's cases control.
const CYLINDER: &str = "bucket";

/// One of the paper's test cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Case {
    /// Key in `comparison.json` and the file stem in the cases directory.
    pub key: &'static str,
    /// Title in the table.
    pub title: &'static str,
    /// A step case (step metrics, the paper's step table).
    pub step: bool,
}

/// The four cases, in the paper's order.
pub const CASES: [Case; 4] = [
    Case {
        key: "step_extend",
        title: "step, extending 0 -> 100 mm",
        step: true,
    },
    Case {
        key: "step_retract",
        title: "step, retracting 110 -> 10 mm",
        step: true,
    },
    Case {
        key: "sine",
        title: "sine 125 mm, 0.325 Hz",
        step: false,
    },
    Case {
        key: "ramp",
        title: "ramp 0.01 m/s",
        step: false,
    },
];

/// One of the compared controllers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Contender {
    /// Name in the tables (the paper's).
    pub label: &'static str,
    /// Algorithm of `bench-controller`.
    #[serde(serialize_with = "ser_algo")]
    pub algorithm: Algorithm,
    /// Gains file name in the gains directory.
    pub gains_file: &'static str,
}

fn ser_algo<S: serde::Serializer>(a: &Algorithm, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(a.name())
}

/// The three controllers, baseline first.
pub const CONTENDERS: [Contender; 3] = [
    Contender {
        label: "PID",
        algorithm: Algorithm::Pid,
        gains_file: "pid_bench.toml",
    },
    Contender {
        label: "PSO-SMBC",
        algorithm: Algorithm::Smbc,
        gains_file: "smbc_bench.toml",
    },
    Contender {
        label: "PSO-NNDO-SMBC",
        algorithm: Algorithm::NndoSmbc,
        gains_file: "nndo_smbc_bench.toml",
    },
];

/// A metric of the tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// `Me`, mm.
    Max,
    /// `mu_e`, mm.
    Mean,
    /// `sigma_e`, mm.
    Std,
    /// `Ms`, mm (overshoot).
    StepMax,
    /// `se`, mm.
    SteadyState,
    /// `ts`, s.
    Settling,
    /// Input total variation, V.
    TotalVariation,
}

impl Metric {
    /// Label in the tables.
    pub fn label(self) -> &'static str {
        match self {
            Metric::Max => "Me, max |e| (mm)",
            Metric::Mean => "mu_e, mean |e| (mm)",
            Metric::Std => "sigma_e, std (mm)",
            Metric::StepMax => "Ms, overshoot (mm)",
            Metric::SteadyState => "se, steady state (mm)",
            Metric::Settling => "ts, settling (s)",
            Metric::TotalVariation => "input TV (V)",
        }
    }

    /// The metrics shown for a case (the paper's rows, plus Me for steps and the TV).
    pub fn for_case(case: &Case) -> &'static [Metric] {
        if case.step {
            &[
                Metric::Max,
                Metric::Mean,
                Metric::Std,
                Metric::StepMax,
                Metric::SteadyState,
                Metric::Settling,
                Metric::TotalVariation,
            ]
        } else {
            &[
                Metric::Max,
                Metric::Mean,
                Metric::Std,
                Metric::TotalVariation,
            ]
        }
    }
}

/// The paper's value (Tables 4 and 5, `shared/paper.md` section 9) of a metric for a case
/// and a controller (index into [`CONTENDERS`]); `None` where the paper gives none.
pub fn paper_value(case: &Case, metric: Metric, contender: usize) -> Option<f64> {
    let row: [f64; 3] = match (case.step, case.key, metric) {
        (true, _, Metric::Mean) => [2.90, 2.63, 1.15],
        (true, _, Metric::Std) => [4.25, 3.29, 2.90],
        (true, _, Metric::StepMax) => [3.97, 2.93, 1.81],
        (true, _, Metric::SteadyState) => [0.03, 0.02, 0.0],
        (true, _, Metric::Settling) => [0.75, 0.62, 0.37],
        (false, "sine", Metric::Max) => [3.25, 1.67, 0.45],
        (false, "sine", Metric::Mean) => [1.52, 0.58, 0.24],
        (false, "sine", Metric::Std) => [0.82, 0.40, 0.12],
        (false, "ramp", Metric::Max) => [2.06, 0.91, 0.78],
        (false, "ramp", Metric::Mean) => [1.18, 0.62, 0.22],
        (false, "ramp", Metric::Std) => [0.53, 0.15, 0.08],
        _ => return None,
    };
    Some(row[contender])
}

/// Why the comparison could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PaperError {
    /// A case file is missing or invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A gains file is missing.
    #[error("gains file {} not found (run `hil tune`, see docs/paper.md)", .0.display())]
    MissingGains(PathBuf),
    /// A gains file is invalid (syntax, a missing, negative or NaN gain, an unknown field,
    /// the wrong algorithm); the message names the file and the field.
    #[error(transparent)]
    Gains(#[from] GainsError),
    /// A case's controller command does not take gains.
    #[error(transparent)]
    Command(#[from] CommandError),
    /// A run could not be carried out.
    #[error("{case} with {controller}: {source}")]
    Run {
        /// Case key.
        case: &'static str,
        /// Controller label.
        controller: &'static str,
        /// What failed.
        source: RunError,
    },
    /// An output could not be written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// Stopped by SIGINT/SIGTERM.
    #[error("aborted by a signal")]
    Aborted,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct PaperSpec {
    /// Directory of `step_extend.toml`, `step_retract.toml`, `sine.toml`, `ramp.toml`.
    pub cases_dir: PathBuf,
    /// Directory of the three gains files.
    pub gains_dir: PathBuf,
    /// Output directory (`comparison.md`, `comparison.json`, `runs/<case>-<algo>/`).
    pub out_dir: PathBuf,
    /// Parallel runs.
    pub jobs: usize,
    /// Caps every case's duration, s (shortened runs, e.g. for tests).
    pub max_duration: Option<f64>,
}

/// One run's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Entry {
    /// Case key.
    pub case: &'static str,
    /// Controller label.
    pub controller: &'static str,
    /// The run's verdict against the case's criteria (`controller_fault` = not comparable).
    pub verdict: &'static str,
    /// Why, when not a pass.
    pub reason: String,
    /// The report's metrics of the bucket cylinder; `None` when the run failed (a
    /// controller fault: nothing comparable was measured) or the report has none.
    #[serde(skip)]
    pub metrics: Option<TrackingMetrics>,
    /// Step size, m (step cases), to express the overshoot in mm.
    #[serde(skip)]
    pub step_size_m: Option<f64>,
    /// The run directory.
    pub run_dir: PathBuf,
}

impl Entry {
    /// Why this run has no numbers to compare, e.g. `controller_fault (controller exited
    /// with status 2 before its first heartbeat)`; `None` when it has them.
    pub fn failure(&self) -> Option<String> {
        if self.metrics.is_some() {
            return None;
        }
        Some(if self.verdict == Verdict::ControllerFault.as_str() {
            format!("{} ({})", self.verdict, self.reason)
        } else {
            format!("no metrics of the {CYLINDER} cylinder in the report")
        })
    }

    /// The measured value of a metric; `None` when the run failed ([`Entry::failure`]) or
    /// the metric does not apply.
    pub fn value(&self, metric: Metric) -> Option<f64> {
        let m = self.metrics.as_ref()?;
        match metric {
            Metric::Max => Some(m.max_abs_error_mm),
            Metric::Mean => Some(m.mean_abs_error_mm),
            Metric::Std => Some(m.std_error_mm),
            Metric::TotalVariation => Some(m.command_total_variation_v),
            Metric::StepMax => {
                let s = m.step.as_ref()?;
                Some(s.overshoot_percent / 100.0 * self.step_size_m?.abs() * 1e3)
            }
            Metric::SteadyState => m.step.as_ref().map(|s| s.steady_state_error_mm),
            Metric::Settling => m.step.as_ref().and_then(|s| s.settling_time_s),
        }
    }
}

/// What a comparison was made from, so that its numbers can be traced to their gains
/// (several gains sets are shipped, and `hil tune` makes more).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Inputs {
    /// The cases' directory, as given.
    pub cases_dir: PathBuf,
    /// The gains files' directory, as given.
    pub gains_dir: PathBuf,
    /// Each contender's gains file as read, in [`CONTENDERS`] order (empty in unit
    /// tests that build a [`Comparison`] by hand).
    pub gains: Vec<toml::Table>,
}

/// All 12 runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// In [`CASES`] x [`CONTENDERS`] order.
    pub entries: Vec<Entry>,
    /// Simulated duration of each case as run, s.
    pub durations: Vec<f64>,
    /// What it was made from.
    pub inputs: Inputs,
}

impl Comparison {
    /// The entry of a case and a contender index.
    pub fn entry(&self, case: usize, contender: usize) -> &Entry {
        &self.entries[case * CONTENDERS.len() + contender]
    }

    /// The runs that failed ([`Entry::failure`]), in [`CASES`] x [`CONTENDERS`] order.
    pub fn failed(&self) -> Vec<&Entry> {
        self.entries
            .iter()
            .filter(|e| e.failure().is_some())
            .collect()
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> PaperError + '_ {
    move |e| PaperError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Loads and checks everything, then runs the 12 runs on `jobs` threads.
pub fn run(spec: &PaperSpec, stop: Option<&AtomicBool>) -> Result<Comparison, PaperError> {
    let mut gains = Vec::new();
    let mut tables = Vec::new();
    for c in &CONTENDERS {
        let p = spec.gains_dir.join(c.gains_file);
        if !p.is_file() {
            return Err(PaperError::MissingGains(p));
        }
        // Checked here, as the controller will read it: a bad file is invalid input (exit
        // 2, naming the file and field), not twelve controller faults.
        let text = std::fs::read_to_string(&p).map_err(io_err(&p))?;
        Gains::from_toml_str_for(c.algorithm, &text, &p.display().to_string())?;
        // Recorded in comparison.json as read (it parses: the reader above accepted it).
        tables.push(text.parse::<toml::Table>().map_err(|e| PaperError::Io {
            path: p.clone(),
            message: e.to_string(),
        })?);
        gains.push(std::path::absolute(&p).map_err(io_err(&p))?);
    }
    // Every job is prepared before any runs, so bad input fails fast.
    let mut jobs = Vec::new();
    let mut durations = Vec::new();
    for case in &CASES {
        let path = spec.cases_dir.join(format!("{}.toml", case.key));
        let mut scenario = Scenario::load(&path)?;
        if let Some(d) = spec.max_duration {
            let d = d.min(scenario.file.duration);
            scenario.apply(&Overrides {
                duration: Some(d),
                ..Overrides::default()
            })?;
        }
        durations.push(scenario.file.duration);
        let step = scenario
            .file
            .reference
            .get(CYLINDER)
            .and_then(|r| r.single_step());
        for (k, c) in CONTENDERS.iter().enumerate() {
            let mut sc = scenario.clone();
            sc.file.controller.command = substitute(
                &sc.file.controller.command,
                &Substitution {
                    algorithm: Some(c.algorithm.name()),
                    gains: Some(&gains[k]),
                    values: &[],
                },
            )?;
            let dir =
                spec.out_dir
                    .join("runs")
                    .join(format!("{}-{}", case.key, c.algorithm.name()));
            let prepared = sc.prepare(&Registry::with_builtins(), &dir, false)?;
            jobs.push((case, c, step.map(|(from, to, _)| to - from), prepared));
        }
    }
    let results = crate::pool::in_parallel(spec.jobs, jobs, stop, |_, job| {
        let (case, c, step_size_m, prepared) = job;
        let dir = prepared.out_dir.clone();
        let outcome = runner::run(
            prepared,
            &RunOptions {
                stop,
                ..RunOptions::default()
            },
        )
        .map_err(|source| PaperError::Run {
            case: case.key,
            controller: c.label,
            source,
        })?;
        report::write(&outcome).map_err(|e| PaperError::Io {
            path: dir.clone(),
            message: e.to_string(),
        })?;
        let rep = &outcome.report;
        if rep.verdict == Verdict::Aborted {
            return Err(PaperError::Aborted);
        }
        // A controller fault leaves nothing to compare: whatever the run measured before
        // it ended is not the controller's tracking.
        let metrics = match rep.verdict {
            Verdict::ControllerFault => None,
            _ => rep.cylinders.get(CYLINDER).map(|m| m.metrics.clone()),
        };
        Ok(Entry {
            case: case.key,
            controller: c.label,
            verdict: rep.verdict.as_str(),
            reason: rep.reason.clone(),
            metrics,
            step_size_m,
            run_dir: dir,
        })
    });
    let mut entries = Vec::with_capacity(results.len());
    for r in results {
        // Not started: the stop flag was set.
        entries.push(r.ok_or(PaperError::Aborted)??);
    }
    Ok(Comparison {
        entries,
        durations,
        inputs: Inputs {
            cases_dir: spec.cases_dir.clone(),
            gains_dir: spec.gains_dir.clone(),
            gains: tables,
        },
    })
}

/// One of the paper's orderings, checked on the measured numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    /// The claim in words.
    pub claim: String,
    /// Whether the measured numbers show it; `None` (`null` in `comparison.json`, "n/a"
    /// in the table) when it cannot be decided: a contender's run failed.
    pub holds: Option<bool>,
    /// The numbers it was decided on, or why a contender has none.
    pub evidence: String,
}

/// The claim `claim` on metric `m` of case `ci`: decided by `order(PID, PSO-SMBC,
/// PSO-NNDO-SMBC)` when all three have a value, not decidable otherwise.
fn claim(
    c: &Comparison,
    ci: usize,
    m: Metric,
    unit: &str,
    claim: String,
    order: impl Fn(f64, f64, f64) -> bool,
) -> Claim {
    let entries: Vec<&Entry> = (0..CONTENDERS.len()).map(|k| c.entry(ci, k)).collect();
    let v: Vec<Option<f64>> = entries.iter().map(|e| e.value(m)).collect();
    let holds = match (v[0], v[1], v[2]) {
        (Some(p), Some(s), Some(n)) => Some(order(p, s, n)),
        _ => None,
    };
    let evidence = entries
        .iter()
        .zip(&v)
        .map(|(e, v)| match (e.failure(), v) {
            (Some(why), _) => format!("{}: {why}", e.controller),
            (None, Some(x)) => format!("{} {x:.3}{unit}", e.controller),
            (None, None) => format!("{} -", e.controller),
        })
        .collect::<Vec<_>>()
        .join(", ");
    Claim {
        claim,
        holds,
        evidence,
    }
}

/// Checks the claims of the paper (issue 5's "Must show") on `c`.
pub fn claims(c: &Comparison) -> Vec<Claim> {
    let mut out = Vec::new();
    for (ci, case) in CASES.iter().enumerate() {
        if case.step {
            continue;
        }
        for m in [Metric::Max, Metric::Mean, Metric::Std] {
            out.push(claim(
                c,
                ci,
                m,
                "",
                format!(
                    "{}: {}: PSO-NNDO-SMBC < PSO-SMBC < PID",
                    case.key,
                    m.label()
                ),
                |p, s, n| n < s && s < p,
            ));
        }
    }
    for (ci, case) in CASES.iter().enumerate() {
        out.push(claim(
            c,
            ci,
            Metric::TotalVariation,
            " V",
            format!("{}: PSO-NNDO-SMBC has the lowest input TV", case.key),
            |p, s, n| n < s && n < p,
        ));
    }
    out
}

/// Improvement of `new` over `base`, %: `100 (base - new) / base`.
fn improvement(base: Option<f64>, new: Option<f64>) -> Option<f64> {
    match (base, new) {
        (Some(b), Some(n)) if b.abs() > 1e-12 => Some(100.0 * (b - n) / b),
        _ => None,
    }
}

/// Text for a Markdown table cell (a `|` would end the cell).
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// The comparison as Markdown: per case, the paper's and the measured value of each
/// metric per controller, and the improvements (PSO-SMBC over PID, PSO-NNDO-SMBC over
/// PSO-SMBC), paper and measured; then the claims. A failed run's cells read "failed"
/// (never a number), with its verdict and reason below the table; "—" is a value that
/// does not exist (the paper gives none, or the metric does not apply).
pub fn markdown(c: &Comparison) -> String {
    let f = |v: Option<f64>| v.map_or("—".to_string(), |x| format!("{x:.2}"));
    let pct = |v: Option<f64>| v.map_or("—".to_string(), |x| format!("{x:+.0} %"));
    let measured = |e: &Entry, m: Metric| match e.failure() {
        Some(_) => "failed".to_string(),
        None => f(e.value(m)),
    };
    let mut s = format!(
        "Cases `{}`, gains `{}` (`hil paper --cases {0} --gains-dir {1}`).\n\n",
        c.inputs.cases_dir.display(),
        c.inputs.gains_dir.display()
    );
    for (ci, case) in CASES.iter().enumerate() {
        let _ = writeln!(
            s,
            "### {} ({} s)\n\n\
             | metric | PID paper | PID | PSO-SMBC paper | PSO-SMBC | PSO-NNDO-SMBC paper | \
             PSO-NNDO-SMBC | SMBC vs PID paper | SMBC vs PID | NNDO vs SMBC paper | NNDO vs SMBC |\n\
             |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            case.title, c.durations[ci]
        );
        for &m in Metric::for_case(case) {
            let p: Vec<Option<f64>> = (0..3).map(|k| paper_value(case, m, k)).collect();
            let e: Vec<&Entry> = (0..3).map(|k| c.entry(ci, k)).collect();
            let v: Vec<Option<f64>> = e.iter().map(|e| e.value(m)).collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                cell(m.label()),
                f(p[0]),
                measured(e[0], m),
                f(p[1]),
                measured(e[1], m),
                f(p[2]),
                measured(e[2], m),
                pct(improvement(p[0], p[1])),
                pct(improvement(v[0], v[1])),
                pct(improvement(p[1], p[2])),
                pct(improvement(v[1], v[2])),
            );
        }
        let bad: Vec<String> = (0..3)
            .map(|k| c.entry(ci, k))
            .filter_map(|e| Some(format!("{}: {}", e.controller, e.failure()?)))
            .collect();
        if !bad.is_empty() {
            let _ = writeln!(s, "\nFailed, not comparable: {}", bad.join("; "));
        }
        s.push('\n');
    }
    s.push_str(
        "### The paper's claims, on these numbers\n\n| claim | holds | measured |\n|---|---|---|\n",
    );
    let all = claims(c);
    for cl in &all {
        let _ = writeln!(
            s,
            "| {} | {} | {} |",
            cell(&cl.claim),
            match cl.holds {
                Some(true) => "yes",
                Some(false) => "**no**",
                None => "n/a",
            },
            cell(&cl.evidence)
        );
    }
    let t = Tally::of(&all);
    let _ = write!(s, "\n**{} of {} claims hold**", t.held, all.len());
    if t.decided < all.len() {
        let _ = write!(
            s,
            " ({} not decidable: a run failed)",
            all.len() - t.decided
        );
    }
    s.push_str(".\n");
    s
}

/// How many claims hold and how many could be decided at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tally {
    /// Claims whose `holds` is `Some(true)`.
    pub held: usize,
    /// Claims whose `holds` is not `None`.
    pub decided: usize,
}

impl Tally {
    /// The tally of `claims`.
    pub fn of(claims: &[Claim]) -> Self {
        Self {
            held: claims.iter().filter(|c| c.holds == Some(true)).count(),
            decided: claims.iter().filter(|c| c.holds.is_some()).count(),
        }
    }
}

/// `comparison.json`: per case and controller the metrics (and the paper's values),
/// then the claims.
pub fn json(c: &Comparison) -> serde_json::Value {
    let mut cases = serde_json::Map::new();
    for (ci, case) in CASES.iter().enumerate() {
        let mut ctrls = serde_json::Map::new();
        for (k, ct) in CONTENDERS.iter().enumerate() {
            let e = c.entry(ci, k);
            // A failed run's metrics are null, never zeros.
            let m = e.metrics.as_ref();
            let mut o = serde_json::json!({
                "algorithm": ct.algorithm.name(),
                "gains_file": ct.gains_file,
                "verdict": e.verdict,
                "reason": e.reason,
                "max_abs_error_mm": e.value(Metric::Max),
                "mean_abs_error_mm": e.value(Metric::Mean),
                "std_error_mm": e.value(Metric::Std),
                "rmse_mm": m.map(|m| m.rmse_mm),
                "input_total_variation": e.value(Metric::TotalVariation),
                "samples": m.map(|m| m.samples),
                "run_dir": e.run_dir,
            });
            if case.step {
                o["step"] = serde_json::json!({
                    "overshoot_mm": e.value(Metric::StepMax),
                    "overshoot_percent": m.and_then(|m| m.step.as_ref()).map(|s| s.overshoot_percent),
                    "steady_state_error_mm": e.value(Metric::SteadyState),
                    "settling_time_s": e.value(Metric::Settling),
                });
            }
            let paper: serde_json::Map<String, serde_json::Value> = Metric::for_case(case)
                .iter()
                .filter_map(|&mt| {
                    paper_value(case, mt, k).map(|v| (mt.label().to_string(), v.into()))
                })
                .collect();
            o["paper"] = paper.into();
            ctrls.insert(ct.label.to_string(), o);
        }
        cases.insert(
            case.key.to_string(),
            serde_json::json!({
                "title": case.title,
                "duration_s": c.durations[ci],
                "controllers": ctrls,
            }),
        );
    }
    let claims = claims(c);
    let tally = Tally::of(&claims);
    let gains: serde_json::Map<String, serde_json::Value> = CONTENDERS
        .iter()
        .zip(&c.inputs.gains)
        .map(|(ct, table)| {
            let v = serde_json::json!({
                "file": c.inputs.gains_dir.join(ct.gains_file),
                "values": table,
            });
            (ct.label.to_string(), v)
        })
        .collect();
    serde_json::json!({
        // 1.1: a failed run's metrics and an undecidable claim's `holds` are null.
        // 1.2: `claims_held` and `claims_decided` (of the `claims` array's length), and
        // `inputs` (the cases' and gains' directories, each gains file as read).
        "schema_version": "1.2",
        "inputs": {
            "cases_dir": c.inputs.cases_dir,
            "gains_dir": c.inputs.gains_dir,
            "gains": gains,
        },
        "cases": cases,
        "claims": claims,
        "claims_held": tally.held,
        "claims_decided": tally.decided,
    })
}

/// File names of the outputs.
pub mod files {
    /// The Markdown tables.
    pub const MARKDOWN: &str = "comparison.md";
    /// The JSON.
    pub const JSON: &str = "comparison.json";
}

/// Writes `comparison.md` and `comparison.json` into `dir`.
pub fn write(c: &Comparison, dir: &Path) -> Result<(), PaperError> {
    let p = dir.join(files::MARKDOWN);
    std::fs::write(&p, markdown(c)).map_err(io_err(&p))?;
    let p = dir.join(files::JSON);
    let text = serde_json::to_string_pretty(&json(c)).expect("the comparison serialises");
    std::fs::write(&p, text + "\n").map_err(io_err(&p))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(case: &'static str, k: usize, max: f64, mean: f64, std: f64, tv: f64) -> Entry {
        Entry {
            case,
            controller: CONTENDERS[k].label,
            verdict: "pass",
            reason: String::new(),
            metrics: Some(TrackingMetrics {
                max_abs_error_mm: max,
                mean_abs_error_mm: mean,
                std_error_mm: std,
                command_total_variation_v: tv,
                ..TrackingMetrics::default()
            }),
            step_size_m: None,
            run_dir: PathBuf::new(),
        }
    }

    /// Every case gets PID 3, SMBC 2, NNDO 1 (the paper's ordering), except the ramp's
    /// std, where NNDO is worst, and the sine's TV, where PID is lowest.
    fn comparison() -> Comparison {
        let mut entries = Vec::new();
        for case in &CASES {
            for k in 0..3 {
                let v = 3.0 - k as f64;
                let std = if case.key == "ramp" && k == 2 { 9.0 } else { v };
                let tv = if case.key == "sine" && k == 0 { 0.5 } else { v };
                entries.push(entry(case.key, k, v, v, std, tv));
            }
        }
        Comparison {
            entries,
            durations: vec![1.0; 4],
            inputs: Inputs {
                cases_dir: "cases".into(),
                gains_dir: "gains".into(),
                gains: CONTENDERS
                    .iter()
                    .map(|c| {
                        format!("algorithm = \"{}\"\nk1 = 1.5\n", c.algorithm.name())
                            .parse()
                            .unwrap()
                    })
                    .collect(),
            },
        }
    }

    #[test]
    fn claims_follow_the_numbers() {
        let c = comparison();
        let cl = claims(&c);
        assert_eq!(cl.len(), 6 + 4);
        let failed: Vec<&str> = cl
            .iter()
            .filter(|c| c.holds != Some(true))
            .map(|c| c.claim.as_str())
            .collect();
        assert_eq!(failed.len(), 2, "{failed:?}");
        assert!(failed[0].starts_with("ramp: sigma_e"), "{failed:?}");
        assert!(
            failed[1].starts_with("sine: PSO-NNDO-SMBC has the lowest"),
            "{failed:?}"
        );
    }

    #[test]
    fn paper_values_and_markdown() {
        assert_eq!(paper_value(&CASES[2], Metric::Max, 2), Some(0.45));
        assert_eq!(paper_value(&CASES[3], Metric::Std, 1), Some(0.15));
        assert_eq!(paper_value(&CASES[0], Metric::Settling, 0), Some(0.75));
        assert_eq!(paper_value(&CASES[0], Metric::Max, 0), None);
        assert_eq!(paper_value(&CASES[2], Metric::TotalVariation, 0), None);
        assert_eq!(improvement(Some(2.0), Some(1.0)), Some(50.0));
        let md = markdown(&comparison());
        // Pipes inside cells are escaped, so every table row has the same 11 columns.
        for line in md.lines().filter(|l| l.starts_with("| Me")) {
            assert_eq!(line.replace("\\|", "").matches('|').count(), 12, "{line}");
        }
        assert!(md.ends_with("\n**8 of 10 claims hold**.\n"), "{md}");
        let json = json(&comparison());
        assert_eq!(
            json["cases"]["sine"]["controllers"]["PID"]["paper"]["Me, max |e| (mm)"],
            3.25
        );
        assert_eq!(
            (json["claims_held"].clone(), json["claims_decided"].clone()),
            (8.into(), 10.into())
        );
        // Where the numbers came from.
        assert!(md.starts_with("Cases `cases`, gains `gains` ("), "{md}");
        assert_eq!(json["inputs"]["gains_dir"], "gains");
        let smbc = &json["inputs"]["gains"]["PSO-SMBC"];
        assert_eq!(smbc["file"], "gains/smbc_bench.toml");
        assert_eq!(smbc["values"]["algorithm"], "smbc");
        assert_eq!(smbc["values"]["k1"], 1.5);
    }

    /// [`comparison`] with PSO-SMBC's sine run failed as `run` records it: the verdict,
    /// the reason, no metrics.
    fn comparison_with_failed_sine_smbc() -> Comparison {
        let mut c = comparison();
        let ci = CASES.iter().position(|c| c.key == "sine").unwrap();
        let e = &mut c.entries[ci * CONTENDERS.len() + 1];
        e.verdict = Verdict::ControllerFault.as_str();
        e.reason = "controller exited with status 2 | before its first heartbeat".into();
        e.metrics = None;
        c
    }

    #[test]
    fn a_failed_run_makes_its_claims_not_decidable() {
        let c = comparison_with_failed_sine_smbc();
        assert_eq!(c.failed().len(), 1);
        assert_eq!(c.failed()[0].controller, "PSO-SMBC");
        let cl = claims(&c);
        assert_eq!(cl.len(), 6 + 4);
        for cl in &cl {
            if cl.claim.starts_with("sine") {
                assert_eq!(cl.holds, None, "{cl:?}");
                assert!(
                    cl.evidence.contains(
                        "PSO-SMBC: controller_fault (controller exited with status 2 | before"
                    ),
                    "{cl:?}"
                );
                // The others' numbers are still shown.
                assert!(cl.evidence.contains("PID 3.000") || cl.evidence.contains("PID 0.500"));
                assert!(cl.evidence.contains("PSO-NNDO-SMBC 1.000"), "{cl:?}");
            } else {
                assert!(cl.holds.is_some(), "{cl:?}");
            }
        }
        // The other cases are decided as without the failure.
        let other = |c: &Comparison| -> Vec<Claim> {
            claims(c)
                .into_iter()
                .filter(|c| !c.claim.starts_with("sine"))
                .collect()
        };
        assert_eq!(other(&c), other(&comparison()));
    }

    #[test]
    fn a_failed_run_shows_no_number_in_the_tables() {
        let c = comparison_with_failed_sine_smbc();
        let md = markdown(&c);
        let sine = md
            .split("### ")
            .find(|s| s.starts_with("sine"))
            .expect("a sine section");
        let rows: Vec<Vec<String>> = sine
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| metric"))
            .map(|l| {
                l.replace("\\|", "/")
                    .split('|')
                    .map(|c| c.trim().to_string())
                    .collect()
            })
            .collect();
        assert_eq!(rows.len(), Metric::for_case(&CASES[2]).len(), "{sine}");
        for r in &rows {
            // ["", metric, PID paper, PID, SMBC paper, SMBC, NNDO paper, NNDO, 4 x improvement, ""]
            assert_eq!(r.len(), 13, "{r:?}");
            assert_eq!(r[5], "failed", "{r:?}");
            assert_ne!(r[3], "failed", "{r:?}");
            assert_ne!(r[7], "failed", "{r:?}");
            // Measured improvements that involve the failed run: none.
            assert_eq!((r[9].as_str(), r[11].as_str()), ("—", "—"), "{r:?}");
        }
        assert!(
            sine.contains("Failed, not comparable: PSO-SMBC: controller_fault (controller exited"),
            "{sine}"
        );
        // Only the failed case's table has "failed" cells.
        assert_eq!(md.matches("| failed |").count(), rows.len(), "{md}");
        let claim_rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| sine: ")).collect();
        assert_eq!(claim_rows.len(), 4, "{md}");
        for l in &claim_rows {
            assert!(l.contains(" | n/a | "), "{l}");
            // The reason's pipe is escaped: the row keeps its 3 columns.
            assert_eq!(l.replace("\\|", "").matches('|').count(), 4, "{l}");
        }

        let json = json(&c);
        let e = &json["cases"]["sine"]["controllers"]["PSO-SMBC"];
        assert_eq!(e["verdict"], "controller_fault");
        for f in [
            "max_abs_error_mm",
            "mean_abs_error_mm",
            "std_error_mm",
            "rmse_mm",
            "input_total_variation",
            "samples",
        ] {
            assert!(e[f].is_null(), "{f}: {}", e[f]);
        }
        assert!(json["cases"]["sine"]["controllers"]["PID"]["max_abs_error_mm"].is_number());
        let holds: Vec<&serde_json::Value> = json["claims"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["claim"].as_str().unwrap().starts_with("sine"))
            .map(|c| &c["holds"])
            .collect();
        assert_eq!(holds.len(), 4);
        assert!(holds.iter().all(|h| h.is_null()), "{holds:?}");
        // The sine's 4 claims are not decidable; of the other 6, the ramp's std fails.
        assert_eq!(
            (json["claims_held"].clone(), json["claims_decided"].clone()),
            (5.into(), 6.into())
        );
        assert!(
            markdown(&c).ends_with("**5 of 10 claims hold** (4 not decidable: a run failed).\n"),
            "{}",
            markdown(&c)
        );
    }
}
