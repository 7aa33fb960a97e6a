//! A cylinder's time series for the report's charts, in bounded memory.
//!
//! Charts need the picture, not every sample: [`Envelope`] keeps, per bucket of
//! consecutive samples and per channel, the lowest and the highest value with their
//! times, so peaks, spikes and chattering survive any amount of thinning. While a run
//! has fewer samples than [`CAPACITY`] buckets, each bucket holds one sample and the
//! series is exact; when the buckets are full, neighbours merge pairwise and a bucket
//! covers twice the samples. Memory is then fixed (under 3 MB per cylinder) however
//! long the run.

/// Buckets kept; the samples a chart shows exactly.
pub const CAPACITY: usize = 8192;

/// What a cylinder's series records per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// The reference position, m.
    Reference,
    /// The true rod position, m.
    Position,
    /// The tracking error `reference - position`, m (thinned on its own: its peaks are
    /// not those of the two positions).
    Error,
    /// The applied valve command, V.
    Command,
    /// The cap-side pressure, Pa (NaN where not recorded).
    PressureCap,
    /// The rod-side pressure, Pa (NaN where not recorded).
    PressureRod,
}

const CHANNELS: usize = 6;

impl Channel {
    /// Every channel, in storage order.
    pub const ALL: [Channel; CHANNELS] = [
        Channel::Reference,
        Channel::Position,
        Channel::Error,
        Channel::Command,
        Channel::PressureCap,
        Channel::PressureRod,
    ];

    fn index(self) -> usize {
        self as usize
    }
}

/// The extremes of one channel over a bucket: `(t, y)` of the lowest and the highest
/// finite value (`None`: none finite), and whether a value was not finite (the chart's
/// line breaks there).
#[derive(Debug, Clone, Copy, Default)]
struct Extremes {
    lo: Option<(f64, f64)>,
    hi: Option<(f64, f64)>,
    broken: bool,
}

impl Extremes {
    fn of(t: f64, y: f64) -> Extremes {
        if y.is_finite() {
            Extremes {
                lo: Some((t, y)),
                hi: Some((t, y)),
                broken: false,
            }
        } else {
            Extremes {
                lo: None,
                hi: None,
                broken: true,
            }
        }
    }

    /// Adds a later sample.
    fn add(&mut self, t: f64, y: f64) {
        *self = self.merge(Extremes::of(t, y));
    }

    /// `self` then `later`: on a tie the earlier low and the later high are kept.
    fn merge(self, later: Extremes) -> Extremes {
        let pick = |a: Option<(f64, f64)>,
                    b: Option<(f64, f64)>,
                    later_wins: fn(f64, f64) -> bool| {
            match (a, b) {
                (Some(a), Some(b)) => Some(if later_wins(a.1, b.1) { b } else { a }),
                (a, b) => a.or(b),
            }
        };
        Extremes {
            lo: pick(self.lo, later.lo, |a, b| b < a),
            hi: pick(self.hi, later.hi, |a, b| b >= a),
            broken: self.broken || later.broken,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    samples: u64,
    /// The time of the bucket's first sample (where an exact series puts a sample that
    /// is not finite).
    t: f64,
    channels: [Extremes; CHANNELS],
}

impl Bucket {
    fn of(t: f64, values: [f64; CHANNELS]) -> Bucket {
        Bucket {
            samples: 1,
            t,
            channels: values.map(|y| Extremes::of(t, y)),
        }
    }

    fn merge(self, later: Bucket) -> Bucket {
        let mut channels = self.channels;
        for (c, l) in channels.iter_mut().zip(later.channels) {
            *c = c.merge(l);
        }
        Bucket {
            samples: self.samples + later.samples,
            channels,
            ..self
        }
    }
}

/// The series of one cylinder, thinned to at most [`CAPACITY`] buckets (see the module's
/// docs).
#[derive(Debug, Clone)]
pub struct Envelope {
    buckets: Vec<Bucket>,
    /// Samples per full bucket: 1, 2, 4, ...
    width: u64,
    samples: u64,
}

impl Default for Envelope {
    fn default() -> Envelope {
        Envelope {
            // All of it now: a real-time tick loop never allocates.
            buckets: Vec::with_capacity(CAPACITY),
            width: 1,
            samples: 0,
        }
    }
}

impl Envelope {
    /// Adds one sample: its time and a value per [`Channel::ALL`].
    pub fn push(&mut self, t: f64, values: [f64; CHANNELS]) {
        self.samples += 1;
        if let Some(last) = self.buckets.last_mut()
            && last.samples < self.width
        {
            last.samples += 1;
            for (c, y) in last.channels.iter_mut().zip(values) {
                c.add(t, y);
            }
            return;
        }
        if self.buckets.len() == CAPACITY {
            self.halve();
        }
        self.buckets.push(Bucket::of(t, values));
    }

    /// Merges neighbouring buckets pairwise: half as many, each twice as wide.
    fn halve(&mut self) {
        let n = self.buckets.len();
        for i in 0..n.div_ceil(2) {
            self.buckets[i] = match self.buckets.get(2 * i + 1) {
                Some(&later) => self.buckets[2 * i].merge(later),
                None => self.buckets[2 * i],
            };
        }
        self.buckets.truncate(n.div_ceil(2));
        self.width *= 2;
    }

    /// Samples pushed.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Whether every sample is kept as it came (no bucket holds more than one).
    pub fn is_exact(&self) -> bool {
        self.width == 1
    }

    /// The points of `channel` in time order: every sample while [`Self::is_exact`] (one
    /// that is not finite as `(t, NaN)`); afterwards each bucket's lowest and highest
    /// value (in time order), followed by `(NaN, NaN)` where the bucket held a value that
    /// was not finite.
    pub fn curve(&self, channel: Channel) -> Vec<(f64, f64)> {
        let i = channel.index();
        let mut out = Vec::with_capacity(2 * self.buckets.len());
        for b in &self.buckets {
            let e = b.channels[i];
            if b.samples == 1 {
                out.push(e.lo.unwrap_or((b.t, f64::NAN)));
                continue;
            }
            match (e.lo, e.hi) {
                (Some(lo), Some(hi)) if lo == hi => out.push(lo),
                (Some(lo), Some(hi)) if lo.0 <= hi.0 => out.extend([lo, hi]),
                (Some(lo), Some(hi)) => out.extend([hi, lo]),
                _ => {}
            }
            if e.broken {
                out.push((f64::NAN, f64::NAN));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn push(e: &mut Envelope, t: f64, y: f64) {
        e.push(t, [y, y, y, y, y, y]);
    }

    #[test]
    fn exact_while_under_capacity() {
        let mut e = Envelope::default();
        for k in 0..CAPACITY {
            push(&mut e, k as f64, (k % 7) as f64);
        }
        assert!(e.is_exact());
        let c = e.curve(Channel::Command);
        assert_eq!(c.len(), CAPACITY);
        assert_eq!(c[10], (10.0, 3.0));
    }

    #[test]
    fn thinning_keeps_every_peak_and_bounds_the_buckets() {
        let mut e = Envelope::default();
        let n = 10 * CAPACITY + 3;
        for k in 0..n {
            // One spike up and one down, a single sample each, in the middle.
            let y = match k {
                50_001 => 100.0,
                60_007 => -100.0,
                _ => (k as f64 * 0.01).sin(),
            };
            push(&mut e, k as f64 * 1e-3, y);
        }
        assert!(!e.is_exact());
        assert_eq!(e.samples(), n as u64);
        assert!(e.buckets.len() <= CAPACITY);
        let c = e.curve(Channel::Position);
        assert!(c.len() <= 2 * CAPACITY);
        assert!(c.contains(&(50.001, 100.0)), "the spike up survives");
        assert!(c.contains(&(60.007, -100.0)), "the spike down survives");
        assert!(c.windows(2).all(|w| w[0].0 <= w[1].0), "time order");
        let covered: u64 = e.buckets.iter().map(|b| b.samples).sum();
        assert_eq!(covered, n as u64);
    }

    #[test]
    fn a_value_that_is_not_finite_breaks_the_line() {
        let mut e = Envelope::default();
        for k in 0..3 * CAPACITY {
            let p = if k == 100 { f64::NAN } else { 1.0 };
            e.push(k as f64, [0.0, 0.0, 0.0, 0.0, p, 2.0]);
        }
        let cap = e.curve(Channel::PressureCap);
        assert_eq!(cap.iter().filter(|p| p.0.is_nan()).count(), 1);
        assert!(e.curve(Channel::PressureRod).iter().all(|p| p.1 == 2.0));
    }
}
