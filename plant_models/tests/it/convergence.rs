//! Convergence: halving the integration step changes a 5 s open-loop run by < 0.01 mm.

use std::f64::consts::TAU;

use plant_models::bench_cylinder::out;

use crate::common::{DT, bench, run};

/// A 5 s open-loop profile with sines, steps and a load step; stays inside the stroke.
fn profile(k: usize) -> [f64; 2] {
    let t = k as f64 * DT;
    let mut u = 3.0 * (TAU * 0.6 * t).sin();
    if (1.0..1.4).contains(&t) {
        u += 5.0;
    }
    if (3.0..3.2).contains(&t) {
        u -= 8.0;
    }
    let load = if t >= 2.0 { 3000.0 } else { 0.0 } + 1000.0 * (TAU * 2.0 * t).sin();
    [u, load]
}

fn trajectory(max_substep: f64) -> Vec<Vec<f64>> {
    let mut p = bench(&[&format!("solver.max_substep = {max_substep:e}")]);
    run(&mut p, 2500, profile)
}

#[test]
fn halving_the_step_changes_a_5s_trajectory_by_less_than_10_um() {
    let default = plant_models::BenchCylinderParams::default()
        .solver
        .max_substep;
    let coarse = trajectory(default);
    let fine = trajectory(default / 2.0);
    let finer = trajectory(default / 4.0);
    let max_diff = |a: &[Vec<f64>], b: &[Vec<f64>], i: plant_models::OutputPort| {
        a.iter()
            .zip(b)
            .map(|(a, b)| (a[i] - b[i]).abs())
            .fold(0.0, f64::max)
    };
    let dx = max_diff(&coarse, &fine, out::POSITION);
    let dx2 = max_diff(&fine, &finer, out::POSITION);
    let dp = max_diff(&coarse, &fine, out::PRESSURE_CAP);
    let (xmin, xmax) = coarse.iter().fold((f64::MAX, f64::MIN), |(lo, hi), o| {
        (lo.min(o[out::POSITION]), hi.max(o[out::POSITION]))
    });
    println!(
        "5 s open loop, x in [{xmin:.3}, {xmax:.3}] m: max |dx| {:.3e} mm ({default:e} s vs {:e} s sub-steps), \
         {:.3e} mm (halved again, observed order {:.2}); max |dp_cap| {:.3} kPa",
        dx * 1e3,
        default / 2.0,
        dx2 * 1e3,
        (dx / dx2).log2(),
        dp / 1e3
    );
    assert!(dx < 1e-5, "max position difference {dx} m");
}
