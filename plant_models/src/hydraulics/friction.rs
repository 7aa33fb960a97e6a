//! Cylinder friction: Coulomb + Stribeck + viscous, smoothed through zero velocity.
//!
//! # Why smooth
//!
//! A discontinuous `sign(v)` Coulomb term makes the ODE non-Lipschitz at `v = 0`; an
//! implicit integrator then chatters, and a fixed-step explicit one injects energy. The
//! `tanh(v/v_t)` switch makes friction a very steep but smooth function of velocity (the
//! analytic slope goes into the integrator's Jacobian). The price is that a body held by
//! friction creeps at a velocity of order `v_t * F/F_s`: with `v_t = 1 mm/s` that is well
//! below what the bench's cable sensor can resolve over a test.
//!
//! ```text
//! F_f(v) = (F_c + (F_s - F_c) * exp(-(v/v_s)^2)) * tanh(v/v_t) + B*v
//! ```
//!
//! `F_f` is the force opposing motion (positive for positive `v`).
//!
//! | field | symbol | default | unit | source |
//! |---|---|---|---|---|
//! | `coulomb` | `F_c` | 400 | N | estimate: ~0.7 % of the 55 kN stall force of a 63 mm bore at 17.5 MPa, typical of rod + piston seals |
//! | `static` | `F_s` | 600 | N | estimate, breakaway 1.5 * `F_c` |
//! | `stribeck_velocity` | `v_s` | 0.01 | m/s | estimate, typical of elastomer seals |
//! | `viscous` | `B` | 9000 | N*s/m | chosen with the effective mass to give the paper's G2 damping (see `bench_cylinder`); it lumps seal and linkage losses reflected to the rod |
//! | `smoothing_velocity` | `v_t` | 1e-3 | m/s | numerical: width of the `tanh` switch |

use serde::{Deserialize, Serialize};

use crate::config::Validator;
use crate::hydraulics::orifice::WithSlope;

/// Friction parameters (`[friction]` in a parameter file). See the [module docs](self).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrictionParams {
    /// Coulomb (sliding) friction force, N.
    pub coulomb: f64,
    /// Static (breakaway) friction force, N; must be >= `coulomb`.
    #[serde(rename = "static")]
    pub static_: f64,
    /// Stribeck velocity, m/s.
    pub stribeck_velocity: f64,
    /// Viscous friction coefficient, N*s/m.
    pub viscous: f64,
    /// Width of the smooth sign function, m/s.
    pub smoothing_velocity: f64,
}

impl Default for FrictionParams {
    fn default() -> Self {
        Self {
            coulomb: 400.0,
            static_: 600.0,
            stribeck_velocity: 0.01,
            viscous: 9000.0,
            smoothing_velocity: 1e-3,
        }
    }
}

impl FrictionParams {
    /// Checks the parameters (field names relative to the caller's section).
    pub fn validate(&self, v: &mut Validator) {
        v.non_negative("coulomb", self.coulomb);
        v.non_negative("static", self.static_);
        if self.static_.is_finite() && self.coulomb.is_finite() && self.static_ < self.coulomb {
            v.fail(
                "static",
                format!(
                    "must be >= coulomb ({}), got {}",
                    self.coulomb, self.static_
                ),
            );
        }
        v.positive("stribeck_velocity", self.stribeck_velocity);
        v.non_negative("viscous", self.viscous);
        v.positive("smoothing_velocity", self.smoothing_velocity);
    }

    /// Friction force opposing motion at rod velocity `v` (m/s), with `dF/dv`.
    #[inline]
    pub fn force(&self, v: f64) -> WithSlope {
        let r = v / self.stribeck_velocity;
        // exp(-36) = 2.3e-16: beyond that the Stribeck term is below rounding; skipping the
        // call keeps the hot path cheap (libm's exp is slow on underflow)
        let e = if r * r < 36.0 { (-r * r).exp() } else { 0.0 };
        let level = self.coulomb + (self.static_ - self.coulomb) * e;
        let dlevel = (self.static_ - self.coulomb) * e * (-2.0 * r / self.stribeck_velocity);
        let z = v / self.smoothing_velocity;
        // tanh(20) rounds to exactly 1.0 in f64, so the shortcut is bit-identical
        let t = if z.abs() < 20.0 { z.tanh() } else { z.signum() };
        let dt = (1.0 - t * t) / self.smoothing_velocity;
        WithSlope {
            value: level * t + self.viscous * v,
            slope: dlevel * t + level * dt + self.viscous,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_and_slope() {
        let f = FrictionParams::default();
        assert_eq!(f.force(0.0).value, 0.0);
        // Stribeck peak near small velocities, Coulomb + viscous at speed
        let slow = f.force(0.004).value - f.viscous * 0.004;
        let fast = f.force(0.2).value - f.viscous * 0.2;
        assert!(slow > 520.0 && slow < 600.0, "{slow}");
        assert!((fast - 400.0).abs() < 1e-6, "{fast}");
        assert_eq!(f.force(-0.2).value, -f.force(0.2).value);
        for &v in &[-0.1, -0.01, -1e-3, 0.0, 2e-4, 0.005, 0.3] {
            let h = 1e-7;
            let fd = (f.force(v + h).value - f.force(v - h).value) / (2.0 * h);
            let an = f.force(v).slope;
            assert!(
                (fd - an).abs() < 1e-5 * an.abs().max(1.0),
                "v={v}: {fd} vs {an}"
            );
        }
    }
}
