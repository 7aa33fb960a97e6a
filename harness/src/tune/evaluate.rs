//! Running a particle: each scenario as a real lockstep run with the particle's gains
//! file, on its own bus and in its own directory, and the checks done before the first
//! run ([`TuneSpec::check`]).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use controllers::{Algorithm, Pso, PsoConfig};
use hil_engine::report::Verdict;
use hil_engine::runner::{self, RunOptions};
use hil_engine::scenario::Scenario;

use plant_models::Registry;

use super::{
    CaseResult, EvalStatus, ParamRange, Substitution, TuneError, TuneSpec, io_err, itae_of,
    substitute,
};

/// One scenario as the evaluator runs it.
pub(super) struct Case {
    scenario: Scenario,
    /// The controlled cylinders (the scenario's references).
    cylinders: Vec<String>,
}

pub(super) struct Evaluator<'a> {
    spec: &'a TuneSpec,
    pub(super) names: Vec<String>,
    pub(super) cases: Vec<Case>,
    stop: Option<&'a AtomicBool>,
}

impl Evaluator<'_> {
    /// Where scenario `k`'s run of an evaluation in `base` goes: `base` itself with one
    /// scenario (the layout of single-scenario tunings), `base/<name>` with several.
    pub(super) fn case_dir(&self, base: &Path, k: usize) -> PathBuf {
        if self.cases.len() == 1 {
            base.to_path_buf()
        } else {
            base.join(&self.cases[k].scenario.file.name)
        }
    }

    /// Scenario `k`'s controller command with the gains (file `gains`, `values`)
    /// substituted; an error names the scenario's file.
    pub(super) fn command(
        &self,
        k: usize,
        gains: &Path,
        values: &[f64],
    ) -> Result<Vec<String>, TuneError> {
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
    pub(super) fn check_commands(&self, values: &[f64]) -> Result<(), TuneError> {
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
    pub(super) fn run_case(
        &self,
        dir: &Path,
        k: usize,
        values: &[f64],
    ) -> Result<CaseResult, TuneError> {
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
pub(super) fn checked<'a>(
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
