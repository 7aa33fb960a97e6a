//! Tracking and timing metrics, computed from what the recorder kept.
//!
//! The tracking metrics follow the paper's section 9 so that a run can be put next to
//! its Tables 4 and 5: over the N samples of the error `e_i = r_i - y_i` (reference
//! minus the *true* rod position, not the sensor reading: a sensor fault must show up
//! as an error, not hide one),
//!
//! * `Me = max |e_i|`,
//! * `mu_e = (1/N) sum |e_i|`,
//! * `sigma_e = sqrt((1/N) sum (|e_i| - mu_e)^2)` — the paper's standard deviation is
//!   that of |e| about mu_e (its formula subtracts the mean absolute error),
//! * RMSE `sqrt((1/N) sum e_i^2)`,
//!
//! and for a single step (from -> to at t0): overshoot beyond `to` in the direction of
//! the step as % of the step, the 2 % settling time after t0 (the last time the
//! position is outside `to ± 2 % of the step`), and the steady-state error (|e| at the
//! last sample).

use serde::Serialize;

/// Tracking metrics of one cylinder (mm, s, %).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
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
    /// Total variation of the valve command, V (sum of |u_k - u_{k-1}|): input smoothness.
    pub command_total_variation_v: f64,
}

/// Metrics of a step response.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StepMetrics {
    /// Overshoot beyond the target, % of the step (0 if none).
    pub overshoot_percent: f64,
    /// Time after the step until the position stays within 2 % of the step of the
    /// target, s (`null`: never settled).
    pub settling_time_s: Option<f64>,
    /// |e| at the end of the run, mm.
    pub steady_state_error_mm: f64,
}

/// Collects one cylinder's samples during a run.
#[derive(Debug, Clone, Default)]
pub struct TrackingRecorder {
    times: Vec<f64>,
    reference: Vec<f64>,
    position: Vec<f64>,
    last_command: Option<f64>,
    command_tv: f64,
}

impl TrackingRecorder {
    /// Adds one sample: time, reference, true position (m), applied command (V).
    pub fn push(&mut self, t: f64, reference: f64, position: f64, command: f64) {
        self.times.push(t);
        self.reference.push(reference);
        self.position.push(position);
        if let Some(last) = self.last_command {
            self.command_tv += (command - last).abs();
        }
        self.last_command = Some(command);
    }

    /// The metrics so far; `step` = `(from, to, at)` of a single-step reference.
    pub fn metrics(&self, step: Option<(f64, f64, f64)>) -> TrackingMetrics {
        let n = self.times.len();
        if n == 0 {
            return TrackingMetrics::default();
        }
        let errors: Vec<f64> = self
            .reference
            .iter()
            .zip(&self.position)
            .map(|(r, y)| r - y)
            .collect();
        let nf = n as f64;
        let max = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        let mean = errors.iter().map(|e| e.abs()).sum::<f64>() / nf;
        let var = errors.iter().map(|e| (e.abs() - mean).powi(2)).sum::<f64>() / nf;
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / nf).sqrt();
        TrackingMetrics {
            samples: n as u64,
            max_abs_error_mm: max * 1e3,
            mean_abs_error_mm: mean * 1e3,
            std_error_mm: var.sqrt() * 1e3,
            rmse_mm: rms * 1e3,
            step: step.map(|s| self.step_metrics(s, errors[n - 1])),
            command_total_variation_v: self.command_tv,
        }
    }

    fn step_metrics(&self, (from, to, at): (f64, f64, f64), last_error: f64) -> StepMetrics {
        let size = to - from;
        let dir = size.signum();
        let band = 0.02 * size.abs();
        let mut overshoot = 0.0f64;
        let mut last_outside: Option<f64> = None;
        let mut any_after = false;
        for (&t, &y) in self.times.iter().zip(&self.position) {
            if t < at {
                continue;
            }
            any_after = true;
            overshoot = overshoot.max(dir * (y - to));
            if (y - to).abs() > band {
                last_outside = Some(t);
            }
        }
        let end = self.times.last().copied().unwrap_or(0.0);
        let settling = match last_outside {
            None if any_after => Some(0.0),
            None => None,
            // Still outside at the last sample: never settled.
            Some(t) if t >= end => None,
            Some(t) => {
                let period = if self.times.len() > 1 {
                    self.times[1] - self.times[0]
                } else {
                    0.0
                };
                Some(t + period - at)
            }
        };
        StepMetrics {
            overshoot_percent: 100.0 * overshoot.max(0.0) / size.abs(),
            settling_time_s: settling,
            steady_state_error_mm: last_error.abs() * 1e3,
        }
    }
}

/// Percentiles of a latency sample, µs.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Samples.
    pub samples: u64,
}

impl Latency {
    /// From samples in µs (nearest-rank percentiles).
    pub fn from_samples(samples: &[f64]) -> Latency {
        if samples.is_empty() {
            return Latency::default();
        }
        let mut s = samples.to_vec();
        s.sort_by(f64::total_cmp);
        let rank = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Latency {
            p50: rank(0.50),
            p99: rank(0.99),
            p999: rank(0.999),
            max: s[s.len() - 1],
            samples: s.len() as u64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_definitions() {
        let mut r = TrackingRecorder::default();
        // errors: +1 mm, -3 mm -> |e| = 1, 3: max 3, mean 2, std 1, rmse sqrt(5)
        r.push(0.0, 0.001, 0.0, 0.0);
        r.push(0.002, 0.0, 0.003, 1.0);
        let m = r.metrics(None);
        assert!((m.max_abs_error_mm - 3.0).abs() < 1e-9);
        assert!((m.mean_abs_error_mm - 2.0).abs() < 1e-9);
        assert!((m.std_error_mm - 1.0).abs() < 1e-9);
        assert!((m.rmse_mm - 5f64.sqrt()).abs() < 1e-9);
        assert!((m.command_total_variation_v - 1.0).abs() < 1e-12);
    }

    #[test]
    fn step_overshoot_and_settling() {
        let mut r = TrackingRecorder::default();
        // 0 -> 0.1 at t = 0; response 0, 0.05, 0.11, 0.101, 0.1, 0.1
        for (k, y) in [0.0, 0.05, 0.11, 0.101, 0.1, 0.1].into_iter().enumerate() {
            r.push(k as f64 * 0.1, 0.1, y, 0.0);
        }
        let s = r.metrics(Some((0.0, 0.1, 0.0))).step.unwrap();
        assert!((s.overshoot_percent - 10.0).abs() < 1e-9);
        // last outside the 2 mm band at t = 0.2 (0.11): settled from 0.3
        assert!((s.settling_time_s.unwrap() - 0.3).abs() < 1e-9);
    }

    #[test]
    fn percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let l = Latency::from_samples(&v);
        assert_eq!((l.p50, l.p99, l.max), (50.0, 99.0, 100.0));
    }
}
