//! The wire: how long a frame occupies the bus, who wins arbitration, and bus load.
//!
//! A CAN frame's length on the wire depends on its content: after five equal bits the
//! transmitter inserts a complementary *stuff bit*. This module builds the real bit
//! sequence of each frame (including its CRC), stuffs it, and counts — so the figures
//! are exact for classical CAN, not the worst-case formula. For CAN FD the dynamic
//! stuffing of the header and data is exact, the stuff-count field and the fixed stuff
//! bits of the CRC field follow ISO 11898-1:2015, and the part between the BRS and the
//! CRC delimiter is clocked at the data bit rate when the frame has BRS set.
//!
//! Arbitration follows the bitwise rule of the standard: the first recessive bit lost
//! against a dominant one loses. [`arbitration_key`] turns the arbitration field into an
//! integer whose order is that rule (smaller wins), so standard beats extended with the
//! same base id and data beats remote.
//!
//! [`Wire`] schedules frames one after another on a single shared medium: a frame ready
//! at `t` starts when the bus is free, lasts its wire time, and the bus is busy until
//! its end. Bus load is busy time over elapsed time.

use crate::frame::{self, CanAnyFrame, EFF_FLAG, RTR_FLAG};

/// Bit rates of the modelled bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WireConfig {
    /// Nominal (arbitration) bit rate, bit/s. Default 1 Mbit/s, the bench's.
    pub bitrate: u32,
    /// CAN FD data-phase bit rate, bit/s, used for frames with BRS. Default 2 Mbit/s.
    pub data_bitrate: u32,
}

impl Default for WireConfig {
    fn default() -> Self {
        WireConfig {
            bitrate: 1_000_000,
            data_bitrate: 2_000_000,
        }
    }
}

/// A frame's length on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameBits {
    /// Bits clocked at the nominal rate, including stuff bits and the 3-bit intermission.
    pub nominal: u32,
    /// Bits clocked at the data rate (CAN FD with BRS only).
    pub data: u32,
    /// How many of those are stuff bits (dynamic and fixed).
    pub stuff: u32,
}

impl FrameBits {
    /// Total bits.
    pub fn total(&self) -> u32 {
        self.nominal + self.data
    }
    /// Time on the wire in nanoseconds at the given rates.
    pub fn duration_ns(&self, cfg: &WireConfig) -> u64 {
        let n = u64::from(self.nominal) * 1_000_000_000 / u64::from(cfg.bitrate.max(1));
        let d = u64::from(self.data) * 1_000_000_000 / u64::from(cfg.data_bitrate.max(1));
        n + d
    }
}

/// A frame's bits before stuffing, packed on the stack, most significant bit first: the
/// wire model runs for every frame of every tick, and a heap vector (then a byte per
/// bit) per frame showed up in profiles of lockstep runs. Bits are appended a field at
/// a time (data a whole 64-bit word at a time), the CRC is taken a byte at a time from
/// a table, and the stuff bits are counted in one pass over the words: the lockstep
/// benchmark (harness/benches/lockstep.rs) runs this for every frame.
struct Bits {
    /// One spare word past the longest frame (a CAN FD frame of 64 bytes is under 600
    /// bits), so that a field never writes out of bounds.
    words: [u64; 11],
    len: usize,
}

impl Bits {
    fn new() -> Self {
        Bits {
            words: [0; 11],
            len: 0,
        }
    }
    fn push(&mut self, b: bool) {
        self.push_bits(u64::from(b), 1);
    }
    /// Appends the `n` (1..=64) low bits of `v`, most significant first.
    fn push_bits(&mut self, v: u64, n: u32) {
        debug_assert!((1..=64).contains(&n));
        let v = if n == 64 { v } else { v & ((1u64 << n) - 1) };
        let (w, off) = (self.len / 64, (self.len % 64) as u32);
        // The field's bits go to positions off .. off + n of word w (MSB = 0) and on.
        if off + n <= 64 {
            self.words[w] |= v << (64 - off - n);
        } else {
            let spill = off + n - 64;
            self.words[w] |= v >> spill;
            self.words[w + 1] |= v << (64 - spill);
        }
        self.len += n as usize;
    }
    /// Appends bytes, eight at a time.
    fn push_bytes(&mut self, data: &[u8]) {
        let mut chunks = data.chunks_exact(8);
        for c in &mut chunks {
            self.push_bits(u64::from_be_bytes(c.try_into().expect("8 bytes")), 64);
        }
        for &b in chunks.remainder() {
            self.push_bits(u64::from(b), 8);
        }
    }
    fn get(&self, i: usize) -> bool {
        self.words[i / 64] >> (63 - i % 64) & 1 == 1
    }
    /// Byte `j` of the bit sequence (bits `8j .. 8j + 8`).
    fn byte(&self, j: usize) -> u8 {
        (self.words[j / 8] >> (56 - 8 * (j % 8))) as u8
    }
    fn len(&self) -> usize {
        self.len
    }
}

/// Appends the `n` low bits of `v`, most significant first.
fn push_bits(bits: &mut Bits, v: u64, n: u32) {
    bits.push_bits(v, n);
}

/// Polynomial of the classical CAN CRC-15 (x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1).
const CRC15_POLY: u32 = 0x4599;

/// The CRC-15 of each byte value (MSB first, init 0): the byte-at-a-time table.
const CRC15_TABLE: [u16; 256] = {
    let mut t = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u32) << 7;
        let mut k = 0;
        while k < 8 {
            crc = if crc & 0x4000 != 0 {
                ((crc << 1) ^ CRC15_POLY) & 0x7FFF
            } else {
                (crc << 1) & 0x7FFF
            };
            k += 1;
        }
        t[i] = crc as u16;
        i += 1;
    }
    t
};

/// The classical CAN CRC-15 over all of `bits` (bit-serial definition: MSB first, init
/// 0), whole bytes through [`CRC15_TABLE`], the last few bits one by one.
fn crc15(bits: &Bits) -> u32 {
    let mut crc = 0u32;
    let whole = bits.len() / 8;
    for j in 0..whole {
        let idx = ((crc >> 7) ^ u32::from(bits.byte(j))) & 0xFF;
        crc = ((crc << 8) ^ u32::from(CRC15_TABLE[idx as usize])) & 0x7FFF;
    }
    for i in whole * 8..bits.len() {
        let fb = (crc & 0x4000 != 0) ^ bits.get(i);
        crc = (crc << 1) & 0x7FFF;
        if fb {
            crc ^= CRC15_POLY;
        }
    }
    crc
}

/// The bit-stuffing state between two bits: 0 before the first bit, else
/// `1 + 4 * last + (run - 1)` for the value of the current run and its length 1..=4 (a
/// run never stays at five: the stuff bit ends it).
type StuffState = u8;

/// One bit through the stuffing rule: the next state, and whether a stuff bit follows.
/// This is the definition; [`STUFF_TABLE`] applies it eight bits at a time.
const fn stuff_step(s: StuffState, b: u8) -> (StuffState, bool) {
    if s == 0 {
        return (1 + 4 * b, false);
    }
    let last = (s - 1) / 4;
    let run = (s - 1) % 4 + 1;
    if b != last {
        return (1 + 4 * b, false);
    }
    if run + 1 == 5 {
        // The stuff bit is the complement and starts a new run of length one.
        (1 + 4 * (1 - b), true)
    } else {
        (1 + 4 * b + run, false)
    }
}

/// For each state and input byte (MSB first): the state after the byte in the low four
/// bits, the stuff bits inserted within it (at most two) in the high four.
const STUFF_TABLE: [[u8; 256]; 9] = {
    let mut t = [[0u8; 256]; 9];
    let mut s = 0;
    while s < 9 {
        let mut byte = 0;
        while byte < 256 {
            let (mut state, mut count) = (s as u8, 0u8);
            let mut k = 0;
            while k < 8 {
                let (next, stuffed) = stuff_step(state, ((byte >> (7 - k)) & 1) as u8);
                state = next;
                count += stuffed as u8;
                k += 1;
            }
            t[s][byte] = state | (count << 4);
            byte += 1;
        }
        s += 1;
    }
    t
};

/// Number of stuff bits the transmitter inserts into `bits`: after five equal bits a
/// complementary bit, which itself starts the next run. A byte at a time through
/// [`STUFF_TABLE`] (no per-bit branches to mispredict), the last few bits one by one.
fn count_stuff_bits(bits: &Bits) -> u32 {
    let mut stuff = 0u32;
    let mut state: StuffState = 0;
    let whole = bits.len() / 8;
    for j in 0..whole {
        let e = STUFF_TABLE[state as usize][bits.byte(j) as usize];
        state = e & 0x0F;
        stuff += u32::from(e >> 4);
    }
    for i in whole * 8..bits.len() {
        let (next, stuffed) = stuff_step(state, u8::from(bits.get(i)));
        state = next;
        stuff += u32::from(stuffed);
    }
    stuff
}

/// The DLC code of a payload length (FD lengths above 8 map to 9..15).
fn dlc_code(len: usize) -> u64 {
    match len {
        0..=8 => len as u64,
        9..=12 => 9,
        13..=16 => 10,
        17..=20 => 11,
        21..=24 => 12,
        25..=32 => 13,
        33..=48 => 14,
        _ => 15,
    }
}

/// The arbitration field's leading bits (id and the flag bits that take part).
fn header_bits(bits: &mut Bits, word: u32, fd: bool) {
    let extended = word & EFF_FLAG != 0;
    let remote = !fd && word & RTR_FLAG != 0;
    bits.push(false); // SOF
    if extended {
        let id = word & frame::EFF_MASK;
        push_bits(bits, u64::from(id >> 18), 11);
        bits.push(true); // SRR
        bits.push(true); // IDE
        push_bits(bits, u64::from(id & 0x3FFFF), 18);
        bits.push(remote); // RTR (RRS in FD, dominant)
        if !fd {
            bits.push(false); // r1
        }
    } else {
        push_bits(bits, u64::from(word & frame::SFF_MASK), 11);
        bits.push(remote); // RTR (RRS in FD)
        bits.push(false); // IDE
    }
}

/// The exact length of a frame on the wire.
pub fn frame_bits(frame: &CanAnyFrame) -> FrameBits {
    let word = frame::id_word(frame);
    let data = frame::payload(frame);
    let mut bits = Bits::new();
    match frame {
        CanAnyFrame::Fd(f) => {
            header_bits(&mut bits, word, true);
            bits.push(true); // FDF
            bits.push(false); // res
            let brs = f.is_brs();
            bits.push(brs);
            let nominal_header = bits.len() as u32;
            bits.push(f.is_esi());
            push_bits(&mut bits, dlc_code(data.len()), 4);
            bits.push_bytes(data);
            let dynamic = count_stuff_bits(&bits);
            // Stuff count: fixed stuff bit + 3-bit Gray count + parity; then the CRC with a
            // fixed stuff bit before its first bit and after every fourth.
            let crc_len: u32 = if data.len() <= 16 { 17 } else { 21 };
            let fixed = 1 + crc_len.div_ceil(4);
            let stuff_count_field = 4;
            let payload_phase = bits.len() as u32 - nominal_header
                + dynamic
                + 1
                + stuff_count_field
                + crc_len
                + fixed
                - 1;
            // CRC delimiter, ACK, ACK delimiter, EOF (7), intermission (3).
            let tail = 1 + 1 + 1 + 7 + 3;
            if brs {
                FrameBits {
                    nominal: nominal_header + tail,
                    data: payload_phase,
                    stuff: dynamic + fixed,
                }
            } else {
                FrameBits {
                    nominal: nominal_header + payload_phase + tail,
                    data: 0,
                    stuff: dynamic + fixed,
                }
            }
        }
        _ => {
            header_bits(&mut bits, word, false);
            bits.push(false); // r0
            push_bits(&mut bits, dlc_code(frame::len_field(frame)), 4);
            if !matches!(frame, CanAnyFrame::Remote(_)) {
                bits.push_bytes(data);
            }
            let crc = crc15(&bits);
            push_bits(&mut bits, u64::from(crc), 15);
            let stuff = count_stuff_bits(&bits);
            let tail = 1 + 1 + 1 + 7 + 3;
            FrameBits {
                nominal: bits.len() as u32 + stuff + tail,
                data: 0,
                stuff,
            }
        }
    }
}

/// An integer whose order is CAN's bitwise arbitration: the smaller key wins.
///
/// Layout (MSB first): 11-bit base id, RTR/SRR bit, IDE bit, 18-bit id extension,
/// extended RTR bit. A standard data frame has RTR = 0 where an extended frame has
/// SRR = 1, so it wins against an extended frame with the same base id.
pub fn arbitration_key(frame: &CanAnyFrame) -> u64 {
    let word = frame::id_word(frame);
    let fd = matches!(frame, CanAnyFrame::Fd(_));
    let remote = !fd && word & RTR_FLAG != 0;
    if word & EFF_FLAG != 0 {
        let id = u64::from(word & frame::EFF_MASK);
        ((id >> 18) << 21) | (1 << 20) | (1 << 19) | ((id & 0x3FFFF) << 1) | u64::from(remote)
    } else {
        (u64::from(word & frame::SFF_MASK) << 21) | (u64::from(remote) << 20)
    }
}

/// Accumulated traffic on a [`Wire`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WireStats {
    /// Frames transmitted.
    pub frames: u64,
    /// Bits transmitted, stuff bits included.
    pub bits: u64,
    /// Stuff bits among them.
    pub stuff_bits: u64,
    /// Time the bus was occupied, ns.
    pub busy_ns: u64,
    /// Start of the first frame, ns (bus time).
    pub first_ns: Option<u64>,
    /// End of the last frame, ns.
    pub last_end_ns: u64,
}

impl WireStats {
    /// Bus load in percent over `[first frame, until]`.
    pub fn load_percent(&self, until_ns: u64) -> f64 {
        match self.first_ns {
            Some(first) if until_ns > first => {
                100.0 * self.busy_ns as f64 / (until_ns - first) as f64
            }
            _ => 0.0,
        }
    }
}

/// When a frame was on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    /// Start of frame, ns.
    pub start_ns: u64,
    /// End of frame (after the intermission), ns: the receive timestamp.
    pub end_ns: u64,
}

/// A single shared CAN medium.
#[derive(Debug, Clone)]
pub struct Wire {
    cfg: WireConfig,
    busy_until: u64,
    stats: WireStats,
}

impl Wire {
    /// An idle wire.
    pub fn new(cfg: WireConfig) -> Self {
        Wire {
            cfg,
            busy_until: 0,
            stats: WireStats::default(),
        }
    }
    /// The rates.
    pub fn config(&self) -> &WireConfig {
        &self.cfg
    }
    /// Traffic so far.
    pub fn stats(&self) -> &WireStats {
        &self.stats
    }
    /// Until when the medium is occupied.
    pub fn busy_until(&self) -> u64 {
        self.busy_until
    }
    /// Puts a frame ready at `ready_ns` on the wire, after whatever occupies it.
    pub fn transmit(&mut self, ready_ns: u64, frame: &CanAnyFrame) -> Slot {
        let bits = frame_bits(frame);
        let start = ready_ns.max(self.busy_until);
        let end = start + bits.duration_ns(&self.cfg);
        self.busy_until = end;
        let s = &mut self.stats;
        s.frames += 1;
        s.bits += u64::from(bits.total());
        s.stuff_bits += u64::from(bits.stuff);
        s.busy_ns += end - start;
        s.first_ns.get_or_insert(start);
        s.last_end_ns = end;
        Slot {
            start_ns: start,
            end_ns: end,
        }
    }
}

/// Index of the frame that wins arbitration among `pending` (smallest key; the first
/// among equal keys, as identical frames from two nodes would go out together).
pub fn arbitrate<'a, I>(pending: I) -> Option<usize>
where
    I: IntoIterator<Item = &'a CanAnyFrame>,
{
    pending
        .into_iter()
        .enumerate()
        .min_by_key(|(i, f)| (arbitration_key(f), *i))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::build;

    #[test]
    fn frame_without_stuffing_has_textbook_length() {
        // 0x555 with alternating data has no runs of five: 44 + 8n + 3 (IFS) bits
        // for 11-bit ids (SOF..CRC delimiter 44 + 8n... minus ACK/EOF counted in tail).
        let f = build(0x555, &[0x55; 8], false, 0).unwrap();
        let b = frame_bits(&f);
        // Unstuffed classical 11-bit frame: 1+11+1+1+1+4+64+15 = 98, tail 13 => 111.
        assert_eq!(b.nominal - b.stuff, 111);
    }

    #[test]
    fn all_zero_payload_is_stuffed() {
        let f = build(0x000, &[0; 8], false, 0).unwrap();
        let b = frame_bits(&f);
        // By hand: SOF + 11 id bits + RTR + IDE + r0 are 15 dominant bits: 3 stuff bits.
        // DLC 1000 then 64 zero data bits: the three DLC zeros and 64 data zeros make a
        // run of 67 zeros broken every fifth: 13 more. The CRC may add a few.
        assert!(b.stuff >= 16, "stuff bits {}", b.stuff);
        // Worst case bound of the standard: (34 + 8n - 1) / 4.
        assert!(b.stuff <= (34 + 64 - 1) / 4);
    }

    #[test]
    fn duration_at_1mbit() {
        let f = build(0x555, &[0x55; 8], false, 0).unwrap();
        let b = frame_bits(&f);
        assert_eq!(
            b.duration_ns(&WireConfig::default()),
            u64::from(b.total()) * 1000
        );
    }

    #[test]
    fn fd_brs_shortens_the_frame() {
        let slow = build(0x100, &[0xA5; 64], true, 0).unwrap();
        let fast = build(0x100, &[0xA5; 64], true, 1).unwrap();
        let cfg = WireConfig::default();
        let ts = frame_bits(&slow).duration_ns(&cfg);
        let tf = frame_bits(&fast).duration_ns(&cfg);
        assert!(tf < ts * 6 / 10, "brs {tf} vs {ts}");
        // 64 bytes = 512 data bits, so well over 512 us without BRS at 1 Mbit/s.
        assert!(ts > 512_000);
    }

    /// A reproducible stream of pseudo-random words (SplitMix64).
    fn random_words(seed: u64) -> impl Iterator<Item = u64> {
        let mut x = seed;
        std::iter::repeat_with(move || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        })
    }

    /// The definitions, one bit at a time: what the fast paths must agree with.
    fn serial_crc15(bits: &[bool]) -> u32 {
        let mut crc = 0u32;
        for &b in bits {
            let fb = (crc & 0x4000 != 0) ^ b;
            crc = (crc << 1) & 0x7FFF;
            if fb {
                crc ^= CRC15_POLY;
            }
        }
        crc
    }

    fn serial_stuff(bits: &[bool]) -> u32 {
        let (mut stuff, mut last, mut run) = (0, None, 0);
        for &b in bits {
            if Some(b) == last {
                run += 1;
            } else {
                last = Some(b);
                run = 1;
            }
            if run == 5 {
                stuff += 1;
                last = Some(!b);
                run = 1;
            }
        }
        stuff
    }

    #[test]
    fn packed_fields_table_crc_and_stuff_count_agree_with_the_bit_serial_definitions() {
        let mut rng = random_words(7);
        for case in 0..2000 {
            let mut bits = Bits::new();
            let mut reference = Vec::new();
            // Fields of random widths, some long runs (all-zero / all-one words) among them.
            while reference.len() < 560 {
                let r = rng.next().unwrap();
                let n = (r % 64 + 1) as u32;
                let v = match case % 3 {
                    0 => rng.next().unwrap(),
                    1 => 0,
                    _ => rng.next().unwrap() | rng.next().unwrap(),
                };
                if reference.len() + n as usize > 600 {
                    break;
                }
                bits.push_bits(v, n);
                for i in (0..n).rev() {
                    reference.push((v >> i) & 1 == 1);
                }
            }
            assert_eq!(bits.len(), reference.len());
            for (i, &b) in reference.iter().enumerate() {
                assert_eq!(bits.get(i), b, "case {case} bit {i}");
            }
            assert_eq!(crc15(&bits), serial_crc15(&reference), "case {case}");
            assert_eq!(
                count_stuff_bits(&bits),
                serial_stuff(&reference),
                "case {case}"
            );
        }
    }

    #[test]
    fn arbitration_follows_the_bitwise_rule() {
        let std_data = build(0x100, &[], false, 0).unwrap();
        let std_rtr = build(0x100 | RTR_FLAG, &[], false, 0).unwrap();
        let ext = build((0x100 << 18) | EFF_FLAG, &[], false, 0).unwrap();
        let lower = build(0x0FF, &[], false, 0).unwrap();
        assert!(arbitration_key(&std_data) < arbitration_key(&std_rtr));
        assert!(arbitration_key(&std_rtr) < arbitration_key(&ext));
        assert!(arbitration_key(&lower) < arbitration_key(&std_data));
        assert_eq!(arbitrate([&ext, &std_rtr, &std_data, &lower]), Some(3));
    }

    #[test]
    fn wire_serialises_and_counts_load() {
        let mut w = Wire::new(WireConfig::default());
        let f = build(0x555, &[0x55; 8], false, 0).unwrap();
        let a = w.transmit(0, &f);
        let b = w.transmit(0, &f);
        assert_eq!(b.start_ns, a.end_ns, "second frame waits for the first");
        let c = w.transmit(10_000_000, &f);
        assert_eq!(c.start_ns, 10_000_000);
        let load = w.stats().load_percent(c.end_ns);
        let per_frame = f64::from(frame_bits(&f).total()) * 1e3;
        let expected = 100.0 * 3.0 * per_frame / c.end_ns as f64;
        assert!((load - expected).abs() < 1e-9, "{load} vs {expected}");
    }
}
