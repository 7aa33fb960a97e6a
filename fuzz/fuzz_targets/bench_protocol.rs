//! The bench protocol's receive path: any frame (kernel layout, classical or FD) is
//! decoded or refused with an error, never a panic.
#![no_main]

use bench_can::frame::{CAN_MTU, CANFD_MTU, from_raw_bytes};
use can_matrix::protocol::Protocol;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut raw = [0u8; CANFD_MTU];
    let n = data.len().min(CANFD_MTU);
    raw[..n].copy_from_slice(&data[..n]);
    let size = if data.len() > CAN_MTU {
        CANFD_MTU
    } else {
        CAN_MTU
    };
    if let Ok(frame) = from_raw_bytes(&raw[..size]) {
        let _ = Protocol::bench().decode(&frame);
    }
});
