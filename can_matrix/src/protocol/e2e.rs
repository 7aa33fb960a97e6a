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
//!   transmission of that message. [`AliveTracker`] (the generic
//!   [`CounterTracker`](crate::e2e::CounterTracker)) turns the sequence a receiver sees
//!   into events: in sequence, lost frames (how many), repeated, out of order.
//!
//! This is the named profile `hil` of [`crate::e2e`], which a binding can give any
//! message of any matrix.

use socketcan::Id;

/// CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF).
pub static CRC8: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);

/// The data id of a CAN id, the 16 bits the CRC starts with.
pub use crate::e2e::can_id_data_id as data_id;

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

/// The bench's alive counters are [`CounterTracker`]s of modulus 16.
pub use crate::e2e::{
    CounterEvent as AliveEvent, CounterStats as AliveStats, CounterTracker as AliveTracker,
};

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
}
