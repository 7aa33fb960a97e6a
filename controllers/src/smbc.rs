//! The sliding-mode backstepping controller (SMBC) of Tao et al. (2025), eqs. 17-29
//! (`shared/paper.md` section 4), exactly as published, plus an optional boundary layer.
//!
//! # Law
//!
//! On the chain `x1' = x2, x2' = x3, x3' = g3 u + f + d` (see [`crate::model`]) with the
//! reference `yd` and its derivatives `yd', yd'', yd'''`:
//!
//! ```text
//! e1 = x1 - yd
//! a1 = -k1 e1 + yd'                  e2 = x2 - a1
//! a2 = -k2 e2 - e1 + a1'             e3 = x3 - a2
//! s  = c e2 + e3
//! u_eq  = ( -c (e3 - k2 e2 - e1) - e2 - f + a2' - h s ) / g3
//! u_vss = -eta sgn(s) / g3
//! u     = u_eq + u_vss
//! ```
//!
//! # The derivatives `a1'` and `a2'`
//!
//! The virtual controls are differentiated along the model, so they need the states
//! `(x2, x3)` and the reference up to `yd'''`, never a numerical derivative:
//!
//! ```text
//! e1'  = x2 - yd'
//! a1'  = -k1 e1' + yd''          = -k1 (x2 - yd') + yd''
//! e2'  = x2' - a1' = x3 - a1'    (= e3 - k2 e2 - e1, the bracket of u_eq)
//! a1'' = -k1 e1'' + yd'''        = -k1 (x3 - yd'') + yd'''
//! a2'  = -k2 e2' - e1' + a1''    = -k2 (x3 - a1') - (x2 - yd') - k1 (x3 - yd'') + yd'''
//! ```
//!
//! With `s' = c e2' + e3' = c (e3 - k2 e2 - e1) + g3 u + f + d - a2'`, the law gives
//! `s' = -h s - e2 - eta sgn(s) + d`, and with `V = (e1^2 + e2^2 + s^2)/2`
//! (`e1' = e2 - k1 e1`, `e2' = s - (c + k2) e2 - e1`) the cross terms cancel:
//! `V' = -k1 e1^2 - (c + k2) e2^2 - h s^2 - eta |s| + d s`, negative for `|d| < eta`.
//!
//! # Parameters
//!
//! Defaults: `c = 1, h = 150, eta = 4` (Table 2), `k1 = 456, k2 = 158` (the paper's PSO
//! result). Units: `k1, k2, c, h` in 1/s, `eta` in m/s^3 (an acceleration rate, the bound
//! on `d`; 4 m/s^3 is 0.002 V at the nominal `g3 = 1964`, so the paper's switching term is
//! tiny and the law is dominated by `u_eq`).
//!
//! * **Boundary layer** (`boundary_layer = phi`, m/s^2, off by default = the paper's law):
//!   `sgn(s)` is replaced by `sat(s/phi)`; inside `|s| < phi` the switching term is a high
//!   linear gain `eta/phi`, which removes chattering at the cost of a residual
//!   `|s| <= phi` (the classic Slotine trade-off). `sgn(0) = 0`.
//! * **Saturation**: the command is clipped at `+-output_limit` (10 V, the amplifier's input
//!   range); [`crate::Command::saturated`] reports it.
//!
//! # `g3` near zero
//!
//! `g3 >= 0` always, but it depends on the sign of the command it divides (the orifice
//! branch `s(u)`), and it vanishes when the active branch has no pressure drop (cap at
//! supply and rod at return while extending: the cylinder stalled against a load).
//!
//! * **Branch**: since `g3 > 0`, `sgn(u) = sgn(N)` where `N = g3 u` is the numerator
//!   (`-c(...) - e2 - f + a2' - h s - eta sgn(s)`, minus the NNDO's `D_hat`). The branch is
//!   taken from the sign of `N`, which is self-consistent without iteration; `N = 0` gives
//!   `u = 0` on either branch. Because `u = N/g3(sgn N)`, the command is continuous as `N`
//!   crosses 0 even when the two branches' `g3` differ (valve centred).
//! * **Floor**: the divisor is `max(g3, g3_floor_fraction * g3_nominal)` with `g3_nominal`
//!   the mid-stroke, `Ps/2`-pressures value ([`PlantModel::g3_nominal`]) and a default
//!   fraction of 0.05. Where the floor acts the true gain is tiny, the command is large
//!   and saturates in the right direction anyway; the floor only keeps it finite (no
//!   division by zero, no NaN) and is reported in the diagnostics.

use crate::gains::{GainsError, check_non_negative, check_positive};
use crate::model::{FlowBranch, ModelTerms, PlantModel};
use crate::{
    Command, Controller, Diagnostics, Measurement, Reference, SlidingDiagnostics, VOLTS_MAX,
    check_inputs, saturate,
};

/// SMBC parameters. Defaults: the paper's (Table 2 and the PSO result).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmbcParams {
    /// Sliding-surface slope `c`, 1/s.
    pub c: f64,
    /// Reaching-law gain `h`, 1/s.
    pub h: f64,
    /// Switching gain `eta`, m/s^3.
    pub eta: f64,
    /// First backstepping gain `k1`, 1/s.
    pub k1: f64,
    /// Second backstepping gain `k2`, 1/s.
    pub k2: f64,
    /// Boundary-layer width `phi`, m/s^2; `None` = the paper's `sgn(s)`.
    pub boundary_layer: Option<f64>,
    /// The `g3` floor as a fraction of [`PlantModel::g3_nominal`].
    pub g3_floor_fraction: f64,
    /// Output limit, V.
    pub output_limit: f64,
    /// The plant model `g3` and `f` are computed with.
    pub model: PlantModel,
}

impl Default for SmbcParams {
    fn default() -> Self {
        Self {
            c: 1.0,
            h: 150.0,
            eta: 4.0,
            k1: 456.0,
            k2: 158.0,
            boundary_layer: None,
            g3_floor_fraction: 0.05,
            output_limit: VOLTS_MAX,
            model: PlantModel::default(),
        }
    }
}

impl SmbcParams {
    /// Checks every field; `c` must be `> 0` (paper), the other gains `>= 0`.
    pub fn validate(&self) -> Result<(), GainsError> {
        check_positive("c", self.c)?;
        check_non_negative("h", self.h)?;
        check_non_negative("eta", self.eta)?;
        check_non_negative("k1", self.k1)?;
        check_non_negative("k2", self.k2)?;
        if let Some(phi) = self.boundary_layer {
            check_positive("boundary_layer", phi)?;
        }
        check_positive("g3_floor_fraction", self.g3_floor_fraction)?;
        check_positive("output_limit", self.output_limit)?;
        self.model.validate()
    }
}

/// The chain states at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChainState {
    /// Position `x1`, m.
    pub x1: f64,
    /// Velocity `x2`, m/s.
    pub x2: f64,
    /// Hydraulic acceleration `x3`, m/s^2.
    pub x3: f64,
}

/// The backstepping errors and the numerators of the law (`g3` times each part of `u`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SmbcLaw {
    /// `e1`, m.
    pub e1: f64,
    /// `e2`, m/s.
    pub e2: f64,
    /// `e3`, m/s^2.
    pub e3: f64,
    /// `s`, m/s^2.
    pub s: f64,
    /// `a1'`, m/s^2.
    pub a1_dot: f64,
    /// `a2'`, m/s^3.
    pub a2_dot: f64,
    /// `g3 u_eq`, m/s^3.
    pub n_eq: f64,
    /// `g3 u_vss`, m/s^3.
    pub n_vss: f64,
}

/// The command computed from a law and the model terms.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SmbcOutput {
    /// Saturated command, V.
    pub volts: f64,
    /// True when clipped.
    pub saturated: bool,
    /// `u_eq + u_vss + u_comp`, V.
    pub unsaturated: f64,
    /// Orifice branch (from the sign of the numerator).
    pub branch: FlowBranch,
    /// The model's `g3` on that branch, before the floor.
    pub g3_model: f64,
    /// Diagnostics.
    pub sliding: SlidingDiagnostics,
    /// `-D_hat/g3`, V.
    pub u_comp: f64,
}

/// The sliding-mode backstepping controller. Stateless: each update depends on the
/// current sample only. See the [module docs](self).
#[derive(Debug, Clone, PartialEq)]
pub struct Smbc {
    params: SmbcParams,
    g3_floor: f64,
}

impl Smbc {
    /// A controller with validated parameters.
    pub fn new(params: SmbcParams) -> Result<Self, GainsError> {
        params.validate()?;
        Ok(Self {
            g3_floor: params.g3_floor_fraction * params.model.g3_nominal(),
            params,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SmbcParams {
        &self.params
    }

    /// The divisor floor, m/s^3 per V.
    pub fn g3_floor(&self) -> f64 {
        self.g3_floor
    }

    /// `sgn(s)`, or `sat(s/phi)` with a boundary layer.
    pub fn switching(&self, s: f64) -> f64 {
        match self.params.boundary_layer {
            Some(phi) => (s / phi).clamp(-1.0, 1.0),
            None if s > 0.0 => 1.0,
            None if s < 0.0 => -1.0,
            None => 0.0,
        }
    }

    /// The backstepping errors and numerators for a state, the drift `f` and a reference.
    pub fn law(&self, x: &ChainState, f: f64, r: &Reference) -> SmbcLaw {
        let SmbcParams {
            c, h, eta, k1, k2, ..
        } = self.params;
        let e1 = x.x1 - r.pos;
        let a1 = -k1 * e1 + r.vel;
        let e2 = x.x2 - a1;
        let e1_dot = x.x2 - r.vel;
        let a1_dot = -k1 * e1_dot + r.acc;
        let a2 = -k2 * e2 - e1 + a1_dot;
        let e3 = x.x3 - a2;
        let s = c * e2 + e3;
        let e2_dot = x.x3 - a1_dot;
        let a1_ddot = -k1 * (x.x3 - r.acc) + r.jerk;
        let a2_dot = -k2 * e2_dot - e1_dot + a1_ddot;
        let n_eq = -c * (e3 - k2 * e2 - e1) - e2 - f + a2_dot - h * s;
        let n_vss = -eta * self.switching(s);
        SmbcLaw {
            e1,
            e2,
            e3,
            s,
            a1_dot,
            a2_dot,
            n_eq,
            n_vss,
        }
    }

    /// Divides the numerators (minus a disturbance estimate `d_hat`, m/s^3) by `g3` on the
    /// branch of their sign, with the floor, and saturates.
    pub fn command(&self, law: &SmbcLaw, terms: &ModelTerms, d_hat: f64) -> SmbcOutput {
        let n = law.n_eq + law.n_vss - d_hat;
        let branch = FlowBranch::of(n);
        let g3_model = terms.g3(branch);
        let (g3, floored) = if g3_model >= self.g3_floor {
            (g3_model, false)
        } else {
            (self.g3_floor, true)
        };
        let u_eq = law.n_eq / g3;
        let u_vss = law.n_vss / g3;
        let u_comp = -d_hat / g3;
        let unsaturated = u_eq + u_vss + u_comp;
        let (volts, saturated) = saturate(unsaturated, self.params.output_limit);
        SmbcOutput {
            volts,
            saturated,
            unsaturated,
            branch,
            g3_model,
            u_comp,
            sliding: SlidingDiagnostics {
                e1: law.e1,
                e2: law.e2,
                e3: law.e3,
                s: law.s,
                g3,
                g3_floored: floored,
                f: terms.f,
                x3: terms.x3,
                u_eq,
                u_vss,
            },
        }
    }

    /// One update on given chain states and model terms (the ideal-model entry point: the
    /// caller supplies `g3` and `f` directly).
    pub fn update_chain(&self, x: &ChainState, terms: &ModelTerms, r: &Reference) -> Command {
        let law = self.law(x, terms.f, r);
        let out = self.command(&law, terms, 0.0);
        Command {
            volts: out.volts,
            saturated: out.saturated,
            diagnostics: Diagnostics {
                tracking_error: law.e1,
                unsaturated_volts: out.unsaturated,
                fault: None,
                sliding: Some(out.sliding),
                observer: None,
            },
        }
    }

    /// Model terms and chain states from a measurement.
    pub fn measure(&self, m: &Measurement) -> (ChainState, ModelTerms) {
        let terms = self
            .params
            .model
            .terms(m.position, m.velocity, m.p_cap, m.p_rod);
        (
            ChainState {
                x1: m.position,
                x2: m.velocity,
                x3: terms.x3,
            },
            terms,
        )
    }
}

impl Controller for Smbc {
    fn name(&self) -> &'static str {
        "smbc"
    }

    fn update(&mut self, dt: f64, measurement: &Measurement, reference: &Reference) -> Command {
        if let Some(fault) = check_inputs(dt, measurement, reference) {
            return Command::refused(fault);
        }
        let (x, terms) = self.measure(measurement);
        self.update_chain(&x, &terms, reference)
    }

    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn terms(g3: f64, f: f64) -> ModelTerms {
        ModelTerms {
            g3_extend: g3,
            g3_retract: g3,
            f,
            x3: 0.0,
        }
    }

    #[test]
    fn zero_error_zero_drift_gives_zero() {
        let smbc = Smbc::new(SmbcParams::default()).unwrap();
        let c = smbc.update_chain(
            &ChainState::default(),
            &terms(2000.0, 0.0),
            &Reference::default(),
        );
        assert_eq!(c.volts, 0.0);
    }

    #[test]
    fn g3_zero_is_floored_not_nan() {
        let smbc = Smbc::new(SmbcParams::default()).unwrap();
        let x = ChainState {
            x1: 0.1,
            ..ChainState::default()
        };
        let c = smbc.update_chain(&x, &terms(0.0, 0.0), &Reference::hold(0.2));
        assert!(c.volts.is_finite());
        assert_eq!(c.volts, 10.0);
        assert!(c.saturated);
        assert!(c.diagnostics.sliding.unwrap().g3_floored);
    }

    #[test]
    fn boundary_layer_is_linear_inside() {
        let smbc = Smbc::new(SmbcParams {
            boundary_layer: Some(2.0),
            ..SmbcParams::default()
        })
        .unwrap();
        assert_eq!(smbc.switching(1.0), 0.5);
        assert_eq!(smbc.switching(-5.0), -1.0);
        let plain = Smbc::new(SmbcParams::default()).unwrap();
        assert_eq!(plain.switching(1e-9), 1.0);
        assert_eq!(plain.switching(0.0), 0.0);
    }
}
