//! The comparison written out: `comparison.md` (per case the paper's and the measured
//! values side by side, the improvements, then the claims) and `comparison.json` (the same
//! numbers, the claims and the inputs, for scripts).
//!
//! Why apart from the runs and the claims: what a table shows (a failed run's "failed",
//! "—" for a value that does not exist, escaped pipes) is the writers' business; the runs
//! and the claims stay data, testable without a table.

use std::fmt::Write as _;
use std::path::Path;

use super::runs::io_err;
use super::{CASES, CONTENDERS, Comparison, Entry, Metric, PaperError, Tally, claims, paper_value};

/// Improvement of `new` over `base`, %: `100 (base - new) / base`.
fn improvement(base: Option<f64>, new: Option<f64>) -> Option<f64> {
    match (base, new) {
        (Some(b), Some(n)) if b.abs() > 1e-12 => Some(100.0 * (b - n) / b),
        _ => None,
    }
}

/// Text for a Markdown table cell (a `|` would end the cell).
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// The comparison as Markdown: per case, the paper's and the measured value of each
/// metric per controller, and the improvements (PSO-SMBC over PID, PSO-NNDO-SMBC over
/// PSO-SMBC), paper and measured; then the claims. A failed run's cells read "failed"
/// (never a number), with its verdict and reason below the table; "—" is a value that
/// does not exist (the paper gives none, or the metric does not apply).
pub fn markdown(c: &Comparison) -> String {
    let f = |v: Option<f64>| v.map_or("—".to_string(), |x| format!("{x:.2}"));
    let pct = |v: Option<f64>| v.map_or("—".to_string(), |x| format!("{x:+.0} %"));
    let measured = |e: &Entry, m: Metric| match e.failure() {
        Some(_) => "failed".to_string(),
        None => f(e.value(m)),
    };
    let mut s = format!(
        "Cases `{}`, gains `{}` (`hil paper --cases {0} --gains-dir {1}`).\n\n",
        c.inputs.cases_dir.display(),
        c.inputs.gains_dir.display()
    );
    for (ci, case) in CASES.iter().enumerate() {
        let _ = writeln!(
            s,
            "### {} ({} s)\n\n\
             | metric | PID paper | PID | PSO-SMBC paper | PSO-SMBC | PSO-NNDO-SMBC paper | \
             PSO-NNDO-SMBC | SMBC vs PID paper | SMBC vs PID | NNDO vs SMBC paper | NNDO vs SMBC |\n\
             |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            c.titles[ci], c.durations[ci]
        );
        for &m in Metric::for_case(case) {
            let p: Vec<Option<f64>> = (0..3).map(|k| paper_value(case, m, k)).collect();
            let e: Vec<&Entry> = (0..3).map(|k| c.entry(ci, k)).collect();
            let v: Vec<Option<f64>> = e.iter().map(|e| e.value(m)).collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                cell(m.label()),
                f(p[0]),
                measured(e[0], m),
                f(p[1]),
                measured(e[1], m),
                f(p[2]),
                measured(e[2], m),
                pct(improvement(p[0], p[1])),
                pct(improvement(v[0], v[1])),
                pct(improvement(p[1], p[2])),
                pct(improvement(v[1], v[2])),
            );
        }
        let bad: Vec<String> = (0..3)
            .map(|k| c.entry(ci, k))
            .filter_map(|e| Some(format!("{}: {}", e.controller, e.failure()?)))
            .collect();
        if !bad.is_empty() {
            let _ = writeln!(s, "\nFailed, not comparable: {}", bad.join("; "));
        }
        s.push('\n');
    }
    s.push_str(
        "### The paper's claims, on these numbers\n\n| claim | holds | measured |\n|---|---|---|\n",
    );
    let all = claims(c);
    for cl in &all {
        let _ = writeln!(
            s,
            "| {} | {} | {} |",
            cell(&cl.claim),
            match cl.holds {
                Some(true) => "yes",
                Some(false) => "**no**",
                None => "n/a",
            },
            cell(&cl.evidence)
        );
    }
    let t = Tally::of(&all);
    let _ = write!(s, "\n**{} of {} claims hold**", t.held, all.len());
    if t.decided < all.len() {
        let _ = write!(
            s,
            " ({} not decidable: a run failed)",
            all.len() - t.decided
        );
    }
    s.push_str(".\n");
    s
}

/// `comparison.json`: per case and controller the metrics (and the paper's values),
/// then the claims.
pub fn json(c: &Comparison) -> serde_json::Value {
    let mut cases = serde_json::Map::new();
    for (ci, case) in CASES.iter().enumerate() {
        let mut ctrls = serde_json::Map::new();
        for (k, ct) in CONTENDERS.iter().enumerate() {
            let e = c.entry(ci, k);
            // A failed run's metrics are null, never zeros.
            let m = e.metrics.as_ref();
            let mut o = serde_json::json!({
                "algorithm": ct.algorithm.name(),
                "gains_file": ct.gains_file,
                "verdict": e.verdict,
                "reason": e.reason,
                "max_abs_error_mm": e.value(Metric::Max),
                "mean_abs_error_mm": e.value(Metric::Mean),
                "std_error_mm": e.value(Metric::Std),
                "rmse_mm": m.map(|m| m.rmse_mm),
                "input_total_variation": e.value(Metric::TotalVariation),
                "samples": m.map(|m| m.samples),
                "run_dir": e.run_dir,
            });
            if case.step {
                o["step"] = serde_json::json!({
                    "overshoot_mm": e.value(Metric::StepMax),
                    "overshoot_percent": m.and_then(|m| m.step.as_ref()).map(|s| s.overshoot_percent),
                    "steady_state_error_mm": e.value(Metric::SteadyState),
                    "settling_time_s": e.value(Metric::Settling),
                });
            }
            let paper: serde_json::Map<String, serde_json::Value> = Metric::for_case(case)
                .iter()
                .filter_map(|&mt| {
                    paper_value(case, mt, k).map(|v| (mt.label().to_string(), v.into()))
                })
                .collect();
            o["paper"] = paper.into();
            ctrls.insert(ct.label.to_string(), o);
        }
        cases.insert(
            case.key.to_string(),
            serde_json::json!({
                "title": c.titles[ci],
                "duration_s": c.durations[ci],
                "controllers": ctrls,
            }),
        );
    }
    let claims = claims(c);
    let tally = Tally::of(&claims);
    let gains: serde_json::Map<String, serde_json::Value> = CONTENDERS
        .iter()
        .zip(&c.inputs.gains)
        .map(|(ct, table)| {
            let v = serde_json::json!({
                "file": c.inputs.gains_dir.join(ct.gains_file),
                "values": table,
            });
            (ct.label.to_string(), v)
        })
        .collect();
    serde_json::json!({
        // 1.1: a failed run's metrics and an undecidable claim's `holds` are null.
        // 1.2: `claims_held` and `claims_decided` (of the `claims` array's length), and
        // `inputs` (the cases' and gains' directories, each gains file as read).
        "schema_version": "1.2",
        "inputs": {
            "cases_dir": c.inputs.cases_dir,
            "gains_dir": c.inputs.gains_dir,
            "gains": gains,
        },
        "cases": cases,
        "claims": claims,
        "claims_held": tally.held,
        "claims_decided": tally.decided,
    })
}

/// File names of the outputs.
pub mod files {
    /// The Markdown tables.
    pub const MARKDOWN: &str = "comparison.md";
    /// The JSON.
    pub const JSON: &str = "comparison.json";
}

/// Writes `comparison.md` and `comparison.json` into `dir`.
pub fn write(c: &Comparison, dir: &Path) -> Result<(), PaperError> {
    let p = dir.join(files::MARKDOWN);
    std::fs::write(&p, markdown(c)).map_err(io_err(&p))?;
    let p = dir.join(files::JSON);
    let text = serde_json::to_string_pretty(&json(c)).expect("the comparison serialises");
    std::fs::write(&p, text + "\n").map_err(io_err(&p))
}

#[cfg(test)]
mod tests {
    use super::super::test_comparison::{comparison, comparison_with_failed_sine_smbc};
    use super::*;

    #[test]
    fn markdown_and_json() {
        assert_eq!(improvement(Some(2.0), Some(1.0)), Some(50.0));
        let md = markdown(&comparison());
        // Pipes inside cells are escaped, so every table row has the same 11 columns.
        for line in md.lines().filter(|l| l.starts_with("| Me")) {
            assert_eq!(line.replace("\\|", "").matches('|').count(), 12, "{line}");
        }
        assert!(md.ends_with("\n**8 of 10 claims hold**.\n"), "{md}");
        let json = json(&comparison());
        assert_eq!(
            json["cases"]["sine"]["controllers"]["PID"]["paper"]["Me, max |e| (mm)"],
            3.25
        );
        assert_eq!(
            (json["claims_held"].clone(), json["claims_decided"].clone()),
            (8.into(), 10.into())
        );
        // Where the numbers came from.
        assert!(md.starts_with("Cases `cases`, gains `gains` ("), "{md}");
        assert_eq!(json["inputs"]["gains_dir"], "gains");
        let smbc = &json["inputs"]["gains"]["PSO-SMBC"];
        assert_eq!(smbc["file"], "gains/smbc_bench.toml");
        assert_eq!(smbc["values"]["algorithm"], "smbc");
        assert_eq!(smbc["values"]["k1"], 1.5);
    }

    #[test]
    fn a_failed_run_shows_no_number_in_the_tables() {
        let c = comparison_with_failed_sine_smbc();
        let md = markdown(&c);
        let sine = md
            .split("### ")
            .find(|s| s.starts_with("sine"))
            .expect("a sine section");
        let rows: Vec<Vec<String>> = sine
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| metric"))
            .map(|l| {
                l.replace("\\|", "/")
                    .split('|')
                    .map(|c| c.trim().to_string())
                    .collect()
            })
            .collect();
        assert_eq!(rows.len(), Metric::for_case(&CASES[2]).len(), "{sine}");
        for r in &rows {
            // ["", metric, PID paper, PID, SMBC paper, SMBC, NNDO paper, NNDO, 4 x improvement, ""]
            assert_eq!(r.len(), 13, "{r:?}");
            assert_eq!(r[5], "failed", "{r:?}");
            assert_ne!(r[3], "failed", "{r:?}");
            assert_ne!(r[7], "failed", "{r:?}");
            // Measured improvements that involve the failed run: none.
            assert_eq!((r[9].as_str(), r[11].as_str()), ("—", "—"), "{r:?}");
        }
        assert!(
            sine.contains("Failed, not comparable: PSO-SMBC: controller_fault (controller exited"),
            "{sine}"
        );
        // Only the failed case's table has "failed" cells.
        assert_eq!(md.matches("| failed |").count(), rows.len(), "{md}");
        let claim_rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| sine: ")).collect();
        assert_eq!(claim_rows.len(), 4, "{md}");
        for l in &claim_rows {
            assert!(l.contains(" | n/a | "), "{l}");
            // The reason's pipe is escaped: the row keeps its 3 columns.
            assert_eq!(l.replace("\\|", "").matches('|').count(), 4, "{l}");
        }

        let json = json(&c);
        let e = &json["cases"]["sine"]["controllers"]["PSO-SMBC"];
        assert_eq!(e["verdict"], "controller_fault");
        for f in [
            "max_abs_error_mm",
            "mean_abs_error_mm",
            "std_error_mm",
            "rmse_mm",
            "input_total_variation",
            "samples",
        ] {
            assert!(e[f].is_null(), "{f}: {}", e[f]);
        }
        assert!(json["cases"]["sine"]["controllers"]["PID"]["max_abs_error_mm"].is_number());
        let holds: Vec<&serde_json::Value> = json["claims"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["claim"].as_str().unwrap().starts_with("sine"))
            .map(|c| &c["holds"])
            .collect();
        assert_eq!(holds.len(), 4);
        assert!(holds.iter().all(|h| h.is_null()), "{holds:?}");
        // The sine's 4 claims are not decidable; of the other 6, the ramp's std fails.
        assert_eq!(
            (json["claims_held"].clone(), json["claims_decided"].clone()),
            (5.into(), 6.into())
        );
        assert!(
            markdown(&c).ends_with("**5 of 10 claims hold** (4 not decidable: a run failed).\n"),
            "{}",
            markdown(&c)
        );
    }
}
