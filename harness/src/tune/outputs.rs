//! What a tuning writes: the best gains, the convergence and evaluations tables, the
//! summary and the convergence plot.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use controllers::Algorithm;

use super::{
    EvalStatus, Evaluation, Objective, PENALTY, ParamRange, Scale, TuneError, TuneOutcome,
    TuneSpec, io_err,
};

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
