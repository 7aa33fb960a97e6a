//! `hil run SCENARIO`: check, run in lockstep, report, exit with the verdict.

use std::path::PathBuf;

use harness::report;
use harness::runner::{self, RunError, RunOptions};
use harness::scenario::{Overrides, Scenario};
use plant_models::Registry;

use super::signals::Stop;
use super::{Classify, CliResult, Exit, Failure};

/// `hil run` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scenario file (TOML; see docs/scenario.md).
    pub scenario: PathBuf,
    /// Controller command line instead of the scenario's (split on spaces; `{bus}` is
    /// replaced by the bus string).
    #[arg(long, value_name = "CMD")]
    pub controller: Option<String>,
    /// Bus instead of the scenario's: `virtual:` (fresh private bus) or `virtual:NAME`.
    #[arg(long, value_name = "BUS")]
    pub bus: Option<String>,
    /// Run directory (default runs/<scenario>-<UTC timestamp>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed instead of the scenario's.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Simulated duration instead of the scenario's, s.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Mode instead of the scenario's: `lockstep` or `realtime` (real time is not
    /// implemented yet and is refused as invalid input).
    #[arg(long, value_name = "MODE")]
    pub mode: Option<String>,
}

/// A progress bar on stderr that appears only when a run has taken more than a couple of
/// seconds of wall time, and only on a terminal (indicatif draws nothing elsewhere), so
/// short runs, CI logs and tests stay clean.
struct Progress {
    start: std::time::Instant,
    bar: std::cell::OnceCell<indicatif::ProgressBar>,
}

impl Progress {
    const AFTER: std::time::Duration = std::time::Duration::from_secs(2);

    fn new() -> Self {
        Progress {
            start: std::time::Instant::now(),
            bar: std::cell::OnceCell::new(),
        }
    }

    fn tick(&self, done: u64, total: u64) {
        // Checking the clock every tick would cost more than the bar is worth.
        if !done.is_multiple_of(256) && done != total {
            return;
        }
        if self.bar.get().is_none() && self.start.elapsed() < Self::AFTER {
            return;
        }
        let bar = self.bar.get_or_init(|| {
            let b = indicatif::ProgressBar::new(total).with_elapsed(self.start.elapsed());
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} ticks, ETA {eta}",
            ) {
                b.set_style(style.progress_chars("=> "));
            }
            // The rate (and so the ETA) counts from here, not from a jump from 0.
            b.set_position(done);
            b.reset_eta();
            b
        });
        bar.set_position(done);
    }

    fn finish(&self) {
        if let Some(b) = self.bar.get() {
            b.finish_and_clear();
        }
    }
}

/// Runs `hil run`. The verdict's exit code is returned as an error class when it is not
/// a pass, after the summary has been printed.
pub fn run(a: Args) -> CliResult {
    let stop = Stop::install().internal()?;
    let mut scenario = Scenario::load(&a.scenario).input()?;
    match a.mode.as_deref() {
        None | Some("lockstep") => {}
        Some("realtime") => {
            return Err(Failure::input(
                "--mode realtime: real-time mode is not implemented yet; use lockstep",
            ));
        }
        Some(other) => {
            return Err(Failure::input(format!(
                "--mode {other}: unknown mode; valid: lockstep, realtime"
            )));
        }
    }
    scenario
        .apply(&Overrides {
            controller: a.controller.clone(),
            bus: a.bus.clone(),
            seed: a.seed,
            duration: a.duration,
        })
        .input()?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| runner::default_out_dir(&scenario.file.name));
    let prepared = scenario
        .prepare(&Registry::with_builtins(), &out, a.controller.is_some())
        .input()?;
    eprintln!(
        "hil: running {} ({} ticks of {} s) into {}",
        prepared.scenario.file.name,
        prepared.scenario.ticks(),
        prepared.scenario.file.period,
        out.display()
    );
    let progress = Progress::new();
    let on_tick = |done: u64, total: u64| progress.tick(done, total);
    let result = runner::run(
        prepared,
        &RunOptions {
            stop: Some(stop.flag()),
            progress: Some(&on_tick),
        },
    );
    progress.finish();
    let report = match result {
        Ok(r) => r,
        Err(e @ RunError::Supervise(_)) => {
            return Err(Failure {
                exit: Exit::ControllerFault,
                error: e.into(),
            });
        }
        Err(e) => return Err(e).internal(),
    };
    report::write(&report, &out).internal()?;
    print!("{}", report::summary(&report));
    match report.verdict.exit_code() {
        0 => Ok(()),
        code => Err(Failure {
            exit: Exit::Verdict(code),
            error: anyhow::anyhow!("verdict {}: {}", report.verdict.as_str(), report.reason),
        }),
    }
}
