//! Scenario files (beside the shipped ones, so their plant, binding and reference files
//! resolve): any text goes through both stages of `hil check` — a prepared run or an
//! error naming the file — never a panic, a hang or an unbounded allocation.
#![no_main]

use hil_engine::scenario::Scenario;
use libfuzzer_sys::fuzz_target;
use plant_models::Registry;

fuzz_target!(|data: &[u8]| {
    let path = hil_fuzz::input_file("scenarios", data);
    match Scenario::load(&path) {
        Ok(scenario) => {
            let probe = path.with_file_name("fuzz-probe");
            if let Err(e) = scenario.prepare(&Registry::with_builtins(), &probe, false) {
                let _ = e.to_string();
            }
            let _ = std::fs::remove_dir_all(&probe);
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
