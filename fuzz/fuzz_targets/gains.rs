//! Gains files: any text parses or is refused with an error; gains that parse build a
//! controller and write back to a file that parses to the same gains.
#![no_main]

use controllers::gains::Gains;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(gains) = Gains::from_toml_str(text, "fuzz.toml") else {
        return;
    };
    let _ = gains.build();
    let written = gains.to_toml_string();
    let again = Gains::from_toml_str(&written, "written.toml")
        .unwrap_or_else(|e| panic!("{gains:?} written as {written:?} fails: {e}"));
    assert_eq!(again, gains, "written as {written:?}");
});
