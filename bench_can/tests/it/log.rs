//! candump logs: exact lines, round trips of every frame kind, socketcan's own reader,
//! python-can's `can.LogReader`, cansend syntax and its errors.

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::process::Command;

use bench_can::frame::{self, EFF_FLAG, ERR_FLAG, RTR_FLAG};
use bench_can::log::{
    Direction, FilterText, FrameSyntaxError, LogReader, LogWriter, Record, format_frame,
    interface_name, parse_filter, parse_frame,
};
use bench_can::{CanAnyFrame, CanFilter, Received, Timestamp};

fn f(word: u32, data: &[u8]) -> CanAnyFrame {
    frame::build(word, data, false, 0).unwrap()
}

fn fd(word: u32, data: &[u8], flags: u8) -> CanAnyFrame {
    frame::build(word, data, true, flags).unwrap()
}

/// One frame of every kind, with the line `candump -L` prints for it.
fn every_kind() -> Vec<(CanAnyFrame, &'static str)> {
    vec![
        (f(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]), "123#DEADBEEF"),
        (f(0x000, &[]), "000#"),
        (f(0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8]), "7FF#0102030405060708"),
        (f(0x18FF_1234 | EFF_FLAG, &[0x01, 0x02]), "18FF1234#0102"),
        (f(0x123 | EFF_FLAG, &[0xAA]), "00000123#AA"),
        (f(0x1FFF_FFFF | EFF_FLAG, &[]), "1FFFFFFF#"),
        (f(0x123 | RTR_FLAG, &[0; 0]), "123#R"),
        (f(0x123 | RTR_FLAG, &[0; 4]), "123#R4"),
        (f(0x0ABC_DEF0 | EFF_FLAG | RTR_FLAG, &[0; 8]), "0ABCDEF0#R8"),
        (fd(0x7F0, &[], 0), "7F0##4"),
        (
            fd(0x7F0, &(0u8..12).collect::<Vec<_>>(), 1),
            "7F0##5000102030405060708090A0B",
        ),
        (
            fd(0x0123_4567 | EFF_FLAG, &[0x55; 64], 3),
            concat!(
                "01234567##7",
                "55555555555555555555555555555555555555555555555555555555555555555555555555555555",
                "555555555555555555555555555555555555555555555555"
            ),
        ),
        (fd(0x10, &[9, 8, 7], 2), "010##6090807"),
        (f(ERR_FLAG | 0x80, &[0; 8]), "20000080#0000000000000000"),
        (
            f(ERR_FLAG | 0x04, &[0, 0x0C, 0, 0, 0, 0, 0, 0]),
            "20000004#000C000000000000",
        ),
    ]
}

fn write_log(records: &[(Timestamp, &str, CanAnyFrame)]) -> String {
    let mut w = LogWriter::new(Vec::new(), "memory");
    for (ts, iface, frame) in records {
        w.write(*ts, iface, frame).unwrap();
    }
    String::from_utf8(w.finish().unwrap()).unwrap()
}

#[test]
fn lines_are_exactly_what_candump_prints() {
    let ts = Timestamp(1_700_000_000_000_100_000);
    for (frame, body) in every_kind() {
        assert_eq!(format_frame(&frame), body);
        let log = write_log(&[(ts, "vcan0", frame)]);
        assert_eq!(log, format!("(1700000000.000100) vcan0 {body}\n"));
    }
    // Nanoseconds are cut to microseconds, as candump's timeval has them.
    let log = write_log(&[(Timestamp(12_345_678_999), "can0", f(0x1, &[1]))]);
    assert_eq!(log, "(12.345678) can0 001#01\n");
}

#[test]
fn every_frame_kind_round_trips_through_writer_and_reader() {
    let records: Vec<(Timestamp, &str, CanAnyFrame)> = every_kind()
        .into_iter()
        .enumerate()
        .map(|(i, (frame, _))| {
            (
                Timestamp(1_700_000_000_000_000_000 + i as u64 * 250_000),
                "vcan0",
                frame,
            )
        })
        .collect();
    let text = write_log(&records);
    let read: Vec<Record> = LogReader::new(Cursor::new(text.as_bytes()), "mem.log")
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(read.len(), records.len());
    for (r, (ts, iface, frame)) in read.iter().zip(&records) {
        assert_eq!(
            (r.timestamp, r.interface.as_str(), &r.frame, r.direction),
            (*ts, *iface, frame, None)
        );
    }
    // And what is read renders back to the same text.
    let again: String = read.iter().map(|r| format!("{r}\n")).collect();
    assert_eq!(again, text);
}

/// socketcan's own candump parser reads every line we write as the same frame, time and
/// interface, and renders it back to the same text.
#[test]
fn socketcan_dump_reader_parses_our_lines_identically() {
    let records: Vec<(Timestamp, &str, CanAnyFrame)> = every_kind()
        .into_iter()
        .enumerate()
        .map(|(i, (frame, _))| {
            (
                Timestamp(1_469_439_874_299_591_000 + i as u64 * 1_000),
                "can1",
                frame,
            )
        })
        .collect();
    let text = write_log(&records);
    let mut theirs = socketcan::dump::Reader::from_reader(text.as_bytes());
    for ((ts, iface, frame), line) in records.iter().zip(text.lines()) {
        let rec = theirs
            .next_record()
            .unwrap_or_else(|e| panic!("socketcan refuses {line:?}: {e}"))
            .unwrap();
        assert_eq!(rec.t_us, ts.0 / 1_000, "{line}");
        assert_eq!(rec.device, *iface, "{line}");
        assert_eq!(rec.frame, *frame, "{line}");
        assert_eq!(
            rec.to_string(),
            line,
            "socketcan renders the line differently"
        );
    }
    assert!(theirs.next_record().unwrap().is_none());
}

#[test]
fn direction_suffix_is_read_and_written_on_request() {
    let text = "(1.000000) vcan0 123#01 R\n(2.000000) vcan0 123#02 T\n\n(3.000000) vcan0 123#03\n";
    let recs: Vec<Record> = LogReader::new(Cursor::new(text), "dir.log")
        .collect::<Result<_, _>>()
        .unwrap();
    let dirs: Vec<_> = recs.iter().map(|r| r.direction).collect();
    assert_eq!(
        dirs,
        [
            Some(Direction::Received),
            Some(Direction::Transmitted),
            None
        ]
    );
    assert_eq!(recs[1].timestamp, Timestamp(2_000_000_000));

    let mut w = LogWriter::new(Vec::new(), "memory");
    w.set_direction(true);
    let rx = |own| Received {
        frame: f(0x42, &[7]),
        timestamp: Timestamp(5_000_001_000),
        own,
    };
    w.write_received("bench", &rx(false)).unwrap();
    w.write_received("bench", &rx(true)).unwrap();
    assert_eq!(w.frames_written(), 2);
    let out = String::from_utf8(w.finish().unwrap()).unwrap();
    assert_eq!(
        out,
        "(5.000001) bench 042#07 R\n(5.000001) bench 042#07 T\n"
    );
}

#[test]
fn reader_errors_name_file_line_and_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.log");
    let good = "(1700000000.000100) vcan0 123#DEADBEEF\n";
    let cases: &[(&str, &str)] = &[
        (
            "(1700000000.000200) vcan0 123#ABC",
            "data \"ABC\": odd number of hex digits",
        ),
        (
            "(1700000000.2) vcan0 123#AB",
            "timestamp \"(1700000000.2)\": expected (SECONDS.MICROSECONDS) with six digits",
        ),
        (
            "1700000000.000200 vcan0 123#AB",
            "timestamp \"1700000000.000200\"",
        ),
        (
            "(1700000000.000200) vcan0",
            "expected \"(SECONDS.MICROSECONDS) INTERFACE ID#DATA\", found 2 field(s)",
        ),
        (
            "(1700000000.000200) vcan0 123#AB X",
            "direction \"X\": expected R (received) or T (transmitted)",
        ),
        (
            "(1700000000.000200) vcan0 123#0102030405060708090A",
            "10 data bytes: classical CAN carries at most 8 (DLC over 8)",
        ),
        (
            "(1700000000.000200) vcan0 1234#AB",
            "id \"1234\": 4 hex digits",
        ),
        (
            "(1700000000.000200) vcan0 123#1122334455667788_E",
            "\"123#1122334455667788_E\": the _DLC suffix",
        ),
    ];
    for (bad, what) in cases {
        std::fs::write(&path, format!("{good}{good}\n{bad}\n{good}")).unwrap();
        let mut reader = LogReader::open(&path).unwrap();
        assert!(reader.next().unwrap().is_ok());
        assert!(reader.next().unwrap().is_ok());
        let e = reader.next().unwrap().unwrap_err().to_string();
        // Line 3 is blank and skipped; the bad line is line 4.
        let expected = format!("{}:4: {what}", path.display());
        assert!(e.starts_with(&expected), "got {e:?}\nwant {expected:?}...");
        // The reader goes on past a bad line.
        assert!(reader.next().unwrap().is_ok());
        assert!(reader.next().is_none());
    }
    std::fs::write(&path, b"(1.000000) vcan0 123#\xFF\n").unwrap();
    let e = LogReader::open(&path)
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err()
        .to_string();
    assert!(e.ends_with("run.log:1: not UTF-8 text"), "{e}");
    std::fs::write(&path, vec![b'x'; 100_000]).unwrap();
    let e = LogReader::open(&path)
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err()
        .to_string();
    assert!(e.contains("run.log:1: line longer than"), "{e}");
    let e = LogReader::open(dir.path().join("missing.log"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.log: No such file"), "{e}");
}

#[test]
fn writer_flushes_on_drop_and_refuses_unreadable_interfaces() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drop.log");
    {
        let mut w = LogWriter::create(&path).unwrap();
        w.write(Timestamp(1_000), "vcan0", &f(0x1, &[])).unwrap();
        let e = w
            .write(Timestamp(1_000), "has space", &f(0x1, &[]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("interface name \"has space\""), "{e}");
        assert!(w.write(Timestamp(1_000), "", &f(0x1, &[])).is_err());
    }
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        "(0.000001) vcan0 001#\n"
    );
    assert_eq!(interface_name("virtual:bench"), "bench");
    assert_eq!(interface_name("socketcan:vcan0"), "vcan0");
}

#[test]
fn cansend_syntax_with_separators_remote_and_fd() {
    let same = |a: &str, b: CanAnyFrame| assert_eq!(parse_frame(a).unwrap(), b, "{a}");
    same("123#DEADBEEF", f(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]));
    same("123#DE.AD.BE.EF", f(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]));
    same("123#de.ad..be.ef", f(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]));
    same("  5AA#  ", f(0x5AA, &[]));
    same(
        "1F334455#1122334455667788",
        f(
            0x1F33_4455 | EFF_FLAG,
            &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88],
        ),
    );
    same("123#R", f(0x123 | RTR_FLAG, &[]));
    same("123#r7", f(0x123 | RTR_FLAG, &[0; 7]));
    same("213##311", fd(0x213, &[0x11], 3));
    same("00000123##1", fd(0x123 | EFF_FLAG, &[], 1));
    same(
        "123##0DE.AD.BE.EF.00.01.02.03.04.05.06.07",
        fd(0x123, &[0xDE, 0xAD, 0xBE, 0xEF, 0, 1, 2, 3, 4, 5, 6, 7], 0),
    );
    same("20000080#", f(ERR_FLAG | 0x80, &[0; 8]));
}

#[test]
fn malformed_frames_are_refused_with_what_is_wrong() {
    use FrameSyntaxError as E;
    let cases: &[(&str, E, &str)] = &[
        ("", E::Empty, "empty frame"),
        (
            "123DEAD",
            E::NoSeparator("123DEAD".into()),
            "no '#' between id and data",
        ),
        (
            "12G#00",
            E::IdNotHex {
                id: "12G".into(),
                ch: 'G',
            },
            "id \"12G\": 'G' is not a hex digit",
        ),
        (
            "12345#00",
            E::IdWidth("12345".into()),
            "5 hex digits; write 3 for a standard id",
        ),
        (
            "800#00",
            E::StandardIdRange(0x800),
            "id 0x800 does not fit 11 bits",
        ),
        (
            "40000000#00",
            E::IdOver29Bits(0x4000_0000),
            "id 0x40000000 is over 29 bits (extended ids go up to 0x1FFFFFFF)",
        ),
        ("FFFFFFFF#00", E::IdOver29Bits(0xFFFF_FFFF), "over 29 bits"),
        (
            "3FFFFFFFF#00",
            E::IdOver29Bits(0x3_FFFF_FFFF),
            "over 29 bits",
        ),
        (
            "123#ABC",
            E::OddHex("ABC".into()),
            "data \"ABC\": odd number of hex digits",
        ),
        (
            "123#DEXX",
            E::DataNotHex {
                data: "DEXX".into(),
                ch: 'X',
            },
            "'X' is not a hex digit",
        ),
        (
            "123#D.EAD",
            E::MisplacedDot("D.EAD".into()),
            "'.' may only separate whole bytes",
        ),
        (
            "123#000102030405060708",
            E::ClassicTooLong(9),
            "9 data bytes: classical CAN carries at most 8 (DLC over 8)",
        ),
        (
            "123#R9",
            E::RemoteLength("9".into()),
            "remote frame length \"9\"",
        ),
        (
            "123#R44",
            E::RemoteLength("44".into()),
            "expected one digit 0-8 after R",
        ),
        ("123##", E::FdFlags(String::new()), "CAN FD flags \"\""),
        ("123##G00", E::FdFlags("G".into()), "CAN FD flags \"G\""),
        (
            "123##1000102030405060708",
            E::FdLength(9),
            "CAN FD payload of 9 bytes: valid CAN FD lengths are 0-8, 12, 16",
        ),
        (
            "20000080##100",
            E::ErrorFrameForm {
                id: "20000080".into(),
                what: "CAN FD",
            },
            "error frames cannot be CAN FD",
        ),
        (
            "20000080#R",
            E::ErrorFrameForm {
                id: "20000080".into(),
                what: "remote",
            },
            "cannot be remote",
        ),
        (
            "123#1122334455667788_E",
            E::Len8Dlc("123#1122334455667788_E".into()),
            "_DLC suffix",
        ),
    ];
    for (text, err, msg) in cases {
        let got = parse_frame(text).unwrap_err();
        assert_eq!(&got, err, "{text:?}");
        assert!(got.to_string().contains(msg), "{text:?}: {got}");
    }
    // 64 is fine, 65 is not.
    assert!(parse_frame(&format!("123##1{}", "00".repeat(64))).is_ok());
    assert_eq!(
        parse_frame(&format!("123##1{}", "00".repeat(65))).unwrap_err(),
        E::FdLength(65)
    );
}

#[test]
fn candump_filters() {
    assert_eq!(
        parse_filter("123:7FF").unwrap(),
        FilterText::Id(CanFilter::new(0x123, 0x7FF))
    );
    assert_eq!(
        parse_filter("12345678:1FFFFFFF").unwrap(),
        FilterText::Id(CanFilter::new(0x1234_5678 | EFF_FLAG, 0x1FFF_FFFF))
    );
    assert_eq!(
        parse_filter("100~7F0").unwrap(),
        FilterText::Id(CanFilter::new_inverted(0x100, 0x7F0))
    );
    assert_eq!(
        parse_filter("#FFFFFFFF").unwrap(),
        FilterText::ErrorMask(0x1FFF_FFFF)
    );
    for bad in ["123", "12X:7FF", "123:", ":7FF", "#", "123:123456789"] {
        let e = parse_filter(bad).unwrap_err().to_string();
        assert!(e.contains("expected ID:MASK"), "{bad}: {e}");
    }
}

/// The interpreter for the Python cross-checks: `$HIL_PYTHON`, else the workspace's
/// `.venv` (which `scripts/test` creates). Missing is a failure, never a silent pass.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("HIL_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        venv.exists(),
        "no Python for the python-can cross-check: set HIL_PYTHON or run scripts/test, which creates {} \
         with python-can and cantools",
        venv.display()
    );
    venv
}

const PY_READ: &str = r#"
import sys, can
for m in can.LogReader(sys.argv[1]):
    if m.is_error_frame:
        print("%.6f error" % m.timestamp)
        continue
    print("%.6f %s %X %d %d %d %d %d %d %s" % (
        m.timestamp, m.channel, m.arbitration_id, m.is_extended_id, m.is_remote_frame,
        m.is_fd, m.bitrate_switch, m.error_state_indicator, m.dlc,
        bytes(m.data or b"").hex().upper()))
import cantools.logreader
parser = cantools.logreader.Parser()
for line in open(sys.argv[1]):
    m = parser.parse(line)
    print("cantools none" if m is None else "cantools %X %d %s" % (m.frame_id, m.is_remote_frame, m.data.hex().upper()))
"#;

/// python-can's `can.LogReader` (chosen by the `.log` extension) reads a log we wrote
/// with every frame kind to the same ids, flags and data; cantools' log parser reads the
/// same ids and data from every line but the error frames, which it skips.
#[test]
fn python_can_reads_our_log() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("kinds.log");
    let mut w = LogWriter::create(&path).unwrap();
    let kinds = every_kind();
    for (i, (frame, _)) in kinds.iter().enumerate() {
        w.write(
            Timestamp(1_700_000_000_000_000_000 + i as u64 * 1_000),
            "vcan0",
            frame,
        )
        .unwrap();
    }
    w.flush().unwrap();
    let py = python();
    let out = Command::new(&py)
        .arg("-c")
        .arg(PY_READ)
        .arg(&path)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run {}: {e} (set HIL_PYTHON or run scripts/test)",
                py.display()
            )
        });
    assert!(
        out.status.success(),
        "{} failed (python-can and cantools installed? run scripts/test):\n{}",
        py.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 2 * kinds.len(), "{stdout}");
    let (python_can, cantools) = lines.split_at(kinds.len());
    for (i, ((frame, _), (line, cantools))) in kinds
        .iter()
        .zip(python_can.iter().zip(cantools))
        .enumerate()
    {
        let ts = format!("1700000000.{:06}", i);
        let data: String = frame::payload(frame)
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect();
        let remote = matches!(frame, CanAnyFrame::Remote(_));
        let (expected, expected_cantools) = match frame {
            CanAnyFrame::Error(_) if frame::raw_id(frame) & 0x80 != 0 => {
                (format!("{ts} error"), "cantools none".to_string())
            }
            // python-can reads error frames without the bus-error class as data frames.
            CanAnyFrame::Error(_) => continue,
            _ => {
                let (fd, brs, esi) = match frame {
                    CanAnyFrame::Fd(f) => (1, f.is_brs() as u8, f.is_esi() as u8),
                    _ => (0, 0, 0),
                };
                (
                    format!(
                        "{ts} vcan0 {:X} {} {} {fd} {brs} {esi} {} {data}",
                        frame::raw_id(frame),
                        frame::is_extended(frame) as u8,
                        remote as u8,
                        frame::len_field(frame),
                    ),
                    format!(
                        "cantools {:X} {} {data}",
                        frame::raw_id(frame),
                        remote as u8
                    ),
                )
            }
        };
        assert_eq!(
            line.trim_end(),
            expected.trim_end(),
            "python-can reads line {} differently",
            i + 1
        );
        assert_eq!(
            cantools.trim_end(),
            expected_cantools.trim_end(),
            "cantools reads line {} differently",
            i + 1
        );
    }
}
