//! Values a scenario file may hold that a run cannot (issue 25, defects 1 to 3 and 10): each is
//! refused by `hil check` and `hil run` alike, with exit 2 and `file:line: field`, at once
//! — never a panic, an allocation failure or a check that spins.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::common::{BUCKET_STEP, Running, report, run_args, run_for, write_scenario};

/// Far more than a refusal takes; a check that walks 10^30 ticks never gets there.
const QUICK: Duration = Duration::from_secs(60);

/// `hil check` and `hil run` of scenario `sc` (run into `out`) both exit 2 with
/// `expected` in their stderr, at once and without a panic; nothing is run.
#[track_caller]
fn assert_refused(sc: &Path, out: &Path, expected: &str) {
    for args in [
        vec!["check", sc.to_str().unwrap()],
        run_args(sc, out, None, &[]),
    ] {
        let d = run_for(&args, QUICK);
        assert_eq!(d.code, Some(2), "hil {}: {}", args[0], d.stderr);
        assert!(
            d.stderr.contains(expected),
            "hil {}: expected {expected:?} in\n{}",
            args[0],
            d.stderr
        );
        assert!(!d.stderr.contains("panicked"), "{}", d.stderr);
    }
    assert!(
        !out.join("report.json").exists(),
        "no run for a refused scenario"
    );
}

/// [`assert_refused`] for a bucket scenario with `head` at its top and `controller` lines
/// in `[controller]`.
#[track_caller]
fn refused(head: &str, controller: &str, expected: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(tmp.path(), "limit", head, controller, BUCKET_STEP);
    assert_refused(&sc, &tmp.path().join("run"), expected);
}

/// Regression (issue 25, defect 1): `response_timeout_s = 1e30` (or `startup_timeout_s`,
/// or i64::MAX) passed the check, then `hil run` panicked converting it to a `Duration`
/// (exit 4, no report).
#[test]
fn timeouts_a_run_cannot_represent_are_refused_at_check_not_a_panic_in_run() {
    refused(
        "period = 0.002\nduration = 0.5",
        "response_timeout_s = 1e30",
        "limit.toml:13: controller.response_timeout_s: 1e30 s: a timeout must be at most 86400 s",
    );
    refused(
        "period = 0.002\nduration = 0.5",
        "startup_timeout_s = 9223372036854775807",
        "limit.toml:13: controller.startup_timeout_s: 9.223372036854776e18 s: a timeout must be at most 86400 s",
    );
    refused(
        "period = 0.002\nduration = 0.5",
        "heartbeat_timeout_s = 1e300",
        "controller.heartbeat_timeout_s: 1e300 s: a timeout must be at most 86400 s",
    );
}

/// Regression (issue 25, defect 2): `command_delay_ticks = 1000000000` passed the check,
/// then the run aborted allocating 32 GB for the commands in flight (SIGABRT).
#[test]
fn a_command_delay_of_a_billion_ticks_is_refused_at_check_not_an_allocation_abort() {
    refused(
        "period = 0.002\nduration = 0.5",
        "command_delay_ticks = 1000000000",
        "limit.toml:13: controller.command_delay_ticks: 1000000000 ticks: at most 10000",
    );
}

/// Regression (issue 25, defect 3): `duration = 1e9`, `1e30` or `period = 1e-300` made
/// `hil check` spin over the ticks; now a bound of 10^8 ticks, said at once.
#[test]
fn more_ticks_than_a_run_may_have_are_refused_at_once_not_a_spinning_check() {
    refused(
        "period = 0.002\nduration = 1e9",
        "",
        "limit.toml:4: duration: 1000000000 s at a period of 0.002 s is 5.000e11 ticks; a run has at most 1e8",
    );
    refused(
        "period = 0.002\nduration = 1e30",
        "",
        "limit.toml:4: duration: ",
    );
    refused(
        "period = 1e-300\nduration = 1.0",
        "",
        "is 1.000e300 ticks; a run has at most 1e8",
    );
    // The flag is held to the same bound.
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "flag",
        "period = 0.002\nduration = 0.5",
        "",
        BUCKET_STEP,
    );
    let out = tmp.path().join("run");
    let d = run_for(&run_args(&sc, &out, None, &["--duration", "1e9"]), QUICK);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr
            .contains("--duration: 1000000000 s at the scenario's period of 0.002 s is 5.000e11 ticks; a run has at most 1e8"),
        "{}",
        d.stderr
    );
}

/// Regression (issue 25, defect 3, "the first signal honoured in every phase"): the
/// check is bounded now (above); the start-up is the other phase that can last — a
/// controller that never sends its first heartbeat is waited for up to
/// `startup_timeout_s`. One SIGINT there ends the run at once: exit 130, the report
/// written and marked aborted, the controller stopped.
#[test]
fn the_first_signal_is_honoured_while_the_controller_is_awaited() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "mute",
        "period = 0.002\nduration = 0.5",
        "startup_timeout_s = 300.0",
        BUCKET_STEP,
    );
    let out = tmp.path().join("run");
    let mut p = Running::spawn(&run_args(&sc, &out, Some("sleep 600"), &[]));
    p.wait_stderr("hil: running mute", QUICK);
    std::thread::sleep(Duration::from_millis(300));
    let sent = Instant::now();
    p.signal(libc::SIGINT);
    let d = p.finish(QUICK);
    let took = sent.elapsed();
    assert_eq!(d.code, Some(130), "{}", d.stderr);
    assert!(
        took < Duration::from_secs(10),
        "the signal took {took:?} to act"
    );
    let r = report(&out);
    assert_eq!(r["verdict"], "aborted", "{r}");
    assert_eq!(r["sim_time_s"], 0.0);
    let pid = r["controller_pid"].as_i64().unwrap() as libc::pid_t;
    // SAFETY: kill with signal 0 only checks for existence.
    assert_ne!(
        unsafe { libc::kill(-pid, 0) },
        0,
        "controller group {pid} outlived hil"
    );
}

/// [`assert_refused`] for a bucket scenario with `body` whose text `edit` changes, for
/// what `write_scenario` cannot say.
#[track_caller]
fn refused_edited(body: &str, edit: impl Fn(String) -> String, expected: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "limit",
        "period = 0.002\nduration = 0.5",
        "",
        body,
    );
    std::fs::write(&sc, edit(std::fs::read_to_string(&sc).unwrap())).unwrap();
    assert_refused(&sc, &tmp.path().join("run"), expected);
}

/// Regression (issue 25, defect 10): a NUL byte in a controller `env` value passed the
/// check, then the run failed to spawn the controller (exit 3, no report).
#[test]
fn a_nul_byte_in_the_controllers_environment_is_refused_at_check() {
    refused_edited(
        BUCKET_STEP,
        |t| {
            t.replace(
                "[controller]\n",
                "[controller]\nenv = { GAINS = \"a\\u0000b\" }\n",
            )
        },
        "controller.env.GAINS: the value contains a NUL byte",
    );
}

/// Regression (issue 25, defect 10): a 300-character `name` passed the check, then the
/// default run directory `<name>-<time>` failed with ENAMETOOLONG.
#[test]
fn a_name_too_long_for_the_run_directory_is_refused_at_check() {
    let long = "n".repeat(300);
    refused_edited(
        BUCKET_STEP,
        |t| t.replace("name = \"limit\"", &format!("name = \"{long}\"")),
        "limit.toml:1: name: 300 bytes: at most 200",
    );
}

/// Regression (issue 25, defect 10): a random disturbance whose `high_hz` equals the
/// Nyquist frequency was accepted, though the band must lie below it.
#[test]
fn a_disturbance_band_reaching_nyquist_is_refused() {
    let body = format!(
        "{BUCKET_STEP}\n[disturbance.bucket]\nkind = \"random\"\nstd = 100.0\nhigh_hz = 250.0\n"
    );
    refused_edited(
        &body,
        |t| t,
        "disturbance.bucket.high_hz: 250 Hz: must be below the Nyquist frequency of the control period, 250 Hz",
    );
}

/// Regression (issue 25, defect 10): a plant that fails to integrate (`amplifier.gain =
/// 1e308`) made `hil run` exit 4 with no report. Now the run stops at that tick and its
/// files are written: verdict `internal_error` with the reason, a `plant_failure` event,
/// the logs up to the failure.
#[test]
fn a_plant_that_fails_to_integrate_still_gets_its_report() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "diverge",
        "period = 0.002\nduration = 0.5",
        "",
        BUCKET_STEP,
    );
    let text = std::fs::read_to_string(&sc).unwrap().replace(
        "overrides = [\"initial.position = 0.05\"]",
        "overrides = [\"initial.position = 0.05\", \"amplifier.gain = 1e308\"]",
    );
    std::fs::write(&sc, text).unwrap();
    let out = tmp.path().join("run");
    let ctl = crate::common::p_controller_cmd("");
    let d = run_for(&run_args(&sc, &out, Some(&ctl), &[]), QUICK);
    assert_eq!(d.code, Some(4), "{}", d.stderr);
    let r = crate::common::report(&out);
    assert_eq!(r["verdict"], "internal_error", "{r:#}");
    let reason = r["reason"].as_str().unwrap();
    assert!(
        reason.contains("the plant failed to step at t = "),
        "{reason}"
    );
    let events = r["faults"].as_array().unwrap();
    assert!(
        events.iter().any(|e| e["kind"] == "plant_failure"),
        "{events:#?}"
    );
    for f in ["bus.log", "signals.csv", "junit.xml"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
}

/// Regression (issue 25, defect 10): rejections of well-formed TOML that carried no line
/// number — an unknown plant, a bad `plant.overrides` entry, `multi_step` steps out of
/// order — now name the line like every other error.
#[test]
fn plant_name_overrides_and_step_order_errors_name_their_line() {
    refused_edited(
        BUCKET_STEP,
        |t| t.replace("name = \"bench_cylinder\"", "name = \"no_such_plant\""),
        "limit.toml:7: plant.name: unknown plant `no_such_plant`; valid plants: bench_cylinder, excavator",
    );
    refused_edited(
        BUCKET_STEP,
        |t| {
            t.replace(
                "overrides = [\"initial.position = 0.05\"]",
                "overrides = [\"initial.position = 0.05\", \"amplifier.gain = -1\"]",
            )
        },
        "limit.toml:9: plant.overrides[1]: `amplifier.gain = -1`: amplifier.gain: must be > 0, got -1",
    );
    refused_edited(
        "[reference.bucket]\nkind = \"multi_step\"\nfrom = 0.05\nsteps = [\n  [0.5, 0.1],\n  [0.2, 0.05],\n]\n",
        |t| t,
        "limit.toml:20: reference.bucket.steps[1].at: steps must be in time order, 0.2 < 0.5",
    );
}
