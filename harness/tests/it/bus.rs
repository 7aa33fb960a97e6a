//! `hil bus serve | dump | send` between real processes.

use std::time::Duration;

use bench_can::log::LogReader;
use bench_can::virtual_bus::{fresh_name, socket_path};
use bench_can::{frame, log};

use crate::common::{dump, run, serve};

fn send_ok(bus: &str, frame: &str) {
    let done = run(&["bus", "send", bus, frame]);
    assert_eq!(
        done.code,
        Some(0),
        "hil bus send {bus} {frame}: {}",
        done.stderr
    );
}

/// Checks a dump line: `(SECONDS.MICROSECONDS) IFACE BODY`.
fn assert_line(line: &str, iface: &str, body: &str) {
    let rest = line.strip_prefix('(').unwrap_or_else(|| panic!("{line:?}"));
    let (ts, rest) = rest.split_once(") ").unwrap_or_else(|| panic!("{line:?}"));
    let (secs, micros) = ts.split_once('.').unwrap();
    assert!(secs.parse::<u64>().is_ok() && micros.len() == 6, "{line:?}");
    assert_eq!(rest, format!("{iface} {body}"), "{line:?}");
}

#[test]
fn dump_shows_what_send_puts_on_a_served_bus() {
    let name = fresh_name("e2e");
    let bus = format!("virtual:{name}");
    let mut server = serve(&name, &["--bitrate", "500000"]);
    let dumper = dump(&[&bus, "--count", "5", "--timeout", "20"]);
    let frames = [
        "123#DEADBEEF",
        "18FF1234#01.02",
        "7FF#R4",
        "7F0##1000102030405060708090A0B",
        "000#",
    ];
    for f in frames {
        send_ok(&bus, f);
    }
    let done = dumper.finish(Duration::from_secs(20));
    assert_eq!(done.code, Some(0), "{}", done.stderr);
    let lines: Vec<&str> = done.stdout.lines().collect();
    let bodies = [
        "123#DEADBEEF",
        "18FF1234#0102",
        "7FF#R4",
        "7F0##5000102030405060708090A0B",
        "000#",
    ];
    assert_eq!(lines.len(), bodies.len(), "{}", done.stdout);
    for (line, body) in lines.iter().zip(bodies) {
        assert_line(line, &name, body);
    }
    assert!(
        done.stderr.contains("hil bus dump: 5 frames"),
        "{}",
        done.stderr
    );
    // Our own reader takes the dump back, in order, with increasing times.
    let recs: Vec<log::Record> = LogReader::new(done.stdout.as_bytes(), "dump")
        .collect::<Result<_, _>>()
        .unwrap();
    assert!(recs.windows(2).all(|w| w[0].timestamp < w[1].timestamp));
    assert_eq!(frame::payload(&recs[0].frame), [0xDE, 0xAD, 0xBE, 0xEF]);
    // The server saw the participants come and go.
    server.wait_stderr("joined", Duration::from_secs(5));
    server.wait_stderr("left", Duration::from_secs(5));
    server.signal(libc::SIGTERM);
    let done = server.finish(Duration::from_secs(10));
    assert_eq!(done.code, Some(0), "{}", done.stderr);
    assert!(done.stderr.contains("stopped: 5 frames"), "{}", done.stderr);
}

#[test]
fn dump_filters_and_writes_a_log_file_flushed_on_sigterm() {
    let name = fresh_name("e2e-filter");
    let bus = format!("virtual:{name}");
    let _server = serve(&name, &[]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.log");
    let path_s = path.to_str().unwrap();
    // 0x100..0x10F only, and nothing in the inverted range 0x108..0x10F: 0x100..0x107.
    let dumper = dump(&[&bus, "-f", "100:7F0", "--log", path_s]);
    for f in [
        "100#01",
        "200#02",
        "107#03",
        "12345678#04",
        "108#05",
        "101#06",
    ] {
        send_ok(&bus, f);
    }
    // The frames are in the file before any signal, or at the latest when it comes.
    dumper.signal(libc::SIGTERM);
    let done = dumper.finish(Duration::from_secs(10));
    assert_eq!(done.code, Some(0), "{}", done.stderr);
    assert!(
        done.stdout.is_empty(),
        "with --log nothing goes to stdout: {}",
        done.stdout
    );
    let ids: Vec<u32> = LogReader::open(&path)
        .unwrap()
        .map(|r| frame::raw_id(&r.unwrap().frame))
        .collect();
    assert_eq!(ids, [0x100, 0x107, 0x108, 0x101]);

    let path2 = dir.path().join("inv.log");
    let dumper = dump(&[
        &bus,
        "-f",
        "100~7F8",
        "--log",
        path2.to_str().unwrap(),
        "--count",
        "2",
    ]);
    for f in ["100#01", "108#02", "12345678#03"] {
        send_ok(&bus, f);
    }
    let done = dumper.finish(Duration::from_secs(10));
    assert_eq!(done.code, Some(0), "{}", done.stderr);
    let ids: Vec<u32> = LogReader::open(&path2)
        .unwrap()
        .map(|r| frame::raw_id(&r.unwrap().frame))
        .collect();
    assert_eq!(
        ids,
        [0x108, 0x1234_5678],
        "inverted: everything but 0x100..0x107"
    );
}

#[test]
fn dump_stops_after_an_idle_timeout() {
    let name = fresh_name("e2e-idle");
    let _server = serve(&name, &[]);
    let done =
        dump(&[&format!("virtual:{name}"), "--timeout", "0.3"]).finish(Duration::from_secs(10));
    assert_eq!(done.code, Some(0), "{}", done.stderr);
    assert!(done.stdout.is_empty());
    assert!(done.stderr.contains("0 frames"), "{}", done.stderr);
}

#[test]
fn malformed_frames_exit_2_with_what_is_wrong() {
    // The frame is checked before any bus is opened: no server needed.
    let cases = [
        (
            "123#0102030405060708090A",
            "10 data bytes: classical CAN carries at most 8 (DLC over 8)",
        ),
        (
            "40000000#00",
            "id 0x40000000 is over 29 bits (extended ids go up to 0x1FFFFFFF)",
        ),
        ("123456789#00", "over 29 bits"),
        ("123#ABC", "data \"ABC\": odd number of hex digits"),
        ("123#XY", "'X' is not a hex digit"),
        ("800#00", "does not fit 11 bits"),
        ("123", "no '#' between id and data"),
        ("123##1000102030405060708", "CAN FD payload of 9 bytes"),
    ];
    for (frame, what) in cases {
        let done = run(&["bus", "send", "virtual:unused", frame]);
        assert_eq!(done.code, Some(2), "{frame}: {}", done.stderr);
        assert!(
            done.stderr.contains(&format!("invalid frame \"{frame}\"")),
            "{frame}: {}",
            done.stderr
        );
        assert!(done.stderr.contains(what), "{frame}: {}", done.stderr);
    }
}

#[test]
fn bad_bus_strings_exit_2_and_missing_buses_exit_1() {
    let done = run(&["bus", "send", "vcan0", "123#00"]);
    assert_eq!(done.code, Some(2), "{}", done.stderr);
    assert!(
        done.stderr.contains("valid backends: socketcan, virtual"),
        "{}",
        done.stderr
    );
    let done = run(&["bus", "dump", "pcan:usb0"]);
    assert_eq!(done.code, Some(2), "{}", done.stderr);
    assert!(
        done.stderr.contains("unknown backend 'pcan'"),
        "{}",
        done.stderr
    );
    let name = fresh_name("e2e-nobody");
    let done = run(&["bus", "send", &format!("virtual:{name}"), "123#00"]);
    assert_eq!(done.code, Some(1), "{}", done.stderr);
    assert!(
        done.stderr
            .contains(&format!("no virtual bus named '{name}'")),
        "{}",
        done.stderr
    );
    let done = run(&["bus", "dump", "virtual:x", "-f", "12G:7FF"]);
    assert_eq!(done.code, Some(2), "{}", done.stderr);
    assert!(
        done.stderr.contains("filter \"12G:7FF\""),
        "{}",
        done.stderr
    );
    let done = run(&["bus", "serve", "bad/name"]);
    assert_eq!(done.code, Some(2), "{}", done.stderr);
    assert!(done.stderr.contains("contains '/'"), "{}", done.stderr);
}

#[test]
fn serve_stops_on_sigterm_and_sigint_and_removes_its_socket() {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        let name = fresh_name("e2e-stop");
        let server = serve(&name, &["--virtual-time", "--data-bitrate", "5000000"]);
        let path = socket_path(&name).unwrap();
        assert!(path.exists(), "{} while serving", path.display());
        // A second server for the same name is refused while the first runs.
        let done = run(&["bus", "serve", &name]);
        assert_eq!(done.code, Some(1), "{}", done.stderr);
        assert!(done.stderr.contains("already served"), "{}", done.stderr);
        server.signal(sig);
        let done = server.finish(Duration::from_secs(10));
        assert_eq!(done.code, Some(0), "signal {sig}: {}", done.stderr);
        assert!(done.stderr.contains("virtual time"), "{}", done.stderr);
        assert!(
            done.stderr.contains(&format!("removed {}", path.display())),
            "{}",
            done.stderr
        );
        assert!(!path.exists(), "socket removed after signal {sig}");
    }
}

#[test]
fn a_dump_whose_server_dies_fails_with_exit_1() {
    let name = fresh_name("e2e-gone");
    let server = serve(&name, &[]);
    let dumper = dump(&[&format!("virtual:{name}")]);
    server.signal(libc::SIGKILL);
    let done = dumper.finish(Duration::from_secs(10));
    assert_eq!(done.code, Some(1), "{}", done.stderr);
    assert!(done.stderr.contains("disconnected"), "{}", done.stderr);
}

#[test]
fn help_documents_the_exit_codes_and_usage_errors_exit_2() {
    let done = run(&["--help"]);
    assert_eq!(done.code, Some(0));
    for line in [
        "Exit codes:",
        "0  success",
        "1  runtime failure",
        "2  invalid input",
        "4  internal error",
    ] {
        assert!(done.stdout.contains(line), "{line}: {}", done.stdout);
    }
    let done = run(&["bus", "--help"]);
    assert!(
        done.stdout.contains("serve") && done.stdout.contains("decode"),
        "{}",
        done.stdout
    );
    assert_eq!(run(&["bus", "send", "virtual:x"]).code, Some(2));
    assert_eq!(run(&["bus", "frobnicate"]).code, Some(2));
    assert_eq!(
        run(&["bus", "serve", "x", "--bitrate", "fast"]).code,
        Some(2)
    );
}
