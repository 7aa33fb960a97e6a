//! candump log lines: any line parses or is refused; a line that parses prints back to a
//! line that parses to the same record.
#![no_main]

use bench_can::log::Record;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    for line in text.lines() {
        if let Ok(record) = Record::parse(line) {
            let printed = record.to_string();
            let again = Record::parse(&printed)
                .unwrap_or_else(|e| panic!("{line:?} printed as {printed:?}, which fails: {e}"));
            assert_eq!(again, record, "{line:?} printed as {printed:?}");
        }
    }
});
