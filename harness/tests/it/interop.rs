//! Software the project did not write, against the harness: a python-can controller
//! (`examples/python/p_controller.py`, python-can's socketcand interface and cantools)
//! joins a lockstep run through `hil bus socketcand --exec`, and python-can's
//! `can.LogReader` reads a run's `bus.log` back to the same frames.
//!
//! The Python is `$HIL_PYTHON` (scripts/test sets it to `.venv/bin/python`, with the
//! pinned python-can and cantools of scripts/requirements-test.txt). Without it these
//! tests print why and pass vacuously; CI always sets it.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use bench_can::frame;
use bench_can::log::LogReader;

use crate::common::{
    Done, num, p_controller_cmd, report, run_args, run_for, workspace, write_scenario,
};

const T: Duration = Duration::from_secs(180);

/// `$HIL_PYTHON`, or `None` after printing why the test does nothing.
pub(crate) fn python(test: &str) -> Option<PathBuf> {
    match std::env::var_os("HIL_PYTHON").filter(|p| !p.is_empty()) {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            eprintln!(
                "{test}: SKIPPED: HIL_PYTHON is not set (scripts/test sets it to .venv/bin/python \
                 with python-can and cantools)"
            );
            None
        }
    }
}

/// The `--controller` of the shipped python scenario with explicit paths: this test's
/// `hil` and `$HIL_PYTHON` rather than whatever `PATH` holds.
fn python_controller(py: &Path) -> String {
    format!(
        "{} bus socketcand --bus {{bus}} --listen 127.0.0.1:0 --channel vcan0 --exec -- {} {} \
         --host {{host}} --port {{port}} --channel {{channel}}",
        crate::common::hil_path().display(),
        py.display(),
        workspace()
            .join("examples/python/p_controller.py")
            .display()
    )
}

fn run_python_scenario(py: &Path, out: &Path) -> crate::common::Running {
    let scenario = workspace().join("fixtures/scenarios/bucket_step_python.toml");
    let ctrl = python_controller(py);
    crate::common::Running::spawn(&run_args(&scenario, out, Some(&ctrl), &[]))
}

/// The pids `hil bus socketcand` says it started (`... (pid N)`).
/// The controller's stderr in the run directory `out` (empty while it has written none).
fn controller_stderr(out: &Path) -> String {
    std::fs::read_to_string(out.join("controller.stderr")).unwrap_or_default()
}

fn started_pids(stderr: &str) -> Vec<libc::pid_t> {
    stderr
        .lines()
        .filter(|l| l.contains("hil bus socketcand: started"))
        .filter_map(|l| l.rsplit("(pid ").next()?.trim_end_matches(')').parse().ok())
        .collect()
}

fn alive(pid: libc::pid_t) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// The shipped python scenario passes its criteria with the python-can controller, which
/// answered every tick; the controller and the socketcand server both ended with the run.
#[test]
fn python_can_controller_passes_the_bucket_step_over_socketcand() {
    let Some(py) = python("python_can_controller_passes_the_bucket_step_over_socketcand") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let d = run_python_scenario(&py, &out).finish(T);
    let ctl = controller_stderr(&out);
    assert_eq!(
        d.code,
        Some(0),
        "stderr:\n{}\ncontroller.stderr:\n{ctl}",
        d.stderr
    );
    let r = report(&out);
    assert_eq!(r["verdict"], "pass", "{r}");
    // 1000 ticks: 1000 Valve_Cmd, 100 tick heartbeats and the one of start-up.
    assert_eq!(num(&r["can"]["frames_from_controller"]), 1101.0, "{r}");
    assert_eq!(num(&r["can"]["deadline_misses"]), 0.0);
    assert_eq!(num(&r["can"]["alive_gaps"]), 0.0);
    assert!(
        num(&r["cylinders"]["bucket"]["mean_abs_error_mm"]) < 30.0,
        "{r}"
    );
    for want in [
        "client 1 (127.0.0.1:",
        "opened: channel 'vcan0'",
        "raw mode",
        "p_controller.py: run finished after 1000 ticks (0 frames with a bad CRC ignored)",
        "the --exec command exited with status 0",
    ] {
        assert!(
            ctl.contains(want),
            "controller.stderr lacks {want:?}:\n{ctl}"
        );
    }
    let pids = started_pids(&ctl);
    assert_eq!(pids.len(), 1, "{ctl}");
    assert!(
        !alive(pids[0]),
        "the python controller {} outlived the run",
        pids[0]
    );
    let server = r["controller_pid"].as_i64().unwrap() as libc::pid_t;
    assert!(
        !alive(server),
        "hil bus socketcand {server} outlived the run"
    );
}

/// Waits for `hil bus socketcand`'s listening line in the run's controller.stderr:
/// where it listens, and what a client opens (`vcan0 TOKEN`).
fn socketcand_addr(out: &Path) -> (String, String) {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let text = controller_stderr(out);
        if let Some(line) = text.lines().find(|l| l.contains("(socketcand raw mode)")) {
            let addr = line.split(" on ").nth(1).and_then(|s| s.split(' ').next());
            let addr = addr.expect("an address in the listening line").to_string();
            return (addr, crate::socketcand::open_as(line, "vcan0"));
        }
        assert!(
            Instant::now() < deadline,
            "socketcand never listened:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn read_until(s: &mut TcpStream, want: &str) -> String {
    let mut got = Vec::new();
    let mut chunk = [0u8; 1024];
    let deadline = Instant::now() + Duration::from_secs(10);
    while !String::from_utf8_lossy(&got).contains(want) {
        assert!(
            Instant::now() < deadline,
            "no {want:?}; got {:?}",
            String::from_utf8_lossy(&got)
        );
        match s.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => got.extend_from_slice(&chunk[..n]),
            Err(_) => {}
        }
    }
    String::from_utf8_lossy(&got).into_owned()
}

/// While the python controller runs, a second socketcand client sends malformed commands
/// and leaves in the middle of a `send`: the server logs both, answers the bad commands
/// with `< error ... >`, and the run goes on to pass with nothing of it on the bus.
#[test]
fn a_misbehaving_socketcand_client_is_logged_and_the_run_goes_on() {
    let Some(py) = python("a_misbehaving_socketcand_client_is_logged_and_the_run_goes_on") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let run = run_python_scenario(&py, &out);
    let (addr, open) = socketcand_addr(&out);
    {
        let mut rogue = TcpStream::connect(&addr).expect("connects to the run's socketcand");
        rogue
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        read_until(&mut rogue, "< hi >");
        rogue
            .write_all(format!("< open {open} >").as_bytes())
            .unwrap();
        read_until(&mut rogue, "< ok >");
        // BCM mode: nothing is forwarded, so the replies are all there is to read.
        rogue.write_all(b"< frobnicate >< send 7AB 9 >").unwrap();
        let replies = read_until(&mut rogue, "< error syntax");
        assert!(replies.contains("< error unknown command >"), "{replies}");
        rogue.write_all(b"< send 020 8 1 2").unwrap();
    }
    let d = run.finish(T);
    let ctl = controller_stderr(&out);
    assert_eq!(
        d.code,
        Some(0),
        "stderr:\n{}\ncontroller.stderr:\n{ctl}",
        d.stderr
    );
    let r = report(&out);
    assert_eq!(r["verdict"], "pass");
    assert_eq!(num(&r["can"]["bad_frames"]["unknown_id"]), 0.0, "{r}");
    for want in [
        "client 2 (127.0.0.1:",
        "malformed: '< frobnicate >': unknown command",
        "malformed: '< send 7AB 9 >': syntax error in 'send'",
        "disconnected: closed the connection in the middle of an element: '< send 020 8 1 2'",
        "p_controller.py: run finished after 1000 ticks",
    ] {
        assert!(
            ctl.contains(want),
            "controller.stderr lacks {want:?}:\n{ctl}"
        );
    }
}

const PY_READ: &str = r#"
import sys, can
for m in can.LogReader(sys.argv[1]):
    print("%.6f %s %X %d %d %d %s" % (m.timestamp, m.channel, m.arbitration_id,
        m.is_extended_id, m.is_remote_frame, m.is_fd, bytes(m.data).hex().upper()))
"#;

/// A run's `bus.log` (written by the harness's recorder, candump -L format) read by
/// python-can's `can.LogReader`: the same frames as the harness's own reader finds, as
/// many as the report counts, in order, with the same timestamps.
#[test]
fn python_can_reads_a_runs_bus_log_to_the_same_frames() {
    let Some(py) = python("python_can_reads_a_runs_bus_log_to_the_same_frames") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "short",
        "duration = 0.2",
        "",
        "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.1\nat = 0.05\n",
    );
    let out = tmp.path().join("run");
    let ctrl = p_controller_cmd("");
    let d: Done = run_for(&run_args(&sc, &out, Some(&ctrl), &[]), T);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    let log = out.join("bus.log");
    let ours: Vec<String> = LogReader::open(&log)
        .unwrap()
        .map(|r| {
            let r = r.unwrap();
            format!(
                "{:.6} {} {:X} {} {} {} {}",
                r.timestamp.as_secs_f64(),
                r.interface,
                frame::raw_id(&r.frame),
                frame::is_extended(&r.frame) as u8,
                matches!(r.frame, bench_can::CanAnyFrame::Remote(_)) as u8,
                matches!(r.frame, bench_can::CanAnyFrame::Fd(_)) as u8,
                frame::payload(&r.frame)
                    .iter()
                    .map(|b| format!("{b:02X}"))
                    .collect::<String>()
            )
        })
        .collect();
    let o = Command::new(&py)
        .arg("-c")
        .arg(PY_READ)
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let theirs: Vec<String> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    let total = num(&report(&out)["can"]["frames_total"]) as usize;
    assert!(
        total > 500,
        "a 0.2 s run has ~700 frames, the report says {total}"
    );
    assert_eq!(ours.len(), total);
    assert_eq!(
        theirs.len(),
        total,
        "python-can read {} of {total} frames",
        theirs.len()
    );
    for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
        assert_eq!(a, b, "frame {} of bus.log", i + 1);
    }
}

const PY_TOKEN: &str = r#"
import sys, can
host, port, with_token, bare = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
bus = can.Bus(interface="socketcand", host=host, port=port, channel=with_token)
bus.send(can.Message(arbitration_id=0x123, data=[1, 2], is_extended_id=False))
bus.shutdown()
try:
    can.Bus(interface="socketcand", host=host, port=port, channel=bare)
    print("opened without the token")
except can.CanError as e:
    print("refused:", e)
"#;

/// python-can's socketcand client, unmodified, passes `hil bus socketcand`'s access token
/// as part of its channel (`channel="vcan0 TOKEN"`), and without it is refused with an
/// error that says why.
#[test]
fn python_can_opens_the_channel_with_the_token_and_is_refused_without() {
    let Some(py) = python("python_can_opens_the_channel_with_the_token_and_is_refused_without")
    else {
        return;
    };
    let _bus = crate::common::serve("py-token", &[]);
    let mut bus = bench_can::virtual_bus::Client::connect("py-token").unwrap();
    bench_can::CanBus::set_recv_own(&mut bus, false).unwrap();
    let mut server = crate::common::Running::spawn(&[
        "bus",
        "socketcand",
        "--bus",
        "virtual:py-token",
        "--listen",
        "127.0.0.1:0",
        "--channel",
        "vcan0",
    ]);
    let line = server.wait_stderr("(socketcand raw mode)", T);
    let addr = line.split(" on ").nth(1).and_then(|s| s.split(' ').next());
    let (host, port) = addr.unwrap().rsplit_once(':').unwrap();
    let open = crate::socketcand::open_as(&line, "vcan0");
    let o = Command::new(&py)
        .args(["-c", PY_TOKEN, host, port, &open, "vcan0"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.starts_with("refused: ") && stdout.contains("needs its access token"),
        "{stdout}"
    );
    let rx = bench_can::CanBus::recv_timeout(&mut bus, Duration::from_secs(10))
        .unwrap()
        .expect("python-can's frame on the bus");
    assert_eq!(frame::raw_id(&rx.frame), 0x123);
    server.signal(libc::SIGTERM);
    assert_eq!(server.finish(T).code, Some(0));
}
