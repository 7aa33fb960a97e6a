//! How the paper's PSO schedule scales with the swarm size on two test functions: the
//! worst result over seeds 0..5 of the 5-D sphere on [-10, 10]^5 (distance of the best
//! point to the origin) and the 2-D Rosenbrock on [-2, 2]^2 (distance to (1, 1)).
//!
//! `cargo run -p controllers --release --example pso_swarm_size`

use controllers::{Pso, PsoConfig};
fn main() {
    for (n, k) in [
        (6, 1000),
        (10, 1000),
        (20, 1000),
        (20, 2000),
        (30, 1000),
        (40, 500),
    ] {
        let mut worst: f64 = 0.0;
        let mut worst_r: f64 = 0.0;
        for seed in 0..5 {
            let c = PsoConfig {
                particles: n,
                iterations: k,
                lower: vec![-10.0; 5],
                upper: vec![10.0; 5],
                ..PsoConfig::paper(5, seed)
            };
            let r = Pso::new(c)
                .unwrap()
                .minimize(|s| s.iter().map(|z| z.iter().map(|x| x * x).sum()).collect())
                .unwrap();
            worst = worst.max(r.best_fitness.sqrt());
            let c = PsoConfig {
                particles: n,
                iterations: k,
                lower: vec![-2.0; 2],
                upper: vec![2.0; 2],
                ..PsoConfig::paper(2, seed)
            };
            let r = Pso::new(c)
                .unwrap()
                .minimize(|s| {
                    s.iter()
                        .map(|z| (1.0 - z[0]).powi(2) + 100.0 * (z[1] - z[0] * z[0]).powi(2))
                        .collect()
                })
                .unwrap();
            worst_r = worst_r.max(
                ((r.best_position[0] - 1.0).powi(2) + (r.best_position[1] - 1.0).powi(2)).sqrt(),
            );
        }
        println!("{n} x {k}: sphere worst {worst:.3e}  rosen worst {worst_r:.3e}");
    }
}
