//! Linearised hydraulic modes of `bench_cylinder` along the stroke and for a few valve
//! openings: the design calculation behind the default mass and viscous friction.
//!
//! ```text
//! cargo run -p plant_models --example bench_modes
//! ```
//!
//! For each command the plant is run (really simulated, default parameters) until the rod
//! passes the given position, then the Jacobian of `(x, v, e1, e2)` is taken and its
//! complex eigenvalue pair printed as natural frequency and damping ratio. The paper's
//! corrected G2 has wn = 210.7 rad/s, zeta = 0.074 (extending).

use nalgebra::Matrix4;
use plant_models::{BenchCylinder, BenchCylinderParams, Plant};

fn mode_at(params: &BenchCylinderParams, u: f64, x_at: f64) -> Option<(f64, f64, f64, [f64; 2])> {
    let start = if u >= 0.0 { 0.05 } else { 0.35 };
    let mut p = BenchCylinder::new(BenchCylinderParams {
        initial: plant_models::bench_cylinder::InitialParams {
            position: start,
            ..params.initial.clone()
        },
        ..params.clone()
    })
    .ok()?;
    for _ in 0..20_000 {
        p.step(0.002, &[u, 0.0]).ok()?;
        let x = p.state().position;
        if (u >= 0.0 && x >= x_at) || (u < 0.0 && x <= x_at) {
            break;
        }
    }
    let j = p.linearisation();
    let m = Matrix4::from_fn(|r, c| j[r][c]);
    let ev = m.complex_eigenvalues();
    let pair = ev
        .iter()
        .filter(|e| e.im > 1.0)
        .max_by(|a, b| a.im.total_cmp(&b.im))?;
    let wn = pair.norm();
    let s = p.state();
    Some((wn, -pair.re / wn, s.velocity, s.pressures))
}

fn main() {
    let params = BenchCylinderParams::default();
    println!("bench_cylinder linearised hydraulic mode (target: wn 210.7 rad/s, zeta 0.074)");
    println!(
        "{:>7} {:>6} {:>9} {:>10} {:>8} {:>9} {:>9}",
        "u [V]", "x [m]", "v [m/s]", "wn [rad/s]", "zeta", "p1 [MPa]", "p2 [MPa]"
    );
    for &u in &[0.5, 1.0, 2.0, 4.0, -1.0, -2.0] {
        for &x in &[0.1, 0.2, 0.3] {
            if let Some((wn, z, v, p)) = mode_at(&params, u, x) {
                println!(
                    "{u:>7.1} {x:>6.2} {v:>9.4} {wn:>10.1} {z:>8.4} {:>9.3} {:>9.3}",
                    p[0] / 1e6,
                    p[1] / 1e6
                );
            }
        }
    }
}
