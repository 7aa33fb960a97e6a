//! `hil tune SCENARIO [SCENARIO ...] --gains START.toml`: PSO over a controller's gains,
//! one lockstep run per particle and scenario (the work is in `harness::tune`).

use std::fmt::Write as _;
use std::path::PathBuf;

use harness::tune::{self, GainsTemplate, ParamRange, TuneError, TuneSpec, files};
use hil_engine::scenario::{Overrides, Scenario};

use super::signals::Stop;
use super::{Classify, CliResult, Exit, Failure};

/// `hil tune` arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scenarios each particle is run on (TOML; see docs/scenario.md): one or more,
    /// all running the same controller.
    #[arg(required = true, value_name = "SCENARIO")]
    pub scenarios: Vec<PathBuf>,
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
    /// Weight W of the valve command's total variation in the fitness (finite, >= 0).
    /// With 0 and one scenario the fitness is the paper's ITAE; otherwise it is
    /// J = sum over scenarios of ITAE/ITAE(start) + W TV/TV(start).
    #[arg(
        long,
        value_name = "W",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub tv_weight: f64,
    /// Swarm size.
    #[arg(long, default_value_t = 6)]
    pub particles: usize,
    /// Iterations (K_max).
    #[arg(long, default_value_t = 100)]
    pub iterations: usize,
    /// Search range `LO..HI` of every parameter, or `NAME=LO..HI` for one (repeatable);
    /// `:log` after it (`ki=1..1e6:log`, LO > 0) searches the parameter's logarithm.
    #[arg(long, value_name = "RANGE", default_value = "1..1000")]
    pub range: Vec<String>,
    /// PSO seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Parallel runs (default: all cores).
    #[arg(short = 'j', long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Output directory (default runs/tune-NAME[+NAME...]-TIMESTAMP: the scenarios' names, UTC).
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
    let mut default = (1.0, 1000.0, tune::Scale::Linear);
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
            let (lower, upper, scale) = per_name
                .iter()
                .rev()
                .find(|(m, _)| m == n)
                .map_or(default, |(_, r)| *r);
            ParamRange {
                name: n.clone(),
                lower,
                upper,
                scale,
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

/// The per-scenario ITAE and TV of the start gains and the best, one line per scenario.
fn case_table(start: &tune::Evaluation, best: &tune::Evaluation) -> String {
    let num = |x: Option<f64>, f: fn(f64) -> String| x.map_or_else(|| "-".to_string(), f);
    let width = start
        .cases
        .iter()
        .map(|c| c.scenario.len())
        .chain([8])
        .max()
        .unwrap_or(8);
    let mut s = format!(
        "  {:width$}  {:>28}  {:>24}\n",
        "scenario", "ITAE start -> best (m s^2)", "TV start -> best (V)"
    );
    for (a, b) in start.cases.iter().zip(&best.cases) {
        let itae = |x| num(x, |v| format!("{v:.4e}"));
        let tv = |x| num(x, |v| format!("{v:.1}"));
        let _ = writeln!(
            s,
            "  {:width$}  {:>28}  {:>24}",
            a.scenario,
            format!("{} -> {}", itae(a.itae), itae(b.itae)),
            format!("{} -> {}", tv(a.tv), tv(b.tv)),
        );
    }
    s
}

/// Runs `hil tune`.
pub fn run(a: Args) -> CliResult {
    let stop = Stop::install().internal()?;
    // Each scenario is checked alone here (its errors name its file);
    // `TuneSpec::check` checks them against each other.
    let overrides = Overrides {
        controller: a.controller.clone(),
        duration: a.duration,
        ..Overrides::default()
    };
    let scenarios = a
        .scenarios
        .iter()
        .map(|path| {
            let mut s = Scenario::load(path)?;
            s.apply(&overrides)?;
            Ok(s)
        })
        .collect::<Result<Vec<Scenario>, hil_engine::scenario::ScenarioError>>()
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
    let joined = scenarios
        .iter()
        .map(|s| s.file.name.as_str())
        .collect::<Vec<_>>()
        .join("+");
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| hil_engine::runner::default_out_dir(&format!("tune-{joined}")));
    let spec = TuneSpec {
        scenarios,
        template,
        params,
        tv_weight: a.tv_weight,
        particles: a.particles,
        iterations: a.iterations,
        seed: a.seed,
        jobs,
        out_dir: out.clone(),
        keep_runs: a.keep_runs,
    };
    spec.check().map_err(classify)?;
    hil_engine::scenario::check_out_dir(&out).input()?;
    let n = spec.scenarios.len();
    let total = a.particles * a.iterations * n;
    eprintln!(
        "hil: tuning {} of {} on {joined}: {} particles x {} iterations{} = {} runs, {} in \
         parallel, into {}",
        names.join(","),
        spec.template
            .algorithm()
            .map_or("the controller", |x| x.name()),
        a.particles,
        a.iterations,
        if n > 1 {
            format!(" x {n} scenarios")
        } else {
            String::new()
        },
        total,
        jobs.min(a.particles * n),
        out.display()
    );
    let fitness_name = if tune::Objective::is_itae(n, a.tv_weight) {
        "ITAE"
    } else {
        "J"
    };
    let bar = progress_bar(total);
    let on_progress = |p: tune::Progress| {
        bar.set_position(p.done as u64);
        bar.set_message(format!("best {fitness_name} {:.4e}", p.best_fitness));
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
    let fitness = |f: f64| match outcome.objective {
        tune::Objective::Itae => format!("ITAE {f:.6e} m s^2"),
        tune::Objective::Normalised { .. } => format!("J {f:.6} (tv weight {})", a.tv_weight),
    };
    println!(
        "start: {}  {}",
        fmt(&outcome.start.values),
        fitness(outcome.start.fitness)
    );
    println!(
        "best:  {}  {} ({:+.1} %)",
        fmt(&outcome.best_values),
        fitness(outcome.best_fitness),
        -100.0 * (outcome.start.fitness - outcome.best_fitness) / outcome.start.fitness
    );
    print!("{}", case_table(&outcome.start, &outcome.best));
    println!(
        "{} runs in {:.1} s ({penalised} penalised); wrote {}, {}, {}, {}, {} in {}",
        outcome.evaluations.len() * n,
        outcome.wall_time_s,
        files::BEST_GAINS,
        files::CONVERGENCE_CSV,
        files::CONVERGENCE_SVG,
        files::EVALUATIONS_CSV,
        files::SUMMARY_JSON,
        out.display()
    );
    if outcome.start_kept {
        eprintln!(
            "hil: warning: the swarm found nothing better than the start gains (its best: {}); \
             {} holds the start gains (widen --range, or add --particles or --iterations)",
            fitness(outcome.swarm_best_fitness),
            files::BEST_GAINS
        );
    }
    Ok(())
}
