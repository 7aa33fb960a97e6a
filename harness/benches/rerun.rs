//! What recording for the rerun viewer costs: a 60 s run at 500 Hz (30 000 ticks) in
//! lockstep with and without `--rerun save`, and `hil view` rebuilding the recording from
//! the run's files. Issue 6's budget: under 2 s of extra wall time, under 50 MB of `.rrd`.
//!
//! A bench binary rather than criterion, for the same reason as `lockstep`: a sample is a
//! whole run. Runs alternate (plain, recorded, plain, ...) so that a noisy neighbour hits
//! both alike; the figure is the difference of the medians.
//!
//! ```text
//! cargo build -p controllers --bin bench-controller
//! cargo bench -p harness --bench rerun --profile dev   # HIL_BENCH_RUNS=N (default 3)
//! ```
//!
//! The dev profile (dependencies optimised, ours at opt-level 1) reuses the rerun SDK the
//! tests built; `--release` works too, after a release build of the SDK (~20 min).

mod common;

use std::cell::RefCell;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use harness::view::{self, RunRecording};
use hil_engine::report::Verdict;
use hil_engine::runner::{self, RunOptions};
use hil_rerun::SinkSpec;

const BUILD: &str =
    "cargo build -p controllers --bin bench-controller (or --release for a release bench)";

struct Case {
    name: &'static str,
    scenario: &'static str,
}

const CASES: [Case; 2] = [
    Case {
        name: "bench_cylinder",
        scenario: "fixtures/scenarios/bucket_step.toml",
    },
    Case {
        name: "excavator",
        scenario: "fixtures/scenarios/excavator_dig.toml",
    },
];

const DURATION_S: f64 = 60.0;

/// One run: wall time of `runner::run` (and of finishing the recording), and the `.rrd` size.
fn once(case: &Case, controller: &Path, out: &Path, record: bool) -> Result<(f64, u64), String> {
    let scenario = common::scenario(case.scenario, Some(DURATION_S), controller)?;
    let prepared = common::prepare(scenario, out)?;
    let started = Instant::now();
    let outcome = if record {
        let layout = view::layout_of(&prepared).map_err(|e| e.to_string())?;
        let rec = RunRecording::start(&[SinkSpec::Save(None)], out, &layout, true)
            .map_err(|e| e.to_string())?;
        let cell = RefCell::new(rec);
        let mut outcome = runner::run(
            prepared,
            &RunOptions {
                observer: Some(&cell),
                ..RunOptions::default()
            },
        )
        .map_err(|e| e.to_string())?;
        let report = &mut outcome.report;
        report.rerun = cell.into_inner().finish(report);
        if !report.rerun.iter().all(|s| s.complete) {
            return Err(format!(
                "{}: recording incomplete: {:?}",
                case.name, report.rerun
            ));
        }
        outcome
    } else {
        runner::run(prepared, &RunOptions::default()).map_err(|e| e.to_string())?
    };
    let wall = started.elapsed().as_secs_f64();
    // For `hil view` afterwards (not timed).
    harness::report::write(&outcome).map_err(|e| e.to_string())?;
    let report = &outcome.report;
    if report.verdict != Verdict::Pass {
        return Err(format!(
            "{}: verdict {} ({})",
            case.name,
            report.verdict.as_str(),
            report.reason
        ));
    }
    let size = std::fs::metadata(out.join(hil_rerun::DEFAULT_FILE))
        .map(|m| m.len())
        .unwrap_or(0);
    Ok((wall, size))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> ExitCode {
    let runs: usize = std::env::var("HIL_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3)
        .max(1);
    let controller = match common::controller(BUILD) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rerun bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "rerun bench: {runs} runs each of {DURATION_S} s simulated at 500 Hz, lockstep, plain and with --rerun save"
    );
    let mut ok = true;
    for case in &CASES {
        let (mut plain, mut recorded, mut size) = (Vec::new(), Vec::new(), 0);
        let mut rebuild = Vec::new();
        for _ in 0..runs {
            for record in [false, true] {
                let dir = match tempfile::tempdir() {
                    Ok(d) => d,
                    Err(e) => {
                        eprintln!("rerun bench: {e}");
                        return ExitCode::FAILURE;
                    }
                };
                match once(case, &controller, dir.path(), record) {
                    Ok((wall, bytes)) if record => {
                        recorded.push(wall);
                        size = size.max(bytes);
                        // hil view on the same directory.
                        let started = Instant::now();
                        let r = view::rebuild(
                            dir.path(),
                            &[SinkSpec::Save(Some(dir.path().join("view.rrd")))],
                        );
                        match r {
                            Ok(s) if s.iter().all(|s| s.complete) => {
                                rebuild.push(started.elapsed().as_secs_f64())
                            }
                            other => {
                                eprintln!("rerun bench: {}: hil view failed: {other:?}", case.name);
                                ok = false;
                            }
                        }
                    }
                    Ok((wall, _)) => plain.push(wall),
                    Err(e) => {
                        eprintln!("rerun bench: {e}");
                        ok = false;
                    }
                }
            }
        }
        if plain.is_empty() || recorded.is_empty() {
            continue;
        }
        let (p, r) = (median(&mut plain), median(&mut recorded));
        let extra = r - p;
        let mb = size as f64 / 1e6;
        println!(
            "{:<15} plain {p:.2} s, recorded {r:.2} s: +{extra:.2} s of wall time (budget 2 s); recording.rrd {mb:.1} MB (budget 50 MB); hil view {:.2} s",
            case.name,
            if rebuild.is_empty() {
                f64::NAN
            } else {
                median(&mut rebuild)
            }
        );
        ok &= extra < 2.0 && mb < 50.0;
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
