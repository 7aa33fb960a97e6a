//! The paper's side of the comparison: its published values (Tables 4 and 5, `docs/paper.md`,
//! "The paper, digested") and its claims, each decided on the measured numbers alone, and
//! their tally.
//!
//! Why from the numbers only: a claim is the paper's ordering of the three controllers
//! (issue 5's "Must show"); whether this bench shows it must not depend on anything but
//! what was measured, and a run that failed leaves its claims undecided, never decided.

use serde::Serialize;

use super::{CASES, CONTENDERS, Case, Comparison, Entry, Metric};

/// The paper's value (Tables 4 and 5; `docs/paper.md`, "The paper, digested" 9) of a metric
/// for a case and a controller (index into [`CONTENDERS`]); `None` where the paper gives
/// none.
pub fn paper_value(case: &Case, metric: Metric, contender: usize) -> Option<f64> {
    let row: [f64; 3] = match (case.step, case.key, metric) {
        (true, _, Metric::Mean) => [2.90, 2.63, 1.15],
        (true, _, Metric::Std) => [4.25, 3.29, 2.90],
        (true, _, Metric::StepMax) => [3.97, 2.93, 1.81],
        (true, _, Metric::SteadyState) => [0.03, 0.02, 0.0],
        (true, _, Metric::Settling) => [0.75, 0.62, 0.37],
        (false, "sine", Metric::Max) => [3.25, 1.67, 0.45],
        (false, "sine", Metric::Mean) => [1.52, 0.58, 0.24],
        (false, "sine", Metric::Std) => [0.82, 0.40, 0.12],
        (false, "ramp", Metric::Max) => [2.06, 0.91, 0.78],
        (false, "ramp", Metric::Mean) => [1.18, 0.62, 0.22],
        (false, "ramp", Metric::Std) => [0.53, 0.15, 0.08],
        _ => return None,
    };
    Some(row[contender])
}

/// One of the paper's orderings, checked on the measured numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    /// The claim in words.
    pub claim: String,
    /// Whether the measured numbers show it; `None` (`null` in `comparison.json`, "n/a"
    /// in the table) when it cannot be decided: a contender's run failed.
    pub holds: Option<bool>,
    /// The numbers it was decided on, or why a contender has none.
    pub evidence: String,
}

/// The claim `claim` on metric `m` of case `ci`: decided by `order(PID, PSO-SMBC,
/// PSO-NNDO-SMBC)` when all three have a value, not decidable otherwise.
fn claim(
    c: &Comparison,
    ci: usize,
    m: Metric,
    unit: &str,
    claim: String,
    order: impl Fn(f64, f64, f64) -> bool,
) -> Claim {
    let entries: Vec<&Entry> = (0..CONTENDERS.len()).map(|k| c.entry(ci, k)).collect();
    let v: Vec<Option<f64>> = entries.iter().map(|e| e.value(m)).collect();
    let holds = match (v[0], v[1], v[2]) {
        (Some(p), Some(s), Some(n)) => Some(order(p, s, n)),
        _ => None,
    };
    let evidence = entries
        .iter()
        .zip(&v)
        .map(|(e, v)| match (e.failure(), v) {
            (Some(why), _) => format!("{}: {why}", e.controller),
            (None, Some(x)) => format!("{} {x:.3}{unit}", e.controller),
            (None, None) => format!("{} -", e.controller),
        })
        .collect::<Vec<_>>()
        .join(", ");
    Claim {
        claim,
        holds,
        evidence,
    }
}

/// Checks the claims of the paper (issue 5's "Must show") on `c`.
pub fn claims(c: &Comparison) -> Vec<Claim> {
    let mut out = Vec::new();
    for (ci, case) in CASES.iter().enumerate() {
        if case.step {
            continue;
        }
        for m in [Metric::Max, Metric::Mean, Metric::Std] {
            out.push(claim(
                c,
                ci,
                m,
                "",
                format!(
                    "{}: {}: PSO-NNDO-SMBC < PSO-SMBC < PID",
                    case.key,
                    m.label()
                ),
                |p, s, n| n < s && s < p,
            ));
        }
    }
    for (ci, case) in CASES.iter().enumerate() {
        out.push(claim(
            c,
            ci,
            Metric::TotalVariation,
            " V",
            format!("{}: PSO-NNDO-SMBC has the lowest input TV", case.key),
            |p, s, n| n < s && n < p,
        ));
    }
    out
}

/// How many claims hold and how many could be decided at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tally {
    /// Claims whose `holds` is `Some(true)`.
    pub held: usize,
    /// Claims whose `holds` is not `None`.
    pub decided: usize,
}

impl Tally {
    /// The tally of `claims`.
    pub fn of(claims: &[Claim]) -> Self {
        Self {
            held: claims.iter().filter(|c| c.holds == Some(true)).count(),
            decided: claims.iter().filter(|c| c.holds.is_some()).count(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_comparison::{comparison, comparison_with_failed_sine_smbc};
    use super::*;

    #[test]
    fn claims_follow_the_numbers() {
        let c = comparison();
        let cl = claims(&c);
        assert_eq!(cl.len(), 6 + 4);
        let failed: Vec<&str> = cl
            .iter()
            .filter(|c| c.holds != Some(true))
            .map(|c| c.claim.as_str())
            .collect();
        assert_eq!(failed.len(), 2, "{failed:?}");
        assert!(failed[0].starts_with("ramp: sigma_e"), "{failed:?}");
        assert!(
            failed[1].starts_with("sine: PSO-NNDO-SMBC has the lowest"),
            "{failed:?}"
        );
    }

    #[test]
    fn paper_values() {
        assert_eq!(paper_value(&CASES[2], Metric::Max, 2), Some(0.45));
        assert_eq!(paper_value(&CASES[3], Metric::Std, 1), Some(0.15));
        assert_eq!(paper_value(&CASES[0], Metric::Settling, 0), Some(0.75));
        assert_eq!(paper_value(&CASES[0], Metric::Max, 0), None);
        assert_eq!(paper_value(&CASES[2], Metric::TotalVariation, 0), None);
    }

    #[test]
    fn a_failed_run_makes_its_claims_not_decidable() {
        let c = comparison_with_failed_sine_smbc();
        assert_eq!(c.failed().len(), 1);
        assert_eq!(c.failed()[0].controller, "PSO-SMBC");
        let cl = claims(&c);
        assert_eq!(cl.len(), 6 + 4);
        for cl in &cl {
            if cl.claim.starts_with("sine") {
                assert_eq!(cl.holds, None, "{cl:?}");
                assert!(
                    cl.evidence.contains(
                        "PSO-SMBC: controller_fault (controller exited with status 2 | before"
                    ),
                    "{cl:?}"
                );
                // The others' numbers are still shown.
                assert!(cl.evidence.contains("PID 3.000") || cl.evidence.contains("PID 0.500"));
                assert!(cl.evidence.contains("PSO-NNDO-SMBC 1.000"), "{cl:?}");
            } else {
                assert!(cl.holds.is_some(), "{cl:?}");
            }
        }
        // The other cases are decided as without the failure.
        let other = |c: &Comparison| -> Vec<Claim> {
            claims(c)
                .into_iter()
                .filter(|c| !c.claim.starts_with("sine"))
                .collect()
        };
        assert_eq!(other(&c), other(&comparison()));
    }
}
