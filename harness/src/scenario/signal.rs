//! Reference trajectories and load disturbances as functions of time.
//!
//! Why analytic: a controller under test gets the reference *and* its first three
//! derivatives (`<Cyl>_Ref`, `<Cyl>_RefDyn`), as a trajectory generator on the bench
//! supplies them. Differentiating a sampled signal numerically would hand the
//! controller noise and a half-period lag; every shape here has closed-form
//! derivatives, evaluated at the tick's virtual time, so the values are exact and the
//! same on every run.

use serde::Deserialize;

use bench_can::protocol::ReferenceMsg;
use plant_models::config::Validator;

/// Position and its first three derivatives at one instant (m, m/s, m/s², m/s³).
pub type Sample = ReferenceMsg;

fn hold(position: f64) -> Sample {
    Sample {
        position,
        velocity: 0.0,
        acceleration: 0.0,
        jerk: 0.0,
    }
}

/// One step of a [`Reference::MultiStep`].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepPoint {
    /// When the reference jumps, s.
    pub at: f64,
    /// Where to, m.
    pub to: f64,
}

/// A cylinder's position reference (`[reference.<cylinder>]`, chosen by `kind`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Reference {
    /// `from` until `at`, then `to` (derivatives zero: an ideal step).
    Step {
        /// m.
        from: f64,
        /// m.
        to: f64,
        /// s.
        #[serde(default)]
        at: f64,
    },
    /// `from`, then a jump to each `steps[i].to` at `steps[i].at` (times increasing).
    MultiStep {
        /// m.
        from: f64,
        /// The jumps.
        steps: Vec<StepPoint>,
    },
    /// `offset + amplitude * sin(2 pi freq_hz t + phase)`.
    Sine {
        /// m.
        offset: f64,
        /// m.
        amplitude: f64,
        /// Hz.
        freq_hz: f64,
        /// rad.
        #[serde(default)]
        phase: f64,
    },
    /// `from` until `at`, then rising at `slope`.
    Ramp {
        /// m.
        from: f64,
        /// m/s.
        slope: f64,
        /// s.
        #[serde(default)]
        at: f64,
    },
    /// Smooth point-to-point move (quintic: zero velocity and acceleration at both ends)
    /// from `from` to `to`, starting at `at`, lasting `duration`.
    Smooth {
        /// m.
        from: f64,
        /// m.
        to: f64,
        /// s.
        #[serde(default)]
        at: f64,
        /// s.
        duration: f64,
    },
    /// Linear chirp `offset + amplitude * sin(phi(t))`, the frequency sweeping from
    /// `f0_hz` to `f1_hz` over `sweep_s`, then staying at `f1_hz`.
    Chirp {
        /// m.
        offset: f64,
        /// m.
        amplitude: f64,
        /// Hz at t = 0.
        f0_hz: f64,
        /// Hz at t = sweep_s.
        f1_hz: f64,
        /// s.
        sweep_s: f64,
    },
}

impl Reference {
    /// The reference at time `t` (s).
    pub fn sample(&self, t: f64) -> Sample {
        use std::f64::consts::TAU;
        match *self {
            Reference::Step { from, to, at } => hold(if t < at { from } else { to }),
            Reference::MultiStep { from, ref steps } => hold(
                steps
                    .iter()
                    .take_while(|s| t >= s.at)
                    .last()
                    .map_or(from, |s| s.to),
            ),
            Reference::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => {
                let w = TAU * freq_hz;
                let (s, c) = (w * t + phase).sin_cos();
                Sample {
                    position: offset + amplitude * s,
                    velocity: amplitude * w * c,
                    acceleration: -amplitude * w * w * s,
                    jerk: -amplitude * w * w * w * c,
                }
            }
            Reference::Ramp { from, slope, at } => {
                if t < at {
                    hold(from)
                } else {
                    Sample {
                        position: from + slope * (t - at),
                        velocity: slope,
                        acceleration: 0.0,
                        jerk: 0.0,
                    }
                }
            }
            Reference::Smooth {
                from,
                to,
                at,
                duration,
            } => {
                if t <= at {
                    return hold(from);
                }
                if t >= at + duration {
                    return hold(to);
                }
                let d = to - from;
                let s = (t - at) / duration;
                let (s2, s3) = (s * s, s * s * s);
                Sample {
                    position: from + d * (10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2),
                    velocity: d / duration * (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2),
                    acceleration: d / duration.powi(2) * (60.0 * s - 180.0 * s2 + 120.0 * s3),
                    jerk: d / duration.powi(3) * (60.0 - 360.0 * s + 360.0 * s2),
                }
            }
            Reference::Chirp {
                offset,
                amplitude,
                f0_hz,
                f1_hz,
                sweep_s,
            } => {
                // phi' = w(t) = 2 pi (f0 + k t), phi'' = c = 2 pi k during the sweep.
                let k = (f1_hz - f0_hz) / sweep_s;
                let (phi, w, c) = if t <= sweep_s {
                    (
                        TAU * (f0_hz * t + 0.5 * k * t * t),
                        TAU * (f0_hz + k * t),
                        TAU * k,
                    )
                } else {
                    let end = TAU * (f0_hz * sweep_s + 0.5 * k * sweep_s * sweep_s);
                    (end + TAU * f1_hz * (t - sweep_s), TAU * f1_hz, 0.0)
                };
                let (s, co) = phi.sin_cos();
                Sample {
                    position: offset + amplitude * s,
                    velocity: amplitude * co * w,
                    acceleration: amplitude * (-s * w * w + co * c),
                    jerk: amplitude * (-co * w * w * w - 3.0 * s * w * c),
                }
            }
        }
    }

    /// The step this reference makes, if it is a single step: `(from, to, at)`. Step
    /// metrics (overshoot, settling time) are computed for these.
    pub fn single_step(&self) -> Option<(f64, f64, f64)> {
        match *self {
            Reference::Step { from, to, at } if from != to => Some((from, to, at)),
            _ => None,
        }
    }

    /// Checks the parameters (finite, positive where they must be).
    pub fn validate(&self, v: &mut Validator) {
        match self {
            Reference::Step { from, to, at } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.non_negative("at", *at);
            }
            Reference::MultiStep { from, steps } => {
                v.finite("from", *from);
                let mut last = 0.0;
                for (i, s) in steps.iter().enumerate() {
                    v.finite(&format!("steps[{i}].to"), s.to);
                    v.non_negative(&format!("steps[{i}].at"), s.at);
                    if s.at < last {
                        v.fail(
                            &format!("steps[{i}].at"),
                            format!("steps must be in time order, {} < {last}", s.at),
                        );
                    }
                    last = s.at;
                }
            }
            Reference::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => {
                v.finite("offset", *offset);
                v.finite("amplitude", *amplitude);
                v.positive("freq_hz", *freq_hz);
                v.finite("phase", *phase);
            }
            Reference::Ramp { from, slope, at } => {
                v.finite("from", *from);
                v.finite("slope", *slope);
                v.non_negative("at", *at);
            }
            Reference::Smooth {
                from,
                to,
                at,
                duration,
            } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.non_negative("at", *at);
                v.positive("duration", *duration);
            }
            Reference::Chirp {
                offset,
                amplitude,
                f0_hz,
                f1_hz,
                sweep_s,
            } => {
                v.finite("offset", *offset);
                v.finite("amplitude", *amplitude);
                v.non_negative("f0_hz", *f0_hz);
                v.non_negative("f1_hz", *f1_hz);
                v.positive("sweep_s", *sweep_s);
            }
        }
    }
}

/// A load force on a cylinder's rod (`[disturbance.<cylinder>]`), N, + pushes the rod
/// in (the plant's `<cyl>.external_force` convention).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Disturbance {
    /// `force` all the time.
    Constant {
        /// N.
        force: f64,
    },
    /// `from` until `at`, then `to`.
    Step {
        /// N.
        #[serde(default)]
        from: f64,
        /// N.
        to: f64,
        /// s.
        at: f64,
    },
    /// `offset + amplitude * sin(2 pi freq_hz t + phase)`.
    Sine {
        /// N.
        #[serde(default)]
        offset: f64,
        /// N.
        amplitude: f64,
        /// Hz.
        freq_hz: f64,
        /// rad.
        #[serde(default)]
        phase: f64,
    },
}

impl Disturbance {
    /// The force at time `t`, N.
    pub fn force(&self, t: f64) -> f64 {
        match *self {
            Disturbance::Constant { force } => force,
            Disturbance::Step { from, to, at } => {
                if t < at {
                    from
                } else {
                    to
                }
            }
            Disturbance::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => offset + amplitude * (std::f64::consts::TAU * freq_hz * t + phase).sin(),
        }
    }

    /// Checks the parameters.
    pub fn validate(&self, v: &mut Validator) {
        match self {
            Disturbance::Constant { force } => {
                v.finite("force", *force);
            }
            Disturbance::Step { from, to, at } => {
                v.finite("from", *from);
                v.finite("to", *to);
                v.non_negative("at", *at);
            }
            Disturbance::Sine {
                offset,
                amplitude,
                freq_hz,
                phase,
            } => {
                v.finite("offset", *offset);
                v.finite("amplitude", *amplitude);
                v.positive("freq_hz", *freq_hz);
                v.finite("phase", *phase);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each derivative is the central difference of the one above it.
    fn check_derivatives(r: &Reference, times: &[f64]) {
        let h = 1e-6;
        for &t in times {
            let (a, b, m) = (r.sample(t - h), r.sample(t + h), r.sample(t));
            let d = |x: f64, y: f64| (y - x) / (2.0 * h);
            let tol = |x: f64| 1e-4 * (1.0 + x.abs());
            assert!(
                (d(a.position, b.position) - m.velocity).abs() < tol(m.velocity),
                "{r:?} v at {t}"
            );
            assert!(
                (d(a.velocity, b.velocity) - m.acceleration).abs() < tol(m.acceleration),
                "{r:?} a at {t}"
            );
            assert!(
                (d(a.acceleration, b.acceleration) - m.jerk).abs() < tol(m.jerk),
                "{r:?} j at {t}"
            );
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let times = [0.13, 0.41, 0.77, 1.3, 2.9];
        check_derivatives(
            &Reference::Sine {
                offset: 0.2,
                amplitude: 0.125,
                freq_hz: 0.325,
                phase: 0.3,
            },
            &times,
        );
        check_derivatives(
            &Reference::Smooth {
                from: 0.05,
                to: 0.3,
                at: 0.1,
                duration: 1.5,
            },
            &times,
        );
        check_derivatives(
            &Reference::Chirp {
                offset: 0.2,
                amplitude: 0.01,
                f0_hz: 0.5,
                f1_hz: 3.0,
                sweep_s: 2.0,
            },
            &times,
        );
        check_derivatives(
            &Reference::Ramp {
                from: 0.0,
                slope: 0.01,
                at: 0.1,
            },
            &times,
        );
    }

    #[test]
    fn smooth_and_steps_reach_their_targets() {
        let s = Reference::Smooth {
            from: 0.0,
            to: 0.1,
            at: 0.5,
            duration: 1.0,
        };
        assert_eq!(s.sample(0.0).position, 0.0);
        assert!((s.sample(1.0).position - 0.05).abs() < 1e-12);
        assert_eq!(s.sample(2.0).position, 0.1);
        let m = Reference::MultiStep {
            from: 0.1,
            steps: vec![
                StepPoint { at: 1.0, to: 0.2 },
                StepPoint { at: 2.0, to: 0.15 },
            ],
        };
        assert_eq!(m.sample(0.5).position, 0.1);
        assert_eq!(m.sample(1.0).position, 0.2);
        assert_eq!(m.sample(2.5).position, 0.15);
    }
}
