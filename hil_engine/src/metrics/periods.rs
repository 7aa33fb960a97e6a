//! Bus timing: per CAN id and sender, the intervals between consecutive frames.
//!
//! Welford's running mean and variance and the running extremes: O(1) per frame and no
//! allocation after an id's first frame, with a cap on the ids tracked so that a node
//! spraying random ids cannot grow the report.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use bench_can::{ExtendedId, Id, Received, StandardId};
use can_matrix::dbc::Dbc;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
