//! Linear stability of the paper's PID gains on the bench chain (`docs/paper.md`, "The
//! paper, digested" 7, 8).
//!
//! Loop: PID (with the derivative filter) -> amplifier 0.030 A/V -> valve
//! `G1 = 22.21/(s^2 + 30.16 s + 355.3)` (m/A) -> cylinder `G2 = K/(s (s^2 + 31 s +
//! 44383.68))` (m per m of spool) -> position, with a 3 ms delay (one 2 ms period of
//! computation/CAN plus half a period of zero-order hold) as a first-order Pade.
//! Two readings of the cylinder gain `K`:
//!
//! * `identified`: the paper's `K = 64238.96` (velocity gain 1.45 /s);
//! * `table1-flow`: the controller model's `g3_nominal / k_i` (Table 1's 85 L/min valve,
//!   the flow bench_cylinder uses; velocity gain 23.6 /s).
//!
//! The closed-loop poles are the roots of `den_C den_P + num_C num_P` (companion-matrix
//! eigenvalues); the gain margin is found by bisection on a loop-gain factor.

use controllers::{PidParams, PlantModel};
use nalgebra::{Complex, DMatrix};

type Poly = Vec<f64>; // lowest power first

fn mul(a: &[f64], b: &[f64]) -> Poly {
    let mut r = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            r[i + j] += x * y;
        }
    }
    r
}

fn add(a: &[f64], b: &[f64]) -> Poly {
    let n = a.len().max(b.len());
    (0..n)
        .map(|i| a.get(i).copied().unwrap_or(0.0) + b.get(i).copied().unwrap_or(0.0))
        .collect()
}

fn scale(a: &[f64], k: f64) -> Poly {
    a.iter().map(|x| x * k).collect()
}

fn roots(p: &[f64]) -> Vec<Complex<f64>> {
    let n = p.len() - 1;
    let lead = p[n];
    let mut m = DMatrix::<f64>::zeros(n, n);
    for i in 1..n {
        m[(i, i - 1)] = 1.0;
    }
    for i in 0..n {
        m[(i, n - 1)] = -p[i] / lead;
    }
    m.complex_eigenvalues().iter().copied().collect()
}

fn eval(p: &[f64], s: Complex<f64>) -> Complex<f64> {
    p.iter()
        .rev()
        .fold(Complex::new(0.0, 0.0), |acc, c| acc * s + c)
}

struct Loop {
    num_c: Poly,
    den_c: Poly,
    num_p: Poly,
    den_p: Poly,
}

impl Loop {
    fn new(pid: &PidParams, k_cyl: f64) -> Self {
        let tf = pid.derivative_filter;
        let num_c = vec![pid.ki, pid.kp + pid.ki * tf, pid.kp * tf + pid.kd];
        let den_c = vec![0.0, 1.0, tf];
        let delay = 0.003;
        let pade_num = vec![1.0, -delay / 2.0];
        let pade_den = vec![1.0, delay / 2.0];
        let num_p = mul(&[0.030 * 22.21 * k_cyl], &pade_num);
        let den_p = mul(
            &mul(&[355.3, 30.16, 1.0], &[0.0, 44383.68, 31.0, 1.0]),
            &pade_den,
        );
        Self {
            num_c,
            den_c,
            num_p,
            den_p,
        }
    }

    fn max_real_pole(&self, k: f64) -> f64 {
        let cl = add(
            &mul(&self.den_c, &self.den_p),
            &scale(&mul(&self.num_c, &self.num_p), k),
        );
        roots(&cl)
            .iter()
            .map(|r| r.re)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn l(&self, w: f64) -> Complex<f64> {
        let s = Complex::new(0.0, w);
        eval(&self.num_c, s) * eval(&self.num_p, s) / (eval(&self.den_c, s) * eval(&self.den_p, s))
    }

    /// Gain margin (factor) by bisection on the loop gain.
    fn gain_margin(&self) -> f64 {
        let stable = |k: f64| self.max_real_pole(k) < 0.0;
        let (mut lo, mut hi) = (1.0, 1.0);
        if stable(1.0) {
            while stable(hi) && hi < 1e6 {
                hi *= 2.0;
            }
            lo = hi / 2.0;
        } else {
            while !stable(lo) && lo > 1e-6 {
                lo /= 2.0;
            }
            hi = lo * 2.0;
        }
        for _ in 0..60 {
            let mid = (lo * hi).sqrt();
            if stable(mid) { lo = mid } else { hi = mid }
        }
        lo
    }

    /// Gain crossover (rad/s) and phase margin (deg).
    fn phase_margin(&self) -> (f64, f64) {
        let mut w = 0.01;
        while self.l(w).norm() > 1.0 && w < 1e4 {
            w *= 1.001;
        }
        let pm = 180.0 + self.l(w).arg().to_degrees();
        let pm = if pm > 180.0 { pm - 360.0 } else { pm };
        (w, pm)
    }
}

#[test]
fn paper_pid_gains_stability() {
    let pid = PidParams::default();
    let model = PlantModel::default();
    let k_identified = 64238.96;
    let k_table1 = model.g3_nominal() / model.k_i;
    let ident = Loop::new(&pid, k_identified);
    let table1 = Loop::new(&pid, k_table1);
    let (wc_i, pm_i) = ident.phase_margin();
    let gm_i = ident.gain_margin();
    let gm_t = table1.gain_margin();
    let (wc_t, pm_t) = table1.phase_margin();
    println!(
        "PID Kp=3000 Ki=50 Kd=10 Tf=10 ms, 3 ms delay:\n  identified G2 (K = {k_identified}): \
         max Re(pole) = {:.3} 1/s, crossover {wc_i:.2} rad/s, PM {pm_i:.1} deg, GM x{gm_i:.2} ({:.1} dB)\n  \
         Table-1 flow (K = {k_table1:.0}): max Re(pole) = {:.3} 1/s, crossover {wc_t:.1} rad/s, \
         PM {pm_t:.1} deg, stable up to a loop-gain factor {gm_t:.4} -> Kp <= {:.0} V/m at the same Ki/Kp, Kd/Kp",
        ident.max_real_pole(1.0),
        20.0 * gm_i.log10(),
        table1.max_real_pole(1.0),
        3000.0 * gm_t
    );
    assert!(
        ident.max_real_pole(1.0) < 0.0,
        "stable on the identified G1 G2"
    );
    assert!(gm_i > 2.0);
    assert!(
        table1.max_real_pole(1.0) > 0.0,
        "unstable on the Table-1 flow gain"
    );
    assert!(gm_t < 0.5);
}
