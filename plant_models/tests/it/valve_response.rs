//! The valve's small-signal frequency response against the paper's identified G1.

use std::f64::consts::PI;

use plant_models::BenchCylinderParams;
use plant_models::hydraulics::Actuator;

/// G1(s) = 22.21 / (s^2 + 30.16 s + 355.3), current (A) -> spool (m), at s = j*w.
fn g1(w: f64) -> (f64, f64) {
    let (re, im) = (355.3 - w * w, 30.16 * w);
    let den = re * re + im * im;
    // 22.21 / (re + j im) = 22.21 (re - j im) / den
    (22.21 * re / den, -22.21 * im / den)
}

/// Drives the real amplifier + spool with a 1 V sine, stepped at about `dt_target`, and
/// returns spool/current as (re, im), extracted by a DFT over whole periods after the
/// start-up transient.
fn measure(f: f64, dt_target: f64) -> (f64, f64) {
    let params = BenchCylinderParams::default().actuator();
    let mut act = Actuator::new(&params);
    let w = 2.0 * PI * f;
    let period = 1.0 / f;
    // a whole number of steps per period, about dt_target each
    let per_period = (period / dt_target).round() as usize;
    let dt = period / per_period as f64;
    let settle_periods = (1.0 / period).ceil() as usize; // >= 1 s: transient e^-15t gone
    let measure_periods = 2;
    let u0 = 1.0;
    let (mut y_re, mut y_im, mut i_re, mut i_im) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..(settle_periods + measure_periods) * per_period {
        // hold the value at the step's midpoint: the staircase then has no net delay
        let t_mid = (k as f64 + 0.5) * dt;
        let target = act.command(u0 * (w * t_mid).sin());
        act.advance_spool(dt, target);
        if k >= settle_periods * per_period {
            let t = (k + 1) as f64 * dt;
            let x = act.spool().position();
            // the continuous-time current this staircase represents
            let i = act.amplifier().params().gain * u0 * (w * t).sin();
            y_re += x * (w * t).cos();
            y_im -= x * (w * t).sin();
            i_re += i * (w * t).cos();
            i_im -= i * (w * t).sin();
        }
    }
    // H = Y / I
    let den = i_re * i_re + i_im * i_im;
    (
        (y_re * i_re + y_im * i_im) / den,
        (y_im * i_re - y_re * i_im) / den,
    )
}

/// Checks 0.1..10 Hz at step size `dt` and returns the worst (dB, deg) errors.
fn sweep(dt: f64) -> (f64, f64) {
    let freqs = [0.1, 0.2, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0];
    let (mut worst_db, mut worst_deg) = (0.0_f64, 0.0_f64);
    println!("step {:.2} ms", dt * 1e3);
    println!("f [Hz]   |H| [dB m/A]  |G1| [dB]   err [dB]   arg H [deg]  arg G1 [deg]  err [deg]");
    for f in freqs {
        let w = 2.0 * PI * f;
        let (hr, hi) = measure(f, dt);
        let (gr, gi) = g1(w);
        let h_db = 20.0 * (hr.hypot(hi)).log10();
        let g_db = 20.0 * (gr.hypot(gi)).log10();
        let h_deg = hi.atan2(hr).to_degrees();
        let g_deg = gi.atan2(gr).to_degrees();
        let mut d_deg = h_deg - g_deg;
        if d_deg > 180.0 {
            d_deg -= 360.0;
        } else if d_deg < -180.0 {
            d_deg += 360.0;
        }
        println!(
            "{f:6.2} {h_db:12.3} {g_db:11.3} {:10.4} {h_deg:12.2} {g_deg:13.2} {d_deg:10.4}",
            h_db - g_db
        );
        worst_db = worst_db.max((h_db - g_db).abs());
        worst_deg = worst_deg.max(d_deg.abs());
    }
    println!("worst error: {worst_db:.4} dB, {worst_deg:.4} deg");
    (worst_db, worst_deg)
}

#[test]
fn valve_frequency_response_matches_g1_within_1db_5deg() {
    // 0.25 ms resolves the continuous response; 2 ms is the runner's control period (the
    // command held over each step, sampled at its midpoint so the hold adds no delay; the
    // half-step delay of a real sample-and-hold belongs to the controller's loop, not the valve)
    for dt in [2.5e-4, 2e-3] {
        let (db, deg) = sweep(dt);
        assert!(db < 1.0, "gain error {db} dB at dt = {dt}");
        assert!(deg < 5.0, "phase error {deg} deg at dt = {dt}");
    }
}
