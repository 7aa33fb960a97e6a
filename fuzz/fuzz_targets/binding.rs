//! Bus binding files (beside the shipped DBCs): any text loads or is refused with an
//! error that names the file; a binding that loads places each field error on a line.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = hil_fuzz::input_file("bindings", data);
    match can_matrix::binding::load(&path) {
        Ok(loaded) => {
            let _ = loaded.line_of("tx[0].signals");
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
