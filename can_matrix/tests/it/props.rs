//! Property tests of the DBC codec over random layouts: one signal of any length at any
//! start bit, Intel or Motorola, signed or unsigned, integer or IEEE float, in a message
//! of any classical size. The DBC text is generated and parsed (the parser's layout
//! checks apply), the encoder's bit placement is compared with an independent model of
//! the DBC numbering written here, the bits around the signal are left as they were, and
//! decoding gives back exactly the value written.

use can_matrix::dbc::{Dbc, MessageDef};
use proptest::prelude::*;

/// One generated signal layout.
#[derive(Debug, Clone)]
struct Layout {
    size: usize,
    start: u32,
    len: u32,
    motorola: bool,
    signed: bool,
    /// 0 integer, 1 float32, 2 float64 (`SIG_VALTYPE_`).
    valtype: u8,
    factor: f64,
    offset: f64,
}

/// Payload positions (byte * 8 + bit) of the signal's bits, least significant first,
/// by the DBC's rules: Intel counts up from the start bit; Motorola's start bit is the
/// most significant bit, counting down within a byte and on to bit 7 of the next byte.
fn model_positions(l: &Layout) -> Vec<u32> {
    if !l.motorola {
        return (l.start..l.start + l.len).collect();
    }
    let mut msb_first = Vec::with_capacity(l.len as usize);
    let mut pos = l.start;
    for _ in 0..l.len {
        msb_first.push(pos);
        pos = if pos % 8 == 0 { pos + 15 } else { pos - 1 };
    }
    msb_first.reverse();
    msb_first
}

fn layout() -> impl Strategy<Value = Layout> {
    (1usize..=8, 0u8..3, any::<bool>(), any::<bool>())
        .prop_flat_map(|(size, valtype, motorola, signed)| {
            let bits = 8 * size as u32;
            let len = match valtype {
                1 if bits >= 32 => Just(32u32).boxed(),
                2 if bits == 64 => Just(64u32).boxed(),
                _ => (1..=bits).boxed(),
            };
            let valtype = match valtype {
                1 if bits >= 32 => 1,
                2 if bits == 64 => 2,
                _ => 0,
            };
            (Just(size), Just(valtype), Just(motorola), Just(signed), len)
        })
        .prop_flat_map(|(size, valtype, motorola, signed, len)| {
            let bits = 8 * size as u32;
            // The first bit in the layout's own order: Intel's lsb, Motorola's msb in the
            // big-endian count (byte * 8 + 7 - bit), so that the whole signal fits.
            let first = 0..=bits - len;
            (
                Just(size),
                Just(valtype),
                Just(motorola),
                Just(signed),
                Just(len),
                first,
            )
        })
        .prop_map(|(size, valtype, motorola, signed, len, first)| Layout {
            size,
            start: if motorola {
                first / 8 * 8 + 7 - first % 8
            } else {
                first
            },
            len,
            motorola,
            signed: signed && valtype == 0,
            valtype,
            factor: 1.0,
            offset: 0.0,
        })
}

/// The DBC text of a one-message, one-signal file with the layout, its range the whole
/// raw range (so nothing clamps).
fn dbc_text(l: &Layout) -> String {
    let (lo, hi) = if l.valtype == 1 {
        (-f64::from(f32::MAX), f64::from(f32::MAX))
    } else if l.valtype == 2 {
        (-f64::MAX, f64::MAX)
    } else if l.signed {
        (
            -(2f64.powi(l.len as i32 - 1)),
            2f64.powi(l.len as i32 - 1) - 1.0,
        )
    } else {
        (0.0, 2f64.powi(l.len as i32) - 1.0)
    };
    let phys = |raw: f64| raw * l.factor + l.offset;
    // A negative factor turns the raw range around.
    let (lo, hi) = if l.factor < 0.0 { (hi, lo) } else { (lo, hi) };
    let mut text = format!(
        "VERSION \"\"\n\nBS_:\n\nBU_: ECU\n\nBO_ 291 Msg: {} ECU\n SG_ Sig : {}|{}@{}{} ({},{}) [{}|{}] \"\" ECU\n",
        l.size,
        l.start,
        l.len,
        if l.motorola { 0 } else { 1 },
        if l.signed { '-' } else { '+' },
        l.factor,
        l.offset,
        phys(lo),
        phys(hi),
    );
    if l.valtype != 0 {
        text += &format!("\nSIG_VALTYPE_ 291 Sig : {};\n", l.valtype);
    }
    text
}

fn message(l: &Layout) -> Result<(Dbc, MessageDef), TestCaseError> {
    let text = dbc_text(l);
    let dbc = Dbc::parse(&text, "generated.dbc")
        .map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
    let m = dbc.messages()[0].clone();
    Ok((dbc, m))
}

/// The raw integer's bits as the layout carries them (two's complement, `len` bits).
fn bits_of(raw: i128, len: u32) -> u64 {
    let mask = if len == 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    };
    (raw as u64) & mask
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2048, ..ProptestConfig::default() })]

    #[test]
    fn any_layout_places_the_bits_where_the_dbc_rules_say_and_decodes_them_back(
        l in layout(),
        background in any::<[u8; 8]>(),
        pick in any::<u64>(),
        float in any::<f64>(),
    ) {
        let (_dbc, m) = message(&l)?;
        let signal = &m.signals()[0];
        prop_assert_eq!(signal.bit_positions(), model_positions(&l));

        // A value the signal carries exactly: an integer of the raw range that f64
        // represents (at most 53 significant bits), or a finite float of its width.
        let (value, want_bits) = match l.valtype {
            0 => {
                let (lo, hi) = signal.raw_limits();
                let span = (hi - lo) as u128 + 1;
                let mut raw = lo + (u128::from(pick) % span) as i128;
                if l.len > 53 {
                    raw &= !((1i128 << (l.len - 53)) - 1);
                }
                (raw as f64, bits_of(raw, l.len))
            }
            1 => {
                let f = float as f32;
                prop_assume!(f.is_finite());
                (f64::from(f), u64::from(f.to_bits()))
            }
            _ => {
                prop_assume!(float.is_finite());
                (float, float.to_bits())
            }
        };

        let mut payload = background[..l.size].to_vec();
        let clamped = m
            .encode_signal(0, value, &mut payload)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(clamped.is_none(), "{} clamped: {:?}", value, clamped);

        // Bit k of the value at model position k; every other bit as it was.
        let positions = model_positions(&l);
        for pos in 0..8 * l.size as u32 {
            let got = payload[pos as usize / 8] >> (pos % 8) & 1;
            let want = match positions.iter().position(|&p| p == pos) {
                Some(k) => (want_bits >> k & 1) as u8,
                None => background[pos as usize / 8] >> (pos % 8) & 1,
            };
            prop_assert_eq!(got, want, "bit {} of {:02X?}", pos, payload);
        }

        // Exactly the value (a float's -0.0 reads as 0.0: the offset is added, as
        // cantools does).
        let decoded = m.decode_signal(0, &payload).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(decoded, value);
    }

    #[test]
    fn scaled_values_come_back_within_half_a_step(
        l in layout().prop_filter("integer signals of at most 32 bits", |l| l.valtype == 0 && l.len <= 32),
        factor in prop::sample::select(vec![1.0, 0.5, 0.1, 0.01, 0.001, 2.0, 0.25, -0.5]),
        offset in prop::sample::select(vec![0.0, -100.0, 10.5, 1234.5678]),
        unit in 0.0f64..=1.0,
    ) {
        let l = Layout { factor, offset, ..l };
        let (_dbc, m) = message(&l)?;
        let signal = &m.signals()[0];
        let (lo, hi) = signal.physical_limits();
        let value = lo + unit * (hi - lo);
        let encoded = m.encode(&[("Sig", value)]).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(encoded.clamped.is_empty(), "{} in [{}, {}] clamped", value, lo, hi);
        let back = m.decode_signal(0, &encoded.payload).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let step = signal.resolution();
        prop_assert!(
            (back - value).abs() <= step * 0.5 + 1e-9 * value.abs().max(1.0),
            "wrote {}, read {} (step {})", value, back, step
        );
    }
}
