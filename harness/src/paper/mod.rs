//! `hil paper`: the comparison of Tao et al. (2025), section 9, reproduced on
//! bench_cylinder — PID, PSO-SMBC and PSO-NNDO-SMBC on the step-extend, step-retract,
//! sine and ramp cases of `fixtures/paper/`, next to the paper's Tables 4 and 5.
//!
//! # What is compared
//!
//! Each of the 12 runs is a lockstep run of the case's scenario with the controller
//! command's `--algo` and `--gains` replaced ([`crate::tune::command`]) by the
//! controller's algorithm and its gains file (`<gains_dir>/{pid,smbc,nndo_smbc}_bench.toml`,
//! the gains `hil tune` found). The metrics are the run report's ([`hil_engine::metrics`]):
//!
//! | paper | here |
//! |---|---|
//! | `Me` | `max_abs_error_mm` |
//! | `mu_e` | `mean_abs_error_mm` |
//! | `sigma_e` | `std_error_mm` (std of \|e\| about its mean) |
//! | `Ms`, "maximum step error" | the overshoot beyond the target, mm (our reading: the paper's Ms of 2-4 mm on a 100 mm step cannot be the error at the step itself) |
//! | `se` | `steady_state_error_mm` (\|e\| at the last sample) |
//! | `ts` | `settling_time_s` (2 % band, after the step) |
//! | — | `input_total_variation` = sum \|u_k - u_k-1\|, V: the paper's "smoother input", as a number |
//!
//! The paper gives one step table; both step cases are shown against it.
//!
//! # The claims
//!
//! [`claims()`] checks, from the measured numbers only, the orderings the paper reports
//! (issue 5's "Must show"): on the sine and ramp, PSO-NNDO-SMBC below PSO-SMBC below PID
//! on max, mean and std of the error; PSO-NNDO-SMBC with the lowest input total variation.
//! Each claim is printed as holding or not; nothing is tuned or chosen here.
//!
//! # Failed runs
//!
//! A run that ends in a controller fault (the controller exits at start, crashes, trips
//! the safe state) has no tracking to compare: whatever the report measured before the
//! end would read as near-perfect (a rod at rest on a step's start is 0.000 mm off).
//! Such an [`Entry`] has no metrics; its table cells read "failed" with the verdict and
//! reason below the table, `comparison.json` has `null` for its numbers, and every claim
//! that needs it is not decidable ("n/a", `holds: null`), its evidence naming the
//! failure. `hil paper` then exits 1.
//!
//! # Titles
//!
//! A case's title in the tables and `comparison.json` describes the reference its file
//! holds (`sine 125 mm, 0.325 Hz`, from `kind` and its parameters: [`case_title`]), not
//! the paper's case of that name, so that with `--cases DIR` the tables say what ran. The
//! paper's values beside it stay the paper's case's.
//!
//! | file | job |
//! |---|---|
//! | `mod.rs` | the cases, the contenders and the metrics of the tables |
//! | `runs.rs` | the 12 runs: inputs checked, cases read and titled, runs in parallel, the [`Comparison`] |
//! | `claims.rs` | the paper's published values (Tables 4 and 5) and its claims, decided and tallied |
//! | `writers.rs` | `comparison.md` and `comparison.json` |

mod claims;
mod runs;
mod writers;

use controllers::Algorithm;
use serde::Serialize;

pub use claims::{Claim, Tally, claims, paper_value};
pub use runs::{Comparison, Entry, Inputs, PaperError, PaperSpec, case_title, run};
pub use writers::{files, json, markdown, write};

/// The cylinder the paper's cases control.
pub(crate) const CYLINDER: &str = "bucket";

/// One of the paper's test cases (its title comes from its file: [`Comparison::titles`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Case {
    /// Key in `comparison.json` and the file stem in the cases directory.
    pub key: &'static str,
    /// A step case (step metrics, the paper's step table).
    pub step: bool,
}

/// The four cases, in the paper's order.
pub const CASES: [Case; 4] = [
    Case {
        key: "step_extend",
        step: true,
    },
    Case {
        key: "step_retract",
        step: true,
    },
    Case {
        key: "sine",
        step: false,
    },
    Case {
        key: "ramp",
        step: false,
    },
];

/// One of the compared controllers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Contender {
    /// Name in the tables (the paper's).
    pub label: &'static str,
    /// Algorithm of `bench-controller`.
    #[serde(serialize_with = "ser_algo")]
    pub algorithm: Algorithm,
    /// Gains file name in the gains directory.
    pub gains_file: &'static str,
}

fn ser_algo<S: serde::Serializer>(a: &Algorithm, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(a.name())
}

/// The three controllers, baseline first.
pub const CONTENDERS: [Contender; 3] = [
    Contender {
        label: "PID",
        algorithm: Algorithm::Pid,
        gains_file: "pid_bench.toml",
    },
    Contender {
        label: "PSO-SMBC",
        algorithm: Algorithm::Smbc,
        gains_file: "smbc_bench.toml",
    },
    Contender {
        label: "PSO-NNDO-SMBC",
        algorithm: Algorithm::NndoSmbc,
        gains_file: "nndo_smbc_bench.toml",
    },
];

/// A metric of the tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// `Me`, mm.
    Max,
    /// `mu_e`, mm.
    Mean,
    /// `sigma_e`, mm.
    Std,
    /// `Ms`, mm (overshoot).
    StepMax,
    /// `se`, mm.
    SteadyState,
    /// `ts`, s.
    Settling,
    /// Input total variation, V.
    TotalVariation,
}

impl Metric {
    /// Label in the tables.
    pub fn label(self) -> &'static str {
        match self {
            Metric::Max => "Me, max |e| (mm)",
            Metric::Mean => "mu_e, mean |e| (mm)",
            Metric::Std => "sigma_e, std (mm)",
            Metric::StepMax => "Ms, overshoot (mm)",
            Metric::SteadyState => "se, steady state (mm)",
            Metric::Settling => "ts, settling (s)",
            Metric::TotalVariation => "input TV (V)",
        }
    }

    /// The metrics shown for a case (the paper's rows, plus Me for steps and the TV).
    pub fn for_case(case: &Case) -> &'static [Metric] {
        if case.step {
            &[
                Metric::Max,
                Metric::Mean,
                Metric::Std,
                Metric::StepMax,
                Metric::SteadyState,
                Metric::Settling,
                Metric::TotalVariation,
            ]
        } else {
            &[
                Metric::Max,
                Metric::Mean,
                Metric::Std,
                Metric::TotalVariation,
            ]
        }
    }
}

#[cfg(test)]
pub(crate) mod test_comparison {
    //! A [`Comparison`] built by hand, for the claims' and the writers' tests.

    use std::path::PathBuf;

    use hil_engine::metrics::TrackingMetrics;
    use hil_engine::report::Verdict;

    use super::*;

    pub(crate) fn entry(
        case: &'static str,
        k: usize,
        max: f64,
        mean: f64,
        std: f64,
        tv: f64,
    ) -> Entry {
        Entry {
            case,
            controller: CONTENDERS[k].label,
            verdict: "pass",
            reason: String::new(),
            metrics: Some(TrackingMetrics {
                max_abs_error_mm: max,
                mean_abs_error_mm: mean,
                std_error_mm: std,
                command_total_variation_v: tv,
                ..TrackingMetrics::default()
            }),
            step_size_m: None,
            run_dir: PathBuf::new(),
        }
    }

    /// Every case gets PID 3, SMBC 2, NNDO 1 (the paper's ordering), except the ramp's
    /// std, where NNDO is worst, and the sine's TV, where PID is lowest.
    pub(crate) fn comparison() -> Comparison {
        let mut entries = Vec::new();
        for case in &CASES {
            for k in 0..3 {
                let v = 3.0 - k as f64;
                let std = if case.key == "ramp" && k == 2 { 9.0 } else { v };
                let tv = if case.key == "sine" && k == 0 { 0.5 } else { v };
                entries.push(entry(case.key, k, v, v, std, tv));
            }
        }
        Comparison {
            entries,
            durations: vec![1.0; 4],
            titles: CASES.iter().map(|c| c.key.replace('_', " ")).collect(),
            inputs: Inputs {
                cases_dir: "cases".into(),
                gains_dir: "gains".into(),
                gains: CONTENDERS
                    .iter()
                    .map(|c| {
                        format!("algorithm = \"{}\"\nk1 = 1.5\n", c.algorithm.name())
                            .parse()
                            .unwrap()
                    })
                    .collect(),
            },
        }
    }

    /// [`comparison`] with PSO-SMBC's sine run failed as `run` records it: the verdict,
    /// the reason, no metrics.
    pub(crate) fn comparison_with_failed_sine_smbc() -> Comparison {
        let mut c = comparison();
        let ci = CASES.iter().position(|c| c.key == "sine").unwrap();
        let e = &mut c.entries[ci * CONTENDERS.len() + 1];
        e.verdict = Verdict::ControllerFault.as_str();
        e.reason = "controller exited with status 2 | before its first heartbeat".into();
        e.metrics = None;
        c
    }
}
