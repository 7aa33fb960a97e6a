//! `hil tune`: the paper's particle swarm optimisation of controller gains (Tao et al.
//! 2025, section 6), each particle scored by a lockstep run of a scenario.
//!
//! # Method
//!
//! The optimiser is [`controllers::Pso`] unchanged: the paper's inertia and acceleration
//! schedules, a swarm of `particles` evaluated `iterations` times (the paper: 6 x 100 =
//! 600 runs), each tuned parameter searched in its own range (the paper: 1..1000). A
//! particle's fitness is the ITAE of its run, `integral of t |e(t)| dt` over the whole run
//! with `e` the tracking error of every controlled cylinder in metres (summed over
//! cylinders) and `t` from the run's start, computed by the trapezoidal rule from the
//! run's `signals.csv` ([`itae_of_run`]) — the true rod position, as for every metric.
//!
//! # Why each evaluation is a real run
//!
//! The controller under test is a process behind CAN (any binary, not only ours), so a
//! particle is scored by exactly what `hil run` would do: its own fresh private virtual
//! bus, its own controller process and run directory. Lockstep runs are deterministic, and
//! the swarm's random stream depends only on the seed, so the same seed gives the same
//! best gains (as long as no run has a deadline miss, which would make it depend on
//! timing: the history counts them).
//!
//! # Handing the gains to the controller
//!
//! The start gains file is the template: each evaluation writes it with the tuned
//! parameters replaced (`gains.toml` in the evaluation's directory) and passes it through
//! the controller command ([`command`]: `{gains}`, `--gains FILE`, or `{NAME}` for
//! controllers that take their gains as flags). For a registered algorithm (`pid`,
//! `smbc`, `nndo-smbc`) the file is read and checked by [`controllers::Gains`] (a missing,
//! negative or NaN gain, an unknown field are refused) and the result is a gains file
//! `bench-controller --gains` loads; for any other controller the file is a plain TOML
//! table whose tuned entries must be finite non-negative numbers.
//!
//! # Failed runs
//!
//! A run that does not complete (controller crash or exit, safe-state trip, a plant that
//! cannot step) gets the finite penalty [`PENALTY`], far above the ITAE of any completed
//! run (a 0.4 m stroke held as error for 10 s gives 20 m s^2). An unstable loop that keeps
//! running is not penalised specially: its oscillation makes its ITAE large by itself.
//!
//! # Parallelism
//!
//! The swarm of one iteration is evaluated by `jobs` threads, each calling
//! [`crate::runner::run`]; iterations are sequential (PSO needs the whole swarm's fitness
//! before it moves).

pub mod command;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use controllers::{Algorithm, Gains, GainsError, Pso, PsoConfig, PsoError};
use plant_models::Registry;
use serde::Serialize;

use crate::report::Verdict;
use crate::runner::{self, RunOptions};
use crate::scenario::{Scenario, ScenarioError};

pub use command::{CommandError, Substitution, substitute};

/// Fitness of a run that did not complete, m s^2 (see the module docs).
pub const PENALTY: f64 = 1.0e6;

/// Why a tuning cannot start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// The gains file is not a valid gains file of its algorithm.
    #[error(transparent)]
    Gains(#[from] GainsError),
    /// The gains file (generic controller) lacks a usable value.
    #[error("{file}: `{field}`: {message}")]
    Template {
        /// The gains file.
        file: String,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A tuned parameter or its range is invalid.
    #[error("{flag}: {message}")]
    Param {
        /// The flag, e.g. `--params`.
        flag: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The PSO configuration is invalid.
    #[error(transparent)]
    Pso(#[from] PsoError),
    /// The scenario cannot be prepared.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The controller command does not take the gains.
    #[error(transparent)]
    Command(#[from] CommandError),
    /// The start gains' run did not complete: almost always a configuration error.
    #[error("the run with the start gains did not complete ({reason}); see {}", dir.display())]
    StartFailed {
        /// Why.
        reason: String,
        /// Its run directory (controller.stderr says more).
        dir: PathBuf,
    },
    /// A file could not be written or read.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The convergence plot could not be written.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// Stopped by SIGINT/SIGTERM.
    #[error("aborted by a signal")]
    Aborted,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TuneError + '_ {
    move |e| TuneError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The start gains, used as the template of every evaluation's gains file.
#[derive(Debug, Clone, PartialEq)]
pub enum GainsTemplate {
    /// A gains file of a registered algorithm.
    Typed(Gains),
    /// Any TOML table (a controller that is not ours).
    Generic {
        /// The table.
        table: toml::Table,
        /// The file it came from.
        source_name: String,
    },
}

impl GainsTemplate {
    /// Reads a gains file. `algorithm` (`--algo`) must be a registered name; without it, a
    /// file with an `algorithm` key is read as that algorithm's gains, and one without as
    /// a generic table.
    pub fn load(path: &Path, algorithm: Option<&str>) -> Result<Self, TuneError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let name = path.display().to_string();
        if let Some(a) = algorithm {
            let algo: Algorithm = a.parse().map_err(|e: GainsError| e.with_source(&name))?;
            return Ok(Self::Typed(Gains::from_toml_str_for(algo, &text, &name)?));
        }
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| GainsError::Syntax {
                source_name: name.clone(),
                message: e.to_string().trim().to_owned(),
            })?;
        if table.contains_key("algorithm") {
            Ok(Self::Typed(Gains::from_toml_str(&text, &name)?))
        } else {
            Ok(Self::Generic {
                table,
                source_name: name,
            })
        }
    }

    /// The algorithm, for a registered one.
    pub fn algorithm(&self) -> Option<Algorithm> {
        match self {
            Self::Typed(g) => Some(g.algorithm()),
            Self::Generic { .. } => None,
        }
    }

    /// What the paper tunes by default: `k1, k2` for the sliding-mode laws, `kp, ki, kd`
    /// for PID; a generic controller has no default.
    pub fn default_params(&self) -> Option<Vec<String>> {
        let names: &[&str] = match self.algorithm()? {
            Algorithm::Pid => &["kp", "ki", "kd"],
            Algorithm::Smbc | Algorithm::NndoSmbc => &["k1", "k2"],
        };
        Some(names.iter().map(|s| s.to_string()).collect())
    }

    /// The value of a parameter; an unknown name, or (generic) a missing, non-numeric,
    /// negative or non-finite value is an error naming the file and the field.
    pub fn get(&self, name: &str) -> Result<f64, TuneError> {
        match self {
            Self::Typed(g) => Ok(g.get(name)?),
            Self::Generic { table, source_name } => {
                let fail = |m: &str| TuneError::Template {
                    file: source_name.clone(),
                    field: name.to_string(),
                    message: m.to_string(),
                };
                let v = match table.get(name) {
                    None => return Err(fail("missing (a tuned parameter needs a start value)")),
                    Some(toml::Value::Float(x)) => *x,
                    Some(toml::Value::Integer(i)) => *i as f64,
                    Some(other) => {
                        return Err(fail(&format!(
                            "must be a number, got a {}",
                            other.type_str()
                        )));
                    }
                };
                if !v.is_finite() {
                    return Err(fail(&format!("{v}: must be a finite number")));
                }
                if v < 0.0 {
                    return Err(fail(&format!("{v}: must not be negative")));
                }
                Ok(v)
            }
        }
    }

    /// A copy with the parameters set.
    pub fn with(&self, names: &[String], values: &[f64]) -> Result<Self, TuneError> {
        let mut out = self.clone();
        for (n, v) in names.iter().zip(values) {
            match &mut out {
                Self::Typed(g) => g.set(n, *v)?,
                Self::Generic { table, .. } => {
                    table.insert(n.clone(), toml::Value::Float(*v));
                }
            }
        }
        Ok(out)
    }

    /// The gains file text.
    pub fn to_toml_string(&self) -> String {
        match self {
            Self::Typed(g) => g.to_toml_string(),
            Self::Generic { table, .. } => toml::to_string(table).expect("a table serialises"),
        }
    }
}

/// One tuned parameter and its search range.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParamRange {
    /// The gain's name (`k1`).
    pub name: String,
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
}

/// Parses `LO..HI` (e.g. `1..1000`): finite, `0 <= LO < HI` (gains are non-negative).
pub fn parse_range(text: &str) -> Result<(f64, f64), String> {
    let (lo, hi) = text
        .split_once("..")
        .ok_or_else(|| format!("`{text}`: expected LO..HI, e.g. 1..1000"))?;
    let num = |s: &str| {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{text}`: `{s}` is not a finite number"))
    };
    let (lo, hi) = (num(lo)?, num(hi)?);
    if lo >= hi {
        return Err(format!(
            "`{text}`: inverted range: the lower bound {lo} must be below the upper bound {hi}"
        ));
    }
    if lo < 0.0 {
        return Err(format!(
            "`{text}`: the lower bound {lo} is negative; gains must be >= 0"
        ));
    }
    Ok((lo, hi))
}

/// Everything a tuning needs.
#[derive(Debug, Clone)]
pub struct TuneSpec {
    /// The scenario (loaded, overrides applied).
    pub scenario: Scenario,
    /// The start gains.
    pub template: GainsTemplate,
    /// The tuned parameters (checked against the template by [`tune`]).
    pub params: Vec<ParamRange>,
    /// Swarm size (paper: 6).
    pub particles: usize,
    /// Iterations `K_max` (paper: 100).
    pub iterations: usize,
    /// PSO seed.
    pub seed: u64,
    /// Parallel evaluations.
    pub jobs: usize,
    /// Output directory; evaluations run in `<out>/evals/` (removed unless `keep_runs`),
    /// the start gains' run in `<out>/start/`.
    pub out_dir: PathBuf,
    /// Keep every evaluation's run directory.
    pub keep_runs: bool,
}

/// How an evaluation ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum EvalStatus {
    /// The run completed; its fitness is its ITAE.
    Completed,
    /// The run did not complete; its fitness is [`PENALTY`].
    Penalised(String),
}

/// One scored run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// PSO iteration (0-based); `None` for the start gains.
    pub iteration: Option<usize>,
    /// Particle index.
    pub particle: usize,
    /// The tuned parameters' values.
    pub values: Vec<f64>,
    /// Fitness: ITAE, m s^2, or the penalty.
    pub fitness: f64,
    /// How the run ended.
    pub status: EvalStatus,
    /// Deadline misses in the run (non-zero: timing-dependent, not reproducible).
    pub deadline_misses: u64,
}

/// The swarm after one iteration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IterationStats {
    /// Iteration, 0-based.
    pub iteration: usize,
    /// Best fitness found so far (non-increasing).
    pub best_fitness: f64,
    /// Mean fitness of this iteration's particles (penalties included).
    pub mean_fitness: f64,
    /// Best fitness among this iteration's particles.
    pub iteration_best_fitness: f64,
    /// Particles penalised in this iteration.
    pub penalised: usize,
    /// Deadline misses summed over this iteration's runs.
    pub deadline_misses: u64,
    /// The best parameters so far.
    pub best_values: Vec<f64>,
}

/// Progress after each evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Evaluations done (start run excluded).
    pub done: usize,
    /// Evaluations in all.
    pub total: usize,
    /// Best fitness so far among the done ones.
    pub best_fitness: f64,
}

/// The result of a tuning.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneOutcome {
    /// The tuned parameters.
    pub params: Vec<ParamRange>,
    /// The start gains' run.
    pub start: Evaluation,
    /// Best parameters found.
    pub best_values: Vec<f64>,
    /// Their fitness.
    pub best_fitness: f64,
    /// The best gains, ready to write.
    pub best_gains: GainsTemplate,
    /// Per iteration.
    pub history: Vec<IterationStats>,
    /// Every evaluation, in order.
    pub evaluations: Vec<Evaluation>,
    /// Wall time of the whole tuning, s.
    pub wall_time_s: f64,
}

/// ITAE of a finished run from its `signals.csv`: `integral t |e| dt` with `e` in metres
/// (the `<cyl>_error_mm` columns / 1000, summed over `cylinders`) and `t` from the first
/// sample. `None` if the file lacks a column or holds a non-finite value.
pub fn itae_of_run(run_dir: &Path, cylinders: &[String]) -> Result<Option<f64>, TuneError> {
    let path = run_dir.join("signals.csv");
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let Some(t_col) = col("t_s") else {
        return Ok(None);
    };
    let Some(e_cols) = cylinders
        .iter()
        .map(|c| col(&format!("{c}_error_mm")))
        .collect::<Option<Vec<usize>>>()
    else {
        return Ok(None);
    };
    let mut times = Vec::new();
    let mut errors = vec![Vec::new(); e_cols.len()];
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        let num = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok());
        let Some(t) = num(t_col) else {
            return Ok(None);
        };
        times.push(t);
        for (k, &c) in e_cols.iter().enumerate() {
            let Some(e) = num(c) else {
                return Ok(None);
            };
            errors[k].push(e * 1e-3);
        }
    }
    let mut sum = 0.0;
    for e in &errors {
        match controllers::itae(&times, e) {
            Some(v) => sum += v,
            None => return Ok(None),
        }
    }
    Ok(Some(sum))
}

struct Evaluator<'a> {
    spec: &'a TuneSpec,
    names: Vec<String>,
    cylinders: Vec<String>,
    stop: Option<&'a AtomicBool>,
}

impl Evaluator<'_> {
    /// Runs one evaluation in `dir`. Errors are the configuration's (the same for every
    /// particle) and stop the tuning; a run that ends badly is a penalised evaluation.
    fn run(
        &self,
        dir: &Path,
        iteration: Option<usize>,
        particle: usize,
        values: &[f64],
    ) -> Result<Evaluation, TuneError> {
        let spec = self.spec;
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let gains = spec.template.with(&self.names, values)?;
        let gains_path = dir.join("gains.toml");
        std::fs::write(&gains_path, gains.to_toml_string()).map_err(io_err(&gains_path))?;
        let gains_path = std::path::absolute(&gains_path).map_err(io_err(&gains_path))?;
        let named: Vec<(String, f64)> = self.names.iter().cloned().zip(values.to_vec()).collect();
        let mut scenario = spec.scenario.clone();
        scenario.file.controller.command = substitute(
            &scenario.file.controller.command,
            &Substitution {
                algorithm: spec.template.algorithm().map(Algorithm::name),
                gains: Some(&gains_path),
                values: &named,
            },
        )?;
        let run_dir = dir.join("run");
        let prepared = scenario.prepare(&Registry::with_builtins(), &run_dir, false)?;
        let result = runner::run(
            prepared,
            &RunOptions {
                stop: self.stop,
                ..RunOptions::default()
            },
        );
        let mut deadline_misses = 0;
        let status = match result {
            Ok(report) => {
                deadline_misses = report.can.deadline_misses;
                match report.verdict {
                    Verdict::Aborted => return Err(TuneError::Aborted),
                    Verdict::ControllerFault => EvalStatus::Penalised(report.reason.clone()),
                    Verdict::Pass | Verdict::Fail => EvalStatus::Completed,
                }
            }
            Err(e) => EvalStatus::Penalised(e.to_string()),
        };
        let (fitness, status) = match status {
            EvalStatus::Completed => match itae_of_run(&run_dir, &self.cylinders)? {
                Some(v) if v.is_finite() => (v, EvalStatus::Completed),
                _ => (
                    PENALTY,
                    EvalStatus::Penalised("non-finite tracking error".into()),
                ),
            },
            p => (PENALTY, p),
        };
        Ok(Evaluation {
            iteration,
            particle,
            values: values.to_vec(),
            fitness,
            status,
            deadline_misses,
        })
    }
}

/// Runs the tuning: checks the parameters against the template, scores the start gains
/// (which must complete), runs the PSO, and returns the outcome (nothing is written but
/// the runs; see [`write_outputs`]). `progress` is called after each evaluation, from
/// the worker threads.
pub fn tune(
    spec: &TuneSpec,
    stop: Option<&AtomicBool>,
    progress: Option<&(dyn Fn(Progress) + Sync)>,
) -> Result<TuneOutcome, TuneError> {
    let started = Instant::now();
    if spec.params.is_empty() {
        return Err(TuneError::Param {
            flag: "--params",
            message: "no parameter to tune".into(),
        });
    }
    let names: Vec<String> = spec.params.iter().map(|p| p.name.clone()).collect();
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(TuneError::Param {
                flag: "--params",
                message: format!("`{n}` is given twice"),
            });
        }
    }
    let start_values = names
        .iter()
        .map(|n| spec.template.get(n))
        .collect::<Result<Vec<f64>, _>>()?;
    let config = PsoConfig {
        particles: spec.particles,
        iterations: spec.iterations,
        lower: spec.params.iter().map(|p| p.lower).collect(),
        upper: spec.params.iter().map(|p| p.upper).collect(),
        ..PsoConfig::paper(names.len(), spec.seed)
    };
    let pso = Pso::new(config)?;
    // Every corner of the search box must make a valid gains file (e.g. PID's own
    // checks), or the failure would only show mid-run.
    for p in &spec.params {
        for v in [p.lower, p.upper] {
            spec.template.with(std::slice::from_ref(&p.name), &[v])?;
        }
    }
    let evaluator = Evaluator {
        spec,
        names: names.clone(),
        cylinders: spec.scenario.file.reference.keys().cloned().collect(),
        stop,
    };

    let start_dir = spec.out_dir.join("start");
    let start = evaluator.run(&start_dir, None, 0, &start_values)?;
    if let EvalStatus::Penalised(reason) = &start.status {
        return Err(TuneError::StartFailed {
            reason: reason.clone(),
            dir: start_dir.join("run"),
        });
    }

    let evals_dir = spec.out_dir.join("evals");
    let total = spec.particles * spec.iterations;
    let jobs = spec.jobs.max(1).min(spec.particles);
    let done = AtomicUsize::new(0);
    let best_so_far = Mutex::new(f64::INFINITY);
    let mut evaluations: Vec<Evaluation> = Vec::with_capacity(total);
    let mut history: Vec<IterationStats> = Vec::with_capacity(spec.iterations);
    let mut failure: Option<TuneError> = None;
    let mut gbest: (f64, Vec<f64>) = (f64::INFINITY, start_values.clone());
    let result = pso.minimize(|swarm| {
        let iteration = history.len();
        if failure.is_some() {
            return vec![f64::INFINITY; swarm.len()];
        }
        let next = AtomicUsize::new(0);
        let slots: Vec<Mutex<Option<Result<Evaluation, TuneError>>>> =
            swarm.iter().map(|_| Mutex::new(None)).collect();
        std::thread::scope(|s| {
            for _ in 0..jobs {
                s.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= swarm.len() {
                            break;
                        }
                        let dir = evals_dir.join(format!("i{iteration:03}-p{i:02}"));
                        let r = evaluator.run(&dir, Some(iteration), i, &swarm[i]);
                        if !spec.keep_runs {
                            let _ = std::fs::remove_dir_all(&dir);
                        }
                        let fitness = r.as_ref().map(|e| e.fitness).unwrap_or(f64::INFINITY);
                        *slots[i].lock().expect("slot lock") = Some(r);
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        let best = {
                            let mut b = best_so_far.lock().expect("best lock");
                            *b = b.min(fitness);
                            *b
                        };
                        if let Some(p) = progress {
                            p(Progress {
                                done: n,
                                total,
                                best_fitness: best,
                            });
                        }
                    }
                });
            }
        });
        let mut fitness = Vec::with_capacity(swarm.len());
        let mut stats = IterationStats {
            iteration,
            best_fitness: f64::INFINITY,
            mean_fitness: 0.0,
            iteration_best_fitness: f64::INFINITY,
            penalised: 0,
            deadline_misses: 0,
            best_values: Vec::new(),
        };
        for slot in slots {
            match slot.into_inner().expect("slot lock") {
                Some(Ok(e)) => {
                    fitness.push(e.fitness);
                    stats.mean_fitness += e.fitness / swarm.len() as f64;
                    stats.iteration_best_fitness = stats.iteration_best_fitness.min(e.fitness);
                    stats.penalised += usize::from(e.status != EvalStatus::Completed);
                    stats.deadline_misses += e.deadline_misses;
                    // The swarm's gbest rule: strictly better, in particle order.
                    if e.fitness < gbest.0 {
                        gbest = (e.fitness, e.values.clone());
                    }
                    evaluations.push(e);
                }
                Some(Err(e)) => {
                    failure.get_or_insert(e);
                    fitness.push(f64::INFINITY);
                }
                None => fitness.push(f64::INFINITY),
            }
        }
        stats.best_fitness = gbest.0;
        stats.best_values = gbest.1.clone();
        history.push(stats);
        fitness
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    let best_gains = spec.template.with(&names, &result.best_position)?;
    Ok(TuneOutcome {
        params: spec.params.clone(),
        start,
        best_values: result.best_position,
        best_fitness: result.best_fitness,
        best_gains,
        history,
        evaluations,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}

/// File names of the outputs in the output directory.
pub mod files {
    /// The best gains (TOML; `bench-controller --gains` loads it for our algorithms).
    pub const BEST_GAINS: &str = "best_gains.toml";
    /// One row per iteration.
    pub const CONVERGENCE_CSV: &str = "convergence.csv";
    /// The convergence plot (the paper's Fig. 8).
    pub const CONVERGENCE_SVG: &str = "convergence.svg";
    /// One row per evaluation.
    pub const EVALUATIONS_CSV: &str = "evaluations.csv";
    /// Summary: settings, start and best fitness, wall time.
    pub const SUMMARY_JSON: &str = "tune.json";
}

/// The summary written as `tune.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// Algorithm, when registered.
    pub algorithm: Option<&'static str>,
    /// Tuned parameters and ranges.
    pub params: &'a [ParamRange],
    /// PSO seed.
    pub seed: u64,
    /// Swarm size.
    pub particles: usize,
    /// Iterations.
    pub iterations: usize,
    /// Evaluations run (start excluded).
    pub evaluations: usize,
    /// Parallel evaluations.
    pub jobs: usize,
    /// Start gains: values and fitness.
    pub start: &'a Evaluation,
    /// Best values.
    pub best_values: &'a [f64],
    /// Best fitness (ITAE, m s^2).
    pub best_fitness: f64,
    /// `100 (start - best) / start`.
    pub improvement_percent: f64,
    /// Penalised evaluations.
    pub penalised: usize,
    /// Deadline misses over all evaluations.
    pub deadline_misses: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
}

/// Writes the outputs into `spec.out_dir`: [`files::BEST_GAINS`] (with a comment header
/// saying how it was made), the CSVs, the summary and the plot.
pub fn write_outputs(spec: &TuneSpec, o: &TuneOutcome) -> Result<(), TuneError> {
    let dir = &spec.out_dir;
    let names: Vec<&str> = o.params.iter().map(|p| p.name.as_str()).collect();
    let mut header = format!(
        "# Tuned by `hil tune` (PSO, Tao et al. 2025 section 6) on scenario `{}`:\n\
         # {} particles x {} iterations, seed {}, ITAE {:.6e} m s^2 (start gains: {:.6e}).\n",
        spec.scenario.file.name,
        spec.particles,
        spec.iterations,
        spec.seed,
        o.best_fitness,
        o.start.fitness
    );
    for p in &o.params {
        let _ = writeln!(header, "# {} searched in {}..{}", p.name, p.lower, p.upper);
    }
    let path = dir.join(files::BEST_GAINS);
    std::fs::write(&path, header + &o.best_gains.to_toml_string()).map_err(io_err(&path))?;

    let mut csv = String::from(
        "iteration,best_fitness,mean_fitness,iteration_best_fitness,penalised,deadline_misses",
    );
    for n in &names {
        let _ = write!(csv, ",best_{n}");
    }
    csv.push('\n');
    for h in &o.history {
        let _ = write!(
            csv,
            "{},{},{},{},{},{}",
            h.iteration,
            h.best_fitness,
            h.mean_fitness,
            h.iteration_best_fitness,
            h.penalised,
            h.deadline_misses
        );
        for v in &h.best_values {
            let _ = write!(csv, ",{v}");
        }
        csv.push('\n');
    }
    let path = dir.join(files::CONVERGENCE_CSV);
    std::fs::write(&path, csv).map_err(io_err(&path))?;

    let mut csv = String::from("iteration,particle");
    for n in &names {
        let _ = write!(csv, ",{n}");
    }
    csv.push_str(",fitness,status,deadline_misses\n");
    for e in std::iter::once(&o.start).chain(&o.evaluations) {
        let it = e.iteration.map_or("start".to_string(), |i| i.to_string());
        let _ = write!(csv, "{it},{}", e.particle);
        for v in &e.values {
            let _ = write!(csv, ",{v}");
        }
        let status = match &e.status {
            EvalStatus::Completed => "completed",
            EvalStatus::Penalised(_) => "penalised",
        };
        let _ = writeln!(csv, ",{},{status},{}", e.fitness, e.deadline_misses);
    }
    let path = dir.join(files::EVALUATIONS_CSV);
    std::fs::write(&path, csv).map_err(io_err(&path))?;

    let summary = Summary {
        scenario: &spec.scenario.file.name,
        algorithm: spec.template.algorithm().map(Algorithm::name),
        params: &o.params,
        seed: spec.seed,
        particles: spec.particles,
        iterations: spec.iterations,
        evaluations: o.evaluations.len(),
        jobs: spec.jobs,
        start: &o.start,
        best_values: &o.best_values,
        best_fitness: o.best_fitness,
        improvement_percent: 100.0 * (o.start.fitness - o.best_fitness) / o.start.fitness,
        penalised: o.history.iter().map(|h| h.penalised).sum(),
        deadline_misses: o.history.iter().map(|h| h.deadline_misses).sum(),
        wall_time_s: o.wall_time_s,
    };
    let path = dir.join(files::SUMMARY_JSON);
    let json = serde_json::to_string_pretty(&summary).expect("the summary serialises");
    std::fs::write(&path, json + "\n").map_err(io_err(&path))?;
    write_plot(spec, o)
}

/// The paper's Fig. 8: the best fitness so far per iteration, and each iteration's best
/// particle (penalised iterations left out of that line, so the scale stays readable).
fn write_plot(spec: &TuneSpec, o: &TuneOutcome) -> Result<(), TuneError> {
    let best: Vec<(f64, f64)> = o
        .history
        .iter()
        .map(|h| (h.iteration as f64, h.best_fitness))
        .collect();
    let iteration_best: Vec<(f64, f64)> = o
        .history
        .iter()
        .filter(|h| h.iteration_best_fitness < PENALTY)
        .map(|h| (h.iteration as f64, h.iteration_best_fitness))
        .collect();
    let title = format!(
        "PSO convergence: {} on {}",
        spec.template
            .algorithm()
            .map_or("controller", Algorithm::name),
        spec.scenario.file.name
    );
    crate::plot::line_chart(
        &spec.out_dir.join(files::CONVERGENCE_SVG),
        &title,
        "iteration",
        "ITAE (m s^2)",
        &[
            crate::plot::Series {
                label: "best so far",
                points: &best,
            },
            crate::plot::Series {
                label: "best of iteration",
                points: &iteration_best,
            },
        ],
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_refuse() {
        assert_eq!(parse_range("1..1000"), Ok((1.0, 1000.0)));
        assert_eq!(parse_range(" 0 .. 2.5"), Ok((0.0, 2.5)));
        assert!(
            parse_range("1000..1")
                .unwrap_err()
                .contains("inverted range")
        );
        assert!(parse_range("5..5").unwrap_err().contains("inverted range"));
        assert!(parse_range("-1..1").unwrap_err().contains("negative"));
        assert!(parse_range("1-10").unwrap_err().contains("LO..HI"));
        assert!(parse_range("1..inf").unwrap_err().contains("finite"));
    }

    #[test]
    fn itae_from_signals_csv() {
        let dir = tempfile::tempdir().unwrap();
        // e = 2 mm constant for t in 0..1 s: integral t * 0.002 dt = 0.001.
        let mut csv = String::from("t_s,safe_state,bucket_error_mm\n");
        for i in 0..=100 {
            csv.push_str(&format!("{},0,-2\n", i as f64 * 0.01));
        }
        std::fs::write(dir.path().join("signals.csv"), csv).unwrap();
        let v = itae_of_run(dir.path(), &["bucket".into()])
            .unwrap()
            .unwrap();
        assert!((v - 0.001).abs() < 1e-12, "{v}");
        assert_eq!(itae_of_run(dir.path(), &["arm".into()]).unwrap(), None);
    }

    #[test]
    fn generic_template_checks_its_values() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("g.toml");
        std::fs::write(&p, "kp = 2\nki = -1.0\nkd = nan\nname = \"x\"\n").unwrap();
        let t = GainsTemplate::load(&p, None).unwrap();
        assert_eq!(t.algorithm(), None);
        assert_eq!(t.default_params(), None);
        assert_eq!(t.get("kp").unwrap(), 2.0);
        for (name, needle) in [
            ("ki", "negative"),
            ("kd", "finite"),
            ("name", "number"),
            ("tf", "missing"),
        ] {
            let e = t.get(name).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains(name), "{e}");
        }
        let t2 = t.with(&["kp".into()], &[7.5]).unwrap();
        assert!(t2.to_toml_string().contains("kp = 7.5"));
        // With --algo the file is a registered algorithm's and checked by it.
        let e = GainsTemplate::load(&p, Some("pid"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("g.toml"), "{e}");
        let e = GainsTemplate::load(&p, Some("lqr"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown algorithm `lqr`"), "{e}");
    }
}
