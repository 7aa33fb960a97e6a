//! Following a message's rolling counter: what each received value says about the
//! stream (in sequence, frames lost, repeated, out of order).

/// What one received counter value says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CounterEvent {
    /// The first frame seen (or the first after [`CounterTracker::reset`]).
    First,
    /// The next value: nothing lost.
    InSequence,
    /// This many frames were lost between the previous one and this one.
    Lost(u64),
    /// The same counter as the previous frame: a repetition (or a frozen sender).
    Repeated,
    /// A counter behind the previous one: a late or reordered frame. The tracker keeps
    /// its position (the stale frame does not move it back).
    OutOfOrder,
}

impl CounterEvent {
    /// Whether this event is a fault (lost, repeated, out of order).
    pub fn is_error(self) -> bool {
        matches!(
            self,
            CounterEvent::Lost(_) | CounterEvent::Repeated | CounterEvent::OutOfOrder
        )
    }
}

/// Counts of everything a [`CounterTracker`] has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CounterStats {
    /// Frames observed.
    pub received: u64,
    /// Frames inferred lost (sum of the [`CounterEvent::Lost`] counts).
    pub lost: u64,
    /// Repeated frames.
    pub repeated: u64,
    /// Out-of-order frames.
    pub out_of_order: u64,
}

/// Follows the counter of one message stream, counting modulo `modulus` (16 for a
/// 4-bit counter; 15 for AUTOSAR profile 1, whose counter skips 15).
///
/// A jump forward by `d` (modulo the modulus) is ambiguous: `d - 1` lost frames, or a
/// frame `modulus - d` behind. The tracker reads a jump of 2..=`max_lost + 1` as loss
/// and anything further as out of order; the default `max_lost` (7 for modulus 16)
/// splits the circle about in half. More frames lost in a row than the modulus cannot
/// be seen in the counter at all: that is what the receiver's timeout is for, after
/// which it should [`reset`](Self::reset) the tracker.
#[derive(Debug, Clone)]
pub struct CounterTracker {
    last: Option<u64>,
    modulus: u64,
    max_lost: u64,
    stats: CounterStats,
}

impl Default for CounterTracker {
    fn default() -> Self {
        Self::new()
    }
}

impl CounterTracker {
    /// A tracker of a 4-bit counter that reads jumps of up to 7 lost frames as loss.
    pub fn new() -> Self {
        Self::with_modulus(16)
    }

    /// A tracker of a 4-bit counter that reads jumps of up to `max_lost` lost frames
    /// (1..=14) as loss.
    pub fn with_max_lost(max_lost: u8) -> Self {
        Self::with_modulus_and_max_lost(16, u64::from(max_lost))
    }

    /// A tracker of a counter counting modulo `modulus` (at least 3), reading jumps of
    /// up to about half the circle as loss.
    pub fn with_modulus(modulus: u64) -> Self {
        let m = modulus.max(3);
        Self::with_modulus_and_max_lost(m, (m / 2).saturating_sub(1))
    }

    /// A tracker modulo `modulus` that reads jumps of up to `max_lost` lost frames as
    /// loss (clamped to 1..=modulus - 2).
    pub fn with_modulus_and_max_lost(modulus: u64, max_lost: u64) -> Self {
        let modulus = modulus.max(3);
        CounterTracker {
            last: None,
            modulus,
            max_lost: max_lost.clamp(1, modulus - 2),
            stats: CounterStats::default(),
        }
    }

    /// The modulus the counter counts in.
    pub fn modulus(&self) -> u64 {
        self.modulus
    }

    /// Feeds the next received counter value (taken modulo the modulus).
    pub fn observe(&mut self, counter: impl Into<u64>) -> CounterEvent {
        let counter = counter.into() % self.modulus;
        self.stats.received += 1;
        let Some(last) = self.last else {
            self.last = Some(counter);
            return CounterEvent::First;
        };
        let delta = (counter + self.modulus - last) % self.modulus;
        match delta {
            0 => {
                self.stats.repeated += 1;
                CounterEvent::Repeated
            }
            1 => {
                self.last = Some(counter);
                CounterEvent::InSequence
            }
            d if d <= self.max_lost + 1 => {
                self.last = Some(counter);
                self.stats.lost += d - 1;
                CounterEvent::Lost(d - 1)
            }
            _ => {
                self.stats.out_of_order += 1;
                CounterEvent::OutOfOrder
            }
        }
    }

    /// Forgets the last counter (after a timeout); the next frame is
    /// [`CounterEvent::First`]. The statistics are kept.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The last in-order counter seen.
    pub fn last(&self) -> Option<u64> {
        self.last
    }

    /// What has been seen so far.
    pub fn stats(&self) -> CounterStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_four_bit_counter() {
        let mut t = CounterTracker::new();
        assert_eq!(t.observe(14u8), CounterEvent::First);
        assert_eq!(t.observe(15u8), CounterEvent::InSequence);
        assert_eq!(t.observe(0u8), CounterEvent::InSequence); // wraps
        assert_eq!(t.observe(0u8), CounterEvent::Repeated);
        assert_eq!(t.observe(3u8), CounterEvent::Lost(2));
        assert_eq!(t.observe(2u8), CounterEvent::OutOfOrder);
        assert_eq!(t.observe(4u8), CounterEvent::InSequence);
        assert_eq!(t.observe(12u8), CounterEvent::Lost(7));
        assert_eq!(t.observe(5u8), CounterEvent::OutOfOrder); // 9 ahead = 7 behind
        let s = t.stats();
        assert_eq!(
            (s.received, s.lost, s.repeated, s.out_of_order),
            (9, 9, 1, 2)
        );
    }

    #[test]
    fn other_moduli() {
        // AUTOSAR profile 1: 0..=14, 14 -> 0 in sequence.
        let mut p1 = CounterTracker::with_modulus(15);
        assert_eq!(p1.observe(14u8), CounterEvent::First);
        assert_eq!(p1.observe(0u8), CounterEvent::InSequence);
        // An 8-bit counter: 255 -> 0 in sequence, a jump of 100 is loss.
        let mut c8 = CounterTracker::with_modulus(256);
        assert_eq!(c8.observe(255u8), CounterEvent::First);
        assert_eq!(c8.observe(0u8), CounterEvent::InSequence);
        assert_eq!(c8.observe(100u8), CounterEvent::Lost(99));
        assert_eq!(c8.observe(50u8), CounterEvent::OutOfOrder);
    }
}
