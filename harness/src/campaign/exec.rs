//! Running a campaign's runs in parallel, resumably.
//!
//! Worker threads (`-j N`) take runs from a shared queue and call [`runner::run`]
//! in-process: each run hosts its own fresh private virtual bus (`virtual:` buses get a
//! unique name per run) and spawns its own controller process, so runs share nothing but
//! the CPU. Threads rather than one `hil run` process per run: a run is mostly waiting on
//! its controller, and in-process runs cost no process start-up, no re-parsing, and share
//! the stop flag directly.
//!
//! A run directory is *complete* when its `report.json` parses, its verdict is not
//! `aborted`, and its `run.json` is the planned run's (same overrides): such a run is
//! skipped on a restart. Anything else there (a run cut short by a crash or a power cut,
//! an aborted run) is deleted and the run done again.
//!
//! Stopping: the caller's stop flag (SIGINT/SIGTERM) goes into every run's
//! [`RunOptions::stop`]: the runner stops its controller's process group and reports
//! `aborted`; no new run starts.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use plant_models::Registry;
use serde::{Deserialize, Serialize};

use super::plan::{Plan, PlannedRun};
use super::results::{RunResult, report_path};
use crate::report;
use hil_engine::report::{Report, Verdict};
use hil_engine::runner::{self, RunError, RunOptions};
use hil_engine::scenario::Scenario;

/// The run's own description in its directory.
pub const RUN_FILE: &str = "run.json";
/// Written instead of a report when a run could not be carried out.
pub const ERROR_FILE: &str = "error.txt";

/// `run.json`: which run of which campaign a directory holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunFile {
    /// Campaign name.
    pub campaign: String,
    /// Campaign fingerprint.
    pub fingerprint: String,
    /// The planned run.
    pub run: PlannedRun,
}

/// What a run directory holds.
#[derive(Debug)]
pub enum Status {
    /// A complete run and its result.
    Complete(RunResult),
    /// Something, but not a complete run of this plan.
    Partial,
    /// Nothing.
    Absent,
}

/// The status of run `run`'s directory `dir`.
pub fn status(dir: &Path, run: &PlannedRun) -> Status {
    if !dir.exists() {
        return Status::Absent;
    }
    let same_run = std::fs::read_to_string(dir.join(RUN_FILE))
        .ok()
        .and_then(|t| serde_json::from_str::<RunFile>(&t).ok())
        .is_some_and(|f| f.run.id == run.id && f.run.overrides == run.overrides);
    // A report that does not parse (cut short, or of another schema) is not complete.
    let report = std::fs::read_to_string(report_path(dir))
        .ok()
        .and_then(|t| serde_json::from_str::<Report>(&t).ok());
    match report {
        Some(r) if same_run && r.verdict != Verdict::Aborted => {
            Status::Complete(RunResult::from_report(&run.id, &r))
        }
        _ => Status::Partial,
    }
}

/// Options of [`run_all`].
pub struct ExecOptions<'a> {
    /// Worker threads (at least 1).
    pub jobs: usize,
    /// Set by a signal: stop every run, start no new one.
    pub stop: Option<&'a AtomicBool>,
    /// Called when a run starts (its id).
    pub on_start: &'a (dyn Fn(&PlannedRun) + Sync),
    /// Called when a run ends.
    pub on_done: &'a (dyn Fn(&RunResult) + Sync),
}

impl std::fmt::Debug for ExecOptions<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExecOptions")
            .field("jobs", &self.jobs)
            .field("stop", &self.stop)
            .finish()
    }
}

/// Runs `todo` into `out/runs/<id>/` on `opts.jobs` threads, started in `todo`'s order;
/// returns the results of the runs that ended (aborted ones included) in `todo`'s order.
/// Once `opts.stop` is set no further run starts: those are missing from the results.
pub fn run_all(
    plan: &Plan,
    todo: &[&PlannedRun],
    out: &Path,
    opts: &ExecOptions<'_>,
) -> Vec<RunResult> {
    crate::pool::in_parallel(opts.jobs, todo.to_vec(), opts.stop, |_, run| {
        (opts.on_start)(run);
        let r = run_one(
            plan,
            run,
            &out.join(super::results::RUNS_DIR).join(&run.id),
            opts.stop,
        );
        (opts.on_done)(&r);
        r
    })
    .into_iter()
    .flatten()
    .collect()
}

/// One run: a fresh directory, the scenario built from the plan, the runner, the report.
fn run_one(plan: &Plan, run: &PlannedRun, dir: &Path, stop: Option<&AtomicBool>) -> RunResult {
    let error = |reason: String| {
        let _ = std::fs::write(dir.join(ERROR_FILE), format!("{reason}\n"));
        RunResult {
            id: run.id.clone(),
            verdict: "error".into(),
            reason,
            safe_state: false,
            metrics: Default::default(),
            wall_time_s: 0.0,
            loop_time_s: 0.0,
        }
    };
    let _ = std::fs::remove_dir_all(dir);
    if let Err(e) = std::fs::create_dir_all(dir) {
        return error(format!("cannot create {}: {e}", dir.display()));
    }
    let file = RunFile {
        campaign: plan.campaign.clone(),
        fingerprint: plan.fingerprint.clone(),
        run: run.clone(),
    };
    let mut text = serde_json::to_string_pretty(&file).unwrap_or_default();
    text.push('\n');
    if let Err(e) = std::fs::write(dir.join(RUN_FILE), text) {
        return error(format!("cannot write {RUN_FILE}: {e}"));
    }
    // The plan was checked as a whole; a failure here means the files changed since.
    let prepared = Scenario::load_with(Path::new(&plan.scenario_file), &run.overrides)
        .and_then(|s| s.prepare(&Registry::with_builtins(), dir, false));
    let prepared = match prepared {
        Ok(p) => p,
        Err(e) => return error(format!("the scenario became invalid: {e}")),
    };
    // Everything else of RunOptions at its default (lockstep; options are being added).
    #[allow(clippy::needless_update)]
    let opts = RunOptions {
        stop,
        progress: None,
        ..RunOptions::default()
    };
    match runner::run(prepared, &opts) {
        Ok(outcome) => {
            if let Err(e) = report::write(&outcome) {
                return error(e.to_string());
            }
            RunResult::from_report(&run.id, &outcome.report)
        }
        Err(e @ RunError::Supervise(_)) => error(format!("controller could not be started: {e}")),
        Err(e) => error(e.to_string()),
    }
}
