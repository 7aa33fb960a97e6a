//! The RBF neural-network disturbance observer (NNDO) of Tao et al. (2025), eqs. 36-53
//! (`docs/paper.md`, "The paper, digested" 5), and the NNDO-SMBC controller that feeds its
//! estimate forward.
//!
//! # Observer
//!
//! The composite disturbance `D` of the chain `x3' = g3 u + f + D` is estimated as
//! `D_hat = theta_hat^T phi(x)` with `x = [e, e', e''] = [x1 - yd, x2 - yd', x3 - yd'']`
//! and an auxiliary state `mu`:
//!
//! ```text
//! mu'        = -w mu + w y'' + f + g3 u + D_hat        (y'' = x3)
//! tau        = y'' - mu            =>   tau' = -w tau + D - D_hat
//! theta_hat' = lambda tau phi(x),  projected onto |theta_hat| <= m_theta
//! u          = u_SMBC - D_hat / g3
//! ```
//!
//! # Channel: where the disturbance is estimated (`observer_channel` in a gains file)
//!
//! * `acceleration` (default, the paper's form above): `D` on `x3' = g3 u + f + D`,
//!   compensated by `u -= D_hat/g3`.
//! * `velocity`: the same observer on `x2' = x3 + D` ([`Observer::step_velocity`]):
//!
//!   ```text
//!   mu'  = -w mu + w x2 + x3 + D_hat,   tau = x2 - mu   =>   tau' = -w tau + D - D_hat
//!   ```
//!
//!   with the same network, adaptive law and projection, and the backstepping run on the
//!   corrected acceleration `x3 + D_hat` ([`Smbc::law_with_velocity_disturbance`]).
//!   Why: `x3 = (A1 P1 - A2 P2)/m` is computed from the measured pressures, and a force on
//!   the rod (load, friction, weight) acts on `x2' = x3 - F/m`, not on `x3'`. The paper's
//!   law differentiates along `x2' = x3`, so such a force biases `a1''` by `-k1 F/m` and
//!   leaves a steady position offset that the `x3`-channel observer cannot see (see
//!   [`crate::smbc`], "Integral action"). On this channel the estimate enters where the
//!   disturbance does. The channel has no valve in it (pure mechanics), so the observer
//!   may be faster than the 3 Hz valve; it should stay below the hydraulic mode (~30 Hz),
//!   whose pressure ringing the 20 % mass mismatch lets into `D`. `hil paper` uses this
//!   channel with `wn = 80 rad/s, zeta = 1` (`w = 160`, `lambda = 1224`;
//!   `fixtures/gains/nndo_smbc_bench.toml`, docs/paper.md).
//!
//!   With measurement filters (`pressure_filter_hz` for `x3`, `velocity_filter_hz` for
//!   `x2`; [`crate::filter`]) the observer compares the law's `x2` with the law's `x3`, so
//!   its residual is `x2_f' - x3_f = H_v (x3 + D) - H_p x3` and, within its bandwidth,
//!   `x3_f + D_hat = H_v x2'`: the corrected acceleration is the derivative of the velocity
//!   the law sees, through the velocity's corner, not the pressures'. That keeps the law's
//!   chain `x2' = x3` consistent, and it is why this law reacts to fast motion (the
//!   ~30 Hz stick-slip of `hil paper`'s ramp) more than the same law without the observer.
//!   The alternative, the observer's `x2` through the pressures' corner (residual
//!   `H_p D`), was measured and not kept (docs/paper.md, "The paper's velocity equation
//!   in x3").
//!
//! # Discretisation
//!
//! `tau` is propagated directly, by the exact solution of `tau' = -w tau + x3' - q` over one
//! period, with `x3` linear between samples (first-order hold, so `x3'` is the secant) and
//! `q = f + g3 u + D_hat` its mean over the period: `u` and `D_hat` are held (zero-order
//! hold, as the valve sees them), the state-dependent `f` and `g3` are averaged between the
//! two samples (trapezoid):
//!
//! ```text
//! a     = exp(-w dt)
//! q     = (f_{k-1} + f_k)/2 + (g3_{k-1} + g3_k)/2 u_{k-1} + D_hat_{k-1}
//! tau_k = a tau_{k-1} + (1 - a)/w * ((x3_k - x3_{k-1})/dt - q)
//! ```
//!
//! (`mu_k = x3_k - tau_k`). This is unconditionally stable for any `w dt` and exact for
//! piecewise-linear signals. Holding `f` at `f_{k-1}` instead (plain ZOH) leaves a residual
//! "disturbance" of about `f' dt/2` (17 m/s^3 on the 0.1 m, 0.325 Hz sine, because
//! `f = -wh^2 x2` changes fast) that the observer would learn. `q` uses the command actually
//! applied (after saturation) and the model's `g3` on its branch without the division floor:
//! otherwise saturation would look like a disturbance and wind the weights up. The weights are updated by forward Euler,
//! `theta_k = P(theta_{k-1} + lambda dt tau_k phi(x_k))`, with `P` the Euclidean projection
//! onto the ball `|theta| <= m_theta` (non-expansive, so the bound holds exactly at every
//! sample); the first update after a reset only initialises (`tau = 0`). A refused update
//! (non-finite input, bad `dt`) keeps the weights and restarts the `tau` filter the same way,
//! since the observer no longer knows what the valve held in between.
//!
//! # Choice of the open parameters (the paper gives none)
//!
//! | field | default | unit | why |
//! |---|---|---|---|
//! | `input_scale` | [0.2, 0.5, 5.0] | m, m/s, m/s^2 | half the 0.4 m stroke; the ~0.5 m/s full-flow speed (85 L/min on A1); 0.5 m/s reached in 0.1 s |
//! | `centres_per_axis` | 3 | - | a 3x3x3 grid at -1, 0, +1 (normalised): 27 neurons cover the scaled box; the whole update costs ~0.5 us |
//! | `width` | 1.0 | normalised | equal to the centre spacing: neighbours overlap at `exp(-1/2)`, no holes, no ill-conditioning |
//! | `bandwidth` (`w`) | 80 | rad/s | see below |
//! | `adaptation_rate` (`lambda`) | 306 | - | `lambda |phi(0)|^2 = 40^2`, see below |
//! | `theta_max` (`m_theta`) | 1e4 | m/s^3 | `|D_hat| <= m_theta |phi| ~ 2.3e4 m/s^3` near `x = 0`: about 12 V of authority at the nominal `g3 = 1964`, just above the 10 V the valve has |
//!
//! **Bandwidth.** With small tracking errors `phi(x) ~ phi(0)` and `D_hat' = lambda |phi|^2
//! tau`, so the observer is the linear filter
//! `D_hat'' + w D_hat' + lambda |phi|^2 D_hat = lambda |phi|^2 D`: second order with
//! `wn^2 = lambda |phi(0)|^2` and `2 zeta wn = w`. The grid gives `|phi(0)|^2 = 1 + 6/e +
//! 12/e^2 + 8/e^3 = 5.229`. We take `wn = 40 rad/s` (6.4 Hz) and `zeta = 1` (no overshoot):
//! `w = 80 rad/s`, `lambda = 1600/5.229 = 306`.
//!
//! * 2 ms period: `w dt = 0.16`; the discrete observer's poles are a double pole at
//!   `z ~ 0.923` (`exp(-40 dt)`), well inside the unit circle, with a factor 20 margin to
//!   the 1571 rad/s Nyquist rate.
//! * 33.5 Hz hydraulic mode (210.7 rad/s): a factor 5 above `wn`, so the observer does not
//!   try to cancel the pressure ringing (which is in `x3` and partly in `f`) and its estimate
//!   is not modulated by it.
//! * Disturbances: the paper's 0.325 Hz sine (2 rad/s) is estimated with a residual of
//!   `|1 - H| ~ 2 zeta w/wn = 10 %`; load steps settle in `~ 6/wn = 0.15 s`.
//! * The 3 Hz valve (18.85 rad/s) is not in the chain model. On the real valve the
//!   observer sees the valve lag as a disturbance; `wn` above the valve's bandwidth can
//!   make the compensation fight it. That is a property of the paper's design on this
//!   plant, to be checked in closed loop on bench_cylinder (not on the ideal chain).
//!
//! Measured on the ideal chain (`tests/it/nndo.rs`): see the test names and the README.

use serde::{Deserialize, Serialize};

use crate::gains::{GainsError, check_positive};
use crate::model::{FlowBranch, ModelTerms};
use crate::rbf::RbfNetwork;
use crate::smbc::{ChainState, EstimateChannel, Smbc, SmbcParams};
use crate::{Command, Controller, Measurement, ObserverDiagnostics, Reference, check_inputs};

/// Observer parameters (`[observer]` in a gains file). See the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObserverParams {
    /// Filter bandwidth `w`, rad/s.
    pub bandwidth: f64,
    /// Adaptation rate `lambda`.
    pub adaptation_rate: f64,
    /// Weight bound `m_theta` (Euclidean norm), m/s^3.
    pub theta_max: f64,
    /// Scales of `[e, e', e'']`, m, m/s, m/s^2.
    pub input_scale: [f64; 3],
    /// Grid centres per input axis.
    pub centres_per_axis: usize,
    /// Gaussian width `b`, normalised units.
    pub width: f64,
}

impl Default for ObserverParams {
    fn default() -> Self {
        Self {
            bandwidth: 80.0,
            adaptation_rate: 306.0,
            theta_max: 1e4,
            input_scale: [0.2, 0.5, 5.0],
            centres_per_axis: 3,
            width: 1.0,
        }
    }
}

impl ObserverParams {
    /// Checks every field (all positive; at most 9 centres per axis).
    pub fn validate(&self) -> Result<(), GainsError> {
        check_positive("observer.bandwidth", self.bandwidth)?;
        check_positive("observer.adaptation_rate", self.adaptation_rate)?;
        check_positive("observer.theta_max", self.theta_max)?;
        for (i, s) in self.input_scale.iter().enumerate() {
            check_positive(&format!("observer.input_scale[{i}]"), *s)?;
        }
        if !(1..=9).contains(&self.centres_per_axis) {
            return Err(GainsError::invalid(
                "observer.centres_per_axis",
                self.centres_per_axis as f64,
                "must be 1..=9",
            ));
        }
        check_positive("observer.width", self.width)
    }

    /// The network these parameters describe.
    pub fn network(&self) -> RbfNetwork {
        RbfNetwork::grid(self.input_scale.to_vec(), self.centres_per_axis, self.width)
    }
}

/// One observer update's outputs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObserverStep {
    /// `D_hat`, m/s^3.
    pub d_hat: f64,
    /// `tau`, m/s^2.
    pub tau: f64,
    /// `|theta_hat|` after the update.
    pub theta_norm: f64,
    /// True when the projection acted.
    pub projected: bool,
}

/// The RBF disturbance observer. See the [module docs](self).
#[derive(Debug, Clone, PartialEq)]
pub struct Observer {
    params: ObserverParams,
    net: RbfNetwork,
    theta: Vec<f64>,
    phi: Vec<f64>,
    tau: f64,
    last: Option<Held>,
    pending_terms: ModelTerms,
}

/// What the observer holds from the previous sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Held {
    x2: f64,
    x3: f64,
    f: f64,
    g3: f64,
    u: f64,
    d_hat: f64,
}

impl Observer {
    /// An observer with validated parameters and zero weights.
    pub fn new(params: ObserverParams) -> Result<Self, GainsError> {
        params.validate()?;
        let net = params.network();
        let n = net.len();
        Ok(Self {
            params,
            net,
            theta: vec![0.0; n],
            phi: vec![0.0; n],
            tau: 0.0,
            last: None,
            pending_terms: ModelTerms::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ObserverParams {
        &self.params
    }

    /// The network.
    pub fn network(&self) -> &RbfNetwork {
        &self.net
    }

    /// The weights `theta_hat`.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// Advances `tau` and the weights to this sample and returns `D_hat`. `terms` are the
    /// model terms measured now (`x3`, `f`, `g3`), `input = [e, e', e'']`. Call
    /// [`Observer::commit`] with the applied command afterwards.
    pub fn step(&mut self, dt: f64, terms: &ModelTerms, input: [f64; 3]) -> ObserverStep {
        // q over the last period: u and D_hat held, f and g3 trapezoidal.
        let rate = self.last.map(|prev| {
            let g3_now = terms.g3(FlowBranch::of(prev.u));
            let q = 0.5 * (prev.f + terms.f) + 0.5 * (prev.g3 + g3_now) * prev.u + prev.d_hat;
            (terms.x3 - prev.x3) / dt - q
        });
        self.advance(dt, rate, terms, 0.0, input)
    }

    /// The same observer on the velocity channel `x2' = x3 + D` (a load force `F` enters
    /// there as `D = -F/m`): `tau = x2 - mu`, `mu' = -w mu + w x2 + x3 + D_hat`, so
    /// `tau' = -w tau + D - D_hat`, discretised as [`Observer::step`] with `x3`
    /// trapezoidal between the samples and `D_hat` held. `x2` is the measured velocity (m/s),
    /// `terms.x3` the model's hydraulic acceleration. No [`Observer::commit`] is needed (the
    /// valve command does not enter this channel); calling it is harmless.
    pub fn step_velocity(
        &mut self,
        dt: f64,
        x2: f64,
        terms: &ModelTerms,
        input: [f64; 3],
    ) -> ObserverStep {
        let rate = self.last.map(|prev| {
            let q = 0.5 * (prev.x3 + terms.x3) + prev.d_hat;
            (x2 - prev.x2) / dt - q
        });
        self.advance(dt, rate, terms, x2, input)
    }

    /// One observer sample: `rate` is `y' - q` over the last period (the channel's measured
    /// rate minus its known part and the held estimate), `None` on the first sample.
    fn advance(
        &mut self,
        dt: f64,
        rate: Option<f64>,
        terms: &ModelTerms,
        x2: f64,
        input: [f64; 3],
    ) -> ObserverStep {
        self.net.activations(&input, &mut self.phi);
        let mut projected = false;
        if let Some(rate) = rate {
            let w = self.params.bandwidth;
            let a = (-w * dt).exp();
            self.tau = a * self.tau + (1.0 - a) / w * rate;
            let k = self.params.adaptation_rate * dt * self.tau;
            for (t, p) in self.theta.iter_mut().zip(&self.phi) {
                *t += k * p;
            }
            let norm = self.norm();
            if norm > self.params.theta_max {
                let r = self.params.theta_max / norm;
                self.theta.iter_mut().for_each(|t| *t *= r);
                projected = true;
            }
        }
        let d_hat = RbfNetwork::output(&self.theta, &self.phi);
        self.last = Some(Held {
            x2,
            x3: terms.x3,
            f: terms.f,
            g3: 0.0,
            u: 0.0,
            d_hat,
        });
        self.pending_terms = *terms;
        ObserverStep {
            d_hat,
            tau: self.tau,
            theta_norm: self.norm(),
            projected,
        }
    }

    /// Sets the weights to the smallest (minimum-norm) ones whose estimate at the current
    /// sample is `d0`, `theta = d0 phi / |phi|^2`, projected onto the bound, and returns the
    /// estimate they give: the bumpless start ([`crate::smbc::Start::Bumpless`]). Call it
    /// after the sample's [`Observer::step`] / [`Observer::step_velocity`]; the held estimate
    /// is updated, so the next sample's filter sees it. A non-finite `d0` or a zero `phi`
    /// leaves the weights as they are.
    pub fn start_at(&mut self, d0: f64) -> f64 {
        let phi2: f64 = self.phi.iter().map(|p| p * p).sum();
        if phi2 > 0.0 && d0.is_finite() {
            for (t, p) in self.theta.iter_mut().zip(&self.phi) {
                *t = d0 * p / phi2;
            }
            let norm = self.norm();
            if norm > self.params.theta_max {
                let r = self.params.theta_max / norm;
                self.theta.iter_mut().for_each(|t| *t *= r);
            }
        }
        let d_hat = RbfNetwork::output(&self.theta, &self.phi);
        if let Some(held) = self.last.as_mut() {
            held.d_hat = d_hat;
        }
        d_hat
    }

    /// Records the command `u` (V) applied until the next sample, after saturation.
    pub fn commit(&mut self, u: f64) {
        let g3 = self.pending_terms.g3(FlowBranch::of(u));
        if let Some(held) = self.last.as_mut() {
            held.u = u;
            held.g3 = g3;
        }
    }

    /// `|theta_hat|`.
    pub fn norm(&self) -> f64 {
        self.theta.iter().map(|t| t * t).sum::<f64>().sqrt()
    }

    /// Forgets the held sample (the next step re-initialises `tau = 0`) but keeps the
    /// weights: used when an update is refused, because the command the valve held since
    /// is then unknown to the observer.
    pub fn restart_filter(&mut self) {
        self.tau = 0.0;
        self.last = None;
    }

    /// Zero weights, `tau = 0`, next step re-initialises.
    pub fn reset(&mut self) {
        self.theta.iter_mut().for_each(|t| *t = 0.0);
        self.tau = 0.0;
        self.last = None;
    }
}

/// NNDO-SMBC parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NndoSmbcParams {
    /// The sliding-mode law.
    pub smbc: SmbcParams,
    /// The observer.
    pub observer: ObserverParams,
}

/// SMBC with the observer's estimate fed forward: `u = u_SMBC - D_hat/g3`.
#[derive(Debug, Clone, PartialEq)]
pub struct NndoSmbc {
    smbc: Smbc,
    observer: Observer,
}

impl NndoSmbc {
    /// A controller with validated parameters.
    pub fn new(params: NndoSmbcParams) -> Result<Self, GainsError> {
        Ok(Self {
            smbc: Smbc::new(params.smbc)?,
            observer: Observer::new(params.observer)?,
        })
    }

    /// The sliding-mode part.
    pub fn smbc(&self) -> &Smbc {
        &self.smbc
    }

    /// The observer.
    pub fn observer(&self) -> &Observer {
        &self.observer
    }

    /// One update on given chain states and model terms (the ideal-model entry point).
    /// `dt` must be positive and finite (checked by [`Controller::update`]).
    pub fn update_chain(
        &mut self,
        dt: f64,
        x: &ChainState,
        terms: &ModelTerms,
        r: &Reference,
    ) -> Command {
        let input = [x.x1 - r.pos, x.x2 - r.vel, x.x3 - r.acc];
        let bumpless = self.smbc.first_bumpless_sample();
        let (law, obs, out) = match self.smbc.params().estimate_channel {
            EstimateChannel::Acceleration => {
                let mut obs = self.observer.step(dt, terms, input);
                if bumpless {
                    // At steady state with the valve centred, x3' = 0 = g3 0 + f + D; the
                    // command (n_eq - D_hat)/g3 is then zero with n_eq = D_hat.
                    obs.d_hat = self.observer.start_at(-terms.f);
                    obs.theta_norm = self.observer.norm();
                    self.smbc.start_integral(x, terms.f, r, obs.d_hat);
                }
                let law = self.smbc.law(x, terms.f, r);
                let out = self.smbc.command(&law, terms, obs.d_hat);
                (law, obs, out)
            }
            EstimateChannel::Velocity => {
                let mut obs = self.observer.step_velocity(dt, x.x2, terms, input);
                if bumpless {
                    // At steady state x2' = 0 = x3 + D: the pressures hold the load.
                    obs.d_hat = self.observer.start_at(-x.x3);
                    obs.theta_norm = self.observer.norm();
                    let corrected = ChainState {
                        x3: x.x3 + obs.d_hat,
                        ..*x
                    };
                    self.smbc.start_integral(&corrected, terms.f, r, 0.0);
                }
                let law = self
                    .smbc
                    .law_with_velocity_disturbance(x, terms.f, r, obs.d_hat);
                let out = self.smbc.command(&law, terms, 0.0);
                (law, obs, out)
            }
        };
        self.observer.commit(out.volts);
        out.to_command(
            &law,
            Some(ObserverDiagnostics {
                d_hat: obs.d_hat,
                tau: obs.tau,
                theta_norm: obs.theta_norm,
                projected: obs.projected,
                u_comp: out.u_comp,
            }),
        )
    }
}

impl Controller for NndoSmbc {
    fn name(&self) -> &'static str {
        "nndo-smbc"
    }

    fn update(&mut self, dt: f64, measurement: &Measurement, reference: &Reference) -> Command {
        if let Some(fault) = check_inputs(dt, measurement, reference) {
            self.observer.restart_filter();
            return Command::refused(fault);
        }
        let m = self.smbc.filter(dt, measurement);
        let (x, terms) = self.smbc.measure(&m);
        let c = self.update_chain(dt, &x, &terms, reference);
        self.smbc
            .integrate(dt, c.diagnostics.tracking_error, c.volts, c.saturated);
        c
    }

    fn reset(&mut self) {
        self.observer.reset();
        Controller::reset(&mut self.smbc);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smbc::Start;

    #[test]
    fn tau_filter_matches_the_exact_solution_for_a_constant_disturbance() {
        // Open loop: x3' = D constant, q = 0 (no u, f, D_hat with a tiny adaptation rate).
        let mut obs = Observer::new(ObserverParams {
            adaptation_rate: 1e-12,
            ..ObserverParams::default()
        })
        .unwrap();
        let (d, dt, w) = (100.0, 0.002, 80.0);
        let mut x3 = 0.0;
        let mut tau = 0.0;
        for _ in 0..500 {
            let terms = ModelTerms {
                x3,
                ..ModelTerms::default()
            };
            tau = obs.step(dt, &terms, [0.0; 3]).tau;
            obs.commit(0.0);
            x3 += d * dt;
        }
        // tau(t) = D/w (1 - exp(-w t)) with t = 499 dt ~ 1 s.
        let t = 499.0 * dt;
        assert!((tau - d / w * (1.0 - (-w * t).exp())).abs() < 1e-9, "{tau}");
    }

    #[test]
    fn velocity_tau_filter_matches_the_exact_solution() {
        // Open loop on x2' = x3 + D with x3 = 0: tau' = -w tau + D (no adaptation).
        let mut obs = Observer::new(ObserverParams {
            adaptation_rate: 1e-12,
            ..ObserverParams::default()
        })
        .unwrap();
        let (d, dt, w) = (3.0, 0.002, 80.0);
        let mut x2 = 0.0;
        let mut tau = 0.0;
        for _ in 0..500 {
            tau = obs
                .step_velocity(dt, x2, &ModelTerms::default(), [0.0; 3])
                .tau;
            x2 += d * dt;
        }
        let t = 499.0 * dt;
        assert!((tau - d / w * (1.0 - (-w * t).exp())).abs() < 1e-9, "{tau}");
    }

    fn rms(v: impl Iterator<Item = f64>) -> f64 {
        let (sum, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
        (sum / n as f64).sqrt()
    }

    /// Closed loop on the ideal chain with a velocity-channel `d2(t)`: returns per sample
    /// `(t, e1, d2 - D_hat, tau, |theta|)`.
    fn velocity_loop(
        observer: ObserverParams,
        ki: f64,
        d2: &dyn Fn(f64) -> f64,
    ) -> Vec<(f64, f64, f64, f64, f64)> {
        let mut ctrl = NndoSmbc::new(NndoSmbcParams {
            smbc: SmbcParams {
                estimate_channel: EstimateChannel::Velocity,
                ..crate::smbc::tests::moderate(ki)
            },
            observer,
        })
        .unwrap();
        let r = Reference::hold(0.0);
        let log = crate::smbc::tests::simulate_velocity_disturbance(
            ChainState::default(),
            100.0,
            0.002,
            6.0,
            d2,
            &mut |dt, x, terms| {
                let c = ctrl.update_chain(dt, x, terms, &r);
                ctrl.smbc
                    .integrate(dt, c.diagnostics.tracking_error, c.volts, c.saturated);
                c
            },
        );
        log.iter()
            .map(|(t, x, c)| {
                let o = c.diagnostics.observer.unwrap();
                (*t, x.x1, d2(*t) - o.d_hat, o.tau, o.theta_norm)
            })
            .collect()
    }

    fn window(
        log: &[(f64, f64, f64, f64, f64)],
        from: f64,
        to: f64,
        f: impl Fn(&(f64, f64, f64, f64, f64)) -> f64,
    ) -> f64 {
        rms(log.iter().filter(|s| s.0 >= from && s.0 < to).map(f))
    }

    #[test]
    fn velocity_observer_converges_to_a_constant_disturbance() {
        // A 1.5 kN load on a 1 t mass: d2 = -1.5 m/s^2, estimated where it enters.
        let d2 = -1.5;
        let obs = ObserverParams::default();
        let log = velocity_loop(obs, 0.0, &|_| d2);
        let first = window(&log, 0.0, 1.0, |s| s.2);
        let last = window(&log, 5.0, 6.0, |s| s.2);
        assert!(last < 1e-3 * first, "D - D_hat: {last} vs {first}");
        let tau_first = window(&log, 0.0, 1.0, |s| s.3);
        let tau_last = window(&log, 5.0, 6.0, |s| s.3);
        assert!(
            tau_last < 1e-3 * tau_first,
            "tau: {tau_last} vs {tau_first}"
        );
        assert!(log.iter().all(|s| s.4 <= obs.theta_max));
        // The estimate removes the steady offset without any integral action: the
        // paper's law alone settles at (c + k1 + k2 + h) d2 / (k1 + h (c k1 + k1 k2 + 1)).
        let offset = (1.0 + 5.0 + 5.0 + 20.0) * d2 / (5.0 + 20.0 * (5.0 + 25.0 + 1.0));
        let e_last = window(&log, 5.0, 6.0, |s| s.1);
        assert!(e_last < 1e-3 * offset.abs(), "{e_last} vs {offset}");
    }

    #[test]
    fn velocity_observer_tracks_a_sinusoidal_disturbance() {
        // The comparison cases' load shape: 1 +- 1 kN at 1 Hz on 1 t. With wn = 40 rad/s,
        // zeta = 1 the residual at 6.3 rad/s is about 2 zeta w/wn = 31 %.
        let d2 = |t: f64| -1.0 - (2.0 * std::f64::consts::PI * t).sin();
        let obs = ObserverParams::default();
        let log = velocity_loop(obs, 0.0, &d2);
        let first = window(&log, 0.0, 1.0, |s| s.2);
        let last = window(&log, 5.0, 6.0, |s| s.2);
        let amplitude = std::f64::consts::FRAC_1_SQRT_2; // RMS of the sine part
        assert!(last < 0.4 * amplitude, "{last}");
        // Against no estimate at all (D_hat = 0: the residual is d2 itself).
        let unestimated = window(&log, 5.0, 6.0, |s| d2(s.0));
        assert!(last < 0.25 * unestimated, "{last} vs {unestimated}");
        assert!(last < first, "{last} vs {first}");
        assert!(log.iter().all(|s| s.4 <= obs.theta_max));
        // And the tracking error is far below the paper's law without the estimate.
        let mut plain = Smbc::new(crate::smbc::tests::moderate(0.0)).unwrap();
        let r = Reference::hold(0.0);
        let without = crate::smbc::tests::simulate_velocity_disturbance(
            ChainState::default(),
            100.0,
            0.002,
            6.0,
            &d2,
            &mut |dt, x, terms| {
                let c = plain.update_chain(x, terms, &r);
                plain.integrate(dt, c.diagnostics.tracking_error, c.volts, c.saturated);
                c
            },
        );
        let e_without = rms(without.iter().filter(|s| s.0 >= 5.0).map(|s| s.1.x1));
        let e_with = window(&log, 5.0, 6.0, |s| s.1);
        assert!(e_with < 0.5 * e_without, "{e_with} vs {e_without}");
    }

    #[test]
    fn bumpless_start_holds_a_loaded_rod_at_rest() {
        // A 1.5 kN load on a 1 t mass held at equilibrium (x3 = 1.5 balances d2 = -1.5):
        // started from zero weights the observer must learn the load and the rod moves;
        // started bumpless (D_hat = -x3 on the first sample) nothing moves at all.
        let d2 = -1.5;
        let x0 = ChainState {
            x3: -d2,
            ..ChainState::default()
        };
        let run = |start: Start| {
            let mut ctrl = NndoSmbc::new(NndoSmbcParams {
                smbc: SmbcParams {
                    estimate_channel: EstimateChannel::Velocity,
                    start,
                    ..crate::smbc::tests::moderate(0.0)
                },
                observer: ObserverParams::default(),
            })
            .unwrap();
            let r = Reference::hold(0.0);
            let log = crate::smbc::tests::simulate_velocity_disturbance(
                x0,
                100.0,
                0.002,
                2.0,
                &|_| d2,
                &mut |dt, x, terms| {
                    let c = ctrl.update_chain(dt, x, terms, &r);
                    assert!(c.diagnostics.observer.unwrap().theta_norm <= 1e4);
                    c
                },
            );
            let first = log[0].2.diagnostics.observer.unwrap().d_hat;
            let max_e = log.iter().map(|s| s.1.x1.abs()).fold(0.0, f64::max);
            (first, max_e)
        };
        let (d_zero, e_zero) = run(Start::Zero);
        let (d_started, e_started) = run(Start::Bumpless);
        assert_eq!(d_zero, 0.0);
        assert!((d_started - d2).abs() < 1e-12, "{d_started}");
        assert!(e_zero > 1e-4, "{e_zero}");
        assert!(e_started < 1e-6 * e_zero, "{e_started} vs {e_zero}");
    }
}
