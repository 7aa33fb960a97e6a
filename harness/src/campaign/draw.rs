//! Monte Carlo draws: uniform, normal and log-normal, optionally truncated to bounds.
//!
//! Each draw axis has its own ChaCha8 stream, keyed by the campaign seed and the axis's
//! name ([`stream`]): the values of one axis do not change when another axis is added,
//! removed or reordered, and draw `k` is the same sample for every combination of the list
//! axes (common random numbers: two controllers are compared on the same sampled plants).
//!
//! Bounds truncate by rejection. A distribution whose bounds hold almost none of its mass
//! would loop for ever, so [`Draw::check`] refuses bounds that keep less than
//! [`MIN_MASS`] of it (the mass from an erf approximation, Abramowitz & Stegun 7.1.26,
//! |error| < 1.5e-7).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal, Normal};
use serde::{Deserialize, Serialize};

/// Least probability mass the bounds of a normal or log-normal draw must keep.
pub const MIN_MASS: f64 = 1e-3;

/// `draw = { dist = ..., ... }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "dist", rename_all = "snake_case", deny_unknown_fields)]
pub enum Draw {
    /// Uniform on `[min, max)`.
    Uniform {
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// Normal, optionally truncated to `[min, max]`.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation, > 0.
        std_dev: f64,
        /// Lower bound.
        #[serde(default)]
        min: Option<f64>,
        /// Upper bound.
        #[serde(default)]
        max: Option<f64>,
    },
    /// Log-normal: `ln x` is normal with mean `mu` and standard deviation `sigma`
    /// (median `e^mu`); optionally truncated to `[min, max]`.
    LogNormal {
        /// Mean of `ln x`.
        mu: f64,
        /// Standard deviation of `ln x`, > 0.
        sigma: f64,
        /// Lower bound (> 0).
        #[serde(default)]
        min: Option<f64>,
        /// Upper bound.
        #[serde(default)]
        max: Option<f64>,
    },
}

/// The random stream of the axis `name` in a campaign seeded `seed`.
pub fn stream(seed: u64, name: &str) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(super::stable_hash(name.as_bytes()));
    rng
}

/// `count` seeds for a `seeds = { count = N }` axis, from its own stream (below 2^31, so
/// they read well and fit any integer field).
pub fn derived_seeds(seed: u64, name: &str, count: u64) -> Vec<u64> {
    let mut rng = stream(seed, name);
    (0..count)
        .map(|_| rng.random::<u64>() % (1 << 31))
        .collect()
}

fn erf(x: f64) -> f64 {
    // Abramowitz & Stegun 7.1.26.
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t
            + 0.254_829_592)
            * t
            * (-x * x).exp();
    if x >= 0.0 { y } else { -y }
}

/// P(lo <= X <= hi) for X ~ N(mean, sd).
fn normal_mass(mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    let cdf = |x: f64| 0.5 * (1.0 + erf((x - mean) / (sd * std::f64::consts::SQRT_2)));
    cdf(hi) - cdf(lo)
}

impl Draw {
    /// Checks the parameters; the error names the field (`min`, `std_dev`, ...).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let finite = |f: &'static str, x: f64| {
            if x.is_finite() {
                Ok(())
            } else {
                Err((f, format!("must be a finite number, got {x}")))
            }
        };
        let bounds = |min: Option<f64>, max: Option<f64>| {
            if let Some(m) = min {
                finite("min", m)?;
            }
            if let Some(m) = max {
                finite("max", m)?;
            }
            if let (Some(lo), Some(hi)) = (min, max)
                && lo >= hi
            {
                return Err(("max", format!("must be > min ({lo}), got {hi}")));
            }
            Ok(())
        };
        let mass = |mass: f64, field: &'static str| {
            if mass < MIN_MASS {
                Err((
                    field,
                    format!(
                        "the bounds keep {:.2e} of the distribution's probability (at least \
                         {MIN_MASS} needed): widen them or move the distribution",
                        mass.max(0.0)
                    ),
                ))
            } else {
                Ok(())
            }
        };
        match *self {
            Draw::Uniform { min, max } => {
                finite("min", min)?;
                finite("max", max)?;
                if min >= max {
                    return Err(("max", format!("must be > min ({min}), got {max}")));
                }
            }
            Draw::Normal {
                mean,
                std_dev,
                min,
                max,
            } => {
                finite("mean", mean)?;
                if !(std_dev.is_finite() && std_dev > 0.0) {
                    return Err(("std_dev", format!("must be > 0, got {std_dev}")));
                }
                bounds(min, max)?;
                let lo = min.unwrap_or(f64::NEG_INFINITY);
                let hi = max.unwrap_or(f64::INFINITY);
                mass(
                    normal_mass(mean, std_dev, lo, hi),
                    if min.is_some() { "min" } else { "max" },
                )?;
            }
            Draw::LogNormal {
                mu,
                sigma,
                min,
                max,
            } => {
                finite("mu", mu)?;
                if !(sigma.is_finite() && sigma > 0.0) {
                    return Err(("sigma", format!("must be > 0, got {sigma}")));
                }
                bounds(min, max)?;
                if let Some(m) = max
                    && m <= 0.0
                {
                    return Err((
                        "max",
                        format!("a log-normal value is > 0: max must be > 0, got {m}"),
                    ));
                }
                let lo = min.map_or(f64::NEG_INFINITY, |m| {
                    if m > 0.0 { m.ln() } else { f64::NEG_INFINITY }
                });
                let hi = max.map_or(f64::INFINITY, f64::ln);
                mass(
                    normal_mass(mu, sigma, lo, hi),
                    if min.is_some() { "min" } else { "max" },
                )?;
            }
        }
        Ok(())
    }

    fn bounds(&self) -> (f64, f64) {
        match *self {
            Draw::Uniform { min, max } => (min, max),
            Draw::Normal { min, max, .. } | Draw::LogNormal { min, max, .. } => (
                min.unwrap_or(f64::NEG_INFINITY),
                max.unwrap_or(f64::INFINITY),
            ),
        }
    }

    /// `n` values from `rng` (checked parameters; see [`Draw::check`]).
    pub fn sample(&self, rng: &mut ChaCha8Rng, n: u64) -> Vec<f64> {
        let (lo, hi) = self.bounds();
        let one = |rng: &mut ChaCha8Rng| -> f64 {
            match *self {
                Draw::Uniform { min, max } => min + (max - min) * rng.random::<f64>(),
                Draw::Normal { mean, std_dev, .. } => Normal::new(mean, std_dev)
                    .map(|d| d.sample(rng))
                    .unwrap_or(mean),
                Draw::LogNormal { mu, sigma, .. } => LogNormal::new(mu, sigma)
                    .map(|d| d.sample(rng))
                    .unwrap_or(mu.exp()),
            }
        };
        (0..n)
            .map(|_| {
                // Rejection: with at least MIN_MASS inside, 10^5 tries fail with
                // probability < e^-100.
                let mut x = one(rng);
                for _ in 0..100_000 {
                    if (lo..=hi).contains(&x) {
                        break;
                    }
                    x = one(rng);
                }
                x.clamp(lo, hi)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_matches_known_values() {
        assert!((erf(1.0) - 0.842_700_79).abs() < 2e-7);
        assert!((erf(-0.5) + 0.520_499_88).abs() < 2e-7);
    }

    #[test]
    fn truncated_normal_stays_in_bounds_and_repeats() {
        let d = Draw::Normal {
            mean: 1.0,
            std_dev: 1.0,
            min: Some(0.5),
            max: Some(1.2),
        };
        d.check().unwrap();
        let a = d.sample(&mut stream(7, "x"), 500);
        assert!(a.iter().all(|x| (0.5..=1.2).contains(x)));
        assert_eq!(a, d.sample(&mut stream(7, "x"), 500));
        assert_ne!(a, d.sample(&mut stream(7, "y"), 500));
    }

    #[test]
    fn bounds_without_mass_are_refused() {
        let d = Draw::Normal {
            mean: 0.0,
            std_dev: 1.0,
            min: Some(8.0),
            max: None,
        };
        assert_eq!(d.check().unwrap_err().0, "min");
        let d = Draw::Uniform { min: 2.0, max: 1.0 };
        assert_eq!(d.check().unwrap_err().0, "max");
        let d = Draw::LogNormal {
            mu: 0.0,
            sigma: 0.0,
            min: None,
            max: None,
        };
        assert_eq!(d.check().unwrap_err().0, "sigma");
    }

    #[test]
    fn uniform_mean_is_in_the_middle() {
        let d = Draw::Uniform { min: 2.0, max: 4.0 };
        let v = d.sample(&mut stream(1, "u"), 4000);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        assert!((mean - 3.0).abs() < 0.05, "{mean}");
    }
}
