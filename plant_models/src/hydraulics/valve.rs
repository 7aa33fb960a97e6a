//! The 4/3 proportional directional valve: spool dynamics and the four metering edges.
//!
//! # Spool dynamics and units (why metres per ampere)
//!
//! Table 1 gives the valve as 2nd order, 3 Hz, damping 0.8, and the paper identified
//!
//! ```text
//! G1(s) = x_v(s)/i(s) = 22.21 / (s^2 + 30.16 s + 355.3)
//! ```
//!
//! from amplifier current to spool displacement. `2*pi*3 Hz = 18.85 rad/s` squared is
//! 355.3 and `2*0.8*18.85 = 30.16`: Table 1 and G1 agree on the denominator. The paper
//! states no units; we read `i` in mA and `x_v` in mm, which is the same number in SI
//! (m/A), so the spool gain is `k_s = 22.21/355.3 = 0.06251 m/A` and
//!
//! ```text
//! x_v'' = wn^2 * (k_s * g_f * i + x_off - x_v) - 2*zeta*wn * x_v'
//! ```
//!
//! reproduces G1 exactly (`g_f` = 1 and `x_off` = 0 unless a valve fault is active).
//! At the full 300 mA (10 V) the spool settles at `0.06251*0.3 = 18.75 mm`, which we take
//! as the stroke at which the metering edges are fully open, so that the normalised spool
//! position `s = x_v/x_max` is 1 at full command. (18.75 mm is long for a real valve of this
//! size, a few mm would be usual: the paper's units are not stated. Nothing downstream uses
//! the absolute spool travel, only `s`, so the choice only fixes the G1 gain.)
//!
//! The spool ODE is linear, so it is integrated *exactly* for a zero-order-hold current
//! (matrix exponential of the 2x2 system, cached per step size): the spool contributes no
//! integration error, and its frequency response is G1 up to the hold itself.
//!
//! # Metering edges
//!
//! A critical-centre 4/3 valve, `s > 0` opening P->A and B->T, `s < 0` opening P->B and
//! A->T. Each edge passes the laminar-regularised orifice flow of
//! [`orifice_flow`] scaled by its area fraction
//! `a(s) = curve(clamp((s - o)/(1 - o), 0, 1))`, where `o` is the overlap (positive: dead band,
//! negative: underlap, both as a fraction of the stroke) and `curve` the optional flow-gain
//! curve (area fraction vs. opening, linear by default). A laminar clearance leakage
//! `G_lk*dp` flows through every edge whatever the spool position, so a centred valve holds
//! each port near `(Ps + Pr)/2` rather than at an undefined pressure.
//!
//! ```text
//! Q_A = k*a(s)*f(Ps - pA) - k*a(-s)*f(pA - Pr) + G_lk*(Ps - pA) - G_lk*(pA - Pr)
//! Q_B = k*a(-s)*f(Ps - pB) - k*a(s)*f(pB - Pr) + G_lk*(Ps - pB) - G_lk*(pB - Pr)
//! k   = Q_N / f(dp_N)        (f the regularised square root)
//! ```
//!
//! # Parameters
//!
//! | field | default | unit | source |
//! |---|---|---|---|
//! | `natural_frequency` | 3.0 | Hz | Table 1 |
//! | `damping` | 0.8 | - | Table 1 |
//! | `spool_gain` | 0.0625106 | m/A | G1 numerator/denominator, 22.21/355.3 |
//! | `spool_stroke` | 0.0187532 | m | `spool_gain` * 300 mA (full command) |
//! | `rated_flow` | 1.41667e-3 (85 L/min) | m^3/s | Table 1 "max flow 85 L/min" |
//! | `rated_pressure_drop` | 10e6 | Pa per edge | estimate: the P->A drop at full-open, no-load extension with Ps = 15 MPa is 10.3 MPa, so 85 L/min is the bench's maximum flow |
//! | `laminar_transition_pressure` | 1e5 | Pa | estimate, critical flow number 1000 at 1 mm opening |
//! | `overlap` | 0.0 | fraction of stroke | critical centre (paper: 3-position 4-way) |
//! | `edge_leakage` | 1.7e-13 | m^3/(s*Pa) | estimate, 0.1 L/min per edge at 10 MPa |
//! | `flow_gain_curve` | none (linear) | [[opening, area fraction], ...] | - |

use serde::{Deserialize, Serialize};

use super::orifice::{flow_coefficient, orifice_flow};
use crate::config::Validator;

/// Valve parameters (`[valve]` in a parameter file). See the [module docs](self).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValveParams {
    /// Spool natural frequency, Hz.
    pub natural_frequency: f64,
    /// Spool damping ratio.
    pub damping: f64,
    /// Steady-state spool displacement per ampere, m/A.
    pub spool_gain: f64,
    /// Spool displacement at which the metering edges are fully open, m.
    pub spool_stroke: f64,
    /// Flow through one fully open metering edge at `rated_pressure_drop`, m^3/s.
    pub rated_flow: f64,
    /// Pressure drop across one metering edge at which `rated_flow` is rated, Pa.
    pub rated_pressure_drop: f64,
    /// Laminar/turbulent transition pressure of the orifice law, Pa.
    pub laminar_transition_pressure: f64,
    /// Overlap as a fraction of the stroke (positive: dead band; negative: underlap).
    pub overlap: f64,
    /// Laminar clearance leakage conductance of each edge, m^3/(s*Pa).
    pub edge_leakage: f64,
    /// Optional flow-gain curve: `[opening, area fraction]` points from `[0, 0]` to
    /// `[1, 1]`, opening strictly increasing, area fraction non-decreasing.
    pub flow_gain_curve: Option<Vec<[f64; 2]>>,
}

impl Default for ValveParams {
    fn default() -> Self {
        let spool_gain = 22.21 / 355.3;
        Self {
            natural_frequency: 3.0,
            damping: 0.8,
            spool_gain,
            spool_stroke: spool_gain * 0.3,
            rated_flow: 85.0 / 60_000.0,
            rated_pressure_drop: 10e6,
            laminar_transition_pressure: 1e5,
            overlap: 0.0,
            edge_leakage: 1.7e-13,
            flow_gain_curve: None,
        }
    }
}

impl ValveParams {
    /// Checks the parameters (field names relative to the caller's section).
    pub fn validate(&self, v: &mut Validator) {
        v.positive("natural_frequency", self.natural_frequency);
        v.positive("damping", self.damping);
        v.positive("spool_gain", self.spool_gain);
        v.positive("spool_stroke", self.spool_stroke);
        v.positive("rated_flow", self.rated_flow);
        v.positive("rated_pressure_drop", self.rated_pressure_drop);
        v.positive(
            "laminar_transition_pressure",
            self.laminar_transition_pressure,
        );
        v.in_range("overlap", self.overlap, -0.5, 0.5);
        v.non_negative("edge_leakage", self.edge_leakage);
        if let Some(curve) = &self.flow_gain_curve {
            let field = "flow_gain_curve";
            if curve.len() < 2 {
                v.fail(field, "needs at least two points, [0, 0] and [1, 1]");
                return;
            }
            if curve.iter().flatten().any(|x| !x.is_finite()) {
                v.fail(field, "must contain finite numbers only");
                return;
            }
            if curve[0] != [0.0, 0.0] {
                v.fail(field, format!("must start at [0, 0], got {:?}", curve[0]));
            }
            let last = curve[curve.len() - 1];
            if last[0] != 1.0 || !(0.0..=1.0).contains(&last[1]) || last[1] <= 0.0 {
                v.fail(
                    field,
                    format!("must end at [1, y] with 0 < y <= 1, got {last:?}"),
                );
            }
            for w in curve.windows(2) {
                if w[1][0] <= w[0][0] || w[1][1] < w[0][1] {
                    v.fail(
                        field,
                        format!(
                            "openings must increase and area fractions must not decrease: {:?} then {:?}",
                            w[0], w[1]
                        ),
                    );
                    break;
                }
            }
        }
    }
}

/// 2nd-order spool, integrated exactly for a current held over each step.
#[derive(Debug, Clone)]
pub struct Spool {
    wn: f64,
    zeta: f64,
    gain: f64,
    stroke: f64,
    x: f64,
    v: f64,
    /// (step size bits, Phi, Gamma) of the last step size used.
    cache: Option<(u64, [[f64; 2]; 2], [f64; 2])>,
}

impl Spool {
    /// A centred spool at rest.
    pub fn new(params: &ValveParams) -> Self {
        Self {
            wn: 2.0 * std::f64::consts::PI * params.natural_frequency,
            zeta: params.damping,
            gain: params.spool_gain,
            stroke: params.spool_stroke,
            x: 0.0,
            v: 0.0,
            cache: None,
        }
    }

    /// Spool displacement, m.
    pub fn position(&self) -> f64 {
        self.x
    }

    /// Spool velocity, m/s.
    pub fn velocity(&self) -> f64 {
        self.v
    }

    /// Displacement as a fraction of the stroke (1 = fully open towards P->A).
    pub fn normalised(&self) -> f64 {
        self.x / self.stroke
    }

    /// The stroke, m.
    pub fn stroke(&self) -> f64 {
        self.stroke
    }

    /// Steady-state displacement per ampere, m/A.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// Sets the spool state (m, m/s).
    pub fn set_state(&mut self, x: f64, v: f64) {
        self.x = x;
        self.v = v;
    }

    /// Advances by `h` with the current `i` (A) held: the displacement tends to `gain*i`.
    pub fn step(&mut self, h: f64, i: f64) {
        self.step_to_target(h, self.gain * i);
    }

    /// Advances by `h` with the steady-state target displacement `target` (m) held.
    pub fn step_to_target(&mut self, h: f64, target: f64) {
        let key = h.to_bits();
        let (phi, gamma) = match &self.cache {
            Some((k, phi, gamma)) if *k == key => (*phi, *gamma),
            _ => {
                let (phi, gamma) = discretise(self.wn, self.zeta, h);
                self.cache = Some((key, phi, gamma));
                (phi, gamma)
            }
        };
        let x = phi[0][0] * self.x + phi[0][1] * self.v + gamma[0] * target;
        let v = phi[1][0] * self.x + phi[1][1] * self.v + gamma[1] * target;
        self.x = x;
        self.v = v;
    }
}

/// Exact zero-order-hold discretisation of `x'' = wn^2 (r - x) - 2 zeta wn x'`.
///
/// Returns `Phi = exp(A h)` and `Gamma = (int_0^h exp(A t) dt) B` by scaling and squaring of
/// the augmented 3x3 matrix `[[A, B], [0, 0]] h` with a 16-term Taylor series: deterministic
/// and exact to rounding for any `zeta` (under-, critically or over-damped).
fn discretise(wn: f64, zeta: f64, h: f64) -> ([[f64; 2]; 2], [f64; 2]) {
    let mut m = [[0.0; 3]; 3];
    m[0][1] = h;
    m[1][0] = -wn * wn * h;
    m[1][1] = -2.0 * zeta * wn * h;
    m[1][2] = wn * wn * h;
    let norm = m.iter().flatten().fold(0.0_f64, |a, &b| a.max(b.abs())) * 3.0;
    let mut squarings = 0;
    let mut scale = 1.0;
    while norm * scale > 0.5 {
        scale *= 0.5;
        squarings += 1;
    }
    for row in &mut m {
        for x in row.iter_mut() {
            *x *= scale;
        }
    }
    let mul = |a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]| {
        let mut c = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        c
    };
    let mut e = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut term = e;
    for n in 1..=16 {
        term = mul(&term, &m);
        for row in &mut term {
            for x in row.iter_mut() {
                *x /= n as f64;
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                e[i][j] += term[i][j];
            }
        }
    }
    for _ in 0..squarings {
        e = mul(&e, &e);
    }
    ([[e[0][0], e[0][1]], [e[1][0], e[1][1]]], [e[0][2], e[1][2]])
}

/// Flows from the valve into the two cylinder ports, with their pressure slopes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PortFlows {
    /// Flow into port A (cap side), m^3/s.
    pub q_a: f64,
    /// d(q_a)/d(p_a), m^3/(s*Pa) (negative).
    pub dqa_dpa: f64,
    /// Flow into port B (rod side), m^3/s.
    pub q_b: f64,
    /// d(q_b)/d(p_b), m^3/(s*Pa) (negative).
    pub dqb_dpb: f64,
}

/// The four metering edges of the critical-centre valve.
#[derive(Debug, Clone, PartialEq)]
pub struct Metering {
    k: f64,
    p_t: f64,
    overlap: f64,
    inv_span: f64,
    leak: f64,
    curve: Option<Vec<[f64; 2]>>,
}

impl Metering {
    /// Metering edges from validated parameters.
    pub fn new(params: &ValveParams) -> Self {
        Self {
            k: flow_coefficient(
                params.rated_flow,
                params.rated_pressure_drop,
                params.laminar_transition_pressure,
            ),
            p_t: params.laminar_transition_pressure,
            overlap: params.overlap,
            inv_span: 1.0 / (1.0 - params.overlap),
            leak: params.edge_leakage,
            curve: params.flow_gain_curve.clone(),
        }
    }

    /// Flow coefficient of a fully open edge, m^3/(s*Pa^0.5).
    pub fn flow_coefficient(&self) -> f64 {
        self.k
    }

    /// Laminar transition pressure, Pa.
    pub fn transition_pressure(&self) -> f64 {
        self.p_t
    }

    /// Clearance leakage conductance per edge, m^3/(s*Pa).
    pub fn edge_leakage(&self) -> f64 {
        self.leak
    }

    /// Area fraction (0..1) of an edge that opens for positive `z` (normalised spool
    /// displacement in that edge's opening direction).
    #[inline]
    pub fn opening(&self, z: f64) -> f64 {
        let a = ((z - self.overlap) * self.inv_span).clamp(0.0, 1.0);
        match &self.curve {
            None => a,
            Some(c) => interpolate(c, a),
        }
    }

    /// Port flows for normalised spool position `s`, supply `ps`, return `pr` and port
    /// pressures `pa`, `pb` (all Pa).
    #[inline]
    pub fn flows(&self, s: f64, ps: f64, pr: f64, pa: f64, pb: f64) -> PortFlows {
        let a_pos = self.opening(s);
        let a_neg = self.opening(-s);
        let pa_in = orifice_flow(self.k * a_pos, ps - pa, self.p_t);
        let pa_out = orifice_flow(self.k * a_neg, pa - pr, self.p_t);
        let pb_in = orifice_flow(self.k * a_neg, ps - pb, self.p_t);
        let pb_out = orifice_flow(self.k * a_pos, pb - pr, self.p_t);
        let g = self.leak;
        PortFlows {
            q_a: pa_in.value - pa_out.value + g * (ps - pa) - g * (pa - pr),
            dqa_dpa: -pa_in.slope - pa_out.slope - 2.0 * g,
            q_b: pb_in.value - pb_out.value + g * (ps - pb) - g * (pb - pr),
            dqb_dpb: -pb_in.slope - pb_out.slope - 2.0 * g,
        }
    }
}

fn interpolate(curve: &[[f64; 2]], x: f64) -> f64 {
    for w in curve.windows(2) {
        if x <= w[1][0] {
            let t = (x - w[0][0]) / (w[1][0] - w[0][0]);
            return w[0][1] + t * (w[1][1] - w[0][1]);
        }
    }
    curve[curve.len() - 1][1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discretisation_matches_fine_rk4() {
        let p = ValveParams::default();
        let mut s = Spool::new(&p);
        s.set_state(0.001, -0.01);
        let h = 2e-3;
        s.step_to_target(h, 0.01);
        // reference: RK4 with 1000 sub-steps
        let wn = 2.0 * std::f64::consts::PI * 3.0;
        let z = 0.8;
        let f = |x: f64, v: f64| (v, wn * wn * (0.01 - x) - 2.0 * z * wn * v);
        let (mut x, mut v) = (0.001, -0.01);
        let n = 1000;
        let dt = h / n as f64;
        for _ in 0..n {
            let k1 = f(x, v);
            let k2 = f(x + 0.5 * dt * k1.0, v + 0.5 * dt * k1.1);
            let k3 = f(x + 0.5 * dt * k2.0, v + 0.5 * dt * k2.1);
            let k4 = f(x + dt * k3.0, v + dt * k3.1);
            x += dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
            v += dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        }
        assert!((s.position() - x).abs() < 1e-15, "{} vs {x}", s.position());
        assert!((s.velocity() - v).abs() < 1e-12);
    }

    #[test]
    fn full_current_gives_full_stroke() {
        let p = ValveParams::default();
        let mut s = Spool::new(&p);
        for _ in 0..2000 {
            s.step(2e-3, 0.3);
        }
        assert!((s.normalised() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn centred_valve_blocks_and_leaks_to_mid_pressure() {
        let m = Metering::new(&ValveParams::default());
        let f = m.flows(0.0, 15e6, 0.0, 7.5e6, 7.5e6);
        assert!(f.q_a.abs() < 1e-18 && f.q_b.abs() < 1e-18);
        let f = m.flows(0.0, 15e6, 0.0, 10e6, 5e6);
        assert!(f.q_a < 0.0 && f.q_b > 0.0);
        assert!(f.q_a.abs() < 1e-5);
    }

    #[test]
    fn flow_gain_curve_and_overlap() {
        let p = ValveParams {
            overlap: 0.1,
            flow_gain_curve: Some(vec![[0.0, 0.0], [0.5, 0.25], [1.0, 1.0]]),
            ..ValveParams::default()
        };
        let mut v = Validator::new();
        p.validate(&mut v);
        assert!(v.finish().is_ok());
        let m = Metering::new(&p);
        assert_eq!(m.opening(0.05), 0.0);
        assert!((m.opening(0.55) - 0.25).abs() < 1e-12);
        assert_eq!(m.opening(1.2), 1.0);
        let bad = ValveParams {
            flow_gain_curve: Some(vec![[0.0, 0.0], [0.6, 0.5], [0.5, 0.6], [1.0, 1.0]]),
            ..ValveParams::default()
        };
        let mut v = Validator::new();
        bad.validate(&mut v);
        assert_eq!(v.finish().unwrap_err().field, "flow_gain_curve");
    }
}
