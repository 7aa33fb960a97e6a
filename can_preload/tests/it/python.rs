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

/// A CAN socket survives `dup`, `fork` and `exec` as the kernel's does: a duplicate sends
/// on it, a forked child sends on it, and a new program `exec`ed with it inherited (whose
/// library starts with an empty table) adopts it — Python's `socket.socket(fileno=...)`
/// asks `SO_DOMAIN`/`SO_TYPE`/`SO_PROTOCOL`, gets `AF_CAN`/`SOCK_RAW`/`CAN_RAW`, sends,
/// and receives the bus's answer.
#[test]
fn a_can_socket_survives_dup_fork_and_exec() {
    let Some(py) = python("a_can_socket_survives_dup_fork_and_exec") else {
        return;
    };
    const PARENT: &str = r#"
import os, socket, struct, sys
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.bind(("vcan0",))
frame = lambda i, b: struct.pack("=IB3x8s", i, 1, bytes([b]) + bytes(7))
d = socket.socket(fileno=os.dup(s.fileno()))
d.send(frame(0x101, 1))
pid = os.fork()
if pid == 0:
    s.send(frame(0x102, 2))
    os._exit(0)
os.waitpid(pid, 0)
os.set_inheritable(s.fileno(), True)
child = "import socket, struct, sys\n" \
    "c = socket.socket(fileno=int(sys.argv[1]))\n" \
    "print('family', c.family == socket.AF_CAN, c.type == socket.SOCK_RAW, c.proto == socket.CAN_RAW, flush=True)\n" \
    "c.send(struct.pack('=IB3x8s', 0x103, 1, bytes([3]) + bytes(7)))\n" \
    "c.settimeout(10)\n" \
    "i, n, data = struct.unpack('=IB3x8s', c.recv(16))\n" \
    "print('child got', hex(i), data[:n].hex(), flush=True)\n"
os.execv(sys.executable, [sys.executable, "-c", child, str(s.fileno())])
"#;
    let mut bus = Bus::new();
    let child = bus.command(&py).args(["-c", PARENT]).spawn().unwrap();
    let got = bus.receive(3, Duration::from_secs(30));
    let texts: Vec<String> = got.iter().map(frame_text).collect();
    assert_eq!(texts, ["101#01", "102#02", "103#03"], "dup, fork, exec");
    bus.send("456#AB");
    bus.serve(Duration::from_millis(200));
    let (status, out, err) = finish(child, Duration::from_secs(30));
    assert!(status.success(), "{status}: {out}\n{err}");
    assert!(out.contains("family True True True"), "{out}\n{err}");
    assert!(out.contains("child got 0x456 ab"), "{out}\n{err}");
}
