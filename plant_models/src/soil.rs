//! Soil resistance on a cutting edge: Reece's fundamental earthmoving equation with McKyes'
//! factors, and the ground surface as a parry3d shape.
//!
//! # Why this model
//!
//! A controller tested on an excavator must meet the load the soil puts on the bucket, and
//! that load grows with the depth of cut. The fundamental earthmoving equation (FEE; Reece
//! 1964, "The fundamental equation of earth-moving mechanics", Proc. IMechE 179(3F)) gives
//! the passive failure force of a soil wedge in front of a flat blade of width `w` cutting
//! at depth `d`:
//!
//! ```text
//! F = w (gamma g d^2 N_gamma + c d N_c + c_a d N_a + q d N_q)
//! ```
//!
//! with the dimensionless factors of McKyes' two-dimensional wedge (McKyes 1985, *Soil
//! Cutting and Tillage*, Elsevier, ch. 4; the same form as Luengo, Singh & Cannon 1998,
//! "Modeling and identification of soil-tool interaction in automated excavation", IROS):
//!
//! ```text
//! D       = cos(alpha + delta) + sin(alpha + delta) cot(beta + phi)
//! N_gamma = (cot alpha + cot beta) / (2 D)
//! N_c     = (1 + cot beta cot(beta + phi)) / D
//! N_a     = (1 - cot alpha cot(beta + phi)) / D
//! N_q     = (cot alpha + cot beta) / D
//! ```
//!
//! `alpha` is the rake angle of the blade to the direction of travel, `beta` the angle of
//! the failure plane to the surface, `phi` the soil's internal friction angle, `delta` the
//! soil-tool friction angle; `gamma` the bulk density, `c` the cohesion, `c_a` the adhesion,
//! `q` a surcharge on the surface. The soil fails on the plane of least resistance, so
//! `beta` minimises `F` ([`SoilModel::resistance`] searches it by golden section on
//! (1 deg, 89 deg) after a coarse scan). For a smooth vertical wall (`alpha` = 90 deg,
//! `delta` = 0) the factors reduce to Rankine's passive earth pressure,
//! `N_gamma = K_p / 2`, `N_c = 2 sqrt(K_p)` with `K_p = tan^2(45 deg + phi/2)` at
//! `beta = 45 deg - phi/2`: the unit tests check that.
//!
//! # How the plant applies it
//!
//! The FEE is a quasi-static failure load: like Coulomb friction, it is what the soil
//! resists with while the tool moves through it. The excavator applies it at the bucket's
//! cutting edge, against the edge's velocity, regularised like the seal friction:
//!
//! ```text
//! F_soil = -F(d, alpha) tanh(|v| / v_t) v / |v|
//! ```
//!
//! so the soil only ever takes energy out (`F_soil . v <= 0`), holds nothing at standstill
//! (no bearing spring: the soil is not a support in this model) and is smooth at `v = 0`.
//! McKyes' resultant is inclined at `alpha + delta` to the vertical; we keep its magnitude
//! and drop that inclination, because its vertical part would push the bucket down even
//! while the bucket rises, i.e. do work on the machine that a failing soil cannot.
//! `d` is the depth of the edge below the ground shape (a parry3d half-space), `alpha` the
//! angle between the bucket's blade (edge towards the bucket pivot, in the plane of the
//! boom) and the direction of travel, clamped to [`SoilParams::rake_min_deg`,
//! `rake_max_deg`] where the wedge model holds.

use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::HalfSpace;
use serde::{Deserialize, Serialize};

use crate::config::Validator;

/// `[ground]`: the ground surface (shared by the soil force and the collision events).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundParams {
    /// Height of the (flat) ground surface in the world frame, m (the URDF's origin is on
    /// the ground under the swing centre: 0).
    pub height: f64,
    /// World `x` range `[min, max]` (m) where the bucket may be below the ground without a
    /// collision event (the digging zone); elsewhere it is a collision.
    pub dig_zone: [f64; 2],
}

impl Default for GroundParams {
    fn default() -> Self {
        Self {
            height: 0.0,
            dig_zone: [1.5, 5.0],
        }
    }
}

impl GroundParams {
    /// Checks the parameters (field names relative to `[ground]`).
    pub fn validate(&self, v: &mut Validator) {
        v.finite("height", self.height);
        v.finite("dig_zone[0]", self.dig_zone[0]);
        v.finite("dig_zone[1]", self.dig_zone[1]);
        if self.dig_zone.iter().all(|x| x.is_finite()) {
            v.less_than(
                "dig_zone[0]",
                self.dig_zone[0],
                self.dig_zone[1],
                "dig_zone[1]",
            );
        }
    }

    /// The ground as a parry3d shape (a half-space, outward normal `+z`) and its pose.
    pub fn shape(&self) -> (HalfSpace, Pose) {
        (
            HalfSpace::new(Vector::Z),
            Pose::from_translation(Vector::new(0.0, 0.0, self.height)),
        )
    }
}

/// `[soil]`: the soil and the cutting edge. Defaults: a medium loam (estimates within the
/// ranges of McKyes 1985, Tables 4.1-4.3, and Reece 1964); see `plant_models/README.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoilParams {
    /// The soil force acts (false: the ground is only a collision surface).
    pub enabled: bool,
    /// Bulk density `gamma`, kg/m^3.
    pub density: f64,
    /// Cohesion `c`, Pa.
    pub cohesion: f64,
    /// Soil-tool adhesion `c_a`, Pa.
    pub adhesion: f64,
    /// Internal friction angle `phi`, degrees.
    pub internal_friction_deg: f64,
    /// Soil-tool (steel) friction angle `delta`, degrees.
    pub tool_friction_deg: f64,
    /// Surcharge `q` on the surface in front of the blade, Pa.
    pub surcharge: f64,
    /// Cutting width `w`, m (the bucket's: 0.45 m in the URDF).
    pub width: f64,
    /// Smallest rake angle the model is used at, degrees.
    pub rake_min_deg: f64,
    /// Largest rake angle the model is used at, degrees.
    pub rake_max_deg: f64,
    /// Edge speed at which the force reaches tanh(1) = 76 % of the FEE value, m/s.
    pub regularisation_velocity: f64,
    /// Link whose frame origin is the cutting edge.
    pub edge_link: String,
    /// Link whose frame origin is the bucket pivot (the blade runs from the edge towards it).
    pub pivot_link: String,
}

impl Default for SoilParams {
    fn default() -> Self {
        Self {
            enabled: false,
            density: 1700.0,
            cohesion: 5.0e3,
            adhesion: 2.0e3,
            internal_friction_deg: 32.0,
            tool_friction_deg: 20.0,
            surcharge: 0.0,
            width: 0.45,
            rake_min_deg: 10.0,
            rake_max_deg: 90.0,
            regularisation_velocity: 0.02,
            edge_link: "bucket_tip".to_owned(),
            pivot_link: "bucket".to_owned(),
        }
    }
}

impl SoilParams {
    /// Checks the parameters (field names relative to `[soil]`).
    pub fn validate(&self, v: &mut Validator) {
        v.positive("density", self.density);
        v.non_negative("cohesion", self.cohesion);
        v.non_negative("adhesion", self.adhesion);
        v.in_range(
            "internal_friction_deg",
            self.internal_friction_deg,
            0.0,
            60.0,
        );
        v.in_range("tool_friction_deg", self.tool_friction_deg, 0.0, 45.0);
        v.non_negative("surcharge", self.surcharge);
        v.positive("width", self.width);
        v.in_range("rake_min_deg", self.rake_min_deg, 1.0, 90.0);
        v.in_range("rake_max_deg", self.rake_max_deg, 1.0, 120.0);
        if self.rake_min_deg.is_finite() && self.rake_max_deg.is_finite() {
            v.less_than(
                "rake_min_deg",
                self.rake_min_deg,
                self.rake_max_deg,
                "rake_max_deg",
            );
        }
        v.positive("regularisation_velocity", self.regularisation_velocity);
    }
}

/// Reece's equation at one depth and rake: the force and its factors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resistance {
    /// Total force `F`, N (>= 0).
    pub force: f64,
    /// Failure-plane angle that minimises `F`, rad.
    pub beta: f64,
    /// `N_gamma`.
    pub n_gamma: f64,
    /// `N_c`.
    pub n_c: f64,
    /// `N_a`.
    pub n_a: f64,
    /// `N_q`.
    pub n_q: f64,
}

/// The McKyes factors at rake `alpha`, failure plane `beta`, friction angles `phi`, `delta`
/// (rad): `[N_gamma, N_c, N_a, N_q]`, or `None` where the wedge is not in equilibrium
/// (`D <= 0`).
pub fn mckyes_factors(alpha: f64, beta: f64, phi: f64, delta: f64) -> Option<[f64; 4]> {
    let cot = |x: f64| x.cos() / x.sin();
    let d = (alpha + delta).cos() + (alpha + delta).sin() * cot(beta + phi);
    // Written so that a NaN (degenerate angles) also gives None.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(d > 1e-9) || beta + phi >= std::f64::consts::PI {
        return None;
    }
    let (ca, cb, cbp) = (cot(alpha), cot(beta), cot(beta + phi));
    Some([
        (ca + cb) / (2.0 * d),
        (1.0 + cb * cbp) / d,
        (1.0 - ca * cbp) / d,
        (ca + cb) / d,
    ])
}

/// The soil model with its angles in radians. See the [module docs](self).
#[derive(Debug, Clone, PartialEq)]
pub struct SoilModel {
    params: SoilParams,
    phi: f64,
    delta: f64,
    rake: [f64; 2],
}

impl SoilModel {
    /// The model of parameters that passed [`SoilParams::validate`].
    pub fn new(params: &SoilParams) -> Self {
        Self {
            phi: params.internal_friction_deg.to_radians(),
            delta: params.tool_friction_deg.to_radians(),
            rake: [
                params.rake_min_deg.to_radians(),
                params.rake_max_deg.to_radians(),
            ],
            params: params.clone(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &SoilParams {
        &self.params
    }

    /// `alpha` clamped to the rake range the model is used in, rad.
    pub fn clamp_rake(&self, alpha: f64) -> f64 {
        alpha.clamp(self.rake[0], self.rake[1])
    }

    fn total(&self, d: f64, alpha: f64, beta: f64, g: f64) -> Option<(f64, [f64; 4])> {
        let n = mckyes_factors(alpha, beta, self.phi, self.delta)?;
        let p = &self.params;
        let f = p.width
            * (p.density * g * d * d * n[0]
                + p.cohesion * d * n[1]
                + p.adhesion * d * n[2]
                + p.surcharge * d * n[3]);
        Some((f, n))
    }

    /// Reece's force at depth `d` (m) and rake `alpha` (rad, clamped to the model's range)
    /// with gravity `g` (m/s^2), `beta` minimising it. Zero at `d <= 0`.
    pub fn resistance(&self, d: f64, alpha: f64, g: f64) -> Resistance {
        let alpha = self.clamp_rake(alpha);
        let zero = Resistance {
            force: 0.0,
            beta: 0.0,
            n_gamma: 0.0,
            n_c: 0.0,
            n_a: 0.0,
            n_q: 0.0,
        };
        // Written so that a NaN depth also gives no force.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(d > 0.0) {
            return zero;
        }
        let f = |b: f64| self.total(d, alpha, b, g).map_or(f64::INFINITY, |(f, _)| f);
        // coarse scan for the bracket, then golden section (F is unimodal in beta there)
        let (lo, hi) = (1f64.to_radians(), 89f64.to_radians());
        let n = 32;
        let step = (hi - lo) / n as f64;
        let best = (0..=n)
            .map(|i| lo + step * i as f64)
            .min_by(|a, b| f(*a).total_cmp(&f(*b)))
            .expect("non-empty");
        let (mut a, mut b) = ((best - step).max(lo), (best + step).min(hi));
        let r = 0.5 * (5f64.sqrt() - 1.0);
        let (mut x1, mut x2) = (b - r * (b - a), a + r * (b - a));
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..40 {
            if f1 <= f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - r * (b - a);
                f1 = f(x1);
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + r * (b - a);
                f2 = f(x2);
            }
        }
        let beta = 0.5 * (a + b);
        match self.total(d, alpha, beta, g) {
            Some((force, [n_gamma, n_c, n_a, n_q])) => Resistance {
                force: force.max(0.0),
                beta,
                n_gamma,
                n_c,
                n_a,
                n_q,
            },
            None => zero,
        }
    }
}

/// Depth (m, >= 0) of `point` below the ground `shape` at `pose` (parry3d point projection).
pub fn depth_below(shape: &HalfSpace, pose: &Pose, point: Vector) -> f64 {
    let proj = shape.project_point(pose, point, false);
    if proj.is_inside {
        (proj.point - point).length()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_vertical_wall_is_rankine_passive_pressure() {
        // alpha = 90 deg, delta = 0: N_gamma = Kp/2 and N_c = 2 sqrt(Kp) at beta = 45 - phi/2
        for phi_deg in [20.0_f64, 30.0, 40.0] {
            let p = SoilParams {
                internal_friction_deg: phi_deg,
                tool_friction_deg: 0.0,
                cohesion: 0.0,
                adhesion: 0.0,
                rake_max_deg: 90.0,
                ..SoilParams::default()
            };
            let m = SoilModel::new(&p);
            let r = m.resistance(0.3, 90f64.to_radians(), 9.81);
            let kp = (45f64.to_radians() + phi_deg.to_radians() / 2.0)
                .tan()
                .powi(2);
            assert!((r.n_gamma - kp / 2.0).abs() < 1e-6 * kp, "{phi_deg}: {r:?}");
            assert!(
                (r.beta - (45f64 - phi_deg / 2.0).to_radians()).abs() < 1e-4,
                "{phi_deg}: {r:?}"
            );
            assert!(
                (r.n_c - 2.0 * kp.sqrt()).abs() < 1e-6 * kp,
                "{phi_deg}: {r:?}"
            );
            let rankine = 0.5 * p.density * 9.81 * 0.09 * kp * p.width;
            assert!((r.force - rankine).abs() < 1e-6 * rankine);
        }
    }

    #[test]
    fn force_grows_with_depth_and_vanishes_above_ground() {
        let m = SoilModel::new(&SoilParams::default());
        let a = 40f64.to_radians();
        assert_eq!(m.resistance(0.0, a, 9.81).force, 0.0);
        assert_eq!(m.resistance(-0.1, a, 9.81).force, 0.0);
        let f: Vec<f64> = [0.05, 0.1, 0.2, 0.3]
            .iter()
            .map(|&d| m.resistance(d, a, 9.81).force)
            .collect();
        assert!(f.windows(2).all(|w| w[1] > w[0]), "{f:?}");
    }

    #[test]
    fn the_ground_depth_is_the_distance_below_the_plane() {
        let (shape, pose) = GroundParams {
            height: 0.5,
            ..GroundParams::default()
        }
        .shape();
        assert!((depth_below(&shape, &pose, Vector::new(1.0, 2.0, 0.2)) - 0.3).abs() < 1e-12);
        assert_eq!(depth_below(&shape, &pose, Vector::new(1.0, 2.0, 0.7)), 0.0);
    }
}
