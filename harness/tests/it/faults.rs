//! Fault schedules end to end: every bus fault kind of `bench_can::faults` and every
//! plant fault kind of `plant_models`, injected by the real `hil run` against the real
//! `p_controller` process; each shows its event in `report.json` and its effect in the
//! metrics, compared with a fault-free run of the same scenario. Bad fault specs are
//! refused with exit 2 and `FILE:LINE: faults[i].FIELD`. And the controllers that never
//! start, hang before their first heartbeat, or send garbage.
//!
//! The scenario: bucket step 50 -> 80 mm at 0.05 s (small enough that the P controller
//! does not saturate, so sensor and valve faults change what it does), 0.6 s simulated,
//! a 50 ms response timeout so that deadline misses cost little wall time.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde_json::Value;

use crate::common::{
    RUN_TIMEOUT, ensure_bench_controller, hil_run, p_controller_cmd, read, report, run_args,
    run_for, workspace, write_scenario,
};

const REFERENCE: &str = "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.08\nat = 0.05\n";

/// One finished run.
struct Run {
    code: Option<i32>,
    stderr: String,
    r: Value,
    out: PathBuf,
    _tmp: tempfile::TempDir,
}

fn scenario(dir: &Path, name: &str, controller: &str, faults: &str) -> PathBuf {
    write_scenario(
        dir,
        name,
        "duration = 0.6",
        &format!("response_timeout_s = 0.05\n{controller}"),
        &format!("{REFERENCE}\n{faults}"),
    )
}

fn run_ctrl(name: &str, faults: &str, controller_line: &str, controller: &str) -> Run {
    let tmp = tempfile::tempdir().unwrap();
    let sc = scenario(tmp.path(), name, controller_line, faults);
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, controller, &[]);
    assert!(
        out.join("report.json").is_file(),
        "no report (exit {:?}); stderr:\n{}",
        d.code,
        d.stderr
    );
    Run {
        code: d.code,
        stderr: d.stderr,
        r: report(&out),
        out,
        _tmp: tmp,
    }
}

fn run_with(name: &str, faults: &str) -> Run {
    run_ctrl(name, faults, "", &p_controller_cmd(""))
}

/// The fault-free run of the same scenario, once for the whole module.
fn baseline() -> &'static Value {
    static B: OnceLock<Value> = OnceLock::new();
    B.get_or_init(|| {
        let b = run_with("baseline", "");
        assert_eq!(b.code, Some(0), "{}", b.stderr);
        assert_eq!(
            b.r["faults"].as_array().unwrap().len(),
            0,
            "{}",
            b.r["faults"]
        );
        assert_eq!(num(&b.r, "/can/deadline_misses"), 0.0);
        assert_eq!(num(&b.r, "/can/alive_gaps"), 0.0);
        assert_eq!(num(&b.r, "/can/crc_errors"), 0.0);
        b.r
    })
}

fn num(r: &Value, pointer: &str) -> f64 {
    r.pointer(pointer)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{pointer} is not a number in the report"))
}

/// Injected events of `kind` (those with a `layer`).
fn injected<'a>(r: &'a Value, kind: &str) -> Vec<&'a Value> {
    r["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == kind && e.get("layer").is_some())
        .collect()
}

fn count(r: &Value, kind: &str) -> f64 {
    r["fault_counts"][kind].as_f64().unwrap_or(0.0)
}

fn bus(kind: &str, rest: &str) -> String {
    format!("[[faults]]\nlayer = \"bus\"\nkind = \"{kind}\"\n{rest}\n")
}

fn plant(target: &str, kind: &str, rest: &str) -> String {
    format!("[[faults]]\nlayer = \"plant\"\ntarget = \"{target}\"\nkind = \"{kind}\"\n{rest}\n")
}

/// Prints what a test measured next to the fault-free figure.
fn show(what: &str, pointer: &str, r: &Value) -> (f64, f64) {
    let (b, v) = (num(baseline(), pointer), num(r, pointer));
    eprintln!("{what}: {pointer} {v:.3} (fault-free {b:.3})");
    (b, v)
}

// ---------------------------------------------------------------------------------------
// Bus faults (the harness's side of the bus, through FaultyBus)

#[test]
fn bus_drop_of_valve_cmd_gives_deadline_misses() {
    // Valve_Cmd (0x020) received by the harness, dropped for ticks 100..107.
    let f = run_with(
        "drop",
        &bus(
            "drop",
            "ids = \"0x020\"\ndirection = \"recv\"\nprobability = 1.0\nstart_s = 0.2\nend_s = 0.216",
        ),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("drop", "/can/deadline_misses", &f.r);
    assert_eq!((b, v), (0.0, 8.0));
    let ev = injected(&f.r, "drop");
    assert_eq!(ev.len(), 8);
    assert_eq!(ev[0]["t_s"], 0.2);
    assert_eq!(ev[0]["direction"], "recv");
    assert_eq!(ev[0]["id"], "0x020");
    assert_eq!(ev[0]["fault"], 0);
    // The commands after the gap jump in their alive counter.
    assert!(num(&f.r, "/can/alive_gaps") >= 1.0, "{}", f.r["can"]);
}

#[test]
fn bus_delay_of_motion_gives_deadline_misses() {
    // Bucket_Motion (0x100) sent to the controller held 3 ms (1.5 ticks) for 5 ticks: the
    // controller waits for that tick's Motion, so ticks 100 and 101 get no answer; from
    // tick 102 on the released Motion of the tick before completes the controller's
    // pending tick and its command arrives one tick late (measured: 2 misses).
    let f = run_with(
        "delay",
        &bus(
            "delay",
            "ids = \"0x100\"\ndelay_s = 0.003\nstart_s = 0.2\nend_s = 0.21",
        ),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("delay", "/can/deadline_misses", &f.r);
    assert!(b == 0.0 && (1.0..=5.0).contains(&v), "misses {v}");
    let ev = injected(&f.r, "delay");
    assert_eq!(ev.len(), 5);
    assert!(
        ev[0]["detail"].as_str().unwrap().contains("held 3000 us"),
        "{}",
        ev[0]
    );
    assert_eq!(ev[0]["direction"], "send");
}

#[test]
fn bus_duplicate_of_valve_cmd_gives_an_alive_gap() {
    let f = run_with(
        "duplicate",
        &bus(
            "duplicate",
            "ids = \"0x020\"\ndirection = \"recv\"\nstart_s = 0.2\nend_s = 0.202",
        ),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("duplicate", "/can/alive_gaps", &f.r);
    assert_eq!((b, v), (0.0, 1.0));
    assert_eq!(num(&f.r, "/can/bad_frames/alive_gaps"), 1.0);
    let ev = injected(&f.r, "duplicate");
    assert_eq!(ev.len(), 1);
    assert_eq!(ev[0]["detail"], "1 extra copy");
}

#[test]
fn bus_reorder_of_refdyn_gives_a_deadline_miss() {
    // Bucket_RefDyn (0x201), the tick's last frame, held until the next frame (the next
    // tick's Sync): the controller never has tick 100's reference complete in time.
    let f = run_with(
        "reorder",
        &bus("reorder", "ids = \"0x201\"\nstart_s = 0.2\nend_s = 0.202"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("reorder", "/can/deadline_misses", &f.r);
    assert_eq!((b, v), (0.0, 1.0));
    let ev = injected(&f.r, "reorder");
    assert_eq!(ev.len(), 1);
    assert_eq!(ev[0]["id"], "0x201");
}

#[test]
fn bus_corrupt_of_valve_cmd_gives_crc_errors() {
    let f = run_with(
        "corrupt",
        &bus(
            "corrupt",
            "ids = \"0x020\"\ndirection = \"recv\"\nstart_s = 0.2\nend_s = 0.21",
        ),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("corrupt", "/can/crc_errors", &f.r);
    assert_eq!((b, v), (0.0, 5.0));
    assert_eq!(num(&f.r, "/can/bad_frames/crc_errors"), 5.0);
    // A corrupt command is no command.
    assert_eq!(num(&f.r, "/can/deadline_misses"), 5.0);
    assert_eq!(injected(&f.r, "corrupt").len(), 5);
    assert_eq!(count(&f.r, "crc_error"), 5.0);
}

#[test]
fn bus_freeze_of_motion_gives_overshoot() {
    // The controller sees the position of t = 0.1 s until 0.3 s: it keeps pushing.
    let f = run_with(
        "freeze",
        &bus("freeze", "ids = \"0x100\"\nstart_s = 0.1\nend_s = 0.3"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("freeze", "/cylinders/bucket/step/overshoot_percent", &f.r);
    assert!(v > b + 20.0, "overshoot {v} % vs {b} %");
    let (b, v) = show("freeze", "/cylinders/bucket/mean_abs_error_mm", &f.r);
    assert!(v > b + 2.0, "mean |e| {v} vs {b}");
    assert_eq!(count(&f.r, "freeze"), 100.0);
    assert_eq!(injected(&f.r, "freeze").len(), 50, "capped at 50 per kind");
}

#[test]
fn bus_silence_of_sync_gives_deadline_misses() {
    let f = run_with(
        "silence",
        &bus("silence", "ids = \"0x010\"\nstart_s = 0.2\nend_s = 0.212"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("silence", "/can/deadline_misses", &f.r);
    assert_eq!((b, v), (0.0, 6.0));
    let ev = injected(&f.r, "silence");
    assert_eq!(ev.len(), 6);
    assert_eq!(ev[0]["id"], "0x010");
    // Six Sync frames are missing from the log.
    let log = read(&f.out.join("bus.log"));
    assert_eq!(log.lines().filter(|l| l.contains(" 010#")).count(), 300 - 6);
}

#[test]
fn bus_flood_raises_the_bus_load() {
    // A babbling node at id 0x000, 2 kHz from 0.1 s to the end.
    let f = run_with("flood", &bus("flood", "rate_hz = 2000\nstart_s = 0.1"));
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    let (b, v) = show("flood", "/can/bus_load_percent", &f.r);
    assert!(v > b + 15.0, "bus load {v} % vs {b} %");
    let n = count(&f.r, "flood");
    assert!((1000.0..=1002.0).contains(&n), "{n} injections");
    let (b, v) = show("flood", "/can/frames_total", &f.r);
    assert_eq!(v - b, n);
    // The controller keeps up.
    assert_eq!(num(&f.r, "/can/deadline_misses"), 0.0);
    assert_eq!(injected(&f.r, "flood")[0]["id"], "0x000");
}

#[test]
fn bus_off_gives_misses_and_a_safe_state_trip() {
    let f = run_with("bus_off", &bus("bus_off", "start_s = 0.2\nend_s = 0.3"));
    assert_eq!(f.code, Some(3), "{}", f.stderr);
    assert_eq!(f.r["verdict"], "controller_fault");
    let (b, v) = show("bus_off", "/can/deadline_misses", &f.r);
    assert_eq!((b, v), (0.0, 10.0));
    assert!(num(&f.r, "/can/send_errors") > 0.0, "{}", f.r["can"]);
    let ev = injected(&f.r, "bus_off");
    assert!(
        ev[0]["detail"].as_str().unwrap().contains("node bus-off"),
        "{}",
        ev[0]
    );
    assert_eq!(ev[0]["t_s"], 0.2);
    assert_eq!(count(&f.r, "safe_state"), 1.0);
}

#[test]
fn bus_faults_with_probabilities_are_reproducible() {
    let faults = bus(
        "drop",
        "ids = \"0x100\"\nprobability = 0.2\nstart_s = 0.1\nend_s = 0.3",
    );
    let (a, b) = (run_with("repro", &faults), run_with("repro", &faults));
    assert_eq!(a.code, Some(0), "{}", a.stderr);
    let drops = count(&a.r, "drop");
    assert!(
        drops > 5.0 && drops < 40.0,
        "{drops} of 100 dropped at p = 0.2"
    );
    assert_eq!(a.r["faults"], b.r["faults"]);
    assert_eq!(a.r["can"]["deadline_misses"], b.r["can"]["deadline_misses"]);
    let log = |r: &Run| std::fs::read(r.out.join("bus.log")).unwrap();
    assert!(
        log(&a) == log(&b),
        "bus.log differs between two seeded runs"
    );
}

// ---------------------------------------------------------------------------------------
// Plant faults (switched on and off between steps on the virtual clock)

fn on_off(r: &Value, kind: &str, on: f64, off: Option<f64>) {
    let ev = injected(r, kind);
    assert_eq!(ev.len(), 1 + usize::from(off.is_some()), "{}", r["faults"]);
    assert_eq!(ev[0]["layer"], "plant");
    assert_eq!(ev[0]["state"], "on");
    assert!((num(ev[0], "/t_s") - on).abs() < 1e-9, "{}", ev[0]);
    if let Some(off) = off {
        assert_eq!(ev[1]["state"], "off");
        assert!((num(ev[1], "/t_s") - off).abs() < 1e-9, "{}", ev[1]);
    }
}

#[test]
fn plant_sensor_bias_gives_a_steady_state_error() {
    // The controller servoes the biased reading: the true rod ends ~5 mm short.
    let f = run_with(
        "bias",
        &plant("bucket.position", "bias", "bias = 0.005\nstart_s = 0.2"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "bias", 0.2, None);
    assert_eq!(injected(&f.r, "bias")[0]["target"], "bucket.position");
    let (b, v) = show("bias", "/cylinders/bucket/step/steady_state_error_mm", &f.r);
    assert!(v > b + 2.0 && v < 5.5, "steady-state error {v} mm vs {b}");
}

#[test]
fn plant_sensor_drift_gives_a_growing_error() {
    let f = run_with(
        "drift",
        &plant("bucket.position", "drift", "rate = 0.05\nstart_s = 0.2"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "drift", 0.2, None);
    // 0.05 m/s for 0.4 s: up to 20 mm of drift at the end.
    let (b, v) = show(
        "drift",
        "/cylinders/bucket/step/steady_state_error_mm",
        &f.r,
    );
    assert!(v > b + 5.0, "steady-state error {v} mm vs {b}");
}

#[test]
fn plant_sensor_noise_roughens_the_command() {
    let f = run_with(
        "noise",
        &plant("bucket.position", "noise", "std_dev = 0.002\nstart_s = 0.2"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "noise", 0.2, None);
    let (b, v) = show("noise", "/cylinders/bucket/command_total_variation_v", &f.r);
    assert!(v > 3.0 * b, "command total variation {v} V vs {b}");
}

#[test]
fn plant_sensor_stuck_gives_overshoot() {
    let f = run_with(
        "stuck",
        &plant("bucket.position", "stuck", "start_s = 0.1\nend_s = 0.3"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "stuck", 0.1, Some(0.3));
    let (b, v) = show("stuck", "/cylinders/bucket/step/overshoot_percent", &f.r);
    assert!(v > b + 20.0, "overshoot {v} % vs {b} %");
}

#[test]
fn plant_sensor_dropout_withholds_motion_and_gives_misses() {
    // A NaN reading has no encoding: the Motion frame is not sent, the controller waits.
    let f = run_with(
        "dropout",
        &plant("bucket.position", "dropout", "start_s = 0.2\nend_s = 0.21"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "dropout", 0.2, Some(0.21));
    let (b, v) = show("dropout", "/can/sensor_frames_withheld", &f.r);
    assert_eq!((b, v), (0.0, 5.0));
    let (b, v) = show("dropout", "/can/deadline_misses", &f.r);
    assert_eq!((b, v), (0.0, 5.0));
}

#[test]
fn plant_valve_stuck_gives_tracking_error() {
    let f = run_with(
        "valve_stuck",
        &plant(
            "bucket.valve",
            "valve_stuck",
            "position = 0.0\nstart_s = 0.05\nend_s = 0.15",
        ),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "valve_stuck", 0.05, Some(0.15));
    let (b, v) = show("valve_stuck", "/cylinders/bucket/mean_abs_error_mm", &f.r);
    assert!(v > b + 3.0, "mean |e| {v} vs {b}");
}

#[test]
fn plant_valve_offset_gives_a_steady_state_error() {
    let f = run_with(
        "valve_offset",
        &plant(
            "bucket.valve",
            "valve_offset",
            "offset = 0.05\nstart_s = 0.2",
        ),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "valve_offset", 0.2, None);
    let (b, v) = show(
        "valve_offset",
        "/cylinders/bucket/step/steady_state_error_mm",
        &f.r,
    );
    assert!(v > b + 2.0, "steady-state error {v} mm vs {b}");
}

#[test]
fn plant_valve_gain_slows_the_response() {
    let f = run_with(
        "valve_gain",
        &plant("bucket.valve", "valve_gain", "factor = 0.3"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "valve_gain", 0.0, None);
    let (b, v) = show("valve_gain", "/cylinders/bucket/mean_abs_error_mm", &f.r);
    assert!(v > b + 5.0, "mean |e| {v} vs {b}");
}

#[test]
fn plant_supply_pressure_drop_slows_the_response() {
    let f = run_with(
        "supply",
        &plant("supply", "supply_pressure_drop", "drop = 10e6"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "supply_pressure_drop", 0.0, None);
    let (b, v) = show("supply", "/cylinders/bucket/mean_abs_error_mm", &f.r);
    assert!(v > b + 2.0, "mean |e| {v} vs {b}");
}

#[test]
fn plant_leakage_increase_gives_a_steady_state_error() {
    let f = run_with(
        "leakage",
        &plant("bucket.cylinder", "leakage_increase", "internal = 1e-10"),
    );
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    on_off(&f.r, "leakage_increase", 0.0, None);
    let (b, v) = show(
        "leakage",
        "/cylinders/bucket/step/steady_state_error_mm",
        &f.r,
    );
    assert!(v > b + 3.0, "steady-state error {v} mm vs {b}");
}

// ---------------------------------------------------------------------------------------
// Bad fault specs: exit 2, FILE:LINE: faults[i].FIELD, nothing run

#[test]
fn bad_fault_specs_name_file_line_and_field() {
    let cases: &[(&str, &str, &str, &str)] = &[
        (
            "probability",
            &bus("drop", "probability = 1.5"),
            "probability = 1.5",
            "faults[0].probability: probability = 1.5: must be between 0 and 1",
        ),
        (
            "window",
            &bus("drop", "every = 2\nstart_s = 0.3\nend_s = 0.1"),
            "end_s = 0.1",
            "faults[0].end_s: end_s = 0.1 is not after start_s = 0.3",
        ),
        (
            "plant_window",
            &plant(
                "supply",
                "supply_pressure_drop",
                "drop = 1e6\nstart_s = 0.3\nend_s = 0.2",
            ),
            "end_s = 0.2",
            "faults[0].end_s: end_s = 0.2 is not after start_s = 0.3",
        ),
        (
            "unknown_kind",
            &bus("jam", ""),
            "kind = \"jam\"",
            "faults[0].kind: unknown bus fault kind `jam`",
        ),
        (
            "unknown_plant_kind",
            &plant("bucket.position", "wobble", ""),
            "kind = \"wobble\"",
            "faults[0].kind: unknown plant fault kind `wobble`",
        ),
        (
            "unknown_target",
            &plant("bucket.piston", "bias", "bias = 0.001"),
            "target = \"bucket.piston\"",
            "faults[0].target: plant `bench_cylinder` has no fault target `bucket.piston`",
        ),
        (
            "wrong_class",
            &plant("bucket.position", "valve_gain", "factor = 0.5"),
            "target = \"bucket.position\"",
            "faults[0].target: `bucket.position` does not take fault `valve_gain`",
        ),
        (
            "not_applicable",
            &bus("bus_off", "probability = 0.5"),
            "probability = 0.5",
            "faults[0].probability: probability does not apply to kind = \"bus_off\"",
        ),
    ];
    let tmp = tempfile::tempdir().unwrap();
    for (name, faults, line_text, expected) in cases {
        let sc = scenario(tmp.path(), name, "", faults);
        let text = read(&sc);
        let line = text
            .lines()
            .position(|l| l.trim() == *line_text)
            .unwrap_or_else(|| panic!("{line_text:?} not in\n{text}"))
            + 1;
        let want = format!("{}:{line}: {expected}", sc.display());
        let out = tmp.path().join(format!("out-{name}"));
        for args in [
            vec!["check", sc.to_str().unwrap()],
            run_args(&sc, &out, Some("/bin/true"), &[]),
        ] {
            let d = run_for(&args, RUN_TIMEOUT);
            assert_eq!(d.code, Some(2), "{name}: hil {}: {}", args[0], d.stderr);
            assert!(
                d.stderr.contains(&want),
                "{name}: hil {}: expected {want:?} in\n{}",
                args[0],
                d.stderr
            );
        }
        assert!(!out.join("report.json").exists(), "{name}: something ran");
    }
}

#[test]
fn the_second_of_two_faults_is_named_by_its_index() {
    let tmp = tempfile::tempdir().unwrap();
    let faults = format!(
        "{}\n{}",
        bus("drop", "probability = 0.1"),
        bus("corrupt", "bits = 0")
    );
    let sc = scenario(tmp.path(), "second", "", &faults);
    let text = read(&sc);
    let line = text.lines().position(|l| l == "bits = 0").unwrap() + 1;
    let d = run_for(&["check", sc.to_str().unwrap()], RUN_TIMEOUT);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    let want = format!(
        "{}:{line}: faults[1].bits: bits: 0: must be 1 to 512",
        sc.display()
    );
    assert!(
        d.stderr.contains(&want),
        "expected {want:?} in\n{}",
        d.stderr
    );
}

// ---------------------------------------------------------------------------------------
// Controllers that misbehave

#[test]
fn a_controller_that_exits_at_once_is_a_controller_fault() {
    let f = run_ctrl("never_starts", "", "", "false");
    assert_eq!(f.code, Some(3), "{}", f.stderr);
    assert_eq!(f.r["verdict"], "controller_fault");
    assert_eq!(num(&f.r, "/sim_time_s"), 0.0);
    let exit = &f.r["faults"][0];
    assert_eq!(exit["kind"], "controller_exit", "{}", f.r["faults"]);
    assert!(
        exit["detail"]
            .as_str()
            .unwrap()
            .contains("before its first heartbeat"),
        "{exit}"
    );
    assert!(
        f.r["controller_end"]
            .as_str()
            .unwrap()
            .contains("exited with status 1"),
        "{}",
        f.r["controller_end"]
    );
}

#[test]
fn a_controller_that_hangs_before_its_heartbeat_times_out_at_start_up() {
    let f = run_ctrl("hangs", "", "startup_timeout_s = 0.5", "sleep 30");
    assert_eq!(f.code, Some(3), "{}", f.stderr);
    assert_eq!(f.r["verdict"], "controller_fault");
    assert_eq!(num(&f.r, "/sim_time_s"), 0.0);
    assert_eq!(
        f.r["faults"][0]["kind"], "no_heartbeat",
        "{}",
        f.r["faults"]
    );
    let wall = num(&f.r, "/wall_time_s");
    assert!((0.5..10.0).contains(&wall), "wall {wall} s");
    // Stopped and reaped, not orphaned.
    assert!(
        f.r["controller_end"]
            .as_str()
            .unwrap()
            .contains("stopped by hil"),
        "{}",
        f.r["controller_end"]
    );
    let pid = f.r["controller_pid"].as_i64().unwrap() as libc::pid_t;
    // SAFETY: kill with signal 0 only checks for existence.
    assert!(
        unsafe { libc::kill(pid, 0) } != 0,
        "sleep {pid} outlived hil"
    );
}

#[test]
fn a_controller_that_sends_garbage_is_counted_and_the_run_survives() {
    // Every 10 ticks: an unknown id, a 4-byte Valve_Cmd, a bad CRC, 32.767 V.
    let f = run_ctrl("garbage", "", "", &p_controller_cmd("--garbage 10"));
    assert_eq!(f.code, Some(0), "{}", f.stderr);
    assert_eq!(f.r["verdict"], "pass");
    assert_eq!(num(&f.r, "/sim_time_s"), 0.6);
    let bad = &f.r["can"]["bad_frames"];
    eprintln!("garbage: {bad}");
    for kind in ["unknown_id", "wrong_dlc", "crc_errors", "out_of_range"] {
        assert_eq!(num(bad, &format!("/{kind}")), 30.0, "{kind}: {bad}");
    }
    assert_eq!(num(&f.r, "/can/crc_errors"), 30.0);
    // The real commands got through, in sequence.
    assert_eq!(num(&f.r, "/can/deadline_misses"), 0.0);
    assert_eq!(num(&f.r, "/can/alive_gaps"), 0.0);
    let (b, v) = show("garbage", "/cylinders/bucket/mean_abs_error_mm", &f.r);
    assert_eq!(b, v, "the garbage must not steer the plant");
    for kind in ["unknown_id", "wrong_dlc", "crc_error", "out_of_range"] {
        assert_eq!(count(&f.r, kind), 30.0, "{kind}: {}", f.r["fault_counts"]);
    }
}

#[test]
fn the_shipped_fault_scenario_checks() {
    ensure_bench_controller();
    let sc = workspace().join("fixtures/scenarios/bucket_faults.toml");
    let d = run_for(&["check", sc.to_str().unwrap()], RUN_TIMEOUT);
    assert_eq!(d.code, Some(0), "{}\n{}", d.stdout, d.stderr);
    assert!(d.stdout.contains("faults 2 bus + 1 plant"), "{}", d.stdout);
}
