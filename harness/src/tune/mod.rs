//! `hil tune`: the paper's particle swarm optimisation of controller gains (Tao et al.
//! 2025, section 6), each particle scored by lockstep runs of one or more scenarios.
//!
//! # Method
//!
//! The optimiser is [`controllers::Pso`] unchanged: the paper's inertia and acceleration
//! schedules, a swarm of `particles` evaluated `iterations` times (the paper: 6 x 100 =
//! 600 runs), each tuned parameter searched in its own range (the paper: 1..1000).
//!
//! # Fitness
//!
//! Every particle is run on every scenario. Two figures come out of each run:
//!
//! * `ITAE_s = integral of t |e(t)| dt` over the whole run, with `e` the tracking error of
//!   every controlled cylinder in metres (summed over cylinders) and `t` from the run's
//!   start, by the trapezoidal rule over the run's in-memory evidence ([`itae_of`]) — the
//!   true rod position, as for every metric; m s^2;
//! * `TV_s`, the total variation `sum |u_k - u_(k-1)|` of the valve command over the run,
//!   summed over the controlled cylinders: the run report's `command_total_variation_v`,
//!   the figure `hil paper` reports as `input_total_variation`; V.
//!
//! The fitness ([`Objective`]) of a particle is then
//!
//! * with one scenario and `tv_weight` `W = 0`: `ITAE_1`, m s^2 — exactly the paper's
//!   method ([`Objective::Itae`]);
//! * otherwise `J = sum over s of ( ITAE_s / ITAE_s(start) + W TV_s / TV_s(start) )`
//!   ([`Objective::Normalised`]), each term divided by the start gains' own run on that
//!   scenario (the start gains are run first on every scenario).
//!
//! Why normalised: the terms are dimensionless, so ITAE (m s^2) and TV (V) can be added,
//! and every case weighs alike whatever its length and amplitude (the ITAE of a 10 s ramp
//! and of a 3 s step differ by orders of magnitude; unnormalised, the longest case would
//! decide alone). `W` then reads as "a relative change of TV counts W times a relative
//! change of ITAE", and `J(start) = n (1 + W)` for `n` scenarios, so `J < n (1 + W)` is
//! an improvement on the start. The start gains' runs must have a non-zero ITAE (and TV,
//! if `W > 0`) on every scenario, or the tuning is refused ([`TuneError::Normalise`]).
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
//! # Never worse than the start
//!
//! The start gains are scored first, on the same scenarios by the same objective, so their
//! fitness compares with every particle's. When no particle beats them (too few particles,
//! a range that misses their region), the outcome's best are the start gains
//! ([`TuneOutcome::start_kept`]) and `best_gains.toml` says so: the swarm's best is still in
//! the history and in `tune.json` (`swarm_best_fitness`).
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
//! cannot step) gives its particle the finite penalty [`PENALTY`] as its whole fitness,
//! whatever its other scenarios gave: far above the ITAE of any completed run (a 0.4 m
//! stroke held as error for 10 s gives 20 m s^2) and above the normalised `J` of any
//! particle less than about 10^5 times worse than the start. An unstable loop that keeps
//! running is not penalised specially: its oscillation makes its ITAE (and TV) large by
//! itself.
//!
//! # Several scenarios
//!
//! The gains template is shared, so every scenario must run the same controller: their
//! controller commands, with the gains substituted and the program resolved, must be
//! equal (`--controller` gives them one), and their names must differ (they key the
//! outputs' columns and run directories). Each run has its own directory: `start/` and
//! `evals/i<iteration>-p<particle>/` with one scenario (as before), a subdirectory per
//! scenario name in them with several.
//!
//! # Parallelism
//!
//! The runs of one iteration (particles x scenarios) are shared among `jobs` threads,
//! each calling [`hil_engine::runner::run`]; iterations are sequential (PSO needs the whole
//! swarm's fitness before it moves).

pub mod command;
mod evaluate;
mod objective;
mod outputs;
mod spec;
mod template;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use controllers::{GainsError, PsoError};
use serde::Serialize;

use hil_engine::scenario::ScenarioError;

pub use command::{CommandError, Substitution, substitute};
pub use objective::{CaseResult, EvalStatus, Evaluation, Objective, itae_of};
pub use outputs::{ScenarioEntry, Summary, files, write_outputs};
pub use spec::{ParamRange, Scale, TuneSpec, parse_range};
pub use template::GainsTemplate;

use evaluate::checked;
use spec::values_at;

/// Fitness of a particle with a run that did not complete (m s^2 for the ITAE, the
/// same number for the dimensionless `J`; see the module docs).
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
    /// A scenario's controller command does not take the gains.
    #[error("{file}: {source}")]
    Command {
        /// The scenario file.
        file: String,
        /// What is wrong with its command.
        #[source]
        source: CommandError,
    },
    /// Two scenarios run different controllers (the gains template is shared).
    #[error(
        "{file}: its controller command `{command}` is not the `{first_command}` of {first_file}: \
         every scenario must run the same controller, since the gains are shared (give them \
         the same [controller] command, or one with --controller)"
    )]
    CommandMismatch {
        /// The scenario file that differs.
        file: String,
        /// Its command, gains substituted, program resolved.
        command: String,
        /// The first scenario's file.
        first_file: String,
        /// The first scenario's command.
        first_command: String,
    },
    /// Two scenarios have the same name.
    #[error(
        "{file}: scenario name `{name}` is also that of {first_file}: give each case once \
         (the names key the outputs' columns and run directories)"
    )]
    DuplicateScenario {
        /// The later file.
        file: String,
        /// The shared name.
        name: String,
        /// The earlier file.
        first_file: String,
    },
    /// The start gains' run gives a zero to normalise by.
    #[error(
        "{file}: the start gains' {what} on this scenario is {value}, so the fitness cannot be \
         normalised by it (start from gains that leave some tracking error and move the valve)"
    )]
    Normalise {
        /// The scenario file.
        file: String,
        /// `ITAE` or `valve command total variation`.
        what: &'static str,
        /// The value.
        value: f64,
    },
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

/// Progress after each run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Runs done (the start gains' excluded).
    pub done: usize,
    /// Runs in all: particles x iterations x scenarios.
    pub total: usize,
    /// Best fitness so far among the particles whose runs are all done.
    pub best_fitness: f64,
}

/// The result of a tuning.
#[derive(Debug, Clone, PartialEq)]
pub struct TuneOutcome {
    /// The tuned parameters.
    pub params: Vec<ParamRange>,
    /// How the fitness was computed.
    pub objective: Objective,
    /// The start gains' runs.
    pub start: Evaluation,
    /// Best parameters evaluated: the swarm's best, or the start's when no particle beat
    /// them ([`TuneOutcome::start_kept`]).
    pub best_values: Vec<f64>,
    /// Their fitness.
    pub best_fitness: f64,
    /// The evaluation that found them (its per-scenario figures).
    pub best: Evaluation,
    /// The best gains, ready to write.
    pub best_gains: GainsTemplate,
    /// The swarm's own best fitness (above `best_fitness` when the start was kept).
    pub swarm_best_fitness: f64,
    /// Whether no particle scored below the start gains, so that the best are the start
    /// gains themselves: a tuning never hands back gains worse than those it was given.
    pub start_kept: bool,
    /// Per iteration.
    pub history: Vec<IterationStats>,
    /// Every evaluation, in order.
    pub evaluations: Vec<Evaluation>,
    /// Wall time of the whole tuning, s.
    pub wall_time_s: f64,
}

/// Runs the tuning: checks it ([`TuneSpec::check`]), scores the start gains on every
/// scenario (which must complete), runs the PSO, and returns the outcome (nothing is
/// written but the runs; see [`write_outputs`]). `progress` is called after each run,
/// from the worker threads.
pub fn tune(
    spec: &TuneSpec,
    stop: Option<&AtomicBool>,
    progress: Option<&(dyn Fn(Progress) + Sync)>,
) -> Result<TuneOutcome, TuneError> {
    let started = Instant::now();
    let (evaluator, start_values, pso) = checked(spec, stop)?;
    let names = evaluator.names.clone();
    let n = evaluator.cases.len();
    let jobs = spec.jobs.max(1);

    let start_dir = spec.out_dir.join("start");
    let start_cases = crate::pool::in_parallel_all(jobs, (0..n).collect(), |_, k| {
        evaluator.run_case(&evaluator.case_dir(&start_dir, k), k, &start_values)
    })
    .into_iter()
    .collect::<Result<Vec<CaseResult>, TuneError>>()?;
    for (k, c) in start_cases.iter().enumerate() {
        if let EvalStatus::Penalised(reason) = &c.status {
            return Err(TuneError::StartFailed {
                reason: reason.clone(),
                dir: evaluator.case_dir(&start_dir, k).join("run"),
            });
        }
    }
    let objective = Objective::from_start(&spec.scenarios, spec.tv_weight, &start_cases)?;
    let start = Evaluation::new(None, 0, start_values.clone(), start_cases, &objective);

    let evals_dir = spec.out_dir.join("evals");
    let total = spec.particles * spec.iterations * n;
    let done = AtomicUsize::new(0);
    let best_so_far = Mutex::new(f64::INFINITY);
    let mut evaluations: Vec<Evaluation> = Vec::with_capacity(spec.particles * spec.iterations);
    let mut history: Vec<IterationStats> = Vec::with_capacity(spec.iterations);
    let mut failure: Option<TuneError> = None;
    // The best so far: fitness, values, index in `evaluations`.
    let mut gbest: (f64, Vec<f64>, Option<usize>) = (f64::INFINITY, start_values.clone(), None);
    let result = pso.minimize(|swarm| {
        let iteration = history.len();
        if failure.is_some() {
            return vec![f64::INFINITY; swarm.len()];
        }
        // Each particle's finished runs, to report its fitness as soon as it has all.
        let partial: Vec<Mutex<Vec<Option<CaseResult>>>> =
            swarm.iter().map(|_| Mutex::new(vec![None; n])).collect();
        let runs = crate::pool::in_parallel_all(jobs, (0..swarm.len() * n).collect(), |_, j| {
            let (i, k) = (j / n, j % n);
            let dir = evals_dir.join(format!("i{iteration:03}-p{i:02}"));
            let case_dir = evaluator.case_dir(&dir, k);
            let r = evaluator.run_case(&case_dir, k, &values_at(&spec.params, &swarm[i]));
            if !spec.keep_runs {
                let _ = std::fs::remove_dir_all(&case_dir);
                // Succeeds once the particle's last run is gone.
                let _ = std::fs::remove_dir(&dir);
            }
            let mut fitness = None;
            if let Ok(c) = &r {
                let mut p = partial[i].lock().unwrap_or_else(|e| e.into_inner());
                p[k] = Some(c.clone());
                if p.iter().all(Option::is_some) {
                    let cases: Vec<CaseResult> = p.iter().flatten().cloned().collect();
                    fitness = Some(objective.fitness(&cases));
                }
            }
            let n_done = done.fetch_add(1, Ordering::Relaxed) + 1;
            let best = {
                let mut b = best_so_far.lock().unwrap_or_else(|e| e.into_inner());
                *b = b.min(fitness.unwrap_or(f64::INFINITY));
                *b
            };
            if let Some(p) = progress {
                p(Progress {
                    done: n_done,
                    total,
                    best_fitness: best,
                });
            }
            r
        });
        let mut runs = runs.into_iter();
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
        for (i, z) in swarm.iter().enumerate() {
            let particle: Vec<_> = runs.by_ref().take(n).collect();
            match particle.into_iter().collect::<Result<Vec<CaseResult>, _>>() {
                Ok(cases) => {
                    let values = values_at(&spec.params, z);
                    let e = Evaluation::new(Some(iteration), i, values, cases, &objective);
                    fitness.push(e.fitness);
                    stats.mean_fitness += e.fitness / swarm.len() as f64;
                    stats.iteration_best_fitness = stats.iteration_best_fitness.min(e.fitness);
                    stats.penalised += usize::from(e.status != EvalStatus::Completed);
                    stats.deadline_misses += e.deadline_misses;
                    // The swarm's gbest rule: strictly better, in particle order.
                    if e.fitness < gbest.0 {
                        gbest = (e.fitness, e.values.clone(), Some(evaluations.len()));
                    }
                    evaluations.push(e);
                }
                Err(e) => {
                    failure.get_or_insert(e);
                    fitness.push(f64::INFINITY);
                }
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
    // Every evaluation's fitness is finite (a failed run scores the finite penalty), so
    // the first iteration sets the best.
    let swarm_best = evaluations[gbest.2.expect("a completed iteration sets the best")].clone();
    // The start was scored on the same scenarios by the same objective, so the two
    // fitnesses compare; a swarm that found nothing better (too few particles, a range
    // that misses the start's region) must not replace the user's gains with worse ones.
    let start_kept = start.fitness <= result.best_fitness;
    let best = if start_kept {
        start.clone()
    } else {
        swarm_best
    };
    let best_gains = spec.template.with(&names, &best.values)?;
    Ok(TuneOutcome {
        params: spec.params.clone(),
        objective,
        start,
        best_values: best.values.clone(),
        best_fitness: best.fitness,
        best,
        best_gains,
        swarm_best_fitness: result.best_fitness,
        start_kept,
        history,
        evaluations,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests;
