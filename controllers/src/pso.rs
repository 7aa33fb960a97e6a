//! The particle swarm optimiser of Tao et al. (2025), eqs. 55-59 (`docs/paper.md`,
//! "The paper, digested" 6), generic over the dimension and the fitness, seeded, with batch
//! evaluation; and the ITAE fitness.
//!
//! # Algorithm
//!
//! For iteration `k = 0, 1, ..., K_max - 1`:
//!
//! ```text
//! k = 0:  z_i uniform in [lo, hi] per dimension, v_i uniform in [-v_max, v_max]
//! k > 0:  v <- w(k) v + c1(k) r1 (pbest - z) + c2(k) r2 (gbest - z)
//!         v <- clamp(v, -v_max, v_max);  z <- z + v;  z <- clamp(z, lo, hi)
//!         (a clamped coordinate's velocity is set to 0: an absorbing wall)
//!         evaluate the whole swarm in one batch call, update pbest and gbest
//! w(k)  = (w_max - w_min) cos(2k/K_max)    for k <= 0.6 K_max
//!       = 0.2 + 0.1 r                        for k >  0.6 K_max
//! c1(k) = 2 sin^2(pi k / (2 K_max)),  c2(k) = 2 - c1(k)
//! ```
//!
//! with `r` drawn once per iteration and `r1, r2` per particle and per dimension, all
//! uniform in `[0, 1)` from a ChaCha8 generator seeded with [`PsoConfig::seed`]. The swarm
//! is evaluated `K_max` times, `particles * K_max` evaluations in all (the paper's 6 x 100 =
//! 600). The inertia reading (`w(0) = 0.5`) is the digest's reconstruction of the garbled
//! print (`docs/paper.md`, "The paper, digested" 6). Note that the paper's acceleration
//! schedule is the *reverse* of the usual time-varying one: it starts purely social
//! (`c2 = 2`) and ends purely cognitive.
//!
//! * **Velocity clamp**: `v_max = velocity_fraction * (hi - lo)` per dimension, default
//!   0.5; the paper does not state one. With the paper's inertia (`<= 0.5`) it rarely acts,
//!   it only stops a first jump across the whole range.
//! * **Bad fitness**: a NaN or infinite fitness (a diverged simulation) counts as `+inf`:
//!   that particle never becomes a best. The batch must return one value per particle.
//! * **History**: the best fitness found so far after each iteration (non-increasing).
//! * **Swarm size**: the paper's 6 particles are enough for its 2-D gain search (600
//!   evaluations find a bowl's minimum in 1..1000 to 1e-4, `tests/it/pso.rs`), but the
//!   schedule stagnates in more dimensions: late on `c2 -> 0` and `w ~ 0.25`, so each
//!   particle only falls back to its own best. On the 5-D sphere 6 particles x 1000
//!   iterations leave the best point 0.18 from the minimum (worst of 5 seeds), 10 particles
//!   1.8e-3, 20 particles 8e-20 (`cargo run -p controllers --release --example
//!   pso_swarm_size`).
//! * **Reproducibility**: identical config (seed included) and a deterministic fitness
//!   give a bit-for-bit identical result; the random stream does not depend on the
//!   fitness values, only on the config.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Invalid PSO configuration or fitness batch. Errors name the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PsoError {
    /// A field has a bad value.
    #[error("PSO config: `{field}` {reason}")]
    Invalid {
        /// The field, e.g. `lower[1]`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The fitness batch returned the wrong number of values.
    #[error("PSO fitness returned {got} values for {expected} particles")]
    FitnessLength {
        /// Particles.
        expected: usize,
        /// Values returned.
        got: usize,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> PsoError {
    PsoError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// PSO configuration. [`PsoConfig::paper`] gives the paper's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PsoConfig {
    /// Swarm size (paper: 6).
    pub particles: usize,
    /// `K_max`, iterations including the initial evaluation (paper: 100).
    pub iterations: usize,
    /// Lower bound per dimension.
    pub lower: Vec<f64>,
    /// Upper bound per dimension.
    pub upper: Vec<f64>,
    /// `w_max` (paper: 0.9).
    pub w_max: f64,
    /// `w_min` (paper: 0.4).
    pub w_min: f64,
    /// Velocity clamp as a fraction of each range.
    pub velocity_fraction: f64,
    /// Random seed.
    pub seed: u64,
}

impl PsoConfig {
    /// The paper's settings in `dim` dimensions: 6 particles, 100 iterations, range
    /// 1..1000 on every dimension, `w_max = 0.9`, `w_min = 0.4`.
    pub fn paper(dim: usize, seed: u64) -> Self {
        Self {
            particles: 6,
            iterations: 100,
            lower: vec![1.0; dim],
            upper: vec![1000.0; dim],
            w_max: 0.9,
            w_min: 0.4,
            velocity_fraction: 0.5,
            seed,
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PsoError> {
        if self.particles == 0 {
            return Err(invalid("particles", "must be at least 1, got 0"));
        }
        if self.iterations == 0 {
            return Err(invalid("iterations", "must be at least 1, got 0"));
        }
        if self.lower.is_empty() {
            return Err(invalid("lower", "must have at least one dimension"));
        }
        if self.lower.len() != self.upper.len() {
            return Err(invalid(
                "upper",
                format!(
                    "has {} dimensions but lower has {}",
                    self.upper.len(),
                    self.lower.len()
                ),
            ));
        }
        for (i, (lo, hi)) in self.lower.iter().zip(&self.upper).enumerate() {
            if !lo.is_finite() {
                return Err(invalid(
                    format!("lower[{i}]"),
                    format!("must be finite, got {lo}"),
                ));
            }
            if !hi.is_finite() {
                return Err(invalid(
                    format!("upper[{i}]"),
                    format!("must be finite, got {hi}"),
                ));
            }
            if lo >= hi {
                return Err(invalid(
                    format!("lower[{i}]"),
                    format!("({lo}) must be below upper[{i}] ({hi}): inverted range"),
                ));
            }
        }
        for (field, v) in [
            ("w_max", self.w_max),
            ("w_min", self.w_min),
            ("velocity_fraction", self.velocity_fraction),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(invalid(field, format!("must be finite and >= 0, got {v}")));
            }
        }
        if self.w_min > self.w_max {
            return Err(invalid(
                "w_min",
                format!("({}) must not exceed w_max ({})", self.w_min, self.w_max),
            ));
        }
        if self.velocity_fraction == 0.0 {
            return Err(invalid("velocity_fraction", "must be > 0, got 0"));
        }
        Ok(())
    }

    /// Inertia `w(k)`; `r` is the iteration's uniform draw (used only for `k > 0.6 K_max`).
    pub fn inertia(&self, k: usize, r: f64) -> f64 {
        let kmax = self.iterations as f64;
        let k = k as f64;
        if k <= 0.6 * kmax {
            (self.w_max - self.w_min) * (2.0 * k / kmax).cos()
        } else {
            0.2 + 0.1 * r
        }
    }

    /// `(c1(k), c2(k))`.
    pub fn acceleration(&self, k: usize) -> (f64, f64) {
        let s = (std::f64::consts::PI * k as f64 / (2.0 * self.iterations as f64)).sin();
        let c1 = 2.0 * s * s;
        (c1, 2.0 - c1)
    }
}

/// The outcome of a PSO run.
#[derive(Debug, Clone, PartialEq)]
pub struct PsoResult {
    /// Best position found.
    pub best_position: Vec<f64>,
    /// Its fitness.
    pub best_fitness: f64,
    /// Best fitness so far after each iteration (`iterations` entries).
    pub history: Vec<f64>,
    /// Number of single-particle evaluations.
    pub evaluations: usize,
}

/// The swarm optimiser. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Pso {
    config: PsoConfig,
}

impl Pso {
    /// An optimiser with a validated configuration.
    pub fn new(config: PsoConfig) -> Result<Self, PsoError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &PsoConfig {
        &self.config
    }

    /// Minimises `fitness`, which receives the whole swarm (one position per particle) and
    /// returns one value per particle; it may evaluate them in parallel.
    pub fn minimize<F>(&self, mut fitness: F) -> Result<PsoResult, PsoError>
    where
        F: FnMut(&[Vec<f64>]) -> Vec<f64>,
    {
        let cfg = &self.config;
        let dim = cfg.lower.len();
        let n = cfg.particles;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let vmax: Vec<f64> = (0..dim)
            .map(|d| cfg.velocity_fraction * (cfg.upper[d] - cfg.lower[d]))
            .collect();
        let mut z: Vec<Vec<f64>> = (0..n)
            .map(|_| {
                (0..dim)
                    .map(|d| cfg.lower[d] + rng.random::<f64>() * (cfg.upper[d] - cfg.lower[d]))
                    .collect()
            })
            .collect();
        let mut v: Vec<Vec<f64>> = (0..n)
            .map(|_| {
                (0..dim)
                    .map(|d| (2.0 * rng.random::<f64>() - 1.0) * vmax[d])
                    .collect()
            })
            .collect();
        let mut evaluate = |swarm: &[Vec<f64>]| -> Result<Vec<f64>, PsoError> {
            let f = fitness(swarm);
            if f.len() != swarm.len() {
                return Err(PsoError::FitnessLength {
                    expected: swarm.len(),
                    got: f.len(),
                });
            }
            Ok(f.into_iter()
                .map(|x| if x.is_finite() { x } else { f64::INFINITY })
                .collect())
        };
        let f0 = evaluate(&z)?;
        let mut pbest = z.clone();
        let mut pbest_f = f0;
        let mut g = 0;
        for i in 1..n {
            if pbest_f[i] < pbest_f[g] {
                g = i;
            }
        }
        let mut gbest = pbest[g].clone();
        let mut gbest_f = pbest_f[g];
        let mut history = Vec::with_capacity(cfg.iterations);
        history.push(gbest_f);
        for k in 1..cfg.iterations {
            let r = rng.random::<f64>();
            let w = cfg.inertia(k, r);
            let (c1, c2) = cfg.acceleration(k);
            for i in 0..n {
                for d in 0..dim {
                    let r1 = rng.random::<f64>();
                    let r2 = rng.random::<f64>();
                    let vel = w * v[i][d]
                        + c1 * r1 * (pbest[i][d] - z[i][d])
                        + c2 * r2 * (gbest[d] - z[i][d]);
                    let vel = vel.clamp(-vmax[d], vmax[d]);
                    let pos = z[i][d] + vel;
                    let clamped = pos.clamp(cfg.lower[d], cfg.upper[d]);
                    v[i][d] = if clamped == pos { vel } else { 0.0 };
                    z[i][d] = clamped;
                }
            }
            let f = evaluate(&z)?;
            for i in 0..n {
                if f[i] < pbest_f[i] {
                    pbest_f[i] = f[i];
                    pbest[i].clone_from(&z[i]);
                    if f[i] < gbest_f {
                        gbest_f = f[i];
                        gbest.clone_from(&z[i]);
                    }
                }
            }
            history.push(gbest_f);
        }
        Ok(PsoResult {
            best_position: gbest,
            best_fitness: gbest_f,
            history,
            evaluations: n * cfg.iterations,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedules_match_the_paper() {
        let c = PsoConfig::paper(2, 0);
        assert!((c.inertia(0, 0.7) - 0.5).abs() < 1e-15);
        assert!((c.inertia(60, 0.7) - 0.5 * 1.2f64.cos()).abs() < 1e-15);
        assert!((c.inertia(61, 0.5) - 0.25).abs() < 1e-15);
        assert_eq!(c.acceleration(0), (0.0, 2.0));
        let (c1, c2) = c.acceleration(50);
        assert!((c1 - 1.0).abs() < 1e-12 && (c2 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn nan_fitness_never_wins() {
        let pso = Pso::new(PsoConfig::paper(1, 3)).unwrap();
        let r = pso
            .minimize(|s| {
                s.iter()
                    .map(|z| if z[0] > 500.0 { f64::NAN } else { -z[0] })
                    .collect()
            })
            .unwrap();
        assert!(r.best_position[0] <= 500.0 && r.best_fitness.is_finite());
        assert_eq!(r.evaluations, 600);
    }
}
