//! `csv` reference trajectories (`[[references]] kind = "csv"`): any file loads or is
//! refused with an error naming its line; one that loads samples, at any time inside its
//! range and beyond, to finite values (a NaN reference would reach the controller on the
//! bus), never a panic.
#![no_main]

use hil_engine::scenario::signal::CsvTrajectory;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = hil_fuzz::scratch_file("fuzz-reference.csv", data);
    let trajectory = match CsvTrajectory::read(&path, "references[0].file") {
        Ok(t) => t,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let (t0, t1) = trajectory.span();
    for k in 0..=64 {
        let t = t0 + (t1 - t0) * (f64::from(k) / 64.0);
        for t in [t, t0 - 1.0, t1 + 1.0] {
            let s = trajectory.sample(t);
            assert!(
                [s.position, s.velocity, s.acceleration, s.jerk]
                    .iter()
                    .all(|v| v.is_finite()),
                "t = {t}: {s:?} over [{t0}, {t1}]"
            );
        }
    }
});
