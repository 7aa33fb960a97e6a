//! Real-time benchmark: `fixtures/scenarios/bucket_step.toml` at 500 Hz in real time
//! against the reference controller process, on an idle machine and with a CPU hog.
//!
//! A bench binary rather than criterion: one sample is a whole real-time run, and the
//! figures that matter are its deadline misses and the harness's cycle lateness
//! percentiles (wake-up time minus deadline), which a mean over iterations would hide.
//! Run (the controller binary must be built first, in the same profile):
//!
//! ```text
//! cargo build --release --bins
//! cargo bench -p harness --bench realtime           # HIL_RT_BENCH_S=N (default 60)
//! ```
//!
//! `HIL_RT_BENCH_SPIN_US=N` sets the spin window (default 200); the runner puts the
//! controller under `SCHED_FIFO` 70 by default (`--controller-rt-priority`);
//! `HIL_RT_BENCH_CTRL_FIFO=N` starts it under `chrt -f N` instead (the same, from outside).
//!
//! Cases, each through [`harness::runner::run_with`] exactly as `hil run --mode realtime`
//! calls it, with the default real-time requests (`SCHED_FIFO` 80 for the harness and 70
//! for the controller, the harness on the last CPU, the controller on the one before,
//! memory locked, 200 µs spin):
//!
//! * `idle`: nothing else running (as far as this benchmark can tell);
//! * `cpu hog`: a busy-loop process (this binary re-executed with `--hog CPU`) pinned to
//!   the controller's CPU, the other core of a 2-core machine, for the whole run.
//!
//! For each: what was granted, deadline misses, late commands, cycle lateness
//! p50/p99/p99.9/max, controller latency p50/p99/max and the plant's step time, next to
//! issue 4's targets (zero misses, lateness p99 under 50 µs on an idle machine). The
//! figures are reported as measured; the benchmark fails only if a run cannot be carried
//! out or ends in a controller fault.

mod common;

use std::path::Path;
use std::process::{Child, Command, ExitCode};

use harness::realtime::{RealtimeOptions, sched};
use harness::report::{Report, Verdict};
use harness::runner::{self, RunOptions};
use harness::scenario::Mode;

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

fn run_once(
    seconds: f64,
    controller: &Path,
    fifo: Option<u32>,
    out: &Path,
    rt: &RealtimeOptions,
) -> Result<Report, String> {
    let mut scenario = common::scenario(
        "fixtures/scenarios/bucket_step.toml",
        Some(seconds),
        controller,
    )?;
    scenario.file.mode = Mode::Realtime;
    if let Some(prio) = fifo {
        let cmd = &mut scenario.file.controller.command;
        for (i, a) in ["chrt", "-f", &prio.to_string()].into_iter().enumerate() {
            cmd.insert(i, a.to_string());
        }
    }
    let prepared = common::prepare(scenario, out)?;
    let report =
        runner::run_with(prepared, &RunOptions::default(), rt).map_err(|e| e.to_string())?;
    if report.verdict == Verdict::Aborted {
        return Err(format!("aborted: {}", report.reason));
    }
    // A controller fault under load (the watchdog tripped) is a measurement too.
    Ok(report)
}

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
         [fifo {} cpu {:?} ctrl cpu {:?} ctrl fifo {:?} mlock {}] verdict {}",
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
    let seconds: f64 = std::env::var("HIL_RT_BENCH_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    let controller = match common::controller("cargo build --release --bins") {
        Ok(c) => c,
        Err(e) => {
            eprintln!("realtime bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut rt = RealtimeOptions::default();
    if let Some(us) = std::env::var("HIL_RT_BENCH_SPIN_US")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        rt.spin = std::time::Duration::from_micros(us);
    }
    let fifo: Option<u32> = std::env::var("HIL_RT_BENCH_CTRL_FIFO")
        .ok()
        .and_then(|s| s.parse().ok());
    println!(
        "realtime bench: bucket_step, 500 Hz, {seconds} s per case, {} CPUs allowed {:?}, harness CPU {:?}, controller CPU {:?}, spin {:?}, controller SCHED_FIFO {:?}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        sched::allowed_cpus(),
        rt.request.cpu,
        rt.request.controller_cpu,
        rt.spin,
        fifo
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
        match run_once(seconds, &controller, fifo, &out, &rt) {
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
