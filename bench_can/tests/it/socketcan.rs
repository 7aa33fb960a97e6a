//! The SocketCAN backend on whatever kernel runs the tests.
//!
//! On the project's CI machines the kernel has no CAN: opening must then fail with the
//! typed error that says what is missing and what to use instead. Where `vcan0` exists
//! (the microVM test boots such a kernel) the backend must open it.

use bench_can::{OpenError, open};

#[test]
fn opening_socketcan_gives_a_working_bus_or_an_actionable_error() {
    match open("socketcan:vcan0") {
        Ok(bus) => assert_eq!(bus.name(), "socketcan:vcan0"),
        Err(OpenError::NoCanInKernel { .. }) => {
            let msg = open("socketcan:vcan0").err().unwrap().to_string();
            assert!(
                msg.contains("EAFNOSUPPORT") && msg.contains("virtual:NAME"),
                "{msg}"
            );
        }
        Err(OpenError::NoSuchInterface { iface, .. }) => assert_eq!(iface, "vcan0"),
        Err(e) => panic!("unexpected error kind: {e}"),
    }
}

#[test]
fn missing_interface_name_is_refused_before_any_socket() {
    let e = open("socketcan:").err().unwrap();
    assert!(matches!(e, OpenError::BadChannel { .. }), "{e}");
    assert!(e.to_string().contains("missing interface name"), "{e}");
}
