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
}

/// Runs `hil run`. The verdict's exit code is returned as an error class when it is not
/// a pass, after the summary has been printed.
pub fn run(a: Args) -> CliResult {
    let stop = Stop::install().internal()?;
    let mut scenario = Scenario::load(&a.scenario).input()?;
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
    let report = match runner::run(
        prepared,
        &RunOptions {
            stop: Some(stop.flag()),
        },
    ) {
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
