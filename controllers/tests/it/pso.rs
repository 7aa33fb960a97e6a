//! PSO on known test functions, reproducibility, and bad configurations.

use controllers::{Pso, PsoConfig, PsoError};

fn sphere(z: &[f64]) -> f64 {
    z.iter().map(|x| x * x).sum()
}

fn rosenbrock(z: &[f64]) -> f64 {
    (1.0 - z[0]).powi(2) + 100.0 * (z[1] - z[0] * z[0]).powi(2)
}

fn batch(f: fn(&[f64]) -> f64) -> impl FnMut(&[Vec<f64>]) -> Vec<f64> {
    move |swarm| swarm.iter().map(|z| f(z)).collect()
}

fn config(
    dim: usize,
    lo: f64,
    hi: f64,
    particles: usize,
    iterations: usize,
    seed: u64,
) -> PsoConfig {
    PsoConfig {
        particles,
        iterations,
        lower: vec![lo; dim],
        upper: vec![hi; dim],
        ..PsoConfig::paper(dim, seed)
    }
}

#[test]
fn sphere_5d() {
    // Range [-10, 10]^5, minimum 0 at the origin; 20 particles x 1000 iterations. (The
    // paper's 6 particles stagnate in 5-D: worst |z*| = 0.18 over these seeds, see pso docs.)
    let mut worst = 0.0f64;
    for seed in 0..5 {
        let r = Pso::new(config(5, -10.0, 10.0, 20, 1000, seed))
            .unwrap()
            .minimize(batch(sphere))
            .unwrap();
        let dist = sphere(&r.best_position).sqrt();
        worst = worst.max(dist);
        assert!(r.history.windows(2).all(|w| w[1] <= w[0]));
        assert_eq!(r.history.len(), 1000);
        assert_eq!(r.history.last(), Some(&r.best_fitness));
    }
    println!("sphere 5-D, 20 particles x 1000 iterations, seeds 0..5: worst |z*| = {worst:.3e}");
    assert!(worst < 1e-3, "{worst}");
}

#[test]
fn rosenbrock_2d() {
    // Range [-2, 2]^2, minimum 0 at (1, 1). Tolerance: |z* - (1, 1)| < 1e-3 with
    // 30 particles x 1000 iterations (the banana valley is flat along its floor: a fitness
    // of 1e-6 still allows ~2e-3 along it, so the tolerance is on the position).
    let mut worst = 0.0f64;
    let mut worst_f = 0.0f64;
    for seed in 0..5 {
        let r = Pso::new(config(2, -2.0, 2.0, 30, 1000, seed))
            .unwrap()
            .minimize(batch(rosenbrock))
            .unwrap();
        let d = ((r.best_position[0] - 1.0).powi(2) + (r.best_position[1] - 1.0).powi(2)).sqrt();
        worst = worst.max(d);
        worst_f = worst_f.max(r.best_fitness);
    }
    println!(
        "rosenbrock 2-D, 30 x 1000, seeds 0..5: worst |z* - (1,1)| = {worst:.3e}, worst f = {worst_f:.3e}"
    );
    assert!(worst < 1e-3, "{worst}");
}

#[test]
fn paper_settings_on_a_gain_like_problem() {
    // 6 x 100, range 1..1000: a bowl with its minimum at (456, 158).
    let r = Pso::new(PsoConfig::paper(2, 7))
        .unwrap()
        .minimize(|s| {
            s.iter()
                .map(|z| ((z[0] - 456.0) / 100.0).powi(2) + ((z[1] - 158.0) / 100.0).powi(2))
                .collect()
        })
        .unwrap();
    println!(
        "paper settings (6 x 100): best = {:?}, f = {:.3e}, evaluations = {}",
        r.best_position, r.best_fitness, r.evaluations
    );
    assert_eq!(r.evaluations, 600);
    assert!((r.best_position[0] - 456.0).abs() < 10.0 && (r.best_position[1] - 158.0).abs() < 10.0);
    assert!(r.best_position.iter().all(|z| (1.0..=1000.0).contains(z)));
}

#[test]
fn reproducible_by_seed() {
    let go = |seed| {
        Pso::new(config(3, -5.0, 5.0, 6, 100, seed))
            .unwrap()
            .minimize(batch(rosenbrock3))
            .unwrap()
    };
    fn rosenbrock3(z: &[f64]) -> f64 {
        rosenbrock(&z[..2]) + z[2].powi(2)
    }
    let (a, b, c) = (go(42), go(42), go(43));
    let bits =
        |r: &controllers::PsoResult| r.history.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(
        a.best_position
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>(),
        b.best_position
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    );
    assert_ne!(bits(&a), bits(&c));
}

#[test]
fn bad_configurations_name_the_field() {
    let mut c = PsoConfig::paper(2, 0);
    c.lower[1] = 2000.0;
    let e = Pso::new(c).unwrap_err();
    println!("inverted range: {e}");
    assert!(matches!(&e, PsoError::Invalid { field, .. } if field == "lower[1]"));
    assert!(e.to_string().contains("inverted range"));

    let e = Pso::new(PsoConfig {
        particles: 0,
        ..PsoConfig::paper(2, 0)
    })
    .unwrap_err();
    assert!(
        matches!(&e, PsoError::Invalid { field, .. } if field == "particles"),
        "{e}"
    );

    let mut c = PsoConfig::paper(2, 0);
    c.upper[0] = f64::NAN;
    let e = Pso::new(c).unwrap_err();
    assert!(
        matches!(&e, PsoError::Invalid { field, .. } if field == "upper[0]"),
        "{e}"
    );

    let e = Pso::new(PsoConfig {
        w_max: f64::NAN,
        ..PsoConfig::paper(2, 0)
    })
    .unwrap_err();
    assert!(
        matches!(&e, PsoError::Invalid { field, .. } if field == "w_max"),
        "{e}"
    );

    let e = Pso::new(PsoConfig::paper(2, 0))
        .unwrap()
        .minimize(|_| vec![0.0])
        .unwrap_err();
    assert_eq!(
        e,
        PsoError::FitnessLength {
            expected: 6,
            got: 1
        }
    );
}
