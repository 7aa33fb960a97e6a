//! The asymmetric (differential) cylinder: chamber compressibility, cavitation floor,
//! leakage and end-of-stroke stops.
//!
//! # Chamber model (why the state is a volume, not a pressure)
//!
//! Each chamber's state is its *excess volume* `e` (m^3): the volume of oil it holds,
//! measured at tank pressure, minus the chamber's geometric volume. Flows change it and the
//! piston's motion changes it:
//!
//! ```text
//! e1' = Q_1 - A1*x'          e2' = Q_2 + A2*x'
//! ```
//!
//! where `Q_i` is the net flow into chamber `i` (valve, leakage, relief, make-up). The
//! pressure follows from the chamber's hydraulic capacitance `C(x)`:
//!
//! ```text
//! p_free = e / C(x)            C1 = V1(x)/beta + V_h/beta_h,   V1 = V01 + A1*x
//! p      = floor(p_free)       C2 = V2(x)/beta + V_h/beta_h,   V2 = V02 + A2*(L - x)
//! floor(z) = z for z >= w/2,  0 for z <= -w/2,  (z + w/2)^2/(2w) between   (C1)
//! ```
//!
//! For `e > 0` (liquid) this is the usual `p' = beta/V*(Q - V')` (up to the term
//! `p*V'/V`, of relative size `p/beta < 1 %`). For `e < 0` the chamber holds less oil than
//! its volume: the difference is a vapour/air void at the cavitation pressure, which we put
//! at tank pressure, 0 Pa gauge (the bench's sensors read gauge pressure and the make-up
//! check valves of the paper's excavator valve keep the chambers near tank). This is what
//! Amesim and Simscape do with a cavitation option, and it is why we integrate volumes:
//!
//! * the pressure is *never* below zero, by construction (the floor is >= 0), without a
//!   clamp on the state;
//! * mass (volume) is conserved exactly: an over-running load opens a void, and that void
//!   has to be refilled (by the valve or the make-up check valve,
//!   [`AntiCavitationValve`](super::relief::AntiCavitationValve)) before the pressure
//!   rises again, as on a real machine.
//!
//! `w` (`pressure_floor_width`, 10 kPa) only rounds the corner between the void and the
//! liquid: above `w/2 = 5 kPa` the pressure is exactly `e/C`.
//!
//! The effective bulk modulus includes optional hose compliance: `V_h/beta_h` adds the hose
//! wall's expansion per pascal (a hose of volume `V_h` whose wall alone would have bulk
//! modulus `beta_h`, 1/beta_eff = 1/beta + (V_h/V)/beta_h).
//!
//! # Leakage
//!
//! Laminar: internal (across the piston) `Q_int = C_t*(p1 - p2)` from chamber 1 to 2, and
//! external (past the rod seal and to drain) `Q_ext,i = C_e*p_i`.
//!
//! # End stops
//!
//! A stiff spring-damper contact at `x = 0` and `x = L`, the damper ramped in over the first
//! 0.1 mm of penetration so that the force is continuous at contact, and never pulling:
//!
//! ```text
//! F_stop = max(0, k*d + c*min(d/d_r, 1)*d'),   d = penetration
//! ```
//!
//! With `k = 5e8 N/m` the stall force of the cylinder at relief (about 55 kN) compresses
//! the stop by 0.11 mm, and an external pull of twice that by 0.3 mm.
//!
//! # Parameters
//!
//! | field | default | unit | source |
//! |---|---|---|---|
//! | `piston_diameter` | 0.063 | m | Table 1 |
//! | `rod_diameter` | 0.030 | m | Table 1 |
//! | `stroke` | 0.400 | m | Table 1 |
//! | `dead_volume_cap` | 1.5e-4 | m^3 | estimate: 1 m of 1/2" hose (1.27e-4) + valve passages + cylinder end |
//! | `dead_volume_rod` | 1.5e-4 | m^3 | estimate, as above |
//! | `bulk_modulus` | 1.7e9 | Pa | Table 1 |
//! | `hose_volume` | 1.27e-4 | m^3 | estimate: the part of each dead volume that is hose |
//! | `hose_bulk_modulus` | none (rigid) | Pa | optional; ~1e9 for a 2-wire hose |
//! | `internal_leakage` | 2e-14 | m^3/(s*Pa) | estimate: 0.012 L/min at 10 MPa, a healthy piston seal |
//! | `external_leakage` | 0 | m^3/(s*Pa) | healthy rod seal |
//! | `pressure_floor_width` | 1e4 | Pa | numerical, corner of the cavitation floor |
//! | `end_stop.stiffness` | 5e8 | N/m | estimate, steel stop + trapped oil |
//! | `end_stop.damping` | 1.2e6 | N*s/m | estimate, contact damping ratio ~0.9 with 833 kg (a stop plus the cylinder's end cushion) |
//! | `end_stop.damping_ramp` | 1e-4 | m | numerical |

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use super::orifice::{WithSlope, floor, floor_inverse};
use crate::config::Validator;

/// Cylinder parameters (`[cylinder]` in a parameter file). See the [module docs](self).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CylinderParams {
    /// Piston (bore) diameter, m.
    pub piston_diameter: f64,
    /// Rod diameter, m.
    pub rod_diameter: f64,
    /// Stroke, m.
    pub stroke: f64,
    /// Cap-side volume at full retraction (hose, passages, cylinder end), m^3.
    pub dead_volume_cap: f64,
    /// Rod-side volume at full extension, m^3.
    pub dead_volume_rod: f64,
    /// Oil bulk modulus, Pa.
    pub bulk_modulus: f64,
    /// Hose part of each dead volume, m^3 (only used with `hose_bulk_modulus`).
    pub hose_volume: f64,
    /// Bulk modulus equivalent of the hose wall's compliance, Pa; absent = rigid lines.
    pub hose_bulk_modulus: Option<f64>,
    /// Internal (cross-piston) leakage conductance, m^3/(s*Pa).
    pub internal_leakage: f64,
    /// External leakage conductance of each chamber to drain, m^3/(s*Pa).
    pub external_leakage: f64,
    /// Corner width of the smooth cavitation floor, Pa.
    pub pressure_floor_width: f64,
    /// End-of-stroke stops.
    pub end_stop: EndStopParams,
}

impl Default for CylinderParams {
    fn default() -> Self {
        Self {
            piston_diameter: 0.063,
            rod_diameter: 0.030,
            stroke: 0.400,
            dead_volume_cap: 1.5e-4,
            dead_volume_rod: 1.5e-4,
            bulk_modulus: 1.7e9,
            hose_volume: 1.27e-4,
            hose_bulk_modulus: None,
            internal_leakage: 2e-14,
            external_leakage: 0.0,
            pressure_floor_width: 1e4,
            end_stop: EndStopParams::default(),
        }
    }
}

/// End-stop contact parameters (`[cylinder.end_stop]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EndStopParams {
    /// Contact stiffness, N/m.
    pub stiffness: f64,
    /// Contact damping, N*s/m.
    pub damping: f64,
    /// Penetration over which the damping ramps in, m.
    pub damping_ramp: f64,
}

impl Default for EndStopParams {
    fn default() -> Self {
        Self {
            stiffness: 5e8,
            damping: 1.2e6,
            damping_ramp: 1e-4,
        }
    }
}

impl CylinderParams {
    /// Checks the parameters (field names relative to the caller's section).
    pub fn validate(&self, v: &mut Validator) {
        v.positive("piston_diameter", self.piston_diameter);
        v.positive("rod_diameter", self.rod_diameter);
        if self.piston_diameter.is_finite()
            && self.piston_diameter > 0.0
            && self.rod_diameter.is_finite()
        {
            v.less_than(
                "rod_diameter",
                self.rod_diameter,
                self.piston_diameter,
                "piston_diameter",
            );
        }
        v.positive("stroke", self.stroke);
        v.positive("dead_volume_cap", self.dead_volume_cap);
        v.positive("dead_volume_rod", self.dead_volume_rod);
        v.positive("bulk_modulus", self.bulk_modulus);
        v.non_negative("hose_volume", self.hose_volume);
        if let Some(b) = self.hose_bulk_modulus {
            v.positive("hose_bulk_modulus", b);
            for (field, dv) in [
                ("dead_volume_cap", self.dead_volume_cap),
                ("dead_volume_rod", self.dead_volume_rod),
            ] {
                if self.hose_volume > dv {
                    v.fail(
                        "hose_volume",
                        format!("must be <= {field} ({dv}), got {}", self.hose_volume),
                    );
                }
            }
        }
        v.non_negative("internal_leakage", self.internal_leakage);
        v.non_negative("external_leakage", self.external_leakage);
        v.positive("pressure_floor_width", self.pressure_floor_width);
        v.section("end_stop", |v| {
            v.positive("stiffness", self.end_stop.stiffness);
            v.non_negative("damping", self.end_stop.damping);
            v.positive("damping_ramp", self.end_stop.damping_ramp);
        });
    }
}

/// One chamber's pressure and its partial derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChamberPressure {
    /// Pressure (>= 0), Pa.
    pub p: f64,
    /// "Free" pressure `e/C` (negative when the chamber holds a void), Pa.
    pub p_free: f64,
    /// Capacitance `C`, m^3/Pa.
    pub capacitance: f64,
    /// dp/de, Pa/m^3.
    pub dp_de: f64,
    /// dp/dx (through the volume), Pa/m.
    pub dp_dx: f64,
    /// d(p_free)/de = 1/C, Pa/m^3.
    pub dpf_de: f64,
    /// d(p_free)/dx, Pa/m.
    pub dpf_dx: f64,
}

/// End-stop force on the rod (positive: pushing towards extension) and its slopes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StopForce {
    /// Force, N.
    pub force: f64,
    /// dF/dx, N/m.
    pub df_dx: f64,
    /// dF/dv, N*s/m.
    pub df_dv: f64,
}

/// Geometry and chamber laws of a validated cylinder.
#[derive(Debug, Clone, PartialEq)]
pub struct Cylinder {
    a1: f64,
    a2: f64,
    stroke: f64,
    v01: f64,
    v02: f64,
    beta: f64,
    c_hose: f64,
    /// Internal leakage conductance, m^3/(s*Pa).
    pub(crate) ct: f64,
    /// External leakage conductance, m^3/(s*Pa).
    pub(crate) ce: f64,
    w: f64,
    stop: EndStopParams,
}

impl Cylinder {
    /// A cylinder from validated parameters.
    pub fn new(p: &CylinderParams) -> Self {
        let a1 = PI / 4.0 * p.piston_diameter * p.piston_diameter;
        let a2 = a1 - PI / 4.0 * p.rod_diameter * p.rod_diameter;
        Self {
            a1,
            a2,
            stroke: p.stroke,
            v01: p.dead_volume_cap,
            v02: p.dead_volume_rod,
            beta: p.bulk_modulus,
            c_hose: p.hose_bulk_modulus.map_or(0.0, |b| p.hose_volume / b),
            ct: p.internal_leakage,
            ce: p.external_leakage,
            w: p.pressure_floor_width,
            stop: p.end_stop.clone(),
        }
    }

    /// Piston area A1, m^2.
    pub fn cap_area(&self) -> f64 {
        self.a1
    }

    /// Annulus area A2, m^2.
    pub fn rod_area(&self) -> f64 {
        self.a2
    }

    /// Stroke L, m.
    pub fn stroke(&self) -> f64 {
        self.stroke
    }

    /// Oil bulk modulus, Pa.
    pub fn bulk_modulus(&self) -> f64 {
        self.beta
    }

    /// Chamber volumes `[V1, V2]` at rod position `x`, m^3 (floored at 1 % of the dead
    /// volume so that a rod driven deep into a stop cannot produce a zero volume).
    #[inline]
    pub fn volumes(&self, x: f64) -> [f64; 2] {
        [
            (self.v01 + self.a1 * x).max(0.01 * self.v01),
            (self.v02 + self.a2 * (self.stroke - x)).max(0.01 * self.v02),
        ]
    }

    /// Chamber capacitances `[C1, C2]` at `x`, m^3/Pa.
    #[inline]
    pub fn capacitances(&self, x: f64) -> [f64; 2] {
        let v = self.volumes(x);
        [
            v[0] / self.beta + self.c_hose,
            v[1] / self.beta + self.c_hose,
        ]
    }

    /// Pressure of chamber `side` (0 cap, 1 rod) holding excess volume `e` at rod position `x`.
    #[inline]
    pub fn pressure(&self, side: usize, e: f64, x: f64) -> ChamberPressure {
        let c = if side == 0 {
            (self.v01 + self.a1 * x).max(0.01 * self.v01) / self.beta + self.c_hose
        } else {
            (self.v02 + self.a2 * (self.stroke - x)).max(0.01 * self.v02) / self.beta + self.c_hose
        };
        let dc_dx = if side == 0 {
            self.a1 / self.beta
        } else {
            -self.a2 / self.beta
        };
        let inv_c = 1.0 / c;
        let p_free = e * inv_c;
        let fl = floor(p_free, self.w);
        let dpf_dx = -p_free * dc_dx * inv_c;
        ChamberPressure {
            p: fl.value,
            p_free,
            capacitance: c,
            dp_de: fl.slope * inv_c,
            dp_dx: fl.slope * dpf_dx,
            dpf_de: inv_c,
            dpf_dx,
        }
    }

    /// The excess volume that gives pressure `p` (>= 0) in chamber `side` at `x`.
    pub fn excess_volume_for(&self, side: usize, p: f64, x: f64) -> f64 {
        let c = self.capacitances(x)[side];
        floor_inverse(p, self.w) * c
    }

    /// End-stop force at rod position `x` and velocity `v`.
    #[inline]
    pub fn stop_force(&self, x: f64, v: f64) -> StopForce {
        let mut out = StopForce::default();
        // retracted stop at x = 0: penetration -x, pushes towards +x
        if x < 0.0 {
            let c = self.contact(-x, -v);
            out.force += c.force;
            out.df_dx -= c.df_dx;
            out.df_dv -= c.df_dv;
        }
        // extended stop at x = L: penetration x - L, pushes towards -x
        if x > self.stroke {
            let c = self.contact(x - self.stroke, v);
            out.force -= c.force;
            out.df_dx -= c.df_dx;
            out.df_dv -= c.df_dv;
        }
        out
    }

    /// Contact force for penetration `d` > 0 and penetration rate `dd`, with slopes
    /// with respect to `d` and `dd`.
    #[inline]
    fn contact(&self, d: f64, dd: f64) -> StopForce {
        let s = &self.stop;
        let (ramp, dramp) = if d < s.damping_ramp {
            (d / s.damping_ramp, 1.0 / s.damping_ramp)
        } else {
            (1.0, 0.0)
        };
        let f = s.stiffness * d + s.damping * ramp * dd;
        if f <= 0.0 {
            return StopForce::default();
        }
        StopForce {
            force: f,
            df_dx: s.stiffness + s.damping * dramp * dd,
            df_dv: s.damping * ramp,
        }
    }

    /// Leakage flows out of chamber 1 into chamber 2 (internal) and out of each chamber to
    /// drain (external), with `extra` conductances added (leakage faults).
    #[inline]
    pub fn leakage(&self, p1: f64, p2: f64, extra_ct: f64, extra_ce: f64) -> Leakage {
        let ct = self.ct + extra_ct;
        let ce = self.ce + extra_ce;
        Leakage {
            internal: WithSlope {
                value: ct * (p1 - p2),
                slope: ct,
            },
            external: [ce * p1, ce * p2],
            external_slope: ce,
        }
    }
}

/// Leakage flows. See [`Cylinder::leakage`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leakage {
    /// Chamber 1 -> chamber 2, m^3/s, with its slope d/d(p1) (= -d/d(p2)).
    pub internal: WithSlope,
    /// Chamber i -> drain, m^3/s.
    pub external: [f64; 2],
    /// d(external_i)/d(p_i), m^3/(s*Pa).
    pub external_slope: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn areas_of_the_paper_cylinder() {
        let c = Cylinder::new(&CylinderParams::default());
        assert!((c.cap_area() - 3.117_245e-3).abs() < 1e-8);
        assert!((c.rod_area() - 2.410_387e-3).abs() < 1e-8);
    }

    #[test]
    fn pressure_is_never_negative_and_inverts() {
        let c = Cylinder::new(&CylinderParams::default());
        for &p in &[1e4, 1e5, 5e6, 2e7] {
            let e = c.excess_volume_for(0, p, 0.2);
            let back = c.pressure(0, e, 0.2).p;
            assert!((back - p).abs() < 1e-6 * (p + 1e4), "{p} -> {back}");
        }
        // zero asked: a just-full chamber, no void to speak of
        assert!(c.excess_volume_for(0, 0.0, 0.2).abs() < 1e-8);
        assert_eq!(c.pressure(0, c.excess_volume_for(0, 0.0, 0.2), 0.2).p, 0.0);
        let void = c.pressure(0, -1e-5, 0.2);
        assert_eq!(void.p, 0.0);
        assert!(void.p_free < -1e6);
    }

    #[test]
    fn pressure_partials_match_finite_differences() {
        let c = Cylinder::new(&CylinderParams {
            hose_bulk_modulus: Some(1e9),
            ..CylinderParams::default()
        });
        for side in 0..2 {
            for &(e, x) in &[(3e-6, 0.1), (1e-9, 0.3), (-2e-9, 0.2)] {
                let p = c.pressure(side, e, x);
                let he = 1e-12;
                let fd_e =
                    (c.pressure(side, e + he, x).p - c.pressure(side, e - he, x).p) / (2.0 * he);
                let hx = 1e-6;
                let fd_x =
                    (c.pressure(side, e, x + hx).p - c.pressure(side, e, x - hx).p) / (2.0 * hx);
                assert!(
                    (fd_e - p.dp_de).abs() < 1e-5 * p.dp_de.abs(),
                    "{fd_e} {}",
                    p.dp_de
                );
                assert!(
                    (fd_x - p.dp_dx).abs() < 1e-4 * p.dp_dx.abs() + 1e-3,
                    "{fd_x} {}",
                    p.dp_dx
                );
            }
        }
    }

    #[test]
    fn stops_push_back_and_never_pull() {
        let c = Cylinder::new(&CylinderParams::default());
        assert_eq!(c.stop_force(0.2, 1.0).force, 0.0);
        assert!(c.stop_force(-1e-3, 0.0).force > 0.0);
        assert!(c.stop_force(0.401, 0.0).force < 0.0);
        // leaving the stop fast: damper would pull, clamped to zero
        assert_eq!(c.stop_force(-1e-6, 1.0).force, 0.0);
    }
}
