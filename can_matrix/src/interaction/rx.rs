//! Receiving: a frame checked and decoded through the binding, and each received
//! message monitored as a bench's node monitors it (its counter, CRC and timeout).
//!
//! A bad frame is a counted event, never an error the caller must stop for: an unknown
//! id, a frame of a message the plant itself sends, a wrong length or format, a failed
//! CRC, a value outside the DBC range. What a good frame carries comes back per bound
//! signal, in the signal's physical unit (the caller converts to its port).

use std::time::Duration;

use socketcan::{CanAnyFrame, EmbeddedFrame};

use crate::binding::Binding;
use crate::e2e::{Checked, CounterEvent, CounterTracker};

/// Why a received frame was not taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RxError {
    /// No message of the binding has this id.
    #[error("frame {id}: no message of the binding has this id")]
    UnknownId {
        /// The id as candump writes it.
        id: String,
    },
    /// The id of a message the plant's side sends.
    #[error("frame {id}: {message} is a message the plant sends, not one it receives")]
    Unexpected {
        /// The id.
        id: String,
        /// The message.
        message: String,
    },
    /// A remote or error frame, or CAN FD where the DBC says classical (or back).
    #[error("frame {id} ({message}): {what}")]
    WrongFormat {
        /// The id.
        id: String,
        /// The message.
        message: String,
        /// What is wrong.
        what: String,
    },
    /// The payload is not the DBC's size.
    #[error("frame {id} ({message}): {len} bytes, the DBC says {expected}")]
    WrongLength {
        /// The id.
        id: String,
        /// The message.
        message: String,
        /// Its length.
        len: usize,
        /// The DBC's.
        expected: usize,
    },
    /// The CRC does not match.
    #[error("frame {id} ({message}): CRC mismatch ({profile} profile)")]
    Crc {
        /// The id.
        id: String,
        /// The message.
        message: String,
        /// The end-to-end profile.
        profile: &'static str,
    },
    /// A bound signal's value lies outside its DBC range.
    #[error("frame {id} ({message}): {signal} = {value} is outside its range [{min}, {max}]")]
    OutOfRange {
        /// The id.
        id: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// Its value.
        value: f64,
        /// The range.
        min: f64,
        /// The range.
        max: f64,
    },
}

/// A good received frame: which message, and its bound signals' values.
#[derive(Debug, Clone, PartialEq)]
pub struct RxFrame {
    /// The index in [`Binding::rx`].
    pub message: usize,
    /// Per bound signal, its physical value; 0 where its enable signal is 0; `None`
    /// for a multiplexed signal this payload does not carry.
    pub values: Vec<Option<f64>>,
    /// The raw integers of the bound signals (state ports read their names from them).
    pub raws: Vec<Option<i64>>,
    /// What the end-to-end check found (the CRC passed, or there is none).
    pub checked: Checked,
}

fn id_text(frame: &CanAnyFrame) -> String {
    crate::dbc::format_id(frame.id())
}

/// Checks and decodes one received frame through `binding`.
pub fn decode(binding: &Binding, frame: &CanAnyFrame) -> Result<RxFrame, RxError> {
    let word = bench_can::frame::id_word(frame);
    let Some(m) = binding.rx_by_id(word) else {
        let id = id_text(frame);
        return Err(
            match binding
                .tx
                .iter()
                .find(|t| binding.tx_def(t).id_word() == word)
            {
                Some(t) => RxError::Unexpected {
                    id,
                    message: binding.tx_def(t).name().to_string(),
                },
                None => RxError::UnknownId { id },
            },
        );
    };
    let msg = &binding.rx[m];
    let def = binding.rx_def(msg);
    // The texts only for an error: a good frame (every frame, nearly) formats nothing.
    let (id, name) = (|| id_text(frame), || def.name().to_string());
    let payload = match frame {
        CanAnyFrame::Normal(f) if !def.is_fd() => f.data(),
        CanAnyFrame::Fd(f) if def.is_fd() => f.data(),
        CanAnyFrame::Normal(_) | CanAnyFrame::Fd(_) => {
            return Err(RxError::WrongFormat {
                id: id(),
                what: if def.is_fd() {
                    "a classical frame; the DBC says CAN FD".into()
                } else {
                    "a CAN FD frame; the DBC says classical".into()
                },
                message: name(),
            });
        }
        CanAnyFrame::Remote(_) | CanAnyFrame::Error(_) => {
            return Err(RxError::WrongFormat {
                id: id(),
                what: "not a data frame".into(),
                message: name(),
            });
        }
    };
    if payload.len() != def.size() {
        return Err(RxError::WrongLength {
            id: id(),
            message: name(),
            len: payload.len(),
            expected: def.size(),
        });
    }
    let checked = msg.protection.check(payload);
    if checked.crc_ok == Some(false) {
        return Err(RxError::Crc {
            id: id(),
            message: name(),
            profile: msg.protection.profile(),
        });
    }
    let mut values = Vec::with_capacity(msg.signals.len());
    let mut raws = Vec::with_capacity(msg.signals.len());
    for s in &msg.signals {
        let sig = &def.signals()[s.signal];
        let Ok(v) = def.decode_signal(s.signal, payload) else {
            values.push(None);
            raws.push(None);
            continue;
        };
        if !sig.in_range(v) {
            let (min, max) = (sig.min(), sig.max());
            return Err(RxError::OutOfRange {
                id: id(),
                message: name(),
                signal: s.name.clone(),
                value: v,
                min,
                max,
            });
        }
        let raw = sig
            .extract_bits(payload)
            .map(|b| i64::try_from(sig.bits_to_raw(b)).unwrap_or(i64::MAX));
        let enabled = s
            .enabled_by
            .is_none_or(|e| def.decode_signal(e, payload).is_ok_and(|x| x != 0.0));
        values.push(Some(if enabled { v } else { 0.0 }));
        raws.push(raw);
    }
    Ok(RxFrame {
        message: m,
        values,
        raws,
        checked,
    })
}

/// Counts of one received message.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RxCounts {
    /// Good frames.
    pub frames: u64,
    /// Frames whose counter showed a gap, a repetition or a reordering.
    pub counter_errors: u64,
    /// Frames inferred lost from the counter.
    pub lost: u64,
    /// Times the message went stale.
    pub timeouts: u64,
}

#[derive(Debug, Clone)]
struct Watch {
    tracker: Option<CounterTracker>,
    /// Whether its timeout is watched (a caller that watches it otherwise turns it off).
    timed: bool,
    last: Option<Duration>,
    stale: bool,
    counts: RxCounts,
}

/// The receiving side's monitor: per message its counter, when it last came, whether
/// it is stale.
#[derive(Debug, Clone)]
pub struct RxMonitor {
    watches: Vec<Watch>,
}

/// What the monitor saw happen to a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RxEvent {
    /// Its counter showed this (a gap, a repetition, a reordering).
    Counter(CounterEvent),
    /// It went stale: no frame for its timeout.
    Timeout,
    /// It came back after being stale.
    Recovered,
}

impl RxMonitor {
    /// Nothing received yet.
    pub fn new(binding: &Binding) -> Self {
        RxMonitor {
            watches: binding
                .rx
                .iter()
                .map(|m| Watch {
                    tracker: m
                        .protection
                        .counter_modulus()
                        .map(CounterTracker::with_modulus),
                    timed: true,
                    last: None,
                    stale: false,
                    counts: RxCounts::default(),
                })
                .collect(),
        }
    }

    /// Stops watching message `m`'s timeout (its caller watches it another way, e.g. a
    /// paced controller's answer, tick by tick).
    pub fn without_timeout(mut self, m: usize) -> Self {
        self.watches[m].timed = false;
        self
    }

    /// A good frame of message `m` at `now`; returns what it says about the stream.
    pub fn observe(&mut self, m: usize, checked: &Checked, now: Duration) -> Vec<RxEvent> {
        let w = &mut self.watches[m];
        let mut events = Vec::new();
        w.counts.frames += 1;
        w.last = Some(now);
        if std::mem::take(&mut w.stale) {
            events.push(RxEvent::Recovered);
            if let Some(t) = &mut w.tracker {
                t.reset();
            }
        }
        if let (Some(t), Some(c)) = (&mut w.tracker, checked.counter) {
            let e = t.observe(c);
            if e.is_error() {
                w.counts.counter_errors += 1;
                if let CounterEvent::Lost(n) = e {
                    w.counts.lost += n;
                }
                events.push(RxEvent::Counter(e));
            }
        }
        events
    }

    /// The messages of `binding` that went stale at `now` (each once, until it comes
    /// back). `since` is when reception started: a message never seen times out that
    /// long after it.
    pub fn timeouts(&mut self, binding: &Binding, now: Duration, since: Duration) -> Vec<usize> {
        let mut out = Vec::new();
        for (i, (w, m)) in self.watches.iter_mut().zip(&binding.rx).enumerate() {
            let Some(timeout) = m.timeout.filter(|_| w.timed) else {
                continue;
            };
            let last = w.last.unwrap_or(since);
            if !w.stale && now.saturating_sub(last) > timeout {
                w.stale = true;
                w.counts.timeouts += 1;
                out.push(i);
            }
        }
        out
    }

    /// Whether message `m` is stale now.
    pub fn is_stale(&self, m: usize) -> bool {
        self.watches[m].stale
    }

    /// When message `m` last came.
    pub fn last_seen(&self, m: usize) -> Option<Duration> {
        self.watches[m].last
    }

    /// The counts of message `m`.
    pub fn counts(&self, m: usize) -> RxCounts {
        self.watches[m].counts
    }
}
