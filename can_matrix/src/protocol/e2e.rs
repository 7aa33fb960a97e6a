//! End-to-end protection: the CRC-8 and the alive counter of every bench frame.
//!
//! CAN's own 15-bit CRC protects a frame on the wire, not the path through gateways,
//! drivers, buffers and the user-space virtual bus, and it cannot see a frame that was
//! lost, repeated or delivered late. Real benches add an application checksum and a
//! sequence counter for exactly that (AUTOSAR E2E), and so does this protocol:
//!
//! * **CRC**: byte 0 of every payload. CRC-8/SAE-J1850 — polynomial 0x1D, initial
//!   value 0xFF, final XOR 0xFF, no reflection (check value of ASCII `123456789`:
//!   0x4B) — over the two bytes of the *data id* (low byte first), then payload bytes
//!   1..N-1, i.e. every byte but the CRC itself, reserved bits included. The data id is
//!   the 11-bit CAN id as 16 bits (for a 29-bit id, `(id ^ (id >> 16)) & 0xFFFF`), so a
//!   payload that turns up under another id fails its check too. This is AUTOSAR E2E
//!   profile 1's layout (CRC in byte 0, counter in the low nibble of byte 1, data-id
//!   mode "both"), but with the catalogued CRC-8/SAE-J1850 parameters rather than
//!   profile 1's zero initial value and XOR, so any CRC tool reproduces it by name.
//! * **Alive counter**: 4 bits (`<Message>_Alive`), +1 modulo 16 on every
//!   transmission of that message. [`AliveTracker`] turns the sequence a receiver sees
//!   into events: in sequence, lost frames (how many), repeated, out of order.

use socketcan::Id;

/// CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF).
pub const CRC8: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);

/// The data id of a CAN id, the 16 bits the CRC starts with.
pub fn data_id(id: Id) -> u16 {
    match id {
        Id::Standard(s) => s.as_raw(),
        Id::Extended(e) => {
            let raw = e.as_raw();
            ((raw ^ (raw >> 16)) & 0xFFFF) as u16
        }
    }
}

/// The CRC of a payload sent under `id`: over the data id (low, high byte) and every
/// payload byte except byte 0, where the CRC goes. An empty payload has CRC of the
/// data id alone.
pub fn crc8(id: Id, payload: &[u8]) -> u8 {
    let [lo, hi] = data_id(id).to_le_bytes();
    let mut digest = CRC8.digest();
    digest.update(&[lo, hi]);
    if payload.len() > 1 {
        digest.update(&payload[1..]);
    }
    digest.finalize()
}

/// Modulus of the 4-bit alive counter.
pub const ALIVE_MODULUS: u8 = 16;

/// What one received alive counter says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AliveEvent {
    /// The first frame seen (or the first after [`AliveTracker::reset`]).
    First,
    /// The next value: nothing lost.
    InSequence,
    /// This many frames were lost between the previous one and this one.
    Lost(u8),
    /// The same counter as the previous frame: a repetition (or a frozen sender).
    Repeated,
    /// A counter behind the previous one: a late or reordered frame. The tracker keeps
    /// its position (the stale frame does not move it back).
    OutOfOrder,
}

impl AliveEvent {
    /// Whether this event is a fault (lost, repeated, out of order).
    pub fn is_error(self) -> bool {
        matches!(
            self,
            AliveEvent::Lost(_) | AliveEvent::Repeated | AliveEvent::OutOfOrder
        )
    }
}

/// Counts of everything an [`AliveTracker`] has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AliveStats {
    /// Frames observed.
    pub received: u64,
    /// Frames inferred lost (sum of the [`AliveEvent::Lost`] counts).
    pub lost: u64,
    /// Repeated frames.
    pub repeated: u64,
    /// Out-of-order frames.
    pub out_of_order: u64,
}

/// Follows the alive counter of one message stream.
///
/// With a 4-bit counter a jump forward by `d` (modulo 16) is ambiguous: `d - 1` lost
/// frames, or a frame `16 - d` behind. The tracker reads a jump of 2..=`max_lost + 1`
/// as loss and anything further as out of order; the default `max_lost` of 7 splits the
/// circle about in half. More than 15 frames lost in a row cannot be seen in the
/// counter at all: that is what the receiver's timeout is for, after which it should
/// [`reset`](Self::reset) the tracker.
#[derive(Debug, Clone)]
pub struct AliveTracker {
    last: Option<u8>,
    max_lost: u8,
    stats: AliveStats,
}

impl Default for AliveTracker {
    fn default() -> Self {
        Self::new()
    }
}

impl AliveTracker {
    /// A tracker that reads jumps of up to 7 lost frames as loss.
    pub fn new() -> Self {
        Self::with_max_lost(7)
    }

    /// A tracker that reads jumps of up to `max_lost` lost frames (1..=14) as loss.
    pub fn with_max_lost(max_lost: u8) -> Self {
        AliveTracker {
            last: None,
            max_lost: max_lost.clamp(1, ALIVE_MODULUS - 2),
            stats: AliveStats::default(),
        }
    }

    /// Feeds the next received counter (only its low 4 bits count).
    pub fn observe(&mut self, counter: u8) -> AliveEvent {
        let counter = counter % ALIVE_MODULUS;
        self.stats.received += 1;
        let Some(last) = self.last else {
            self.last = Some(counter);
            return AliveEvent::First;
        };
        let delta = (counter + ALIVE_MODULUS - last) % ALIVE_MODULUS;
        match delta {
            0 => {
                self.stats.repeated += 1;
                AliveEvent::Repeated
            }
            1 => {
                self.last = Some(counter);
                AliveEvent::InSequence
            }
            d if d <= self.max_lost + 1 => {
                self.last = Some(counter);
                self.stats.lost += u64::from(d - 1);
                AliveEvent::Lost(d - 1)
            }
            _ => {
                self.stats.out_of_order += 1;
                AliveEvent::OutOfOrder
            }
        }
    }

    /// Forgets the last counter (after a timeout); the next frame is
    /// [`AliveEvent::First`]. The statistics are kept.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The last in-order counter seen.
    pub fn last(&self) -> Option<u8> {
        self.last
    }

    /// What has been seen so far.
    pub fn stats(&self) -> AliveStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::StandardId;

    #[test]
    fn crc_is_the_catalogued_sae_j1850() {
        assert_eq!(CRC8.checksum(b"123456789"), 0x4B);
    }

    #[test]
    fn crc_covers_the_data_id() {
        let a = Id::Standard(StandardId::new(0x100).unwrap());
        let b = Id::Standard(StandardId::new(0x101).unwrap());
        let payload = [0u8, 1, 2, 3, 4, 5, 6, 7];
        assert_ne!(crc8(a, &payload), crc8(b, &payload));
        // Byte 0 is not covered.
        let mut other = payload;
        other[0] = 0xAA;
        assert_eq!(crc8(a, &payload), crc8(a, &other));
    }

    #[test]
    fn alive_tracker_events() {
        let mut t = AliveTracker::new();
        assert_eq!(t.observe(14), AliveEvent::First);
        assert_eq!(t.observe(15), AliveEvent::InSequence);
        assert_eq!(t.observe(0), AliveEvent::InSequence); // wraps
        assert_eq!(t.observe(0), AliveEvent::Repeated);
        assert_eq!(t.observe(3), AliveEvent::Lost(2));
        assert_eq!(t.observe(2), AliveEvent::OutOfOrder);
        assert_eq!(t.observe(4), AliveEvent::InSequence);
        assert_eq!(t.observe(12), AliveEvent::Lost(7));
        assert_eq!(t.observe(5), AliveEvent::OutOfOrder); // 9 ahead = 7 behind
        let s = t.stats();
        assert_eq!(
            (s.received, s.lost, s.repeated, s.out_of_order),
            (9, 9, 1, 2)
        );
    }
}
