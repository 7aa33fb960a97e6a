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
//! and for each step of a step or multi-step reference (from -> to at t0, held until
//! the next step or the end of the run: the step's *span*):
//!
//! * rise time: 10 % to 90 % of the step, each crossing linearly interpolated between
//!   samples (`null`: never reached 90 % within the span),
//! * overshoot beyond `to` in the direction of the step, as % of the step and in mm
//!   (the paper's "maximum step error" Ms is read as the latter; the paper does not
//!   define it further),
//! * the 2 % settling time after t0 (until the sample after the last one outside
//!   `to ± 2 % of the step`; `null`: still outside at the span's last sample),
//! * the steady-state error: |e| at the span's last sample.
//!
//! Control-input smoothness (the paper claims its observer smooths the input) is the
//! total variation of the applied valve command, `TV = sum |u_k - u_(k-1)|` in V, and
//! per second of run time so that runs of different lengths compare.
//!
//! The PSO's fitness, the ITAE `integral t |e(t)| dt` (paper eq. 59), is computed here
//! too ([`TrackingRecorder::itae`], [`itae`]): one place for every figure of a run.
//!
//! Bus timing ([`PeriodRecorder`]): per CAN id and sender, the intervals between
//! consecutive frames (mean, std, min, max and the peak-to-peak jitter `max - min`), on
//! the bus's clock (virtual time in lockstep: there the jitter is the wire model's
//! arbitration and queueing; wall time in real time and on SocketCAN).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use bench_can::{ExtendedId, Id, Received, StandardId};
use can_matrix::dbc::Dbc;

use crate::types::{CylinderRow, StepSpan};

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
    /// (a single step: the same as `step`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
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

/// Collects one cylinder's samples during a run: what the metrics are computed from,
/// and the time series the report's charts are drawn from (so nothing is read back
/// from `signals.csv`).
#[derive(Debug, Clone, Default)]
pub struct TrackingRecorder {
    times: Vec<f64>,
    reference: Vec<f64>,
    position: Vec<f64>,
    command: Vec<f64>,
    pressure_cap: Vec<f64>,
    pressure_rod: Vec<f64>,
    command_tv: f64,
}

impl TrackingRecorder {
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
        if let Some(last) = self.command.last() {
            self.command_tv += (command - last).abs();
        }
        self.times.push(t);
        self.reference.push(reference);
        self.position.push(position);
        self.command.push(command);
        self.pressure_cap.push(p_cap);
        self.pressure_rod.push(p_rod);
    }

    /// Sample times, s.
    pub fn times(&self) -> &[f64] {
        &self.times
    }
    /// Reference positions, m.
    pub fn reference(&self) -> &[f64] {
        &self.reference
    }
    /// True positions, m.
    pub fn position(&self) -> &[f64] {
        &self.position
    }
    /// Applied valve commands, V.
    pub fn command(&self) -> &[f64] {
        &self.command
    }
    /// Cap-side pressures, Pa (NaN where not recorded).
    pub fn pressure_cap(&self) -> &[f64] {
        &self.pressure_cap
    }
    /// Rod-side pressures, Pa (NaN where not recorded).
    pub fn pressure_rod(&self) -> &[f64] {
        &self.pressure_rod
    }

    /// ITAE of the tracking error so far, `integral t |r - y| dt` in m s^2 with `t` from
    /// the first sample ([`itae`]): the PSO's fitness. `None` when a sample is not finite.
    pub fn itae(&self) -> Option<f64> {
        let errors: Vec<f64> = self
            .reference
            .iter()
            .zip(&self.position)
            .map(|(r, y)| r - y)
            .collect();
        itae(&self.times, &errors)
    }

    /// The metrics so far; `step` = `(from, to, at)` of a single-step reference.
    pub fn metrics(&self, step: Option<(f64, f64, f64)>) -> TrackingMetrics {
        let spans: Vec<StepSpan> = step
            .map(|(from, to, at)| StepSpan {
                from,
                to,
                at,
                until: None,
            })
            .into_iter()
            .collect();
        self.metrics_for(&spans)
    }

    /// The metrics so far, with step metrics for each of `steps` (in time order; see
    /// [`crate::scenario::Reference::steps`]). `step` is set when there is exactly one.
    pub fn metrics_for(&self, steps: &[StepSpan]) -> TrackingMetrics {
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
        let span = self.times[n - 1] - self.times[0];
        let steps: Vec<StepMetrics> = steps
            .iter()
            .filter(|s| s.to != s.from)
            .filter_map(|s| self.step_metrics(s))
            .collect();
        TrackingMetrics {
            samples: n as u64,
            max_abs_error_mm: max * 1e3,
            mean_abs_error_mm: mean * 1e3,
            std_error_mm: var.sqrt() * 1e3,
            rmse_mm: rms * 1e3,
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

    /// The metrics of one step over the samples of its span; `None` if no sample falls
    /// in the span (the run ended before the step).
    fn step_metrics(&self, s: &StepSpan) -> Option<StepMetrics> {
        let lo = self.times.partition_point(|&t| t < s.at);
        let hi = s
            .until
            .map_or(self.times.len(), |u| self.times.partition_point(|&t| t < u));
        if lo >= hi {
            return None;
        }
        let (times, pos) = (&self.times[lo..hi], &self.position[lo..hi]);
        let size = s.to - s.from;
        let dir = size.signum();
        let band = 0.02 * size.abs();
        // Progress along the step, 0 at `from`, 1 at `to`.
        let progress = |y: f64| (y - s.from) / size;
        let overshoot = pos.iter().fold(0.0f64, |m, &y| m.max(dir * (y - s.to)));
        // Settled from the sample after the last one outside the band.
        let settling = match pos.iter().rposition(|&y| (y - s.to).abs() > band) {
            None => Some(times[0] - s.at),
            Some(i) if i + 1 < times.len() => Some(times[i + 1] - s.at),
            Some(_) => None,
        };
        let crossing = |level: f64| {
            let i = pos.iter().position(|&y| progress(y) >= level)?;
            if i == 0 {
                return Some(times[0]);
            }
            let (p0, p1) = (progress(pos[i - 1]), progress(pos[i]));
            let f = (level - p0) / (p1 - p0);
            Some(times[i - 1] + f * (times[i] - times[i - 1]))
        };
        let rise = match (crossing(0.1), crossing(0.9)) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        };
        let last = pos.len() - 1;
        let last_error = self.reference[lo + last] - pos[last];
        Some(StepMetrics {
            at_s: s.at,
            size_mm: size * 1e3,
            rise_time_s: rise,
            overshoot_percent: 100.0 * overshoot / size.abs(),
            overshoot_mm: overshoot * 1e3,
            settling_time_s: settling,
            steady_state_error_mm: last_error.abs() * 1e3,
        })
    }
}

/// Who sent a frame, as the harness sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameSource {
    /// The harness's own frames (the plant's sensors, `Sync`, references, status).
    Plant,
    /// Everyone else on the bus: the controller (or, on a shared SocketCAN interface,
    /// any other node).
    Controller,
}

impl FrameSource {
    /// As in the report.
    pub fn as_str(self) -> &'static str {
        match self {
            FrameSource::Plant => "plant",
            FrameSource::Controller => "controller",
        }
    }
}

/// The period statistics of one CAN id from one sender (µs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeriodStats {
    /// The id as candump writes it, `0x010` (eight hex digits: extended).
    pub id: String,
    /// The bench message it carries (`null`: not a bench id).
    pub name: Option<std::borrow::Cow<'static, str>>,
    /// `plant` or `controller`.
    pub source: FrameSource,
    /// Frames seen.
    pub frames: u64,
    /// Mean interval between consecutive frames, µs (0 with fewer than two frames).
    pub period_mean_us: f64,
    /// Standard deviation of the intervals, µs.
    pub period_std_us: f64,
    /// Shortest interval, µs.
    pub period_min_us: f64,
    /// Longest interval, µs.
    pub period_max_us: f64,
    /// Peak-to-peak jitter, `period_max_us - period_min_us`, µs.
    pub jitter_us: f64,
    /// The matrix's cycle time of the message, µs (`null`: none, or not a message of it).
    #[serde(default)]
    pub cycle_us: Option<f64>,
    /// Intervals over 1.5 cycle times: frames missing from the cyclic stream.
    #[serde(default)]
    pub gaps: u64,
    /// Received messages: how often nothing came for the message's timeout.
    #[serde(default)]
    pub timeouts: u64,
    /// Received messages: frames dropped for a CRC mismatch of the message's profile.
    #[serde(default)]
    pub crc_errors: u64,
    /// Received messages: good frames whose counter showed a gap, a repetition or a
    /// reordering.
    #[serde(default)]
    pub counter_errors: u64,
    /// Received messages: frames inferred lost from the counter.
    #[serde(default)]
    pub lost: u64,
}

/// Running interval statistics of one (sender, id) (Welford's mean and variance).
#[derive(Debug, Clone, Copy)]
struct Intervals {
    frames: u64,
    /// Intervals over 1.5 cycle times (frames missing from a cyclic stream).
    gaps: u64,
    last_ns: u64,
    mean: f64,
    m2: f64,
    min: f64,
    max: f64,
}

/// Ids tracked per sender; frames of further ids are only counted
/// ([`PeriodRecorder::untracked`]): a controller spraying random ids must not grow the
/// report without bound.
pub const MAX_TRACKED_IDS: usize = 64;

/// Per-id period and jitter of the frames on the bus, for frames from the harness
/// (plant) and from the controller separately. Fed with every frame the runner logs;
/// O(1) per frame, no allocation after an id's first frame.
#[derive(Debug, Clone, Default)]
pub struct PeriodRecorder {
    ids: BTreeMap<(FrameSource, u32), Intervals>,
    untracked: u64,
    /// The matrix's cycle time per id word, µs: the reference of the gaps.
    cycles: BTreeMap<u32, f64>,
}

impl PeriodRecorder {
    /// A recorder that knows each id's cycle time (id word with bit 31 for extended
    /// ids, µs), to count gaps and report the cycle beside the measured period.
    pub fn with_cycles(cycles: impl IntoIterator<Item = (u32, f64)>) -> Self {
        PeriodRecorder {
            cycles: cycles.into_iter().collect(),
            ..PeriodRecorder::default()
        }
    }

    /// Notes one frame (its bus timestamp and id; `own` frames are the harness's).
    pub fn observe(&mut self, rx: &Received) {
        let source = if rx.own {
            FrameSource::Plant
        } else {
            FrameSource::Controller
        };
        // The id word: extended ids carry bit 31 so they never collide with standard ones.
        let word = rx.id()
            | if bench_can::frame::is_extended(&rx.frame) {
                1 << 31
            } else {
                0
            };
        self.observe_at(source, word, rx.timestamp.0);
    }

    /// Notes a frame of id word `word` (bit 31: extended) from `source` at `t_ns`.
    pub fn observe_at(&mut self, source: FrameSource, word: u32, t_ns: u64) {
        let key = (source, word);
        // The hot path: an id seen before, one lookup.
        if let Some(iv) = self.ids.get_mut(&key) {
            // A timestamp going backwards (a reordered frame) counts as a zero interval.
            let dt = t_ns.saturating_sub(iv.last_ns) as f64 * 1e-3;
            iv.last_ns = t_ns;
            iv.frames += 1;
            let n = (iv.frames - 1) as f64;
            let delta = dt - iv.mean;
            iv.mean += delta / n;
            iv.m2 += delta * (dt - iv.mean);
            iv.min = iv.min.min(dt);
            iv.max = iv.max.max(dt);
            if self.cycles.get(&word).is_some_and(|c| dt > 1.5 * c) {
                iv.gaps += 1;
            }
            return;
        }
        if self.ids.keys().filter(|k| k.0 == source).count() >= MAX_TRACKED_IDS {
            self.untracked += 1;
            return;
        }
        self.ids.insert(
            key,
            Intervals {
                frames: 1,
                gaps: 0,
                last_ns: t_ns,
                mean: 0.0,
                m2: 0.0,
                min: f64::INFINITY,
                max: f64::NEG_INFINITY,
            },
        );
    }

    /// Frames of ids beyond [`MAX_TRACKED_IDS`] per sender (not in [`Self::stats`]).
    pub fn untracked(&self) -> u64 {
        self.untracked
    }

    /// The statistics, plant frames first, each sender by id; names from `dbc`.
    pub fn stats(&self, dbc: &Dbc) -> Vec<PeriodStats> {
        self.ids
            .iter()
            .map(|(&(source, word), iv)| {
                let raw = word & !(1 << 31);
                let (id, hex) = if word & (1 << 31) != 0 {
                    (
                        ExtendedId::new(raw).map(Id::Extended),
                        format!("0x{raw:08X}"),
                    )
                } else {
                    (
                        u16::try_from(raw)
                            .ok()
                            .and_then(StandardId::new)
                            .map(Id::Standard),
                        format!("0x{raw:03X}"),
                    )
                };
                let intervals = iv.frames - 1;
                let (min, max) = if intervals > 0 {
                    (iv.min, iv.max)
                } else {
                    (0.0, 0.0)
                };
                PeriodStats {
                    id: hex,
                    name: id
                        .and_then(|id| dbc.message_by_id(id).ok())
                        .map(|m| m.name().to_string().into()),
                    source,
                    frames: iv.frames,
                    period_mean_us: iv.mean,
                    period_std_us: if intervals > 0 {
                        (iv.m2 / intervals as f64).sqrt()
                    } else {
                        0.0
                    },
                    period_min_us: min,
                    period_max_us: max,
                    jitter_us: max - min,
                    cycle_us: self.cycles.get(&word).copied(),
                    gaps: iv.gaps,
                    timeouts: 0,
                    crc_errors: 0,
                    counter_errors: 0,
                    lost: 0,
                }
            })
            .collect()
    }
}

/// Percentiles of a latency sample, µs.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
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

/// ITAE `integral of t |e(t)| dt` by the trapezoidal rule over samples `(t_i, e_i)`, with
/// `t` measured from the first sample. `times` must be non-decreasing and as long as
/// `errors`; returns `None` otherwise or when a value is not finite.
pub fn itae(times: &[f64], errors: &[f64]) -> Option<f64> {
    if times.len() != errors.len() {
        return None;
    }
    let Some(&t0) = times.first() else {
        return Some(0.0);
    };
    let mut sum = 0.0;
    for i in 1..times.len() {
        let (ta, tb) = (times[i - 1] - t0, times[i] - t0);
        let (ea, eb) = (errors[i - 1], errors[i]);
        if !(ta.is_finite() && tb.is_finite() && ea.is_finite() && eb.is_finite()) || tb < ta {
            return None;
        }
        sum += 0.5 * (tb - ta) * (ta * ea.abs() + tb * eb.abs());
    }
    Some(sum)
}

#[cfg(test)]
mod tests {
    #[test]
    fn itae_of_a_constant_error() {
        // integral_0^2 t * 0.5 dt = 1.
        let t: Vec<f64> = (0..=200).map(|i| i as f64 * 0.01).collect();
        let e = vec![-0.5; t.len()];
        assert!((super::itae(&t, &e).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(super::itae(&t[..3], &e[..2]), None);
        let mut rec = super::TrackingRecorder::default();
        for &ti in &t {
            rec.push(ti, 0.1, 0.6, 0.0);
        }
        assert!((rec.itae().unwrap() - 1.0).abs() < 1e-12);
    }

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

    /// A hand-made step response sampled every 0.1 s: 0 -> 100 mm at t = 0.
    fn step_recorder(ys: &[f64]) -> TrackingRecorder {
        let mut r = TrackingRecorder::default();
        for (k, &y) in ys.iter().enumerate() {
            r.push(k as f64 * 0.1, 0.1, y, 0.0);
        }
        r
    }

    #[test]
    fn rise_time_interpolates_the_10_and_90_percent_crossings() {
        // 0, 0.05, 0.1: 10 % (0.01) is crossed at 0.02 s, 90 % (0.09) at 0.18 s.
        let r = step_recorder(&[0.0, 0.05, 0.1, 0.1]);
        let s = r.metrics(Some((0.0, 0.1, 0.0))).step.unwrap();
        assert!((s.rise_time_s.unwrap() - 0.16).abs() < 1e-12, "{s:?}");
        assert_eq!(s.size_mm, 100.0);
        // Never reaching 90 %: no rise time, and never settled.
        let r = step_recorder(&[0.0, 0.05, 0.08, 0.085]);
        let s = r.metrics(Some((0.0, 0.1, 0.0))).step.unwrap();
        assert_eq!((s.rise_time_s, s.settling_time_s), (None, None));
        assert!((s.steady_state_error_mm - 15.0).abs() < 1e-9);
    }

    #[test]
    fn downward_step_overshoot_in_mm_and_percent() {
        // 0.11 -> 0.01 (a 100 mm retraction) undershooting to 0.005: 5 mm, 5 %.
        let mut r = TrackingRecorder::default();
        for (k, y) in [0.11, 0.06, 0.005, 0.01, 0.01].into_iter().enumerate() {
            r.push(k as f64 * 0.1, 0.01, y, 0.0);
        }
        let s = r.metrics(Some((0.11, 0.01, 0.0))).step.unwrap();
        assert!((s.overshoot_mm - 5.0).abs() < 1e-9 && (s.overshoot_percent - 5.0).abs() < 1e-9);
        assert!((s.settling_time_s.unwrap() - 0.3).abs() < 1e-12);
    }

    #[test]
    fn multi_step_spans_are_judged_separately() {
        // 0 -> 0.1 at 0 s, -> 0 at 0.3 s; samples every 0.1 s.
        let mut r = TrackingRecorder::default();
        let refs = [0.1, 0.1, 0.1, 0.0, 0.0, 0.0];
        let ys = [0.0, 0.12, 0.1, 0.1, 0.0, 0.0];
        for k in 0..6 {
            r.push(k as f64 * 0.1, refs[k], ys[k], 0.0);
        }
        let spans = [
            StepSpan {
                from: 0.0,
                to: 0.1,
                at: 0.0,
                until: Some(0.3),
            },
            StepSpan {
                from: 0.1,
                to: 0.0,
                at: 0.3,
                until: None,
            },
        ];
        let m = r.metrics_for(&spans);
        assert!(m.step.is_none());
        assert_eq!(m.steps.len(), 2);
        // First span: 20 % overshoot at 0.1 s, settled from 0.2 s.
        assert!((m.steps[0].overshoot_percent - 20.0).abs() < 1e-9);
        assert!((m.steps[0].settling_time_s.unwrap() - 0.2).abs() < 1e-12);
        // Second: no overshoot, settled from 0.4 s, i.e. 0.1 s after its step.
        assert_eq!(m.steps[1].overshoot_percent, 0.0);
        assert!((m.steps[1].settling_time_s.unwrap() - 0.1).abs() < 1e-12);
        assert!((m.worst_step(|s| Some(s.overshoot_percent)).unwrap() - 20.0).abs() < 1e-9);
        assert!((m.worst_step(|s| s.settling_time_s).unwrap() - 0.2).abs() < 1e-12);
    }

    #[test]
    fn worst_step_is_none_when_any_step_has_none() {
        let m = TrackingMetrics {
            steps: vec![
                StepMetrics {
                    settling_time_s: Some(0.5),
                    ..StepMetrics::default()
                },
                StepMetrics {
                    settling_time_s: None,
                    ..StepMetrics::default()
                },
            ],
            ..TrackingMetrics::default()
        };
        assert_eq!(m.worst_step(|s| s.settling_time_s), None);
        assert_eq!(
            TrackingMetrics::default().worst_step(|s| s.settling_time_s),
            None
        );
    }

    #[test]
    fn command_total_variation_and_rate() {
        let mut r = TrackingRecorder::default();
        // u = 0, 2, -1, -1 over 3 s: TV = 2 + 3 + 0 = 5 V, 5/3 V/s.
        for (k, u) in [0.0, 2.0, -1.0, -1.0].into_iter().enumerate() {
            r.push(k as f64, 0.0, 0.0, u);
        }
        let m = r.metrics(None);
        assert_eq!(m.command_total_variation_v, 5.0);
        assert!((m.command_total_variation_v_per_s - 5.0 / 3.0).abs() < 1e-12);
        assert_eq!(r.command(), &[0.0, 2.0, -1.0, -1.0]);
        assert!(r.pressure_cap().iter().all(|p| p.is_nan()));
    }

    #[test]
    fn push_row_keeps_the_pressures() {
        let mut r = TrackingRecorder::default();
        let row = CylinderRow {
            reference: 0.1,
            position: 0.09,
            pressure_cap: 5e6,
            pressure_rod: 2e6,
            command: 1.5,
            ..CylinderRow::default()
        };
        r.push_row(0.0, &row);
        assert_eq!(
            (r.pressure_cap(), r.pressure_rod()),
            (&[5e6][..], &[2e6][..])
        );
        assert!((r.metrics(None).max_abs_error_mm - 10.0).abs() < 1e-9);
    }

    #[test]
    fn period_jitter_per_id_and_sender() {
        let mut p = PeriodRecorder::default();
        // Sync (0x010) from the plant at 0, 2000, 4100, 6000 us: intervals 2000, 2100,
        // 1900 -> mean 2000, min 1900, max 2100, jitter 200, std sqrt(20000/3).
        for t_us in [0u64, 2000, 4100, 6000] {
            p.observe_at(FrameSource::Plant, 0x010, t_us * 1000);
        }
        // The same id from the controller is tracked apart; one frame: no interval.
        p.observe_at(FrameSource::Controller, 0x010, 500_000);
        let s = p.stats(can_matrix::protocol::Protocol::bench().dbc());
        assert_eq!(s.len(), 2);
        let plant = &s[0];
        assert_eq!(
            (plant.source, plant.frames, plant.id.as_str()),
            (FrameSource::Plant, 4, "0x010")
        );
        assert!((plant.period_mean_us - 2000.0).abs() < 1e-9);
        assert_eq!(
            (plant.period_min_us, plant.period_max_us, plant.jitter_us),
            (1900.0, 2100.0, 200.0)
        );
        assert!((plant.period_std_us - (20000.0f64 / 3.0).sqrt()).abs() < 1e-9);
        let ctrl = &s[1];
        assert_eq!(
            (ctrl.frames, ctrl.period_mean_us, ctrl.jitter_us),
            (1, 0.0, 0.0)
        );
    }

    #[test]
    fn period_recorder_is_bounded() {
        let mut p = PeriodRecorder::default();
        for id in 0..(MAX_TRACKED_IDS as u32 + 10) {
            p.observe_at(FrameSource::Controller, id, 0);
        }
        p.observe_at(FrameSource::Plant, 0x7FF, 0);
        assert_eq!(
            p.stats(can_matrix::protocol::Protocol::bench().dbc()).len(),
            MAX_TRACKED_IDS + 1
        );
        assert_eq!(p.untracked(), 10);
    }

    #[test]
    fn percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let l = Latency::from_samples(&v);
        assert_eq!((l.p50, l.p99, l.max), (50.0, 99.0, 100.0));
    }
}
