//! Virtual-bus records from the broker or a client: any bytes decode or are refused; a
//! record that decodes encodes to one that decodes to the same message (an `Error`'s text
//! is read leniently, so for it: to the same bytes once more).
#![no_main]

use bench_can::virtual_bus::message::{Message, decode, decode_batch, encode};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(message) = decode(data) {
        let mut out = Vec::new();
        encode(&message, &mut out);
        let again = decode(&out).unwrap_or_else(|e| panic!("{message:?} re-encoded fails: {e}"));
        if let Message::Error(_) = message {
            let mut twice = Vec::new();
            encode(&again, &mut twice);
            assert_eq!(twice, out);
        } else {
            assert_eq!(again, message);
        }
    }
    let mut frames = 0usize;
    if let Ok(n) = decode_batch(data, |_| frames += 1) {
        assert_eq!(n, frames);
    }
});
