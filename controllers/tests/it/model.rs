//! The model terms against hand computation.

use controllers::PlantModel;
use controllers::model::FlowBranch;

#[test]
fn g3_and_f_by_hand() {
    // Simple numbers: A1 = 2, A2 = 1 (via diameters), V01 = 1, V02 = 3 at x = 0, beta = 4,
    // m = 2, kq*k_i = 0.5 (kq = 1, k_i = 0.5), Ps = 9, Pr = 0, Ct = 0.25.
    let pi = std::f64::consts::PI;
    let d = (8.0 / pi).sqrt(); // A1 = pi d^2/4 = 2
    let rod = (4.0 / pi).sqrt(); // A2 = pi (d^2 - rod^2)/4 = 2 - 1 = 1
    let m = PlantModel {
        piston_diameter: d,
        rod_diameter: rod,
        stroke: 2.0,
        dead_volume_cap: 1.0,
        dead_volume_rod: 1.0, // V02 = 1 + A2*stroke = 3
        bulk_modulus: 4.0,
        moving_mass: 2.0,
        viscous_friction: 0.0,
        weight: 0.0,
        leakage: 0.25,
        kq: 1.0,
        k_i: 0.5,
        supply_pressure: 9.0,
        return_pressure: 0.0,
    };
    m.validate().unwrap();
    assert!((m.a1() - 2.0).abs() < 1e-12 && (m.a2() - 1.0).abs() < 1e-12);
    // x = 1: V1 = 1 + 2 = 3, V2 = 3 - 1 = 2. P1 = 5, P2 = 4.
    let (x, p1, p2) = (1.0, 5.0, 4.0);
    // Extend: R1 = sqrt(9 - 5) = 2, R2 = sqrt(4) = 2.
    // g3 = (2*2/3 + 1*2/2) * 0.5 * 4/2 = (4/3 + 1) = 7/3
    let g_ext = m.g3(x, p1, p2, FlowBranch::Extend);
    assert!((g_ext - 7.0 / 3.0).abs() < 1e-12, "{g_ext}");
    // Retract: R1 = sqrt(5), R2 = sqrt(9 - 4) = sqrt(5): g3 = (2 sqrt5/3 + sqrt5/2) * 1.
    let g_ret = m.g3(x, p1, p2, FlowBranch::Retract);
    let s5 = 5f64.sqrt();
    assert!((g_ret - (2.0 * s5 / 3.0 + s5 / 2.0)).abs() < 1e-12);
    // f with x2 = 0.5: fc = -(4/3 + 1/2) * 4 * 0.5 / 2 = -11/6,
    // fu = (2/3 + 1/2) * (5 - 4) * 4/2 = 7/3, f = -11/6 - 0.25 * 7/3 = -29/12.
    let f = m.f(x, 0.5, p1, p2);
    assert!((f + 29.0 / 12.0).abs() < 1e-12, "{f}");
    // x3 = (2*5 - 1*4)/2 = 3.
    assert!((m.x3(p1, p2) - 3.0).abs() < 1e-12);
    println!("model by hand: g3_ext = {g_ext}, g3_ret = {g_ret}, f = {f}");
}

#[test]
fn paper_defaults() {
    let m = PlantModel::default();
    let (wh, zeta_b) = m.hydraulic_mode(0.2);
    println!(
        "default model: A1 = {:.4e} m^2, A2 = {:.4e} m^2, V01 = {:.3e}, V02 = {:.3e} m^3, \
         kq = {:.5e}, k_i = {:.5e} m/V, g3_nominal = {:.1}, wh = {:.1} rad/s ({:.2} Hz), \
         zeta from B = {:.3}",
        m.a1(),
        m.a2(),
        m.v01(),
        m.v02(),
        m.kq,
        m.k_i,
        m.g3_nominal(),
        wh,
        wh / (2.0 * std::f64::consts::PI),
        zeta_b
    );
    assert!((wh / (2.0 * std::f64::consts::PI) - 33.5).abs() < 0.1);
    // Full command at no load moves the rod at about 85 L/min / A1 / sqrt(2) ~ 0.32..0.45 m/s:
    // the chain's velocity gain g3/wh^2 times 10 V.
    let v = 10.0 * m.g3_nominal() / (wh * wh);
    assert!(v > 0.3 && v < 0.5, "{v}");
}
