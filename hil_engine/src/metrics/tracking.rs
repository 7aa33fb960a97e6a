//! One cylinder's tracking metrics, accumulated sample by sample.
//!
//! Every figure of the module's docs is a running sum, a running extreme or a state of
//! a step's span, so [`TrackingRecorder`] keeps no per-sample history: a day of ticks
//! costs what a second does. The sums run in sample order, so they are the very f64s a
//! pass over all the samples gives; only `sigma_e` (Welford's update instead of a second
//! pass about the mean) may differ from a two-pass result in the last bits.

use serde::{Deserialize, Serialize};

use crate::types::{CylinderRow, StepSpan};

use super::series::{Channel, Envelope};

/// Tracking metrics of one cylinder (mm, s, %).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingMetrics {
    /// Samples.
    pub samples: u64,
    /// max |e|, mm.
    pub max_abs_error_mm: f64,
    /// mean |e|, mm.
    pub mean_abs_error_mm: f64,
    /// std of |e| about its mean (the paper's sigma_e), mm.
    pub std_error_mm: f64,
    /// RMS error, mm.
    pub rmse_mm: f64,
    /// Step metrics, when the reference is a single step.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step: Option<StepMetrics>,
    /// Step metrics of every step of a step or multi-step reference, in time order
    /// (a single step: the same as `step`). Left out of the JSON when there is none, so
    /// read back as none when absent.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub steps: Vec<StepMetrics>,
    /// Total variation of the valve command, V (sum of |u_k - u_{k-1}|): input smoothness.
    pub command_total_variation_v: f64,
    /// [`TrackingMetrics::command_total_variation_v`] per second of recorded time, V/s.
    pub command_total_variation_v_per_s: f64,
}

impl TrackingMetrics {
    /// The worst value of a step metric over all steps: the largest, or `None` if there
    /// are no steps or any step has none (a step that never settled fails its limit).
    pub fn worst_step(&self, f: impl Fn(&StepMetrics) -> Option<f64>) -> Option<f64> {
        if self.steps.is_empty() {
            return None;
        }
        self.steps
            .iter()
            .map(f)
            .try_fold(f64::NEG_INFINITY, |m, v| v.map(|v| m.max(v)))
    }
}

/// Metrics of a step response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// When the step happens, s.
    pub at_s: f64,
    /// The step, `to - from`, mm.
    pub size_mm: f64,
    /// 10 % to 90 % rise time, s (`null`: never reached 90 % of the step).
    pub rise_time_s: Option<f64>,
    /// Overshoot beyond the target, % of the step (0 if none).
    pub overshoot_percent: f64,
    /// Overshoot beyond the target, mm (0 if none).
    pub overshoot_mm: f64,
    /// Time after the step until the position stays within 2 % of the step of the
    /// target, s (`null`: never settled).
    pub settling_time_s: Option<f64>,
    /// |e| at the last sample of the step's span (the end of the run for the last
    /// step), mm.
    pub steady_state_error_mm: f64,
}

/// The running sums and extremes of the error `e = r - y`.
#[derive(Debug, Clone, Copy, Default)]
struct ErrorSums {
    n: u64,
    max_abs: f64,
    sum_abs: f64,
    sum_sq: f64,
    /// Welford's running mean and sum of squared deviations of |e|.
    mean_abs: f64,
    m2_abs: f64,
}

impl ErrorSums {
    fn push(&mut self, e: f64) {
        let a = e.abs();
        self.n += 1;
        self.max_abs = self.max_abs.max(a);
        self.sum_abs += a;
        self.sum_sq += e * e;
        let d = a - self.mean_abs;
        self.mean_abs += d / self.n as f64;
        self.m2_abs += d * (a - self.mean_abs);
    }
}

/// The ITAE's trapezoids, one per pair of consecutive samples (see [`itae`]).
#[derive(Debug, Clone, Copy, Default)]
struct ItaeSum {
    /// The first sample's time (`None`: no sample yet).
    t0: Option<f64>,
    /// The previous sample: its time from `t0`, and its error.
    prev: (f64, f64),
    sum: f64,
    /// A sample was not finite or time went backwards: no ITAE.
    invalid: bool,
}

impl ItaeSum {
    fn push(&mut self, t: f64, e: f64) {
        let Some(t0) = self.t0 else {
            self.t0 = Some(t);
            // Its time from itself: 0, or NaN for a time that is not finite (which the
            // next sample's check then refuses).
            self.prev = (if t.is_finite() { 0.0 } else { f64::NAN }, e);
            return;
        };
        let ((ta, ea), tb, eb) = (self.prev, t - t0, e);
        self.prev = (tb, eb);
        if !(ta.is_finite() && tb.is_finite() && ea.is_finite() && eb.is_finite()) || tb < ta {
            self.invalid = true;
            return;
        }
        self.sum += trapezoid(ta, ea, tb, eb);
    }

    fn value(&self) -> Option<f64> {
        (!self.invalid).then_some(self.sum)
    }
}

/// `integral t |e| dt` over one interval, trapezoidal.
fn trapezoid(ta: f64, ea: f64, tb: f64, eb: f64) -> f64 {
    0.5 * (tb - ta) * (ta * ea.abs() + tb * eb.abs())
}

/// Where a step's response stands against the 2 % band.
#[derive(Debug, Clone, Copy)]
enum Band {
    /// No sample outside the band yet.
    NeverLeft,
    /// The last sample was outside.
    Outside,
    /// Inside since this sample's time, after having been outside.
    InsideSince(f64),
}

/// One step's span, judged as its samples come.
#[derive(Debug, Clone, Copy)]
struct StepState {
    span: StepSpan,
    samples: u64,
    first_t: f64,
    /// The previous sample of the span, `(t, y)`.
    prev: (f64, f64),
    overshoot: f64,
    band: Band,
    /// The 10 % and 90 % crossings, interpolated.
    crossed: [Option<f64>; 2],
    last_error: f64,
}

/// The fractions of the step whose crossings make the rise time.
const RISE_LEVELS: [f64; 2] = [0.1, 0.9];

impl StepState {
    fn new(span: StepSpan) -> StepState {
        StepState {
            span,
            samples: 0,
            first_t: 0.0,
            prev: (0.0, 0.0),
            overshoot: 0.0,
            band: Band::NeverLeft,
            crossed: [None; 2],
            last_error: 0.0,
        }
    }

    fn push(&mut self, t: f64, reference: f64, y: f64) {
        let s = self.span;
        // The span is `at <= t < until` (times never decrease).
        if t < s.at || s.until.is_some_and(|u| t >= u) {
            return;
        }
        let size = s.to - s.from;
        // Progress along the step, 0 at `from`, 1 at `to`.
        let progress = |y: f64| (y - s.from) / size;
        let first = self.samples == 0;
        if first {
            self.first_t = t;
        }
        for (crossed, level) in self.crossed.iter_mut().zip(RISE_LEVELS) {
            if crossed.is_none() && progress(y) >= level {
                *crossed = Some(if first {
                    t
                } else {
                    let (t0, y0) = self.prev;
                    let (p0, p1) = (progress(y0), progress(y));
                    t0 + (level - p0) / (p1 - p0) * (t - t0)
                });
            }
        }
        self.overshoot = self.overshoot.max(size.signum() * (y - s.to));
        // Settled from the sample after the last one outside the band.
        self.band = if (y - s.to).abs() > 0.02 * size.abs() {
            Band::Outside
        } else {
            match self.band {
                Band::Outside => Band::InsideSince(t),
                b => b,
            }
        };
        self.last_error = reference - y;
        self.prev = (t, y);
        self.samples += 1;
    }

    /// The step's metrics; `None` if no sample fell in its span (the run ended before
    /// the step).
    fn metrics(&self) -> Option<StepMetrics> {
        if self.samples == 0 {
            return None;
        }
        let s = self.span;
        let size = s.to - s.from;
        let settling = match self.band {
            Band::NeverLeft => Some(self.first_t - s.at),
            Band::InsideSince(t) => Some(t - s.at),
            Band::Outside => None,
        };
        let rise = match self.crossed {
            [Some(a), Some(b)] => Some(b - a),
            _ => None,
        };
        Some(StepMetrics {
            at_s: s.at,
            size_mm: size * 1e3,
            rise_time_s: rise,
            overshoot_percent: 100.0 * self.overshoot / size.abs(),
            overshoot_mm: self.overshoot * 1e3,
            settling_time_s: settling,
            steady_state_error_mm: self.last_error.abs() * 1e3,
        })
    }
}

/// Collects one cylinder's samples during a run: the metrics, accumulated as the
/// samples come, and the bounded time series the report's charts are drawn from (so
/// nothing is read back from `signals.csv`, and memory does not grow with the run).
#[derive(Debug, Clone, Default)]
pub struct TrackingRecorder {
    errors: ErrorSums,
    itae: ItaeSum,
    steps: Vec<StepState>,
    /// The previous command and the total variation so far.
    last_command: Option<f64>,
    command_tv: f64,
    last_t: f64,
    series: Envelope,
}

impl TrackingRecorder {
    /// A recorder that also judges each of `steps` (in time order; see
    /// [`crate::scenario::Reference::steps`]); a "step" to where it started is none.
    pub fn with_steps(steps: &[StepSpan]) -> TrackingRecorder {
        TrackingRecorder {
            steps: steps
                .iter()
                .filter(|s| s.to != s.from)
                .map(|&s| StepState::new(s))
                .collect(),
            ..TrackingRecorder::default()
        }
    }

    /// Adds one sample: time, reference, true position (m), applied command (V). The
    /// pressures of this sample are not known: NaN (left out of charts).
    pub fn push(&mut self, t: f64, reference: f64, position: f64, command: f64) {
        self.push_all(t, reference, position, command, f64::NAN, f64::NAN);
    }

    /// Adds one sample from the tick's `signals.csv` row (true values).
    pub fn push_row(&mut self, t: f64, row: &CylinderRow) {
        self.push_all(
            t,
            row.reference,
            row.position,
            row.command,
            row.pressure_cap,
            row.pressure_rod,
        );
    }

    fn push_all(
        &mut self,
        t: f64,
        reference: f64,
        position: f64,
        command: f64,
        p_cap: f64,
        p_rod: f64,
    ) {
        let e = reference - position;
        self.last_t = t;
        self.errors.push(e);
        self.itae.push(t, e);
        if let Some(last) = self.last_command {
            self.command_tv += (command - last).abs();
        }
        self.last_command = Some(command);
        for s in &mut self.steps {
            s.push(t, reference, position);
        }
        let mut values = [0.0; Channel::ALL.len()];
        for (v, c) in values.iter_mut().zip(Channel::ALL) {
            *v = match c {
                Channel::Reference => reference,
                Channel::Position => position,
                Channel::Error => e,
                Channel::Command => command,
                Channel::PressureCap => p_cap,
                Channel::PressureRod => p_rod,
            };
        }
        self.series.push(t, values);
    }

    /// Samples so far.
    pub fn samples(&self) -> u64 {
        self.errors.n
    }

    /// The time series for charts (exact for short runs, thinned for long ones).
    pub fn series(&self) -> &Envelope {
        &self.series
    }

    /// ITAE of the tracking error so far, `integral t |r - y| dt` in m s^2 with `t` from
    /// the first sample ([`itae`]): the PSO's fitness. `None` when a sample is not finite.
    pub fn itae(&self) -> Option<f64> {
        self.itae.value()
    }

    /// The metrics so far, with step metrics for each step given at construction that
    /// has begun. `step` is set when there is exactly one.
    pub fn metrics(&self) -> TrackingMetrics {
        let n = self.errors.n;
        if n == 0 {
            return TrackingMetrics::default();
        }
        let nf = n as f64;
        let e = &self.errors;
        // The first sample's time is the ITAE's origin.
        let span = self.last_t - self.itae.t0.unwrap_or(self.last_t);
        let steps: Vec<StepMetrics> = self.steps.iter().filter_map(StepState::metrics).collect();
        TrackingMetrics {
            samples: n,
            max_abs_error_mm: e.max_abs * 1e3,
            mean_abs_error_mm: e.sum_abs / nf * 1e3,
            std_error_mm: (e.m2_abs / nf).sqrt() * 1e3,
            rmse_mm: (e.sum_sq / nf).sqrt() * 1e3,
            step: (steps.len() == 1).then(|| steps[0].clone()),
            steps,
            command_total_variation_v: self.command_tv,
            command_total_variation_v_per_s: if span > 0.0 {
                self.command_tv / span
            } else {
                0.0
            },
        }
    }
}

/// ITAE `integral of t |e(t)| dt` by the trapezoidal rule over samples `(t_i, e_i)`, with
/// `t` measured from the first sample. `times` must be non-decreasing and as long as
/// `errors`; returns `None` otherwise or when a value is not finite.
pub fn itae(times: &[f64], errors: &[f64]) -> Option<f64> {
    if times.len() != errors.len() {
        return None;
    }
    let mut sum = ItaeSum::default();
    for (&t, &e) in times.iter().zip(errors) {
        sum.push(t, e);
    }
    sum.value()
}

#[cfg(test)]
mod tests;
