//! The runs of the comparison: the gains files and the cases checked before anything
//! starts, every case run with every contender on a bounded pool, each run's report
//! reduced to an [`Entry`]; and each case's title, from the reference its file holds.
//!
//! Why everything is prepared first: a bad gains file or case is the user's input (exit
//! 2, naming the file and the field), found in a second, not after eleven runs.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use controllers::{Gains, GainsError};
use plant_models::Registry;
use serde::Serialize;

use crate::report;
use crate::tune::command::{CommandError, Substitution, substitute};
use hil_engine::metrics::TrackingMetrics;
use hil_engine::report::Verdict;
use hil_engine::runner::{self, RunError, RunOptions};
use hil_engine::scenario::{Overrides, Reference, Scenario, ScenarioError};

use super::{CASES, CONTENDERS, CYLINDER, Metric};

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
    /// Each case's title: what its file's reference is ([`case_title`]).
    pub titles: Vec<String>,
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

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> PaperError + '_ {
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
    let mut titles = Vec::new();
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
        let reference = scenario.file.reference.get(CYLINDER);
        titles.push(case_title(reference));
        let step = reference.and_then(|r| r.single_step());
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
            Verdict::ControllerFault | Verdict::InternalError => None,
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
        titles,
        inputs: Inputs {
            cases_dir: spec.cases_dir.clone(),
            gains_dir: spec.gains_dir.clone(),
            gains: tables,
        },
    })
}

/// The title of a case whose file gives the bucket `reference`: its kind and the
/// parameters that set its size and speed, in the paper's words and units
/// (`step, extending 0 -> 100 mm`, `sine 125 mm, 0.325 Hz`, `ramp 0.01 m/s`).
pub fn case_title(reference: Option<&Reference>) -> String {
    let mm = |m: f64| num(m * 1e3);
    let Some(r) = reference else {
        return format!("no reference for the {CYLINDER} cylinder");
    };
    match r {
        Reference::Step(s) => {
            let way = match s.to.partial_cmp(&s.from) {
                Some(std::cmp::Ordering::Greater) => "extending",
                Some(std::cmp::Ordering::Less) => "retracting",
                _ => "holding",
            };
            format!("step, {way} {} -> {} mm", mm(s.from), mm(s.to))
        }
        Reference::MultiStep(m) => {
            format!("multi-step from {} mm, {} steps", mm(m.from), m.steps.len())
        }
        Reference::Sine(s) => format!("sine {} mm, {} Hz", mm(s.amplitude), num(s.freq_hz)),
        Reference::Ramp(r) => format!("ramp {} m/s", num(r.slope)),
        Reference::Smooth(s) => format!(
            "smooth {} -> {} mm in {} s",
            mm(s.from),
            mm(s.to),
            num(s.duration)
        ),
        Reference::Chirp(c) => format!(
            "chirp {} mm, {} -> {} Hz",
            mm(c.amplitude),
            num(c.f0_hz),
            num(c.f1_hz)
        ),
        Reference::Triangle(t) => format!(
            "triangle {} -> {} mm, {} s",
            mm(t.from),
            mm(t.to),
            num(t.period_s)
        ),
        Reference::Trapezoid(t) => format!("trapezoid {} -> {} mm", mm(t.from), mm(t.to)),
        Reference::Csv(c) => format!("trajectory {}", c.file.display()),
    }
}

/// `x` with at most 6 decimals and no trailing zeros: `110`, `0.325` (`0.11 * 1e3` is
/// 110.00000000000001).
fn num(x: f64) -> String {
    let s = format!("{x:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference(toml: &str) -> Reference {
        toml::from_str(toml).unwrap()
    }

    /// The paper's four cases get the paper's descriptions, from their files' values.
    #[test]
    fn the_paper_cases_are_titled_from_their_files() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/paper");
        let titles: Vec<String> = CASES
            .iter()
            .map(|c| {
                let s = Scenario::load(&dir.join(format!("{}.toml", c.key))).unwrap();
                case_title(s.file.reference.get(CYLINDER))
            })
            .collect();
        assert_eq!(
            titles,
            [
                "step, extending 0 -> 100 mm",
                "step, retracting 110 -> 10 mm",
                "sine 125 mm, 0.325 Hz",
                "ramp 0.01 m/s",
            ]
        );
    }

    #[test]
    fn titles_say_what_the_reference_is() {
        for (toml, title) in [
            (
                "kind = \"sine\"\noffset = 0.2\namplitude = 0.1\nfreq_hz = 0.5\n",
                "sine 100 mm, 0.5 Hz",
            ),
            (
                "kind = \"step\"\nfrom = 0.05\nto = 0.05\n",
                "step, holding 50 -> 50 mm",
            ),
            (
                "kind = \"ramp\"\nfrom = 0.3\nslope = -0.02\n",
                "ramp -0.02 m/s",
            ),
            (
                "kind = \"smooth\"\nfrom = 0.0\nto = 0.25\nduration = 1.5\n",
                "smooth 0 -> 250 mm in 1.5 s",
            ),
            (
                "kind = \"csv\"\nfile = \"tune_sine_ramp.csv\"\n",
                "trajectory tune_sine_ramp.csv",
            ),
        ] {
            assert_eq!(case_title(Some(&reference(toml))), title, "{toml}");
        }
        assert_eq!(case_title(None), "no reference for the bucket cylinder");
    }
}
