//! The typed bench protocol: round trips of every message, E2E (CRC, alive counter),
//! decode errors, bus profiles, and the cross-check against cantools.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use bench_can::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanRemoteFrame, EmbeddedFrame, Id, StandardId,
};
use can_matrix::dbc::{Dbc, SignalDef};
use can_matrix::protocol::{
    AliveEvent, AliveMonitor, AliveTracker, BenchMessage, BusProfile, CtrlState, Cylinder,
    EStopReason, EStopSource, Encoder, MessageKind, MotionMsg, PlantMode, Protocol, ProtocolError,
    ReferenceAssembler, ReferenceMsg, ValveCmdMsg, crc8,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---- helpers shared with dbc.rs -------------------------------------------------------

/// The workspace root, from this crate's manifest directory.
pub(crate) fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("bench_can sits in the workspace")
        .to_path_buf()
}

/// `fixtures/bench.dbc`.
pub(crate) fn bench_dbc_path() -> PathBuf {
    workspace_root().join("fixtures").join("bench.dbc")
}

/// One candump `-L` line: `(sec.usec) iface ID#DATA`, `ID##<flags>DATA` for CAN FD
/// (flags: 1 = BRS, 2 = ESI), 3 hex digits for a standard id, 8 for an extended one.
/// (The project's log writer lives elsewhere; this is the test's own, on purpose.)
pub(crate) fn candump_line(time_us: u64, iface: &str, frame: &CanAnyFrame) -> String {
    let id = match frame.id() {
        Id::Standard(s) => format!("{:03X}", s.as_raw()),
        Id::Extended(e) => format!("{:08X}", e.as_raw()),
    };
    let hex: String = frame.data().iter().map(|b| format!("{b:02X}")).collect();
    let sep = match frame {
        CanAnyFrame::Fd(f) => format!("##{:X}", u8::from(f.is_brs()) | (u8::from(f.is_esi()) << 1)),
        _ => "#".to_string(),
    };
    format!(
        "({}.{:06}) {iface} {id}{sep}{hex}",
        time_us / 1_000_000,
        time_us % 1_000_000
    )
}

/// The Python interpreter with cantools: `$HIL_PYTHON`, else `<root>/.venv/bin/python`.
/// Neither: the test fails and says how to get one. It never passes silently.
pub(crate) fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("HIL_PYTHON") {
        let p = PathBuf::from(p);
        assert!(
            p.exists(),
            "HIL_PYTHON={} does not exist; unset it or run scripts/test to create .venv",
            p.display()
        );
        return p;
    }
    let p = workspace_root().join(".venv").join("bin").join("python");
    assert!(
        p.exists(),
        "no Python with cantools: {} does not exist and HIL_PYTHON is not set; \
         run scripts/test to create .venv (python3 -m venv .venv && \
         .venv/bin/pip install cantools python-can)",
        p.display()
    );
    p
}

/// Runs `tests/python/cantools_check.py DBC LOG` and parses its JSON.
pub(crate) fn run_cantools_check(dbc: &Path, log: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/cantools_check.py");
    let py = python();
    let out = Command::new(&py)
        .arg(&script)
        .arg(dbc)
        .arg(log)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", py.display()));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{} {} failed ({}); if cantools is missing, run scripts/test to create .venv\n{stderr}",
        py.display(),
        script.display(),
        out.status
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "cantools_check.py printed no JSON ({e}):\n{}\n{stderr}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

// ---- typed round trips ----------------------------------------------------------------

fn p() -> &'static Protocol {
    Protocol::bench()
}

fn sig(kind: MessageKind, name: &str) -> SignalDef {
    p().message(kind).unwrap().signal(name).unwrap().clone()
}

/// A random typed message of a kind, every value inside its DBC range.
fn random_message(kind: MessageKind, rng: &mut ChaCha8Rng) -> BenchMessage {
    let mut values = Vec::new();
    for name in kind.field_names() {
        let s = sig(kind, name);
        let (lo, hi) = s.physical_limits();
        values.push(rng.random_range(lo..=hi));
    }
    let v = |i: usize| values[i];
    let b = |i: usize| values[i] >= 0.5;
    let r = |c: usize| ReferenceMsg {
        position: v(4 * c),
        velocity: v(4 * c + 1),
        acceleration: v(4 * c + 2),
        jerk: v(4 * c + 3),
    };
    let mut m = BenchMessage::sample(kind);
    match &mut m {
        BenchMessage::Sync(s) => {
            s.tick = rng.random();
            s.period = v(1);
        }
        BenchMessage::EStop(e) => {
            e.source = EStopSource::ALL[rng.random_range(0..EStopSource::ALL.len())];
            e.reason = EStopReason::ALL[rng.random_range(0..EStopReason::ALL.len())];
        }
        BenchMessage::ValveCmd(c) => {
            *c = ValveCmdMsg {
                volts: [v(0), v(1), v(2)],
                enable: [b(3), b(4), b(5)],
            }
        }
        BenchMessage::Motion(_, x) => {
            *x = MotionMsg {
                position: v(0),
                velocity: v(1),
                force: v(2),
            }
        }
        BenchMessage::Pressure(_, x) => {
            x.cap = v(0);
            x.rod = v(1);
            x.spool = v(2);
        }
        BenchMessage::Ref(_, x) => {
            x.position = v(0);
            x.velocity = v(1);
        }
        BenchMessage::RefDyn(_, x) => {
            x.acceleration = v(0);
            x.jerk = v(1);
        }
        BenchMessage::RefAll(x) => *x = [r(0), r(1), r(2)],
        BenchMessage::PlantStatus(x) => {
            x.mode = PlantMode::ALL[rng.random_range(0..PlantMode::ALL.len())];
            x.faults.sensor = b(1);
            x.faults.ctrl_crc = b(4);
            x.faults.end_stop = b(8);
            x.safe_state = b(9);
            x.estop = b(10);
        }
        BenchMessage::Heartbeat(x) => {
            x.state = CtrlState::ALL[rng.random_range(0..CtrlState::ALL.len())];
            x.counter = rng.random();
        }
    }
    m
}

/// The data-signal values of a typed message, read back through the generic codec.
fn generic_values(frame: &CanAnyFrame) -> Vec<(String, f64)> {
    let def = p().dbc().message_by_id(frame.id()).unwrap();
    def.decode(frame.data())
        .unwrap()
        .signals
        .into_iter()
        .map(|s| (s.name, s.value))
        .collect()
}

/// Same message, every field within half a raw step of its signal.
fn assert_close(kind: MessageKind, sent: &BenchMessage, got: &BenchMessage) {
    assert_eq!(got.kind(), kind);
    let (a, b) = (sent.field_values(), got.field_values());
    assert_eq!(a.len(), kind.field_names().len());
    for ((name, x), y) in kind.field_names().iter().zip(&a).zip(&b) {
        let step = sig(kind, name).resolution();
        assert!(
            (x - y).abs() <= step * 0.5 + 1e-9 * x.abs().max(1.0),
            "{kind}.{name}: sent {x}, got {y}\n{sent:?}\n{got:?}"
        );
    }
}

#[test]
fn every_message_round_trips_through_the_typed_layer() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    for kind in MessageKind::ALL {
        for alive in 0..40u8 {
            let m = if alive == 0 {
                BenchMessage::sample(kind)
            } else {
                random_message(kind, &mut rng)
            };
            let enc = p().encode(&m, alive).unwrap();
            assert!(enc.clamped.is_empty(), "{kind}: {:?}", enc.clamped);
            assert_eq!(enc.alive, alive % 16);
            let def = p().message(kind).unwrap();
            assert_eq!(enc.frame.id(), def.id());
            assert_eq!(enc.frame.data().len(), def.size());
            assert_eq!(matches!(enc.frame, CanAnyFrame::Fd(_)), def.is_fd());
            let dec = p()
                .decode(&enc.frame)
                .unwrap_or_else(|e| panic!("{kind}: {e}"));
            assert_eq!(dec.kind(), kind);
            assert_eq!(dec.alive, alive % 16);
            assert_close(kind, &m, &dec.message);
        }
    }
}

#[test]
fn typed_values_at_their_dbc_limits_round_trip() {
    let pr = p();
    for c in Cylinder::ALL {
        for (pos, vel, force) in [(0.0, -3.0, -300_000.0), (1.048575, 3.0, 300_000.0)] {
            let m = MotionMsg {
                position: pos,
                velocity: vel,
                force,
            };
            let f = pr.encode_motion(c, &m, 0).unwrap();
            assert!(f.clamped.is_empty(), "{:?}", f.clamped);
            let BenchMessage::Motion(cc, got) = pr.decode(&f.frame).unwrap().message else {
                panic!()
            };
            assert_eq!(cc, c);
            assert!((got.position - pos).abs() < 1e-9 && got.velocity == vel && got.force == force);
        }
    }
    let v = ValveCmdMsg {
        volts: [-10.0, 10.0, 0.0],
        enable: [true, false, true],
    };
    let f = pr.encode_valve_cmd(&v, 3).unwrap();
    let BenchMessage::ValveCmd(got) = pr.decode(&f.frame).unwrap().message else {
        panic!()
    };
    assert_eq!(got, v);
    let s = can_matrix::protocol::SyncMsg {
        tick: u32::MAX,
        period: 0.002,
    };
    let f = pr.encode_sync(&s, 0).unwrap();
    let BenchMessage::Sync(got) = pr.decode(&f.frame).unwrap().message else {
        panic!()
    };
    assert_eq!(got.tick, u32::MAX);
    assert!((got.period - 0.002).abs() < 1e-12);
    assert!((got.time() - f64::from(u32::MAX) * 0.002).abs() < 1e-3);
}

#[test]
fn the_encoder_clamps_and_reports_out_of_range_commands() {
    let v = ValveCmdMsg {
        volts: [12.0, -25.0, 3.0],
        enable: [true; 3],
    };
    let f = p().encode_valve_cmd(&v, 0).unwrap();
    let names: Vec<&str> = f.clamped.iter().map(|c| c.signal.as_str()).collect();
    assert_eq!(names, ["Valve_Bucket_Cmd", "Valve_Arm_Cmd"]);
    let BenchMessage::ValveCmd(got) = p().decode(&f.frame).unwrap().message else {
        panic!()
    };
    assert_eq!(got.volts, [10.0, -10.0, 3.0]);
    let m = MotionMsg {
        position: -0.01,
        velocity: 0.0,
        force: 1e9,
    };
    let f = p().encode_motion(Cylinder::Arm, &m, 0).unwrap();
    assert_eq!(f.clamped.len(), 2);
    let BenchMessage::Motion(_, got) = p().decode(&f.frame).unwrap().message else {
        panic!()
    };
    assert_eq!((got.position, got.force), (0.0, 300_000.0));
    let nan = p().encode_motion(
        Cylinder::Arm,
        &MotionMsg {
            position: f64::NAN,
            ..m
        },
        0,
    );
    assert!(matches!(nan, Err(ProtocolError::Dbc(_))), "{nan:?}");
}

// ---- E2E ------------------------------------------------------------------------------

fn with_data(frame: &CanAnyFrame, data: &[u8]) -> CanAnyFrame {
    match frame {
        CanAnyFrame::Fd(f) => {
            let mut n = CanFdFrame::new(f.id(), data).unwrap();
            n.set_brs(f.is_brs());
            CanAnyFrame::Fd(n)
        }
        _ => CanAnyFrame::Normal(CanDataFrame::new(frame.id(), data).unwrap()),
    }
}

#[test]
fn the_crc_detects_a_single_bit_flip_in_any_payload_bit() {
    let mut flips = 0;
    for kind in MessageKind::ALL {
        let enc = p().encode(&BenchMessage::sample(kind), 5).unwrap();
        let data = enc.frame.data().to_vec();
        for bit in 0..data.len() * 8 {
            let mut bad = data.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            match p().decode(&with_data(&enc.frame, &bad)) {
                Err(ProtocolError::CrcMismatch {
                    message,
                    expected,
                    actual,
                }) => {
                    assert_eq!(message, kind.dbc_name());
                    assert_eq!(actual, bad[0]);
                    assert_eq!(expected, crc8(enc.frame.id(), &bad));
                }
                other => panic!("{kind} bit {bit}: {other:?}"),
            }
            flips += 1;
        }
    }
    assert_eq!(flips, (14 * 8 + 3 + 4 + 4 + 48) * 8);
}

#[test]
fn a_payload_under_another_id_fails_its_crc() {
    // Same length, other id: the data id is in the CRC.
    let enc = p()
        .encode(
            &BenchMessage::sample(MessageKind::Motion(Cylinder::Bucket)),
            0,
        )
        .unwrap();
    let arm = p()
        .message(MessageKind::Motion(Cylinder::Arm))
        .unwrap()
        .id();
    let moved = CanAnyFrame::Normal(CanDataFrame::new(arm, enc.frame.data()).unwrap());
    assert!(matches!(
        p().decode(&moved),
        Err(ProtocolError::CrcMismatch { .. })
    ));
}

#[test]
fn alive_counters_reveal_loss_repetition_and_reordering() {
    let pr = p();
    let mut enc = Encoder::new(pr);
    let frames: Vec<CanAnyFrame> = (0..40)
        .map(|i| {
            let m = BenchMessage::Sync(can_matrix::protocol::SyncMsg {
                tick: i,
                period: 0.002,
            });
            enc.encode(&m).unwrap().frame
        })
        .collect();
    // Deliver 0..=9, lose 10..=12, then 13, repeat 13, 15, late 14, 16.
    let order: Vec<usize> = (0..=9).chain([13, 13, 15, 14, 16]).collect();
    let mut monitor = AliveMonitor::new();
    let events: Vec<AliveEvent> = order
        .iter()
        .map(|&i| monitor.observe(&pr.decode(&frames[i]).unwrap()))
        .collect();
    assert_eq!(events[0], AliveEvent::First);
    assert!(events[1..10].iter().all(|e| *e == AliveEvent::InSequence));
    assert_eq!(
        &events[10..],
        [
            AliveEvent::Lost(3),
            AliveEvent::Repeated,
            AliveEvent::Lost(1),
            AliveEvent::OutOfOrder,
            AliveEvent::InSequence
        ]
    );
    let stats = monitor.tracker(MessageKind::Sync).unwrap().stats();
    assert_eq!(
        (
            stats.received,
            stats.lost,
            stats.repeated,
            stats.out_of_order
        ),
        (15, 4, 1, 1)
    );
    // Counters wrap at 16 without an event.
    let mut t = AliveTracker::new();
    for (i, f) in frames.iter().enumerate() {
        let e = t.observe(pr.decode(f).unwrap().alive);
        assert!(!e.is_error(), "frame {i}: {e:?}");
    }
}

#[test]
fn a_lost_reference_half_is_not_paired_with_the_next_tick() {
    let pr = p();
    let mut enc = Encoder::new(pr);
    let mut asm = ReferenceAssembler::new();
    let r = |x: f64| ReferenceMsg {
        position: x,
        velocity: 0.0,
        acceleration: 0.0,
        jerk: x,
    };
    let [a0, b0] = enc.encode_reference(Cylinder::Boom, &r(0.1)).unwrap();
    asm.update(&pr.decode(&a0.frame).unwrap());
    assert!(asm.update(&pr.decode(&b0.frame).unwrap()));
    // Next tick: RefDyn lost.
    let [a1, _] = enc.encode_reference(Cylinder::Boom, &r(0.2)).unwrap();
    assert!(!asm.update(&pr.decode(&a1.frame).unwrap()));
    // Tick after: only its RefDyn arrives; it does not pair with tick 1's Ref.
    let [_, b2] = enc.encode_reference(Cylinder::Boom, &r(0.3)).unwrap();
    assert!(!asm.update(&pr.decode(&b2.frame).unwrap()));
    assert!((asm.reference(Cylinder::Boom).unwrap().position - 0.1).abs() < 1e-9);
    // Ref_All carries all three at once.
    let all = pr
        .encode_reference_all(&[r(0.4), r(0.5), r(0.6)], 0)
        .unwrap();
    assert!(asm.update(&pr.decode(&all.frame).unwrap()));
    assert!((asm.reference(Cylinder::Arm).unwrap().position - 0.5).abs() < 1e-9);
}

// ---- decode errors --------------------------------------------------------------------

#[test]
fn decode_errors_say_what_is_wrong() {
    let pr = p();
    let sid = |v: u16| Id::Standard(StandardId::new(v).unwrap());
    let motion = pr
        .encode(
            &BenchMessage::sample(MessageKind::Motion(Cylinder::Bucket)),
            0,
        )
        .unwrap();
    let ref_all = pr
        .encode(&BenchMessage::sample(MessageKind::RefAll), 0)
        .unwrap();

    let unknown = CanAnyFrame::Normal(CanDataFrame::new(sid(0x7FF), &[0; 8]).unwrap());
    assert!(matches!(pr.decode(&unknown), Err(ProtocolError::UnknownId { id }) if id == "7FF"));

    let short = CanAnyFrame::Normal(
        CanDataFrame::new(motion.frame.id(), &motion.frame.data()[..7]).unwrap(),
    );
    assert!(matches!(
        pr.decode(&short),
        Err(ProtocolError::WrongLength {
            expected: 8,
            actual: 7,
            ..
        })
    ));

    let as_fd = CanAnyFrame::Fd(CanFdFrame::new(motion.frame.id(), motion.frame.data()).unwrap());
    let e = pr.decode(&as_fd).unwrap_err();
    assert!(matches!(e, ProtocolError::WrongFormat { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("classical CAN frame but arrived as CAN FD"),
        "{e}"
    );

    let fd_short =
        CanAnyFrame::Fd(CanFdFrame::new(ref_all.frame.id(), &ref_all.frame.data()[..32]).unwrap());
    assert!(matches!(
        pr.decode(&fd_short),
        Err(ProtocolError::WrongLength {
            expected: 48,
            actual: 32,
            ..
        })
    ));

    let remote = CanAnyFrame::Remote(CanRemoteFrame::new_remote(motion.frame.id(), 8).unwrap());
    assert!(matches!(
        pr.decode(&remote),
        Err(ProtocolError::NotDataFrame { what: "remote", .. })
    ));

    // A value the DBC marks out of range, with a valid CRC: 20 V on the bucket valve.
    let def = pr.message(MessageKind::ValveCmd).unwrap();
    let mut data = pr
        .encode(&BenchMessage::sample(MessageKind::ValveCmd), 0)
        .unwrap()
        .frame
        .data()
        .to_vec();
    def.signal("Valve_Bucket_Cmd")
        .unwrap()
        .insert_bits(&mut data, 20_000)
        .unwrap();
    data[0] = crc8(def.id(), &data);
    let frame = CanAnyFrame::Normal(CanDataFrame::new(def.id(), &data).unwrap());
    match pr.decode(&frame) {
        Err(ProtocolError::OutOfRange {
            signal,
            value,
            min,
            max,
            ..
        }) => {
            assert_eq!(signal, "Valve_Bucket_Cmd");
            assert!((value - 20.0).abs() < 1e-9 && min == -10.0 && max == 10.0);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_user_dbc_rescales_the_typed_layer_and_bad_bindings_are_refused() {
    let text = can_matrix::protocol::BENCH_DBC;
    // Another force scale: the typed layer follows the DBC.
    let scaled = text.replace(
        "SG_ Bucket_Force : 48|16@1- (10,0) [-300000|300000]",
        "SG_ Bucket_Force : 48|16@1- (20,0) [-600000|600000]",
    );
    assert_ne!(scaled, text);
    let user = Protocol::parse(&scaled, "user.dbc").unwrap();
    let m = MotionMsg {
        position: 0.1,
        velocity: 0.0,
        force: 500_000.0,
    };
    let f = user.encode_motion(Cylinder::Bucket, &m, 0).unwrap();
    assert!(f.clamped.is_empty());
    let BenchMessage::Motion(_, got) = user.decode(&f.frame).unwrap().message else {
        panic!()
    };
    assert_eq!(got.force, 500_000.0);
    assert_eq!(
        p().encode_motion(Cylinder::Bucket, &m, 0)
            .unwrap()
            .clamped
            .len(),
        1
    );

    // A wider mode range lets a value through that the Rust enum does not know.
    let wide = text.replace(
        "SG_ Plant_Mode : 12|4@1+ (1,0) [0|6]",
        "SG_ Plant_Mode : 12|4@1+ (1,0) [0|15]",
    );
    let user = Protocol::parse(&wide, "wide.dbc").unwrap();
    let def = user.message(MessageKind::PlantStatus).unwrap();
    let mut data = user
        .encode(&BenchMessage::sample(MessageKind::PlantStatus), 0)
        .unwrap()
        .frame
        .data()
        .to_vec();
    def.signal("Plant_Mode")
        .unwrap()
        .insert_bits(&mut data, 9)
        .unwrap();
    data[0] = crc8(def.id(), &data);
    let frame = CanAnyFrame::Normal(CanDataFrame::new(def.id(), &data).unwrap());
    assert!(matches!(
        user.decode(&frame),
        Err(ProtocolError::InvalidEnum { value: 9, .. })
    ));

    // A renamed signal is refused at load, by name.
    let renamed = text
        .replace("SG_ Bucket_Vel :", "SG_ Bucket_Velocity :")
        .replace("CM_ SG_ 256 Bucket_Vel ", "CM_ SG_ 256 Bucket_Velocity ");
    let e = Protocol::parse(&renamed, "renamed.dbc").unwrap_err();
    assert!(matches!(e, ProtocolError::Binding { .. }), "{e}");
    assert!(e.to_string().contains("Bucket_Vel"), "{e}");
    // The CRC must be byte 0.
    let moved = text
        .replace("SG_ Sync_CRC : 0|8@1+", "SG_ Sync_CRC : 56|8@1+")
        .replace("SG_ Sync_Period : 44|20@1+", "SG_ Sync_Period : 0|8@1+");
    let e = Protocol::parse(&moved, "moved.dbc").unwrap_err();
    assert!(e.to_string().contains("byte 0"), "{e}");
    // A DBC with only some bench messages binds those.
    let only = "VERSION \"\"\n\nBO_ 16 Sync: 8 P\n SG_ Sync_CRC : 0|8@1+ (1,0) [0|255] \"\" C\n SG_ Sync_Alive : 8|4@1+ (1,0) [0|15] \"\" C\n SG_ Sync_Tick : 12|32@1+ (1,0) [0|4294967295] \"\" C\n SG_ Sync_Period : 44|20@1+ (1e-06,0) [1e-06|1.048575] \"s\" C\n";
    let user = Protocol::parse(only, "only.dbc").unwrap();
    assert_eq!(user.kinds().collect::<Vec<_>>(), [MessageKind::Sync]);
    let e = user
        .encode(&BenchMessage::sample(MessageKind::ValveCmd), 0)
        .unwrap_err();
    assert!(
        matches!(
            e,
            ProtocolError::NotInDbc {
                message: "Valve_Cmd",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn value_tables_in_the_dbc_match_the_rust_enums() {
    let check = |kind: MessageKind, signal: &str, rust: Vec<(i64, &str)>| {
        let s = sig(kind, signal);
        let mut dbc: Vec<(i64, String)> = s.value_table().to_vec();
        dbc.sort();
        let rust: Vec<(i64, String)> = rust.into_iter().map(|(v, n)| (v, n.to_string())).collect();
        assert_eq!(dbc, rust, "{signal}");
        assert_eq!(
            s.max(),
            rust.last().unwrap().0 as f64,
            "{signal}: range ends at the last value"
        );
    };
    check(
        MessageKind::PlantStatus,
        "Plant_Mode",
        PlantMode::ALL.iter().map(|m| (m.raw(), m.name())).collect(),
    );
    check(
        MessageKind::Heartbeat,
        "Ctrl_State",
        CtrlState::ALL.iter().map(|m| (m.raw(), m.name())).collect(),
    );
    check(
        MessageKind::EStopReq,
        "EStop_Source",
        EStopSource::ALL
            .iter()
            .map(|m| (m.raw(), m.name()))
            .collect(),
    );
    check(
        MessageKind::EStopReq,
        "EStop_Reason",
        EStopReason::ALL
            .iter()
            .map(|m| (m.raw(), m.name()))
            .collect(),
    );
}

// ---- bus profiles ---------------------------------------------------------------------

#[test]
fn bus_profiles_are_the_documented_frame_sets() {
    let ms = Duration::from_millis;
    let table = |profile| -> Vec<(&'static str, u32, usize, bool, Duration)> {
        p().profile(profile)
            .unwrap()
            .into_iter()
            .map(|e| {
                let Id::Standard(id) = e.id else {
                    panic!("{} extended", e.name)
                };
                (
                    e.name,
                    u32::from(id.as_raw()),
                    e.size,
                    e.is_fd && e.brs,
                    e.period,
                )
            })
            .collect()
    };
    assert_eq!(
        table(BusProfile::BucketOnly),
        [
            ("Sync", 0x010, 8, false, ms(2)),
            ("Valve_Cmd", 0x020, 8, false, ms(2)),
            ("Bucket_Motion", 0x100, 8, false, ms(2)),
            ("Bucket_Pressure", 0x101, 8, false, ms(2)),
            ("Bucket_Ref", 0x200, 8, false, ms(2)),
            ("Bucket_RefDyn", 0x201, 8, false, ms(2)),
            ("Plant_Status", 0x300, 4, false, ms(2)),
            ("Ctrl_Heartbeat", 0x380, 4, false, ms(20)),
        ]
    );
    assert_eq!(
        table(BusProfile::ThreeCylinders),
        [
            ("Sync", 0x010, 8, false, ms(2)),
            ("Valve_Cmd", 0x020, 8, false, ms(2)),
            ("Bucket_Motion", 0x100, 8, false, ms(2)),
            ("Bucket_Pressure", 0x101, 8, false, ms(2)),
            ("Arm_Motion", 0x110, 8, false, ms(2)),
            ("Arm_Pressure", 0x111, 8, false, ms(2)),
            ("Boom_Motion", 0x120, 8, false, ms(2)),
            ("Boom_Pressure", 0x121, 8, false, ms(2)),
            ("Ref_All", 0x230, 48, true, ms(2)),
            ("Plant_Status", 0x300, 4, false, ms(2)),
            ("Ctrl_Heartbeat", 0x380, 4, false, ms(20)),
        ]
    );
    // Representative frames for a wire model: one per entry, decodable.
    for profile in BusProfile::ALL {
        let frames = p().profile_frames(profile).unwrap();
        assert_eq!(frames.len(), p().profile(profile).unwrap().len());
        for (f, _) in &frames {
            p().decode(f).unwrap();
        }
    }
    assert_eq!(p().bitrates(), (1_000_000, 4_000_000));
}

/// The documented hand figures (no stuff bits, and worst-case stuffing) follow from
/// the profile tables; this keeps the docs and the DBC comment honest. The exact,
/// content-dependent figure is the wire model's.
#[test]
fn documented_bus_load_figures_follow_from_the_profiles() {
    let (nominal, data) = p().bitrates();
    let load = |profile, worst: bool| -> f64 {
        let mut busy = 0.0;
        for e in p().profile(profile).unwrap() {
            let n = e.size as f64;
            let t = if e.is_fd {
                let crc = if e.size <= 16 { 17.0 } else { 21.0 };
                let fsb = if e.size <= 16 { 6.0 } else { 7.0 };
                let mut arb = 29.0;
                let mut dat = 1.0 + 4.0 + 8.0 * n + 4.0 + crc + fsb + 1.0;
                if worst {
                    let stuff = ((22.0 + 8.0 * n - 1.0) / 4.0).floor();
                    arb += 4.0;
                    dat += stuff - 4.0;
                }
                arb / nominal as f64 + dat / if e.brs { data as f64 } else { nominal as f64 }
            } else {
                let mut bits = 47.0 + 8.0 * n;
                if worst {
                    bits += ((34.0 + 8.0 * n - 1.0) / 4.0).floor();
                }
                bits / nominal as f64
            };
            busy += t / e.period.as_secs_f64();
        }
        100.0 * busy
    };
    let r = |x: f64| (x * 10.0).round() / 10.0;
    assert_eq!(r(load(BusProfile::BucketOnly, false)), 37.6);
    assert_eq!(r(load(BusProfile::BucketOnly, true)), 45.7);
    assert_eq!(r(load(BusProfile::ThreeCylinders, false)), 55.5);
    assert_eq!(r(load(BusProfile::ThreeCylinders, true)), 67.4);
    let comment = p().dbc().comment().unwrap();
    for figure in ["37.6 %", "45.7 %", "55.5 %", "67.4 %"] {
        assert!(comment.contains(figure), "DBC comment lacks {figure}");
    }
}

// ---- cantools -------------------------------------------------------------------------

#[test]
fn bench_frames_decode_the_same_in_cantools() {
    let pr = p();
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    let mut enc = Encoder::new(pr);
    let mut frames = Vec::new();
    for round in 0..12 {
        for kind in MessageKind::ALL {
            let m = if round == 0 {
                BenchMessage::sample(kind)
            } else {
                random_message(kind, &mut rng)
            };
            frames.push(enc.encode(&m).unwrap().frame);
        }
    }
    let dir = std::env::temp_dir().join(format!("bench_can_cantools_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log_path = dir.join("bench.log");
    let log: String = frames
        .iter()
        .enumerate()
        .map(|(i, f)| candump_line(1_700_000_000_000_100 + 100 * i as u64, "vcan0", f) + "\n")
        .collect();
    std::fs::write(&log_path, &log).unwrap();
    let out = run_cantools_check(&bench_dbc_path(), &log_path);
    let _ = std::fs::remove_dir_all(&dir);

    // The DBC reads the same in both tools.
    let dbc = Dbc::from_file(bench_dbc_path()).unwrap();
    let msgs = out["messages"].as_array().unwrap();
    assert_eq!(msgs.len(), dbc.messages().len());
    for (m, py) in dbc.messages().iter().zip(msgs) {
        let Id::Standard(id) = m.id() else { panic!() };
        assert_eq!(py["name"], m.name());
        assert_eq!(py["id"].as_u64(), Some(u64::from(id.as_raw())));
        assert_eq!(py["length"].as_u64(), Some(m.size() as u64));
        assert_eq!(py["is_fd"].as_bool(), Some(m.is_fd()), "{}", m.name());
        assert_eq!(
            py["cycle_time"].as_u64(),
            m.cycle_time().map(|d| d.as_millis() as u64)
        );
        assert_eq!(py["has_comment"], true);
        let sigs = py["signals"].as_array().unwrap();
        assert_eq!(sigs.len(), m.signals().len());
        for (s, ps) in m.signals().iter().zip(sigs) {
            assert_eq!(ps["name"], s.name());
            assert_eq!(ps["start"].as_u64(), Some(u64::from(s.start_bit())));
            assert_eq!(ps["length"].as_u64(), Some(u64::from(s.size())));
            assert_eq!(ps["byte_order"], "little_endian");
            assert_eq!(ps["is_signed"].as_bool(), Some(s.is_signed()));
            assert_eq!(ps["scale"].as_f64(), Some(s.factor()), "{}", s.name());
            assert_eq!(ps["offset"].as_f64(), Some(s.offset()));
            assert_eq!(ps["minimum"].as_f64(), Some(s.min()), "{}", s.name());
            assert_eq!(ps["maximum"].as_f64(), Some(s.max()), "{}", s.name());
            assert_eq!(ps["unit"], s.unit());
            assert_eq!(ps["has_comment"], true);
        }
    }

    // Every frame decodes to the same values, and passes the Python CRC check.
    let decoded = out["frames"].as_array().unwrap();
    assert_eq!(decoded.len(), frames.len());
    for (frame, py) in frames.iter().zip(decoded) {
        let def = dbc.message_by_id(frame.id()).unwrap();
        assert_eq!(py["crc_ok"], true, "{}: Python's CRC disagrees", def.name());
        assert_eq!(py["is_fd"].as_bool(), Some(def.is_fd()));
        assert_eq!(py["brs"].as_bool(), Some(def.brs()));
        super::dbc::compare_with_cantools(def, frame.data(), py);
        // And the typed layer agrees with the generic codec it sits on.
        let typed = pr.decode(frame).unwrap();
        assert_eq!(typed.kind().dbc_name(), def.name());
        assert_eq!(generic_values(frame).len(), def.signals().len());
    }
}
