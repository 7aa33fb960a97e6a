//! The shapes of time both a reference and a load disturbance are made of, and the one
//! trait they share: [`Waveform`], the value and its first three derivatives at an instant
//! (closed-form), and the checks of its parameters.
//!
//! Why one type for both: a `step` or a `sine` is the same function whether it moves a rod
//! (m) or pushes on it (N); written once, a reference and a disturbance of the same shape
//! cannot drift apart in their formula or their checks. The shapes deserialise with the
//! reference's defaults; the disturbance table reads its own (see `disturbance.rs`).

use serde::Deserialize;

use can_matrix::protocol::ReferenceMsg;
use plant_models::config::Validator;

/// A signal and its first three derivatives at one instant: m, m/s, m/s², m/s³ for a
/// reference; for a disturbance the same fields in N, N/s, ...
pub type Sample = ReferenceMsg;

/// A signal that stays at `value`.
pub(crate) fn hold(value: f64) -> Sample {
    Sample {
        position: value,
        velocity: 0.0,
        acceleration: 0.0,
        jerk: 0.0,
    }
}

/// A function of time with closed-form derivatives, and its parameter checks.
pub trait Waveform {
    /// The value and its first three derivatives at time `t` (s).
    fn sample(&self, t: f64) -> Sample;

    /// The value alone at time `t` (`sample(t).position`, for shapes that can skip the
    /// derivatives).
    fn value(&self, t: f64) -> f64 {
        self.sample(t).position
    }

    /// Checks the parameters (finite, positive where they must be), by field name.
    fn validate(&self, v: &mut Validator);

    /// The highest frequency in the signal, Hz (0 for shapes without one).
    fn max_frequency_hz(&self) -> f64 {
        0.0
    }
}

/// `from` until `at`, then `to` (derivatives zero: an ideal step).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Before `at`.
    pub from: f64,
    /// From `at` on.
    pub to: f64,
    /// s.
    #[serde(default)]
    pub at: f64,
}

impl Waveform for Step {
    fn sample(&self, t: f64) -> Sample {
        hold(if t < self.at { self.from } else { self.to })
    }

    fn validate(&self, v: &mut Validator) {
        levels(v, self.from, self.to, self.at);
    }
}

/// One jump of a [`MultiStep`].
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepPoint {
    /// When the signal jumps, s.
    pub at: f64,
    /// Where to.
    pub to: f64,
}

/// `from`, then a jump to each `steps[i].to` at `steps[i].at` (times increasing).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultiStep {
    /// Before the first jump.
    pub from: f64,
    /// The jumps.
    pub steps: Vec<StepPoint>,
}

impl Waveform for MultiStep {
    fn sample(&self, t: f64) -> Sample {
        hold(
            self.steps
                .iter()
                .take_while(|s| t >= s.at)
                .last()
                .map_or(self.from, |s| s.to),
        )
    }

    fn validate(&self, v: &mut Validator) {
        v.finite("from", self.from);
        let mut last = 0.0;
        for (i, s) in self.steps.iter().enumerate() {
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
}

/// `offset + amplitude * sin(2 pi freq_hz t + phase)`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sine {
    /// The mean.
    pub offset: f64,
    /// Half the swing.
    pub amplitude: f64,
    /// Hz.
    pub freq_hz: f64,
    /// rad.
    #[serde(default)]
    pub phase: f64,
}

impl Waveform for Sine {
    fn sample(&self, t: f64) -> Sample {
        let (a, w) = (self.amplitude, std::f64::consts::TAU * self.freq_hz);
        let (s, c) = (w * t + self.phase).sin_cos();
        Sample {
            position: self.offset + a * s,
            velocity: a * w * c,
            acceleration: -a * w * w * s,
            jerk: -a * w * w * w * c,
        }
    }

    fn validate(&self, v: &mut Validator) {
        v.finite("offset", self.offset);
        v.finite("amplitude", self.amplitude);
        v.positive("freq_hz", self.freq_hz);
        v.finite("phase", self.phase);
    }

    fn max_frequency_hz(&self) -> f64 {
        self.freq_hz
    }
}

/// `from` until `at`, then rising at `slope` (per s).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ramp {
    /// Before `at`.
    pub from: f64,
    /// Per s.
    pub slope: f64,
    /// s.
    #[serde(default)]
    pub at: f64,
}

impl Waveform for Ramp {
    fn sample(&self, t: f64) -> Sample {
        if t < self.at {
            return hold(self.from);
        }
        Sample {
            position: self.from + self.slope * (t - self.at),
            velocity: self.slope,
            acceleration: 0.0,
            jerk: 0.0,
        }
    }

    fn validate(&self, v: &mut Validator) {
        v.finite("from", self.from);
        v.finite("slope", self.slope);
        v.non_negative("at", self.at);
    }
}

/// Smooth point-to-point move (quintic: zero velocity and acceleration at both ends)
/// from `from` to `to`, starting at `at`, lasting `duration`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Smooth {
    /// Before `at`.
    pub from: f64,
    /// From `at + duration` on.
    pub to: f64,
    /// s.
    #[serde(default)]
    pub at: f64,
    /// s.
    pub duration: f64,
}

impl Waveform for Smooth {
    fn sample(&self, t: f64) -> Sample {
        let Smooth {
            from,
            to,
            at,
            duration,
        } = *self;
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

    fn validate(&self, v: &mut Validator) {
        levels(v, self.from, self.to, self.at);
        v.positive("duration", self.duration);
    }
}

/// Linear chirp `offset + amplitude * sin(phi(t))`, the frequency sweeping from `f0_hz`
/// to `f1_hz` over `sweep_s`, then staying at `f1_hz`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chirp {
    /// The mean.
    pub offset: f64,
    /// Half the swing.
    pub amplitude: f64,
    /// Hz at t = 0.
    pub f0_hz: f64,
    /// Hz at t = sweep_s.
    pub f1_hz: f64,
    /// s.
    pub sweep_s: f64,
}

impl Waveform for Chirp {
    fn sample(&self, t: f64) -> Sample {
        use std::f64::consts::TAU;
        let Chirp {
            offset,
            amplitude,
            f0_hz,
            f1_hz,
            sweep_s,
        } = *self;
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

    fn validate(&self, v: &mut Validator) {
        v.finite("offset", self.offset);
        v.finite("amplitude", self.amplitude);
        v.non_negative("f0_hz", self.f0_hz);
        v.non_negative("f1_hz", self.f1_hz);
        v.positive("sweep_s", self.sweep_s);
    }

    fn max_frequency_hz(&self) -> f64 {
        self.f0_hz.max(self.f1_hz)
    }
}

/// `from` until `at`, then straight up to `to` in `period_s / 2` and straight back in
/// `period_s / 2`, repeating. Ideal corners: the velocity is the segment's slope,
/// acceleration and jerk are zero (as a [`Step`]'s derivatives are).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Triangle {
    /// Before `at`, and at each period's start.
    pub from: f64,
    /// At each period's middle.
    pub to: f64,
    /// One up and down, s.
    pub period_s: f64,
    /// s.
    #[serde(default)]
    pub at: f64,
}

impl Waveform for Triangle {
    fn sample(&self, t: f64) -> Sample {
        let Triangle {
            from,
            to,
            period_s,
            at,
        } = *self;
        if t < at {
            return hold(from);
        }
        let knots = [(0.0, from), (0.5 * period_s, to), (period_s, from)];
        piecewise_linear(&knots, (t - at).rem_euclid(period_s))
    }

    fn validate(&self, v: &mut Validator) {
        v.finite("from", self.from);
        v.finite("to", self.to);
        v.positive("period_s", self.period_s);
        v.non_negative("at", self.at);
    }
}

/// `from` until `at`, then straight to `to` in `rise_s`, held for `hold_s`, straight back
/// in `fall_s`, then `from` again; with `period_s`, repeating every `period_s` (at least
/// `rise_s + hold_s + fall_s`). Ideal corners, as for [`Triangle`].
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trapezoid {
    /// Before `at`, and after each fall.
    pub from: f64,
    /// Held for `hold_s`.
    pub to: f64,
    /// s.
    #[serde(default)]
    pub at: f64,
    /// s.
    pub rise_s: f64,
    /// s.
    pub hold_s: f64,
    /// s.
    pub fall_s: f64,
    /// Repeat period, s (absent: once).
    #[serde(default)]
    pub period_s: Option<f64>,
}

impl Waveform for Trapezoid {
    fn sample(&self, t: f64) -> Sample {
        let Trapezoid {
            from,
            to,
            at,
            rise_s,
            hold_s,
            fall_s,
            period_s,
        } = *self;
        if t < at {
            return hold(from);
        }
        let knots = [
            (0.0, from),
            (rise_s, to),
            (rise_s + hold_s, to),
            (rise_s + hold_s + fall_s, from),
        ];
        let local = match period_s {
            Some(p) => (t - at).rem_euclid(p),
            None => t - at,
        };
        piecewise_linear(&knots, local)
    }

    fn validate(&self, v: &mut Validator) {
        levels(v, self.from, self.to, self.at);
        v.positive("rise_s", self.rise_s);
        v.non_negative("hold_s", self.hold_s);
        v.positive("fall_s", self.fall_s);
        if let Some(p) = self.period_s {
            let busy = self.rise_s + self.hold_s + self.fall_s;
            if !(p.is_finite() && p >= busy) {
                v.fail(
                    "period_s",
                    format!("must be at least rise_s + hold_s + fall_s = {busy}, got {p}"),
                );
            }
        }
    }
}

/// The checks of a shape that goes from `from` to `to`, starting at `at`.
fn levels(v: &mut Validator, from: f64, to: f64, at: f64) {
    v.finite("from", from);
    v.finite("to", to);
    v.non_negative("at", at);
}

/// A piecewise-linear shape through `knots` (`(time from its start, value)`, times
/// non-decreasing, starting at 0), evaluated at `t` from its start: before the first
/// knot the first value, after the last the last one.
fn piecewise_linear(knots: &[(f64, f64)], t: f64) -> Sample {
    let last = knots[knots.len() - 1];
    if t < knots[0].0 {
        return hold(knots[0].1);
    }
    if t >= last.0 {
        return hold(last.1);
    }
    // The segment [k_i, k_i+1) holding t (zero-length segments are never chosen).
    let i = knots.partition_point(|k| k.0 <= t) - 1;
    let ((t0, y0), (t1, y1)) = (knots[i], knots[i + 1]);
    let slope = (y1 - y0) / (t1 - t0);
    Sample {
        position: y0 + slope * (t - t0),
        velocity: slope,
        acceleration: 0.0,
        jerk: 0.0,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Each derivative of `w` is the central difference of the one above it.
    pub(crate) fn check_derivatives(w: &(impl Waveform + std::fmt::Debug), times: &[f64]) {
        let h = 1e-6;
        for &t in times {
            let (a, b, m) = (w.sample(t - h), w.sample(t + h), w.sample(t));
            let d = |x: f64, y: f64| (y - x) / (2.0 * h);
            let tol = |x: f64| 1e-4 * (1.0 + x.abs());
            assert!(
                (d(a.position, b.position) - m.velocity).abs() < tol(m.velocity),
                "{w:?} v at {t}"
            );
            assert!(
                (d(a.velocity, b.velocity) - m.acceleration).abs() < tol(m.acceleration),
                "{w:?} a at {t}"
            );
            assert!(
                (d(a.acceleration, b.acceleration) - m.jerk).abs() < tol(m.jerk),
                "{w:?} j at {t}"
            );
        }
    }

    pub(crate) fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12 * (1.0 + b.abs())
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let times = [0.13, 0.41, 0.77, 1.3, 2.9];
        check_derivatives(
            &Sine {
                offset: 0.2,
                amplitude: 0.125,
                freq_hz: 0.325,
                phase: 0.3,
            },
            &times,
        );
        check_derivatives(
            &Smooth {
                from: 0.05,
                to: 0.3,
                at: 0.1,
                duration: 1.5,
            },
            &times,
        );
        check_derivatives(
            &Chirp {
                offset: 0.2,
                amplitude: 0.01,
                f0_hz: 0.5,
                f1_hz: 3.0,
                sweep_s: 2.0,
            },
            &times,
        );
        check_derivatives(
            &Ramp {
                from: 0.0,
                slope: 0.01,
                at: 0.1,
            },
            &times,
        );
    }

    #[test]
    fn triangle_by_hand() {
        let r = Triangle {
            from: 0.0,
            to: 0.1,
            period_s: 2.0,
            at: 1.0,
        };
        assert_eq!(r.sample(0.5), hold(0.0));
        let s = r.sample(1.5);
        assert!(close(s.position, 0.05) && close(s.velocity, 0.1), "{s:?}");
        let s = r.sample(2.5);
        assert!(close(s.position, 0.05) && close(s.velocity, -0.1), "{s:?}");
        // Second period: t - at = 2.25 -> 0.25 into the period.
        assert!(close(r.sample(3.25).position, 0.025));
        assert_eq!((s.acceleration, s.jerk), (0.0, 0.0));
        check_derivatives(&r, &[1.3, 1.7, 2.4, 3.9]);
    }

    #[test]
    fn trapezoid_by_hand() {
        let once = Trapezoid {
            from: 0.0,
            to: 0.1,
            at: 1.0,
            rise_s: 1.0,
            hold_s: 2.0,
            fall_s: 0.5,
            period_s: None,
        };
        for (t, p, v) in [
            (0.5, 0.0, 0.0),
            (1.5, 0.05, 0.1),
            (3.0, 0.1, 0.0),
            (4.25, 0.05, -0.2),
            (10.0, 0.0, 0.0),
        ] {
            let s = once.sample(t);
            assert!(close(s.position, p) && close(s.velocity, v), "t {t}: {s:?}");
        }
        let periodic = Trapezoid {
            period_s: Some(5.0),
            ..once
        };
        // 6.5 s is 0.5 s into the second period, as 1.5 s is into the first.
        assert!(close(periodic.sample(6.5).position, 0.05));
        assert!(close(periodic.sample(5.75).position, 0.0));
        check_derivatives(&periodic, &[1.2, 2.5, 4.2, 6.6]);
    }

    #[test]
    fn smooth_and_steps_reach_their_targets() {
        let s = Smooth {
            from: 0.0,
            to: 0.1,
            at: 0.5,
            duration: 1.0,
        };
        assert_eq!(s.sample(0.0).position, 0.0);
        assert!((s.sample(1.0).position - 0.05).abs() < 1e-12);
        assert_eq!(s.sample(2.0).position, 0.1);
        let m = MultiStep {
            from: 0.1,
            steps: vec![
                StepPoint { at: 1.0, to: 0.2 },
                StepPoint { at: 2.0, to: 0.15 },
            ],
        };
        assert_eq!(m.sample(0.5).position, 0.1);
        assert_eq!(m.sample(1.0).position, 0.2);
        assert_eq!(m.sample(2.5).position, 0.15);
        let step = Step {
            from: 1.0,
            to: 2.0,
            at: 0.5,
        };
        assert_eq!((step.sample(0.4), step.sample(0.5)), (hold(1.0), hold(2.0)));
    }
}
