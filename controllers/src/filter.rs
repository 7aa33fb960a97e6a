//! First-order low-pass filters on the measured signals a law feeds back.
//!
//! Why in the controller and not the plant: a real bench's sensors and CAN frames deliver
//! what they deliver; filtering is a design choice of the controller, and the paper's
//! sliding-mode law feeds the pressures (through `x3`) and the velocity back with high
//! gains, so their noise and the hydraulic mode's ringing reach the valve command (see
//! [`crate::smbc`], "Measurement low-pass").
//!
//! Discretisation: the exact zero-order-hold equivalent of `y' = wc (x - y)`,
//! `y_k = a y_{k-1} + (1 - a) x_k` with `a = exp(-2 pi fc dt)`: stable for every `dt` and
//! independent of the sampling rate's accuracy at low `fc dt`. The first sample
//! initialises the state (no start-up transient from zero).

use crate::Measurement;

/// One first-order low-pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    corner_hz: f64,
    state: Option<f64>,
}

impl LowPass {
    /// A filter with corner frequency `corner_hz` (> 0, checked by the caller's params).
    pub fn new(corner_hz: f64) -> Self {
        Self {
            corner_hz,
            state: None,
        }
    }

    /// Filters sample `x` taken `dt` s after the previous one.
    pub fn apply(&mut self, dt: f64, x: f64) -> f64 {
        let y = match self.state {
            Some(prev) => {
                let a = (-2.0 * std::f64::consts::PI * self.corner_hz * dt).exp();
                a * prev + (1.0 - a) * x
            }
            None => x,
        };
        self.state = Some(y);
        y
    }

    /// Forgets the state: the next sample passes through.
    pub fn reset(&mut self) {
        self.state = None;
    }
}

/// Optional low-passes on a [`Measurement`]'s pressures and load cell (all three with one
/// corner) and velocity. The position is never filtered: it is the tracked variable.
///
/// Why the load cell with the pressures: a law with the measured load takes
/// `x3 = (A1 P1 - A2 P2 - F_L)/m`, and the pressures carry the load (held still, the
/// chambers balance it: `A1 P1 - A2 P2 = F_L`). Filtered pressures minus an unfiltered
/// `F_L` would be the load's change over the filter's lag, read as an acceleration (1 kN
/// at 1 Hz through a 2 Hz corner: a 0.45 kN phantom force); one corner for all three keeps
/// `x3` what it is, since the filter is linear.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeasurementFilter {
    p_cap: Option<LowPass>,
    p_rod: Option<LowPass>,
    load: Option<LowPass>,
    velocity: Option<LowPass>,
}

impl MeasurementFilter {
    /// Pressure (and load cell) and velocity corners, Hz; `None` passes that signal
    /// through.
    pub fn new(pressure_hz: Option<f64>, velocity_hz: Option<f64>) -> Self {
        Self {
            p_cap: pressure_hz.map(LowPass::new),
            p_rod: pressure_hz.map(LowPass::new),
            load: pressure_hz.map(LowPass::new),
            velocity: velocity_hz.map(LowPass::new),
        }
    }

    /// The measurement with its filtered signals (`dt` since the previous sample).
    pub fn apply(&mut self, dt: f64, m: &Measurement) -> Measurement {
        let pass = |f: &mut Option<LowPass>, x: f64| f.as_mut().map_or(x, |f| f.apply(dt, x));
        Measurement {
            position: m.position,
            velocity: pass(&mut self.velocity, m.velocity),
            p_cap: pass(&mut self.p_cap, m.p_cap),
            p_rod: pass(&mut self.p_rod, m.p_rod),
            load_force: pass(&mut self.load, m.load_force),
        }
    }

    /// Forgets every state.
    pub fn reset(&mut self) {
        for f in [
            &mut self.p_cap,
            &mut self.p_rod,
            &mut self.load,
            &mut self.velocity,
        ]
        .into_iter()
        .flatten()
        {
            f.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_decays_as_the_exact_first_order_response() {
        let (dt, fc) = (0.002, 10.0);
        let mut f = LowPass::new(fc);
        assert_eq!(f.apply(dt, 5.0), 5.0, "the first sample initialises");
        let mut y = 0.0;
        for k in 1..=50 {
            y = f.apply(dt, 6.0);
            let t = k as f64 * dt;
            let exact = 6.0 - (-2.0 * std::f64::consts::PI * fc * t).exp();
            assert!((y - exact).abs() < 1e-12, "{y} vs {exact} at {t}");
        }
        assert!(6.0 - y < 2e-3, "6.3 time constants: within 0.2 %");
        f.reset();
        assert_eq!(f.apply(dt, 1.0), 1.0);
    }

    #[test]
    fn only_the_configured_signals_are_filtered() {
        let m = |p: f64| Measurement {
            position: p,
            velocity: p,
            p_cap: p,
            p_rod: 2.0 * p,
            load_force: 3.0 * p,
        };
        let mut f = MeasurementFilter::new(Some(10.0), None);
        f.apply(0.002, &m(1.0));
        let out = f.apply(0.002, &m(2.0));
        assert_eq!((out.position, out.velocity), (2.0, 2.0));
        assert!(out.p_cap > 1.0 && out.p_cap < 2.0);
        assert!((out.p_rod - 2.0 * out.p_cap).abs() < 1e-12);
        assert!(
            (out.load_force - 3.0 * out.p_cap).abs() < 1e-12,
            "the load with the pressures"
        );
        let mut v = MeasurementFilter::new(None, Some(10.0));
        v.apply(0.002, &m(1.0));
        let out = v.apply(0.002, &m(2.0));
        assert_eq!((out.p_cap, out.p_rod, out.load_force), (2.0, 4.0, 6.0));
        assert!(out.velocity > 1.0 && out.velocity < 2.0);
        assert_eq!(MeasurementFilter::default().apply(0.002, &m(3.0)), m(3.0));
    }
}
