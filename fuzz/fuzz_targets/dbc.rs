//! DBC files: parse any text; every message of a file that parses decodes any payload of
//! its size, signal by signal and whole, and re-encodes what it decoded.
#![no_main]

use can_matrix::dbc::Dbc;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The text, then after a NUL byte the payload bytes to decode.
    let (text, payload) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let Ok(text) = std::str::from_utf8(text) else {
        return;
    };
    let Ok(dbc) = Dbc::parse(text, "fuzz.dbc") else {
        return;
    };
    for message in dbc.messages() {
        let size = message.size().min(64);
        let bytes: Vec<u8> = (0..size)
            .map(|i| payload.get(i).copied().unwrap_or(0))
            .collect();
        for index in 0..message.signals().len() {
            let _ = message.decode_signal(index, &bytes);
        }
        if let Ok(decoded) = message.decode(&bytes) {
            let values: Vec<(&str, f64)> = decoded
                .signals
                .iter()
                .map(|s| (s.name.as_str(), s.value))
                .collect();
            let _ = message.encode(&values);
        }
        let _ = dbc.message_by_id(message.id());
    }
});
