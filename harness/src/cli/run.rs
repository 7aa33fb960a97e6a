//! `hil run SCENARIO`: check, run (lockstep or real time, any bus), report, exit with the
//! verdict.

use std::path::PathBuf;

use harness::report;
use hil_engine::realtime;
use hil_engine::runner::{self, RunError, RunOptions};
use hil_engine::scenario::{Mode, Overrides, Scenario};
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
    /// Bus instead of the scenario's: `virtual:` (fresh private bus), `virtual:NAME`
    /// (hosted by this run under that name), or `socketcan:IFACE` (a kernel interface the
    /// run and the controller join, e.g. vcan0).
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
    /// Mode instead of the scenario's: `lockstep` (virtual time, waits for the
    /// controller) or `realtime` (wall-clock deadlines; see docs/realtime.md).
    #[arg(long, value_name = "MODE")]
    pub mode: Option<String>,
    // The real-time flags override the scenario's `[realtime]` table field by field; a
    // flag not given leaves the file's value (or the default) in force.
    /// Real time: spin this long before each deadline instead of sleeping, µs, at most
    /// half the period [default: 1000].
    #[arg(long, value_name = "US")]
    pub spin_us: Option<u64>,
    /// Real time: SCHED_FIFO priority of the harness (1-99), or `none` (normal scheduler)
    /// [default: 80].
    #[arg(long, value_name = "N|none", value_parser = priority)]
    pub rt_priority: Option<Opt<i32>>,
    /// Real time: CPU to pin the harness to, or `none` [default: the last CPU it may use].
    #[arg(long, value_name = "N|none", value_parser = cpu)]
    pub cpu: Option<Opt<usize>>,
    /// Real time: CPU to pin the controller to, or `none` [default: the CPU before the
    /// harness's; none on a one-CPU machine].
    #[arg(long, value_name = "N|none", value_parser = cpu)]
    pub controller_cpu: Option<Opt<usize>>,
    /// Real time: SCHED_FIFO priority of the controller process (1-99), or `none` (it keeps
    /// the normal scheduler) [default: 70].
    #[arg(long, value_name = "N|none", value_parser = priority)]
    pub controller_rt_priority: Option<Opt<i32>>,
    /// Real time: do not lock memory (mlockall).
    #[arg(long)]
    pub no_mlock: bool,
    #[arg(long, value_name = "SINK", num_args = 0..=1, default_missing_value = "save",
          action = clap::ArgAction::Append, help = super::rerun::HELP)]
    pub rerun: Vec<String>,
}

/// A value or `none`.
#[derive(Debug, Clone, Copy)]
pub struct Opt<T>(Option<T>);

fn none_or<T: std::str::FromStr>(s: &str) -> Result<Opt<T>, String> {
    if s == "none" {
        return Ok(Opt(None));
    }
    s.parse()
        .map(|v| Opt(Some(v)))
        .map_err(|_| format!("`{s}`: expected a number or `none`"))
}

fn priority(s: &str) -> Result<Opt<i32>, String> {
    let p = none_or::<i32>(s)?;
    match p.0 {
        Some(v) if !realtime::PRIORITIES.contains(&v) => Err(format!(
            "`{s}`: SCHED_FIFO priorities are 1 to 99 (or `none`)"
        )),
        _ => Ok(p),
    }
}

fn cpu(s: &str) -> Result<Opt<usize>, String> {
    none_or::<usize>(s)
}

impl Args {
    /// The real-time settings these flags ask for (those not given: unset).
    fn realtime(&self) -> realtime::Settings {
        realtime::Settings {
            spin_us: self.spin_us,
            rt_priority: self.rt_priority.map(|p| p.0),
            cpu: self.cpu.map(|c| c.0),
            controller_cpu: self.controller_cpu.map(|c| c.0),
            controller_rt_priority: self.controller_rt_priority.map(|p| p.0),
            mlock: self.no_mlock.then_some(false),
        }
    }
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
        None => {}
        Some("lockstep") => scenario.file.mode = Mode::Lockstep,
        Some("realtime") => scenario.file.mode = Mode::Realtime,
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
        "hil: running {} ({} ticks of {} s, {} on {}) into {}",
        prepared.scenario.file.name,
        prepared.scenario.ticks(),
        prepared.scenario.file.period,
        prepared.scenario.file.mode.as_str(),
        prepared.scenario.file.bus,
        out.display()
    );
    // The flags over the scenario's `[realtime]`, the defaults under both.
    let rt = a
        .realtime()
        .over(prepared.scenario.file.realtime.settings())
        .options();
    // Opened before the run: an unwritable recording is refused before anything starts.
    let live = super::rerun::Live::start(&a.rerun, &prepared, &out)?;
    let progress = Progress::new();
    let on_tick = |done: u64, total: u64| progress.tick(done, total);
    let result = runner::run_with(
        prepared,
        &RunOptions {
            stop: Some(stop.flag()),
            progress: Some(&on_tick),
            observer: live.as_ref().map(|l| l.observer()),
        },
        &rt,
    );
    progress.finish();
    let mut outcome = match result {
        Ok(o) => o,
        // Not startable under the preload library (a static binary, no library, a kernel
        // bus): the scenario asks for what cannot be, nothing was started.
        Err(e @ RunError::Supervise(hil_engine::supervise::SuperviseError::Preload(_))) => {
            return Err(e).input();
        }
        Err(e @ RunError::Supervise(_)) => {
            return Err(Failure {
                exit: Exit::ControllerFault,
                error: e.into(),
            });
        }
        // The bus named cannot be opened (no such interface, no CAN in the kernel, a
        // virtual bus name in use): the input names something that is not there, like a
        // controller program that does not exist. Nothing was started.
        Err(e @ RunError::Bus(_)) => return Err(e).input(),
        Err(e) => return Err(e).internal(),
    };
    if let Some(live) = live {
        live.finish(&mut outcome.report);
    }
    report::write(&outcome).internal()?;
    print!("{}", report::summary(&outcome));
    let report = &outcome.report;
    if let Some(rt) = &report.realtime {
        print!(
            "{}",
            rt.summary(report.can.deadline_misses, &report.can.latency_us)
        );
    }
    match report.verdict.exit_code() {
        0 => Ok(()),
        code => Err(Failure {
            exit: Exit::Verdict(code),
            error: anyhow::anyhow!("verdict {}: {}", report.verdict.as_str(), report.reason),
        }),
    }
}
