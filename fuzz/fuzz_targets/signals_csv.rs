//! Recorded signals for `hil identify` (a run's `signals.csv`, or a bench's log): any
//! file reads or is refused with an error naming the file, never a panic; a record that
//! reads has columns of one length and a finite, positive sample period.
#![no_main]

use harness::identify::{Columns, read_signals};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = hil_fuzz::scratch_file("fuzz-signals.csv", data);
    match read_signals(&path, &Columns::harness("bucket")) {
        Ok(r) => {
            let n = r.command_v.len();
            assert_eq!(r.spool.len(), n);
            assert_eq!(r.position_m.len(), n);
            if let Some(v) = &r.velocity_m_s {
                assert_eq!(v.len(), n);
            }
            assert!(r.dt.is_finite() && r.dt > 0.0, "dt = {}", r.dt);
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
