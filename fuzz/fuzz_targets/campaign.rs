//! Campaign files (beside the shipped ones, so their scenarios resolve): any text loads
//! and expands into its runs (each checked as a scenario) or is refused with an error
//! naming the file, never a panic, a hang or an unbounded allocation (`hil campaign
//! --list`).
#![no_main]

use harness::campaign::{Campaign, Plan};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = hil_fuzz::input_file("campaigns", data);
    match Campaign::load(&path) {
        Ok(campaign) => {
            if let Err(e) = Plan::expand(&campaign) {
                let _ = e.to_string();
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
