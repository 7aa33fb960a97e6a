//! Bad input under the library: each a clear message on stderr and the kernel's errno.

use std::time::Duration;

use super::{Bus, finish, library, tool};

/// An interface the map does not name is ENODEV, as the kernel says of a missing
/// device: `cansend` (if_nametoindex) and `candump` (SIOCGIFINDEX on its CAN socket).
#[test]
fn an_unmapped_interface_is_no_such_device() {
    let (Some(cansend), Some(candump)) = (
        tool("an_unmapped_interface", "cansend"),
        tool("an_unmapped_interface", "candump"),
    ) else {
        return;
    };
    let bus = Bus::new();
    let (status, _, err) = finish(
        bus.command(&cansend)
            .args(["can9", "123#00"])
            .spawn()
            .unwrap(),
        Duration::from_secs(10),
    );
    assert!(
        !status.success() && err.contains("No such device"),
        "{status}: {err}"
    );
    let (status, _, err) = finish(
        bus.command(&candump).args(["can9"]).spawn().unwrap(),
        Duration::from_secs(10),
    );
    assert!(
        !status.success() && err.contains("No such device"),
        "{status}: {err}"
    );
}

/// A mapped bus nobody serves: bind fails with ENETDOWN and the library says which bus
/// and how to serve it.
#[test]
fn a_bus_nobody_serves_is_network_down_with_the_reason() {
    let Some(cansend) = tool("a_bus_nobody_serves", "cansend") else {
        return;
    };
    let name = bench_can::virtual_bus::fresh_name("preload-nobody");
    let out = std::process::Command::new(&cansend)
        .args(["vcan0", "123#00"])
        .env("LD_PRELOAD", library())
        .env("HIL_CAN_MAP", format!("vcan0=virtual:{name}"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&format!("no broker serves bus '{name}'"))
            && err.contains(&format!("hil bus serve {name}"))
            && err.contains("Network is down"),
        "{err}"
    );
}

/// A map that does not parse: CAN sockets fail (EINVAL) with the entry named.
#[test]
fn a_bad_map_names_its_entry() {
    let Some(cansend) = tool("a_bad_map", "cansend") else {
        return;
    };
    let out = std::process::Command::new(&cansend)
        .args(["vcan0", "123#00"])
        .env("LD_PRELOAD", library())
        .env("HIL_CAN_MAP", "vcan0=virtual:a,vcan1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("HIL_CAN_MAP: entry 2 'vcan1': no '='") && err.contains("Invalid argument"),
        "{err}"
    );
}

/// Sockets the library does not provide (BCM, ISO-TP, J1939) fail as the kernel fails a
/// protocol it lacks, EPROTONOSUPPORT, with a line naming the feature; other families and
/// plain files are the kernel's, untouched.
#[test]
fn unsupported_can_protocols_are_refused_by_name_and_other_sockets_pass_through() {
    let Some(py) = std::env::var_os("HIL_PYTHON") else {
        eprintln!("unsupported_can_protocols: SKIPPED: HIL_PYTHON is not set");
        return;
    };
    let bus = Bus::new();
    let script = r#"
import socket, errno, os
for name, ty, proto in [("bcm", socket.SOCK_DGRAM, socket.CAN_BCM),
                        ("isotp", socket.SOCK_DGRAM, socket.CAN_ISOTP),
                        ("j1939", socket.SOCK_DGRAM, socket.CAN_J1939)]:
    try:
        socket.socket(socket.AF_CAN, ty, proto)
        print(name, "opened")
    except OSError as e:
        print(name, errno.errorcode[e.errno])
a, b = socket.socketpair()
a.send(b"ping"); print("unix", b.recv(4).decode())
r, w = os.pipe(); os.write(w, b"pipe"); print("pipe", os.read(r, 4).decode())
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
print("raw type", s.getsockopt(socket.SOL_SOCKET, socket.SO_TYPE) == socket.SOCK_RAW,
      s.getsockopt(socket.SOL_SOCKET, socket.SO_PROTOCOL) == socket.CAN_RAW)
"#;
    let (status, out, err) = finish(
        bus.command(py).args(["-c", script]).spawn().unwrap(),
        Duration::from_secs(30),
    );
    assert!(status.success(), "{status}: {out}\n{err}");
    for want in [
        "bcm EPROTONOSUPPORT",
        "isotp EPROTONOSUPPORT",
        "j1939 EPROTONOSUPPORT",
        "unix ping",
        "pipe pipe",
        "raw type True True",
    ] {
        assert!(out.contains(want), "{want}: {out}\n{err}");
    }
    for feature in ["CAN_BCM", "CAN_ISOTP", "CAN_J1939"] {
        assert!(
            err.contains(feature) && err.contains("not supported"),
            "{feature}: {err}"
        );
    }
}
