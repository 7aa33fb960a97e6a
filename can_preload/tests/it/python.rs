//! python-can's `socketcan` interface in an unmodified `python3` under the library.

use std::path::PathBuf;
use std::time::Duration;

use bench_can::log::parse_frame;

use super::{Bus, finish, frame_text};

/// `$HIL_PYTHON`, or `None` after saying why the test does nothing.
fn python(test: &str) -> Option<PathBuf> {
    match std::env::var_os("HIL_PYTHON").filter(|p| !p.is_empty()) {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            eprintln!(
                "{test}: SKIPPED: HIL_PYTHON is not set (scripts/test sets it to .venv/bin/python \
                 with python-can)"
            );
            None
        }
    }
}

/// Sends a classical and an FD frame, then waits for the bus's answer and prints it with
/// its timestamp and channel.
const SCRIPT: &str = r#"
import can
bus = can.Bus(interface="socketcan", channel="vcan0", fd=True,
              can_filters=[{"can_id": 0x456, "can_mask": 0x7FF, "extended": False}])
bus.send(can.Message(arbitration_id=0x123, data=[1, 2, 3], is_extended_id=False))
bus.send(can.Message(arbitration_id=0x1ABCDE, data=bytes(range(12)), is_extended_id=True,
                     is_fd=True, bitrate_switch=True))
m = bus.recv(10.0)
print("got", m.channel, hex(m.arbitration_id), m.data.hex(), "%.6f" % m.timestamp)
bus.shutdown()
"#;

/// python-can opens `vcan0` with `interface="socketcan"`, sends a classical and a CAN FD
/// frame that reach the bus, sets a filter the broker applies (the frame it filters out
/// never reaches the script), and receives the bus's answer with its channel and bus
/// timestamp.
#[test]
fn python_can_socketcan_sends_and_receives_under_the_library() {
    let Some(py) = python("python_can_socketcan_sends_and_receives_under_the_library") else {
        return;
    };
    let mut bus = Bus::new();
    bus.host.set_virtual_time(2_000_000_000);
    let child = bus.command(&py).args(["-c", SCRIPT]).spawn().unwrap();
    let got = bus.receive(2, Duration::from_secs(30));
    let sent: Vec<String> = got.iter().map(frame_text).collect();
    let want: Vec<String> = ["123#010203", "001ABCDE##1000102030405060708090A0B"]
        .iter()
        .map(|f| frame_text(&parse_frame(f).unwrap()))
        .collect();
    assert_eq!(sent, want, "what python-can sent");
    // Filtered out by the script's filter, then the answer it waits for.
    bus.send("455#FF");
    bus.send("456#CAFE");
    bus.serve(Duration::from_millis(200));
    let (status, out, err) = finish(child, Duration::from_secs(30));
    assert!(status.success(), "python: {status}\n{out}\n{err}");
    let line = out
        .lines()
        .find(|l| l.starts_with("got"))
        .unwrap_or_default();
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(
        f.get(1..4),
        Some(&["vcan0", "0x456", "cafe"][..]),
        "{out}\n{err}"
    );
    let t: f64 = f[4].parse().unwrap();
    assert!(
        (2.0..2.01).contains(&t),
        "timestamp {t}: not the bus's virtual time"
    );
}
