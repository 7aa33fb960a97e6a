//! Shared helpers: fixture paths, plant construction, input profiles.

use std::path::{Path, PathBuf};

use plant_models::{BenchCylinder, ParamDoc, Plant};

/// The runner's default control period, s.
pub const DT: f64 = 0.002;

/// `fixtures/plants/` of the workspace.
pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/plants")
}

/// `fixtures/plants/bench_cylinder.toml`.
pub fn bench_file() -> PathBuf {
    fixtures().join("bench_cylinder.toml")
}

/// The bench rig from the fixture file with `overrides`.
pub fn bench(overrides: &[&str]) -> BenchCylinder {
    let doc = ParamDoc::from_file(&bench_file())
        .and_then(|d| d.with_overrides(overrides))
        .unwrap_or_else(|e| panic!("{e}"));
    BenchCylinder::from_doc(&doc).unwrap_or_else(|e| panic!("{e}"))
}

/// Steps `plant` `n` times with `inputs(k)` and returns the outputs after every step.
pub fn run<P: Plant + ?Sized>(
    plant: &mut P,
    n: usize,
    mut inputs: impl FnMut(usize) -> [f64; 2],
) -> Vec<Vec<f64>> {
    (0..n)
        .map(|k| {
            plant.step(DT, &inputs(k)).unwrap();
            plant.outputs().to_vec()
        })
        .collect()
}
