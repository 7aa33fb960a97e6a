//! `hil run` end to end: the real binary, a real controller process (the `p_controller`
//! example, which speaks only CAN), the virtual bus hosted by the runner.

use std::path::Path;
use std::time::Duration;

use crate::common::{
    self, BUCKET_STEP, RUN_TIMEOUT, Running, hil_run, num, p_controller_cmd, read, report,
    run_args, run_for, workspace, write_scenario,
};

fn step_scenario(dir: &Path, criteria: &str) -> std::path::PathBuf {
    write_scenario(
        dir,
        "step",
        "duration = 2.0",
        "",
        &format!("{BUCKET_STEP}\n{criteria}"),
    )
}

#[test]
fn bucket_step_passes_with_every_output_file() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step_scenario(
        tmp.path(),
        "[criteria.bucket]\nmax_abs_error_mm = 101.0\nmean_abs_error_mm = 30.0\n\n[criteria.can]\ndeadline_misses = 0\nbad_frames = 0\n",
    );
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, &p_controller_cmd(""), &[]);
    d.assert_code(0);
    for file in [
        "report.json",
        "junit.xml",
        "signals.csv",
        "bus.log",
        "controller.stdout",
        "controller.stderr",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let r = report(&out);
    assert_eq!(r["verdict"], "pass");
    assert_eq!(r["schema_version"], "1.5");
    assert_eq!(r["mode"], "lockstep");
    assert_eq!(num(&r["sim_time_s"]), 2.0);
    let b = &r["cylinders"]["bucket"];
    let (max, mean) = (num(&b["max_abs_error_mm"]), num(&b["mean_abs_error_mm"]));
    // The 100 mm step itself is the largest error; the P controller settles to it.
    assert!((99.0..=100.5).contains(&max), "max |e| {max}");
    assert!(mean > 1.0 && mean < 30.0, "mean |e| {mean}");
    assert!(num(&b["step"]["steady_state_error_mm"]) < 1.0, "{b}");
    assert_eq!(num(&r["can"]["deadline_misses"]), 0.0);
    assert!(num(&r["can"]["bus_load_percent"]) > 30.0, "{}", r["can"]);
    assert!(num(&r["can"]["latency_us"]["p99"]) > 0.0);
    assert!(num(&r["realtime_factor"]) > 1.0);
    assert_eq!(r["criteria"].as_array().unwrap().len(), 4);
    // 1000 ticks: one CSV row each, Sync..RefDyn (6 frames) + Valve_Cmd per tick, plus
    // heartbeats, the start-up heartbeat and the final Plant_Status.
    let rows = read(&out.join("signals.csv")).lines().count();
    assert_eq!(rows, 1001);
    let log = read(&out.join("bus.log"));
    assert_eq!(log.lines().count() as f64, num(&r["can"]["frames_total"]));
    assert!(log.lines().filter(|l| l.contains(" 020#")).count() == 1000);
    let junit = read(&out.join("junit.xml"));
    assert_eq!(junit.matches("<testcase").count(), 5);
    assert!(!junit.contains("<failure"));
    assert!(d.stdout.contains("verdict PASS"), "{}", d.stdout);
    // report.json reads back into the engine's typed report (as a campaign resume or a
    // merge does) and writes back to the same bytes.
    let text = read(&out.join("report.json"));
    let typed: hil_engine::report::Report = serde_json::from_str(&text).unwrap();
    assert_eq!(typed.schema_version, hil_engine::report::SCHEMA_VERSION);
    assert_eq!(serde_json::to_string_pretty(&typed).unwrap() + "\n", text);
    eprintln!(
        "step: max {max:.2} mm, mean {mean:.2} mm, rtf {:.1}",
        num(&r["realtime_factor"])
    );
}

#[test]
fn a_tight_criterion_fails_with_exit_1() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step_scenario(
        tmp.path(),
        "[criteria.bucket]\nmean_abs_error_mm = 0.5\nmax_abs_error_mm = 200.0\n",
    );
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, &p_controller_cmd(""), &[]);
    assert_eq!(d.code, Some(1), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(r["verdict"], "fail");
    let crit = r["criteria"].as_array().unwrap();
    let mean = crit
        .iter()
        .find(|c| c["name"] == "bucket.mean_abs_error_mm")
        .unwrap();
    assert_eq!(mean["passed"], false);
    assert_eq!(num(&mean["limit"]), 0.5);
    assert!(
        crit.iter()
            .any(|c| c["name"] == "bucket.max_abs_error_mm" && c["passed"] == true)
    );
    let junit = read(&out.join("junit.xml"));
    assert_eq!(junit.matches("<failure").count(), 1, "{junit}");
    assert!(d.stdout.contains("FAIL"), "{}", d.stdout);
}

#[test]
fn a_controller_that_does_not_exist_is_invalid_input() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step_scenario(tmp.path(), "");
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, "no-such-controller --bus {bus}", &[]);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr.contains("--controller") && d.stderr.contains("no-such-controller"),
        "{}",
        d.stderr
    );
    // From the file: the field and its line.
    let bad = workspace().join("fixtures/bad/scenarios/controller_not_found.toml");
    let d = run_for(&run_args(&bad, &out, None, &[]), RUN_TIMEOUT);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr
            .contains("controller_not_found.toml:8: controller.command"),
        "{}",
        d.stderr
    );
    assert!(!out.join("report.json").exists());
}

#[test]
fn an_output_directory_that_cannot_be_written_is_invalid_input() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step_scenario(tmp.path(), "");
    let d = hil_run(
        &sc,
        Path::new("/proc/hil-cannot-write-here"),
        &p_controller_cmd(""),
        &[],
    );
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr
            .contains("output directory /proc/hil-cannot-write-here"),
        "{}",
        d.stderr
    );
}

#[test]
fn a_controller_that_dies_mid_run_is_a_controller_fault_with_complete_logs() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step_scenario(tmp.path(), "[criteria.bucket]\nmax_abs_error_mm = 101.0\n");
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, &p_controller_cmd("--die-after-ticks 300"), &[]);
    assert_eq!(d.code, Some(3), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(r["verdict"], "controller_fault");
    assert!(
        r["controller_end"]
            .as_str()
            .unwrap()
            .contains("exited with status 1"),
        "{}",
        r["controller_end"]
    );
    assert!(
        r["faults"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "controller_exit"),
        "{}",
        r["faults"]
    );
    // It answered 300 ticks; the run stops within a tick or two of its death (the exit
    // is seen by try_wait at the next tick, or after one response timeout).
    let sim = num(&r["sim_time_s"]);
    assert!((0.598..0.62).contains(&sim), "sim {sim}");
    let rows = read(&out.join("signals.csv")).lines().count() - 1;
    assert_eq!(rows as f64, (sim / 0.002).round());
    let log = read(&out.join("bus.log"));
    assert_eq!(log.lines().filter(|l| l.contains(" 020#")).count(), 300);
    assert!(log.ends_with('\n'));
    let stderr = read(&out.join("controller.stderr"));
    assert!(stderr.contains("dying after 300 ticks"), "{stderr}");
}

#[test]
fn a_silent_controller_trips_the_safe_state() {
    let tmp = tempfile::tempdir().unwrap();
    // A short response timeout keeps the test quick: 10 misses x 20 ms.
    let sc = write_scenario(
        tmp.path(),
        "hang",
        "duration = 2.0",
        "response_timeout_s = 0.02",
        "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.15\nat = 0.1\n",
    );
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, &p_controller_cmd("--hang-after-ticks 100"), &[]);
    assert_eq!(d.code, Some(3), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(r["verdict"], "controller_fault");
    let faults = r["faults"].as_array().unwrap();
    let safe = faults
        .iter()
        .find(|e| e["kind"] == "safe_state")
        .expect("safe_state event");
    // Misses start at tick 100; the 10th (tick 109) trips it.
    assert!((num(&safe["t_s"]) - 0.218).abs() < 1e-9, "{safe}");
    assert_eq!(num(&r["can"]["deadline_misses"]), 10.0);
    // The safe state is on the bus: Plant_Status in mode SafeState with the flag set.
    let decoded = common::run(&["bus", "decode", out.join("bus.log").to_str().unwrap()]);
    assert!(
        decoded.stdout.contains("SafeState"),
        "{}",
        &decoded.stdout[decoded.stdout.len().saturating_sub(2000)..]
    );
    // ... and in signals.csv, with the valve centred.
    let csv = read(&out.join("signals.csv"));
    let last = csv.lines().last().unwrap();
    assert!(last.split(',').nth(1) == Some("1"), "{last}");
}

#[test]
fn lockstep_runs_are_reproducible_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step_scenario(tmp.path(), "[criteria.bucket]\nmax_abs_error_mm = 101.0\n");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for out in [&a, &b] {
        let d = hil_run(&sc, out, &p_controller_cmd(""), &["--seed", "42"]);
        assert_eq!(d.code, Some(0), "{}", d.stderr);
    }
    for file in ["bus.log", "signals.csv"] {
        let (x, y) = (
            std::fs::read(a.join(file)).unwrap(),
            std::fs::read(b.join(file)).unwrap(),
        );
        assert!(x == y, "{file} differs between two runs with the same seed");
    }
    let strip = |mut r: serde_json::Value| {
        for k in [
            "wall_time_s",
            "realtime_factor",
            "bus",
            "controller",
            "controller_pid",
        ] {
            r.as_object_mut().unwrap().remove(k);
        }
        r["can"].as_object_mut().unwrap().remove("latency_us");
        r
    };
    let (ra, rb) = (strip(report(&a)), strip(report(&b)));
    assert_eq!(ra, rb);
    assert_eq!(ra["seed"], 42);
}

#[test]
fn sigint_mid_run_aborts_flushes_and_leaves_no_orphan() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "long",
        "duration = 600.0",
        "",
        "[reference.bucket]\nkind = \"sine\"\noffset = 0.2\namplitude = 0.1\nfreq_hz = 0.5\n",
    );
    let out = tmp.path().join("run");
    let ctrl = p_controller_cmd("");
    let mut p = Running::spawn(&run_args(&sc, &out, Some(&ctrl), &[]));
    p.wait_stderr("running long", Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(500));
    p.signal(libc::SIGINT);
    let d = p.finish(Duration::from_secs(30));
    assert_eq!(d.code, Some(130), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(r["verdict"], "aborted");
    let sim = num(&r["sim_time_s"]);
    assert!(sim > 0.0 && sim < 600.0, "sim {sim}");
    let rows = read(&out.join("signals.csv")).lines().count() - 1;
    assert_eq!(rows as f64, (sim / 0.002).round());
    let log = read(&out.join("bus.log"));
    assert_eq!(log.lines().count() as f64, num(&r["can"]["frames_total"]));
    let pid = r["controller_pid"].as_i64().unwrap() as libc::pid_t;
    // SAFETY: kill with signal 0 only checks for existence.
    let alive = unsafe { libc::kill(pid, 0) } == 0;
    assert!(!alive, "controller {pid} outlived hil");
    assert!(
        r["controller_end"]
            .as_str()
            .unwrap()
            .contains("stopped by hil")
    );
}

/// Regression (issue 25, defect 4): two signals a few ms apart made `hil` exit 1 at once,
/// with no report and the controller (and a wrapper's children) still running. Now the
/// second signal changes nothing: exit 130, the report marked aborted, the controller's
/// whole process group reaped.
#[test]
fn two_signals_a_few_ms_apart_still_abort_with_130_a_report_and_the_group_reaped() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "long",
        "duration = 600.0",
        "",
        "[reference.bucket]\nkind = \"sine\"\noffset = 0.2\namplitude = 0.1\nfreq_hz = 0.5\n",
    );
    // A wrapper that starts the controller as its child, as a shell script or a Python
    // launcher would, and says which pid the child got.
    let child_pid = tmp.path().join("child.pid");
    let wrapper = tmp.path().join("wrapper.sh");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\n{} --bus \"$1\" &\necho $! > {}\nwait\n",
            crate::common::p_controller().display(),
            child_pid.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(
        &wrapper,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let out = tmp.path().join("run");
    let ctrl = format!("{} {{bus}}", wrapper.display());
    let mut p = Running::spawn(&run_args(&sc, &out, Some(&ctrl), &[]));
    p.wait_stderr("running long", Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(500));
    p.signal(libc::SIGINT);
    std::thread::sleep(Duration::from_millis(5));
    p.signal(libc::SIGINT);
    let d = p.finish(Duration::from_secs(30));
    assert_eq!(d.code, Some(130), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(r["verdict"], "aborted");
    assert!(out.join("junit.xml").is_file());
    let child: libc::pid_t = read(&child_pid).trim().parse().unwrap();
    let wrapper_pid = r["controller_pid"].as_i64().unwrap() as libc::pid_t;
    for pid in [wrapper_pid, child] {
        // A zombie is dead (the orphaned child waits for init to reap it).
        let state = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let zombie = state
            .rsplit(')')
            .next()
            .is_some_and(|s| s.trim_start().starts_with('Z'));
        // SAFETY: kill with signal 0 only checks for existence.
        let alive = unsafe { libc::kill(pid, 0) } == 0 && !zombie;
        assert!(
            !alive,
            "process {pid} of the controller's group outlived hil"
        );
    }
}

/// The child of process `parent` whose command name starts with `name`.
fn child_named(parent: u32, name: &str) -> libc::pid_t {
    let tasks = std::fs::read_dir(format!("/proc/{parent}/task")).unwrap();
    tasks
        .filter_map(|t| std::fs::read_to_string(t.unwrap().path().join("children")).ok())
        .flat_map(|c| {
            c.split_whitespace()
                .filter_map(|p| p.parse::<libc::pid_t>().ok())
                .collect::<Vec<_>>()
        })
        .find(|p| {
            std::fs::read_to_string(format!("/proc/{p}/comm")).is_ok_and(|c| c.starts_with(name))
        })
        .unwrap_or_else(|| panic!("no child `{name}` of {parent}"))
}

/// Regression (found by the Slurm test, issue 25): a batch engine signals every process of
/// a job at once (Slurm's requeue sends SIGTERM to the whole job step), so the controller
/// could die of the SIGTERM before hil's own handler ran, and the run was recorded as a
/// `controller_fault` ("killed by signal 15") — which a campaign's resume then kept as a
/// complete run. Now a controller killed by SIGTERM just before hil is stopped makes the
/// run `aborted` (exit 130), to be redone; the same kill without hil's stop is still the
/// controller's fault (exit 3).
#[test]
fn a_stop_that_reaches_the_controller_first_aborts_the_run_not_a_controller_fault() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "long",
        "duration = 600.0",
        // hil notices the controller's death at once (the wait for its answer is short),
        // and its own stop comes later: the order a batch engine's signals may take.
        "response_timeout_s = 0.05",
        "[reference.bucket]\nkind = \"sine\"\noffset = 0.2\namplitude = 0.1\nfreq_hz = 0.5\n",
    );
    let ctrl = p_controller_cmd("");
    for also_stop_hil in [true, false] {
        let out = tmp.path().join(format!("run-{also_stop_hil}"));
        let mut p = Running::spawn(&run_args(&sc, &out, Some(&ctrl), &[]));
        p.wait_stderr("running long", Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(500));
        let pid = child_named(p.pid(), "p_controller");
        // SAFETY: kill(2) on the controller this test's hil started.
        unsafe { libc::kill(pid, libc::SIGTERM) };
        if also_stop_hil {
            std::thread::sleep(Duration::from_millis(250));
            p.signal(libc::SIGTERM);
        }
        let d = p.finish(Duration::from_secs(30));
        let r = report(&out);
        if also_stop_hil {
            assert_eq!(d.code, Some(130), "{}", d.stderr);
            assert_eq!(r["verdict"], "aborted", "{r}");
        } else {
            assert_eq!(d.code, Some(3), "{}", d.stderr);
            assert_eq!(r["verdict"], "controller_fault", "{r}");
            assert!(r["reason"].as_str().unwrap().contains("signal 15"), "{r}");
        }
    }
}

/// The README's main command: the shipped scenario with the reference controller it names
/// (`bench-controller`, found beside `hil`), nothing overridden.
#[test]
fn the_shipped_bucket_step_passes_with_the_reference_controller() {
    common::ensure_bench_controller();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let sc = workspace().join("fixtures/scenarios/bucket_step.toml");
    let d = run_for(&run_args(&sc, &out, None, &[]), RUN_TIMEOUT);
    d.assert_code(0);
    let r = report(&out);
    assert_eq!(r["verdict"], "pass");
    assert_eq!(num(&r["can"]["deadline_misses"]), 0.0);
    assert!(d.stdout.contains("verdict PASS"), "{}", d.stdout);
}

#[test]
fn an_unknown_mode_is_invalid_input() {
    let sc = workspace().join("fixtures/scenarios/bucket_step.toml");
    let d = run_for(
        &["run", sc.to_str().unwrap(), "--mode", "fast"],
        RUN_TIMEOUT,
    );
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr
            .contains("--mode fast: unknown mode; valid: lockstep, realtime"),
        "{}",
        d.stderr
    );
}

/// Runs a shipped scenario for `duration` s with the reference controller; its report.
fn shipped_run(tmp: &std::path::Path, scenario: &str, duration: &str) -> serde_json::Value {
    let out = tmp.join(scenario);
    let sc = workspace().join(format!("fixtures/scenarios/{scenario}.toml"));
    let d = run_for(
        &run_args(&sc, &out, None, &["--duration", duration]),
        RUN_TIMEOUT,
    );
    assert_eq!(d.code, Some(0), "{scenario}: {}\n{}", d.stdout, d.stderr);
    report(&out)
}

#[test]
fn soil_digging_through_the_plant_loads_the_excavators_arm() {
    // The same dig cycle with and without the soil (a plant override, no new harness
    // input): cutting soil while the arm pulls in shows as a larger arm tracking error.
    common::ensure_bench_controller();
    let tmp = tempfile::tempdir().unwrap();
    let air = shipped_run(tmp.path(), "excavator_dig", "2.5");
    let soil = shipped_run(tmp.path(), "excavator_soil", "2.5");
    let arm = |r: &serde_json::Value| num(&r["cylinders"]["arm"]["max_abs_error_mm"]);
    assert!(
        arm(&soil) > 1.2 * arm(&air),
        "arm max |e|: {} mm with soil, {} mm without",
        arm(&soil),
        arm(&air)
    );
}

/// A process is gone: no such pid, or a zombie waiting for init to reap it.
fn gone(pid: libc::pid_t) -> bool {
    let state = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    state.is_empty()
        || state
            .rsplit(')')
            .next()
            .is_some_and(|s| s.trim_start().starts_with('Z'))
}

/// Regression (issue 25, defect 9): a controller printing without pause filled the disk
/// (568 MB in half a second of start-up). Each stream now stops growing at its cap, the
/// start and the end of what it said kept, a marker between saying how much was cut.
#[test]
fn a_controller_printing_without_pause_is_capped_keeping_its_head_and_tail() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "chatty",
        "duration = 1.0",
        "startup_timeout_s = 1.0",
        "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.06\n",
    );
    let out = tmp.path().join("run");
    // `yes` prints its line as fast as the pipe takes it, and never heartbeats.
    let d = hil_run(&sc, &out, "yes hello-from-the-controller", &[]);
    d.assert_code(3);
    let path = out.join("controller.stdout");
    let size = std::fs::metadata(&path).unwrap().len();
    let limit = hil_engine::supervise::output::DEFAULT_OUTPUT_LIMIT;
    assert!(size <= limit + 200, "{size} bytes, cap {limit}");
    let text = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&text);
    assert!(text.starts_with("hello-from-the-controller\n"), "head kept");
    let marker = text.find("\n[hil: ").expect("a truncation marker");
    assert!(
        text[marker..].contains("bytes of this stream cut here: it passed its cap"),
        "{}",
        &text[marker..marker + 200]
    );
    assert!(text.ends_with("hello-from-the-controller\n"), "tail kept");
    assert!(size > limit / 2, "the head and the tail are there: {size}");
}

/// Regression (issue 25, item 10): killing `hil` itself (SIGKILL: nothing of it runs)
/// orphaned a controller that ignores the bus. The controller's death watch now stops
/// its group within about a second.
#[test]
fn killing_hil_stops_a_controller_that_ignores_the_bus() {
    let tmp = tempfile::tempdir().unwrap();
    let pid_file = tmp.path().join("ctrl.pid");
    let script = tmp.path().join("deaf.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\necho $$ > {}\nexec sleep 600\n",
            pid_file.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let sc = write_scenario(
        tmp.path(),
        "deaf",
        "duration = 1.0",
        "startup_timeout_s = 600.0",
        "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.06\n",
    );
    let out = tmp.path().join("run");
    let ctrl = script.display().to_string();
    let mut p = Running::spawn(&run_args(&sc, &out, Some(&ctrl), &[]));
    p.wait_stderr("running deaf", Duration::from_secs(60));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while !pid_file.exists() || read(&pid_file).trim().is_empty() {
        assert!(
            std::time::Instant::now() < deadline,
            "the controller never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid: libc::pid_t = read(&pid_file).trim().parse().unwrap();
    assert!(!gone(pid), "the controller runs");
    p.signal(libc::SIGKILL);
    let _ = p.finish(Duration::from_secs(10));
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while !gone(pid) {
        assert!(
            std::time::Instant::now() < deadline,
            "controller {pid} outlived a killed hil by 5 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Regression (issue 25, item 10): a controller that died by a signal after a complete
/// run (a crash on its way out) still gave exit 0. The verdict now says so.
#[test]
fn a_controller_killed_by_a_signal_after_the_run_is_a_controller_fault() {
    let tmp = tempfile::tempdir().unwrap();
    let script = tmp.path().join("crash_at_exit.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\n{} --bus \"$1\"\nkill -SEGV $$\n",
            crate::common::p_controller().display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let sc = step_scenario(tmp.path(), "");
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, &format!("{} {{bus}}", script.display()), &[]);
    d.assert_code(3);
    let r = report(&out);
    assert_eq!(r["verdict"], "controller_fault");
    let reason = r["reason"].as_str().unwrap();
    assert!(
        reason.contains("killed by signal 11 (SIGSEGV) after the run finished"),
        "{reason}"
    );
}
