//! `hil run --rerun` and `hil view`: recordings of real runs, checked with the rerun CLI of
//! the same version as the SDK (PyPI `rerun-sdk`, `$HIL_RERUN`; scripts/test installs it in
//! .venv and sets it).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{self, RUN_TIMEOUT, num, read, report, run_args, run_for, workspace};

/// `$HIL_RERUN`, or `None` after printing why the test checks less.
fn rerun_cli(test: &str) -> Option<PathBuf> {
    match std::env::var_os("HIL_RERUN").filter(|p| !p.is_empty()) {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            eprintln!(
                "{test}: SKIPPED the rerun CLI checks: HIL_RERUN is not set (scripts/test sets it \
                 to .venv/bin/rerun, PyPI rerun-sdk of the SDK's version)"
            );
            None
        }
    }
}

/// `rerun ARGS`, which must succeed; its stdout.
fn rerun(cli: &Path, args: &[&str]) -> String {
    let out = Command::new(cli)
        .args(args)
        .output()
        .expect("the rerun CLI runs");
    assert!(
        out.status.success(),
        "rerun {}: {}\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A shipped scenario run for `duration` s into `out`, with `extra` flags; must pass.
fn shipped(scenario: &str, out: &Path, duration: &str, extra: &[&str]) -> serde_json::Value {
    let sc = workspace().join(format!("fixtures/scenarios/{scenario}.toml"));
    let mut args = vec!["--duration", duration];
    args.extend_from_slice(extra);
    let d = run_for(&run_args(&sc, out, None, &args), RUN_TIMEOUT);
    assert_eq!(d.code, Some(0), "{scenario}: {}\n{}", d.stdout, d.stderr);
    report(out)
}

/// The entity paths docs/rerun.md promises for a run of these cylinders.
fn documented_paths(cylinders: &[&str], robot: Option<&str>) -> Vec<String> {
    let mut p: Vec<String> = [
        "/safety/safe_state",
        "/can/latency",
        "/can/deadline_misses",
        "/can/bus_load",
        "/events/verdict",
    ]
    .map(String::from)
    .to_vec();
    for c in cylinders {
        for leaf in [
            "position/reference",
            "position/actual",
            "velocity",
            "error",
            "valve_command",
            "spool",
            "pressure/cap",
            "pressure/rod",
            "load_force",
        ] {
            p.push(format!("/cylinders/{c}/{leaf}"));
        }
    }
    match robot {
        Some(r) => {
            for c in cylinders {
                p.push(format!("/scene/{r}/cylinders/{c}/barrel"));
                p.push(format!("/scene/{r}/cylinders/{c}/rod"));
            }
            for l in ["boom", "arm", "bucket"] {
                p.push(format!("/scene/{r}/links/{l}"));
            }
            p.extend(
                [
                    "tip/actual",
                    "tip/reference",
                    "tip/actual_path",
                    "tip/reference_path",
                    "soil_force",
                ]
                .map(|leaf| format!("/scene/{r}/{leaf}")),
            );
            p.extend(
                [
                    "/scene/ground",
                    "/plant/boom_joint/angle",
                    "/plant/soil/force",
                ]
                .map(String::from),
            );
        }
        None => p.extend(
            ["/scene/bench_cylinder/rod", "/scene/bench_cylinder/barrel"].map(String::from),
        ),
    }
    p
}

/// Checks `rrd` with `rerun rrd verify` and that `rerun rrd print` lists every path;
/// returns what `rerun rrd print` printed, for further checks.
fn verify(cli: &Path, rrd: &Path, paths: &[String]) -> String {
    let rrd = rrd.to_str().unwrap();
    rerun(cli, &["rrd", "verify", rrd]);
    let printed = rerun(cli, &["rrd", "print", rrd]);
    for p in paths {
        assert!(
            printed.contains(&format!(" {p} ")) || printed.contains(&format!(" {p}\n")),
            "{p} missing from `rerun rrd print {rrd}`:\n{}",
            &printed[..printed.len().min(4000)]
        );
    }
    printed
}

#[test]
fn an_excavator_run_recorded_live_verifies_and_has_the_documented_entity_paths() {
    common::ensure_bench_controller();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("dig");
    let r = shipped("excavator_soil", &out, "1.5", &["--rerun"]);
    let rrd = out.join("recording.rrd");
    assert!(
        rrd.is_file(),
        "--rerun without a value saves recording.rrd in the run directory"
    );
    let sink = &r["rerun"][0];
    assert_eq!(sink["sink"], format!("save {}", rrd.display()));
    assert_eq!(sink["complete"], true, "{sink}");
    assert_eq!(num(&sink["batches_dropped"]), 0.0);
    // 750 ticks in batches of 250 (plus the end).
    assert!(num(&sink["batches_sent"]) >= 3.0, "{sink}");
    // timing.csv: a row per tick, latency for every answered tick.
    let timing = read(&out.join("timing.csv"));
    assert_eq!(timing.lines().count(), 751);
    // The plant's other outputs are in signals.csv.
    let header = read(&out.join("signals.csv"));
    let header = header.lines().next().unwrap();
    for col in [
        "boom_joint.angle",
        "arm_joint.angle",
        "bucket_joint.angle",
        "soil.force_x",
    ] {
        assert!(header.split(',').any(|c| c == col), "{col} not in {header}");
    }
    if let Some(cli) = rerun_cli("an_excavator_run_recorded_live_verifies") {
        let printed = verify(
            &cli,
            &rrd,
            &documented_paths(&["boom", "arm", "bucket"], Some("mini_excavator_2t")),
        );
        // The default layout's panels travel with the recording (docs/rerun.md): the time
        // panel with its timeline, play state (following) and size, the two side panels
        // with their state.
        for panel in [
            "/time_panel - data columns: [TimePanelBlueprint:play_state \
             TimePanelBlueprint:state TimePanelBlueprint:timeline]",
            "/selection_panel - data columns: [PanelBlueprint:state]",
            "/blueprint_panel - data columns: [PanelBlueprint:state]",
        ] {
            assert!(
                printed.contains(panel),
                "{panel} missing from the recording"
            );
        }
    }
}

#[test]
fn hil_view_rebuilds_the_same_recording_from_the_run_directory() {
    common::ensure_bench_controller();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("faults");
    let live = out.join("live.rrd");
    let arg = format!("save={}", live.display());
    // A fault scenario: events, a safe-state trip or two, dropped frames.
    let sc = workspace().join("fixtures/scenarios/bucket_faults.toml");
    let d = run_for(&run_args(&sc, &out, None, &["--rerun", &arg]), RUN_TIMEOUT);
    assert!(d.code.is_some(), "{}", d.stderr);
    assert!(live.is_file(), "{}", d.stderr);
    let view = out.join("view.rrd");
    let v = run_for(
        &[
            "view",
            out.to_str().unwrap(),
            "--rerun",
            &format!("save={}", view.display()),
        ],
        RUN_TIMEOUT,
    );
    assert_eq!(v.code, Some(0), "{}\n{}", v.stdout, v.stderr);
    assert!(v.stdout.contains("view.rrd"), "{}", v.stdout);
    if let Some(cli) = rerun_cli("hil_view_rebuilds_the_same_recording") {
        let events = verify(&cli, &view, &documented_paths(&["bucket"], None));
        assert!(
            events.contains("/events/faults"),
            "the fault scenario has events"
        );
        // Same data, whatever the chunking: what the viewer shows is the same.
        rerun(
            &cli,
            &[
                "rrd",
                "compare",
                "--unordered",
                live.to_str().unwrap(),
                view.to_str().unwrap(),
            ],
        );
        // ... and the comparison sees a difference: the same run directory (same name, so
        // the same recording id) with one pressure changed in its last row.
        let altered = tmp.path().join("altered").join("faults");
        std::fs::create_dir_all(&altered).unwrap();
        for f in ["report.json", "timing.csv", "bus.log"] {
            std::fs::copy(out.join(f), altered.join(f)).unwrap();
        }
        let csv = read(&out.join("signals.csv"));
        let mut lines: Vec<String> = csv.lines().map(str::to_owned).collect();
        let last = lines.last_mut().unwrap();
        let mut fields: Vec<String> = last.split(',').map(str::to_owned).collect();
        fields[5] = "1234567".into(); // bucket_p_cap_pa
        *last = fields.join(",");
        std::fs::write(altered.join("signals.csv"), lines.join("\n") + "\n").unwrap();
        let other = altered.join("view.rrd");
        let v = run_for(
            &[
                "view",
                altered.to_str().unwrap(),
                "--rerun",
                &format!("save={}", other.display()),
            ],
            RUN_TIMEOUT,
        );
        assert_eq!(v.code, Some(0), "{}", v.stderr);
        let same = Command::new(&cli)
            .args(["rrd", "compare", "--unordered"])
            .args([&live, &other])
            .output()
            .unwrap();
        assert!(
            !same.status.success(),
            "rrd compare missed a changed pressure"
        );
    }
}

#[test]
fn connect_to_a_viewer_that_is_not_there_neither_fails_nor_stalls_the_run() {
    common::ensure_bench_controller();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("noviewer");
    // A port nothing listens on.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("connect=rerun+http://127.0.0.1:{port}/proxy");
    let started = Instant::now();
    let r = shipped("bucket_step", &out, "2", &["--rerun", &url, "--rerun"]);
    let wall = started.elapsed();
    assert_eq!(r["verdict"], "pass");
    let sinks = r["rerun"].as_array().unwrap();
    assert_eq!(sinks.len(), 2);
    assert!(
        sinks[0]["sink"]
            .as_str()
            .unwrap()
            .starts_with("connect rerun+http://127.0.0.1:")
    );
    assert_eq!(sinks[0]["complete"], false, "{}", sinks[0]);
    assert!(sinks[0]["error"].is_string(), "reported: {}", sinks[0]);
    // The file next to it is whole.
    assert_eq!(sinks[1]["complete"], true, "{}", sinks[1]);
    // Bounded: the end waits at most its flush timeout for the absent viewer.
    assert!(wall < Duration::from_secs(60), "{wall:?}");
}

#[test]
fn an_unwritable_recording_is_refused_before_the_run_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("refused");
    let sc = workspace().join("fixtures/scenarios/bucket_step.toml");
    let bad = tmp.path().join("no/such/dir/x.rrd");
    let d = run_for(
        &run_args(
            &sc,
            &out,
            None,
            &["--rerun", &format!("save={}", bad.display())],
        ),
        RUN_TIMEOUT,
    );
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr.contains(&bad.display().to_string()),
        "{}",
        d.stderr
    );
    assert!(!out.join("report.json").exists(), "nothing ran");
    assert!(
        !out.join("controller.stdout").exists(),
        "no controller was started"
    );
    // A value that is none of the three forms.
    let d = run_for(
        &run_args(&sc, &out, None, &["--rerun", "save=x.txt"]),
        RUN_TIMEOUT,
    );
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(d.stderr.contains("must end in .rrd"), "{}", d.stderr);
    // hil view of something that is not a run directory.
    let d = run_for(
        &["view", tmp.path().join("nothing").to_str().unwrap()],
        RUN_TIMEOUT,
    );
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let d = run_for(&["view", empty.to_str().unwrap()], RUN_TIMEOUT);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(d.stderr.contains("report.json"), "{}", d.stderr);
}
