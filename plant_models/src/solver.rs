//! The stiff integrator: a 2-stage, 2nd-order, L-stable Rosenbrock-W method (ROS2).
//!
//! # Why this method
//!
//! Hydraulic pressure dynamics are stiff: with `beta = 1.7 GPa`, a 150 cm^3 dead volume and
//! the laminar slope of a fully open orifice, a chamber's pressure eigenvalue reaches
//! 3e4 1/s, while the mode we care about (the load on the oil spring, 33.5 Hz) is 210 rad/s.
//! An explicit RK4 would need ~0.1 ms steps for stability alone; a 1st-order implicit
//! scheme (backward Euler) is stable but damps the 33.5 Hz mode by `zeta_num ~ w*h/2` (0.1
//! at 1 ms), more than the physical damping (0.074) we are asked to reproduce.
//!
//! ROS2 (Verwer, Spee, Blom, Hundsdorfer 1999, "A second-order Rosenbrock method applied to
//! photochemical dispersion problems") is
//!
//! ```text
//! W = I - gamma*h*J
//! W k1 = f(t, y)
//! W k2 = f(t + h, y + h*k1) - 2*k1
//! y+   = y + h*(3/2 k1 + 1/2 k2)
//! ```
//!
//! * **order 2 for any matrix J** (it is a W-method: expand `W^-1 = I + gamma*h*J + ...` and
//!   the J terms cancel to second order), so an approximate analytic Jacobian costs
//!   stability margin, never accuracy order, and a time-varying input (the spool) may be
//!   evaluated at `t + h` in the second stage without a `df/dt` term;
//! * **L-stable** for `gamma = 1 +- 1/sqrt(2)`. We use `gamma = 1 - 1/sqrt(2)`: its
//!   stability function `R(z)` barely damps lightly damped modes (at `w*h = 0.21`, a mode of
//!   true damping 0.074 is integrated with damping 0.0738 and frequency -0.2 %), whereas
//!   `1 + 1/sqrt(2)` (Verwer's choice, for positivity) would report 0.108;
//! * one Jacobian, one LU of an N x N matrix and two right-hand sides per step, fixed step,
//!   no iteration: the cost is deterministic and small enough for 2000x real time.
//!
//! Positivity, which Verwer's `gamma` protects, is not needed here: chamber states are
//! excess volumes that may legitimately go negative (voids); the pressure computed from
//! them is positive by construction.

/// `gamma = 1 - 1/sqrt(2)`.
pub const GAMMA: f64 = 1.0 - std::f64::consts::FRAC_1_SQRT_2;

/// Which stage the right-hand side is evaluated for: inputs that vary within the step (the
/// spool position) take their start or end value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// At `t`.
    Start,
    /// At `t + h`.
    End,
}

/// The Jacobian's LU factorisation hit a zero pivot (the system is singular).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the implicit integrator's iteration matrix is singular")]
pub struct SingularMatrix;

/// Advances `y` by one ROS2 step of size `h`.
///
/// `rhs(stage, y, jac)` returns `f(y)` and, when `jac` is `Some`, writes `df/dy` into it
/// (it arrives zeroed). The Jacobian is requested once per step, at [`Stage::Start`].
pub fn ros2_step<const N: usize>(
    y: &mut [f64; N],
    h: f64,
    mut rhs: impl FnMut(Stage, &[f64; N], Option<&mut [[f64; N]; N]>) -> [f64; N],
) -> Result<(), SingularMatrix> {
    let mut w = [[0.0; N]; N];
    let f0 = rhs(Stage::Start, y, Some(&mut w));
    let gh = -GAMMA * h;
    for (i, row) in w.iter_mut().enumerate() {
        for x in row.iter_mut() {
            *x *= gh;
        }
        row[i] += 1.0;
    }
    let lu = Lu::factor(w)?;
    let k1 = lu.solve(f0);
    let mut y2 = *y;
    for i in 0..N {
        y2[i] += h * k1[i];
    }
    let mut f1 = rhs(Stage::End, &y2, None);
    for i in 0..N {
        f1[i] -= 2.0 * k1[i];
    }
    let k2 = lu.solve(f1);
    for i in 0..N {
        y[i] += h * (1.5 * k1[i] + 0.5 * k2[i]);
    }
    Ok(())
}

/// LU factorisation with partial pivoting of a small dense matrix.
#[derive(Debug, Clone)]
struct Lu<const N: usize> {
    a: [[f64; N]; N],
    perm: [usize; N],
}

// Index loops read like the textbook algorithm and compile to the same code.
#[allow(clippy::needless_range_loop)]
impl<const N: usize> Lu<N> {
    #[inline]
    fn factor(mut a: [[f64; N]; N]) -> Result<Self, SingularMatrix> {
        let mut perm = [0usize; N];
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        for k in 0..N {
            let mut piv = k;
            let mut best = a[k][k].abs();
            for (i, row) in a.iter().enumerate().skip(k + 1) {
                if row[k].abs() > best {
                    best = row[k].abs();
                    piv = i;
                }
            }
            if best == 0.0 || !best.is_finite() {
                return Err(SingularMatrix);
            }
            if piv != k {
                a.swap(piv, k);
                perm.swap(piv, k);
            }
            let inv = 1.0 / a[k][k];
            for i in k + 1..N {
                let l = a[i][k] * inv;
                a[i][k] = l;
                if l != 0.0 {
                    for j in k + 1..N {
                        a[i][j] -= l * a[k][j];
                    }
                }
            }
        }
        Ok(Self { a, perm })
    }

    #[inline]
    fn solve(&self, b: [f64; N]) -> [f64; N] {
        let mut x = [0.0; N];
        for i in 0..N {
            let mut s = b[self.perm[i]];
            for j in 0..i {
                s -= self.a[i][j] * x[j];
            }
            x[i] = s;
        }
        for i in (0..N).rev() {
            let mut s = x[i];
            for j in i + 1..N {
                s -= self.a[i][j] * x[j];
            }
            x[i] = s / self.a[i][i];
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Damped oscillator plus a stiff decoupled state.
    fn run(h: f64, t_end: f64, exact_jacobian: bool) -> [f64; 3] {
        let (w, z, stiff) = (210.0, 0.07, -5e4);
        let mut y = [1.0, 0.0, 1.0];
        let n = (t_end / h).round() as usize;
        for _ in 0..n {
            ros2_step(&mut y, h, |_, y, jac| {
                if let Some(j) = jac {
                    j[0][1] = 1.0;
                    j[1][0] = -w * w;
                    j[1][1] = if exact_jacobian { -2.0 * z * w } else { 0.0 };
                    j[2][2] = stiff;
                }
                [y[1], -w * w * y[0] - 2.0 * z * w * y[1], stiff * y[2]]
            })
            .unwrap();
        }
        y
    }

    #[test]
    fn second_order_convergence_even_with_approximate_jacobian() {
        let t: f64 = 0.1;
        let wd = 210.0 * (1.0 - 0.07f64 * 0.07).sqrt();
        let exact =
            (-0.07_f64 * 210.0 * t).exp() * ((wd * t).cos() + 0.07 * 210.0 / wd * (wd * t).sin());
        for exact_j in [true, false] {
            let e1 = (run(1e-4, t, exact_j)[0] - exact).abs();
            let e2 = (run(5e-5, t, exact_j)[0] - exact).abs();
            let order = (e1 / e2).log2();
            assert!(
                order > 1.8 && order < 2.3,
                "order {order} (exact J: {exact_j})"
            );
        }
        // the stiff component is damped, not amplified, at huge h*lambda
        assert!(run(1e-3, 0.01, true)[2].abs() < 1e-6);
    }

    #[test]
    fn lu_solves_with_pivoting() {
        let a = [[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]];
        let lu = Lu::factor(a).unwrap();
        let x = lu.solve([5.0, 3.0, 6.0]);
        for (row, b) in a.iter().zip([5.0, 3.0, 6.0]) {
            let s: f64 = row.iter().zip(&x).map(|(a, x)| a * x).sum();
            assert!((s - b).abs() < 1e-12);
        }
        assert!(Lu::factor([[0.0, 0.0], [0.0, 1.0]]).is_err());
    }
}
