//! PID against hand-computed steps.

use controllers::pid::{AntiWindup, DerivativeOn, Pid, PidParams};
use controllers::{Controller, Measurement, Reference};

fn simple(on: DerivativeOn) -> Pid {
    Pid::new(PidParams {
        kp: 2.0,
        ki: 3.0,
        kd: 0.5,
        derivative_filter: 0.1,
        derivative_on: on,
        anti_windup: AntiWindup::Conditional,
        output_limit: 10.0,
    })
    .unwrap()
}

#[test]
fn hand_computed_steps_derivative_on_error() {
    let mut pid = simple(DerivativeOn::Error);
    let dt = 0.01;
    // Step 1: e = 1 - 0.5 = 0.5. P = 2*0.5 = 1, I = 3*0.01*0.5 = 0.015, D = 0 (no history).
    let t = pid.update_terms(dt, 1.0, 0.5);
    assert!((t.p - 1.0).abs() < 1e-15);
    assert!((t.i - 0.015).abs() < 1e-15);
    assert_eq!(t.d, 0.0);
    assert!((t.volts - 1.015).abs() < 1e-15);
    // Step 2: e = 0.4. P = 0.8, I = 0.015 + 0.012 = 0.027,
    // a = 0.1/0.11, D = 0.5*(1 - a)*(0.4 - 0.5)/0.01 = -0.454545...
    let t = pid.update_terms(dt, 1.0, 0.6);
    let a = 0.1 / 0.11;
    let d: f64 = 0.5 * (1.0 - a) * (0.4 - 0.5) / 0.01;
    assert!((d + 0.454_545_454_545).abs() < 1e-9);
    assert!((t.d - d).abs() < 1e-12);
    assert!((t.volts - (0.8 + 0.027 + d)).abs() < 1e-12);
    // Step 3: e = 0.4 again. D decays by a: D = a*d.
    let t = pid.update_terms(dt, 1.0, 0.6);
    assert!((t.d - a * d).abs() < 1e-12);
    assert!((t.i - 0.039).abs() < 1e-12);
    println!(
        "pid hand steps: 1.015 V, {:.6} V, {:.6} V",
        0.827 + d,
        t.volts
    );
}

#[test]
fn derivative_on_measurement_ignores_reference_steps() {
    let mut pid = simple(DerivativeOn::Measurement);
    pid.update(0.01, 0.0, 0.0);
    // Reference jumps, measurement still: D stays 0, output = P + I.
    let t = pid.update_terms(0.01, 1.0, 0.0);
    assert_eq!(t.d, 0.0);
    assert!((t.volts - (2.0 + 0.03)).abs() < 1e-12);
    // Measurement moves +0.1: D = 0.5*(1-a)*(-0.1)/0.01.
    let t = pid.update_terms(0.01, 1.0, 0.1);
    let a = 0.1 / 0.11;
    assert!((t.d - 0.5 * (1.0 - a) * (-0.1) / 0.01).abs() < 1e-12);
}

#[test]
fn saturation_and_conditional_integration() {
    let mut pid = simple(DerivativeOn::Measurement);
    // e = 10: P = 20 > 10 V; the integration is undone (it would push further).
    let t = pid.update_terms(0.01, 10.0, 0.0);
    assert_eq!(t.volts, 10.0);
    assert!(t.saturated);
    assert_eq!(pid.integral(), 0.0);
    // Error reverses: integration resumes at once.
    let t = pid.update_terms(0.01, -1.0, 0.0);
    assert!((pid.integral() + 3.0 * 0.01).abs() < 1e-15);
    assert!(!t.saturated);
}

#[test]
fn paper_gains_through_the_controller_trait() {
    let mut pid = Pid::new(PidParams::default()).unwrap();
    let m = Measurement {
        position: 0.2,
        ..Measurement::default()
    };
    // e = 1 mm: P = 3 V, I = 50*0.002*0.001 = 1e-4 V.
    let c = Controller::update(&mut pid, 0.002, &m, &Reference::hold(0.201));
    assert!((c.volts - 3.0001).abs() < 1e-9, "{}", c.volts);
    assert!(!c.saturated);
    assert!((c.diagnostics.tracking_error + 0.001).abs() < 1e-12);
    let c = Controller::update(&mut pid, 0.002, &m, &Reference::hold(0.21));
    assert_eq!(c.volts, 10.0);
    assert!(c.saturated);
    pid.reset();
    assert_eq!(pid.integral(), 0.0);
    let bad = Controller::update(&mut pid, f64::NAN, &m, &Reference::hold(0.2));
    assert_eq!(bad.volts, 0.0);
    assert!(bad.diagnostics.fault.is_some());
}
