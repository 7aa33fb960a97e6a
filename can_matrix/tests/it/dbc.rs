//! The DBC layer: loading, errors with line numbers, the generic codec (both byte
//! orders, signed, clamping), checked against hand-computed bytes and against cantools.

use bench_can::{CanAnyFrame, CanDataFrame, EmbeddedFrame, ExtendedId, Id, StandardId};
use can_matrix::dbc::{ByteOrder, Dbc, DbcError, Limit, MessageDef, SignalDef};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::protocol::{bench_dbc_path, candump_line, run_cantools_check};

fn bench() -> Dbc {
    Dbc::from_file(bench_dbc_path()).expect("fixtures/bench.dbc loads")
}

/// A random value inside the signal's limits (for a float signal without a range,
/// within ±1e6).
pub(crate) fn random_in(rng: &mut ChaCha8Rng, s: &SignalDef) -> f64 {
    let (lo, hi) = s.physical_limits();
    if (hi - lo).is_finite() {
        rng.random_range(lo..=hi)
    } else {
        rng.random_range(-1e6..=1e6)
    }
}

/// Every signal at min, max, mid and a random value (the others random), through
/// encode and decode: back within half a raw step, nothing reported clamped.
fn round_trip_all(dbc: &Dbc, seed: u64) -> usize {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut checked = 0;
    for m in dbc.messages() {
        for (target, s) in m.signals().iter().enumerate() {
            let (lo, hi) = s.physical_limits();
            for probe in [lo, hi, 0.5 * (lo + hi), random_in(&mut rng, s)] {
                let values: Vec<(String, f64)> = m
                    .signals()
                    .iter()
                    .enumerate()
                    .map(|(i, x)| {
                        let v = if i == target {
                            probe
                        } else {
                            random_in(&mut rng, x)
                        };
                        (x.name().to_string(), v)
                    })
                    .collect();
                let refs: Vec<(&str, f64)> = values.iter().map(|(n, v)| (n.as_str(), *v)).collect();
                let enc = m
                    .encode(&refs)
                    .unwrap_or_else(|e| panic!("{}: {e}", m.name()));
                assert!(
                    enc.clamped.is_empty(),
                    "{}.{} = {probe}: clamped {:?}",
                    m.name(),
                    s.name(),
                    enc.clamped
                );
                assert_eq!(enc.payload.len(), m.size());
                let dec = m.decode(&enc.payload).unwrap();
                for ((name, want), got) in values.iter().zip(&dec.signals) {
                    assert_eq!(name, &got.name);
                    let step = m.signal(name).unwrap().resolution();
                    assert!(
                        (got.value - want).abs() <= step * 0.5 + 1e-9 * want.abs().max(1.0),
                        "{}.{name}: wrote {want}, read {} (step {step})",
                        m.name(),
                        got.value
                    );
                    assert!(
                        got.in_range,
                        "{}.{name} = {} flagged out of range",
                        m.name(),
                        got.value
                    );
                }
                checked += 1;
            }
        }
    }
    checked
}

#[test]
fn bench_dbc_round_trips_every_signal_at_min_max_mid_and_random() {
    let dbc = bench();
    let n = round_trip_all(&dbc, 1);
    let signals: usize = dbc.messages().iter().map(|m| m.signals().len()).sum();
    assert_eq!(n, 4 * signals);
    assert!(signals > 80, "{signals} signals");
}

#[test]
fn bench_dbc_is_described_completely() {
    let dbc = bench();
    assert_eq!(dbc.messages().len(), 18);
    assert_eq!(dbc.bitrate(), Some(1_000_000));
    assert_eq!(dbc.data_bitrate(), Some(4_000_000));
    assert!(dbc.comment().is_some_and(|c| c.contains("CRC-8/SAE-J1850")));
    for m in dbc.messages() {
        assert!(m.comment().is_some(), "{} has no CM_ BO_", m.name());
        assert!(
            m.cycle_time().is_some(),
            "{} has no GenMsgCycleTime",
            m.name()
        );
        assert!(matches!(m.id(), Id::Standard(_)), "{}", m.name());
        assert_eq!(m.is_fd(), m.name() == "Ref_All", "{}", m.name());
        for s in m.signals() {
            assert!(
                s.comment().is_some(),
                "{}.{} has no CM_ SG_",
                m.name(),
                s.name()
            );
            assert_eq!(s.byte_order(), ByteOrder::Intel);
            assert!(s.min() < s.max(), "{}.{} has no range", m.name(), s.name());
        }
        // The E2E header of every message.
        let crc = m.signal(&format!("{}_CRC", m.name())).unwrap();
        assert_eq!((crc.start_bit(), crc.size()), (0, 8));
        let alive = m.signal(&format!("{}_Alive", m.name())).unwrap();
        assert_eq!((alive.start_bit(), alive.size()), (8, 4));
    }
    let ref_all = dbc.message("Ref_All").unwrap();
    assert!(ref_all.brs());
    assert_eq!(ref_all.size(), 48);
    let estop = dbc.message("EStop_Req").unwrap();
    assert_eq!(estop.send_type(), Some("CyclicIfActive"));
    assert_eq!(estop.transmitters(), ["Supervisor", "Controller"]);
    let sync = dbc
        .message_by_id(Id::Standard(StandardId::new(0x10).unwrap()))
        .unwrap();
    assert_eq!(sync.name(), "Sync");
    assert_eq!(sync.cycle_time(), Some(std::time::Duration::from_millis(2)));
    // Ids follow the priority order: sync, e-stop, command, sensors, refs, status, heartbeat.
    let ids: Vec<u32> = dbc.messages().iter().map(|m| m.id_word()).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "{ids:x?}");
    let mode = dbc
        .message("Plant_Status")
        .unwrap()
        .signal("Plant_Mode")
        .unwrap();
    assert_eq!(mode.value_table().len(), 7);
}

#[test]
fn out_of_range_values_are_clamped_and_reported_never_wrapped() {
    let dbc = bench();
    for m in dbc.messages() {
        for s in m.signals() {
            let (lo, hi) = s.physical_limits();
            let span = (hi - lo).max(s.resolution());
            for (value, limit, expect) in [
                (lo - s.resolution(), Limit::Min, lo),
                (lo - 10.0 * span, Limit::Min, lo),
                (f64::NEG_INFINITY, Limit::Min, lo),
                (hi + s.resolution(), Limit::Max, hi),
                (hi + 10.0 * span, Limit::Max, hi),
                (f64::INFINITY, Limit::Max, hi),
            ] {
                let enc = m.encode(&[(s.name(), value)]).unwrap();
                assert_eq!(enc.clamped.len(), 1, "{}.{} = {value}", m.name(), s.name());
                let c = &enc.clamped[0];
                assert_eq!((c.signal.as_str(), c.limit), (s.name(), limit));
                assert_eq!(c.requested.to_bits(), value.to_bits());
                let got = m.decode(&enc.payload).unwrap().get(s.name()).unwrap();
                assert_eq!(got, c.applied);
                assert!(
                    (got - expect).abs() <= 1e-9 * expect.abs().max(1.0),
                    "{}.{} = {value}: decoded {got}, limit {expect}",
                    m.name(),
                    s.name()
                );
            }
        }
    }
    // The classic wrap: a position of -1 µm must not come back as 1.048575 m.
    let motion = dbc.message("Bucket_Motion").unwrap();
    let enc = motion
        .encode(&[("Bucket_Pos", -1e-6), ("Bucket_Vel", 5.0)])
        .unwrap();
    let dec = motion.decode(&enc.payload).unwrap();
    assert_eq!(dec.get("Bucket_Pos"), Some(0.0));
    assert_eq!(dec.get("Bucket_Vel"), Some(3.0));
    let nan = motion.encode(&[("Bucket_Pos", f64::NAN)]);
    assert!(matches!(nan, Err(DbcError::NotANumber { .. })), "{nan:?}");
}

/// A small DBC with big-endian, signed, odd-aligned, extended-id, raw-limited and
/// float signals. Hand-computed payload of `Mixed` below.
pub(crate) const MIXED_DBC: &str = r#"VERSION ""

BS_:

BU_: A B

BO_ 291 Mixed: 8 A
 SG_ BeU16 : 7|16@0+ (1,0) [0|65535] "" B
 SG_ BeS12 : 23|12@0- (0.5,-10) [-1034|1013.5] "bar" B
 SG_ LeS4 : 24|4@1- (1,0) [-8|7] "" B
 SG_ BeU3 : 33|3@0+ (1,0) [0|7] "" B
 SG_ LeS9 : 36|9@1- (1,0) [-256|255] "" B
 SG_ LeU14 : 49|14@1+ (0.001,0) [0|16.383] "m" B
 SG_ BeBit : 63|1@0+ (1,0) [0|1] "" B

BO_ 2159795456 ExtSigned: 4 B
 SG_ BeS32 : 7|32@0- (1,0) [-2147483648|2147483647] "" A

BO_ 2 Narrow: 1 A
 SG_ Wide : 0|8@1+ (1,0) [0|1000] "" B

BO_ 3 Floaty: 8 A
 SG_ F64 : 0|64@1- (1,0) [0|0] "" B

SIG_VALTYPE_ 3 F64 : 2;
"#;

const MIXED_VALUES: [(&str, f64); 7] = [
    ("BeU16", 4660.0), // 0x1234
    ("BeS12", -11.5),  // raw -3 = 0xFFD
    ("LeS4", -2.0),    // 0xE
    ("BeU3", 5.0),     // 0b101: bit 33, bit 32, then bit 47
    ("LeS9", -100.0),  // 0x19C
    ("LeU14", 12.345), // 12345 = 0x3039 from bit 49
    ("BeBit", 1.0),    // bit 63
];

/// Worked by hand from the DBC bit numbering, not by the code under test:
/// byte 0, 1 = BeU16 big endian; byte 2 = BeS12 bits 11..4 (0xFF), byte 3 = BeS12
/// bits 3..0 (0xD) in the high nibble and LeS4 (0xE) in the low one; byte 4 = LeS9
/// bits 3..0 (0xC) high, BeU3 bits 2..1 (0b10) in bits 1..0; byte 5 = BeU3 bit 0 in
/// bit 7, LeS9 bits 8..4 (0x19) low; byte 6 = LeU14 bits 6..0 (0x39) in bits 7..1;
/// byte 7 = BeBit in bit 7, LeU14 bits 13..7 (0x60).
const MIXED_PAYLOAD: [u8; 8] = [0x12, 0x34, 0xFF, 0xDE, 0xC2, 0x99, 0x72, 0xE0];

fn mixed() -> Dbc {
    Dbc::parse(MIXED_DBC, "mixed.dbc").expect("test DBC loads")
}

#[test]
fn motorola_and_signed_signals_match_hand_computed_bytes() {
    let dbc = mixed();
    let m = dbc.message("Mixed").unwrap();
    assert_eq!(m.signal("BeU3").unwrap().byte_order(), ByteOrder::Motorola);
    let enc = m.encode(&MIXED_VALUES).unwrap();
    assert!(enc.clamped.is_empty(), "{:?}", enc.clamped);
    assert_eq!(enc.payload, MIXED_PAYLOAD, "{:02X?}", enc.payload);
    let dec = m.decode(&MIXED_PAYLOAD).unwrap();
    for (name, want) in MIXED_VALUES {
        let got = dec.get(name).unwrap();
        assert!((got - want).abs() < 1e-9, "{name}: {got} != {want}");
    }
    let raw: Vec<i128> = dec.signals.iter().map(|s| s.raw).collect();
    assert_eq!(raw, [0x1234, -3, -2, 5, -100, 12345, 1]);

    let ext = dbc.message("ExtSigned").unwrap();
    assert_eq!(ext.id(), Id::Extended(ExtendedId::new(0xBB_DD00).unwrap()));
    assert_eq!(
        ext.encode(&[("BeS32", -2.0)]).unwrap().payload,
        [0xFF, 0xFF, 0xFF, 0xFE]
    );
    assert_eq!(dbc.message_by_id(ext.id()).unwrap().name(), "ExtSigned");
    // The same number as a standard id is another message (or none).
    assert!(
        dbc.message_by_id(Id::Standard(StandardId::new(0x123).unwrap()))
            .is_ok()
    );
    assert!(
        dbc.message_by_id(Id::Standard(StandardId::new(0x124).unwrap()))
            .is_err()
    );

    let f = dbc.message("Floaty").unwrap();
    let enc = f.encode(&[("F64", -1234.5678)]).unwrap();
    assert_eq!(enc.payload, (-1234.5678f64).to_le_bytes());
    assert_eq!(f.decode(&enc.payload).unwrap().get("F64"), Some(-1234.5678));
}

#[test]
fn mixed_dbc_round_trips_every_signal() {
    let n = round_trip_all(&mixed(), 2);
    assert_eq!(n, 4 * 10);
}

#[test]
fn raw_range_narrower_than_dbc_range_clamps_to_the_raw_limit() {
    let dbc = mixed();
    let m = dbc.message("Narrow").unwrap();
    let enc = m.encode(&[("Wide", 500.0)]).unwrap();
    assert_eq!(enc.payload, [0xFF]);
    assert_eq!(enc.clamped.len(), 1);
    assert_eq!(
        (enc.clamped[0].limit, enc.clamped[0].applied),
        (Limit::Max, 255.0)
    );
    let enc = m.encode(&[("Wide", 200.0)]).unwrap();
    assert!(enc.clamped.is_empty());
}

#[test]
fn mixed_dbc_decodes_the_same_in_cantools() {
    // The independent tool reads the Motorola, signed, extended and float signals the
    // same way (this test needs the project's Python venv, like the bench check).
    let dbc = mixed();
    let dir = std::env::temp_dir().join(format!("bench_can_mixed_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let dbc_path = dir.join("mixed.dbc");
    std::fs::write(&dbc_path, MIXED_DBC).unwrap();
    let mut frames = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for m in dbc.messages() {
        for _ in 0..20 {
            let values: Vec<(String, f64)> = m
                .signals()
                .iter()
                .map(|s| (s.name().to_string(), random_in(&mut rng, s)))
                .collect();
            let refs: Vec<(&str, f64)> = values.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            let payload = m.encode(&refs).unwrap().payload;
            let frame = CanAnyFrame::Normal(CanDataFrame::new(m.id(), &payload).unwrap());
            frames.push((m.clone(), frame));
        }
    }
    let log: String = frames
        .iter()
        .enumerate()
        .map(|(i, (_, f))| candump_line(1_700_000_000_000_000 + 2000 * i as u64, "vcan0", f) + "\n")
        .collect();
    let log_path = dir.join("mixed.log");
    std::fs::write(&log_path, log).unwrap();
    let out = run_cantools_check(&dbc_path, &log_path);
    let _ = std::fs::remove_dir_all(&dir);
    let decoded = out["frames"].as_array().expect("frames");
    assert_eq!(decoded.len(), frames.len());
    for ((m, frame), py) in frames.iter().zip(decoded) {
        compare_with_cantools(m, frame.data(), py);
    }
}

/// Every signal cantools decoded equals ours within 1e-9 relative.
pub(crate) fn compare_with_cantools(m: &MessageDef, payload: &[u8], py: &serde_json::Value) {
    assert_eq!(py["name"].as_str(), Some(m.name()), "{py}");
    let ours = m.decode(payload).unwrap();
    let theirs = py["signals"].as_object().expect("signals");
    assert_eq!(theirs.len(), ours.signals.len(), "{}: {py}", m.name());
    for s in &ours.signals {
        let t = theirs[&s.name].as_f64().expect("number");
        let tol = 1e-9 * s.value.abs().max(t.abs()).max(1e-300);
        assert!(
            (t - s.value).abs() <= tol || t == s.value,
            "{}.{}: cantools {t}, bench_can {}",
            m.name(),
            s.name,
            s.value
        );
    }
}

/// Parses text that must fail, returns the error.
fn fail(text: &str) -> DbcError {
    match Dbc::parse(text, "bad.dbc") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e,
    }
}

fn line_of(e: &DbcError) -> Option<usize> {
    match e {
        DbcError::Syntax { at, .. }
        | DbcError::Invalid { at, .. }
        | DbcError::SignalOverflow { at, .. }
        | DbcError::SignalOverlap { at, .. } => at.line(),
        _ => None,
    }
}

const GOOD_HEAD: &str =
    "VERSION \"\"\n\nBS_:\n\nBU_: A B\n\nBO_ 100 M: 8 A\n SG_ S1 : 0|8@1+ (1,0) [0|255] \"\" B\n";
// Line numbers: 1 VERSION, 3 BS_, 5 BU_, 7 BO_, 8 SG_ S1, 9 the next line.

#[test]
fn a_syntax_error_names_file_line_and_column() {
    let e = fail(&format!(
        "{GOOD_HEAD} SG_ S2 : 8|8@1+ (1,0 [0|255] \"\" B\n"
    ));
    assert!(matches!(e, DbcError::Syntax { .. }), "{e}");
    assert_eq!(line_of(&e), Some(9), "{e}");
    let text = e.to_string();
    assert!(text.starts_with("bad.dbc:9:"), "{text}");
    assert!(
        text.contains("SG_ S2"),
        "the offending line is shown: {text}"
    );

    // DBC strings may span lines: a missing closing quote is only noticed on a later
    // line, and the error points back at where the string opened.
    let e = fail(&format!(
        "{GOOD_HEAD}\nCM_ BO_ 100 \"unterminated;\nBA_ \"x\" 1;\n"
    ));
    match &e {
        DbcError::Syntax { at, note, .. } => {
            assert_eq!(at.line(), Some(11), "{e}");
            assert!(
                note.as_deref().is_some_and(|n| n.contains("line 10")),
                "{e}"
            );
        }
        other => panic!("{other}"),
    }

    let e = fail("VERSION \"\"\n\nBO_ 1 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|1] \"\" B\nBOGUS_ line\n");
    assert_eq!(line_of(&e), Some(5), "{e}");
    assert!(matches!(&e, DbcError::Syntax { note: None, .. }), "{e}");
}

#[test]
fn semantic_errors_name_the_line_of_the_statement() {
    // Signal past the end of its message.
    let e = fail(&format!(
        "{GOOD_HEAD} SG_ S2 : 60|8@1+ (1,0) [0|255] \"\" B\n"
    ));
    match &e {
        DbcError::SignalOverflow {
            at,
            signal,
            bit,
            message_size,
            ..
        } => {
            assert_eq!(
                (at.line(), signal.as_str(), *bit, *message_size),
                (Some(9), "S2", 64, 8)
            );
        }
        other => panic!("{other}"),
    }
    assert!(e.to_string().starts_with("bad.dbc:9:"), "{e}");
    // A Motorola signal whose walk runs off the end.
    let e = fail(&format!(
        "{GOOD_HEAD} SG_ S2 : 58|8@0+ (1,0) [0|255] \"\" B\n"
    ));
    assert!(matches!(e, DbcError::SignalOverflow { .. }), "{e}");
    assert_eq!(line_of(&e), Some(9));
    // Two signals sharing bits.
    let e = fail(&format!(
        "{GOOD_HEAD} SG_ S2 : 4|8@1+ (1,0) [0|255] \"\" B\n"
    ));
    match &e {
        DbcError::SignalOverlap {
            first, second, bit, ..
        } => {
            assert_eq!((first.as_str(), second.as_str(), *bit), ("S1", "S2", 4));
        }
        other => panic!("{other}"),
    }
    assert_eq!(line_of(&e), Some(9));
    // Reversed range.
    let e = fail(&format!(
        "{GOOD_HEAD} SG_ S2 : 8|8@1+ (1,0) [10|1] \"\" B\n"
    ));
    assert_eq!(line_of(&e), Some(9), "{e}");
    assert!(e.to_string().contains("min > max"), "{e}");
    // Standard id over 11 bits.
    let e = fail("VERSION \"\"\n\nBO_ 4000 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|1] \"\" B\n");
    assert_eq!(line_of(&e), Some(3), "{e}");
    assert!(e.to_string().contains("11 bits"), "{e}");
    // Classical message over 8 bytes.
    let e = fail("VERSION \"\"\n\nBO_ 1 M: 12 A\n SG_ S : 0|8@1+ (1,0) [0|1] \"\" B\n");
    assert_eq!(line_of(&e), Some(3), "{e}");
    assert!(e.to_string().contains("VFrameFormat"), "{e}");
    // A comment about a signal that does not exist (a typo).
    let e = fail(&format!("{GOOD_HEAD}\nCM_ SG_ 100 S9 \"typo\";\n"));
    assert_eq!(line_of(&e), Some(10), "{e}");
    assert!(e.to_string().contains("S9"), "{e}");
    // An attribute for a message that does not exist.
    let e = fail(&format!(
        "{GOOD_HEAD}\nBA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\nBA_ \"GenMsgCycleTime\" BO_ 101 10;\n"
    ));
    assert_eq!(line_of(&e), Some(11), "{e}");
    // Duplicate message name.
    let e = fail(&format!(
        "{GOOD_HEAD}\nBO_ 101 M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|1] \"\" B\n"
    ));
    assert_eq!(line_of(&e), Some(10), "{e}");
    // Duplicate id.
    let e = fail(&format!(
        "{GOOD_HEAD}\nBO_ 100 N: 8 A\n SG_ X : 0|8@1+ (1,0) [0|1] \"\" B\n"
    ));
    assert_eq!(line_of(&e), Some(10), "{e}");
    assert!(e.to_string().contains("already used by message M"), "{e}");
}

#[test]
fn a_conversion_error_of_can_dbc_is_located_too() {
    // The grammar accepts a negative size; can-dbc's conversion refuses it without a
    // position. The loader finds the statement.
    let e = fail("VERSION \"\"\n\nBS_:\n\nBO_ 1 M: -8 A\n SG_ S : 0|8@1+ (1,0) [0|1] \"\" B\n");
    assert!(matches!(e, DbcError::Invalid { .. }), "{e}");
    assert_eq!(line_of(&e), Some(5), "{e}");
}

#[test]
fn lookups_and_payloads_are_checked() {
    let dbc = bench();
    let e = dbc.message("Bucket_Motoin").unwrap_err();
    assert!(matches!(e, DbcError::UnknownMessage { .. }), "{e}");
    let e = dbc
        .message_by_id(Id::Standard(StandardId::new(0x7FF).unwrap()))
        .unwrap_err();
    assert!(e.to_string().contains("7FF"), "{e}");
    let m = dbc.message("Bucket_Motion").unwrap();
    let e = m.encode(&[("Bucket_Pso", 0.1)]).unwrap_err();
    assert!(matches!(e, DbcError::UnknownSignal { .. }), "{e}");
    assert!(
        e.to_string().contains("Bucket_Pos"),
        "lists the known signals: {e}"
    );
    let e = m
        .encode(&[("Bucket_Pos", 0.1), ("Bucket_Pos", 0.2)])
        .unwrap_err();
    assert!(matches!(e, DbcError::DuplicateValue { .. }), "{e}");
    for len in [0, 7, 9] {
        let e = m.decode(&vec![0; len]).unwrap_err();
        assert!(
            matches!(e, DbcError::PayloadLength { expected: 8, actual, .. } if actual == len),
            "{e}"
        );
    }
    let e = Dbc::from_file("/nonexistent/bench.dbc").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/bench.dbc"), "{e}");
}

#[test]
fn windows_1252_files_load() {
    let dir = std::env::temp_dir().join(format!("bench_can_cp1252_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("latin.dbc");
    let mut bytes = GOOD_HEAD.as_bytes().to_vec();
    bytes.extend_from_slice(b"\nCM_ SG_ 100 S1 \"Temperatur in \xB0C\";\n");
    std::fs::write(&path, bytes).unwrap();
    let dbc = Dbc::from_file(&path);
    let _ = std::fs::remove_dir_all(&dir);
    let dbc = dbc.unwrap();
    let c = dbc
        .message("M")
        .unwrap()
        .signal("S1")
        .unwrap()
        .comment()
        .unwrap()
        .to_string();
    assert_eq!(c, "Temperatur in \u{b0}C");
}

/// A multiplexed message: `Page` (the multiplexor) selects which of the `mN` signals
/// the payload carries; `Always` is in every payload. Motorola and Intel, signed.
const MUX_DBC: &str = "VERSION \"\"\n\nBU_: Ecu\n\n\
BO_ 2566869221 Status: 8 Ecu\n \
SG_ Page M : 0|4@1+ (1,0) [0|15] \"\" Ecu\n \
SG_ Always : 4|4@1+ (1,0) [0|15] \"\" Ecu\n \
SG_ Temp m0 : 8|16@1- (0.1,-40) [-200|200] \"degC\" Ecu\n \
SG_ Volt m0 : 24|16@1+ (0.001,0) [0|60] \"V\" Ecu\n \
SG_ Press m1 : 15|16@0+ (0.01,0) [0|400] \"bar\" Ecu\n \
SG_ Count m1 : 32|32@1+ (1,0) [0|4294967295] \"\" Ecu\n";

#[test]
fn multiplexed_messages_encode_and_decode_the_signals_their_multiplexor_selects() {
    let dbc = Dbc::parse(MUX_DBC, "mux.dbc").expect("mux DBC loads");
    let m = dbc.message("Status").unwrap();
    // The multiplexor is set from the signals given.
    let enc = m
        .encode(&[("Always", 5.0), ("Press", 123.45), ("Count", 7.0)])
        .unwrap();
    assert_eq!(m.multiplexor_value(&enc.payload).unwrap(), Some(1));
    let dec = m.decode(&enc.payload).unwrap();
    let names: Vec<&str> = dec.signals.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["Page", "Always", "Press", "Count"]);
    assert!((dec.get("Press").unwrap() - 123.45).abs() < 0.005);
    // A signal of another page is not in this payload.
    let temp = m.signal_index("Temp").unwrap();
    assert!(matches!(
        m.decode_signal(temp, &enc.payload),
        Err(DbcError::NotInPayload { .. })
    ));
    // Signals of two pages in one payload, or a page that disagrees, are refused.
    let err = m.encode(&[("Temp", 20.0), ("Press", 1.0)]).unwrap_err();
    assert!(matches!(err, DbcError::MultiplexMismatch { .. }), "{err}");
    assert_eq!(
        err.to_string(),
        "message Status: signal Temp is sent when Page = 0, but the payload has Page = 1"
    );
    let err = m.encode(&[("Page", 1.0), ("Temp", 20.0)]).unwrap_err();
    assert!(matches!(err, DbcError::MultiplexMismatch { .. }), "{err}");
}

#[test]
fn multiplexed_payloads_decode_the_same_in_cantools() {
    let dbc = Dbc::parse(MUX_DBC, "mux.dbc").unwrap();
    let m = dbc.message("Status").unwrap();
    let dir = std::env::temp_dir().join(format!("bench_can_mux_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let dbc_path = dir.join("mux.dbc");
    std::fs::write(&dbc_path, MUX_DBC).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut frames = Vec::new();
    for page in [0u64, 1] {
        for _ in 0..10 {
            let values: Vec<(String, f64)> = m
                .signals()
                .iter()
                .filter(|s| match s.multiplexing() {
                    can_matrix::dbc::Multiplexing::Multiplexed(v) => v == page,
                    can_matrix::dbc::Multiplexing::Multiplexor => false,
                    can_matrix::dbc::Multiplexing::Plain => true,
                })
                .map(|s| (s.name().to_string(), random_in(&mut rng, s)))
                .collect();
            let refs: Vec<(&str, f64)> = values.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            let payload = m.encode(&refs).unwrap().payload;
            frames.push(CanAnyFrame::Normal(
                CanDataFrame::new(m.id(), &payload).unwrap(),
            ));
        }
    }
    let log: String = frames
        .iter()
        .enumerate()
        .map(|(i, f)| candump_line(1_700_000_000_000_000 + 2000 * i as u64, "vcan0", f) + "\n")
        .collect();
    let log_path = dir.join("mux.log");
    std::fs::write(&log_path, log).unwrap();
    let out = run_cantools_check(&dbc_path, &log_path);
    let _ = std::fs::remove_dir_all(&dir);
    let decoded = out["frames"].as_array().expect("frames");
    assert_eq!(decoded.len(), frames.len());
    for (frame, py) in frames.iter().zip(decoded) {
        compare_with_cantools(m, frame.data(), py);
    }
}
