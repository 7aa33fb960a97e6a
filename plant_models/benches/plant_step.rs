//! `bench_cylinder` stepping at the default 2 ms control period.
//!
//! ```text
//! cargo bench -p plant_models --bench plant_step -- --warm-up-time 1 --measurement-time 3
//! ```
//!
//! Criterion reports the time per 2 ms step; after the criterion groups, the real-time factor
//! (simulated seconds per wall-clock second, one core) is measured over 100 simulated
//! seconds of a 0.5 Hz, +-4 V sine with a load step and printed.

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group};
use plant_models::{BenchCylinder, BenchCylinderParams, FaultKind, ParamDoc, Plant, Registry};

const DT: f64 = 0.002;

/// A representative command: +-4 V sine at 0.5 Hz, load steps every 2 s.
fn inputs(k: u64) -> [f64; 2] {
    let t = k as f64 * DT;
    let u = 4.0 * (std::f64::consts::TAU * 0.5 * t).sin();
    let load = if (k / 1000).is_multiple_of(2) {
        0.0
    } else {
        5000.0
    };
    [u, load]
}

fn run<P: Plant>(plant: &mut P, k: &mut u64) {
    let i = inputs(*k);
    plant.step(DT, black_box(&i)).unwrap();
    *k += 1;
    if *k == 50_000 {
        plant.reset();
        *k = 0;
    }
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("bench_cylinder");
    let mut raw = BenchCylinder::new(BenchCylinderParams::default()).unwrap();
    let mut k = 0;
    g.bench_function("step_2ms_raw", |b| b.iter(|| run(&mut raw, &mut k)));

    let registry = Registry::with_builtins();
    let mut wrapped = registry
        .create("bench_cylinder", &ParamDoc::defaults())
        .unwrap();
    let mut k = 0;
    g.bench_function("step_2ms_registry", |b| {
        b.iter(|| run(&mut wrapped, &mut k))
    });

    let mut noisy = registry
        .create("bench_cylinder", &ParamDoc::defaults())
        .unwrap();
    for port in [
        "bucket.position",
        "bucket.velocity",
        "bucket.pressure_cap",
        "bucket.pressure_rod",
    ] {
        noisy
            .set_fault(port, FaultKind::Noise { std_dev: 1e-3 })
            .unwrap();
    }
    let mut k = 0;
    g.bench_function("step_2ms_registry_4_noisy_sensors", |b| {
        b.iter(|| run(&mut noisy, &mut k))
    });
    g.finish();
}

fn real_time_factor() {
    for (label, max_substep) in [
        ("default (1 ms sub-steps)", 1e-3),
        ("0.5 ms sub-steps", 0.5e-3),
    ] {
        let mut p = BenchCylinder::new(BenchCylinderParams {
            solver: plant_models::bench_cylinder::SolverParams { max_substep },
            ..BenchCylinderParams::default()
        })
        .unwrap();
        let steps = 50_000u64; // 100 s simulated
        // warm up
        for k in 0..5_000 {
            p.step(DT, &inputs(k)).unwrap();
        }
        p.reset();
        let t0 = Instant::now();
        for k in 0..steps {
            p.step(DT, black_box(&inputs(k))).unwrap();
        }
        let wall = t0.elapsed().as_secs_f64();
        let sim = steps as f64 * DT;
        println!(
            "bench_cylinder {label}: {:.0} ns per 2 ms step, real-time factor {:.0}x (one core)",
            wall / steps as f64 * 1e9,
            sim / wall
        );
    }
}

criterion_group!(group, benches);

fn main() {
    group();
    Criterion::default().configure_from_args().final_summary();
    real_time_factor();
}
