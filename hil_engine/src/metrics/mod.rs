//! Tracking and timing metrics, accumulated while the run goes: memory stays bounded
//! however long it runs (a day of 1 kHz ticks is 86 million samples).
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
//! The charts' series are thinned as they come ([`series`]), the latency percentiles
//! summarised in a fixed table ([`latency`]).
//!
//! Bus timing ([`PeriodRecorder`]): per CAN id and sender, the intervals between
//! consecutive frames (mean, std, min, max and the peak-to-peak jitter `max - min`), on
//! the bus's clock (virtual time in lockstep: there the jitter is the wire model's
//! arbitration and queueing; wall time in real time and on SocketCAN).

mod latency;
mod periods;
pub mod series;
mod tracking;

pub use latency::{BUCKETS_US, Histogram, Latency, LatencyRecorder};
pub use periods::{FrameSource, MAX_TRACKED_IDS, PeriodRecorder, PeriodStats};
pub use tracking::{StepMetrics, TrackingMetrics, TrackingRecorder, itae};
