//! Real-time benchmark: a scenario with a `[realtime]` table, by default
//! `fixtures/scenarios/bucket_step_realtime.toml` (the paper's bucket step at 500 Hz), run
//! in real time for 60 s against the reference controller process, on an idle machine and
//! with a CPU hog.
//!
//! A bench binary rather than criterion: one sample is a whole real-time run, and the
//! figures that matter are its deadline misses and the harness's cycle lateness
//! percentiles (wake-up time minus deadline), which a mean over iterations would hide.
//! Run (the controller binary must be built first, in the same profile):
//!
//! ```text
//! cargo build --release --bins
//! cargo bench -p harness --bench realtime
//! ```
//!
//! The timing set-up comes from the scenario, as for `hil run`: its `[realtime]` table
//! (spin window, priorities, CPUs, mlock; a field left out takes `hil run`'s default),
//! taken through [`hil_engine::runner::run_with`] exactly as `hil run SCENARIO` calls it, so
//! the bench measures what the file would get. The environment chooses the rest:
//!
//! * `HIL_RT_BENCH_SCENARIO=FILE`: another scenario (relative to the workspace root, or
//!   absolute); it runs in real time whatever its `mode`, with this build's
//!   `bench-controller` as its controller's program (its arguments kept);
//! * `HIL_RT_BENCH_S=N`: each case's duration, s (default 60; the file's is overridden);
//! * `HIL_RT_BENCH_SPIN_US=N`: overrides the file's `spin_us`, as `--spin-us N` does;
//! * `HIL_RT_BENCH_CTRL_FIFO=N`: starts the controller under `chrt -f N` (its priority set
//!   from outside) instead of the runner's `controller_rt_priority`.
//!
//! Cases:
//!
//! * `idle`: nothing else running (as far as this benchmark can tell);
//! * `cpu hog`: a busy-loop process (this binary re-executed with `--hog CPU`) pinned to
//!   the controller's CPU, the other core of a 2-core machine, for the whole run.
//!
//! For each: what was granted, deadline misses, late commands, cycle lateness
//! p50/p99/p99.9/max, controller latency p50/p99/max and the plant's step time, next to
//! issue 4's targets (zero misses, lateness p99 under 50 µs on an idle machine). The
//! figures are reported as measured (a watchdog trip under load included); the benchmark
//! fails only if a run cannot be carried out or is aborted.

mod common;

use std::path::Path;
use std::process::{Child, Command, ExitCode};

use hil_engine::realtime::{RealtimeOptions, Settings, sched};
use hil_engine::report::{Report, Verdict};
use hil_engine::runner::{self, RunOptions};
use hil_engine::scenario::{Mode, Scenario};

/// The scenario run unless `HIL_RT_BENCH_SCENARIO` names another.
const DEFAULT_SCENARIO: &str = "fixtures/scenarios/bucket_step_realtime.toml";

/// What the environment sets: which scenario, for how long, and the overrides.
struct Bench {
    /// The scenario (relative to the workspace root, or absolute).
    scenario: String,
    /// Each case's duration, s.
    seconds: f64,
    /// `HIL_RT_BENCH_SPIN_US`, as `--spin-us` (over the file's `spin_us`).
    spin_us: Option<u64>,
    /// `HIL_RT_BENCH_CTRL_FIFO`: the controller under `chrt -f N`.
    chrt: Option<u32>,
}

/// A variable of the environment parsed, `None` if unset; set but unparsable is an error
/// (a typo must not silently measure the default).
fn env<T: std::str::FromStr>(name: &str) -> Result<Option<T>, String> {
    match std::env::var(name) {
        Err(_) => Ok(None),
        Ok(v) => v
            .parse()
            .map(Some)
            .map_err(|_| format!("{name}={v}: not a valid value")),
    }
}

impl Bench {
    /// Reads the `HIL_RT_BENCH_*` variables.
    fn from_env() -> Result<Bench, String> {
        Ok(Bench {
            scenario: env("HIL_RT_BENCH_SCENARIO")?.unwrap_or_else(|| DEFAULT_SCENARIO.into()),
            seconds: env("HIL_RT_BENCH_S")?.unwrap_or(60.0),
            spin_us: env("HIL_RT_BENCH_SPIN_US")?,
            chrt: env("HIL_RT_BENCH_CTRL_FIFO")?,
        })
    }

    /// The scenario as the cases run it: in real time, for `seconds`, with `controller`
    /// (under `chrt -f N` with `HIL_RT_BENCH_CTRL_FIFO`).
    fn scenario(&self, controller: &Path) -> Result<Scenario, String> {
        let mut scenario = common::scenario(&self.scenario, Some(self.seconds), controller)?;
        scenario.file.mode = Mode::Realtime;
        if let Some(prio) = self.chrt {
            let cmd = &mut scenario.file.controller.command;
            for (i, a) in ["chrt", "-f", &prio.to_string()].into_iter().enumerate() {
                cmd.insert(i, a.to_string());
            }
        }
        Ok(scenario)
    }

    /// The real-time options: the overrides over the scenario's `[realtime]` table over
    /// the defaults, layered as `hil run` layers its flags. Under `chrt` the runner leaves
    /// the controller's priority alone (it would replace chrt's).
    fn options(&self, scenario: &Scenario) -> RealtimeOptions {
        Settings {
            spin_us: self.spin_us,
            controller_rt_priority: self.chrt.map(|_| None),
            ..Settings::default()
        }
        .over(scenario.file.realtime.settings())
        .options()
    }
}

/// One case: `scenario` prepared into `out` and run with `rt`.
fn run_once(scenario: Scenario, out: &Path, rt: &RealtimeOptions) -> Result<Report, String> {
    let prepared = common::prepare(scenario, out)?;
    let report = runner::run_with(prepared, &RunOptions::default(), rt)
        .map_err(|e| e.to_string())?
        .report;
    if report.verdict == Verdict::Aborted {
        return Err(format!("aborted: {}", report.reason));
    }
    // A controller fault under load (the watchdog tripped) is a measurement too.
    Ok(report)
}

/// The hog: pinned to `cpu`, spinning until killed.
fn hog(cpu: usize) -> ! {
    if let Err(e) = sched::pin(0, cpu) {
        eprintln!("hog: cannot pin to CPU {cpu}: {e}");
    }
    let mut x: u64 = 1;
    loop {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}

/// Kills the hog when dropped.
struct Hog(Child);

impl Drop for Hog {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One case's line of figures.
fn print(case: &str, r: &Report) {
    let Some(rt) = &r.realtime else {
        println!("{case}: no realtime figures");
        return;
    };
    let g = &rt.granted;
    let l = &rt.cycle_lateness_us;
    let c = &r.can.latency_us;
    let p = &rt.plant_step_us;
    println!(
        "{case:<8} {:>6} ticks  misses {:>4}  late cmds {:>3}  lateness p50/p99/p99.9/max {:>6.1}/{:>6.1}/{:>7.1}/{:>7.1} us  \
         ctrl latency p50/p99/max {:>5.0}/{:>5.0}/{:>6.0} us  plant step p99 {:>5.1} us, overruns {}  \
         [spin {:.0} us fifo {} cpu {:?} ctrl cpu {:?} ctrl fifo {:?} mlock {}] verdict {}",
        l.samples,
        r.can.deadline_misses,
        rt.late_commands,
        l.p50,
        l.p99,
        l.p999,
        l.max,
        c.p50,
        c.p99,
        c.max,
        p.p99,
        rt.plant_overruns,
        rt.spin_us,
        g.priority
            .filter(|_| g.sched_fifo)
            .map_or("no".into(), |p| p.to_string()),
        g.cpu,
        g.controller_cpu,
        g.controller_priority,
        g.mlock,
        r.verdict.as_str(),
    );
    if r.verdict != Verdict::Pass {
        println!("         {}: {}", r.verdict.as_str(), r.reason);
    }
    for refusal in &rt.refused {
        println!("         {refusal}");
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--hog") {
        hog(args.get(i + 1).and_then(|c| c.parse().ok()).unwrap_or(0));
    }
    let set_up = Bench::from_env().and_then(|bench| {
        let controller = common::controller("cargo build --release --bins")?;
        let scenario = bench.scenario(&controller)?;
        Ok((bench, scenario))
    });
    let (bench, scenario) = match set_up {
        Ok(b) => b,
        Err(e) => {
            eprintln!("realtime bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    let rt = bench.options(&scenario);
    let period = scenario.file.period;
    println!(
        "realtime bench: {} ({}), {:.0} Hz, {} s per case, {} CPUs allowed {:?}, harness CPU {:?} SCHED_FIFO {:?}, \
         controller CPU {:?} SCHED_FIFO {:?}{}, spin {:?} (at most half the period), mlock {}",
        scenario.file.name,
        bench.scenario,
        1.0 / period,
        bench.seconds,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        sched::allowed_cpus(),
        rt.request.cpu,
        rt.request.priority,
        rt.request.controller_cpu,
        rt.request.controller_priority,
        bench
            .chrt
            .map_or(String::new(), |n| format!(" (under chrt -f {n})")),
        rt.spin,
        rt.request.mlock,
    );
    println!(
        "targets (issue 4): idle: 0 deadline misses, cycle lateness p99 < 50 us; with a hog: as measured"
    );
    let tmp = std::env::temp_dir().join(format!("hil-rt-bench-{}", std::process::id()));
    let mut failed = false;
    for case in ["idle", "cpu hog"] {
        let _hog = if case == "cpu hog" {
            let cpu = rt.request.controller_cpu.unwrap_or(0);
            match std::env::current_exe()
                .and_then(|exe| Command::new(exe).args(["--hog", &cpu.to_string()]).spawn())
            {
                Ok(child) => Some(Hog(child)),
                Err(e) => {
                    eprintln!("realtime bench: cannot start the hog: {e}");
                    return ExitCode::FAILURE;
                }
            }
        } else {
            None
        };
        let out = tmp.join(case.replace(' ', "_"));
        match run_once(scenario.clone(), &out, &rt) {
            Ok(r) => print(case, &r),
            Err(e) => {
                eprintln!("{case}: {e}");
                failed = true;
            }
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
