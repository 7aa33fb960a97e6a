//! `excavator` stepping at the default 2 ms control period (1 ms sub-steps: two ROS2 steps
//! of the coupled 12-component state of joints and chambers, then rapier's forward
//! kinematics and the collision queries once per step).
//!
//! ```text
//! cargo bench -p plant_models --bench excavator_step -- --warm-up-time 1 --measurement-time 3
//! ```
//!
//! Criterion reports the time per 2 ms step (default parameters: collision events on, soil
//! off); then the real-time factor (simulated seconds per wall-clock second, one core) is
//! measured over 60 simulated seconds of sines on all three valves and printed, also with
//! the soil force on and with the collision queries off.

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group};
use plant_models::{ParamDoc, Plant, Registry};

const DT: f64 = 0.002;

fn inputs(k: u64) -> [f64; 6] {
    let t = k as f64 * DT;
    let s = |f: f64, a: f64| a * (std::f64::consts::TAU * f * t).sin();
    [s(0.2, 4.0), 0.0, s(0.3, -4.0), 0.0, s(0.5, 5.0), 0.0]
}

fn plant(overrides: &[&str]) -> Box<dyn Plant> {
    let doc = ParamDoc::defaults().with_overrides(overrides).unwrap();
    Registry::with_builtins().create("excavator", &doc).unwrap()
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("excavator");
    let mut p = plant(&[]);
    let mut k = 0;
    g.bench_function("step_2ms", |b| {
        b.iter(|| {
            p.step(DT, black_box(&inputs(k))).unwrap();
            k += 1;
            if k == 25_000 {
                p.reset();
                k = 0;
            }
        })
    });
    g.finish();
}

criterion_group!(group, benches);

fn realtime_factor(label: &str, overrides: &[&str]) {
    let mut p = plant(overrides);
    let n = 30_000; // 60 s
    let t0 = Instant::now();
    for k in 0..n {
        p.step(DT, black_box(&inputs(k))).unwrap();
    }
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "excavator {label}: {:.1} us per 2 ms step, real-time factor {:.0}x (60 s simulated in {:.2} s)",
        wall / n as f64 * 1e6,
        n as f64 * DT / wall,
        wall
    );
}

fn main() {
    group();
    Criterion::default().configure_from_args().final_summary();
    realtime_factor("default (1 ms sub-steps)", &[]);
    realtime_factor("solver.max_substep = 2e-3", &["solver.max_substep = 2e-3"]);
    // the reset pose has the bucket 0.38 m below the default ground: the sines dig
    realtime_factor("soil digging on", &["soil.enabled = true"]);
    realtime_factor("collision events off", &["collisions.enabled = false"]);
}
