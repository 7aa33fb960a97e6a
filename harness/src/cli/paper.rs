//! `hil paper`: the paper's comparison reproduced (the work is in `harness::paper`).

use std::path::PathBuf;

use harness::paper::{self, PaperError, PaperSpec, files};

use super::signals::Stop;
use super::{Classify, CliResult, Exit, Failure};

/// `hil paper`'s exit codes (its `--help`).
pub(super) const EXIT_CODES: &str = "\
Exit codes:
  0  every run completed (comparison.md and comparison.json written)
  1  a run failed (controller fault): both files are written, its metrics read \"failed\"
     (null in the JSON) and the claims on its case \"n/a\"; or an I/O error
  2  invalid input (arguments, a case file, a gains file missing or invalid)
  4  a run could not be carried out (e.g. the controller could not be started)
  130  aborted by SIGINT/SIGTERM";

/// `hil paper` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory (default runs/paper-<UTC timestamp>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Parallel runs (default: all cores).
    #[arg(short = 'j', long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Directory of the four cases (step_extend, step_retract, sine, ramp .toml).
    #[arg(long, value_name = "DIR", default_value = "fixtures/paper")]
    pub cases: PathBuf,
    /// Directory of pid_bench.toml, smbc_bench.toml, nndo_smbc_bench.toml.
    #[arg(long, value_name = "DIR", default_value = "fixtures/gains")]
    pub gains_dir: PathBuf,
    /// Cap every case's simulated duration, s (shortened runs).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
}

/// Runs `hil paper`.
pub fn run(a: Args) -> CliResult {
    let stop = Stop::install().internal()?;
    if let Some(d) = a.duration.filter(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(Failure::input(format!("--duration: must be > 0, got {d}")));
    }
    let jobs = match a.jobs {
        Some(0) => return Err(Failure::input("-j: must be at least 1")),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| hil_engine::runner::default_out_dir("paper"));
    hil_engine::scenario::check_out_dir(&out).input()?;
    let spec = PaperSpec {
        cases_dir: a.cases,
        gains_dir: a.gains_dir,
        out_dir: out.clone(),
        jobs,
        max_duration: a.duration,
    };
    eprintln!(
        "hil: running {} cases x {} controllers, {jobs} in parallel, into {}",
        paper::CASES.len(),
        paper::CONTENDERS.len(),
        out.display()
    );
    let comparison = paper::run(&spec, Some(stop.flag())).map_err(|e| {
        let exit = match &e {
            PaperError::Aborted => Exit::Verdict(130),
            PaperError::Run { .. } => Exit::Internal,
            PaperError::Io { .. } => Exit::Runtime,
            _ => Exit::Input,
        };
        Failure {
            exit,
            error: e.into(),
        }
    })?;
    paper::write(&comparison, &out).runtime()?;
    print!("{}", paper::markdown(&comparison));
    println!(
        "wrote {} and {} in {}",
        files::MARKDOWN,
        files::JSON,
        out.display()
    );
    let failed = comparison.failed();
    if let Some(first) = failed.first() {
        return Err(Failure {
            exit: Exit::Verdict(1),
            error: anyhow::anyhow!(
                "{} of {} runs failed, the claims on their cases are n/a; e.g. {} on {}: {} (see {})",
                failed.len(),
                comparison.entries.len(),
                first.controller,
                first.case,
                first.failure().unwrap_or_default(),
                first.run_dir.display()
            ),
        });
    }
    Ok(())
}
