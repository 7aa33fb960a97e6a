//! One signal: where its bits are, how raw integers map to physical values, and the
//! clamping rule.
//!
//! Bit numbering is the DBC's: payload bit `b` is bit `b % 8` (0 = least significant) of
//! byte `b / 8`. An Intel (little-endian, `@1`) signal's start bit is its least
//! significant bit and the value's bits climb from there. A Motorola (big-endian, `@0`)
//! signal's start bit is its *most* significant bit; walking towards the least
//! significant bit goes down within a byte and then to bit 7 of the next byte (the
//! "sawtooth" of the DBC format). Both walks are in [`SignalDef::bit_positions`], which
//! the codec and the overlap check share, so there is one definition of the layout.

use super::error::DbcError;

/// Byte order of a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ByteOrder {
    /// Little endian (`@1` in the DBC): start bit is the least significant bit.
    Intel,
    /// Big endian (`@0` in the DBC): start bit is the most significant bit.
    Motorola,
}

/// How the raw bits are read as a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ValueKind {
    /// An integer, unsigned (`+`) or two's-complement signed (`-`).
    Integer {
        /// Two's-complement signed.
        signed: bool,
    },
    /// IEEE 754 single precision (`SIG_VALTYPE_ ... : 1`), 32 bits.
    Float32,
    /// IEEE 754 double precision (`SIG_VALTYPE_ ... : 2`), 64 bits.
    Float64,
}

/// Multiplexing role of a signal (simple multiplexing: one multiplexor per message; a
/// multiplexed signal is in the payload when the multiplexor has its value).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Multiplexing {
    /// Always present.
    Plain,
    /// The multiplexor switch (`M`).
    Multiplexor,
    /// Present when the switch has this value (`mN`).
    Multiplexed(u64),
}

/// Which limit a clamped value was pulled to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Limit {
    /// The minimum (of the DBC range, or of the raw integer range if narrower).
    Min,
    /// The maximum.
    Max,
}

/// A value that was out of range and was clamped instead of wrapped.
#[derive(Debug, Clone, PartialEq)]
pub struct Clamped {
    /// Signal name.
    pub signal: String,
    /// The physical value asked for.
    pub requested: f64,
    /// The physical value actually encoded (the limit, on the raw grid).
    pub applied: f64,
    /// Which limit.
    pub limit: Limit,
}

/// A signal as the DBC defines it, with its derived limits.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    pub(crate) name: String,
    pub(crate) start_bit: u32,
    pub(crate) size: u32,
    pub(crate) byte_order: ByteOrder,
    pub(crate) kind: ValueKind,
    pub(crate) factor: f64,
    pub(crate) offset: f64,
    pub(crate) min: f64,
    pub(crate) max: f64,
    pub(crate) unit: String,
    pub(crate) comment: Option<String>,
    pub(crate) value_table: Vec<(i64, String)>,
    pub(crate) multiplexing: Multiplexing,
    pub(crate) receivers: Vec<String>,
    pub(crate) line: Option<usize>,
    /// Raw limits after intersecting the DBC range with the bit range (integers only).
    pub(crate) raw_lo: i128,
    pub(crate) raw_hi: i128,
}

impl SignalDef {
    /// Signal name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Start bit as written in the DBC (LSB for Intel, MSB for Motorola).
    pub fn start_bit(&self) -> u32 {
        self.start_bit
    }
    /// Size in bits.
    pub fn size(&self) -> u32 {
        self.size
    }
    /// Byte order.
    pub fn byte_order(&self) -> ByteOrder {
        self.byte_order
    }
    /// Integer (signed or not) or IEEE float.
    pub fn value_kind(&self) -> ValueKind {
        self.kind
    }
    /// Two's-complement signed integer.
    pub fn is_signed(&self) -> bool {
        matches!(self.kind, ValueKind::Integer { signed: true })
    }
    /// Physical = raw * factor + offset.
    pub fn factor(&self) -> f64 {
        self.factor
    }
    /// Physical = raw * factor + offset.
    pub fn offset(&self) -> f64 {
        self.offset
    }
    /// The DBC minimum. When the DBC gives `[0|0]` (no range) this is the raw range's.
    pub fn min(&self) -> f64 {
        self.min
    }
    /// The DBC maximum. When the DBC gives `[0|0]` (no range) this is the raw range's.
    pub fn max(&self) -> f64 {
        self.max
    }
    /// Unit string, as in the DBC.
    pub fn unit(&self) -> &str {
        &self.unit
    }
    /// The `CM_ SG_` comment.
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }
    /// The `VAL_` table: raw value and its name, in the order of the DBC.
    pub fn value_table(&self) -> &[(i64, String)] {
        &self.value_table
    }
    /// Multiplexing role.
    pub fn multiplexing(&self) -> Multiplexing {
        self.multiplexing
    }
    /// Receiving nodes.
    pub fn receivers(&self) -> &[String] {
        &self.receivers
    }
    /// Line of the `SG_` statement in the source, when known.
    pub fn line(&self) -> Option<usize> {
        self.line
    }
    /// One raw step in physical units (`|factor|`).
    pub fn resolution(&self) -> f64 {
        self.factor.abs()
    }

    /// Payload bit positions of the value's bits, least significant first.
    pub fn bit_positions(&self) -> Vec<u32> {
        bit_positions(self.start_bit, self.size, self.byte_order)
    }

    /// The lowest and highest raw integers the signal may carry: the bit range
    /// intersected with the DBC range. Meaningless for float signals.
    pub fn raw_limits(&self) -> (i128, i128) {
        (self.raw_lo, self.raw_hi)
    }

    /// The physical range the encoder clamps to: the DBC range intersected with what
    /// the bits can carry, on the raw grid (`min() <= lo`, `hi <= max()`).
    pub fn physical_limits(&self) -> (f64, f64) {
        match self.kind {
            ValueKind::Integer { .. } => {
                let a = self.raw_to_physical(self.raw_lo);
                let b = self.raw_to_physical(self.raw_hi);
                if a <= b { (a, b) } else { (b, a) }
            }
            _ => (self.min, self.max),
        }
    }

    /// Physical value of a raw integer.
    pub fn raw_to_physical(&self, raw: i128) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// Whether a decoded physical value lies in the DBC range (with half a raw step of
    /// tolerance for the binary rounding of the factor).
    pub fn in_range(&self, value: f64) -> bool {
        let tol = self.resolution() * 0.5;
        value >= self.min - tol && value <= self.max + tol
    }

    /// Reads the signal's bits from a payload, least significant bit first, as an
    /// unsigned bit pattern. `None` if the payload is too short for the signal.
    pub fn extract_bits(&self, payload: &[u8]) -> Option<u64> {
        match self.byte_order {
            ByteOrder::Intel => {
                // Contiguous: the covering bytes as one little-endian integer.
                let (first, window) = self.intel_window(payload.len())?;
                let mut acc = 0u128;
                for (k, &b) in payload[first..first + window].iter().enumerate() {
                    acc |= u128::from(b) << (8 * k);
                }
                Some(((acc >> (self.start_bit % 8)) & mask(self.size)) as u64)
            }
            ByteOrder::Motorola => {
                let mut bits = 0u64;
                let mut ok = true;
                motorola_walk(self.start_bit, self.size, |i, pos| {
                    match payload.get((pos / 8) as usize) {
                        Some(byte) if byte >> (pos % 8) & 1 == 1 => bits |= 1u64 << i,
                        Some(_) => {}
                        None => ok = false,
                    }
                });
                ok.then_some(bits)
            }
        }
    }

    /// Writes a bit pattern (least significant bit first) into the signal's bits.
    /// `None` if the payload is too short for the signal.
    pub fn insert_bits(&self, payload: &mut [u8], bits: u64) -> Option<()> {
        match self.byte_order {
            ByteOrder::Intel => {
                let (first, window) = self.intel_window(payload.len())?;
                let shift = self.start_bit % 8;
                let m = mask(self.size) << shift;
                let v = (u128::from(bits) << shift) & m;
                for (k, byte) in payload[first..first + window].iter_mut().enumerate() {
                    let bm = (m >> (8 * k)) as u8;
                    *byte = (*byte & !bm) | ((v >> (8 * k)) as u8 & bm);
                }
                Some(())
            }
            ByteOrder::Motorola => {
                if motorola_last(self.start_bit, self.size) / 8 >= payload.len() as u32
                    || self.start_bit / 8 >= payload.len() as u32
                {
                    return None;
                }
                motorola_walk(self.start_bit, self.size, |i, pos| {
                    let byte = &mut payload[(pos / 8) as usize];
                    let m = 1u8 << (pos % 8);
                    if bits >> i & 1 == 1 {
                        *byte |= m;
                    } else {
                        *byte &= !m;
                    }
                });
                Some(())
            }
        }
    }

    /// First byte and number of bytes an Intel signal covers, if inside `len`.
    fn intel_window(&self, len: usize) -> Option<(usize, usize)> {
        let first = (self.start_bit / 8) as usize;
        let end_bit = u64::from(self.start_bit) + u64::from(self.size);
        let last = usize::try_from(end_bit.div_ceil(8)).ok()?;
        (self.size >= 1 && last <= len).then_some((first, last - first))
    }

    /// Physical value of a bit pattern read by [`extract_bits`](Self::extract_bits).
    pub fn bits_to_physical(&self, bits: u64) -> f64 {
        match self.kind {
            ValueKind::Integer { .. } => self.raw_to_physical(self.bits_to_raw(bits)),
            ValueKind::Float32 => {
                f64::from(f32::from_bits(bits as u32)) * self.factor + self.offset
            }
            ValueKind::Float64 => f64::from_bits(bits) * self.factor + self.offset,
        }
    }

    /// The raw integer of a bit pattern (sign-extended when signed).
    pub fn bits_to_raw(&self, bits: u64) -> i128 {
        let size = self.size.clamp(1, 64);
        let masked = if size == 64 {
            bits
        } else {
            bits & ((1u64 << size) - 1)
        };
        if self.is_signed() && masked >> (size - 1) & 1 == 1 {
            i128::from(masked) - (1i128 << size)
        } else {
            i128::from(masked)
        }
    }

    /// The bit pattern of a raw integer (two's complement for signed signals).
    pub fn raw_to_bits(&self, raw: i128) -> u64 {
        raw_to_bits(raw, self.size)
    }

    /// The bit pattern of a physical value, clamping (never wrapping) values outside
    /// the DBC range or the raw range. Returns the pattern and, if clamped, the report.
    pub fn physical_to_bits(
        &self,
        message: &str,
        value: f64,
    ) -> Result<(u64, Option<Clamped>), DbcError> {
        if value.is_nan() {
            return Err(DbcError::NotANumber {
                message: message.to_string(),
                signal: self.name.clone(),
            });
        }
        match self.kind {
            ValueKind::Integer { .. } => Ok(self.integer_bits(value)),
            ValueKind::Float32 | ValueKind::Float64 => Ok(self.float_bits(value)),
        }
    }

    fn integer_bits(&self, value: f64) -> (u64, Option<Clamped>) {
        let lo = self.raw_to_physical(self.raw_lo);
        let hi = self.raw_to_physical(self.raw_hi);
        let (plo, phi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        // Out of range: the limit's own raw value, so that the applied value is
        // exactly the limit on the grid.
        let (raw, limit) = if value < plo {
            (
                if lo <= hi { self.raw_lo } else { self.raw_hi },
                Some(Limit::Min),
            )
        } else if value > phi {
            (
                if lo <= hi { self.raw_hi } else { self.raw_lo },
                Some(Limit::Max),
            )
        } else {
            let r = ((value - self.offset) / self.factor).round();
            // f64 -> i128 saturates; the clamp keeps rounding at the edges inside.
            ((r as i128).clamp(self.raw_lo, self.raw_hi), None)
        };
        let bits = raw_to_bits(raw, self.size);
        let clamped = limit.map(|limit| Clamped {
            signal: self.name.clone(),
            requested: value,
            applied: self.raw_to_physical(raw),
            limit,
        });
        (bits, clamped)
    }

    fn float_bits(&self, value: f64) -> (u64, Option<Clamped>) {
        let (applied, limit) = if value < self.min {
            (self.min, Some(Limit::Min))
        } else if value > self.max {
            (self.max, Some(Limit::Max))
        } else {
            (value, None)
        };
        let raw = (applied - self.offset) / self.factor;
        let bits = match self.kind {
            ValueKind::Float32 => u64::from((raw as f32).to_bits()),
            _ => raw.to_bits(),
        };
        let clamped = limit.map(|limit| Clamped {
            signal: self.name.clone(),
            requested: value,
            applied,
            limit,
        });
        (bits, clamped)
    }
}

/// `size` low bits set (1..=64).
fn mask(size: u32) -> u128 {
    (1u128 << size.clamp(1, 64)) - 1
}

/// Calls `f(value_bit, payload_bit)` for a Motorola signal, from its MSB (the start
/// bit) down to its LSB, in the DBC's sawtooth order.
fn motorola_walk(start_bit: u32, size: u32, mut f: impl FnMut(u32, u32)) {
    let mut pos = start_bit;
    for k in 0..size {
        f(size - 1 - k, pos);
        if k + 1 < size {
            pos = if pos.is_multiple_of(8) {
                pos + 15
            } else {
                pos - 1
            };
        }
    }
}

/// Payload bit of a Motorola signal's LSB (the highest byte it touches).
fn motorola_last(start_bit: u32, size: u32) -> u32 {
    let mut last = start_bit;
    motorola_walk(start_bit, size, |_, pos| last = last.max(pos));
    last
}

/// Two's-complement bit pattern of `raw` in `size` bits.
fn raw_to_bits(raw: i128, size: u32) -> u64 {
    let size = size.clamp(1, 64);
    let mask: u128 = if size == 64 {
        u128::from(u64::MAX)
    } else {
        (1u128 << size) - 1
    };
    ((raw as u128) & mask) as u64
}

/// The bit range of an integer signal: `[0, 2^n - 1]` or `[-2^(n-1), 2^(n-1) - 1]`.
pub(crate) fn bit_range(size: u32, signed: bool) -> (i128, i128) {
    let size = size.clamp(1, 64);
    if signed {
        (-(1i128 << (size - 1)), (1i128 << (size - 1)) - 1)
    } else {
        (0, (1i128 << size) - 1)
    }
}

/// Payload bit positions of a signal's bits, least significant first.
pub(crate) fn bit_positions(start_bit: u32, size: u32, order: ByteOrder) -> Vec<u32> {
    match order {
        ByteOrder::Intel => (0..size).map(|i| start_bit + i).collect(),
        ByteOrder::Motorola => {
            // Walk from the MSB (the start bit) towards the LSB, then reverse.
            let mut out = Vec::with_capacity(size as usize);
            let mut pos = start_bit;
            for i in 0..size {
                out.push(pos);
                if i + 1 < size {
                    pos = if pos.is_multiple_of(8) {
                        pos + 15
                    } else {
                        pos - 1
                    };
                }
            }
            out.reverse();
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motorola_walk_crosses_bytes_as_the_dbc_sawtooth() {
        // 12-bit big-endian signal with MSB at bit 7: byte 0 bits 7..0 then byte 1
        // bits 7..4.
        let p = bit_positions(7, 12, ByteOrder::Motorola);
        assert_eq!(p, vec![12, 13, 14, 15, 0, 1, 2, 3, 4, 5, 6, 7]);
        // A 16-bit big-endian value starting at bit 7 is plain big-endian bytes 0, 1.
        let p = bit_positions(7, 16, ByteOrder::Motorola);
        assert_eq!(&p[..8], &[8, 9, 10, 11, 12, 13, 14, 15]);
        assert_eq!(&p[8..], &[0, 1, 2, 3, 4, 5, 6, 7]);
    }

    #[test]
    fn intel_walk_is_contiguous() {
        assert_eq!(bit_positions(6, 4, ByteOrder::Intel), vec![6, 7, 8, 9]);
    }

    #[test]
    fn raw_bits_two_complement() {
        assert_eq!(raw_to_bits(-1, 4), 0xF);
        assert_eq!(raw_to_bits(-8, 4), 0x8);
        assert_eq!(raw_to_bits(-1, 64), u64::MAX);
        assert_eq!(bit_range(4, true), (-8, 7));
        assert_eq!(bit_range(64, false), (0, u64::MAX as i128));
    }
}
