//! The paper's baseline: a discrete PID with anti-windup, a filtered derivative and output
//! saturation (Tao et al. 2025, section 7; `docs/paper.md`, "The paper, digested" 7).
//!
//! # Law
//!
//! With `e = r - y` (m) and `u` in volts:
//!
//! ```text
//! u_k   = P_k + I_k + D_k,                      P_k = Kp e_k
//! I_k   = I_{k-1} + Ki dt e_k                   (backward Euler, so the first output has an I term)
//! D_k   = a D_{k-1} + Kd (1 - a) (s_k - s_{k-1}) / dt,   a = Tf / (Tf + dt)
//! volts = clamp(u_k, -10 V, +10 V)
//! ```
//!
//! `D` is the backward-Euler discretisation of the first-order filtered derivative
//! `Kd s' / (Tf s + 1)` of the signal `s = e` (derivative on error, the paper's form and the
//! default) or `s = -y` (derivative on measurement: no kick when the reference steps). It is
//! stable for every `Tf >= 0` (`Tf = 0` is the plain backward difference). On the first
//! update after [`Pid::reset`] there is no previous sample and `D = 0` (bumpless start).
//!
//! Default `Tf = 10 ms`: a pole at 100 rad/s (16 Hz), a decade below the 2 ms sampling's
//! Nyquist rate (1571 rad/s) so quantisation and sensor noise on the position are not
//! amplified by `Kd/dt`, and well above the 3 Hz valve so the derivative keeps its lead where
//! the loop crosses over.
//!
//! # Anti-windup
//!
//! Two documented choices ([`AntiWindup`]):
//!
//! * **Conditional integration** (clamping, the default): the integration of this sample
//!   is undone when the output is saturated and the error pushes further into the same
//!   limit. The integrator keeps the value it had when saturation began.
//! * **Back-calculation**: after saturation, `I_k += (dt/Tt) (volts - u_k)`, which bleeds
//!   the integrator toward the value that just reaches the limit with time constant `Tt`
//!   (Astrom and Hagglund's tracking time). Default `Tt = sqrt(Ti Td)` with `Ti = Kp/Ki`,
//!   `Td = Kd/Kp` (their rule of thumb; 0.447 s with the paper's gains), `Tt = Ti` for a PI,
//!   and `dt/Tt` is capped at 1 so a short `Tt` resets the integrator in one step instead of
//!   oscillating.
//!
//! Why clamping is the default here: with `Kp = 3000 V/m` the P term alone saturates the
//! amplifier at a 3.3 mm error. Back-calculation then drives `I` to cancel the *P* excess
//! (about -288 V during a 0.1 m step, see the unit test), and when the error falls the
//! output sits at the opposite limit until `I` recovers over `Tt`. Clamping cannot do that.
//!
//! # The paper's gains
//!
//! `Kp = 3000 V/m, Ki = 50 V/(m s), Kd = 10 V s/m` (Ziegler-Nichols). Linear analysis
//! (`tests/it/pid_stability.rs`; `cargo test -p controllers --test it pid_stability --
//! --nocapture` prints the numbers): amplifier 30 mA/V, the paper's valve
//! `G1 = 22.21/(s^2 + 30.16 s + 355.3)` (m/A), the corrected cylinder
//! `G2 = K/(s (s^2 + 31 s + 44383.68))`, this PID with `Tf = 10 ms`, and 3 ms of delay
//! (one period of computation and CAN plus half a period of zero-order hold, Pade).
//!
//! * With the identified `K = 64238.96` (velocity gain 1.45 /s) the loop is **stable**:
//!   crossover 7.7 rad/s, phase margin 51 deg, gain margin 3.6 (11 dB); the slowest
//!   closed-loop pole is the PI zero's companion at -0.017 1/s (`Ki/Kp` is tiny, so the
//!   integral action takes minutes: the paper's PID is effectively a P-D controller).
//! * With the flow gain of Table 1's 85 L/min valve (`K = g3_nominal / k_i = 1.05e6`,
//!   velocity gain 23.6 /s, 16x the identified one; this is what `plant_models`'
//!   bench_cylinder models) the same gains are **unstable**: crossover 36 rad/s, past the
//!   valve's 18.85 rad/s where valve and integrator already lag 180 deg; phase margin
//!   -42 deg, largest pole real part +8.4 1/s. The stable limit is a loop-gain factor of
//!   0.22, i.e. `Kp <= ~650 V/m` with the same `Ki/Kp` and `Kd/Kp`.
//!
//! So the paper's gains only make sense with the identified G2's (small) velocity gain;
//! on a plant built from Table 1 they must be re-tuned (the issue's `hil paper` step).

use crate::gains::{GainsError, check_finite, check_non_negative, check_positive};
use crate::{
    Command, Controller, Diagnostics, Measurement, Reference, VOLTS_MAX, check_inputs, saturate,
};

/// Which signal the derivative term differentiates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DerivativeOn {
    /// `e = r - y`: the paper's `Kd e'` (kicks when the reference steps).
    #[default]
    Error,
    /// `-y`: no kick on reference steps, same response to disturbances.
    Measurement,
}

/// The anti-windup scheme. See the [module docs](self). Default: conditional integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AntiWindup {
    /// Back-calculation with tracking time `Tt` (s); `None` = `sqrt(Ti Td)` (or `Ti` for a PI).
    BackCalculation {
        /// Tracking time constant, s.
        tracking_time: Option<f64>,
    },
    /// Conditional integration (clamping).
    Conditional,
    /// No anti-windup (for comparison only).
    None,
}

/// PID parameters. Defaults: the paper's gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidParams {
    /// Proportional gain, V/m.
    pub kp: f64,
    /// Integral gain, V/(m s).
    pub ki: f64,
    /// Derivative gain, V s/m.
    pub kd: f64,
    /// Derivative filter time constant `Tf`, s.
    pub derivative_filter: f64,
    /// Signal the derivative acts on.
    pub derivative_on: DerivativeOn,
    /// Anti-windup scheme.
    pub anti_windup: AntiWindup,
    /// Output limit, V (the amplifier's +-10 V).
    pub output_limit: f64,
}

impl Default for PidParams {
    fn default() -> Self {
        Self {
            kp: 3000.0,
            ki: 50.0,
            kd: 10.0,
            derivative_filter: 0.01,
            derivative_on: DerivativeOn::Error,
            anti_windup: AntiWindup::Conditional,
            output_limit: VOLTS_MAX,
        }
    }
}

impl PidParams {
    /// Checks every field: gains finite and `>= 0`, filter `>= 0`, limit `> 0`.
    pub fn validate(&self) -> Result<(), GainsError> {
        check_non_negative("kp", self.kp)?;
        check_non_negative("ki", self.ki)?;
        check_non_negative("kd", self.kd)?;
        check_non_negative("derivative_filter", self.derivative_filter)?;
        check_positive("output_limit", self.output_limit)?;
        if let AntiWindup::BackCalculation {
            tracking_time: Some(t),
        } = self.anti_windup
        {
            check_positive("tracking_time", t)?;
        }
        check_finite("kp", self.kp)
    }

    /// The back-calculation tracking time actually used, s (`None` without integrator).
    pub fn tracking_time(&self) -> Option<f64> {
        match self.anti_windup {
            AntiWindup::BackCalculation { tracking_time } if self.ki > 0.0 => {
                Some(tracking_time.unwrap_or_else(|| {
                    let ti = self.kp / self.ki;
                    let td = if self.kp > 0.0 {
                        self.kd / self.kp
                    } else {
                        0.0
                    };
                    if td > 0.0 && ti > 0.0 {
                        (ti * td).sqrt()
                    } else if ti > 0.0 {
                        ti
                    } else {
                        1.0
                    }
                }))
            }
            _ => None,
        }
    }
}

/// The three terms of one PID update, V.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidTerms {
    /// Error `r - y`, m.
    pub error: f64,
    /// Proportional term, V.
    pub p: f64,
    /// Integral term (before the anti-windup correction of this sample), V.
    pub i: f64,
    /// Filtered derivative term, V.
    pub d: f64,
    /// `p + i + d`, V.
    pub unsaturated: f64,
    /// Output after saturation, V.
    pub volts: f64,
    /// True when the output was clipped.
    pub saturated: bool,
}

/// A discrete PID. See the [module docs](self).
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    params: PidParams,
    integral: f64,
    derivative: f64,
    previous_signal: Option<f64>,
}

impl Pid {
    /// A PID with validated parameters.
    pub fn new(params: PidParams) -> Result<Self, GainsError> {
        params.validate()?;
        Ok(Self {
            params,
            integral: 0.0,
            derivative: 0.0,
            previous_signal: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &PidParams {
        &self.params
    }

    /// The integrator state, V.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// One update; returns the saturated command, V. Non-finite inputs or `dt <= 0` return
    /// 0 V and leave the state unchanged.
    pub fn update(&mut self, dt: f64, reference: f64, measurement: f64) -> f64 {
        self.update_terms(dt, reference, measurement).volts
    }

    /// One update, returning every term.
    pub fn update_terms(&mut self, dt: f64, reference: f64, measurement: f64) -> PidTerms {
        if !(dt.is_finite() && dt > 0.0 && reference.is_finite() && measurement.is_finite()) {
            return PidTerms::default();
        }
        let p = &self.params;
        let e = reference - measurement;
        let signal = match p.derivative_on {
            DerivativeOn::Error => e,
            DerivativeOn::Measurement => -measurement,
        };
        let d = match self.previous_signal {
            Some(prev) => {
                let a = p.derivative_filter / (p.derivative_filter + dt);
                a * self.derivative + p.kd * (1.0 - a) * (signal - prev) / dt
            }
            None => 0.0,
        };
        let i_before = self.integral;
        let i = i_before + p.ki * dt * e;
        let prop = p.kp * e;
        let u = prop + i + d;
        let (volts, saturated) = saturate(u, p.output_limit);
        let mut i_next = i;
        match p.anti_windup {
            AntiWindup::BackCalculation { .. } => {
                if let Some(tt) = p.tracking_time() {
                    i_next += (dt / tt).min(1.0) * (volts - u);
                }
            }
            AntiWindup::Conditional => {
                if saturated && (u - volts) * e > 0.0 {
                    i_next = i_before;
                }
            }
            AntiWindup::None => {}
        }
        self.integral = i_next;
        self.derivative = d;
        self.previous_signal = Some(signal);
        PidTerms {
            error: e,
            p: prop,
            i,
            d,
            unsaturated: u,
            volts,
            saturated,
        }
    }

    /// Forgets the integrator and the derivative filter.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.derivative = 0.0;
        self.previous_signal = None;
    }
}

impl Controller for Pid {
    fn name(&self) -> &'static str {
        "pid"
    }

    fn update(&mut self, dt: f64, measurement: &Measurement, reference: &Reference) -> Command {
        if let Some(fault) = check_inputs(dt, measurement, reference) {
            return Command::refused(fault);
        }
        let t = self.update_terms(dt, reference.pos, measurement.position);
        Command {
            volts: t.volts,
            saturated: t.saturated,
            diagnostics: Diagnostics {
                tracking_error: -t.error,
                unsaturated_volts: t.unsaturated,
                ..Diagnostics::default()
            },
        }
    }

    fn reset(&mut self) {
        Pid::reset(self);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pure_proportional_saturates_symmetrically() {
        let mut pid = Pid::new(PidParams {
            ki: 0.0,
            kd: 0.0,
            ..PidParams::default()
        })
        .unwrap();
        assert_eq!(pid.update(0.002, 0.01, 0.0), 10.0);
        assert_eq!(pid.update(0.002, -0.01, 0.0), -10.0);
        assert!((pid.update(0.002, 0.001, 0.0) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn nan_input_gives_zero_and_keeps_state() {
        let mut pid = Pid::new(PidParams::default()).unwrap();
        pid.update(0.002, 0.001, 0.0);
        let before = pid.clone();
        assert_eq!(pid.update(0.002, f64::NAN, 0.0), 0.0);
        assert_eq!(pid.update(0.0, 0.001, 0.0), 0.0);
        assert_eq!(pid, before);
    }

    #[test]
    fn back_calculation_limits_the_integrator() {
        // A long saturation: without anti-windup the integrator grows without bound.
        let run = |aw| {
            let mut pid = Pid::new(PidParams {
                anti_windup: aw,
                ..PidParams::default()
            })
            .unwrap();
            for _ in 0..5000 {
                pid.update(0.002, 0.1, 0.0);
            }
            pid.integral()
        };
        let none = run(AntiWindup::None);
        let back = run(AntiWindup::BackCalculation {
            tracking_time: None,
        });
        let cond = run(AntiWindup::Conditional);
        assert!((none - 50.0 * 0.1 * 10.0).abs() < 1e-6, "{none}");
        // Back-calculation's discrete equilibrium, with u = Kp e + I + Ki dt e:
        // Ki e Tt = u - 10  =>  I = Ki e Tt + 10 - Kp e - Ki dt e.
        let tt = (60.0f64 * 10.0 / 3000.0).sqrt();
        let expect = 50.0 * 0.1 * tt + 10.0 - 300.0 - 50.0 * 0.002 * 0.1;
        assert!((back - expect).abs() < 1e-6, "{back} vs {expect}");
        assert!(cond.abs() < 1e-9, "{cond}");
    }
}
