//! The run's reports as files: `report.json`, `junit.xml`, `report.md` with its SVG
//! charts ([`markdown()`]), and the terminal summary — all written from the engine's typed
//! [`Report`], never from files read back.
//!
//! `junit.xml` has one test case per pass criterion, so a CI server shows which limit a
//! controller broke, plus one for the run itself (a controller fault or an abort fails it).

use std::path::Path;
use std::time::Duration;

use hil_engine::record::RecordError;
use hil_engine::report::{Outcome, Report, Verdict};
use quick_junit::{NonSuccessKind, TestCase, TestCaseStatus, TestSuite};

use crate::plot::PlotError;

mod markdown;

pub use markdown::{PLOTS_DIR, REPORT_MD_FILE, chart_files, markdown};

/// The reports of a run could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file of the run directory (`report.json`, `junit.xml`, `report.md`).
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A chart of `report.md` (the error names the file).
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// The report's file name.
pub const REPORT_FILE: &str = "report.json";
/// The JUnit file's name.
pub const JUNIT_FILE: &str = "junit.xml";

/// Writes `report.json`, `junit.xml` and the human report (`report.md` and its charts
/// in `plots/`, see [`markdown()`]) into the run's directory.
pub fn write(outcome: &Outcome) -> Result<(), ReportError> {
    let (report, dir) = (&outcome.report, outcome.out_dir.as_path());
    let mut json = serde_json::to_string_pretty(report).unwrap_or_default();
    json.push('\n');
    write_file(&dir.join(REPORT_FILE), &json)?;
    write_file(&dir.join(JUNIT_FILE), &junit(report))?;
    markdown::write(outcome, dir)
}

/// Writes one file of the run directory.
fn write_file(path: &Path, text: &str) -> Result<(), RecordError> {
    std::fs::write(path, text).map_err(|source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The JUnit XML text: one test suite for the run, one test case for the run itself (a
/// controller fault or an abort fails it) and one per criterion.
pub fn junit(report: &Report) -> String {
    let run_ok = matches!(report.verdict, Verdict::Pass | Verdict::Fail);
    let mut suite = TestSuite::new(report.scenario.as_str());
    suite.set_time(Duration::from_secs_f64(report.wall_time_s.max(0.0)));
    let mut run = TestCase::new(
        "run",
        status(!run_ok, report.verdict.as_str(), &report.reason),
    );
    run.set_classname(report.scenario.as_str());
    suite.add_test_case(run);
    for c in &report.criteria {
        let v = c.value.map_or("none".to_string(), |v| format!("{v:.4}"));
        let mut case = TestCase::new(
            c.name.as_str(),
            status(
                !c.passed,
                &format!("{v} > {}", c.limit),
                &format!("value {v}, limit {}", c.limit),
            ),
        );
        case.set_classname(report.scenario.as_str());
        suite.add_test_case(case);
    }
    junit_text(suite)
}

/// A test case's status: a failure with `message` and `description`, or a success.
pub(crate) fn status(failed: bool, message: &str, description: &str) -> TestCaseStatus {
    if !failed {
        return TestCaseStatus::success();
    }
    let mut s = TestCaseStatus::non_success(NonSuccessKind::Failure);
    s.set_message(message).set_description(description);
    s
}

/// One suite as a JUnit file's text.
pub(crate) fn junit_text(suite: TestSuite) -> String {
    let mut r = quick_junit::Report::new("hil");
    r.add_test_suite(suite);
    // Serialising to a String cannot fail on I/O; the data model is always valid XML.
    r.to_string().unwrap_or_default()
}

/// The terminal summary.
pub fn summary(outcome: &Outcome) -> String {
    let report = &outcome.report;
    let mut s = format!(
        "scenario {}  verdict {}  ({})\n  sim {:.3} s in {:.3} s wall: {:.1}x real time; seed {}\n",
        report.scenario,
        report.verdict.as_str().to_uppercase(),
        report.reason,
        report.sim_time_s,
        report.wall_time_s,
        report.realtime_factor,
        report.seed
    );
    s.push_str("  cylinder   max|e| mm  mean|e| mm   std mm   rmse mm\n");
    for (name, c) in &report.cylinders {
        let m = &c.metrics;
        s.push_str(&format!(
            "  {name:<9} {:>10.3} {:>11.3} {:>8.3} {:>9.3}\n",
            m.max_abs_error_mm, m.mean_abs_error_mm, m.std_error_mm, m.rmse_mm
        ));
    }
    let c = &report.can;
    s.push_str(&format!(
        "  can: {} frames, load {:.1} %, deadline misses {}, bad frames {}, latency p50/p99/max {:.0}/{:.0}/{:.0} us\n",
        c.frames_total,
        c.bus_load_percent,
        c.deadline_misses,
        c.bad_frames.total(),
        c.latency_us.p50,
        c.latency_us.p99,
        c.latency_us.max
    ));
    if !c.periods.is_empty() {
        use hil_engine::metrics::FrameSource;
        let worst = |source: FrameSource| {
            c.periods
                .iter()
                .filter(|p| p.source == source && p.frames > 1)
                .fold(0.0f64, |m, p| m.max(p.jitter_us))
        };
        s.push_str(&format!(
            "  period jitter (worst id): plant {:.0} us, controller {:.0} us\n",
            worst(FrameSource::Plant),
            worst(FrameSource::Controller)
        ));
    }
    let injected: Vec<String> = report
        .fault_counts
        .iter()
        .filter(|(kind, _)| {
            report
                .faults
                .iter()
                .any(|e| &e.kind == *kind && e.layer.is_some())
        })
        .map(|(kind, n)| format!("{kind} {n}"))
        .collect();
    if !injected.is_empty() {
        s.push_str(&format!("  faults injected: {}\n", injected.join(", ")));
    }
    if !report.criteria.is_empty() {
        s.push_str("  criterion                         value      limit  result\n");
        for k in &report.criteria {
            let v = k.value.map_or("-".to_string(), |v| format!("{v:.3}"));
            s.push_str(&format!(
                "  {:<30} {:>9} {:>10.3}  {}\n",
                k.name,
                v,
                k.limit,
                if k.passed { "pass" } else { "FAIL" }
            ));
        }
    }
    s.push_str(&format!("  run directory: {}\n", outcome.out_dir.display()));
    s.push_str(&format!(
        "  human report: {}\n",
        outcome.out_dir.join(REPORT_MD_FILE).display()
    ));
    s
}
