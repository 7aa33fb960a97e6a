//! Real-time mode and the runner's buses end to end: a short real-time run against the
//! real `p_controller` process has every `realtime` field in `report.json` and passes
//! its criteria (timing figures are not asserted: this is a test, not a benchmark — only
//! that they are there and counted); refused scheduling requests are reported with their
//! errno; a SocketCAN bus that cannot be opened is invalid input (exit 2) before anything
//! is started.

use std::path::Path;

use serde_json::Value;

use crate::common::{BUCKET_STEP, field_strs, hil_run_p, num, report, write_scenario};

fn step(dir: &Path, head: &str) -> std::path::PathBuf {
    write_scenario(
        dir,
        "rt_step",
        head,
        "",
        &format!(
            "{BUCKET_STEP}\n[criteria.bucket]\nmax_abs_error_mm = 101.0\nmean_abs_error_mm = 30.0\n\n\
             [criteria.can]\nbad_frames = 0\n"
        ),
    )
}

fn assert_percentiles(v: &Value, samples: u64) {
    for p in ["p50", "p99", "p999", "max"] {
        assert!(num(&v[p]) >= 0.0, "{p} in {v}");
    }
    assert!(num(&v["p50"]) <= num(&v["p99"]) && num(&v["p99"]) <= num(&v["p999"]));
    assert!(num(&v["p999"]) <= num(&v["max"]));
    assert_eq!(v["samples"].as_u64(), Some(samples), "{v}");
}

#[test]
fn a_two_second_real_time_run_reports_its_timing_and_passes() {
    let _rt = crate::common::realtime_lock();
    let tmp = tempfile::tempdir().unwrap();
    let sc = step(tmp.path(), "duration = 2.0");
    let out = tmp.path().join("run");
    let d = hil_run_p(&sc, &out, &["--mode", "realtime"]);
    d.assert_code(0);
    let r = report(&out);
    assert_eq!(r["mode"], "realtime");
    assert_eq!(r["verdict"], "pass");
    assert_eq!(num(&r["sim_time_s"]), 2.0);
    // Paced by the wall clock: 2 s of simulation take at least about 2 s.
    assert!(
        num(&r["realtime_factor"]) < 1.05,
        "{}",
        r["realtime_factor"]
    );
    let rt = &r["realtime"];
    let g = &rt["granted"];
    for field in ["sched_fifo", "mlock", "mlock_future"] {
        assert!(g[field].is_boolean(), "granted.{field}: {g}");
    }
    for field in ["priority", "cpu", "controller_cpu", "controller_priority"] {
        assert!(
            g[field].is_null() || g[field].is_u64(),
            "granted.{field}: {g}"
        );
    }
    // What was granted or refused, never silence: each default request is one or the other.
    let refused = field_strs(&rt["refused"], "what");
    assert!(
        g["sched_fifo"] == true || refused.contains(&"sched_fifo"),
        "{rt}"
    );
    assert!(g["mlock"] == true || refused.contains(&"mlock"), "{rt}");
    assert!(
        g["controller_priority"] == 70 || refused.contains(&"controller_sched_fifo"),
        "{rt}"
    );
    // The default window, capped at half the scenario's 2 ms period.
    let spin = hil_engine::realtime::effective_spin(
        hil_engine::realtime::DEFAULT_SPIN,
        std::time::Duration::from_millis(2),
    );
    assert_eq!(num(&rt["spin_us"]), spin.as_secs_f64() * 1e6);
    assert_percentiles(&rt["cycle_lateness_us"], 1000);
    assert_percentiles(&rt["plant_step_us"], 1000);
    assert!(num(&rt["plant_step_us"]["p50"]) > 0.0, "{rt}");
    // Deadline misses are counted (whatever their number) and every tick is accounted
    // for: an answer with a latency, a miss, or a tick the harness itself was late for.
    let misses = r["can"]["deadline_misses"].as_u64().unwrap();
    let answered = r["can"]["latency_us"]["samples"].as_u64().unwrap();
    let starved = rt["starved_ticks"].as_u64().unwrap();
    assert_eq!(answered + misses + starved, 1000, "{}", r["can"]);
    assert!(r["can"]["latency_us"]["p999"].is_number());
    for h in ["controller_latency_histogram", "cycle_lateness_histogram"] {
        let counts: u64 = rt[h]["counts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .sum::<u64>()
            + rt[h]["above"].as_u64().unwrap();
        let want = if h.starts_with("controller") {
            answered
        } else {
            1000
        };
        assert_eq!(counts, want, "{h}: {}", rt[h]);
    }
    for field in [
        "plant_overruns",
        "late_commands",
        "ticks_late_by_a_period",
        "starved_ticks",
    ] {
        assert!(rt[field].is_u64(), "{field}: {rt}");
    }
    assert!(
        d.stdout.contains("realtime: deadline misses"),
        "{}",
        d.stdout
    );
    assert!(
        d.stdout.contains("cycle lateness p50/p99/p99.9/max"),
        "{}",
        d.stdout
    );
    // Lockstep reports have no `realtime` object.
    let out2 = tmp.path().join("lockstep");
    let d = hil_run_p(&sc, &out2, &[]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(report(&out2).get("realtime").is_none());
}

#[test]
fn refused_requests_are_reported_with_their_errno_and_the_run_goes_on() {
    let _rt = crate::common::realtime_lock();
    let tmp = tempfile::tempdir().unwrap();
    let sc = step(tmp.path(), "duration = 0.3\nmode = \"realtime\"");
    let out = tmp.path().join("run");
    let d = hil_run_p(
        &sc,
        &out,
        &[
            "--rt-priority",
            "none",
            "--cpu",
            "4000",
            "--controller-cpu",
            "none",
            "--controller-rt-priority",
            "none",
            "--no-mlock",
            "--spin-us",
            "50",
        ],
    );
    // The criteria are for the whole step; what matters is that the run went on.
    assert!(matches!(d.code, Some(0) | Some(1)), "{}", d.stderr);
    let rt = report(&out)["realtime"].clone();
    assert_eq!(rt["granted"]["sched_fifo"], false);
    assert!(rt["granted"]["cpu"].is_null() && rt["granted"]["controller_cpu"].is_null());
    assert!(rt["granted"]["controller_priority"].is_null());
    assert_eq!(rt["granted"]["mlock"], false);
    assert_eq!(num(&rt["spin_us"]), 50.0);
    let refused = rt["refused"].as_array().unwrap();
    assert_eq!(refused.len(), 1, "{rt}");
    assert_eq!(refused[0]["what"], "cpu");
    assert_eq!(refused[0]["errno"], libc::EINVAL);
    assert!(refused[0]["error"].as_str().unwrap().contains("CPU 4000"));
    assert!(
        d.stdout.contains("realtime: cpu refused: EINVAL"),
        "{}",
        d.stdout
    );
}

/// The scenario's `[realtime]` table is what a run asks for, field by field (each of these
/// differs from the default request, which would show as granted or refused), and a flag
/// overrides only its own field.
#[test]
fn the_scenarios_realtime_table_is_applied_and_a_flag_overrides_its_field() {
    let _rt = crate::common::realtime_lock();
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "rt_table",
        "duration = 0.3\nmode = \"realtime\"",
        "",
        &format!(
            "{BUCKET_STEP}\n[realtime]\nspin_us = 50\nrt_priority = \"none\"\ncpu = 4000\n\
             controller_cpu = \"none\"\ncontroller_rt_priority = \"none\"\nmlock = false\n"
        ),
    );
    let from_file = |rt: &Value| {
        let g = &rt["granted"];
        assert_eq!(g["sched_fifo"], false, "{rt}");
        assert!(
            g["priority"].is_null() && g["controller_priority"].is_null(),
            "{rt}"
        );
        assert!(g["cpu"].is_null() && g["controller_cpu"].is_null(), "{rt}");
        assert_eq!(g["mlock"], false, "{rt}");
    };

    let out = tmp.path().join("file");
    hil_run_p(&sc, &out, &[]).assert_code(0);
    let rt = report(&out)["realtime"].clone();
    from_file(&rt);
    assert_eq!(num(&rt["spin_us"]), 50.0, "{rt}");
    // CPU 4000 was asked for (and refused), the defaults were not asked for at all.
    assert_eq!(field_strs(&rt["refused"], "what"), ["cpu"], "{rt}");
    assert_eq!(rt["refused"][0]["errno"], libc::EINVAL);
    assert!(
        rt["refused"][0]["error"]
            .as_str()
            .unwrap()
            .contains("CPU 4000"),
        "{rt}"
    );

    let out = tmp.path().join("flags");
    hil_run_p(&sc, &out, &["--spin-us", "70", "--cpu", "none"]).assert_code(0);
    let rt = report(&out)["realtime"].clone();
    from_file(&rt);
    assert_eq!(num(&rt["spin_us"]), 70.0, "{rt}");
    assert_eq!(
        field_strs(&rt["refused"], "what"),
        Vec::<&str>::new(),
        "{rt}"
    );

    // The shipped real-time example and its table pass the checks.
    let shipped = crate::common::workspace().join("fixtures/scenarios/bucket_step_realtime.toml");
    let d = crate::common::run(&["check", shipped.to_str().unwrap()]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
}

#[test]
fn bad_real_time_flags_are_invalid_input() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step(tmp.path(), "duration = 0.1");
    for (flag, value, message) in [
        ("--rt-priority", "0", "SCHED_FIFO priorities are 1 to 99"),
        ("--rt-priority", "high", "expected a number or `none`"),
        ("--cpu", "one", "expected a number or `none`"),
    ] {
        let out = tmp.path().join("run");
        let d = hil_run_p(&sc, &out, &["--mode", "realtime", flag, value]);
        assert_eq!(d.code, Some(2), "{flag} {value}: {}", d.stderr);
        assert!(d.stderr.contains(message), "{flag} {value}: {}", d.stderr);
    }
}

#[test]
fn a_socketcan_bus_that_cannot_be_opened_is_invalid_input_and_starts_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = step(tmp.path(), "duration = 0.1");
    // No interface name: refused when the scenario is checked, naming the field.
    let out = tmp.path().join("noname");
    let d = hil_run_p(&sc, &out, &["--bus", "socketcan:"]);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr
            .contains("bus: bus 'socketcan:': missing interface name"),
        "{}",
        d.stderr
    );
    // An interface that is not there (or no CAN in this kernel at all): refused when
    // the bus is opened, before the controller is started.
    for mode in ["lockstep", "realtime"] {
        let out = tmp.path().join(format!("missing-{mode}"));
        let d = hil_run_p(
            &sc,
            &out,
            &["--bus", "socketcan:hilnosuch0", "--mode", mode],
        );
        assert_eq!(d.code, Some(2), "{}", d.stderr);
        assert!(d.stderr.contains("cannot open the bus"), "{}", d.stderr);
        assert!(
            d.stderr.contains("no CAN interface named 'hilnosuch0'")
                || d.stderr.contains("this kernel has no SocketCAN support"),
            "{}",
            d.stderr
        );
        assert!(
            !out.join("controller.stdout").exists(),
            "a controller was started"
        );
        assert!(!out.join("report.json").exists());
    }
}

/// Regression (issue 20): with a launcher between `hil` and the controller (a script, or
/// `hil bus socketcand --exec`), the priority went to the launcher's main thread, reset
/// on fork, and the process that controls ran unprioritised while the report said
/// "granted". Now every process of the controller's group gets the grants, and the report
/// says, per process, what it has.
#[test]
fn every_process_of_the_controllers_group_gets_the_grants_and_the_report_says_so() {
    let _rt = crate::common::realtime_lock();
    let tmp = tempfile::tempdir().unwrap();
    let wrapper = tmp.path().join("launcher.sh");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\n{} --bus \"$1\" &\nwait\n",
            crate::common::p_controller().display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(
        &wrapper,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let sc = step(tmp.path(), "duration = 1.0\nmode = \"realtime\"");
    let out = tmp.path().join("run");
    let d = crate::common::hil_run(&sc, &out, &format!("{} {{bus}}", wrapper.display()), &[]);
    d.assert_code(0);
    let r = report(&out);
    let rt = &r["realtime"];
    let refused = field_strs(&rt["refused"], "what");
    if refused.contains(&"controller_sched_fifo") {
        eprintln!("SCHED_FIFO refused here (not root, no CAP_SYS_NICE): {rt}");
        return;
    }
    let procs = rt["controller_processes"]
        .as_array()
        .expect("controller_processes");
    let names: Vec<&str> = procs
        .iter()
        .map(|p| p["command"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"p_controller"), "{names:?}");
    assert!(
        names.contains(&"launcher.sh") || names.contains(&"sh"),
        "{names:?}"
    );
    assert!(!names.contains(&"hil-deathwatch"), "{names:?}");
    for p in procs {
        assert_eq!(p["priority"], 70, "{p}");
        assert_eq!(p["fifo_threads"], p["threads"], "{p}");
        if let Some(cpu) = rt["granted"]["controller_cpu"].as_u64() {
            assert_eq!(p["cpus"], serde_json::json!([cpu]), "{p}");
        }
    }
    assert_eq!(rt["granted"]["controller_priority"], 70);
}

/// Regression (the 1-hour soak of issue 25): when the harness's machine stalled for
/// 20 ms (a VM's vCPU descheduled: `plant_step_us.max` 10 ms), the ticks it then sent too
/// late to be answered in time counted as the controller's deadline misses, 10 in a row
/// tripped the safe state, and the run ended `controller_fault` — blaming the controller
/// for the harness's lateness. Now a tick whose tick message leaves less than half a
/// period before the next deadline is no miss of the controller's: it is counted as
/// `realtime.starved_ticks` with a `harness_late` event, and the run goes on. The stall is
/// made here by stopping `hil` (SIGSTOP) for 200 ms, 100 ticks, mid-run; the controller
/// takes 300 µs per answer, so that the ticks `hil` then sends back to back, each already
/// past its deadline, go unanswered in their window (as after the soak's stall).
#[test]
fn a_stalled_harness_is_not_the_controllers_deadline_miss() {
    let _rt = crate::common::realtime_lock();
    use std::time::Duration;

    use crate::common::{Running, p_controller_cmd, run_args};

    let tmp = tempfile::tempdir().unwrap();
    let sc = step(tmp.path(), "duration = 3.0");
    let out = tmp.path().join("run");
    let controller = p_controller_cmd("--compute-us 300");
    let mut p = Running::spawn(&run_args(
        &sc,
        &out,
        Some(&controller),
        &["--mode", "realtime"],
    ));
    p.wait_stderr("hil: running rt_step", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(1200));
    p.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(200));
    p.signal(libc::SIGCONT);
    let d = p.finish(Duration::from_secs(30));
    let r = report(&out);
    let rt = &r["realtime"];
    assert_ne!(
        r["verdict"], "controller_fault",
        "{}: {}",
        r["reason"], d.stderr
    );
    let starved = rt["starved_ticks"].as_u64().unwrap();
    assert!(
        starved >= 50,
        "{starved} starved ticks after a 200 ms stop: {rt}"
    );
    let events = r["faults"].as_array().unwrap();
    assert!(
        events.iter().any(|e| e["kind"] == "harness_late"),
        "no harness_late event"
    );
    // Every tick is one of: answered, the controller's miss, the harness's.
    let misses = r["can"]["deadline_misses"].as_u64().unwrap();
    let answered = r["can"]["latency_us"]["samples"].as_u64().unwrap();
    assert_eq!(answered + misses + starved, 1500, "{}", r["can"]);
    // The stall's ticks are the harness's, not the controller's. (Misses of its own the
    // controller may have: the suite's other tests load the same 2 cores, and an answer
    // over its window anywhere in the run is one; they are scattered, never the
    // stall's hundred.)
    assert!(
        misses < starved,
        "{misses} misses of the controller's, {starved} starved ticks: {}",
        r["can"]
    );
    d.assert_code(0);
}
