//! `ID#DATA` frames and candump filters: any text parses or is refused; a frame that
//! parses formats to text that parses to the same frame.
#![no_main]

use bench_can::log::{format_frame, parse_filter, parse_frame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(frame) = parse_frame(text) {
        let printed = format_frame(&frame);
        let again = parse_frame(&printed)
            .unwrap_or_else(|e| panic!("{text:?} formatted as {printed:?}, which fails: {e}"));
        assert_eq!(format_frame(&again), printed, "{text:?}");
    }
    let _ = parse_filter(text);
});
