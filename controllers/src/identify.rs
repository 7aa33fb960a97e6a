//! Plant identification by least squares: the check of an emulation against a bench.
//!
//! The paper identified its bench (section 5.1) as two transfer functions: amplifier
//! current to spool displacement, `G1(s) = 22.21/(s^2 + 30.16 s + 355.3)` (2nd order), and
//! spool displacement to rod displacement, `G2(s) = K/(s (s^2 + 2 zeta wn s + wn^2))`
//! (3rd order: an integrator and the hydraulic mode). A user checks the emulation — or
//! their own bench's recorded data — by fitting the same structures and comparing poles,
//! natural frequency, damping and gain.
//!
//! Method: an ARX model fitted by linear least squares on sampled data,
//!
//! ```text
//! y[k] + a1 y[k-1] + ... + a_na y[k-na] = b1 u[k-d] + ... + b_nb u[k-d-nb+1] + c
//! ```
//!
//! (`c` absorbs an operating-point offset), solved with an SVD. Poles map to continuous
//! time exactly, `s = ln(z)/T`, so a mode is read without the warping of a bilinear map.
//! The 3rd-order G2 has a pole at s = 0; rather than fit a marginally stable model, the
//! rod *velocity* is fitted with a 2nd-order model and the integrator added back
//! ([`fit_integrating`]), which is the same structure and far better conditioned.
//!
//! ARX is unbiased for equation-error noise only; on clean simulated data or a bench with
//! low sensor noise it is accurate. Excite with a chirp, PRBS or steps that cover the
//! band of interest (around the mode) and keep the operating point fixed (the hydraulic
//! damping depends on it).

use nalgebra::{Complex, DMatrix, DVector};
use thiserror::Error;

/// Why a fit failed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum IdentifyError {
    /// Input and output lengths differ.
    #[error("input has {input} samples, output {output}: they must be the same length")]
    Length {
        /// Input samples.
        input: usize,
        /// Output samples.
        output: usize,
    },
    /// Too few samples for the model order.
    #[error("{samples} samples are too few for a model with {params} parameters")]
    TooShort {
        /// Samples given.
        samples: usize,
        /// Parameters to fit.
        params: usize,
    },
    /// NaN or infinity in the data.
    #[error("{signal}[{index}] is not finite")]
    NotFinite {
        /// Which signal.
        signal: &'static str,
        /// Where.
        index: usize,
    },
    /// The sample period is not positive.
    #[error("sample period {0} s must be positive")]
    Period(f64),
    /// The data do not excite the model (rank-deficient regression).
    #[error("the least-squares problem is singular: the input does not excite the model")]
    Singular,
}

/// A fitted discrete ARX model.
#[derive(Debug, Clone, PartialEq)]
pub struct ArxFit {
    /// Denominator coefficients a1..a_na (the leading 1 is implied).
    pub a: Vec<f64>,
    /// Numerator coefficients b1..b_nb.
    pub b: Vec<f64>,
    /// Input delay in samples.
    pub delay: usize,
    /// Offset term.
    pub offset: f64,
    /// Sample period, s.
    pub dt: f64,
    /// RMS of the one-step prediction residual.
    pub residual_rms: f64,
    /// RMS of the output, for scale.
    pub output_rms: f64,
}

/// A pair of complex poles (or a real pole, `zeta >= 1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Natural frequency, rad/s.
    pub wn: f64,
    /// Damping ratio.
    pub zeta: f64,
}

impl Mode {
    /// Natural frequency in Hz.
    pub fn hz(&self) -> f64 {
        self.wn / (2.0 * std::f64::consts::PI)
    }
}

/// A continuous second-order system `K wn^2 / (s^2 + 2 zeta wn s + wn^2)`, optionally
/// behind an integrator (`K wn^2 / (s (s^2 + ...))`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondOrder {
    /// The complex mode.
    pub mode: Mode,
    /// Steady-state gain K (of the part without the integrator).
    pub gain: f64,
    /// Whether an integrator precedes it.
    pub integrating: bool,
}

impl SecondOrder {
    /// The transfer function as the paper writes it: numerator and the coefficients of
    /// the denominator's `s^2 + a1 s + a0`.
    pub fn paper_form(&self) -> (f64, f64, f64) {
        let w2 = self.mode.wn * self.mode.wn;
        (self.gain * w2, 2.0 * self.mode.zeta * self.mode.wn, w2)
    }

    /// `G(jw)` at `w` rad/s.
    pub fn response(&self, w: f64) -> Complex<f64> {
        let (num, a1, a0) = self.paper_form();
        let s = Complex::new(0.0, w);
        let mut den = s * s + s * a1 + a0;
        if self.integrating {
            den *= s;
        }
        Complex::new(num, 0.0) / den
    }
}

fn check(u: &[f64], y: &[f64], dt: f64, params: usize) -> Result<(), IdentifyError> {
    if u.len() != y.len() {
        return Err(IdentifyError::Length {
            input: u.len(),
            output: y.len(),
        });
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(IdentifyError::Period(dt));
    }
    if let Some(index) = u.iter().position(|v| !v.is_finite()) {
        return Err(IdentifyError::NotFinite {
            signal: "input",
            index,
        });
    }
    if let Some(index) = y.iter().position(|v| !v.is_finite()) {
        return Err(IdentifyError::NotFinite {
            signal: "output",
            index,
        });
    }
    if u.len() < 4 * params + 10 {
        return Err(IdentifyError::TooShort {
            samples: u.len(),
            params,
        });
    }
    Ok(())
}

/// Fits an ARX model of orders `na`, `nb` and input delay `delay` (samples, >= 0).
pub fn fit_arx(
    u: &[f64],
    y: &[f64],
    dt: f64,
    na: usize,
    nb: usize,
    delay: usize,
) -> Result<ArxFit, IdentifyError> {
    let params = na + nb + 1;
    check(u, y, dt, params)?;
    let start = na.max(delay + nb.saturating_sub(1));
    let rows = y.len() - start;
    let mut phi = DMatrix::zeros(rows, params);
    let mut rhs = DVector::zeros(rows);
    for r in 0..rows {
        let k = start + r;
        for i in 0..na {
            phi[(r, i)] = -y[k - 1 - i];
        }
        for j in 0..nb {
            phi[(r, na + j)] = u[k - delay - j];
        }
        phi[(r, na + nb)] = 1.0;
        rhs[r] = y[k];
    }
    // Columns of very different scale (pressures vs volts) make the SVD's rank cut-off
    // meaningless: scale each column to unit norm first.
    let mut scale = vec![1.0; params];
    for (c, s) in scale.iter_mut().enumerate() {
        let n = phi.column(c).norm();
        if n > 0.0 {
            *s = n;
            phi.column_mut(c).scale_mut(1.0 / n);
        }
    }
    let svd = phi.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-10 * smax {
        return Err(IdentifyError::Singular);
    }
    let theta = svd
        .solve(&rhs, 1e-12 * smax)
        .map_err(|_| IdentifyError::Singular)?;
    let theta: Vec<f64> = theta.iter().zip(&scale).map(|(t, s)| t / s).collect();
    let mut sum2 = 0.0;
    for r in 0..rows {
        let k = start + r;
        let mut pred = theta[na + nb];
        for i in 0..na {
            pred -= theta[i] * y[k - 1 - i];
        }
        for j in 0..nb {
            pred += theta[na + j] * u[k - delay - j];
        }
        sum2 += (y[k] - pred).powi(2);
    }
    let output_rms = (y[start..].iter().map(|v| v * v).sum::<f64>() / rows as f64).sqrt();
    Ok(ArxFit {
        a: theta[..na].to_vec(),
        b: theta[na..na + nb].to_vec(),
        delay,
        offset: theta[na + nb],
        dt,
        residual_rms: (sum2 / rows as f64).sqrt(),
        output_rms,
    })
}

impl ArxFit {
    /// Discrete poles (roots of `z^na + a1 z^(na-1) + ... + a_na`).
    pub fn discrete_poles(&self) -> Vec<Complex<f64>> {
        let n = self.a.len();
        if n == 0 {
            return Vec::new();
        }
        let mut c = DMatrix::zeros(n, n);
        for i in 0..n {
            c[(0, i)] = -self.a[i];
        }
        for i in 1..n {
            c[(i, i - 1)] = 1.0;
        }
        c.complex_eigenvalues().iter().copied().collect()
    }

    /// Continuous poles, `s = ln(z)/T`.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        self.discrete_poles()
            .iter()
            .map(|z| z.ln() / self.dt)
            .collect()
    }

    /// The complex modes (one per conjugate pair), by increasing frequency.
    pub fn modes(&self) -> Vec<Mode> {
        let mut m: Vec<Mode> = self
            .poles()
            .into_iter()
            .filter(|s| s.im > 1e-9)
            .map(|s| Mode {
                wn: s.norm(),
                zeta: -s.re / s.norm(),
            })
            .collect();
        m.sort_by(|a, b| a.wn.total_cmp(&b.wn));
        m
    }

    /// Steady-state gain `B(1)/A(1)`.
    pub fn dc_gain(&self) -> f64 {
        self.b.iter().sum::<f64>() / (1.0 + self.a.iter().sum::<f64>())
    }

    /// Reads a 2nd-order fit as `K wn^2/(s^2 + 2 zeta wn s + wn^2)`. `None` if the two
    /// poles are real (over-damped: then `zeta` is computed from the real pair).
    pub fn second_order(&self) -> Option<SecondOrder> {
        if self.a.len() != 2 {
            return None;
        }
        let p = self.poles();
        let mode = if p[0].im.abs() > 1e-9 {
            Mode {
                wn: p[0].norm(),
                zeta: -p[0].re / p[0].norm(),
            }
        } else {
            // Two real poles s1, s2: wn^2 = s1 s2, 2 zeta wn = -(s1 + s2).
            let (s1, s2) = (p[0].re, p[1].re);
            let wn = (s1 * s2).abs().sqrt();
            Mode {
                wn,
                zeta: -(s1 + s2) / (2.0 * wn),
            }
        };
        Some(SecondOrder {
            mode,
            gain: self.dc_gain(),
            integrating: false,
        })
    }
}

/// Fits `u -> y` as a 2nd-order system: 2 poles, 2 zeros' worth of numerator, delay 1
/// (a sampled continuous system's output responds one sample after its input).
pub fn fit_second_order(u: &[f64], y: &[f64], dt: f64) -> Result<SecondOrder, IdentifyError> {
    let fit = fit_arx(u, y, dt, 2, 2, 1)?;
    fit.second_order().ok_or(IdentifyError::Singular)
}

/// Fits `u -> y` as an integrator behind a 2nd-order system (the paper's G2 structure),
/// through the derivative of `y` (rod velocity when `y` is rod position). Pass the
/// measured velocity as `dy` when there is one; otherwise it is differenced from `y`.
pub fn fit_integrating(
    u: &[f64],
    y: &[f64],
    dy: Option<&[f64]>,
    dt: f64,
) -> Result<SecondOrder, IdentifyError> {
    let derived;
    let v = match dy {
        Some(v) => v,
        None => {
            check(u, y, dt, 5)?;
            derived = std::iter::once(0.0)
                .chain(y.windows(2).map(|w| (w[1] - w[0]) / dt))
                .collect::<Vec<_>>();
            &derived
        }
    };
    let mut g = fit_second_order(u, v, dt)?;
    g.integrating = true;
    Ok(g)
}

/// A pseudo-random binary sequence of +-1, `n` samples, each level held `hold` samples
/// (16-bit Fibonacci LFSR, taps 16, 14, 13, 11: period 65535). Holding longer moves its
/// energy to lower frequencies; choose `hold` so that `1/(hold*dt)` is above the band to
/// identify. Deterministic from `seed` (must not be 0).
pub fn prbs(n: usize, hold: usize, seed: u16) -> Vec<f64> {
    let mut lfsr = if seed == 0 { 0xACE1 } else { seed };
    let hold = hold.max(1);
    (0..n)
        .map(|i| {
            if i % hold == 0 {
                let bit = (lfsr ^ (lfsr >> 2) ^ (lfsr >> 3) ^ (lfsr >> 5)) & 1;
                lfsr = (lfsr >> 1) | (bit << 15);
            }
            if lfsr & 1 == 1 { 1.0 } else { -1.0 }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Simulates K wn^2/(s^2 + 2 zeta wn s + wn^2) finely with RK4 and samples it.
    fn simulate(wn: f64, zeta: f64, k: f64, u: &[f64], dt: f64) -> Vec<f64> {
        let sub = 50;
        let h = dt / sub as f64;
        let (mut x, mut v) = (0.0, 0.0);
        let mut out = Vec::with_capacity(u.len());
        for &ui in u {
            out.push(x);
            let f = |x: f64, v: f64| (v, k * wn * wn * ui - 2.0 * zeta * wn * v - wn * wn * x);
            for _ in 0..sub {
                let (a1, b1) = f(x, v);
                let (a2, b2) = f(x + 0.5 * h * a1, v + 0.5 * h * b1);
                let (a3, b3) = f(x + 0.5 * h * a2, v + 0.5 * h * b2);
                let (a4, b4) = f(x + h * a3, v + h * b3);
                x += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
                v += h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
            }
        }
        out
    }

    fn prbs(n: usize, hold: usize) -> Vec<f64> {
        super::prbs(n, hold, 0xACE1)
    }

    #[test]
    fn recovers_the_papers_g1_from_prbs_data() {
        // G1 = 22.21/(s^2 + 30.16 s + 355.3): wn 18.85, zeta 0.8, K 0.06251.
        let (wn, zeta, k) = (
            355.3f64.sqrt(),
            30.16 / (2.0 * 355.3f64.sqrt()),
            22.21 / 355.3,
        );
        let dt = 0.002;
        let u = prbs(5000, 10);
        let y = simulate(wn, zeta, k, &u, dt);
        let g = fit_second_order(&u, &y, dt).unwrap();
        assert!((g.mode.wn / wn - 1.0).abs() < 1e-3, "{g:?}");
        assert!((g.mode.zeta / zeta - 1.0).abs() < 1e-3, "{g:?}");
        assert!((g.gain / k - 1.0).abs() < 1e-3, "{g:?}");
        let (num, a1, a0) = g.paper_form();
        assert!(
            (num - 22.21).abs() < 0.05 && (a1 - 30.16).abs() < 0.05 && (a0 - 355.3).abs() < 0.5
        );
    }

    #[test]
    fn recovers_a_lightly_damped_integrating_mode() {
        // The corrected G2: wn 210.7 rad/s, zeta 0.074, behind an integrator.
        let (wn, zeta, k) = (210.67, 0.0736, 1.447);
        let dt = 0.002;
        let u = prbs(5000, 3);
        let v = simulate(wn, zeta, k, &u, dt);
        let g = fit_integrating(&u, &[], Some(&v), dt).unwrap();
        assert!((g.mode.wn / wn - 1.0).abs() < 0.01, "{g:?}");
        assert!((g.mode.zeta / zeta - 1.0).abs() < 0.05, "{g:?}");
        assert!(g.integrating);
    }

    #[test]
    fn bad_data_is_refused_with_a_reason() {
        assert!(matches!(
            fit_arx(&[0.0; 10], &[0.0; 9], 0.002, 2, 2, 1),
            Err(IdentifyError::Length { .. })
        ));
        assert!(matches!(
            fit_arx(&[0.0; 10], &[0.0; 10], 0.002, 2, 2, 1),
            Err(IdentifyError::TooShort { .. })
        ));
        let mut u = prbs(200, 3);
        u[7] = f64::NAN;
        assert_eq!(
            fit_arx(&u, &[0.0; 200], 0.002, 2, 2, 1).unwrap_err(),
            IdentifyError::NotFinite {
                signal: "input",
                index: 7
            }
        );
        assert_eq!(
            fit_arx(&[0.0; 200], &[0.0; 200], 0.002, 2, 2, 1).unwrap_err(),
            IdentifyError::Singular
        );
        assert_eq!(
            fit_arx(&[0.0; 200], &[0.0; 200], 0.0, 2, 2, 1).unwrap_err(),
            IdentifyError::Period(0.0)
        );
    }
}
