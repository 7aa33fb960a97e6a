//! Unmodified SocketCAN programs in a run, through the CAN preload library (docs/preload.md):
//! can-utils' `candump` records what `hil bus send` puts on a virtual bus, and the C
//! controller of `examples/c` (CAN_RAW, its own 10 ms timer) passes the shipped scenario
//! `excavator_mobile_preload.toml` in real time, under both of its timers. A statically
//! linked build of it is refused before the run with exit 2.
//!
//! can-utils or a C compiler missing: the tests say SKIPPED, except under
//! `HIL_REQUIRE_CAN_UTILS=1` (scripts/test, which installs both), where they fail.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc::channel;
use std::time::{Duration, Instant};

use crate::common::{Done, read, report, run, run_args, run_for, serve, workspace};

const T: Duration = Duration::from_secs(180);

/// The library, where cargo builds it for this crate's tests (a dev-dependency).
fn library() -> PathBuf {
    let deps = std::env::current_exe()
        .unwrap()
        .parent()
        .unwrap()
        .to_path_buf();
    let lib = deps.join("libhil_can_preload.so");
    assert!(lib.exists(), "{} is missing", lib.display());
    lib
}

/// A tool on PATH, or `None` after saying why (a failure under HIL_REQUIRE_CAN_UTILS).
fn tool(test: &str, name: &str) -> Option<PathBuf> {
    let found = std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default())
        .map(|d| d.join(name))
        .find(|p| p.is_file());
    if found.is_none() {
        assert!(
            std::env::var_os("HIL_REQUIRE_CAN_UTILS").is_none(),
            "HIL_REQUIRE_CAN_UTILS is set but {name} is not on PATH"
        );
        eprintln!("{test}: SKIPPED: {name} is not on PATH");
    }
    found
}

/// Compiles the example controller into `dir` (`extra`: more compiler flags).
fn build_controller(dir: &Path, name: &str, extra: &[&str]) -> Option<PathBuf> {
    let cc = tool("preload", "cc")?;
    let out = dir.join(name);
    let src = workspace().join("examples/c/mini_excavator_controller.c");
    let status = Command::new(cc)
        .args(["-O2", "-Wall", "-Wextra", "-Werror", "-o"])
        .arg(&out)
        .arg(&src)
        .args(extra)
        .status()
        .unwrap();
    assert!(status.success(), "cc {} failed", src.display());
    Some(out)
}

/// `candump -L vcan0` under the library, mapped to the bus `hil bus serve` serves, logs
/// the frames `hil bus send virtual:...` sends: classical, extended and CAN FD.
#[test]
fn candump_under_the_library_logs_what_hil_bus_send_sends() {
    let Some(candump) = tool("candump_under_the_library", "candump") else {
        return;
    };
    let name = bench_can::virtual_bus::fresh_name("preload-dump");
    let server = serve(&name, &[]);
    let mut dump = Command::new(candump)
        .args(["-L", "vcan0"])
        .env("LD_PRELOAD", library())
        .env("HIL_CAN_MAP", format!("vcan0=virtual:{name}"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, lines) = channel();
    let out = BufReader::new(dump.stdout.take().unwrap());
    std::thread::spawn(move || {
        for l in out.lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let bus = format!("virtual:{name}");
    // Until candump has joined, what is sent reaches nobody: knock until it answers.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        run(&["bus", "send", &bus, "7FF#00"]).assert_code(0);
        if lines.recv_timeout(Duration::from_millis(300)).is_ok() {
            break;
        }
        assert!(Instant::now() < deadline, "candump never logged a frame");
    }
    while lines.recv_timeout(Duration::from_millis(200)).is_ok() {}
    let frames = ["123#DEADBEEF", "1ABCDEF0#0102", "321##1AABBCCDDEEFF0011"];
    for f in frames {
        run(&["bus", "send", &bus, f]).assert_code(0);
    }
    let got: Vec<String> = (0..frames.len())
        .map(|_| lines.recv_timeout(Duration::from_secs(10)).expect("a line"))
        .collect();
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(dump.id() as i32, libc::SIGINT) };
    let _ = dump.wait();
    drop(server);
    for (line, f) in got.iter().zip(frames) {
        let rec = bench_can::log::Record::parse(line).unwrap();
        assert_eq!(rec.interface, "vcan0", "{line}");
        assert_eq!(
            bench_can::log::format_frame(&rec.frame),
            bench_can::log::format_frame(&bench_can::log::parse_frame(f).unwrap()),
            "{line}"
        );
    }
}

/// The shipped scenario with its relative paths made absolute, into `dir`.
fn scenario(dir: &Path) -> PathBuf {
    let shipped = workspace().join("fixtures/scenarios/excavator_mobile_preload.toml");
    let fixtures = workspace().join("fixtures");
    let text = read(&shipped).replace("\"../", &format!("\"{}/", fixtures.display()));
    let path = dir.join("excavator_mobile_preload.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn run_controller(sc: &Path, out: &Path, ctl: &str) -> Done {
    let _one = crate::common::realtime_lock();
    run_for(&run_args(sc, out, Some(ctl), &[]), T)
}

/// The unmodified C controller passes `excavator_mobile_preload.toml` in real time with
/// the library only mapping CAN: with its `clock_nanosleep(TIMER_ABSTIME)` timer and with
/// `timerfd` + `epoll`; its 10 ms command period is in the report.
#[test]
fn the_c_socketcan_controller_passes_the_preload_scenario_in_real_time() {
    let dir = tempfile::tempdir().unwrap();
    let Some(ctl) = build_controller(dir.path(), "mini_excavator_controller", &[]) else {
        return;
    };
    let sc = scenario(dir.path());
    for timer in ["", " --timerfd"] {
        let out = dir.path().join(format!("run{}", timer.trim()));
        let cmd = format!("{} --interface vcan0{timer}", ctl.display());
        let d = run_controller(&sc, &out, &cmd);
        let r = report(&out);
        let stderr = std::fs::read_to_string(out.join("controller.stderr")).unwrap_or_default();
        assert_eq!(
            r["verdict"], "pass",
            "{timer}: {}\n{}\ncontroller: {stderr}",
            d.stdout, d.stderr
        );
        d.assert_code(0);
        assert!(
            stderr.contains(if timer.is_empty() {
                "clock_nanosleep"
            } else {
                "timerfd"
            }) && stderr.contains("finished after"),
            "{stderr}"
        );
        let p = &r["controller_preload"];
        assert_eq!(p["interface"], "vcan0", "{p}");
        assert!(
            p["map"].as_str().unwrap().starts_with("vcan0=virtual:")
                && p["library"]
                    .as_str()
                    .unwrap()
                    .ends_with("libhil_can_preload.so"),
            "{p}"
        );
        let periods = r["can"]["periods"].as_array().unwrap();
        let cmd = periods
            .iter()
            .find(|p| p["name"] == "ValveCommands")
            .expect("ValveCommands in can.periods");
        let mean = cmd["period_mean_us"].as_f64().unwrap();
        assert!((9_000.0..11_000.0).contains(&mean), "{timer}: {cmd}");
    }
}

/// A statically linked build of the same controller cannot be reached by LD_PRELOAD:
/// `hil run` refuses it before starting anything, exit 2, naming the program.
#[test]
fn a_statically_linked_controller_is_refused_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let Some(ctl) = build_controller(dir.path(), "static_controller", &["-static"]) else {
        return;
    };
    let sc = scenario(dir.path());
    let out = dir.path().join("run");
    let d = run_for(
        &run_args(
            &sc,
            &out,
            Some(&format!("{} --interface vcan0", ctl.display())),
            &[],
        ),
        T,
    );
    d.assert_code(2);
    assert!(
        d.stderr.contains("static_controller is statically linked")
            && d.stderr.contains("LD_PRELOAD cannot reach"),
        "{}",
        d.stderr
    );
    assert!(!out.join("report.json").exists(), "nothing may have run");
    // `hil check` says the same, at the scenario's field.
    let text = read(&sc).replace(
        "command = [\"mini_excavator_controller\"",
        &format!("command = [\"{}\"", ctl.display()),
    );
    std::fs::write(&sc, text).unwrap();
    let d = run(&["check", sc.to_str().unwrap()]);
    d.assert_code(2);
    assert!(
        d.stderr.contains("controller.preload: ")
            && d.stderr.contains("static_controller is statically linked"),
        "{}",
        d.stderr
    );
}
