//! `hil bus decode`: logs of bench frames decoded through the DBC.

use bench_can::log::LogWriter;
use bench_can::{Timestamp, frame};
use can_matrix::dbc::Dbc;
use can_matrix::protocol::{BENCH_DBC, BENCH_DBC_NAME};

use crate::common::run;

/// A log of bench frames encoded through the DBC, plus one frame it does not know.
fn bench_log(dir: &std::path::Path) -> std::path::PathBuf {
    let dbc = Dbc::parse(BENCH_DBC, BENCH_DBC_NAME).unwrap();
    let path = dir.join("bench.log");
    let mut w = LogWriter::create(&path).unwrap();
    let mut put = |t_us: u64, msg: &str, values: &[(&str, f64)]| {
        let m = dbc.message(msg).unwrap();
        let enc = m.encode(values).unwrap();
        let f = frame::build(m.id_word(), &enc.payload, m.is_fd(), u8::from(m.brs())).unwrap();
        w.write(
            Timestamp(1_700_000_000_000_000_000 + t_us * 1_000),
            "vcan0",
            &f,
        )
        .unwrap();
    };
    put(
        100,
        "Valve_Cmd",
        &[
            ("Valve_Cmd_Alive", 3.0),
            ("Valve_Bucket_Cmd", -2.5),
            ("Valve_Arm_Cmd", 1.234),
            ("Valve_Boom_Cmd", 0.0),
            ("Valve_Bucket_En", 1.0),
        ],
    );
    put(
        2100,
        "Bucket_Motion",
        &[
            ("Bucket_Pos", 0.123456),
            ("Bucket_Vel", -0.5),
            ("Bucket_Force", 1230.0),
        ],
    );
    put(4100, "Sync", &[("Sync_Tick", 42.0), ("Sync_Period", 0.002)]);
    w.write(
        Timestamp(1_700_000_000_006_100_000),
        "vcan0",
        &frame::build(0x7FF, &[1, 2], false, 0).unwrap(),
    )
    .unwrap();
    w.flush().unwrap();
    path
}

#[test]
fn decode_prints_each_frame_with_its_signals_and_units() {
    let dir = tempfile::tempdir().unwrap();
    let log = bench_log(dir.path());
    let done = run(&["bus", "decode", log.to_str().unwrap()]);
    assert_eq!(done.code, Some(0), "{}", done.stderr);
    let lines: Vec<&str> = done.stdout.lines().collect();
    assert_eq!(lines.len(), 4, "{}", done.stdout);
    let valve = lines[0];
    assert!(valve.starts_with("1700000000.000100 Valve_Cmd "), "{valve}");
    for part in [
        "Valve_Cmd_Alive=3",
        "Valve_Bucket_Cmd=-2.500 V",
        "Valve_Arm_Cmd=1.234 V",
        "Valve_Boom_Cmd=0.000 V",
        "Valve_Bucket_En=1 (Enabled)",
        "Valve_Arm_En=0 (Disabled)",
    ] {
        assert!(valve.contains(part), "{part:?} in {valve}");
    }
    let motion = lines[1];
    assert!(
        motion.starts_with("1700000000.002100 Bucket_Motion "),
        "{motion}"
    );
    for part in [
        "Bucket_Pos=0.123456 m",
        "Bucket_Vel=-0.5000 m/s",
        "Bucket_Force=1230 N",
    ] {
        assert!(motion.contains(part), "{part:?} in {motion}");
    }
    assert!(
        lines[2].contains("Sync Sync_CRC=0 Sync_Alive=0 Sync_Tick=42 Sync_Period=0.002000 s"),
        "{}",
        lines[2]
    );
    assert_eq!(lines[3], "1700000000.006100 ? 7FF#0102 (not in the DBC)");

    // The same through an explicit --dbc.
    let dbc_path = dir.path().join("copy.dbc");
    std::fs::write(&dbc_path, BENCH_DBC).unwrap();
    let again = run(&[
        "bus",
        "decode",
        log.to_str().unwrap(),
        "--dbc",
        dbc_path.to_str().unwrap(),
    ]);
    assert_eq!(again.code, Some(0), "{}", again.stderr);
    assert_eq!(again.stdout, done.stdout);
}

#[test]
fn unreadable_logs_and_dbcs_exit_2_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    std::fs::write(
        &log,
        "(1700000000.000100) vcan0 010#0000000000000000\n(1700000000.000200) vcan0 010#ABC\n",
    )
    .unwrap();
    let done = run(&["bus", "decode", log.to_str().unwrap()]);
    assert_eq!(done.code, Some(2), "{}", done.stderr);
    assert!(
        done.stderr.contains(&format!(
            "{}:2: data \"ABC\": odd number of hex digits",
            log.display()
        )),
        "{}",
        done.stderr
    );
    assert_eq!(
        done.stdout.lines().count(),
        1,
        "what came before the bad line is printed: {}",
        done.stdout
    );

    let done = run(&[
        "bus",
        "decode",
        dir.path().join("none.log").to_str().unwrap(),
    ]);
    assert_eq!(done.code, Some(2), "{}", done.stderr);
    assert!(done.stderr.contains("none.log"), "{}", done.stderr);

    let bad_dbc = dir.path().join("bad.dbc");
    std::fs::write(&bad_dbc, "VERSION \"\"\n\nBO_ 16 Sync: 8 Plant\n SG_ Broken : 0|8@1+ (1,0) [0|255] \"\" X\n SG_ oops\n").unwrap();
    let done = run(&[
        "bus",
        "decode",
        log.to_str().unwrap(),
        "--dbc",
        bad_dbc.to_str().unwrap(),
    ]);
    assert_eq!(done.code, Some(2), "{}", done.stderr);
    assert!(done.stderr.contains("bad.dbc:"), "{}", done.stderr);
}
