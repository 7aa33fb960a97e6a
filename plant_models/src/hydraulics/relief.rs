//! Port relief valves and anti-cavitation (make-up) check valves, one of each per chamber.
//!
//! # Relief
//!
//! A direct-acting relief from the chamber to tank with a linear pressure-flow
//! characteristic above its cracking pressure, rounded over `w_r` so the flow is C1 and
//! exactly zero below cracking ([`ramp`]):
//!
//! ```text
//! Q_rv(p) = K_rv * ramp(p - p_crack, w_r),   K_rv = Q_rated / (dp_override - w_r/2)
//! ```
//!
//! It protects the chambers from pressure intensification (an annulus side driven by the
//! cap side reaches `A1/A2 = 1.29` times supply) and from external loads pushing against a
//! closed valve. Excavator port reliefs sit above the main relief; the main relief is the
//! ideal 15 MPa supply here, so the port reliefs crack at 17.5 MPa.
//!
//! # Make-up (anti-cavitation) check valve
//!
//! When a chamber holds a void (see [`cylinder`](super::cylinder)), the make-up check valve
//! from the tank line opens and refills it. Inside a void the only meaningful measure of
//! the deficit is the void volume `-e`, expressed here through the free pressure
//! `p_free = e/C < 0`; the check flow is
//!
//! ```text
//! Q_ac = K_ac * ramp(-p_free, w)        (into the chamber, from tank)
//! ```
//!
//! so a void of volume `V_void` refills at `V_void / tau` with `tau = C/K_ac` (4.5 ms at
//! mid-stroke with the default `K_ac`): fast against the 2 ms control period, slow
//! enough to be resolved by the integrator. While the chamber is full (`p_free >= 0`) the
//! valve is closed, exactly. The flow is drawn from tank, so the volume balance stays exact.
//!
//! | field | default | unit | source |
//! |---|---|---|---|
//! | `relief.cracking_pressure` | 17.5e6 | Pa | estimate: port relief ~15 % above the 15 MPa supply (Table 1) |
//! | `relief.rated_flow` | 1.41667e-3 (85 L/min) | m^3/s | estimate: sized for the valve's rated flow |
//! | `relief.override_pressure` | 2e6 | Pa | estimate: pressure rise from cracking to rated flow |
//! | `relief.smoothing` | 5e4 | Pa | numerical |
//! | `anti_cavitation.conductance` | 1e-10 | m^3/(s*Pa) | estimate, refill time constant ~5 ms |

use serde::{Deserialize, Serialize};

use super::orifice::{WithSlope, ramp};
use crate::config::Validator;

/// Relief valve parameters (`[relief]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReliefParams {
    /// Cracking pressure, Pa.
    pub cracking_pressure: f64,
    /// Flow at `cracking_pressure + override_pressure`, m^3/s.
    pub rated_flow: f64,
    /// Pressure rise above cracking at rated flow, Pa.
    pub override_pressure: f64,
    /// Corner width of the opening characteristic, Pa.
    pub smoothing: f64,
}

impl Default for ReliefParams {
    fn default() -> Self {
        Self {
            cracking_pressure: 17.5e6,
            rated_flow: 85.0 / 60_000.0,
            override_pressure: 2e6,
            smoothing: 5e4,
        }
    }
}

impl ReliefParams {
    /// Checks the parameters (field names relative to the caller's section).
    pub fn validate(&self, v: &mut Validator) {
        v.positive("cracking_pressure", self.cracking_pressure);
        v.positive("rated_flow", self.rated_flow);
        v.positive("override_pressure", self.override_pressure);
        v.positive("smoothing", self.smoothing);
        if self.smoothing.is_finite() && self.override_pressure.is_finite() {
            v.less_than(
                "smoothing",
                self.smoothing,
                self.override_pressure,
                "override_pressure",
            );
        }
    }
}

/// A relief valve from a chamber to tank.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReliefValve {
    p_crack: f64,
    k: f64,
    w: f64,
}

impl ReliefValve {
    /// A relief valve from validated parameters.
    pub fn new(p: &ReliefParams) -> Self {
        Self {
            p_crack: p.cracking_pressure,
            // the ramp is x - w/2 above its corner: rated flow exact at the override
            k: p.rated_flow / (p.override_pressure - 0.5 * p.smoothing),
            w: p.smoothing,
        }
    }

    /// Cracking pressure, Pa.
    pub fn cracking_pressure(&self) -> f64 {
        self.p_crack
    }

    /// Flow out of the chamber at chamber pressure `p` (Pa, tank at 0), with dQ/dp.
    #[inline]
    pub fn flow(&self, p: f64) -> WithSlope {
        let o = ramp(p - self.p_crack, self.w);
        WithSlope {
            value: self.k * o.value,
            slope: self.k * o.slope,
        }
    }
}

/// Anti-cavitation check valve parameters (`[anti_cavitation]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AntiCavitationParams {
    /// Make-up conductance, m^3/(s*Pa) of free-pressure deficit (0 disables the valve).
    pub conductance: f64,
}

impl Default for AntiCavitationParams {
    fn default() -> Self {
        Self { conductance: 1e-10 }
    }
}

impl AntiCavitationParams {
    /// Checks the parameters (field names relative to the caller's section).
    pub fn validate(&self, v: &mut Validator) {
        v.non_negative("conductance", self.conductance);
    }
}

/// The make-up check valve of one chamber.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntiCavitationValve {
    k: f64,
    w: f64,
}

impl AntiCavitationValve {
    /// A make-up valve; `w` is the chamber's pressure-floor width (Pa).
    pub fn new(p: &AntiCavitationParams, w: f64) -> Self {
        Self {
            k: p.conductance,
            w,
        }
    }

    /// Flow into the chamber for a free pressure `p_free` (Pa), with dQ/d(p_free).
    #[inline]
    pub fn flow(&self, p_free: f64) -> WithSlope {
        let o = ramp(-p_free, self.w);
        WithSlope {
            value: self.k * o.value,
            slope: -self.k * o.slope,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relief_rated_point_and_closed_below_cracking() {
        let r = ReliefValve::new(&ReliefParams::default());
        let q = r.flow(19.5e6).value;
        assert!((q - 85.0 / 60_000.0).abs() / q < 1e-3);
        assert_eq!(r.flow(17.4e6).value, 0.0);
    }

    #[test]
    fn make_up_only_in_void() {
        let a = AntiCavitationValve::new(&AntiCavitationParams::default(), 1e4);
        assert_eq!(a.flow(1.0).value, 0.0);
        assert!((a.flow(-1e7).value - 1e-3).abs() < 1e-6);
    }
}
