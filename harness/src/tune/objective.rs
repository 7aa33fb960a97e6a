//! What a particle scores: each run's ITAE and command total variation, the evaluation
//! of all its runs, and the [`Objective`] that turns them into one fitness (see the
//! module docs of [`super`] for the method).

use hil_engine::report::Evidence;
use hil_engine::scenario::Scenario;
use serde::Serialize;

use super::{PENALTY, TuneError};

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
