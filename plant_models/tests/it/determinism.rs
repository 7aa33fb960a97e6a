//! Same inputs and seed, with noise faults on: bit-identical runs.

use plant_models::{FaultKind, ParamDoc, Plant, Registry};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{DT, bench_file};

fn run(seed: u64) -> Vec<u64> {
    let doc = ParamDoc::from_file(&bench_file()).unwrap();
    let mut plant = Registry::with_builtins()
        .create("bench_cylinder", &doc)
        .unwrap();
    plant.reseed(seed);
    plant
        .set_fault("bucket.position", FaultKind::Noise { std_dev: 1e-4 })
        .unwrap();
    plant
        .set_fault("bucket.pressure_cap", FaultKind::Noise { std_dev: 2e4 })
        .unwrap();
    plant
        .set_fault("bucket.velocity", FaultKind::Drift { rate: 1e-3 })
        .unwrap();
    let mut inputs = ChaCha8Rng::seed_from_u64(99);
    let mut bits = Vec::new();
    for k in 0..5000 {
        if k == 2500 {
            plant
                .set_fault("bucket.valve", FaultKind::ValveGain { factor: 0.7 })
                .unwrap();
            plant
                .set_fault("bucket.load_force", FaultKind::Noise { std_dev: 50.0 })
                .unwrap();
        }
        let u: f64 = inputs.random_range(-10.0..10.0);
        let f: f64 = inputs.random_range(-5e3..5e3);
        plant.step(DT, &[u, f]).unwrap();
        bits.extend(plant.outputs().iter().map(|v| v.to_bits()));
        bits.extend(plant.true_outputs().iter().map(|v| v.to_bits()));
    }
    bits
}

#[test]
fn two_runs_with_the_same_inputs_and_seed_are_bit_identical() {
    let a = run(7);
    let b = run(7);
    let same = a.iter().zip(&b).filter(|(x, y)| x == y).count();
    println!(
        "{same} of {} output values bit-identical (10 s, noise on 4 ports)",
        a.len()
    );
    assert_eq!(a, b);
    // and the seed matters
    let c = run(8);
    assert_ne!(a, c);
}
