//! The observer on the ideal chain, closed loop with SMBC + NNDO, and a hand-computed step.

use controllers::Reference;
use controllers::model::ModelTerms;
use controllers::nndo::{NndoSmbc, NndoSmbcParams, ObserverParams};
use controllers::smbc::{ChainState, Smbc, SmbcParams};

use crate::common::{Chain, Sample, rms, run, sine_reference};

fn nndo(observer: ObserverParams) -> NndoSmbc {
    NndoSmbc::new(NndoSmbcParams {
        smbc: SmbcParams::default(),
        observer,
    })
    .unwrap()
}

fn closed_loop(ctrl: &mut NndoSmbc, duration: f64, dist: &dyn Fn(f64) -> f64) -> Vec<Sample> {
    let chain = Chain::default();
    run(
        &chain,
        duration,
        &|t| sine_reference(t, 0.1, 0.325),
        dist,
        &mut |dt, x, terms, r| ctrl.update_chain(dt, x, terms, r),
    )
}

fn report(name: &str, s: &[Sample], bound: f64) {
    let end = s.last().unwrap().t;
    let first = rms(s, 0.0, 1.0, |s| s.d - s.d_hat);
    let last = rms(s, end - 1.0, end + 1.0, |s| s.d - s.d_hat);
    let tau_first = rms(s, 0.0, 1.0, |s| s.tau);
    let tau_last = rms(s, end - 1.0, end + 1.0, |s| s.tau);
    let theta_max = s.iter().map(|s| s.theta_norm).fold(0.0, f64::max);
    println!(
        "{name}: RMS(D - D_hat) first 1 s = {first:.2}, last 1 s = {last:.4} m/s^3 (ratio {:.2e}); \
         RMS(tau) first = {tau_first:.4}, last = {tau_last:.6} m/s^2 (ratio {:.2e}); \
         max |theta| = {theta_max:.1} (bound {bound})",
        last / first,
        tau_last / tau_first
    );
}

#[test]
fn converges_to_a_constant_disturbance() {
    let d = 2000.0; // m/s^3, about 1 V of command at g3 = 1964
    let mut ctrl = nndo(ObserverParams::default());
    let s = closed_loop(&mut ctrl, 4.0, &|_| d);
    let bound = ctrl.observer().params().theta_max;
    report("constant D = 2000", &s, bound);
    let first = rms(&s, 0.0, 1.0, |s| s.d - s.d_hat);
    let last = rms(&s, 3.0, 4.0, |s| s.d - s.d_hat);
    assert!(last < 1e-3 * first, "{last} vs {first}");
    assert!(last < 1.0, "{last}");
    let tau_first = rms(&s, 0.0, 1.0, |s| s.tau);
    let tau_last = rms(&s, 3.0, 4.0, |s| s.tau);
    assert!(tau_last < 1e-3 * tau_first);
    assert!(s.iter().all(|s| s.theta_norm <= bound));
    assert!(s.iter().all(|s| !s.saturated));
}

#[test]
fn converges_to_a_sinusoidal_disturbance() {
    // D = 1000 cos(pi t) m/s^3 (0.5 Hz, starting at its peak while D_hat = 0).
    let (amp, omega) = (1000.0, std::f64::consts::PI);
    let dist = move |t: f64| amp * (omega * t).cos();
    let mut ctrl = nndo(ObserverParams::default());
    let s = closed_loop(&mut ctrl, 6.0, &dist);
    let p = *ctrl.observer().params();
    report("sine D = 1000 cos(pi t)", &s, p.theta_max);
    let first = rms(&s, 0.0, 1.0, |s| s.d - s.d_hat);
    let last = rms(&s, 5.0, 6.0, |s| s.d - s.d_hat);
    let tau_first = rms(&s, 0.0, 1.0, |s| s.tau);
    let tau_last = rms(&s, 5.0, 6.0, |s| s.tau);
    // A type-1 estimator tracks a sinusoid with a steady residual: the linear theory
    // (phi ~ phi(0)) predicts |1 - H(j omega)| with H = wn^2/(s^2 + w s + wn^2).
    let mut phi = vec![0.0; ctrl.observer().network().len()];
    ctrl.observer().network().activations(&[0.0; 3], &mut phi);
    let wn2 = p.adaptation_rate * phi.iter().map(|x| x * x).sum::<f64>();
    let num = (omega.powi(4) + (p.bandwidth * omega).powi(2)).sqrt();
    let den = ((wn2 - omega * omega).powi(2) + (p.bandwidth * omega).powi(2)).sqrt();
    let theory = num / den * amp / 2f64.sqrt();
    let without = amp / 2f64.sqrt(); // RMS(D): no observer
    println!(
        "sine: residual RMS last 1 s = {last:.1}, linear theory {theory:.1} ({:.1} % of RMS(D) = {without:.1})",
        100.0 * last / without
    );
    assert!(last < first && tau_last < tau_first, "shrinks");
    assert!(last < 0.2 * without, "removes > 80 % of the disturbance");
    assert!(
        (last / theory - 1.0).abs() < 0.1,
        "{last} vs theory {theory}"
    );
    assert!(s.iter().all(|s| s.theta_norm <= p.theta_max));
}

#[test]
fn projection_keeps_the_weights_bounded() {
    // A bound too small for the disturbance: the projection must act and hold.
    let bound = 200.0;
    let mut ctrl = nndo(ObserverParams {
        theta_max: bound,
        ..ObserverParams::default()
    });
    let chain = Chain::default();
    let mut projected = 0;
    let s = run(
        &chain,
        2.0,
        &|t| sine_reference(t, 0.1, 0.325),
        &|_| 3000.0,
        &mut |dt, x, terms, r| {
            let c = ctrl.update_chain(dt, x, terms, r);
            projected += usize::from(c.diagnostics.observer.unwrap().projected);
            c
        },
    );
    let max = s.iter().map(|s| s.theta_norm).fold(0.0, f64::max);
    println!(
        "projection: max |theta| = {max} with m_theta = {bound}, projected on {projected} of {} samples",
        s.len()
    );
    assert!(projected > 100);
    assert!(max <= bound * (1.0 + 1e-12));
    assert!(s.iter().all(|s| s.d_hat.is_finite()));
}

#[test]
fn observer_improves_tracking_under_disturbance() {
    let dist = |t: f64| 500.0 + 1000.0 * (std::f64::consts::PI * t).sin();
    let chain = Chain::default();
    let reference = |t| sine_reference(t, 0.1, 0.325);
    let smbc = Smbc::new(SmbcParams::default()).unwrap();
    let without = run(&chain, 6.0, &reference, &dist, &mut |_, x, terms, r| {
        smbc.update_chain(x, terms, r)
    });
    let mut ctrl = nndo(ObserverParams::default());
    let with = closed_loop(&mut ctrl, 6.0, &dist);
    let e_without = rms(&without, 2.0, 6.0, |s| s.e1);
    let e_with = rms(&with, 2.0, 6.0, |s| s.e1);
    let max = |s: &[Sample]| {
        s.iter()
            .filter(|s| s.t >= 2.0)
            .map(|s| s.e1.abs())
            .fold(0.0, f64::max)
    };
    println!(
        "tracking, last 4 s: SMBC RMS e1 = {:.3} um (max {:.3} um), NNDO-SMBC RMS e1 = {:.3} um (max {:.3} um), ratio {:.3}",
        e_without * 1e6,
        max(&without) * 1e6,
        e_with * 1e6,
        max(&with) * 1e6,
        e_with / e_without
    );
    assert!(e_with < 0.5 * e_without);
    // Without disturbance the two agree to within the observer's noise.
    let mut clean = nndo(ObserverParams::default());
    let c = closed_loop(&mut clean, 2.0, &|_| 0.0);
    assert!(rms(&c, 1.0, 2.0, |s| s.e1) < 1e-6);
}

#[test]
fn hand_computed_observer_step() {
    // One neuron at 0, width 1, unit scales, w = 10, lambda = 2; c = 1 etc. don't matter
    // beyond the SMBC part, which is checked against Smbc itself.
    let obs = ObserverParams {
        bandwidth: 10.0,
        adaptation_rate: 2.0,
        theta_max: 1e3,
        input_scale: [1.0; 3],
        centres_per_axis: 1,
        width: 1.0,
    };
    let mut ctrl = nndo(obs);
    let smbc = Smbc::new(SmbcParams::default()).unwrap();
    let terms = |x3| ModelTerms {
        g3_extend: 100.0,
        g3_retract: 100.0,
        f: -1.0,
        x3,
    };
    let dt = 0.01;
    let x0 = ChainState {
        x1: 0.2,
        x2: 0.0,
        x3: 0.0,
    };
    let r = Reference::hold(0.2005);
    // Step 1: initialisation, theta = 0 -> D_hat = 0, the command equals SMBC's.
    let c0 = ctrl.update_chain(dt, &x0, &terms(0.0), &r);
    let s0 = smbc.update_chain(&x0, &terms(0.0), &r);
    assert_eq!(c0.volts, s0.volts);
    let u0 = c0.volts;
    // q0 = f + g3 u0 + 0.
    let q0 = -1.0 + 100.0 * u0;
    // Step 2 at x3 = 0.5: tau = (1 - a)/w * ((0.5 - 0)/dt - q0), a = exp(-w dt).
    let x1 = ChainState {
        x1: 0.2,
        x2: 0.0,
        x3: 0.5,
    };
    let a = (-10.0f64 * dt).exp();
    let tau = (1.0 - a) / 10.0 * (0.5 / dt - q0);
    // phi = exp(-|[e, e', e'']|^2 / 2) with e = -0.0005, e' = 0, e'' = 0.5.
    let phi = (-(0.0005f64.powi(2) + 0.25) / 2.0).exp();
    let theta = 2.0 * dt * tau * phi;
    let d_hat = theta * phi;
    let c1 = ctrl.update_chain(dt, &x1, &terms(0.5), &r);
    let o = c1.diagnostics.observer.unwrap();
    assert!((o.tau - tau).abs() < 1e-12, "{} vs {tau}", o.tau);
    assert!((o.d_hat - d_hat).abs() < 1e-12);
    let s1 = smbc.update_chain(&x1, &terms(0.5), &r);
    assert!(
        (c1.diagnostics.unsaturated_volts - (s1.diagnostics.unsaturated_volts - d_hat / 100.0))
            .abs()
            < 1e-12
    );
    println!("observer hand step: u0 = {u0}, tau = {tau}, D_hat = {d_hat}");
}

#[test]
fn refused_update_keeps_weights_and_commands_zero() {
    use controllers::{Controller, Measurement};
    let mut ctrl = nndo(ObserverParams::default());
    let m = Measurement {
        position: 0.2,
        velocity: 0.0,
        p_cap: 7e6,
        p_rod: 8e6,
        load_force: 0.0,
    };
    for _ in 0..50 {
        Controller::update(&mut ctrl, 0.002, &m, &Reference::hold(0.2));
    }
    let theta: Vec<f64> = ctrl.observer().theta().to_vec();
    assert!(theta.iter().any(|t| *t != 0.0));
    let bad = Measurement {
        velocity: f64::INFINITY,
        ..m
    };
    let c = Controller::update(&mut ctrl, 0.002, &bad, &Reference::hold(0.2));
    assert_eq!(c.volts, 0.0);
    assert!(c.diagnostics.fault.is_some());
    assert_eq!(ctrl.observer().theta(), &theta[..]);
    let c = Controller::update(&mut ctrl, 0.002, &m, &Reference::hold(0.2));
    assert_eq!(c.diagnostics.observer.unwrap().tau, 0.0);
    ctrl.reset();
    assert!(ctrl.observer().theta().iter().all(|t| *t == 0.0));
}
