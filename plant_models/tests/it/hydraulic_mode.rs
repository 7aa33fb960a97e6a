//! bench_cylinder's hydraulic mode at mid-stroke against the corrected G2.

use nalgebra::{DMatrix, DVector};
use plant_models::Plant;
use plant_models::bench_cylinder::out;

use crate::common::{DT, bench};

/// Corrected G2 (paper section 5.1, "3.1e7" read as 31.0): s^2 + 31.0 s + 44383.68.
const WN_G2: f64 = 210.67;
const ZETA_G2: f64 = 0.0736;

/// Prony fit: y_k = sum_{i=1..p} a_i y_{k-i} + c by least squares, the roots of the
/// characteristic polynomial mapped to s = ln(z)/T. Returns the complex pole (wn, zeta)
/// with the largest natural frequency between 50 and 1000 rad/s.
fn prony(y: &[f64], t: f64, p: usize) -> Option<(f64, f64)> {
    let rows = y.len() - p;
    let mut a = DMatrix::zeros(rows, p + 1);
    let mut b = DVector::zeros(rows);
    for r in 0..rows {
        for i in 0..p {
            a[(r, i)] = y[r + p - 1 - i];
        }
        a[(r, p)] = 1.0;
        b[r] = y[r + p];
    }
    let coef = a.svd(true, true).solve(&b, 1e-14).ok()?;
    // companion matrix of z^p - a1 z^(p-1) - ... - ap
    let mut c = DMatrix::zeros(p, p);
    for i in 0..p {
        c[(0, i)] = coef[i];
    }
    for i in 1..p {
        c[(i, i - 1)] = 1.0;
    }
    let roots = c.complex_eigenvalues();
    roots
        .iter()
        .filter(|z| z.im > 1e-6)
        .map(|z| {
            let s = z.ln() / t;
            let wn = s.norm();
            (wn, -s.re / wn)
        })
        .filter(|(wn, _)| (50.0..1000.0).contains(wn))
        .max_by(|a, b| a.0.total_cmp(&b.0))
}

#[test]
fn bench_cylinder_hydraulic_mode_matches_corrected_g2_at_mid_stroke() {
    // design point: extending slowly (1 V, spool 10 %) through mid-stroke
    let mut plant = bench(&["initial.position = 0.15"]);
    let mut k = 0;
    while plant.state().position < 0.19 {
        plant.step(DT, &[1.0, 0.0]).unwrap();
        k += 1;
        assert!(k < 2000, "did not reach mid-stroke");
    }
    // a force impulse: 2 kN for one step (4 N*s, ~10 % of the velocity)
    plant.step(DT, &[1.0, 2000.0]).unwrap();
    let x0 = plant.state().position;
    let mut v = Vec::new();
    for _ in 0..125 {
        plant.step(DT, &[1.0, 0.0]).unwrap();
        v.push(plant.outputs()[out::VELOCITY]);
    }
    let x1 = plant.state().position;
    let (wn, zeta) = prony(&v, DT, 4).expect("an oscillatory mode");
    println!(
        "hydraulic mode found from a force impulse (Prony, 0.25 s of velocity, x {x0:.3}..{x1:.3} m): \
         wn = {wn:.1} rad/s ({:.2} Hz), zeta = {zeta:.4}; corrected G2: wn = {WN_G2} rad/s, zeta = {ZETA_G2}",
        wn / (2.0 * std::f64::consts::PI)
    );
    println!(
        "errors: wn {:+.1} %, zeta {:+.1} %",
        100.0 * (wn / WN_G2 - 1.0),
        100.0 * (zeta / ZETA_G2 - 1.0)
    );
    assert!((wn / WN_G2 - 1.0).abs() < 0.15, "wn = {wn}");
    assert!((zeta / ZETA_G2 - 1.0).abs() < 0.15, "zeta = {zeta}");

    // the same fit on the retracting side, for the record (the paper's G3: 190.9 rad/s, 0.20)
    let mut plant = bench(&["initial.position = 0.25"]);
    while plant.state().position > 0.21 {
        plant.step(DT, &[-1.0, 0.0]).unwrap();
    }
    plant.step(DT, &[-1.0, 2000.0]).unwrap();
    let v: Vec<f64> = (0..125)
        .map(|_| {
            plant.step(DT, &[-1.0, 0.0]).unwrap();
            plant.outputs()[out::VELOCITY]
        })
        .collect();
    if let Some((wn, zeta)) = prony(&v, DT, 4) {
        println!(
            "retracting at -1 V: wn = {wn:.1} rad/s, zeta = {zeta:.4} (paper's G3, corrected: 190.9, 0.20)"
        );
    }
}
