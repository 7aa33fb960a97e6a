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

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use controllers::{Algorithm, Gains, GainsError, Pso, PsoConfig, PsoError};
use plant_models::Registry;
use serde::Serialize;

use hil_engine::report::{Evidence, Verdict};
use hil_engine::runner::{self, RunOptions};
use hil_engine::scenario::{Scenario, ScenarioError};

pub use command::{CommandError, Substitution, substitute};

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

/// The start gains, used as the template of every evaluation's gains file.
#[derive(Debug, Clone, PartialEq)]
// One per tuning, cloned per evaluation at most: the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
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
    /// How the swarm moves between the bounds.
    pub scale: Scale,
}

/// The coordinate the swarm flies in for one parameter.
///
/// The paper searches its gains on a linear `1..1000`. A gain whose useful values span
/// decades (an integral gain in 1/s^2 beside proportional ones in 1/s, an adaptation rate)
/// is better searched in its logarithm: on a linear `1..1e6` the first iteration's random
/// particles sit above 1e5 nine times in ten and the swarm never sees the lower decades.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scale {
    /// The value itself (the paper's).
    Linear,
    /// `ln(value)`: each decade of the range gets the same share of the search (`LO > 0`).
    Log,
}

impl ParamRange {
    /// The search-space bounds `(lo, hi)` of this parameter.
    pub fn search_bounds(&self) -> (f64, f64) {
        (self.to_search(self.lower), self.to_search(self.upper))
    }

    /// A value's search-space coordinate.
    pub fn to_search(&self, value: f64) -> f64 {
        match self.scale {
            Scale::Linear => value,
            Scale::Log => value.ln(),
        }
    }

    /// The value at a search-space coordinate; a log coordinate on or past a bound gives
    /// the bound itself (`exp(ln x)` rounds by an ulp, and a swarm on the wall must
    /// evaluate the wall's value).
    pub fn to_value(&self, z: f64) -> f64 {
        match self.scale {
            Scale::Linear => z,
            Scale::Log => {
                let (lo, hi) = self.search_bounds();
                if z <= lo {
                    self.lower
                } else if z >= hi {
                    self.upper
                } else {
                    z.exp()
                }
            }
        }
    }
}

/// The values of a swarm position (search coordinates, one per parameter).
fn values_at(params: &[ParamRange], z: &[f64]) -> Vec<f64> {
    params.iter().zip(z).map(|(p, &z)| p.to_value(z)).collect()
}

/// Parses `LO..HI` (e.g. `1..1000`; finite, `0 <= LO < HI`: gains are non-negative) with
/// an optional `:log` (`1..1e6:log`, then `LO > 0`): the bounds and the [`Scale`].
pub fn parse_range(text: &str) -> Result<(f64, f64, Scale), String> {
    let (bounds, scale) = match text.trim().rsplit_once(':') {
        Some((b, "log")) => (b, Scale::Log),
        Some((_, other)) => {
            return Err(format!(
                "`{text}`: unknown scale `{other}` (the only one is `log`: LO..HI:log)"
            ));
        }
        None => (text, Scale::Linear),
    };
    let (lo, hi) = bounds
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
    if scale == Scale::Log && lo <= 0.0 {
        return Err(format!(
            "`{text}`: a log range needs a lower bound above 0, got {lo}"
        ));
    }
    Ok((lo, hi, scale))
}

/// Everything a tuning needs.
#[derive(Debug, Clone)]
pub struct TuneSpec {
    /// The scenarios every particle is run on (loaded, overrides applied; at least one;
    /// checked against each other by [`tune`]).
    pub scenarios: Vec<Scenario>,
    /// The start gains.
    pub template: GainsTemplate,
    /// The tuned parameters (checked against the template by [`tune`]).
    pub params: Vec<ParamRange>,
    /// Weight `W` of the valve command's total variation in the fitness: finite, `>= 0`
    /// (0 with one scenario: the paper's ITAE; see the module docs).
    pub tv_weight: f64,
    /// Swarm size (paper: 6).
    pub particles: usize,
    /// Iterations `K_max` (paper: 100).
    pub iterations: usize,
    /// PSO seed.
    pub seed: u64,
    /// Parallel runs.
    pub jobs: usize,
    /// Output directory; evaluations run in `<out>/evals/` (removed unless `keep_runs`),
    /// the start gains' runs in `<out>/start/`.
    pub out_dir: PathBuf,
    /// Keep every evaluation's run directory.
    pub keep_runs: bool,
}

/// How a run, or an evaluation, ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum EvalStatus {
    /// Completed; the fitness is the objective's.
    Completed,
    /// Did not complete; the fitness is [`PENALTY`].
    Penalised(String),
}

/// One scenario's run of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseResult {
    /// The scenario's name.
    pub scenario: String,
    /// ITAE of the run, m s^2 (`None`: the run did not complete).
    pub itae: Option<f64>,
    /// Total variation of the valve command over the run, V, summed over the controlled
    /// cylinders (`None`: the run did not complete).
    pub tv: Option<f64>,
    /// How the run ended.
    pub status: EvalStatus,
    /// Deadline misses in the run (non-zero: timing-dependent, not reproducible).
    pub deadline_misses: u64,
}

/// One scored particle (or the start gains): its runs on every scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// PSO iteration (0-based); `None` for the start gains.
    pub iteration: Option<usize>,
    /// Particle index.
    pub particle: usize,
    /// The tuned parameters' values.
    pub values: Vec<f64>,
    /// Fitness: the [`Objective`]'s (ITAE in m s^2, or the normalised `J`), or the penalty.
    pub fitness: f64,
    /// Completed if every run did; else the first run that did not (with several
    /// scenarios its reason names the scenario).
    pub status: EvalStatus,
    /// Deadline misses over its runs.
    pub deadline_misses: u64,
    /// Per scenario, in the order given.
    pub cases: Vec<CaseResult>,
}

impl Evaluation {
    /// Scores a particle's runs (one per scenario, in order) by `objective`.
    pub fn new(
        iteration: Option<usize>,
        particle: usize,
        values: Vec<f64>,
        cases: Vec<CaseResult>,
        objective: &Objective,
    ) -> Self {
        let several = cases.len() > 1;
        let status = cases
            .iter()
            .find_map(|c| match &c.status {
                EvalStatus::Completed => None,
                EvalStatus::Penalised(r) if several => {
                    Some(EvalStatus::Penalised(format!("`{}`: {r}", c.scenario)))
                }
                p => Some(p.clone()),
            })
            .unwrap_or(EvalStatus::Completed);
        Evaluation {
            iteration,
            particle,
            values,
            fitness: objective.fitness(&cases),
            status,
            deadline_misses: cases.iter().map(|c| c.deadline_misses).sum(),
            cases,
        }
    }
}

/// How a particle's runs make its fitness (the formulas and why: the module docs).
#[derive(Debug, Clone, PartialEq)]
pub enum Objective {
    /// One scenario, no TV term: the run's ITAE, m s^2 (the paper's method).
    Itae,
    /// `J = sum over s of ITAE_s / ITAE_s(start) + W TV_s / TV_s(start)`, dimensionless.
    Normalised {
        /// `W`.
        tv_weight: f64,
        /// Per scenario, the start gains' ITAE (m s^2) and TV (V; unused when `W = 0`).
        start: Vec<(f64, f64)>,
    },
}

impl Objective {
    /// The objective of a tuning on `scenarios` with weight `tv_weight`, normalised by the
    /// start gains' runs `start` (completed, in scenario order). A zero (or missing)
    /// figure to divide by is refused, naming the scenario's file.
    pub fn from_start(
        scenarios: &[Scenario],
        tv_weight: f64,
        start: &[CaseResult],
    ) -> Result<Self, TuneError> {
        if Self::is_itae(scenarios.len(), tv_weight) {
            return Ok(Self::Itae);
        }
        let usable = |x: Option<f64>| x.filter(|v| v.is_finite() && *v > 0.0);
        let mut norm = Vec::with_capacity(start.len());
        for (s, c) in scenarios.iter().zip(start) {
            let file = || s.path.display().to_string();
            let itae = usable(c.itae).ok_or_else(|| TuneError::Normalise {
                file: file(),
                what: "ITAE",
                value: c.itae.unwrap_or(f64::NAN),
            })?;
            let tv = match usable(c.tv) {
                Some(v) => v,
                None if tv_weight == 0.0 => f64::NAN,
                None => {
                    return Err(TuneError::Normalise {
                        file: file(),
                        what: "valve command total variation",
                        value: c.tv.unwrap_or(f64::NAN),
                    });
                }
            };
            norm.push((itae, tv));
        }
        Ok(Self::Normalised {
            tv_weight,
            start: norm,
        })
    }

    /// Whether a tuning on `scenarios` scenarios with weight `tv_weight` scores by the
    /// plain ITAE (one scenario, `W = 0`: the paper's method).
    pub fn is_itae(scenarios: usize, tv_weight: f64) -> bool {
        scenarios == 1 && tv_weight == 0.0
    }

    /// The fitness of a particle's runs, in scenario order: [`PENALTY`] if any did not
    /// complete.
    pub fn fitness(&self, cases: &[CaseResult]) -> f64 {
        if cases.iter().any(|c| c.status != EvalStatus::Completed) {
            return PENALTY;
        }
        match self {
            Self::Itae => cases.first().and_then(|c| c.itae).unwrap_or(PENALTY),
            Self::Normalised { tv_weight, start } => {
                let mut j = 0.0;
                for (c, (itae0, tv0)) in cases.iter().zip(start) {
                    let Some(itae) = c.itae else { return PENALTY };
                    j += itae / itae0;
                    if *tv_weight > 0.0 {
                        let Some(tv) = c.tv else { return PENALTY };
                        j += tv_weight * tv / tv0;
                    }
                }
                j
            }
        }
    }

    /// What the fitness is, for `tune.json`: `itae` or `normalised`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Itae => "itae",
            Self::Normalised { .. } => "normalised",
        }
    }

    /// The fitness's name and unit, for plots and the terminal.
    pub fn label(&self) -> &'static str {
        match self {
            Self::Itae => "ITAE (m s^2)",
            Self::Normalised { .. } => "J (normalised)",
        }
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

/// ITAE of a finished run, summed over `cylinders`: each cylinder's
/// [`TrackingRecorder::itae`](hil_engine::metrics::TrackingRecorder::itae) from the run's
/// in-memory [`Evidence`]. `None` if a cylinder is not in the run or a sample is not finite.
pub fn itae_of(evidence: &Evidence, cylinders: &[String]) -> Option<f64> {
    cylinders
        .iter()
        .map(|c| {
            evidence
                .cylinders
                .iter()
                .find(|(name, _)| name == c)
                .and_then(|(_, rec)| rec.itae())
        })
        .sum()
}

/// One scenario as the evaluator runs it.
struct Case {
    scenario: Scenario,
    /// The controlled cylinders (the scenario's references).
    cylinders: Vec<String>,
}

struct Evaluator<'a> {
    spec: &'a TuneSpec,
    names: Vec<String>,
    cases: Vec<Case>,
    stop: Option<&'a AtomicBool>,
}

impl Evaluator<'_> {
    /// Where scenario `k`'s run of an evaluation in `base` goes: `base` itself with one
    /// scenario (the layout of single-scenario tunings), `base/<name>` with several.
    fn case_dir(&self, base: &Path, k: usize) -> PathBuf {
        if self.cases.len() == 1 {
            base.to_path_buf()
        } else {
            base.join(&self.cases[k].scenario.file.name)
        }
    }

    /// Scenario `k`'s controller command with the gains (file `gains`, `values`)
    /// substituted; an error names the scenario's file.
    fn command(&self, k: usize, gains: &Path, values: &[f64]) -> Result<Vec<String>, TuneError> {
        let scenario = &self.cases[k].scenario;
        let named: Vec<(String, f64)> = self.names.iter().cloned().zip(values.to_vec()).collect();
        substitute(
            &scenario.file.controller.command,
            &Substitution {
                algorithm: self.spec.template.algorithm().map(Algorithm::name),
                gains: Some(gains),
                values: &named,
            },
        )
        .map_err(|source| TuneError::Command {
            file: scenario.path.display().to_string(),
            source,
        })
    }

    /// Checks that every scenario takes the gains and runs the same controller: the
    /// commands with the start `values` substituted (and a marker for the gains file) and
    /// the program resolved as the runner resolves it must be equal.
    fn check_commands(&self, values: &[f64]) -> Result<(), TuneError> {
        let marker = Path::new("{gains}");
        let resolved = |k: usize| -> Result<String, TuneError> {
            let mut argv = self.command(k, marker, values)?;
            let s = &self.cases[k].scenario;
            let cwd = s.file.controller.cwd.as_ref().map(|c| s.dir().join(c));
            if let Some(p) = argv
                .first()
                .and_then(|p| hil_engine::scenario::resolve_program(p, cwd.as_deref()))
            {
                argv[0] = p.display().to_string();
            }
            Ok(argv.join(" "))
        };
        let first = resolved(0)?;
        for k in 1..self.cases.len() {
            let command = resolved(k)?;
            if command != first {
                return Err(TuneError::CommandMismatch {
                    file: self.cases[k].scenario.path.display().to_string(),
                    command,
                    first_file: self.cases[0].scenario.path.display().to_string(),
                    first_command: first,
                });
            }
        }
        Ok(())
    }

    /// Runs scenario `k` with `values` in `dir`. Errors are the configuration's (the same
    /// for every particle) and stop the tuning; a run that ends badly is a penalised case.
    fn run_case(&self, dir: &Path, k: usize, values: &[f64]) -> Result<CaseResult, TuneError> {
        let spec = self.spec;
        let case = &self.cases[k];
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let gains = spec.template.with(&self.names, values)?;
        let gains_path = dir.join("gains.toml");
        std::fs::write(&gains_path, gains.to_toml_string()).map_err(io_err(&gains_path))?;
        let gains_path = std::path::absolute(&gains_path).map_err(io_err(&gains_path))?;
        let mut scenario = case.scenario.clone();
        scenario.file.controller.command = self.command(k, &gains_path, values)?;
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
        let mut tv = None;
        let mut itae = None;
        let status = match &result {
            Ok(outcome) => {
                let report = &outcome.report;
                itae = itae_of(&outcome.evidence, &case.cylinders);
                deadline_misses = report.can.deadline_misses;
                // The run report's total variation, as `hil paper` reports it.
                tv = case
                    .cylinders
                    .iter()
                    .map(|c| {
                        report
                            .cylinders
                            .get(c)
                            .map(|r| r.metrics.command_total_variation_v)
                    })
                    .sum::<Option<f64>>();
                match report.verdict {
                    Verdict::Aborted => return Err(TuneError::Aborted),
                    Verdict::ControllerFault | Verdict::InternalError => {
                        EvalStatus::Penalised(report.reason.clone())
                    }
                    Verdict::Pass | Verdict::Fail => EvalStatus::Completed,
                }
            }
            Err(e) => EvalStatus::Penalised(e.to_string()),
        };
        let status = match status {
            EvalStatus::Completed => match itae {
                Some(v) if v.is_finite() => {
                    match tv {
                        Some(t) if t.is_finite() => EvalStatus::Completed,
                        // Only a TV term in the fitness needs it.
                        _ if spec.tv_weight == 0.0 => EvalStatus::Completed,
                        _ => {
                            EvalStatus::Penalised("no finite valve command total variation".into())
                        }
                    }
                }
                _ => EvalStatus::Penalised("non-finite tracking error".into()),
            },
            p => p,
        };
        if status != EvalStatus::Completed {
            itae = None;
            tv = None;
        }
        Ok(CaseResult {
            scenario: case.scenario.file.name.clone(),
            itae,
            tv,
            status,
            deadline_misses,
        })
    }
}

impl TuneSpec {
    /// Checks everything that can be checked without a run: the weight, the scenarios
    /// against each other (names, controller commands), the parameters against the
    /// template, the search box and the PSO configuration. [`tune`] does the same first.
    pub fn check(&self) -> Result<(), TuneError> {
        checked(self, None).map(|_| ())
    }
}

/// [`TuneSpec::check`], giving what the tuning needs: the evaluator, the start values of
/// the tuned parameters, the optimiser.
fn checked<'a>(
    spec: &'a TuneSpec,
    stop: Option<&'a AtomicBool>,
) -> Result<(Evaluator<'a>, Vec<f64>, Pso), TuneError> {
    if spec.scenarios.is_empty() {
        return Err(TuneError::Param {
            flag: "SCENARIO",
            message: "no scenario to tune on".into(),
        });
    }
    if !(spec.tv_weight.is_finite() && spec.tv_weight >= 0.0) {
        return Err(TuneError::Param {
            flag: "--tv-weight",
            message: format!("{}: must be a finite number >= 0", spec.tv_weight),
        });
    }
    for (k, s) in spec.scenarios.iter().enumerate() {
        if let Some(first) = spec.scenarios[..k]
            .iter()
            .find(|f| f.file.name == s.file.name)
        {
            return Err(TuneError::DuplicateScenario {
                file: s.path.display().to_string(),
                name: s.file.name.clone(),
                first_file: first.path.display().to_string(),
            });
        }
    }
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
    let (lower, upper) = spec.params.iter().map(ParamRange::search_bounds).unzip();
    let config = PsoConfig {
        particles: spec.particles,
        iterations: spec.iterations,
        lower,
        upper,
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
        cases: spec
            .scenarios
            .iter()
            .map(|s| Case {
                scenario: s.clone(),
                cylinders: s.file.reference.keys().cloned().collect(),
            })
            .collect(),
        stop,
    };
    evaluator.check_commands(&start_values)?;
    Ok((evaluator, start_values, pso))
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

/// A scenario of the tuning, as `tune.json` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioEntry<'a> {
    /// Its name (keys the per-scenario columns of `evaluations.csv`).
    pub name: &'a str,
    /// Its file.
    pub file: &'a Path,
}

/// The summary written as `tune.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary<'a> {
    /// The first scenario's name (as in single-scenario tunings; all: `scenarios`).
    pub scenario: &'a str,
    /// Every scenario, in the order given.
    pub scenarios: Vec<ScenarioEntry<'a>>,
    /// Algorithm, when registered.
    pub algorithm: Option<&'static str>,
    /// Tuned parameters and ranges.
    pub params: &'a [ParamRange],
    /// The fitness: `itae` (m s^2) or `normalised` (`J`; see the module docs).
    pub objective: &'static str,
    /// Weight `W` of the valve command's total variation.
    pub tv_weight: f64,
    /// PSO seed.
    pub seed: u64,
    /// Swarm size.
    pub particles: usize,
    /// Iterations.
    pub iterations: usize,
    /// Particles evaluated (start excluded).
    pub evaluations: usize,
    /// Runs (evaluations x scenarios, start excluded).
    pub runs: usize,
    /// Parallel runs.
    pub jobs: usize,
    /// Start gains: values, fitness, per-scenario ITAE and TV.
    pub start: &'a Evaluation,
    /// The best particle: values, fitness, per-scenario ITAE and TV.
    pub best: &'a Evaluation,
    /// Best values.
    pub best_values: &'a [f64],
    /// Best fitness (ITAE in m s^2, or `J`).
    pub best_fitness: f64,
    /// `100 (start - best) / start` (0 when the start was kept).
    pub improvement_percent: f64,
    /// The swarm's own best fitness (above `best_fitness` when the start was kept).
    pub swarm_best_fitness: f64,
    /// Whether no particle beat the start gains, so that `best` is the start.
    pub start_kept: bool,
    /// Penalised evaluations.
    pub penalised: usize,
    /// Deadline misses over all evaluations.
    pub deadline_misses: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
}

/// The scenario names, joined for titles and headers.
fn scenario_names(spec: &TuneSpec) -> String {
    spec.scenarios
        .iter()
        .map(|s| format!("`{}`", s.file.name))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `x` for a CSV cell; empty when unknown.
fn cell(x: Option<f64>) -> String {
    x.map_or_else(String::new, |v| v.to_string())
}

/// Writes the outputs into `spec.out_dir`: [`files::BEST_GAINS`] (with a comment header
/// saying how it was made), the CSVs, the summary and the plot.
pub fn write_outputs(spec: &TuneSpec, o: &TuneOutcome) -> Result<(), TuneError> {
    let dir = &spec.out_dir;
    let names: Vec<&str> = o.params.iter().map(|p| p.name.as_str()).collect();
    let mut header = match o.objective {
        Objective::Itae => format!(
            "# Tuned by `hil tune` (PSO, Tao et al. 2025 section 6) on scenario {}:\n\
             # {} particles x {} iterations, seed {}, ITAE {:.6e} m s^2 (start gains: {:.6e}).\n",
            scenario_names(spec),
            spec.particles,
            spec.iterations,
            spec.seed,
            o.best_fitness,
            o.start.fitness
        ),
        Objective::Normalised { .. } => format!(
            "# Tuned by `hil tune` (PSO, Tao et al. 2025 section 6) on scenarios {}:\n\
             # {} particles x {} iterations, seed {}, tv weight {}, J {:.6e} \
             (start gains: {:.6e}).\n",
            scenario_names(spec),
            spec.particles,
            spec.iterations,
            spec.seed,
            spec.tv_weight,
            o.best_fitness,
            o.start.fitness
        ),
    };
    for p in &o.params {
        let scale = match p.scale {
            Scale::Linear => "",
            Scale::Log => " (log scale)",
        };
        let _ = writeln!(
            header,
            "# {} searched in {}..{}{scale}",
            p.name, p.lower, p.upper
        );
    }
    if o.start_kept {
        let _ = writeln!(
            header,
            "# No particle beat the start gains (the swarm's best: {:.6e}): these are the start \
             gains.",
            o.swarm_best_fitness
        );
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

    // The columns of single-scenario tunings first, then ITAE and TV per scenario.
    let mut csv = String::from("iteration,particle");
    for n in &names {
        let _ = write!(csv, ",{n}");
    }
    csv.push_str(",fitness,status,deadline_misses");
    for s in &spec.scenarios {
        let _ = write!(csv, ",{0}_itae,{0}_tv", s.file.name);
    }
    csv.push('\n');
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
        let _ = write!(csv, ",{},{status},{}", e.fitness, e.deadline_misses);
        for c in &e.cases {
            let _ = write!(csv, ",{},{}", cell(c.itae), cell(c.tv));
        }
        csv.push('\n');
    }
    let path = dir.join(files::EVALUATIONS_CSV);
    std::fs::write(&path, csv).map_err(io_err(&path))?;

    let summary = Summary {
        scenario: &spec.scenarios[0].file.name,
        scenarios: spec
            .scenarios
            .iter()
            .map(|s| ScenarioEntry {
                name: &s.file.name,
                file: &s.path,
            })
            .collect(),
        algorithm: spec.template.algorithm().map(Algorithm::name),
        params: &o.params,
        objective: o.objective.name(),
        tv_weight: spec.tv_weight,
        seed: spec.seed,
        particles: spec.particles,
        iterations: spec.iterations,
        evaluations: o.evaluations.len(),
        runs: o.evaluations.len() * spec.scenarios.len(),
        jobs: spec.jobs,
        start: &o.start,
        best: &o.best,
        best_values: &o.best_values,
        best_fitness: o.best_fitness,
        improvement_percent: 100.0 * (o.start.fitness - o.best_fitness) / o.start.fitness,
        swarm_best_fitness: o.swarm_best_fitness,
        start_kept: o.start_kept,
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
        spec.scenarios
            .iter()
            .map(|s| s.file.name.as_str())
            .collect::<Vec<_>>()
            .join(" + ")
    );
    crate::plot::line_chart(
        &spec.out_dir.join(files::CONVERGENCE_SVG),
        &title,
        "iteration",
        o.objective.label(),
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

    /// The paper's swarm (6 x 100) on one parameter in `1..1e6`, minimising the squared
    /// decades from `best`: the best value it reports.
    fn swarm_best(scale: Scale, best: f64) -> f64 {
        let p = ParamRange {
            name: "ki".into(),
            lower: 1.0,
            upper: 1e6,
            scale,
        };
        let (lo, hi) = p.search_bounds();
        let pso = Pso::new(PsoConfig {
            lower: vec![lo],
            upper: vec![hi],
            ..PsoConfig::paper(1, 3)
        })
        .unwrap();
        let params = [p];
        let r = pso
            .minimize(|swarm| {
                swarm
                    .iter()
                    .map(|z| (values_at(&params, z)[0] / best).log10().powi(2))
                    .collect()
            })
            .unwrap();
        values_at(&params, &r.best_position)[0]
    }

    #[test]
    fn log_scale_finds_a_minimum_in_the_lowest_decades() {
        // 30 sits in the second of six decades: a log search finds it within 1 %.
        let log = swarm_best(Scale::Log, 30.0);
        assert!((log / 30.0 - 1.0).abs() < 0.01, "{log}");
        // Every coordinate maps back inside the range, and the bounds onto themselves.
        let p = ParamRange {
            name: "ki".into(),
            lower: 1.0,
            upper: 1e6,
            scale: Scale::Log,
        };
        let (lo, hi) = p.search_bounds();
        assert_eq!((p.to_value(lo), p.to_value(hi)), (1.0, 1e6));
        assert_eq!(p.to_value(hi + 1.0), 1e6);
        assert!((p.to_value(p.to_search(1234.5)) - 1234.5).abs() < 1e-9);
        // A linear range leaves the coordinate alone.
        let lin = ParamRange {
            scale: Scale::Linear,
            ..p
        };
        assert_eq!(lin.to_value(lin.to_search(1234.5)), 1234.5);
    }

    #[test]
    fn ranges_parse_and_refuse() {
        assert_eq!(parse_range("1..1000"), Ok((1.0, 1000.0, Scale::Linear)));
        assert_eq!(parse_range(" 0 .. 2.5"), Ok((0.0, 2.5, Scale::Linear)));
        assert_eq!(parse_range("1..1e6:log"), Ok((1.0, 1e6, Scale::Log)));
        assert!(parse_range("0..1e6:log").unwrap_err().contains("above 0"));
        assert!(
            parse_range("1..10:ln")
                .unwrap_err()
                .contains("unknown scale `ln`")
        );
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
    fn itae_sums_the_named_cylinders_of_the_evidence() {
        // e = 2 mm constant for t in 0..1 s: integral t * 0.002 dt = 0.001 per cylinder.
        let mut rec = hil_engine::metrics::TrackingRecorder::default();
        for i in 0..=100 {
            rec.push(i as f64 * 0.01, 0.1, 0.102, 0.0);
        }
        let evidence = Evidence {
            cylinders: vec![("bucket".into(), rec.clone()), ("arm".into(), rec)],
            latency_us: Default::default(),
        };
        let one = itae_of(&evidence, &["bucket".into()]).unwrap();
        assert!((one - 0.001).abs() < 1e-12, "{one}");
        let both = itae_of(&evidence, &["bucket".into(), "arm".into()]).unwrap();
        assert!((both - 0.002).abs() < 1e-12, "{both}");
        assert_eq!(itae_of(&evidence, &["boom".into()]), None);
    }

    fn case(itae: f64, tv: f64) -> CaseResult {
        CaseResult {
            scenario: "c".into(),
            itae: Some(itae),
            tv: Some(tv),
            status: EvalStatus::Completed,
            deadline_misses: 0,
        }
    }

    #[test]
    fn objective_normalises_each_case_by_the_start() {
        let w = 0.5;
        let o = Objective::Normalised {
            tv_weight: w,
            start: vec![(0.01, 100.0), (2.0, 4.0)],
        };
        let start = [case(0.01, 100.0), case(2.0, 4.0)];
        assert_eq!(o.fitness(&start), 2.0 * (1.0 + w));
        // Halving one case's ITAE and doubling the other's TV.
        let j = o.fitness(&[case(0.005, 100.0), case(2.0, 8.0)]);
        assert!((j - (0.5 + w + 1.0 + 2.0 * w)).abs() < 1e-12, "{j}");
        // One failed case penalises the whole particle.
        let mut failed = case(1e-9, 1e-9);
        failed.status = EvalStatus::Penalised("crash".into());
        assert_eq!(o.fitness(&[case(0.001, 1.0), failed]), PENALTY);
        // W = 0 ignores TV, even a missing one.
        let o0 = Objective::Normalised {
            tv_weight: 0.0,
            start: vec![(0.01, f64::NAN)],
        };
        let mut no_tv = case(0.02, 0.0);
        no_tv.tv = None;
        assert_eq!(o0.fitness(&[no_tv]), 2.0);
        // The paper's ITAE is the one case's ITAE, unnormalised.
        assert_eq!(Objective::Itae.fitness(&[case(0.0123, 5.0)]), 0.0123);
    }

    #[test]
    fn a_zero_to_normalise_by_is_refused_naming_the_file() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/paper/ramp.toml");
        let s = vec![Scenario::load(&path).unwrap()];
        assert_eq!(
            Objective::from_start(&s, 0.0, &[case(0.0, 0.0)]).unwrap(),
            Objective::Itae
        );
        for (start, w, what) in [
            (case(0.0, 1.0), 1.0, "ITAE"),
            (case(1.0, 0.0), 1.0, "total variation"),
        ] {
            let e = Objective::from_start(&s, w, &[start])
                .unwrap_err()
                .to_string();
            assert!(e.contains("ramp.toml") && e.contains(what), "{e}");
        }
        // Without a TV term, a still valve is no obstacle.
        let two = vec![s[0].clone(), s[0].clone()];
        assert!(Objective::from_start(&two, 0.0, &[case(1.0, 0.0), case(1.0, 0.0)]).is_ok());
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
