//! The sliding-mode backstepping controller (SMBC) of Tao et al. (2025), eqs. 17-29
//! (`docs/paper.md`, "The paper, digested" 4), exactly as published, plus an optional
//! boundary layer.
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
//! # Integral action (optional, `ki`; off by default = the paper's law)
//!
//! The paper's law has no integrator: a constant mismatch between the model's `x2' = x3`
//! and the plant's (the load, friction and weight act on `x2' = x3 - F/m`, not on `x3`)
//! biases `a1'' = -k1 (x3 - yd'') + ...` by `-k1 F/m`, and the loop settles where
//! `h s` balances it. For a set-point with `x2' = x3 + d2` (`d2 = -F/m`), `u = 0`, `f = 0`
//! at rest (`x3 = -d2`) the numerator vanishes at
//! `e1 = (c + k1 + k2 + h) d2 / (k1 + h (c k1 + k1 k2 + 1))`, about
//! `(k1/h + 1) d2 / (k1 k2 + c k1 + 1)` for large gains (1.1 mm on the paper's ramp on
//! bench_cylinder).
//! The standard cure in the backstepping literature is an integral of the tracking error
//! in the first virtual control: with `e0 = integral of e1 dt`,
//!
//! ```text
//! a1   = -k1 e1 - ki e0 + yd'
//! a1'  = -k1 e1' - ki e1 + yd''
//! a1'' = -k1 (x3 - yd'') - ki e1' + yd'''
//! ```
//!
//! and everything else unchanged. With `V = ki e0^2/2 + (e1^2 + e2^2 + s^2)/2` the new cross
//! term cancels (`e1' = e2 - k1 e1 - ki e0`, so `ki e0 e1 + e1 e1' = e1 e2 - k1 e1^2`) and
//! `V'` is the same as above: the proof carries over, and any equilibrium has `e1 = 0`.
//! `e0` is advanced by [`Controller::update`] (forward Euler, after the command is
//! computed); [`Smbc::update_chain`] evaluates the law at the current `e0` without
//! advancing it. Anti-windup: conditional integration, as the PID ([`crate::pid`]): the
//! sample is not integrated when the output is saturated and `e1` would push it further
//! into the limit.
//!
//! # Where an external disturbance estimate enters ([`EstimateChannel`])
//!
//! [`Smbc::command`] subtracts an `x3`-channel estimate `D_hat` (the paper's NNDO,
//! `u -= D_hat/g3`). [`Smbc::law_with_velocity_disturbance`] takes instead an estimate of
//! `d2` in `x2' = x3 + d2` (the channel where a load force enters) and runs the law on the
//! corrected acceleration `x3 + d2_hat`, which removes the bias described above at its
//! source (see [`crate::nndo`]).
//!
//! # Bumpless start (optional, `start = "bumpless"`; default `zero` = the paper's)
//!
//! A rod at rest under a load is held by its pressures with the valve centred, so `x3 =
//! (A1 P1 - A2 P2)/m` reads as an acceleration the rod does not have. Started from `e0 = 0`,
//! the law's first commands fight that phantom acceleration before the integral (or an
//! observer) has learnt it. With `start = "bumpless"` the first sample after a reset,
//! assumed at steady state, sets the states so that the first equivalent command is the
//! holding one, 0 V ([`Smbc::start_integral`]: `n_eq` is affine in `e0`, solved exactly;
//! [`crate::Observer::start_at`]: the minimum-norm weights whose estimate is the static
//! balance, `D = -x3` on the velocity channel, `D = -f` on the `x3` channel), the classic
//! bumpless transfer of industrial PID. Inside a static-friction band the pressures balance
//! the load only up to the breakaway force, so the started estimate is then off by up to
//! that force (`hil paper`'s ramp starts stuck: see docs/paper.md).
//!
//! # Measured load (optional, `load_feedforward = true`; default off)
//!
//! The paper's model is `x2' = (A1 P1 - A2 P2 - B x2 - F_L - G)/m` and its chain
//! `x2' = x3`, so its `x3` can only be the acceleration with the load in it, and its bench
//! measures the load force. By default `x3 = (A1 P1 - A2 P2)/m` from the pressures alone
//! (`docs/paper.md`, "The paper, digested" 3, reads it so), and a load then enters as the
//! `x2`-channel disturbance `-F_L/m`: the inner loop regulates the hydraulic force, which
//! makes the rod soft against a varying load (a load the pressures carry reads as an
//! acceleration the law fights). With `load_feedforward` the law takes
//! `x3 = (A1 P1 - A2 P2 - F_L)/m` with `F_L` the bench's load cell
//! ([`Measurement::load_force`]); weight, friction and the mass error stay with the
//! integral or an observer. This is only right if the cell reads
//! the external load: on `bench_cylinder` that is `load.cell = "load"` (a cell at the rod
//! eye also carries the inertia of the mass beyond it, and then `x3` would lose most of
//! the acceleration). `hil paper`'s cases put the cell at the load; docs/paper.md, "The
//! measured load in x3", has the figures.
//!
//! # Modelled friction and weight (optional, `model_forces = true`; default off)
//!
//! The rest of the paper's velocity equation: with `model_forces` the law takes
//! `x3 = (A1 P1 - A2 P2 - B x2 - G [- F_L])/m`, the viscous friction `B` and weight `G` of
//! the model it is configured with ([`PlantModel::modelled_force`]), so that `x2' = x3`
//! holds up to what the model does not know (Coulomb friction, the mass error, and the
//! load unless `load_feedforward`). Differentiated along the chain, `x3' = (A1 P1' -
//! A2 P2')/m - (B/m) x2' = g3 u + f - (B/m) x3`: the drift `f` gains `-(B/m) x3` (the load
//! cell's rate `F_L'/m` stays in `d`). Why: every force on the rod that `x3` leaves out
//! biases `a1''` by `-k1 F/m` (see "Integral action"); on bench_cylinder the weight alone is
//! 981 N of the 1871 N the paper's ramp lags against (docs/paper.md). This is only as good
//! as `B` and `G`: a wrong weight is a constant mismatch again, for the integral or an
//! observer.
//!
//! # Measurement low-pass (optional, `pressure_filter_hz`, `velocity_filter_hz`; default
//! none = the paper's)
//!
//! First-order low-passes ([`crate::filter`]) on both measured pressures (and the load
//! cell, with the same corner, so that `x3` with the measured load stays consistent) and
//! on the measured velocity before `x3`, `g3` and `f` are computed ([`Smbc::filter`]).
//! The law feeds `x3` back with a gain of about `(c + k1 + k2 + h)/g3` (0.59 V per m/s^2
//! with the bench gains) and `x2` with about `h (c + k1 + k2)/g3` (77 V per m/s), so
//! sensor noise and the hydraulic mode's ringing (the ~30 Hz stick-slip of `hil paper`'s
//! ramp) reach the valve command, above the valve's ~3 Hz bandwidth, where it moves the
//! spool hardly at all. A filter trades that against phase lag in the loops it sits in:
//! keep `fc` well above the tracking bandwidth and check the closed loop (docs/paper.md,
//! "Filters in both sliding-mode laws", has the trade-off measured).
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

use crate::filter::MeasurementFilter;
use crate::gains::{GainsError, check_non_negative, check_positive};
use crate::model::{FlowBranch, ModelTerms, PlantModel};
use crate::{
    Command, Controller, Diagnostics, Measurement, ObserverDiagnostics, Reference,
    SlidingDiagnostics, VOLTS_MAX, check_inputs, saturate,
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
    /// Integral gain `ki` on the tracking error in the first virtual control, 1/s^2;
    /// 0 = the paper's law (see the [module docs](self)).
    pub ki: f64,
    /// Where an observer's estimate enters this law (used by [`crate::NndoSmbc`] only).
    pub estimate_channel: EstimateChannel,
    /// How the law's internal states start ([`Start`]; the paper's: from zero).
    pub start: Start,
    /// Corner frequency of a first-order low-pass on the measured pressures, Hz; `None` =
    /// the paper's (unfiltered).
    pub pressure_filter_hz: Option<f64>,
    /// The same on the measured velocity, Hz; `None` = the paper's (unfiltered).
    pub velocity_filter_hz: Option<f64>,
    /// Whether `x3` subtracts the measured load force, `x3 = (A1 P1 - A2 P2 - F_L)/m`
    /// (see the [module docs](self), "Measured load"); `false` = `x3` from the pressures
    /// alone.
    pub load_feedforward: bool,
    /// Whether `x3` also subtracts the model's viscous friction and weight, `x3 = (A1 P1 -
    /// A2 P2 - B x2 - G)/m`, with `f` extended to match (see the [module docs](self),
    /// "Modelled friction and weight"); `false` = the paper's digest, friction and weight
    /// in `d`.
    pub model_forces: bool,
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
            ki: 0.0,
            estimate_channel: EstimateChannel::Acceleration,
            start: Start::Zero,
            pressure_filter_hz: None,
            velocity_filter_hz: None,
            load_feedforward: false,
            model_forces: false,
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
        check_non_negative("ki", self.ki)?;
        if let Some(phi) = self.boundary_layer {
            check_positive("boundary_layer", phi)?;
        }
        for (field, fc) in [
            ("pressure_filter_hz", self.pressure_filter_hz),
            ("velocity_filter_hz", self.velocity_filter_hz),
        ] {
            if let Some(fc) = fc {
                check_positive(field, fc)?;
            }
        }
        check_positive("g3_floor_fraction", self.g3_floor_fraction)?;
        check_positive("output_limit", self.output_limit)?;
        self.model.validate()
    }
}

/// Which state equation an observer's disturbance estimate belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EstimateChannel {
    /// `x3' = g3 u + f + D`: the paper's NNDO, compensated by `u -= D_hat/g3`.
    #[default]
    Acceleration,
    /// `x2' = x3 + D`: where a load force, friction and weight enter (`D = -F/m`);
    /// compensated by running the backstepping on `x3 + D_hat`.
    Velocity,
}

impl EstimateChannel {
    /// The gains-file name: `acceleration` or `velocity`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Acceleration => "acceleration",
            Self::Velocity => "velocity",
        }
    }

    /// Parses [`EstimateChannel::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "acceleration" => Some(Self::Acceleration),
            "velocity" => Some(Self::Velocity),
            _ => None,
        }
    }
}

/// How the controller's internal states (the integral `e0`, an observer's weights) start
/// on the first sample after a reset (`start` in a gains file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Start {
    /// From zero (the paper's: it says nothing, zero is the literature's default).
    #[default]
    Zero,
    /// Bumpless: from the values that make the first command the holding command (0 V:
    /// the zero-lapped valve centred holds a rod at rest whatever its load), assuming the
    /// first sample is at steady state. See the [module docs](self), "Bumpless start".
    Bumpless,
}

impl Start {
    /// The gains-file name: `zero` or `bumpless`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Zero => "zero",
            Self::Bumpless => "bumpless",
        }
    }

    /// Parses [`Start::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "zero" => Some(Self::Zero),
            "bumpless" => Some(Self::Bumpless),
            _ => None,
        }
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

impl SmbcOutput {
    /// The command this output is, with the law's tracking error and, for a law with an
    /// observer, the observer's diagnostics.
    pub fn to_command(&self, law: &SmbcLaw, observer: Option<ObserverDiagnostics>) -> Command {
        Command {
            volts: self.volts,
            saturated: self.saturated,
            diagnostics: Diagnostics {
                tracking_error: law.e1,
                unsaturated_volts: self.unsaturated,
                fault: None,
                sliding: Some(self.sliding),
                observer,
            },
        }
    }
}

/// The sliding-mode backstepping controller. Its only state is the integral `e0` of the
/// optional integral action (none with the paper's `ki = 0`). See the [module docs](self).
#[derive(Debug, Clone, PartialEq)]
pub struct Smbc {
    params: SmbcParams,
    g3_floor: f64,
    /// `e0`, the integral of `e1`, m s (stays 0 when `ki = 0`).
    integral: f64,
    /// Whether the first sample since the last reset has been seen ([`Start`]).
    started: bool,
    /// The optional low-passes on the measured pressures and velocity.
    filter: MeasurementFilter,
}

impl Smbc {
    /// A controller with validated parameters.
    pub fn new(params: SmbcParams) -> Result<Self, GainsError> {
        params.validate()?;
        Ok(Self {
            g3_floor: params.g3_floor_fraction * params.model.g3_nominal(),
            params,
            integral: 0.0,
            started: false,
            filter: MeasurementFilter::new(params.pressure_filter_hz, params.velocity_filter_hz),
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

    /// The integral `e0` of the tracking error, m s.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Advances `e0` by `e1 dt` after a command `volts` was applied, unless the output is
    /// saturated and integrating `e1` would push it further into the limit (a positive
    /// `e1` lowers `a1`, i.e. pushes the command negative). No-op when `ki = 0`.
    pub fn integrate(&mut self, dt: f64, e1: f64, volts: f64, saturated: bool) {
        if self.params.ki == 0.0 {
            return;
        }
        let winds_up = saturated && volts * e1 < 0.0;
        if !winds_up {
            self.integral += e1 * dt;
        }
    }

    /// Bumpless start of the integral: sets `e0` so that the equivalent-control numerator
    /// `n_eq` of the law at `x` equals `target` (m/s^3; 0 = a zero equivalent command).
    /// `n_eq` is affine in `e0`, so two evaluations give the exact solution. No-op when
    /// `ki = 0` (nothing to start) or when `e0` does not reach `n_eq`.
    pub fn start_integral(&mut self, x: &ChainState, f: f64, r: &Reference, target: f64) {
        if self.params.ki == 0.0 {
            return;
        }
        self.integral = 0.0;
        let n0 = self.law(x, f, r).n_eq;
        self.integral = 1.0;
        let slope = self.law(x, f, r).n_eq - n0;
        let e0 = (target - n0) / slope;
        self.integral = if slope != 0.0 && e0.is_finite() {
            e0
        } else {
            0.0
        };
    }

    /// Whether this is the first sample since a reset with [`Start::Bumpless`] (and marks
    /// it seen): the caller then starts its states.
    pub(crate) fn first_bumpless_sample(&mut self) -> bool {
        let first = !self.started;
        self.started = true;
        first && self.params.start == Start::Bumpless
    }

    /// The law evaluated on `x3 + d2_hat`: `d2_hat` is an estimate of `d2` in
    /// `x2' = x3 + d2` ([`EstimateChannel::Velocity`]), m/s^2.
    pub fn law_with_velocity_disturbance(
        &self,
        x: &ChainState,
        f: f64,
        r: &Reference,
        d2_hat: f64,
    ) -> SmbcLaw {
        let corrected = ChainState {
            x3: x.x3 + d2_hat,
            ..*x
        };
        self.law(&corrected, f, r)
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
            c,
            h,
            eta,
            k1,
            k2,
            ki,
            ..
        } = self.params;
        let e0 = self.integral;
        let e1 = x.x1 - r.pos;
        let a1 = -k1 * e1 - ki * e0 + r.vel;
        let e2 = x.x2 - a1;
        let e1_dot = x.x2 - r.vel;
        let a1_dot = -k1 * e1_dot - ki * e1 + r.acc;
        let a2 = -k2 * e2 - e1 + a1_dot;
        let e3 = x.x3 - a2;
        let s = c * e2 + e3;
        let e2_dot = x.x3 - a1_dot;
        let a1_ddot = -k1 * (x.x3 - r.acc) - ki * e1_dot + r.jerk;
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
        self.command(&law, terms, 0.0).to_command(&law, None)
    }

    /// The measurement through the optional low-passes (`dt` since the previous sample;
    /// the first sample passes through and initialises them).
    pub fn filter(&mut self, dt: f64, m: &Measurement) -> Measurement {
        self.filter.apply(dt, m)
    }

    /// Model terms and chain states from a measurement.
    pub fn measure(&self, m: &Measurement) -> (ChainState, ModelTerms) {
        let mut terms = self
            .params
            .model
            .terms(m.position, m.velocity, m.p_cap, m.p_rod);
        let model = &self.params.model;
        if self.params.load_feedforward {
            // x3 is then the model's acceleration, load included: the observer and the
            // law see the same chain.
            terms.x3 -= m.load_force / model.moving_mass;
        }
        if self.params.model_forces {
            terms.x3 -= model.modelled_force(m.velocity) / model.moving_mass;
            // d/dt of -B x2/m along x2' = x3.
            terms.f -= model.viscous_friction / model.moving_mass * terms.x3;
        }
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
        let m = self.filter(dt, measurement);
        let (x, terms) = self.measure(&m);
        if self.first_bumpless_sample() {
            self.start_integral(&x, terms.f, reference, 0.0);
        }
        let c = self.update_chain(&x, &terms, reference);
        self.integrate(dt, c.diagnostics.tracking_error, c.volts, c.saturated);
        c
    }

    fn reset(&mut self) {
        self.integral = 0.0;
        self.started = false;
        self.filter.reset();
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The ideal chain with a velocity-channel disturbance, `x1' = x2`,
    /// `x2' = x3 + d2(t)`, `x3' = g3 u` (`f = 0`), sampled every `dt` (the command held,
    /// integrated in 10 Euler substeps). `control` gets the period, the states and the
    /// model terms (`g3` on both branches, `f = 0`, the true `x3`) and returns the volts.
    pub(crate) fn simulate_velocity_disturbance(
        x0: ChainState,
        g3: f64,
        dt: f64,
        duration: f64,
        d2: &dyn Fn(f64) -> f64,
        control: &mut dyn FnMut(f64, &ChainState, &ModelTerms) -> Command,
    ) -> Vec<(f64, ChainState, Command)> {
        let mut x = x0;
        let mut out = Vec::new();
        let n = (duration / dt).round() as usize;
        for k in 0..n {
            let t = k as f64 * dt;
            let terms = ModelTerms {
                g3_extend: g3,
                g3_retract: g3,
                f: 0.0,
                x3: x.x3,
            };
            let c = control(dt, &x, &terms);
            let u = c.volts;
            out.push((t, x, c));
            let h = dt / 10.0;
            for i in 0..10 {
                let ti = t + i as f64 * h;
                let dx1 = x.x2;
                let dx2 = x.x3 + d2(ti);
                let dx3 = g3 * u;
                x.x1 += dx1 * h;
                x.x2 += dx2 * h;
                x.x3 += dx3 * h;
            }
        }
        out
    }

    /// Moderate gains for the ideal-chain tests (well inside the Euler stability region).
    pub(crate) fn moderate(ki: f64) -> SmbcParams {
        SmbcParams {
            c: 1.0,
            h: 20.0,
            eta: 0.0,
            k1: 5.0,
            k2: 5.0,
            ki,
            ..SmbcParams::default()
        }
    }

    #[test]
    fn integral_law_matches_a_hand_computed_step() {
        let mut smbc = Smbc::new(SmbcParams {
            c: 2.0,
            h: 10.0,
            eta: 1.0,
            k1: 3.0,
            k2: 5.0,
            ki: 4.0,
            ..SmbcParams::default()
        })
        .unwrap();
        // e0 = 0.1 m * 5 s = 0.5 m s (not saturated, so it integrates).
        smbc.integrate(5.0, 0.1, 0.0, false);
        assert!((smbc.integral() - 0.5).abs() < 1e-15);
        let x = ChainState {
            x1: 0.1,
            x2: 0.2,
            x3: 0.3,
        };
        let r = Reference {
            pos: 0.0,
            vel: 0.05,
            acc: 0.01,
            jerk: 0.0,
        };
        let law = smbc.law(&x, -5.0, &r);
        // By hand: e1 = 0.1; a1 = -3(0.1) - 4(0.5) + 0.05 = -2.25; e2 = 0.2 + 2.25 = 2.45;
        // e1' = 0.15; a1' = -3(0.15) - 4(0.1) + 0.01 = -0.84;
        // a2 = -5(2.45) - 0.1 - 0.84 = -13.19; e3 = 0.3 + 13.19 = 13.49;
        // s = 2(2.45) + 13.49 = 18.39; e2' = 0.3 + 0.84 = 1.14;
        // a1'' = -3(0.3 - 0.01) - 4(0.15) + 0 = -1.47; a2' = -5(1.14) - 0.15 - 1.47 = -7.32;
        // n_eq = -2(1.14) - 2.45 + 5 - 7.32 - 10(18.39) = -190.95; n_vss = -1 sgn(s) = -1.
        for (got, want) in [
            (law.e1, 0.1),
            (law.e2, 2.45),
            (law.e3, 13.49),
            (law.s, 18.39),
            (law.a1_dot, -0.84),
            (law.a2_dot, -7.32),
            (law.n_eq, -190.95),
            (law.n_vss, -1.0),
        ] {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
        // Without the integral (ki = 0) the same state gives the paper's law.
        let paper = Smbc::new(SmbcParams {
            ki: 0.0,
            ..*smbc.params()
        })
        .unwrap();
        assert!((paper.law(&x, -5.0, &r).e2 - (0.2 + 0.3 - 0.05)).abs() < 1e-12);
    }

    #[test]
    fn integration_stops_when_it_would_wind_up() {
        let mut smbc = Smbc::new(moderate(1.0)).unwrap();
        // Saturated at +10 V with e1 < 0 (the rod lags): integrating pushes further up.
        smbc.integrate(0.1, -0.2, 10.0, true);
        assert_eq!(smbc.integral(), 0.0);
        // Saturated, but e1 pulls the command back: integrate.
        smbc.integrate(0.1, 0.2, 10.0, true);
        assert!((smbc.integral() - 0.02).abs() < 1e-15);
        // Not saturated: always.
        smbc.integrate(0.1, -0.2, 10.0, false);
        assert!(smbc.integral().abs() < 1e-15);
        smbc.reset();
        assert_eq!(smbc.integral(), 0.0);
        // ki = 0 (the paper's law): no state at all.
        let mut paper = Smbc::new(moderate(0.0)).unwrap();
        paper.integrate(0.1, 0.2, 0.0, false);
        assert_eq!(paper.integral(), 0.0);
    }

    fn steady_error(ki: f64, d2: f64) -> f64 {
        let mut smbc = Smbc::new(moderate(ki)).unwrap();
        let r = Reference::hold(0.0);
        let log = simulate_velocity_disturbance(
            ChainState::default(),
            100.0,
            0.002,
            30.0,
            &|_| d2,
            &mut |dt, x, t| {
                let c = smbc.update_chain(x, t, &r);
                smbc.integrate(dt, c.diagnostics.tracking_error, c.volts, c.saturated);
                c
            },
        );
        log.last().unwrap().1.x1
    }

    #[test]
    fn integral_action_removes_the_offset_of_a_velocity_channel_disturbance() {
        // The paper's law settles where h s balances the bias d2 makes in x3 and a1'':
        // with x2 = 0, x3 = -d2, u = 0 the numerator vanishes at
        // e1 = (c + k1 + k2 + h) d2 / (k1 + h (c k1 + k1 k2 + 1)) (module docs).
        let d2 = -0.5;
        let (c, h, k1, k2) = (1.0, 20.0, 5.0, 5.0);
        let predicted = (c + k1 + k2 + h) * d2 / (k1 + h * (c * k1 + k1 * k2 + 1.0));
        let paper = steady_error(0.0, d2);
        assert!(
            (paper - predicted).abs() < 1e-3 * predicted.abs(),
            "{paper} vs {predicted}"
        );
        let integral = steady_error(2.0, d2);
        assert!(integral.abs() < 1e-3 * predicted.abs(), "{integral}");
    }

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

    #[test]
    fn bumpless_start_solves_the_integral_for_a_zero_first_command() {
        // At rest on the reference, the pressures holding a load: x3 = 1.5 m/s^2 is no
        // acceleration. From e0 = 0 the law fights it; started, its u_eq is exactly 0.
        let (c, h, k1, k2, ki) = (1.0, 20.0, 5.0, 5.0, 50.0);
        let mut smbc = Smbc::new(moderate(ki)).unwrap();
        let x = ChainState {
            x1: 0.1,
            x2: 0.0,
            x3: 1.5,
        };
        let (r, t) = (Reference::hold(0.1), terms(100.0, 0.0));
        let from_zero = smbc.update_chain(&x, &t, &r).diagnostics.sliding.unwrap();
        assert!(from_zero.u_eq < -0.1, "{}", from_zero.u_eq);
        smbc.start_integral(&x, 0.0, &r, 0.0);
        let started = smbc.update_chain(&x, &t, &r).diagnostics.sliding.unwrap();
        assert!(started.u_eq.abs() < 1e-12, "{}", started.u_eq);
        // By hand (e1 = e1' = 0, x2 = 0, f = 0): n_eq = -(c + k1 + k2 + h) x3
        // - ki e0 (1 + h (c + k2)) = 0.
        let hand = -(c + k1 + k2 + h) * x.x3 / (ki * (1.0 + h * (c + k2)));
        assert!(
            (smbc.integral() - hand).abs() < 1e-12 * hand.abs(),
            "{hand}"
        );
        // ki = 0 (the paper's law): nothing to start.
        let mut paper = Smbc::new(moderate(0.0)).unwrap();
        paper.start_integral(&x, 0.0, &r, 0.0);
        assert_eq!(paper.integral(), 0.0);
    }

    #[test]
    fn bumpless_start_acts_on_the_first_update_after_each_reset() {
        let params = SmbcParams {
            start: Start::Bumpless,
            ..moderate(50.0)
        };
        let mut smbc = Smbc::new(params).unwrap();
        // Cap pressure above the rod's: x3 > 0 at rest (a load pushing the rod in).
        let m = Measurement {
            position: 0.2,
            velocity: 0.0,
            p_cap: 8e6,
            p_rod: 6e6,
            load_force: 0.0,
        };
        let r = Reference::hold(0.2);
        let u_eq = |c: &Command| c.diagnostics.sliding.unwrap().u_eq;
        let first = smbc.update(0.002, &m, &r);
        assert!(u_eq(&first).abs() < 1e-9, "{}", u_eq(&first));
        assert!(smbc.integral() != 0.0);
        Controller::reset(&mut smbc);
        assert_eq!(smbc.integral(), 0.0);
        let again = smbc.update(0.002, &m, &r);
        assert!(u_eq(&again).abs() < 1e-9);
        // The default (the paper's): the phantom acceleration is fought.
        let mut zero = Smbc::new(moderate(50.0)).unwrap();
        assert!(u_eq(&zero.update(0.002, &m, &r)).abs() > 0.1);
    }

    #[test]
    fn measurement_filters_follow_the_params_and_reset_with_the_controller() {
        let mut smbc = Smbc::new(SmbcParams {
            pressure_filter_hz: Some(10.0),
            ..SmbcParams::default()
        })
        .unwrap();
        let at = |p: f64| Measurement {
            position: 0.2,
            velocity: p * 0.01 / 1e6,
            p_cap: p,
            p_rod: p,
            load_force: 0.0,
        };
        let r = Reference::hold(0.2);
        smbc.update(0.002, &at(5e6), &r);
        let f = smbc.filter(0.002, &at(6e6));
        assert!(f.p_cap > 5e6 && f.p_cap < 6e6, "{}", f.p_cap);
        assert_eq!(
            f.velocity,
            at(6e6).velocity,
            "velocity not configured: unfiltered"
        );
        Controller::reset(&mut smbc);
        assert_eq!(
            smbc.filter(0.002, &at(6e6)).p_cap,
            6e6,
            "reset: passes through"
        );
        for field in ["pressure_filter_hz", "velocity_filter_hz"] {
            let mut bad = SmbcParams::default();
            match field {
                "pressure_filter_hz" => bad.pressure_filter_hz = Some(0.0),
                _ => bad.velocity_filter_hz = Some(-1.0),
            }
            let e = bad.validate().unwrap_err();
            assert_eq!(e.field(), Some(field), "{e}");
        }
    }

    /// Mid-stroke, extending slowly, 2.5 kN on the load cell: the measured-`x3` tests' sample.
    fn moving_under_load() -> Measurement {
        Measurement {
            position: 0.2,
            velocity: 0.01,
            p_cap: 8e6,
            p_rod: 6e6,
            load_force: 2500.0,
        }
    }

    #[test]
    fn load_feedforward_takes_the_measured_load_out_of_x3() {
        // x3 = (A1 P1 - A2 P2)/m - F_L/m, by hand; g3 and f do not depend on the load.
        let m = moving_under_load();
        let plain = Smbc::new(SmbcParams::default()).unwrap();
        let fed = Smbc::new(SmbcParams {
            load_feedforward: true,
            ..SmbcParams::default()
        })
        .unwrap();
        let model = PlantModel::default();
        let hand = (model.a1() * 8e6 - model.a2() * 6e6) / model.moving_mass;
        let ((x_plain, t_plain), (x_fed, t_fed)) = (plain.measure(&m), fed.measure(&m));
        assert!(
            (x_plain.x3 - hand).abs() < 1e-9 * hand.abs(),
            "{} {hand}",
            x_plain.x3
        );
        let expected = hand - 2500.0 / model.moving_mass;
        assert!(
            (x_fed.x3 - expected).abs() < 1e-9 * hand.abs(),
            "{}",
            x_fed.x3
        );
        assert_eq!(
            t_fed.x3, x_fed.x3,
            "the observer sees the same x3 as the law"
        );
        assert_eq!((t_fed.f, t_fed.g3_extend), (t_plain.f, t_plain.g3_extend));
        let nan = Measurement {
            load_force: f64::NAN,
            ..m
        };
        assert!(!nan.is_finite(), "a NaN load is refused like any NaN input");
    }

    #[test]
    fn model_forces_take_the_viscous_friction_and_weight_out_of_x3_and_into_f() {
        // By hand: x3 = (A1 P1 - A2 P2 - B x2 - G - F_L)/m, f = f_hyd - (B/m) x3; g3 as is.
        let m = moving_under_load();
        let plain = Smbc::new(SmbcParams::default()).unwrap();
        let forced = Smbc::new(SmbcParams {
            load_feedforward: true,
            model_forces: true,
            ..SmbcParams::default()
        })
        .unwrap();
        let model = PlantModel::default();
        let (x_plain, t_plain) = plain.measure(&m);
        let (x, t) = forced.measure(&m);
        let hand = (model.a1() * 8e6 - model.a2() * 6e6 - 9000.0 * 0.01 - 981.0 - 2500.0) / 833.0;
        assert!((x.x3 - hand).abs() < 1e-12 * hand.abs(), "{} {hand}", x.x3);
        assert_eq!(t.x3, x.x3, "the observer sees the same x3 as the law");
        let f_hand = t_plain.f - 9000.0 / 833.0 * hand;
        assert!(
            (t.f - f_hand).abs() < 1e-12 * f_hand.abs(),
            "{} {f_hand}",
            t.f
        );
        assert_eq!(
            (t.g3_extend, t.g3_retract),
            (t_plain.g3_extend, t_plain.g3_retract)
        );
        assert_eq!(x.x2, x_plain.x2);
    }

    #[test]
    fn model_forces_hold_a_rod_at_rest_under_its_weight_with_no_command() {
        // A rod at rest on its set-point, the chambers carrying exactly the weight:
        // A1 P1 - A2 P2 = G. Without the modelled weight the law reads x3 = G/m =
        // 1.18 m/s^2 as an acceleration and fights it: with e1 = e2 = 0, e3 = s = x3 and
        // a2' = -(k1 + k2) x3, by hand u = -((c + k1 + k2 + h) x3 + eta + f)/g3 on the
        // retracting branch, -0.49 V (f is the leakage term alone at rest). With it,
        // x3 = 0 and only the leakage's drift is left (1e-4 V).
        let model = PlantModel::default();
        let p_rod = 5e6;
        let p_cap = (model.weight + model.a2() * p_rod) / model.a1();
        let m = Measurement {
            position: 0.2,
            velocity: 0.0,
            p_cap,
            p_rod,
            load_force: 0.0,
        };
        let r = Reference::hold(0.2);
        let volts = |model_forces| {
            let mut smbc = Smbc::new(SmbcParams {
                model_forces,
                ..SmbcParams::default()
            })
            .unwrap();
            smbc.update(0.002, &m, &r).volts
        };
        let (plain, forced) = (volts(false), volts(true));
        let x3 = model.weight / model.moving_mass;
        let f = model.f(0.2, 0.0, p_cap, p_rod);
        let g3 = model.g3(0.2, p_cap, p_rod, FlowBranch::Retract);
        let hand = -((1.0 + 456.0 + 158.0 + 150.0) * x3 + 4.0 + f) / g3;
        assert!(
            (plain - hand).abs() < 1e-9 * hand.abs(),
            "{plain} V, by hand {hand} V"
        );
        assert!(forced.abs() < 1e-3, "{forced} V");
    }

    #[test]
    fn filtered_pressures_minus_an_unfiltered_load_cell_read_as_an_acceleration() {
        // Regression: with `pressure_filter_hz` and `load_feedforward` the load cell
        // bypassed the filter. A rod held still against 1.5 kN + 1 kN sin(2 pi t), the
        // chambers balancing the load at every instant (x3 = 0 exactly), then read the
        // load's change over the 2 Hz filter's lag: |1 - 1/(1 + 0.5 j)| x 1 kN / m =
        // 0.45 kN / 833 kg = 0.54 m/s^2 of phantom acceleration. Filtered with the
        // pressures, the difference is filtered zero.
        let model = PlantModel::default();
        let mut smbc = Smbc::new(SmbcParams {
            load_feedforward: true,
            pressure_filter_hz: Some(2.0),
            ..SmbcParams::default()
        })
        .unwrap();
        let (dt, p_rod) = (0.002, 5e6);
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let load = 1500.0 + 1000.0 * (2.0 * std::f64::consts::PI * k as f64 * dt).sin();
            let m = Measurement {
                position: 0.2,
                velocity: 0.0,
                p_cap: (load + model.a2() * p_rod) / model.a1(),
                p_rod,
                load_force: load,
            };
            let filtered = smbc.filter(dt, &m);
            worst = worst.max(smbc.measure(&filtered).0.x3.abs());
        }
        assert!(worst < 1e-9, "x3 up to {worst} m/s^2 for a rod at rest");
    }
}
