//! Property tests of the text codecs over random frames of every kind: a candump log
//! written by `LogWriter` reads back (`LogReader`) as the same records and renders to the
//! same text, and `ID#DATA` (`format_frame`) parses back (`parse_frame`) to the same frame.

use std::io::Cursor;

use bench_can::frame::{self, EFF_FLAG, EFF_MASK, ERR_FLAG, RTR_FLAG, SFF_MASK};
use bench_can::log::{Direction, LogReader, LogWriter, Record, format_frame, parse_frame};
use bench_can::{CanAnyFrame, Timestamp};
use proptest::prelude::*;

/// An id word: standard (11 bits) or extended (29 bits, `EFF_FLAG`).
fn id_word() -> impl Strategy<Value = u32> {
    prop_oneof![(0..=SFF_MASK), (0..=EFF_MASK).prop_map(|id| id | EFF_FLAG),]
}

/// Any frame the bus carries: classical data, remote, CAN FD (BRS/ESI flags, every
/// valid length) and error frames (any class, eight data bytes).
fn any_frame() -> impl Strategy<Value = CanAnyFrame> {
    let fd_len = prop::sample::select(vec![
        0usize, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64,
    ]);
    prop_oneof![
        (id_word(), prop::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(w, d)| frame::build(w, &d, false, 0).unwrap()),
        (id_word(), 0usize..=8).prop_map(|(w, n)| frame::build(
            w | RTR_FLAG,
            &[0u8; 8][..n],
            false,
            0
        )
        .unwrap()),
        (id_word(), fd_len, any::<[u8; 64]>(), 0u8..4).prop_map(|(w, n, d, flags)| frame::build(
            w,
            &d[..n],
            true,
            flags
        )
        .unwrap()),
        (0..=EFF_MASK, any::<[u8; 8]>()).prop_map(|(class, d)| frame::build(
            class | ERR_FLAG,
            &d,
            false,
            0
        )
        .unwrap()),
    ]
}

/// An interface name as candump prints them (no spaces, no parentheses).
fn interface() -> impl Strategy<Value = String> {
    "[a-z][a-z0-9_.-]{0,14}"
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn format_frame_parses_back_to_the_same_frame(frame in any_frame()) {
        let text = format_frame(&frame);
        let back = parse_frame(&text).map_err(|e| TestCaseError::fail(format!("{text}: {e}")))?;
        prop_assert_eq!(back, frame, "{}", text);
    }

    #[test]
    fn a_candump_log_reads_back_as_written(
        records in prop::collection::vec(
            (any::<u64>(), interface(), any_frame(), prop::option::of(any::<bool>())),
            1..40,
        )
    ) {
        let mut writer = LogWriter::new(Vec::new(), "memory");
        let mut want = Vec::new();
        for (ns, iface, frame, dir) in &records {
            // candump's timestamps have microseconds: the log keeps those.
            let record = Record {
                timestamp: Timestamp(ns / 1000 * 1000),
                interface: iface.clone(),
                frame: frame.clone(),
                direction: dir.map(|tx| if tx { Direction::Transmitted } else { Direction::Received }),
            };
            writer.write_record(&record).unwrap();
            want.push(record);
        }
        let text = String::from_utf8(writer.finish().unwrap()).unwrap();
        let read: Vec<Record> = LogReader::new(Cursor::new(text.as_bytes()), "memory.log")
            .collect::<Result<_, _>>()
            .map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        prop_assert_eq!(&read, &want);
        let again: String = read.iter().map(|r| format!("{r}\n")).collect();
        prop_assert_eq!(again, text);
    }
}
