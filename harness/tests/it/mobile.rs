//! The second, complete example (docs/connect.md): the excavator on a mobile-machinery
//! matrix (`fixtures/machines/mini_excavator.dbc`, `fixtures/bindings/mini_excavator.toml`)
//! against a controller that knows nothing but that DBC and runs on its own 10 ms timer
//! (`examples/python/mini_excavator_controller.py`, python-can and cantools over
//! `hil bus socketcand`), in real time.
//!
//! What the harness claims is checked against tools it did not write: its `bus.log` is
//! decoded with cantools through the machine's own DBC and compared with the plant's
//! recorded values. Without `$HIL_PYTHON` these tests say so and do nothing; CI sets it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use crate::common::{Done, num, read, report, run_args, run_for, workspace};
use crate::interop::python;

const T: Duration = Duration::from_secs(180);

const PERIOD_S: f64 = 0.002;

/// The shipped scenario, copied into `dir` with its relative paths made absolute and
/// `edits` (`(old, new)` text replacements) applied.
fn scenario(dir: &Path, edits: &[(&str, &str)]) -> PathBuf {
    let shipped = workspace().join("fixtures/scenarios/excavator_mobile_realtime.toml");
    let fixtures = workspace().join("fixtures");
    let mut text = read(&shipped).replace("\"../", &format!("\"{}/", fixtures.display()));
    for (old, new) in edits {
        assert!(text.contains(old), "{old:?} not in the shipped scenario");
        text = text.replace(old, new);
    }
    let path = dir.join("excavator_mobile_realtime.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The scenario's controller command with this build's `hil` and `$HIL_PYTHON`, and
/// `extra` arguments for the controller.
fn controller(py: &Path, extra: &str) -> String {
    format!(
        "{} bus socketcand --bus {{bus}} --listen 127.0.0.1:0 --channel vcan0 --exec -- {} {} \
         --host {{host}} --port {{port}} --channel {{channel}} {extra}",
        crate::common::hil_path().display(),
        py.display(),
        workspace()
            .join("examples/python/mini_excavator_controller.py")
            .display()
    )
}

fn run(py: &Path, sc: &Path, out: &Path, extra: &str) -> (Done, serde_json::Value) {
    let ctl = controller(py, extra);
    let _one = crate::common::realtime_lock();
    let d = run_for(&run_args(sc, out, Some(&ctl), &[]), T);
    let r = report(out);
    (d, r)
}

/// `can.periods[]`'s entry of message `name` from `source`.
#[track_caller]
fn period<'a>(r: &'a serde_json::Value, source: &str, name: &str) -> &'a serde_json::Value {
    let periods = r["can"]["periods"].as_array().expect("can.periods");
    periods
        .iter()
        .find(|p| p["source"] == source && p["name"] == name)
        .unwrap_or_else(|| panic!("no {source} {name} in {periods:#?}"))
}

/// Decodes every frame of `bus.log` that the machine's side sends (nodes MIO and JOY)
/// with cantools through the DBC: per line the log's timestamp, the message, its
/// signals, and each signal's resolution (its DBC scale).
const PY_DECODE: &str = r#"
import json, sys, can, cantools
db = cantools.database.load_file(sys.argv[1], database_format="dbc", strict=True)
for rec in can.LogReader(sys.argv[2]):
    try:
        msg = db.get_message_by_frame_id(rec.arbitration_id)
    except KeyError:
        continue
    if not rec.is_extended_id or not set(msg.senders) & {"MIO", "JOY"}:
        continue
    print(json.dumps({
        "t": rec.timestamp,
        "name": msg.name,
        "values": msg.decode(bytes(rec.data), decode_choices=False),
        "scales": {s.name: s.scale for s in msg.signals},
    }))
"#;

/// Each decoded signal: the `signals.csv` column it carries and the factor from the
/// column's SI unit to the signal's.
const CARRIES: &[(&str, &str, f64)] = &[
    ("BoomPos", "boom_pos_m", 1e3),
    ("ArmPos", "arm_pos_m", 1e3),
    ("BucketPos", "bucket_pos_m", 1e3),
    ("BoomVel", "boom_vel_m_s", 1e3),
    ("ArmVel", "arm_vel_m_s", 1e3),
    ("BucketVel", "bucket_vel_m_s", 1e3),
    ("BucketSpool", "bucket_spool", 100.0),
    ("BoomPCap", "boom_p_cap_pa", 1e-5),
    ("ArmPCap", "arm_p_cap_pa", 1e-5),
    ("BucketPCap", "bucket_p_cap_pa", 1e-5),
    ("BoomPRod", "boom_p_rod_pa", 1e-5),
    ("ArmPRod", "arm_p_rod_pa", 1e-5),
    ("BucketPRod", "bucket_p_rod_pa", 1e-5),
    ("BoomTarget", "boom_ref_m", 1e3),
    ("ArmTarget", "arm_ref_m", 1e3),
    ("BucketTarget", "bucket_ref_m", 1e3),
];

/// `signals.csv` as columns by name.
fn columns(path: &Path) -> BTreeMap<String, Vec<f64>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let names: Vec<String> = r.headers().unwrap().iter().map(str::to_string).collect();
    let mut cols: BTreeMap<String, Vec<f64>> =
        names.iter().map(|n| (n.clone(), Vec::new())).collect();
    for row in r.records() {
        for (n, v) in names.iter().zip(row.unwrap().iter()) {
            cols.get_mut(n).unwrap().push(v.parse().unwrap_or(f64::NAN));
        }
    }
    cols
}

/// The shipped example passes in real time; the report shows the controller's 10 ms
/// command period and its jitter against the DBC's cycle time, the machine's own
/// messages at their 10, 20 and 100 ms; and the run's `bus.log`, decoded with cantools
/// through the machine's DBC, carries the plant's recorded values within one resolution
/// step of each signal.
#[test]
fn own_matrix_controller_passes_in_real_time_and_its_bus_log_decodes_to_the_plants_values() {
    let test =
        "own_matrix_controller_passes_in_real_time_and_its_bus_log_decodes_to_the_plants_values";
    let Some(py) = python(test) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let sc = scenario(tmp.path(), &[]);
    let out = tmp.path().join("run");
    let (d, r) = run(&py, &sc, &out, "");
    let ctl = read(&out.join("controller.stderr"));
    assert_eq!(d.code, Some(0), "{}\ncontroller.stderr:\n{ctl}", d.stderr);
    assert_eq!(r["verdict"], "pass", "{r:#}");
    assert_eq!(r["mode"], "realtime");
    assert!(
        ctl.contains("mini_excavator_controller.py: finished after"),
        "{ctl}"
    );

    // The controller's timing, on the wall clock, against its DBC cycle time.
    let cmd = period(&r, "controller", "ValveCommands");
    assert_eq!(cmd["id"], "0x0CFE3021", "{cmd}");
    assert_eq!(num(&cmd["cycle_us"]), 10_000.0, "{cmd}");
    let mean = num(&cmd["period_mean_us"]);
    assert!((8_500.0..11_500.0).contains(&mean), "{cmd}");
    assert!(
        num(&cmd["jitter_us"]) > 0.0,
        "a wall-clock timer has jitter: {cmd}"
    );
    assert!(num(&cmd["frames"]) > 300.0, "4 s at 10 ms: {cmd}");
    for k in ["timeouts", "crc_errors", "counter_errors", "lost"] {
        assert_eq!(num(&cmd[k]), 0.0, "{k}: {cmd}");
    }
    let hb = period(&r, "controller", "VcuStatus");
    assert!(
        (85_000.0..115_000.0).contains(&num(&hb["period_mean_us"])),
        "{hb}"
    );
    // The machine's side sends by the DBC's cycle times, not once per 2 ms step.
    for (name, cycle) in [
        ("BoomArmPos", 10_000.0),
        ("BucketPos", 10_000.0),
        ("CapPressures", 20_000.0),
        ("RodPressures", 20_000.0),
        ("MachineStatus", 20_000.0),
        ("TargetPositions", 10_000.0),
    ] {
        let p = period(&r, "plant", name);
        assert_eq!(num(&p["cycle_us"]), cycle, "{p}");
        assert!(
            (num(&p["period_mean_us"]) - cycle).abs() < 0.05 * cycle,
            "{p}"
        );
    }
    // The grants reached the Python process behind `hil bus socketcand --exec`.
    let procs = r["realtime"]["controller_processes"]
        .as_array()
        .expect("realtime.controller_processes");
    assert!(
        procs.iter().any(|p| p["command"]
            .as_str()
            .is_some_and(|c| c.starts_with("python"))),
        "{procs:#?}"
    );

    // bus.log through cantools, against signals.csv.
    let dbc = workspace().join("fixtures/machines/mini_excavator.dbc");
    let o = Command::new(&py)
        .arg("-c")
        .arg(PY_DECODE)
        .arg(&dbc)
        .arg(out.join("bus.log"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let frames: Vec<serde_json::Value> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let cols = columns(&out.join("signals.csv"));
    let t_col = &cols["t_s"];
    let first = frames.first().expect("frames from the machine's side");
    let t0 = num(&first["t"]);
    let mut checked = BTreeMap::<String, usize>::new();
    let mut last_tick = 0usize;
    // The machine's status through its value table: Running (1) all along, Finished (4)
    // last.
    let modes: Vec<f64> = frames
        .iter()
        .filter(|f| f["name"] == "MachineStatus")
        .map(|f| num(&f["values"]["MachineMode"]))
        .collect();
    assert!(modes.len() > 150, "{} MachineStatus frames", modes.len());
    assert_eq!(
        modes.last(),
        Some(&4.0),
        "the last MachineStatus says Finished"
    );
    assert!(
        modes[..modes.len() - 1].iter().all(|&m| m == 1.0),
        "{modes:?}"
    );
    for f in frames.iter().filter(|f| f["name"] != "MachineStatus") {
        // The tick the frame went out in: near its time from the first frame (tick 0),
        // by the values it carries (a late real-time tick shifts the time, not the values).
        let guess = ((num(&f["t"]) - t0) / PERIOD_S).round() as isize;
        // (signal, decoded value, resolution, recorded column, column-to-signal factor)
        let signals: Vec<(&str, f64, f64, &Vec<f64>, f64)> = CARRIES
            .iter()
            .filter_map(|(sig, col, factor)| {
                let v = f["values"].get(*sig)?;
                Some((*sig, num(v), num(&f["scales"][*sig]), &cols[*col], *factor))
            })
            .collect();
        if signals.is_empty() {
            // TargetVelocities: signals.csv has no column for the reference's velocity.
            continue;
        }
        let matches = |k: usize| {
            signals
                .iter()
                .all(|(_, v, step, col, factor)| (v - col[k] * factor).abs() <= step * (1.0 + 1e-9))
        };
        let window = (guess - 3).max(last_tick as isize - 1).max(0) as usize
            ..=((guess + 3).max(0) as usize).min(t_col.len() - 1);
        let tick = window.clone().find(|&k| matches(k)).unwrap_or_else(|| {
            panic!(
                "{} at {:.6} s (tick ~{guess}): no tick in {window:?} of signals.csv carries \
                 its values within one resolution step: {}",
                f["name"],
                num(&f["t"]),
                f["values"]
            )
        });
        last_tick = tick;
        for (sig, ..) in &signals {
            *checked.entry(sig.to_string()).or_default() += 1;
        }
    }
    for (sig, _, _) in CARRIES {
        let n = checked.get(*sig).copied().unwrap_or(0);
        assert!(n > 150, "{sig}: only {n} frames checked");
    }
}

/// A free-running controller that stops sending: 50 ms (the binding's `timeout_ms`)
/// after its last ValveCommands the plant is in its safe state (valves centred, the
/// status says so on the bus), an `rx_timeout` event names the message, and the verdict
/// is `controller_fault` with exit code 3.
#[test]
fn a_controller_that_stops_sending_puts_the_plant_in_its_safe_state_after_the_bindings_timeout() {
    let test = "a_controller_that_stops_sending_puts_the_plant_in_its_safe_state_after_the_bindings_timeout";
    let Some(py) = python(test) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let sc = scenario(tmp.path(), &[]);
    let out = tmp.path().join("run");
    let (d, r) = run(&py, &sc, &out, "--stop-after 1.5");
    assert_eq!(d.code, Some(3), "{}", d.stderr);
    assert_eq!(r["verdict"], "controller_fault", "{r:#}");
    let events = r["faults"].as_array().expect("faults[]");
    let find = |kind: &str| {
        events
            .iter()
            .find(|e| e["kind"] == kind)
            .unwrap_or_else(|| panic!("no {kind} event in {events:#?}"))
    };
    let timeout = find("rx_timeout");
    let detail = timeout["detail"].as_str().unwrap();
    assert!(
        detail.contains("ValveCommands")
            && detail.contains("50 ms")
            && detail.contains("safe state"),
        "{detail}"
    );
    let safe = find("safe_state");
    assert!(
        safe["detail"].as_str().unwrap().contains("ValveCommands"),
        "{safe}"
    );
    // The last command before the stop, on the run's clock: the tick whose row in
    // signals.csv holds it is the last with a non-zero command; the trip comes one
    // timeout later, within a tick (and the controller's own last period).
    let t_trip = num(&timeout["t_s"]);
    let cols = columns(&out.join("signals.csv"));
    let (t, safe_col) = (&cols["t_s"], &cols["safe_state"]);
    let k_trip = t.iter().position(|&x| x >= t_trip - 1e-9).unwrap();
    assert!(
        (0.8..1.8).contains(&t_trip),
        "the controller stopped about 1.5 s after it started: trip at {t_trip}"
    );
    // From the trip on: the safe state, every valve command 0 V.
    for k in k_trip + 1..t.len() {
        assert_eq!(safe_col[k], 1.0, "t = {}", t[k]);
        for c in ["boom", "arm", "bucket"] {
            assert_eq!(cols[&format!("{c}_cmd_v")][k], 0.0, "{c} at t = {}", t[k]);
        }
    }
    // Before it, commands kept coming: the trip is the timeout, not an earlier fault.
    let last_cmd = (0..k_trip)
        .rev()
        .find(|&k| cols["boom_cmd_v"][k] != cols["boom_cmd_v"][k - 1])
        .map(|k| t[k])
        .unwrap();
    let silent = t_trip - last_cmd;
    assert!(
        (0.050 - 0.011..=0.050 + 0.015).contains(&silent),
        "the command last changed at {last_cmd} s, the trip came at {t_trip} s ({silent} s later)"
    );
    let cmd = period(&r, "controller", "ValveCommands");
    assert_eq!(num(&cmd["timeouts"]), 1.0, "{cmd}");
}

/// CRC and counter errors on a user matrix's message are counted per id: the
/// controller corrupts the CRC of every 20th ValveCommands, and a bus fault drops every
/// 31st on the way in. Each corrupted frame is a CRC error of ValveCommands (and the
/// counter jump after it a counter error), each dropped one a counter error with one
/// frame lost; the plant's own messages have none, and the criterion fails the run.
#[test]
fn corrupted_crc_and_counter_on_a_user_message_are_counted_per_id() {
    let test = "corrupted_crc_and_counter_on_a_user_message_are_counted_per_id";
    let Some(py) = python(test) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let sc = scenario(
        tmp.path(),
        &[(
            "[criteria.boom]",
            "[[faults]]\nlayer = \"bus\"\nkind = \"drop\"\ndirection = \"recv\"\n\
             ids = \"0x0CFE3021\"\nevery = 31\n\n[criteria.boom]",
        )],
    );
    let out = tmp.path().join("run");
    let (d, r) = run(&py, &sc, &out, "--corrupt-every 20");
    assert_eq!(d.code, Some(1), "{}", d.stderr);
    assert_eq!(r["verdict"], "fail", "{r:#}");
    let cmd = period(&r, "controller", "ValveCommands");
    let ctl = read(&out.join("controller.stderr"));
    let corrupted: f64 = ctl
        .split(" corrupted on purpose")
        .next()
        .and_then(|s| s.rsplit('(').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count of corrupted frames in controller.stderr:\n{ctl}"));
    let crc = num(&cmd["crc_errors"]);
    let counter = num(&cmd["counter_errors"]);
    let lost = num(&cmd["lost"]);
    let frames = num(&cmd["frames"]);
    // Every corrupted frame is a CRC error, but for one the drops (one in 31) may have
    // taken.
    assert!(corrupted >= 15.0, "{ctl}");
    assert!(
        (corrupted - 1.0..=corrupted).contains(&crc),
        "{corrupted} corrupted: {cmd}"
    );
    assert!(frames > 300.0, "{cmd}");
    assert_eq!(
        crc,
        num(&r["can"]["crc_errors"]),
        "one message carries a CRC"
    );
    assert!(counter > crc, "the drops show as counter errors too: {cmd}");
    assert!(lost >= counter, "{cmd}");
    for name in ["BoomArmPos", "BucketPos", "TargetPositions"] {
        let p = period(&r, "plant", name);
        for k in ["crc_errors", "counter_errors", "lost"] {
            assert_eq!(num(&p[k]), 0.0, "{name} {k}: {p}");
        }
    }
    let failed: Vec<&str> = r["criteria"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["passed"] == false)
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert!(failed.contains(&"can.crc_errors"), "{failed:?}");
    assert!(failed.contains(&"can.alive_gaps"), "{failed:?}");
}
