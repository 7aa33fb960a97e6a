//! The plant model the sliding-mode controller is configured with, and the model terms
//! `g3`, `f` and `x3` it computes from the *measured* position, velocity and pressures
//! (Tao et al. 2025, eqs. 1-16; `docs/paper.md`, "The paper, digested" 3).
//!
//! Why a controller-side model and not `plant_models`: the controller knows only what a
//! commissioning engineer would type into it (data-sheet numbers and an identified mass),
//! never the emulator's internals; a mismatch between the two is exactly the "parameter
//! uncertainty" the observer must absorb. This crate therefore does not depend on
//! `plant_models`; its defaults are chosen to agree with the bench_cylinder defaults.
//!
//! # Equations
//!
//! Chain of integrators `x1' = x2, x2' = x3, x3' = g3 u + f + d` with
//!
//! ```text
//! A1 = pi D^2/4, A2 = pi (D^2 - d^2)/4
//! V1 = V01 + A1 x1,  V2 = V02 - A2 x1          (x1 clamped to [0, stroke])
//! R1 = s(u) sqrt(Ps - P1) + s(-u) sqrt(P1 - Pr)
//! R2 = s(u) sqrt(P2 - Pr) + s(-u) sqrt(Ps - P2)  (s(u) = 1 for u >= 0; roots of max(0, .))
//! g3 = (A1 R1/V1 + A2 R2/V2) kq k_i beta / m                     [m/s^3 per V]
//! fc = -(A1^2/V1 + A2^2/V2) beta x2 / m
//! fu =  (A1/V1 + A2/V2) (P1 - P2) beta / m
//! f  = fc - Ct fu                                                [m/s^3]
//! x3 = (A1 P1 - A2 P2) / m                                       [m/s^2]
//! ```
//!
//! which is `x3' = (A1 P1' - A2 P2')/m` with the pressure equations of section 3 and the
//! valve flows `Q_i = kq k_i u R_i`. `x3` is read with the `/m` (`docs/paper.md`, "The
//! paper, digested" 3: the print omits it, which would make `x3` a force and `x2' = x3`
//! dimensionally wrong). Friction, load force and weight are not in `x3`: they are part of
//! the disturbance the paper lumps into `d` (and which the NNDO estimates).
//!
//! The position origin is the plant's: `x1 = 0` fully retracted, so `V01` is the cap-side
//! dead volume and `V02 = dead_volume_rod + A2 stroke` the rod-side volume at `x1 = 0`.
//! Measured pressures outside `[Pr, Ps]` (load peaks, relief, sensor noise) make a root
//! argument negative: it is clamped to 0 (that edge passes no flow), never NaN.
//!
//! # Parameters (`[model]` in a gains file)
//!
//! | field | default | unit | source |
//! |---|---|---|---|
//! | `piston_diameter` | 0.063 | m | Table 1 |
//! | `rod_diameter` | 0.030 | m | Table 1 |
//! | `stroke` | 0.400 | m | Table 1 |
//! | `dead_volume_cap` | 1.5e-4 | m^3 | `V01`: the plant team's estimate (hose, passages) |
//! | `dead_volume_rod` | 1.5e-4 | m^3 | rod-side dead volume; `V02 = this + A2 stroke` |
//! | `bulk_modulus` | 1.7e9 | Pa | Table 1 |
//! | `moving_mass` | 833 | kg | effective mass reflected to the rod, chosen by the plant team so the hydraulic mode is the paper's identified 33.5 Hz (G2, `docs/paper.md`, "The paper, digested" 8); Table 1's 40 kg is the rod alone |
//! | `viscous_friction` | 9000 | N s/m | `B`: plant team's choice for G2's damping; used by [`PlantModel::hydraulic_mode`], and in `x3` and `f` only with `model_forces` (`crate::smbc`; otherwise friction is part of `d`) |
//! | `weight` | 981 | N | `G` along the rod, + pushes the rod in: the plant team's estimate (100 kg); in `x3` only with `model_forces` |
//! | `leakage` | 2e-14 | m^3/(s Pa) | `Ct`, plant team's estimate (0.012 L/min at 10 MPa) |
//! | `kq` | 2.38886e-5 | m^2/(s sqrt(Pa)) | Table 1's 85 L/min at full opening and 10 MPa per edge: `85/60000 / (k_i 10 V sqrt(1e7))` |
//! | `k_i` | 1.87532e-3 | m/V | spool travel per volt: 30 mA/V amplifier (Table 1) x 0.06251 m/A (G1's DC gain 22.21/355.3) |
//! | `supply_pressure` | 15e6 | Pa | Table 1 |
//! | `return_pressure` | 0 | Pa | Table 1 |
//!
//! With these defaults, at mid-stroke with both chambers at `Ps/2`, `g3 = 1964 m/s^3 per
//! V` and `f = -44 400 x2` (the undamped hydraulic mode `wh^2`, 210.7 rad/s).

use serde::{Deserialize, Serialize};

use crate::gains::{GainsError, check_finite, check_non_negative, check_positive};

/// Which orifice branch of the valve model is active: `s(u)` in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FlowBranch {
    /// `u >= 0`: P->A, B->T (extending).
    #[default]
    Extend,
    /// `u < 0`: P->B, A->T (retracting).
    Retract,
}

impl FlowBranch {
    /// The branch for a command of this sign (`u = 0` is [`FlowBranch::Extend`], the
    /// paper's `s(0) = 1`; its `g3 u` is 0 either way).
    pub fn of(u: f64) -> Self {
        if u >= 0.0 {
            Self::Extend
        } else {
            Self::Retract
        }
    }
}

/// The controller's model of the valve and cylinder. See the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantModel {
    /// Piston (bore) diameter, m.
    pub piston_diameter: f64,
    /// Rod diameter, m.
    pub rod_diameter: f64,
    /// Stroke, m.
    pub stroke: f64,
    /// Cap-side volume at full retraction `V01`, m^3.
    pub dead_volume_cap: f64,
    /// Rod-side volume at full extension, m^3.
    pub dead_volume_rod: f64,
    /// Oil bulk modulus `beta`, Pa.
    pub bulk_modulus: f64,
    /// Effective moving mass `m`, kg.
    pub moving_mass: f64,
    /// Viscous friction `B`, N s/m ([`PlantModel::hydraulic_mode`], and
    /// [`PlantModel::modelled_force`]).
    pub viscous_friction: f64,
    /// Weight `G` along the rod, N, positive pushing the rod in
    /// ([`PlantModel::modelled_force`]).
    pub weight: f64,
    /// Internal leakage coefficient `Ct`, m^3/(s Pa).
    pub leakage: f64,
    /// Orifice flow coefficient `kq = Cd w sqrt(2/rho)`, m^2/(s sqrt(Pa)).
    pub kq: f64,
    /// Valve gain `k_i`: spool displacement per volt of command, m/V.
    pub k_i: f64,
    /// Supply pressure `Ps`, Pa.
    pub supply_pressure: f64,
    /// Return pressure `Pr`, Pa.
    pub return_pressure: f64,
}

impl Default for PlantModel {
    fn default() -> Self {
        let k_i = 0.030 * (22.21 / 355.3);
        Self {
            piston_diameter: 0.063,
            rod_diameter: 0.030,
            stroke: 0.400,
            dead_volume_cap: 1.5e-4,
            dead_volume_rod: 1.5e-4,
            bulk_modulus: 1.7e9,
            moving_mass: 833.0,
            viscous_friction: 9000.0,
            weight: 981.0,
            leakage: 2e-14,
            kq: (85.0 / 60_000.0) / (k_i * 10.0 * 1e7f64.sqrt()),
            k_i,
            supply_pressure: 15e6,
            return_pressure: 0.0,
        }
    }
}

/// The model terms at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModelTerms {
    /// `g3` on the extending branch (`u >= 0`), m/s^3 per V.
    pub g3_extend: f64,
    /// `g3` on the retracting branch (`u < 0`), m/s^3 per V.
    pub g3_retract: f64,
    /// Drift `f`, m/s^3.
    pub f: f64,
    /// Hydraulic acceleration `x3`, m/s^2.
    pub x3: f64,
}

impl ModelTerms {
    /// `g3` on the given branch.
    pub fn g3(&self, branch: FlowBranch) -> f64 {
        match branch {
            FlowBranch::Extend => self.g3_extend,
            FlowBranch::Retract => self.g3_retract,
        }
    }
}

fn root(x: f64) -> f64 {
    x.max(0.0).sqrt()
}

impl PlantModel {
    /// Checks every field (positive, or non-negative for leakage, friction and `Pr`; `Pr <
    /// Ps`; rod thinner than the piston). Errors name the field as `model.<field>`.
    pub fn validate(&self) -> Result<(), GainsError> {
        check_positive("model.piston_diameter", self.piston_diameter)?;
        check_positive("model.rod_diameter", self.rod_diameter)?;
        if self.rod_diameter >= self.piston_diameter {
            return Err(GainsError::invalid(
                "model.rod_diameter",
                self.rod_diameter,
                "must be smaller than model.piston_diameter",
            ));
        }
        check_positive("model.stroke", self.stroke)?;
        check_positive("model.dead_volume_cap", self.dead_volume_cap)?;
        check_positive("model.dead_volume_rod", self.dead_volume_rod)?;
        check_positive("model.bulk_modulus", self.bulk_modulus)?;
        check_positive("model.moving_mass", self.moving_mass)?;
        check_non_negative("model.viscous_friction", self.viscous_friction)?;
        check_finite("model.weight", self.weight)?;
        check_non_negative("model.leakage", self.leakage)?;
        check_positive("model.kq", self.kq)?;
        check_positive("model.k_i", self.k_i)?;
        check_positive("model.supply_pressure", self.supply_pressure)?;
        check_non_negative("model.return_pressure", self.return_pressure)?;
        if self.return_pressure >= self.supply_pressure {
            return Err(GainsError::invalid(
                "model.return_pressure",
                self.return_pressure,
                "must be below model.supply_pressure",
            ));
        }
        Ok(())
    }

    /// Piston area `A1`, m^2.
    pub fn a1(&self) -> f64 {
        std::f64::consts::PI * self.piston_diameter.powi(2) / 4.0
    }

    /// Annulus area `A2`, m^2.
    pub fn a2(&self) -> f64 {
        std::f64::consts::PI * (self.piston_diameter.powi(2) - self.rod_diameter.powi(2)) / 4.0
    }

    /// `V01`, m^3: cap-side volume at `x1 = 0`.
    pub fn v01(&self) -> f64 {
        self.dead_volume_cap
    }

    /// `V02`, m^3: rod-side volume at `x1 = 0`.
    pub fn v02(&self) -> f64 {
        self.dead_volume_rod + self.a2() * self.stroke
    }

    /// Chamber volumes `(V1, V2)` at position `x` (clamped to the stroke), m^3.
    pub fn volumes(&self, x: f64) -> (f64, f64) {
        let x = x.clamp(0.0, self.stroke);
        (self.v01() + self.a1() * x, self.v02() - self.a2() * x)
    }

    /// Hydraulic acceleration `x3 = (A1 P1 - A2 P2)/m`, m/s^2.
    pub fn x3(&self, p1: f64, p2: f64) -> f64 {
        (self.a1() * p1 - self.a2() * p2) / self.moving_mass
    }

    /// The rod forces the paper's velocity equation models besides the pressures and the
    /// external load, `B x2 + G` (N, positive pushing the rod in): `x2' = (A1 P1 - A2 P2 -
    /// B x2 - F_L - G)/m` (`docs/paper.md`, "The paper, digested" 3).
    pub fn modelled_force(&self, x2: f64) -> f64 {
        self.viscous_friction * x2 + self.weight
    }

    /// Input gain `g3(x, P1, P2, s(u))`, m/s^3 per V; always `>= 0`, 0 only when the active
    /// branch's both pressure drops vanish.
    pub fn g3(&self, x: f64, p1: f64, p2: f64, branch: FlowBranch) -> f64 {
        let (v1, v2) = self.volumes(x);
        let (ps, pr) = (self.supply_pressure, self.return_pressure);
        let (r1, r2) = match branch {
            FlowBranch::Extend => (root(ps - p1), root(p2 - pr)),
            FlowBranch::Retract => (root(p1 - pr), root(ps - p2)),
        };
        (self.a1() * r1 / v1 + self.a2() * r2 / v2) * self.kq * self.k_i * self.bulk_modulus
            / self.moving_mass
    }

    /// Drift `f(x, x2, P1, P2) = fc - Ct fu`, m/s^3.
    pub fn f(&self, x: f64, x2: f64, p1: f64, p2: f64) -> f64 {
        let (v1, v2) = self.volumes(x);
        let (a1, a2) = (self.a1(), self.a2());
        let bm = self.bulk_modulus / self.moving_mass;
        let fc = -(a1 * a1 / v1 + a2 * a2 / v2) * bm * x2;
        let fu = (a1 / v1 + a2 / v2) * (p1 - p2) * bm;
        fc - self.leakage * fu
    }

    /// All terms at one sample.
    pub fn terms(&self, x: f64, x2: f64, p1: f64, p2: f64) -> ModelTerms {
        ModelTerms {
            g3_extend: self.g3(x, p1, p2, FlowBranch::Extend),
            g3_retract: self.g3(x, p1, p2, FlowBranch::Retract),
            f: self.f(x, x2, p1, p2),
            x3: self.x3(p1, p2),
        }
    }

    /// `g3` at mid-stroke with both chambers at `(Ps + Pr)/2`: the reference value for the
    /// `g3` floor (see [`crate::smbc`]) and for scaling the observer.
    pub fn g3_nominal(&self) -> f64 {
        let p = 0.5 * (self.supply_pressure + self.return_pressure);
        self.g3(0.5 * self.stroke, p, p, FlowBranch::Extend)
    }

    /// Undamped hydraulic natural frequency `wh = sqrt(beta (A1^2/V1 + A2^2/V2)/m)` at `x`,
    /// rad/s, and the damping ratio the viscous friction alone gives it, `B/(2 m wh)`.
    pub fn hydraulic_mode(&self, x: f64) -> (f64, f64) {
        let (v1, v2) = self.volumes(x);
        let (a1, a2) = (self.a1(), self.a2());
        let k = self.bulk_modulus * (a1 * a1 / v1 + a2 * a2 / v2);
        let wh = (k / self.moving_mass).sqrt();
        (wh, self.viscous_friction / (2.0 * self.moving_mass * wh))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_reproduce_the_identified_mode() {
        let m = PlantModel::default();
        m.validate().unwrap();
        let (wh, _) = m.hydraulic_mode(0.2);
        assert!((wh - 210.7).abs() < 0.5, "wh = {wh}");
        assert!((m.g3_nominal() - 1964.0).abs() < 5.0, "{}", m.g3_nominal());
        assert!((m.f(0.2, 1.0, 0.0, 0.0) + wh * wh).abs() < 1e-6);
    }

    #[test]
    fn pressures_outside_the_supply_range_are_finite() {
        let m = PlantModel::default();
        for (p1, p2) in [(20e6, -1e5), (-1e5, 20e6), (15e6, 0.0), (0.0, 15e6)] {
            for b in [FlowBranch::Extend, FlowBranch::Retract] {
                let g = m.g3(0.5, p1, p2, b);
                assert!(g.is_finite() && g >= 0.0);
            }
        }
        assert_eq!(m.g3(0.2, 15e6, 0.0, FlowBranch::Extend), 0.0);
        assert_eq!(m.g3(0.2, 0.0, 15e6, FlowBranch::Retract), 0.0);
    }
}
