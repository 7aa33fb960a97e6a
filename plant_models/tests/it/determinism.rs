//! Same inputs and seed, with noise faults on: bit-identical runs.

use plant_models::excavator::Excavator;
use plant_models::{FaultKind, ParamDoc, Plant, Registry, SensorFaultLayer};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{DT, bench_file, fixtures};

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

/// FNV-1a over 64-bit words: a fingerprint of a run's bits that fits in one printed line.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn floats(&mut self, v: &[f64]) {
        v.iter().for_each(|x| self.word(x.to_bits()));
    }
    fn text(&mut self, s: &str) {
        s.bytes().for_each(|b| self.word(u64::from(b)));
    }
}

/// A fault switched on at step `.0` and off at step `.1`.
type Switch = (usize, usize, &'static str, FaultKind);

/// Valve `valve`'s command at step `k`: a sine (phase by valve), a square wave on top and a
/// burst through saturation, so the spool, reliefs and stops all see something.
fn command(k: usize, valve: usize) -> f64 {
    let t = k as f64 * DT;
    let sine = 4.0 * (std::f64::consts::TAU * 0.7 * t + valve as f64).sin();
    let square = if (k / 75).is_multiple_of(2) {
        1.5
    } else {
        -1.5
    };
    let burst = if (300..340).contains(&k) { 12.0 } else { 0.0 };
    sine + square + burst
}

/// Steps `plant` with [`command`] on every `*.valve_command` input and a slow force on every
/// other input, switching `faults`, and fingerprints every output, true output, the time,
/// the active faults and what `extra` adds.
fn fingerprint<P: Plant + ?Sized>(
    plant: &mut P,
    steps: usize,
    faults: &[Switch],
    extra: impl Fn(&P, &mut Fnv),
) -> u64 {
    let ports = plant.ports().clone();
    let mut inputs = vec![0.0; ports.inputs().len()];
    let mut h = Fnv::new();
    for k in 0..steps {
        for &(on, off, target, kind) in faults {
            if k == on {
                plant.set_fault(target, kind).unwrap();
            }
            if k == off {
                assert!(plant.clear_fault(target, kind.class()).unwrap());
            }
        }
        let mut valve = 0;
        for (i, port) in ports.inputs().iter().enumerate() {
            inputs[i] = if port.name.ends_with(".valve_command") {
                valve += 1;
                command(k, valve - 1)
            } else {
                1500.0 * (k as f64 * 0.01).cos()
            };
        }
        plant.step(DT, &inputs).unwrap();
        h.floats(plant.outputs());
        h.floats(plant.true_outputs());
        h.word(plant.time().to_bits());
        h.text(&format!("{:?}", plant.active_faults()));
        extra(plant, &mut h);
    }
    h.0
}

/// The fingerprints of three reference runs from `fixtures/plants/`: the bench rig, the
/// excavator, and the excavator digging (soil on, edge 8 cm deep at reset).
fn reference_fingerprints() -> [u64; 3] {
    let bench_doc = ParamDoc::from_file(&bench_file()).unwrap();
    let mut bench = Registry::with_builtins()
        .create("bench_cylinder", &bench_doc)
        .unwrap();
    bench.reseed(3);
    let leak = FaultKind::LeakageIncrease {
        internal: 1e-11,
        external: 1e-12,
    };
    let bench_faults: [Switch; 6] = [
        (
            50,
            450,
            "bucket.position",
            FaultKind::Noise { std_dev: 1e-4 },
        ),
        (
            100,
            350,
            "bucket.pressure_cap",
            FaultKind::Stuck { value: None },
        ),
        (
            150,
            400,
            "bucket.valve",
            FaultKind::ValveOffset { offset: 0.05 },
        ),
        (
            200,
            500,
            "supply",
            FaultKind::SupplyPressureDrop { drop: 4e6 },
        ),
        (250, 550, "bucket.cylinder", leak),
        (
            420,
            520,
            "bucket.valve",
            FaultKind::ValveStuck { position: None },
        ),
    ];
    let bench_hash = fingerprint(&mut bench, 600, &bench_faults, |_, _| {});

    let excavator = |overrides: &[&str]| {
        let doc = ParamDoc::from_file(&fixtures().join("excavator.toml"))
            .and_then(|d| d.with_overrides(overrides))
            .unwrap();
        let mut p = SensorFaultLayer::new(Excavator::from_doc(&doc).unwrap());
        p.reseed(11);
        p
    };
    // the soil and collision state is not behind the ports: hash it too
    let soil_and_collisions = |p: &SensorFaultLayer<Excavator>, h: &mut Fnv| {
        let s = p.inner().soil_state();
        h.floats(&[s.power, s.energy, s.force.x, s.force.y, s.force.z]);
        h.text(&format!("{:?}", p.inner().collision_events()));
    };
    let faults: [Switch; 6] = [
        (60, 420, "boom.position", FaultKind::Bias { bias: 0.003 }),
        (90, 300, "arm.velocity", FaultKind::Noise { std_dev: 1e-3 }),
        (
            120,
            380,
            "arm.valve",
            FaultKind::ValveStuck {
                position: Some(0.3),
            },
        ),
        (
            150,
            450,
            "bucket.valve",
            FaultKind::ValveGain { factor: 0.5 },
        ),
        (
            200,
            520,
            "supply",
            FaultKind::SupplyPressureDrop { drop: 3e6 },
        ),
        (240, 560, "boom.cylinder", leak),
    ];
    let exc_hash = fingerprint(&mut excavator(&[]), 600, &faults, soil_and_collisions);
    let mut dig = excavator(&["soil.enabled = true", "ground.height = -0.30"]);
    let dig_hash = fingerprint(&mut dig, 800, &faults, soil_and_collisions);
    [bench_hash, exc_hash, dig_hash]
}

/// Every output bit of the reference runs, twice: the same. The printed fingerprints are
/// what a refactoring compares before and after (they change with any physics change).
#[test]
fn reference_runs_of_both_plants_repeat_bit_for_bit() {
    let a = reference_fingerprints();
    println!(
        "output fingerprints: bench_cylinder {:016x}, excavator {:016x}, excavator digging {:016x}",
        a[0], a[1], a[2]
    );
    assert_eq!(a, reference_fingerprints());
}
