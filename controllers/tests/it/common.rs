//! Shared helpers: the ideal integrator chain `x1' = x2, x2' = x3, x3' = g3 u + f + D`
//! with `f = -wh^2 x2` (the controller's drift at mid-stroke), simulated with RK4 on a fine
//! step under a zero-order-held command, and a closed loop around it.

use controllers::model::ModelTerms;
use controllers::smbc::ChainState;
use controllers::{Command, PlantModel, Reference};

/// Control period, s (the bench's 2 ms).
pub const DT: f64 = 0.002;
/// RK4 sub-steps per control period (20 us: `wh h = 0.004`).
pub const SUBSTEPS: usize = 100;

/// The chain's constants: the default model's nominal `g3` and `wh^2` at mid-stroke.
#[derive(Debug, Clone, Copy)]
pub struct Chain {
    pub g3: f64,
    pub wh2: f64,
}

impl Default for Chain {
    fn default() -> Self {
        let m = PlantModel::default();
        let (wh, _) = m.hydraulic_mode(0.5 * m.stroke);
        Self {
            g3: m.g3_nominal(),
            wh2: wh * wh,
        }
    }
}

impl Chain {
    pub fn terms(&self, x: &ChainState) -> ModelTerms {
        ModelTerms {
            g3_extend: self.g3,
            g3_retract: self.g3,
            f: -self.wh2 * x.x2,
            x3: x.x3,
        }
    }

    fn deriv(&self, x: [f64; 3], u: f64, d: f64) -> [f64; 3] {
        [x[1], x[2], self.g3 * u - self.wh2 * x[1] + d]
    }

    /// Advances one control period with `u` held; `dist(t)` is sampled at each RK4 stage.
    pub fn advance(&self, x: &mut ChainState, t0: f64, u: f64, dist: &dyn Fn(f64) -> f64) {
        let h = DT / SUBSTEPS as f64;
        let mut s = [x.x1, x.x2, x.x3];
        for i in 0..SUBSTEPS {
            let t = t0 + i as f64 * h;
            let add = |a: [f64; 3], k: [f64; 3], c: f64| {
                [a[0] + c * k[0], a[1] + c * k[1], a[2] + c * k[2]]
            };
            let k1 = self.deriv(s, u, dist(t));
            let k2 = self.deriv(add(s, k1, h / 2.0), u, dist(t + h / 2.0));
            let k3 = self.deriv(add(s, k2, h / 2.0), u, dist(t + h / 2.0));
            let k4 = self.deriv(add(s, k3, h), u, dist(t + h));
            for j in 0..3 {
                s[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
        *x = ChainState {
            x1: s[0],
            x2: s[1],
            x3: s[2],
        };
    }
}

/// A smooth reference: `0.2 + a sin(2 pi f t)` with exact derivatives.
pub fn sine_reference(t: f64, amplitude: f64, freq: f64) -> Reference {
    let w = 2.0 * std::f64::consts::PI * freq;
    let (s, c) = (w * t).sin_cos();
    Reference {
        pos: 0.2 + amplitude * s,
        vel: amplitude * w * c,
        acc: -amplitude * w * w * s,
        jerk: -amplitude * w * w * w * c,
    }
}

/// One sample of a closed-loop run.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub t: f64,
    pub e1: f64,
    pub d: f64,
    pub d_hat: f64,
    pub tau: f64,
    pub theta_norm: f64,
    #[allow(dead_code)]
    pub volts: f64,
    pub saturated: bool,
}

/// Runs `controller` on the chain for `duration` s, starting on the reference at rest.
pub fn run(
    chain: &Chain,
    duration: f64,
    reference: &dyn Fn(f64) -> Reference,
    dist: &dyn Fn(f64) -> f64,
    controller: &mut dyn FnMut(f64, &ChainState, &ModelTerms, &Reference) -> Command,
) -> Vec<Sample> {
    let r0 = reference(0.0);
    let mut x = ChainState {
        x1: r0.pos,
        x2: r0.vel,
        x3: r0.acc,
    };
    let steps = (duration / DT).round() as usize;
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        let t = k as f64 * DT;
        let r = reference(t);
        let terms = chain.terms(&x);
        let cmd = controller(DT, &x, &terms, &r);
        let obs = cmd.diagnostics.observer.unwrap_or_default();
        out.push(Sample {
            t,
            e1: x.x1 - r.pos,
            d: dist(t),
            d_hat: obs.d_hat,
            tau: obs.tau,
            theta_norm: obs.theta_norm,
            volts: cmd.volts,
            saturated: cmd.saturated,
        });
        chain.advance(&mut x, t, cmd.volts, dist);
    }
    out
}

/// RMS of `f(sample)` over samples with `t` in `[from, to)`.
pub fn rms(samples: &[Sample], from: f64, to: f64, f: impl Fn(&Sample) -> f64) -> f64 {
    let v: Vec<f64> = samples
        .iter()
        .filter(|s| s.t >= from && s.t < to)
        .map(|s| f(s).powi(2))
        .collect();
    (v.iter().sum::<f64>() / v.len() as f64).sqrt()
}
