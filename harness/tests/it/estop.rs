//! E-stop end to end: a third process on the bus (`hil bus send`, as an operator's
//! `cansend` would) sends `EStop_Req` mid-run; the plant latches it within one tick
//! (`Plant_Status` mode `EStop`, `Plant_EStop = 1`, valves centred), the report has the
//! `estop` event with source and reason decoded, the run holds 0.1 s and ends as
//! `controller_fault` (exit 3). In lockstep and in real time.

use std::path::Path;
use std::time::Duration;

use bench_can::log::{LogReader, format_frame};
use bench_can::virtual_bus::fresh_name;
use can_matrix::protocol::{
    BenchMessage, EStopMsg, EStopReason, EStopSource, Encoder, PlantMode, Protocol,
};

use crate::common::{self, Running, p_controller_cmd, read, report, run_args, write_scenario};

/// `EStop_Req` from an operator's button, in cansend syntax.
fn estop_frame() -> String {
    let protocol = Protocol::bench();
    let mut enc = Encoder::new(protocol);
    let f = enc
        .encode(&BenchMessage::EStop(EStopMsg {
            source: EStopSource::Operator,
            reason: EStopReason::Button,
        }))
        .unwrap();
    let text = format_frame(&f.frame);
    assert_eq!(text, "014#5A2001", "docs/realtime.md shows this frame");
    text
}

/// Runs a long bucket step on `virtual:NAME` in `mode`, sends the E-stop from a third
/// process once the run is going, and returns the run directory's report.
fn run_and_estop(dir: &Path, mode: &str) -> (Option<i32>, serde_json::Value, String) {
    let name = fresh_name("estop-it");
    // Long enough that the E-stop, not the end, stops it.
    let sc = write_scenario(
        dir,
        "estop",
        &format!("duration = 600.0\nmode = \"{mode}\"\nbus = \"virtual:{name}\""),
        "",
        "[reference.bucket]\nkind = \"sine\"\noffset = 0.1\namplitude = 0.03\nfreq_hz = 0.5\n",
    );
    let out = dir.join("run");
    let ctrl = p_controller_cmd("");
    let mut hil = Running::spawn(&run_args(&sc, &out, Some(&ctrl), &[]));
    hil.wait_stderr("hil: running", Duration::from_secs(60));
    // Past the controller's start-up, well inside the tick loop.
    std::thread::sleep(Duration::from_millis(700));
    let bus = format!("virtual:{name}");
    let sent = common::run(&["bus", "send", &bus, &estop_frame()]);
    assert_eq!(sent.code, Some(0), "hil bus send: {}", sent.stderr);
    let done = hil.finish(Duration::from_secs(60));
    (done.code, report(&out), done.stderr)
}

/// The tick of every `Plant_Status` in the log (from the `Sync` before it), with its
/// mode and E-stop bit.
fn statuses(log: &Path) -> Vec<(u32, PlantMode, bool, bool)> {
    let protocol = Protocol::bench();
    let mut r = LogReader::open(log).unwrap();
    let mut tick = None;
    let mut out = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        match protocol.decode(&rec.frame).map(|d| d.message) {
            Ok(BenchMessage::Sync(s)) => tick = Some(s.tick),
            Ok(BenchMessage::PlantStatus(s)) => {
                if let Some(t) = tick {
                    out.push((t, s.mode, s.estop, s.safe_state));
                }
            }
            _ => {}
        }
    }
    out
}

fn check(code: Option<i32>, r: &serde_json::Value, stderr: &str, out: &Path) {
    assert_eq!(code, Some(3), "{stderr}");
    assert_eq!(r["verdict"], "controller_fault", "{}", r["reason"]);
    let reason = r["reason"].as_str().unwrap();
    assert!(
        reason.contains("E-stop: EStop_Req from operator (button)"),
        "{reason}"
    );
    let events: Vec<&serde_json::Value> = r["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "estop")
        .collect();
    assert_eq!(events.len(), 1, "{}", r["faults"]);
    let e = events[0];
    assert_eq!(e["source"], "operator");
    assert_eq!(e["reason"], "button");
    assert_eq!(e["id"], "0x014");
    assert_eq!(r["fault_counts"]["estop"], 1);
    let period = r["period_s"].as_f64().unwrap();
    let t_estop = e["t_s"].as_f64().unwrap();
    let k = (t_estop / period).round() as u32;
    assert!(
        k > 0,
        "the E-stop came at tick {k}: before the run got going"
    );
    // Held 0.1 s, then ended: far before the scenario's 600 s.
    let sim = r["sim_time_s"].as_f64().unwrap();
    assert!(
        sim >= t_estop + 0.1 - 1e-9 && sim < t_estop + 0.1 + 2.0 * period,
        "sim {sim}, E-stop at {t_estop}"
    );

    // The log: running up to the E-stop's tick, E-stop from the next tick's status on.
    let st = statuses(&out.join("bus.log"));
    let first = st
        .iter()
        .find(|s| s.2)
        .unwrap_or_else(|| panic!("no Plant_Status with Plant_EStop = 1"));
    assert!(
        first.0 <= k + 1,
        "E-stop status at tick {}, request at tick {k}",
        first.0
    );
    for s in &st {
        if s.0 < first.0 {
            assert_eq!(s.1, PlantMode::Running, "tick {}", s.0);
        } else {
            assert_eq!(
                (s.1, s.2, s.3),
                (PlantMode::EStop, true, true),
                "tick {}",
                s.0
            );
        }
    }
    // Valves centred from the E-stop's tick: the applied command is 0 from there.
    let csv = read(&out.join("signals.csv"));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cmd = header.iter().position(|h| *h == "bucket_cmd_v").unwrap();
    let mut moving_before = false;
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let tick = (v[0] / period).round() as u32;
        if tick >= first.0 {
            assert_eq!(v[cmd], 0.0, "command at tick {tick}");
            assert_eq!(v[1], 1.0, "safe_state column at tick {tick}");
        } else if v[cmd] != 0.0 {
            moving_before = true;
        }
    }
    assert!(
        moving_before,
        "the controller never drove the valve before the E-stop"
    );
}

#[test]
fn an_estop_from_a_third_process_latches_within_one_tick_in_lockstep() {
    let tmp = tempfile::tempdir().unwrap();
    let (code, r, stderr) = run_and_estop(tmp.path(), "lockstep");
    assert_eq!(r["mode"], "lockstep");
    check(code, &r, &stderr, &tmp.path().join("run"));
}

#[test]
fn an_estop_from_a_third_process_latches_within_one_tick_in_real_time() {
    let _rt = crate::common::realtime_lock();
    let tmp = tempfile::tempdir().unwrap();
    let (code, r, stderr) = run_and_estop(tmp.path(), "realtime");
    assert_eq!(r["mode"], "realtime");
    assert!(r["realtime"].is_object(), "{r}");
    check(code, &r, &stderr, &tmp.path().join("run"));
}
