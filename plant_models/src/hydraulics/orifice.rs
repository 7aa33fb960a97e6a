//! Orifice flow with a laminar region, and the smooth switching functions the rest of
//! the hydraulics is built from.
//!
//! # Why a laminar region
//!
//! The textbook sharp-edged orifice `Q = kq*a*sign(dp)*sqrt(|dp|)` has an infinite slope
//! `dQ/d(dp)` at `dp = 0`. Every closed-centre valve crosses `dp = 0` (a chamber whose
//! pressure equals supply or tank), and an implicit integrator linearises the flow there:
//! an infinite flow-pressure coefficient is an infinitely stiff, non-Lipschitz ODE. Real
//! orifices are laminar at small pressure drops (low Reynolds number), so the flow is
//! linear in `dp` near zero. We use the regularised law
//!
//! ```text
//! Q(dp) = k * dp / (dp^2 + p_t^2)^(1/4)
//! ```
//!
//! which is `k*sign(dp)*sqrt(|dp|)` for `|dp| >> p_t` (turbulent) and `k*dp/sqrt(p_t)` for
//! `|dp| << p_t` (laminar), C-infinity everywhere and monotonic. `p_t` plays the role of
//! Amesim's critical flow number: with `lambda = (d_h/nu)*sqrt(2*dp/rho)` and
//! `lambda_crit = 1000`, a 1 mm opening (`d_h ~ 2 mm`) in 32 cSt oil at 850 kg/m^3 turns
//! turbulent at `dp ~ 1.1e5 Pa`, the default `p_t`. At the rated pressure drop (10 MPa)
//! the law differs from the pure square root by 2.5e-5 relative.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `k` | flow coefficient `Cd*w*x*sqrt(2/rho)` at this opening | m^3/(s*Pa^0.5) |
//! | `dp` | pressure drop across the edge, upstream minus downstream | Pa |
//! | `p_t` | laminar/turbulent transition pressure | Pa |
//! | `Q` | volumetric flow, positive from upstream to downstream | m^3/s |

/// A value and its derivative with respect to the function's argument.
///
/// Every constitutive function in the hydraulics returns its own partial derivative so that
/// the implicit integrator gets an analytic Jacobian at the cost of a few multiplications.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WithSlope {
    /// The function value.
    pub value: f64,
    /// The derivative with respect to the argument.
    pub slope: f64,
}

/// Regularised orifice flow `k*dp/(dp^2 + p_t^2)^(1/4)` and its slope `dQ/d(dp)`.
///
/// `k` may be zero (closed edge); `p_t` must be > 0.
#[inline]
pub fn orifice_flow(k: f64, dp: f64, p_t: f64) -> WithSlope {
    if k == 0.0 {
        // closed edge: skip the roots (two of the four edges are closed at any time)
        return WithSlope {
            value: 0.0,
            slope: 0.0,
        };
    }
    let r = dp * dp + p_t * p_t;
    // q = r^-1/4; one division, two roots
    let q = 1.0 / r.sqrt().sqrt();
    let q2 = q * q;
    let value = k * dp * q;
    // d/d(dp) [dp * r^-1/4] = r^-5/4 * (dp^2/2 + p_t^2), and r^-5/4 = q^5
    let slope = k * (0.5 * dp * dp + p_t * p_t) * (q2 * q2 * q);
    WithSlope { value, slope }
}

/// The flow coefficient `k` for which [`orifice_flow`] passes `rated_flow` at `rated_dp`.
///
/// This makes the rated point exact despite the laminar regularisation.
pub fn flow_coefficient(rated_flow: f64, rated_dp: f64, p_t: f64) -> f64 {
    rated_flow * (rated_dp * rated_dp + p_t * p_t).sqrt().sqrt() / rated_dp
}

/// C1 ramp, a smooth `max(x, 0)` that is *exactly* zero for `x <= 0`, with its slope:
///
/// ```text
/// ramp(x, w) = 0             x <= 0
///            = x^2 / (2w)    0 < x < w
///            = x - w/2       x >= w
/// ```
///
/// Used for valves that are physically closed below a threshold (relief below cracking,
/// make-up check valve while the chamber is full): exactly no flow there, a continuous
/// slope for the integrator's Jacobian, and no transcendental function on the hot path.
#[inline]
pub fn ramp(x: f64, w: f64) -> WithSlope {
    if x <= 0.0 {
        WithSlope {
            value: 0.0,
            slope: 0.0,
        }
    } else if x < w {
        WithSlope {
            value: 0.5 * x * x / w,
            slope: x / w,
        }
    } else {
        WithSlope {
            value: x - 0.5 * w,
            slope: 1.0,
        }
    }
}

/// The cavitation floor: `ramp(x + w/2, w)`, so that the result is exactly `x` for
/// `x >= w/2`, exactly 0 for `x <= -w/2`, and C1 in between.
#[inline]
pub fn floor(x: f64, w: f64) -> WithSlope {
    ramp(x + 0.5 * w, w)
}

/// Inverse of [`floor`] on its increasing part: the `x >= -w/2` with `floor(x, w) == y`.
/// `y <= 0` gives `-w/2`, a chamber that is just full (no void, zero pressure).
pub fn floor_inverse(y: f64, w: f64) -> f64 {
    if y >= 0.5 * w {
        y
    } else {
        (2.0 * w * y.max(0.0)).sqrt() - 0.5 * w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orifice_is_turbulent_far_from_zero_and_laminar_near_it() {
        let k = 4.48e-7;
        let p_t = 1e5;
        let q = orifice_flow(k, 10e6, p_t).value;
        assert!((q / (k * 10e6_f64.sqrt()) - 1.0).abs() < 1e-4);
        let q_neg = orifice_flow(k, -10e6, p_t).value;
        assert_eq!(q, -q_neg);
        // laminar: linear near zero
        let s0 = orifice_flow(k, 0.0, p_t).slope;
        assert!((s0 - k / p_t.sqrt()).abs() / s0 < 1e-12);
        let q_small = orifice_flow(k, 10.0, p_t).value;
        assert!((q_small - s0 * 10.0).abs() / q_small < 1e-6);
    }

    #[test]
    fn orifice_slope_matches_finite_difference() {
        let k = 3.0e-7;
        let p_t = 1e5;
        for &dp in &[-2e7_f64, -3e5, -1e5, -1e3, 0.0, 5e2, 1e5, 2e5, 1e7] {
            let h = 1e-3 * (dp.abs() + p_t);
            let fd = (orifice_flow(k, dp + h, p_t).value - orifice_flow(k, dp - h, p_t).value)
                / (2.0 * h);
            let an = orifice_flow(k, dp, p_t).slope;
            assert!((fd - an).abs() <= 1e-5 * an.abs(), "dp={dp}: {fd} vs {an}");
        }
    }

    #[test]
    fn flow_coefficient_reproduces_the_rated_point() {
        let k = flow_coefficient(85.0 / 60_000.0, 10e6, 1e5);
        let q = orifice_flow(k, 10e6, 1e5).value;
        assert!((q - 85.0 / 60_000.0).abs() < 1e-15);
    }

    #[test]
    fn ramp_and_floor() {
        let w = 1e4;
        assert_eq!(ramp(-1.0, w).value, 0.0);
        assert_eq!(ramp(2e4, w).value, 1.5e4);
        assert_eq!(floor(3e6, w).value, 3e6);
        assert_eq!(floor(-6e3, w).value, 0.0);
        for &x in &[-1e9, -5e3, -1e3, 0.0, 1e3, 5e3, 1e6] {
            let y = floor(x, w).value;
            assert!(y >= 0.0 && y >= x);
            if x >= -5e3 {
                assert!(
                    (floor_inverse(y, w) - x).abs() < 1e-9 * (1.0 + x.abs()),
                    "{x}"
                );
            }
            let h = 0.1;
            let fd = (floor(x + h, w).value - floor(x - h, w).value) / (2.0 * h);
            assert!((fd - floor(x, w).slope).abs() < 1e-4, "{x}: {fd}");
        }
        assert_eq!(floor_inverse(0.0, w), -5e3);
    }
}
