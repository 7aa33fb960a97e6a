//! SMBC against a hand-computed step.

use controllers::model::ModelTerms;
use controllers::smbc::{ChainState, Smbc, SmbcParams};
use controllers::{Controller, Measurement, PlantModel, Reference};

fn simple() -> Smbc {
    Smbc::new(SmbcParams {
        c: 2.0,
        h: 10.0,
        eta: 1.0,
        k1: 3.0,
        k2: 5.0,
        ..SmbcParams::default()
    })
    .unwrap()
}

const X: ChainState = ChainState {
    x1: 0.1,
    x2: 0.2,
    x3: 0.3,
};
const R: Reference = Reference {
    pos: 0.05,
    vel: 0.1,
    acc: 0.2,
    jerk: 0.4,
};

#[test]
fn hand_computed_step() {
    // By hand, c = 2, h = 10, eta = 1, k1 = 3, k2 = 5, g3 = 100 (retract) / 50 (extend), f = -5:
    // e1 = 0.1 - 0.05 = 0.05;  a1 = -3*0.05 + 0.1 = -0.05;  e2 = 0.2 + 0.05 = 0.25
    // a1' = -3*(0.2 - 0.1) + 0.2 = -0.1;  a2 = -5*0.25 - 0.05 - 0.1 = -1.4;  e3 = 0.3 + 1.4 = 1.7
    // s = 2*0.25 + 1.7 = 2.2
    // a1'' = -3*(0.3 - 0.2) + 0.4 = 0.1;  e2' = 0.3 + 0.1 = 0.4;  e1' = 0.1
    // a2' = -5*0.4 - 0.1 + 0.1 = -2.0
    // g3 u_eq = -2*(1.7 - 1.25 - 0.05) - 0.25 + 5 - 2.0 - 10*2.2 = -20.05
    // g3 u_vss = -1 * sgn(2.2) = -1;  numerator < 0 -> retract branch, g3 = 100
    // u_eq = -0.2005, u_vss = -0.01, u = -0.2105 V
    let smbc = simple();
    let terms = ModelTerms {
        g3_extend: 50.0,
        g3_retract: 100.0,
        f: -5.0,
        x3: 0.3,
    };
    let law = smbc.law(&X, terms.f, &R);
    assert!((law.e1 - 0.05).abs() < 1e-15);
    assert!((law.e2 - 0.25).abs() < 1e-15);
    assert!((law.e3 - 1.7).abs() < 1e-14);
    assert!((law.s - 2.2).abs() < 1e-14);
    assert!((law.a1_dot + 0.1).abs() < 1e-15);
    assert!((law.a2_dot + 2.0).abs() < 1e-14);
    let c = smbc.update_chain(&X, &terms, &R);
    let d = c.diagnostics.sliding.unwrap();
    assert!((d.u_eq + 0.2005).abs() < 1e-14, "{}", d.u_eq);
    assert!((d.u_vss + 0.01).abs() < 1e-15);
    assert_eq!(d.g3, 100.0);
    assert!((c.volts + 0.2105).abs() < 1e-14);
    assert!(!c.saturated);
    println!(
        "smbc hand step: u_eq = {}, u_vss = {}, u = {}",
        d.u_eq, d.u_vss, c.volts
    );
}

#[test]
fn boundary_layer_and_saturation() {
    let smbc = Smbc::new(SmbcParams {
        boundary_layer: Some(4.4),
        ..*simple().params()
    })
    .unwrap();
    let terms = ModelTerms {
        g3_extend: 100.0,
        g3_retract: 100.0,
        f: -5.0,
        x3: 0.3,
    };
    // sat(2.2/4.4) = 0.5 -> u_vss = -0.005.
    let c = smbc.update_chain(&X, &terms, &R);
    assert!((c.diagnostics.sliding.unwrap().u_vss + 0.005).abs() < 1e-15);
    // g3 = 1: u = -21.05 V -> clipped at -10 V.
    let small = ModelTerms {
        g3_extend: 1.0,
        g3_retract: 1.0,
        ..terms
    };
    let plain = simple();
    let mut floored = *plain.params();
    floored.g3_floor_fraction = 1e-6;
    let c = Smbc::new(floored).unwrap().update_chain(&X, &small, &R);
    assert_eq!(c.volts, -10.0);
    assert!(c.saturated);
    assert!((c.diagnostics.unsaturated_volts + 21.05).abs() < 1e-12);
}

#[test]
fn derivatives_of_the_virtual_controls_match_finite_differences() {
    // Along a smooth trajectory of the chain, a1' and a2' from the formulas equal the
    // numerical derivatives of a1(t) and a2(t).
    let p = SmbcParams::default();
    let smbc = Smbc::new(p).unwrap();
    let traj = |t: f64| {
        let x = ChainState {
            x1: 0.2 + 0.01 * t.sin(),
            x2: 0.01 * t.cos(),
            x3: -0.01 * t.sin(),
        };
        let r = Reference {
            pos: 0.2 + 0.02 * (2.0 * t).sin(),
            vel: 0.04 * (2.0 * t).cos(),
            acc: -0.08 * (2.0 * t).sin(),
            jerk: -0.16 * (2.0 * t).cos(),
        };
        (x, r)
    };
    let a = |t: f64| {
        let (x, r) = traj(t);
        let l = smbc.law(&x, 0.0, &r);
        let a1 = -p.k1 * l.e1 + r.vel;
        let a2 = x.x3 - l.e3;
        (a1, a2, l.a1_dot, l.a2_dot)
    };
    let (t, h) = (0.7, 1e-5);
    let (a1p, a2p, _, _) = a(t + h);
    let (a1m, a2m, _, _) = a(t - h);
    let (_, _, a1d, a2d) = a(t);
    assert!(((a1p - a1m) / (2.0 * h) - a1d).abs() < 1e-5 * a1d.abs().max(1.0));
    assert!(
        ((a2p - a2m) / (2.0 * h) - a2d).abs() < 1e-5 * a2d.abs().max(1.0),
        "{a2d}"
    );
}

#[test]
fn through_the_trait_with_measured_pressures() {
    let mut smbc = Smbc::new(SmbcParams::default()).unwrap();
    let model = PlantModel::default();
    let m = Measurement {
        position: 0.2,
        velocity: 0.0,
        p_cap: 7.5e6,
        p_rod: 7.5e6,
        load_force: 0.0,
    };
    let c = smbc.update(0.002, &m, &Reference::hold(0.2));
    let d = c.diagnostics.sliding.unwrap();
    assert!((d.x3 - model.x3(7.5e6, 7.5e6)).abs() < 1e-12);
    // x3 = (A1 - A2) 7.5 MPa / 833 kg = 6.34 m/s^2 > 0 and e1 = 0: the law retracts.
    assert!(c.volts < 0.0, "{}", c.volts);
    // Pressures at the supply and NaN: finite or refused, never NaN.
    let stalled = Measurement {
        p_cap: 15e6,
        p_rod: 0.0,
        ..m
    };
    assert!(
        smbc.update(0.002, &stalled, &Reference::hold(0.3))
            .volts
            .is_finite()
    );
    let nan = Measurement {
        p_cap: f64::NAN,
        ..m
    };
    let c = smbc.update(0.002, &nan, &Reference::hold(0.2));
    assert_eq!(c.volts, 0.0);
    assert!(c.diagnostics.fault.is_some());
}
