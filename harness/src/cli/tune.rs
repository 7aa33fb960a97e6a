//! `hil tune SCENARIO --gains START.toml`: PSO over a controller's gains, one lockstep
//! run per particle (the work is in `harness::tune`).

use std::path::PathBuf;

use harness::scenario::{Overrides, Scenario};
use harness::tune::{self, GainsTemplate, ParamRange, TuneError, TuneSpec, files};

use super::signals::Stop;
use super::{Classify, CliResult, Exit, Failure};

/// `hil tune` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scenario each particle is run on (TOML; see docs/scenario.md).
    pub scenario: PathBuf,
    /// Algorithm of the gains file: pid, smbc or nndo-smbc (default: the file's
    /// `algorithm` key; a file without one is a generic controller's table).
    #[arg(long, value_name = "NAME")]
    pub algo: Option<String>,
    /// Start gains (TOML): the template of every evaluation's gains file and the baseline.
    #[arg(long, value_name = "FILE")]
    pub gains: PathBuf,
    /// Parameters to tune, comma-separated (default: k1,k2 for smbc and nndo-smbc,
    /// kp,ki,kd for pid).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    pub params: Vec<String>,
    /// Swarm size.
    #[arg(long, default_value_t = 6)]
    pub particles: usize,
    /// Iterations (K_max).
    #[arg(long, default_value_t = 100)]
    pub iterations: usize,
    /// Search range `LO..HI` of every parameter, or `NAME=LO..HI` for one (repeatable).
    #[arg(long, value_name = "RANGE", default_value = "1..1000")]
    pub range: Vec<String>,
    /// PSO seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parallel evaluations (default: all cores).
    #[arg(short = 'j', long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Output directory (default runs/tune-<scenario>-<UTC timestamp>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Controller command line instead of the scenario's (split on spaces; `{bus}`,
    /// `{gains}`, `{algo}`, `{NAME}` are substituted).
    #[arg(long, value_name = "CMD")]
    pub controller: Option<String>,
    /// Simulated duration instead of the scenario's, s.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Keep every evaluation's run directory (in OUT/evals/).
    #[arg(long)]
    pub keep_runs: bool,
}

/// Parses the `--range` list against the tuned names.
fn ranges(specs: &[String], names: &[String]) -> CliResult<Vec<ParamRange>> {
    let mut default = (1.0, 1000.0);
    let mut per_name = Vec::new();
    for s in specs {
        match s.split_once('=') {
            Some((name, r)) => {
                let name = name.trim();
                if !names.iter().any(|n| n == name) {
                    return Err(Failure::input(format!(
                        "--range {s}: `{name}` is not a tuned parameter (tuned: {})",
                        names.join(", ")
                    )));
                }
                let r = tune::parse_range(r).map_err(|m| Failure::input(format!("--range {m}")))?;
                per_name.push((name.to_string(), r));
            }
            None => {
                default =
                    tune::parse_range(s).map_err(|m| Failure::input(format!("--range {m}")))?
            }
        }
    }
    Ok(names
        .iter()
        .map(|n| {
            let (lower, upper) = per_name
                .iter()
                .rev()
                .find(|(m, _)| m == n)
                .map_or(default, |(_, r)| *r);
            ParamRange {
                name: n.clone(),
                lower,
                upper,
            }
        })
        .collect())
}

/// Draws a progress bar with the ETA on a terminal (indicatif draws nothing elsewhere).
fn progress_bar(total: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} runs, ETA {eta}  {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

fn classify(e: TuneError) -> Failure {
    let exit = match &e {
        TuneError::Aborted => Exit::Verdict(130),
        TuneError::Io { .. } | TuneError::Plot(_) => Exit::Runtime,
        _ => Exit::Input,
    };
    Failure {
        exit,
        error: e.into(),
    }
}

/// Runs `hil tune`.
pub fn run(a: Args) -> CliResult {
    let stop = Stop::install().internal()?;
    let mut scenario = Scenario::load(&a.scenario).input()?;
    scenario
        .apply(&Overrides {
            controller: a.controller.clone(),
            duration: a.duration,
            ..Overrides::default()
        })
        .input()?;
    let template = GainsTemplate::load(&a.gains, a.algo.as_deref())
        .map_err(|e| Failure::input(format!("--gains: {e}")))?;
    let names = if a.params.is_empty() {
        template.default_params().ok_or_else(|| {
            Failure::input(format!(
                "--params: {} is not a gains file of a registered algorithm: name the \
                 parameters to tune",
                a.gains.display()
            ))
        })?
    } else {
        a.params.iter().map(|p| p.trim().to_string()).collect()
    };
    for n in &names {
        template
            .get(n)
            .map_err(|e| Failure::input(format!("--params {n}: {e}")))?;
    }
    let params = ranges(&a.range, &names)?;
    if a.particles == 0 || a.iterations == 0 {
        return Err(Failure::input(
            "--particles and --iterations must be at least 1",
        ));
    }
    let jobs = match a.jobs {
        Some(0) => return Err(Failure::input("-j: must be at least 1")),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let out = a.out.clone().unwrap_or_else(|| {
        harness::runner::default_out_dir(&format!("tune-{}", scenario.file.name))
    });
    harness::scenario::check_out_dir(&out).input()?;
    let spec = TuneSpec {
        scenario,
        template,
        params,
        particles: a.particles,
        iterations: a.iterations,
        seed: a.seed,
        jobs,
        out_dir: out.clone(),
        keep_runs: a.keep_runs,
    };
    let total = a.particles * a.iterations;
    eprintln!(
        "hil: tuning {} of {} on {}: {} particles x {} iterations = {} runs, {} in parallel, into {}",
        names.join(","),
        spec.template
            .algorithm()
            .map_or("the controller", |x| x.name()),
        spec.scenario.file.name,
        a.particles,
        a.iterations,
        total,
        jobs.min(a.particles),
        out.display()
    );
    let bar = progress_bar(total);
    let on_progress = |p: tune::Progress| {
        bar.set_position(p.done as u64);
        bar.set_message(format!("best ITAE {:.4e}", p.best_fitness));
    };
    let outcome = tune::tune(&spec, Some(stop.flag()), Some(&on_progress));
    bar.finish_and_clear();
    let outcome = outcome.map_err(classify)?;
    tune::write_outputs(&spec, &outcome).map_err(classify)?;
    let fmt = |v: &[f64]| {
        names
            .iter()
            .zip(v)
            .map(|(n, x)| format!("{n} = {x:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let penalised: usize = outcome.history.iter().map(|h| h.penalised).sum();
    println!(
        "start: {}  ITAE {:.6e} m s^2",
        fmt(&outcome.start.values),
        outcome.start.fitness
    );
    println!(
        "best:  {}  ITAE {:.6e} m s^2 ({:+.1} %)",
        fmt(&outcome.best_values),
        outcome.best_fitness,
        -100.0 * (outcome.start.fitness - outcome.best_fitness) / outcome.start.fitness
    );
    println!(
        "{} runs in {:.1} s ({penalised} penalised); wrote {}, {}, {}, {}, {} in {}",
        outcome.evaluations.len(),
        outcome.wall_time_s,
        files::BEST_GAINS,
        files::CONVERGENCE_CSV,
        files::CONVERGENCE_SVG,
        files::EVALUATIONS_CSV,
        files::SUMMARY_JSON,
        out.display()
    );
    if outcome.best_fitness > outcome.start.fitness {
        eprintln!(
            "hil: warning: the swarm found nothing better than the start gains (widen --range \
             or add --iterations)"
        );
    }
    Ok(())
}
