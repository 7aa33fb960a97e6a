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
//! [`ros2_step`] takes a state of compile-time size (`bench_cylinder`: 4); [`Ros2Workspace`]
//! is the same method for a size known at run time (`excavator`: joints and cylinders
//! from the URDF and the parameter file), without allocations per step.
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

/// Advances `y` by one ROS2 step of size `h`, for a state whose size is known only at run
/// time (the multibody plants: joints and cylinders come from the URDF and the parameter
/// file). The same method as [`ros2_step`]; the workspace keeps the step free of
/// allocations.
#[derive(Debug, Clone, Default)]
pub struct Ros2Workspace {
    n: usize,
    w: Vec<f64>,
    perm: Vec<usize>,
    k1: Vec<f64>,
    k2: Vec<f64>,
    y2: Vec<f64>,
}

impl Ros2Workspace {
    /// A workspace for states of `n` components.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            w: vec![0.0; n * n],
            perm: vec![0; n],
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            y2: vec![0.0; n],
        }
    }

    /// The state size.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the state is empty.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// One ROS2 step of `y` (length [`len`](Self::len)).
    ///
    /// `rhs(stage, y, jac, f)` writes `f(y)` into `f` and, when `jac` is `Some`, `df/dy`
    /// row-major (`jac[i * n + j] = df_i/dy_j`; it arrives zeroed). The Jacobian is
    /// requested once per step, at [`Stage::Start`].
    pub fn step(
        &mut self,
        y: &mut [f64],
        h: f64,
        mut rhs: impl FnMut(Stage, &[f64], Option<&mut [f64]>, &mut [f64]),
    ) -> Result<(), SingularMatrix> {
        let n = self.n;
        assert_eq!(y.len(), n, "state size");
        self.w.fill(0.0);
        rhs(Stage::Start, y, Some(&mut self.w), &mut self.k1);
        let gh = -GAMMA * h;
        for i in 0..n {
            for x in &mut self.w[i * n..(i + 1) * n] {
                *x *= gh;
            }
            self.w[i * n + i] += 1.0;
        }
        lu_factor(&mut self.w, n, &mut self.perm)?;
        lu_solve(&self.w, n, &self.perm, &mut self.k1);
        for ((y2, y), k1) in self.y2.iter_mut().zip(y.iter()).zip(&self.k1) {
            *y2 = y + h * k1;
        }
        rhs(Stage::End, &self.y2, None, &mut self.k2);
        for i in 0..n {
            self.k2[i] -= 2.0 * self.k1[i];
        }
        lu_solve(&self.w, n, &self.perm, &mut self.k2);
        for ((y, k1), k2) in y.iter_mut().zip(&self.k1).zip(&self.k2) {
            *y += h * (1.5 * k1 + 0.5 * k2);
        }
        Ok(())
    }
}

/// In-place LU factorisation with partial pivoting of the row-major `n x n` matrix `a`
/// (unit lower and upper factors stored together; `piv[k]` receives the row swapped with
/// row `k` at elimination step `k`, as LAPACK's `getrf`).
#[inline]
pub fn lu_factor(a: &mut [f64], n: usize, piv: &mut [usize]) -> Result<(), SingularMatrix> {
    let a = &mut a[..n * n];
    for k in 0..n {
        let mut p = k;
        let mut best = a[k * n + k].abs();
        for i in k + 1..n {
            let v = a[i * n + k].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if best == 0.0 || !best.is_finite() {
            return Err(SingularMatrix);
        }
        piv[k] = p;
        let (top, bottom) = a.split_at_mut((k + 1) * n);
        let row_k = &mut top[k * n..];
        if p != k {
            row_k.swap_with_slice(&mut bottom[(p - k - 1) * n..(p - k) * n]);
        }
        let row_k = &*row_k;
        let inv = 1.0 / row_k[k];
        for row_i in bottom.chunks_exact_mut(n) {
            let l = row_i[k] * inv;
            row_i[k] = l;
            if l != 0.0 {
                for (x, y) in row_i[k + 1..].iter_mut().zip(&row_k[k + 1..]) {
                    *x -= l * y;
                }
            }
        }
    }
    Ok(())
}

/// Solves `A x = b` in place (`b` becomes `x`) with the factors of [`lu_factor`].
#[inline]
pub fn lu_solve(a: &[f64], n: usize, piv: &[usize], b: &mut [f64]) {
    let b = &mut b[..n];
    for (k, &p) in piv.iter().enumerate().take(n) {
        b.swap(k, p);
    }
    for i in 0..n {
        let (done, rest) = b.split_at_mut(i);
        let s = a[i * n..i * n + i]
            .iter()
            .zip(done.iter())
            .fold(rest[0], |s, (l, x)| s - l * x);
        rest[0] = s;
    }
    for i in (0..n).rev() {
        let row = &a[i * n..(i + 1) * n];
        let (head, tail) = b.split_at_mut(i + 1);
        let s = row[i + 1..]
            .iter()
            .zip(tail.iter())
            .fold(head[i], |s, (u, x)| s - u * x);
        head[i] = s / row[i];
    }
}

/// LU factorisation with partial pivoting of a small dense matrix of compile-time size
/// (the `ros2_step` path: arrays the compiler unrolls, measurably faster for
/// `bench_cylinder`'s 4 x 4 than [`lu_factor`] on a slice).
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
    fn the_run_time_sized_step_is_the_same_method() {
        // the oscillator of `run` through both entry points: bit for bit the same
        let (w, z, stiff) = (210.0, 0.07, -5e4);
        let f = |y: &[f64]| [y[1], -w * w * y[0] - 2.0 * z * w * y[1], stiff * y[2]];
        let jac = [
            [0.0, 1.0, 0.0],
            [-w * w, -2.0 * z * w, 0.0],
            [0.0, 0.0, stiff],
        ];
        let mut a = [1.0, 0.0, 1.0];
        let mut b = a.to_vec();
        let mut ws = Ros2Workspace::new(3);
        for _ in 0..100 {
            ros2_step(&mut a, 1e-4, |_, y, j| {
                if let Some(j) = j {
                    *j = jac;
                }
                f(y)
            })
            .unwrap();
            ws.step(&mut b, 1e-4, |_, y, j, out| {
                if let Some(j) = j {
                    j.copy_from_slice(jac.as_flattened());
                }
                out.copy_from_slice(&f(y));
            })
            .unwrap();
        }
        assert_eq!(
            a.map(f64::to_bits).to_vec(),
            b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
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
