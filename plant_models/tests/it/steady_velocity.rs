//! Full-open steady velocity equals flow over area, extending and retracting, no load.

use plant_models::Plant;
use plant_models::bench_cylinder::out;

use crate::common::{DT, bench};

/// Hand computation of the full-open steady state with no load, from the sharp-edged
/// orifice law Q = kq*sqrt(dp) on both metering edges (P->A and B->T extending, P->B and
/// A->T retracting), the flows Q_A = A1*|v|, Q_B = A2*|v|, and the steady force balance
/// A1*p1 - A2*p2 = F_friction(v) (Coulomb + viscous; the Stribeck term is e^-(v/vs)^2 ~ 0).
/// Returns (velocity, inflow, inflow area, p1, p2).
fn hand_steady_state(extending: bool) -> (f64, f64, f64, f64, f64) {
    let p = plant_models::BenchCylinderParams::default();
    let ps = p.supply.pressure;
    let kq = p.valve.rated_flow / p.valve.rated_pressure_drop.sqrt();
    let a1 = std::f64::consts::PI / 4.0 * p.cylinder.piston_diameter.powi(2);
    let a2 = a1 - std::f64::consts::PI / 4.0 * p.cylinder.rod_diameter.powi(2);
    let (fc, b) = (p.friction.coulomb, p.friction.viscous);
    // pressures implied by the speed |v| through the two edges
    let pressures = |s: f64| {
        if extending {
            (ps - (a1 * s / kq).powi(2), (a2 * s / kq).powi(2))
        } else {
            ((a1 * s / kq).powi(2), ps - (a2 * s / kq).powi(2))
        }
    };
    // force residual, positive while the speed is below the steady one
    let residual = |s: f64| {
        let (p1, p2) = pressures(s);
        let drive = if extending {
            a1 * p1 - a2 * p2
        } else {
            a2 * p2 - a1 * p1
        };
        drive - (fc + b * s)
    };
    let (mut lo, mut hi) = (0.0, 3.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if residual(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let s = 0.5 * (lo + hi);
    let (p1, p2) = pressures(s);
    let (area, flow) = if extending {
        (a1, a1 * s)
    } else {
        (a2, a2 * s)
    };
    (if extending { s } else { -s }, flow, area, p1, p2)
}

fn simulated(extending: bool) -> (f64, f64, [f64; 2]) {
    let (start, u) = if extending {
        (0.01, 10.0)
    } else {
        (0.39, -10.0)
    };
    let mut plant = bench(&[&format!("initial.position = {start}"), "load.weight = 0.0"]);
    let (a, b) = if extending {
        (0.20, 0.33)
    } else {
        (0.20, 0.07)
    };
    let (mut ta, mut tb) = (None, None);
    let mut k = 0;
    while tb.is_none() {
        plant.step(DT, &[u, 0.0]).unwrap();
        k += 1;
        let x = plant.outputs()[out::POSITION];
        let passed = |edge: f64| if extending { x >= edge } else { x <= edge };
        if ta.is_none() && passed(a) {
            ta = Some((k as f64 * DT, x));
        }
        if tb.is_none() && passed(b) {
            tb = Some((k as f64 * DT, x));
        }
        assert!(k < 5000);
    }
    let ((t0, x0), (t1, x1)) = (ta.unwrap(), tb.unwrap());
    let s = plant.state();
    let ev = plant.actuator().hydraulics(
        s.position,
        s.velocity,
        s.chamber_volumes,
        s.spool,
        &plant.supply(),
    );
    let inflow = if extending {
        ev.valve_flow[0]
    } else {
        ev.valve_flow[1]
    };
    ((x1 - x0) / (t1 - t0), inflow, s.pressures)
}

fn check(extending: bool) {
    let (v_hand, q_hand, area, p1h, p2h) = hand_steady_state(extending);
    let (v_sim, q_sim, p) = simulated(extending);
    let dir = if extending { "extending" } else { "retracting" };
    println!(
        "{dir}, 10 V, no load: hand Q = {:.2} L/min, Q/A = {v_hand:.4} m/s (p1 {:.2} MPa, p2 {:.2} MPa); \
         simulated v = {v_sim:.4} m/s, valve flow {:.2} L/min (p1 {:.2} MPa, p2 {:.2} MPa); error {:+.2} %",
        q_hand * 60_000.0,
        p1h / 1e6,
        p2h / 1e6,
        q_sim.abs() * 60_000.0,
        p[0] / 1e6,
        p[1] / 1e6,
        100.0 * (v_sim / v_hand - 1.0)
    );
    assert!(
        (v_sim / v_hand - 1.0).abs() < 0.05,
        "{dir}: {v_sim} vs {v_hand}"
    );
    // and the simulated velocity is the simulated valve flow over the area
    assert!((v_sim.abs() / (q_sim.abs() / area) - 1.0).abs() < 0.05);
}

#[test]
fn full_open_extending_velocity_is_flow_over_area() {
    check(true);
}

#[test]
fn full_open_retracting_velocity_is_flow_over_area() {
    check(false);
}
