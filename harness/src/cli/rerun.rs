//! `--rerun SINK` of `hil run` and `hil view` (docs/rerun.md). Without the `rerun` cargo
//! feature the flag is still there and says so.

use std::cell::RefCell;
use std::path::Path;

use hil_engine::record::Observer;
use hil_engine::report::Report;
#[cfg(feature = "rerun")]
use hil_engine::report::RerunSinkReport;
use hil_engine::scenario::Prepared;

use super::{CliResult, Failure};

/// The help of `--rerun`.
pub const HELP: &str = "Record for the rerun viewer: `spawn` (start a viewer), `connect[=URL]` \
(a running viewer, default rerun+http://127.0.0.1:9876/proxy), `save[=FILE.rrd]` (default: \
recording.rrd in the run directory; also the flag without a value). Repeat for several.";

/// Prints how each destination did.
#[cfg(feature = "rerun")]
pub fn print_reports(reports: &[RerunSinkReport]) {
    for r in reports {
        let state = match (&r.error, r.complete) {
            (None, true) => "complete".to_string(),
            (e, _) => {
                let mut s = String::new();
                if r.batches_dropped > 0 {
                    s += &format!(
                        "{} of {} batches dropped ({} ticks); ",
                        r.batches_dropped,
                        r.batches_sent + r.batches_dropped,
                        r.ticks_dropped
                    );
                }
                s + e.as_deref().unwrap_or("incomplete")
            }
        };
        eprintln!("hil: rerun {}: {state}", r.sink);
    }
}

#[cfg(feature = "rerun")]
mod on {
    use super::*;
    use harness::view::{self, LiveCell, RunRecording};
    use hil_rerun::SinkSpec;

    /// Parses `--rerun` values (exit 2 on a bad one).
    pub fn parse(values: &[String]) -> CliResult<Vec<SinkSpec>> {
        values
            .iter()
            .map(|v| v.parse::<SinkSpec>().map_err(Failure::input))
            .collect()
    }

    /// A live recording of a run.
    pub struct Live(LiveCell);

    impl Live {
        /// Opens the sinks for `prepared` (before it runs): an unwritable file is exit 2.
        pub fn start(
            values: &[String],
            prepared: &Prepared,
            out: &Path,
        ) -> CliResult<Option<Live>> {
            let sinks = parse(values)?;
            if sinks.is_empty() {
                return Ok(None);
            }
            let layout = view::layout_of(prepared).map_err(Failure::input)?;
            let rec =
                RunRecording::start(&sinks, out, &layout, view::files_wait(&prepared.scenario))
                    .map_err(Failure::input)?;
            Ok(Some(Live(RefCell::new(rec))))
        }

        /// What the runner shows everything to.
        pub fn observer(&self) -> &RefCell<dyn Observer + '_> {
            &self.0
        }

        /// Ends the recording with the run's verdict and puts how it went into the report.
        pub fn finish(self, report: &mut Report) {
            report.rerun = self.0.into_inner().finish(report);
            print_reports(&report.rerun);
        }
    }
}

#[cfg(not(feature = "rerun"))]
mod on {
    use super::*;

    fn unsupported(values: &[String]) -> CliResult<()> {
        match values.is_empty() {
            true => Ok(()),
            false => Err(Failure::input(
                "--rerun: this hil was built without rerun support (cargo feature `rerun`)",
            )),
        }
    }

    /// Never made: the flag is refused.
    pub enum Live {}

    impl Live {
        /// Refuses `--rerun`.
        pub fn start(values: &[String], _: &Prepared, _: &Path) -> CliResult<Option<Live>> {
            unsupported(values).map(|()| None)
        }
        /// Unreachable.
        pub fn observer(&self) -> &RefCell<dyn Observer + '_> {
            match *self {}
        }
        /// Unreachable.
        pub fn finish(self, _: &mut Report) {
            match self {}
        }
    }

    /// `hil view` without the feature.
    pub fn view(_: &Path, _: &[String]) -> CliResult {
        Err(Failure::input(
            "hil view: this hil was built without rerun support (cargo feature `rerun`)",
        ))
    }
}

pub use on::*;

/// `hil view RUN_DIR [--rerun SINK]...`.
#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    /// A finished run's directory (report.json, signals.csv, timing.csv, bus.log).
    pub run_dir: std::path::PathBuf,
    #[arg(long, value_name = "SINK", num_args = 0..=1, default_missing_value = "save",
          action = clap::ArgAction::Append, help = HELP)]
    pub rerun: Vec<String>,
}

/// Runs `hil view`: the recording of a finished run, without running it again.
pub fn view(a: ViewArgs) -> CliResult {
    #[cfg(feature = "rerun")]
    {
        use super::Classify;
        if !a.run_dir.is_dir() {
            return Err(Failure::input(format!(
                "hil view: no such run directory {}",
                a.run_dir.display()
            )));
        }
        let mut sinks = parse(&a.rerun)?;
        if sinks.is_empty() {
            sinks.push(hil_rerun::SinkSpec::Save(None));
        }
        let started = std::time::Instant::now();
        let reports = harness::view::rebuild(&a.run_dir, &sinks).input()?;
        print_reports(&reports);
        for s in &sinks {
            if let Some(p) = s.save_path(&a.run_dir) {
                println!(
                    "{} ({:.2} s; open it with `rerun {}`)",
                    p.display(),
                    started.elapsed().as_secs_f64(),
                    p.display()
                );
            }
        }
        match reports.iter().all(|r| r.complete) {
            true => Ok(()),
            false => Err(Failure {
                exit: super::Exit::Runtime,
                error: anyhow::anyhow!("not every recording is complete"),
            }),
        }
    }
    #[cfg(not(feature = "rerun"))]
    on::view(&a.run_dir, &a.rerun)
}
