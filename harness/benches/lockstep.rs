//! Lockstep benchmark: the real `hil run` tick loop against the real controller process
//! over the virtual bus, as fast as the two can go.
//!
//! A bench binary rather than criterion: one sample is a whole run (a controller process
//! spawned, thousands of ticks, the logs written), and the figure that matters is the
//! real-time factor of the tick loop — simulated seconds per wall second, what
//! `report.json` calls `realtime_factor` — and its spread over runs on a shared machine,
//! not a mean over micro-iterations. Run (the controller binary must be built first, in
//! the same profile):
//!
//! ```text
//! cargo build --release -p controllers --bin bench-controller
//! cargo bench -p harness --bench lockstep            # HIL_BENCH_RUNS=N (default 5)
//! ```
//!
//! Cases, each through [`hil_engine::runner::run`] exactly as `hil run` calls it (scenario
//! loaded and checked, plant from the registry, controller spawned and supervised,
//! `bus.log` and `signals.csv` written to a temporary run directory):
//!
//! * `bench_cylinder`: `fixtures/scenarios/bucket_step.toml` (2 ms period) for 10 s of
//!   simulated time, `bench-controller --algo pid`, bucket-only bus profile;
//! * `excavator`: `fixtures/scenarios/excavator_dig.toml` (three cylinders, `Ref_All`),
//!   `bench-controller --cylinders bucket,arm,boom`.
//!
//! For each: the median real-time factor over the runs (and min/max), ticks per second
//! and wall time per tick, the median controller round trip (`Sync` sent to `Valve_Cmd`
//! received, p50 of each run), and the issue's target. A run that does not pass (deadline
//! misses, a controller fault) makes the benchmark fail: its speed would mean nothing.

mod common;

use std::path::Path;
use std::process::ExitCode;

use hil_engine::report::Verdict;
use hil_engine::runner::{self, RunOptions};

/// One benchmark case.
struct Case {
    name: &'static str,
    scenario: &'static str,
    /// Simulated seconds per run (`None`: the scenario's duration).
    duration: Option<f64>,
    /// The real-time factor issue 4 asks for.
    target: f64,
}

const CASES: [Case; 2] = [
    Case {
        name: "bench_cylinder",
        scenario: "fixtures/scenarios/bucket_step.toml",
        duration: Some(10.0),
        target: 100.0,
    },
    Case {
        name: "excavator",
        scenario: "fixtures/scenarios/excavator_dig.toml",
        duration: None,
        target: 30.0,
    },
];

/// One run's figures.
struct Sample {
    rtf: f64,
    latency_p50_us: f64,
}

fn run_once(case: &Case, controller: &Path, out: &Path) -> Result<Sample, String> {
    // The scenario's own command line, with this build's controller binary.
    let scenario = common::scenario(case.scenario, case.duration, controller)?;
    let prepared = common::prepare(scenario, out)?;
    let report = runner::run(prepared, &RunOptions::default())
        .map_err(|e| e.to_string())?
        .report;
    if report.verdict != Verdict::Pass || report.can.deadline_misses != 0 {
        return Err(format!(
            "run did not pass: verdict {:?} ({}), {} deadline misses",
            report.verdict, report.reason, report.can.deadline_misses
        ));
    }
    Ok(Sample {
        rtf: report.realtime_factor,
        latency_p50_us: report.can.latency_us.p50,
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() -> ExitCode {
    // `cargo bench -- --list` and test-harness flags: nothing to list.
    if std::env::args().any(|a| a == "--list") {
        return ExitCode::SUCCESS;
    }
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let runs: usize = std::env::var("HIL_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(5);
    let controller =
        match common::controller("cargo build --release -p controllers --bin bench-controller") {
            Ok(c) => c,
            Err(e) => {
                eprintln!("lockstep bench: {e}");
                return ExitCode::FAILURE;
            }
        };
    // The figures depend on what else runs: say so beside them.
    println!(
        "lockstep bench: {} CPUs, load average {} (before the runs), {runs} runs per case",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        std::fs::read_to_string("/proc/loadavg")
            .ok()
            .and_then(|l| l.split_whitespace().next().map(str::to_string))
            .unwrap_or_else(|| "unknown".into())
    );
    let tmp = tempfile::tempdir().expect("temporary directory");
    let mut ok = true;
    for case in CASES
        .iter()
        .filter(|c| filter.as_deref().is_none_or(|f| c.name.contains(f)))
    {
        let mut samples = Vec::with_capacity(runs);
        for i in 0..runs {
            let out = tmp.path().join(format!("{}-{i}", case.name));
            match run_once(case, &controller, &out) {
                Ok(s) => samples.push(s),
                Err(e) => {
                    eprintln!("lockstep bench: {}: {e}", case.name);
                    ok = false;
                    break;
                }
            }
            let _ = std::fs::remove_dir_all(&out);
        }
        if samples.len() < runs {
            continue;
        }
        let rtfs: Vec<f64> = samples.iter().map(|s| s.rtf).collect();
        let (lo, hi) = rtfs
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &r| (l.min(r), h.max(r)));
        let rtf = median(rtfs);
        let latency = median(samples.iter().map(|s| s.latency_p50_us).collect());
        // 2 ms period in both scenarios.
        let period = 0.002;
        println!(
            "lockstep {:<15} median of {runs}: {rtf:6.1}x real time (min {lo:.1}, max {hi:.1}); \
             {:.0} ticks/s, {:.1} us/tick, controller round trip p50 {latency:.1} us; target {:.0}x: {}",
            case.name,
            rtf / period,
            period / rtf * 1e6,
            case.target,
            if rtf >= case.target { "met" } else { "NOT met" }
        );
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
