//! One controller update (the work done per 2 ms sensor tick), for each algorithm.
//!
//! `cargo bench -p controllers --bench control_step`

use std::hint::black_box;

use controllers::{Algorithm, Measurement, Reference};
use criterion::{Criterion, criterion_group, criterion_main};

/// 5000 samples (10 s) of a slow sine, precomputed so the benchmark times only the update.
fn samples() -> Vec<(Measurement, Reference)> {
    (0..5000)
        .map(|k| {
            let t = k as f64 * 0.002;
            let m = Measurement {
                position: 0.2 + 0.05 * t.sin(),
                velocity: 0.05 * t.cos(),
                p_cap: 7.0e6 + 1e5 * t.sin(),
                p_rod: 8.0e6,
                load_force: 0.0,
            };
            let r = Reference {
                pos: 0.2 + 0.05 * (t + 0.01).sin(),
                vel: 0.05 * (t + 0.01).cos(),
                acc: -0.05 * (t + 0.01).sin(),
                jerk: -0.05 * (t + 0.01).cos(),
            };
            (m, r)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let data = samples();
    for algo in [Algorithm::NndoSmbc, Algorithm::Smbc, Algorithm::Pid] {
        let mut ctrl = algo.paper_gains().build().unwrap();
        let mut k = 0usize;
        c.bench_function(&format!("{algo} update"), |b| {
            b.iter(|| {
                k = (k + 1) % data.len();
                let (m, r) = &data[k];
                black_box(ctrl.update(black_box(0.002), black_box(m), black_box(r)))
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
