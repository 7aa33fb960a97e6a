//! The interaction layer: the bench binding's frames bit-identical to the typed bench
//! protocol's, what is received decoded and checked, and the send schedule by send type
//! and cycle time.

use std::time::Duration;

use can_matrix::binding::{Binding, BindingFile};
use can_matrix::dbc::Dbc;
use can_matrix::interaction::{self, RxError, RxEvent, RxMonitor, TxSchedule};
use can_matrix::protocol::{
    BenchMessage, Cylinder, Encoder, MotionMsg, PlantFaults, PlantMode, PlantStatusMsg,
    PressureMsg, Protocol, ReferenceMsg, SyncMsg, ValveCmdMsg,
};

fn bench() -> Binding {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap();
    let text = std::fs::read_to_string(root.join("fixtures/bindings/bench.toml")).unwrap();
    let file: BindingFile = toml::from_str(&text).unwrap();
    Binding::resolve(
        &file,
        Dbc::from_file(root.join("fixtures/bench.dbc")).unwrap(),
    )
    .unwrap()
}

fn tx_index(b: &Binding, name: &str) -> usize {
    b.tx.iter()
        .position(|m| b.tx_def(m).name() == name)
        .unwrap()
}

/// The values of message `name`'s bound signals from a port -> value table.
fn values(b: &Binding, name: &str, port: impl Fn(&str) -> f64) -> Vec<f64> {
    b.tx[tx_index(b, name)]
        .signals
        .iter()
        .map(|s| port(&s.port))
        .collect()
}

fn frame_of(b: &Binding, s: &mut TxSchedule, name: &str, v: &[f64], tick: u64) -> Vec<u8> {
    let i = tx_index(b, name);
    let m = &b.tx[i];
    let counter = s.next_counter(i, m, tick);
    let f = interaction::encode(b, m, v, counter).unwrap();
    bench_can::frame::payload(&f.frame).to_vec()
}

#[test]
fn the_bench_binding_sends_the_typed_protocols_bytes() {
    let b = bench();
    let mut sched = TxSchedule::new(&b);
    let protocol = Protocol::bench();
    let mut enc = Encoder::new(protocol);
    for tick in 0..40u64 {
        let t = tick as f64 * 0.002;
        let typed = |m: &BenchMessage, enc: &mut Encoder| {
            bench_can::frame::payload(&enc.encode(m).unwrap().frame).to_vec()
        };
        // Sync.
        let sync = typed(
            &BenchMessage::Sync(SyncMsg {
                tick: tick as u32,
                period: 0.002,
            }),
            &mut enc,
        );
        let v = values(&b, "Sync", |p| match p {
            "tick.count" => tick as f64,
            "tick.period" => 0.002,
            _ => panic!("{p}"),
        });
        assert_eq!(
            frame_of(&b, &mut sched, "Sync", &v, tick),
            sync,
            "Sync {tick}"
        );
        // Plant_Status with a mode from the value table.
        let estop = tick > 30;
        let status = PlantStatusMsg {
            mode: if estop {
                PlantMode::EStop
            } else {
                PlantMode::Running
            },
            faults: PlantFaults {
                sensor: tick % 3 == 0,
                ctrl_crc: tick % 5 == 0,
                ..PlantFaults::default()
            },
            safe_state: estop,
            estop,
        };
        let typed_status = typed(&BenchMessage::PlantStatus(status), &mut enc);
        let status_msg = &b.tx[tx_index(&b, "Plant_Status")];
        let v: Vec<f64> = status_msg
            .signals
            .iter()
            .map(|s| match s.port.as_str() {
                "status.mode" => s
                    .state_raw(if estop { "estop" } else { "running" })
                    .unwrap() as f64,
                "status.fault.sensor" => f64::from(u8::from(tick % 3 == 0)),
                "status.fault.ctrl_crc" => f64::from(u8::from(tick % 5 == 0)),
                "status.safe_state" | "status.estop" => f64::from(u8::from(estop)),
                _ => 0.0,
            })
            .collect();
        assert_eq!(
            frame_of(&b, &mut sched, "Plant_Status", &v, tick),
            typed_status
        );
        // Sensors, values in and out of range (clamped alike).
        let pos = 0.05 + 0.3 * (t * 3.0).sin().abs();
        let motion = MotionMsg {
            position: pos,
            velocity: -0.2 + t,
            force: 1234.5 * (tick as f64 - 20.0),
        };
        let typed_motion = typed(&BenchMessage::Motion(Cylinder::Bucket, motion), &mut enc);
        let v = values(&b, "Bucket_Motion", |p| match p {
            "bucket.position" => motion.position,
            "bucket.velocity" => motion.velocity,
            "bucket.load_force" => motion.force,
            _ => panic!("{p}"),
        });
        assert_eq!(
            frame_of(&b, &mut sched, "Bucket_Motion", &v, tick),
            typed_motion
        );
        let pressure = PressureMsg {
            cap: 1e5 * tick as f64,
            rod: 5e7,
            spool: -0.3,
        };
        let typed_p = typed(
            &BenchMessage::Pressure(Cylinder::Bucket, pressure),
            &mut enc,
        );
        let v = values(&b, "Bucket_Pressure", |p| match p {
            "bucket.pressure_cap" => pressure.cap,
            "bucket.pressure_rod" => pressure.rod,
            "bucket.spool_position" => pressure.spool,
            _ => panic!("{p}"),
        });
        assert_eq!(
            frame_of(&b, &mut sched, "Bucket_Pressure", &v, tick),
            typed_p
        );
        // The two halves of a reference, one shared counter.
        let r = ReferenceMsg {
            position: pos,
            velocity: 0.1,
            acceleration: -2.5,
            jerk: 40.0,
        };
        let [h1, h2] = enc.encode_reference(Cylinder::Bucket, &r).unwrap();
        let reference = |p: &str| match p.rsplit('.').next().unwrap() {
            "position" => r.position,
            "velocity" => r.velocity,
            "acceleration" => r.acceleration,
            "jerk" => r.jerk,
            other => panic!("{other}"),
        };
        let v1 = values(&b, "Bucket_Ref", reference);
        let v2 = values(&b, "Bucket_RefDyn", reference);
        assert_eq!(
            frame_of(&b, &mut sched, "Bucket_Ref", &v1, tick),
            bench_can::frame::payload(&h1.frame)
        );
        assert_eq!(
            frame_of(&b, &mut sched, "Bucket_RefDyn", &v2, tick),
            bench_can::frame::payload(&h2.frame)
        );
        // The CAN FD frame of all three references.
        let typed_all = enc.encode(&BenchMessage::RefAll([r; 3])).unwrap();
        let v = values(&b, "Ref_All", reference);
        let i = tx_index(&b, "Ref_All");
        let c = sched.next_counter(i, &b.tx[i], tick);
        let all = interaction::encode(&b, &b.tx[i], &v, c).unwrap().frame;
        assert_eq!(all, typed_all.frame, "Ref_All {tick}");
    }
}

#[test]
fn received_frames_are_decoded_and_bad_ones_named() {
    let b = bench();
    let protocol = Protocol::bench();
    let mut enc = Encoder::new(protocol);
    let valve =
        b.rx.iter()
            .position(|m| b.rx_def(m).name() == "Valve_Cmd")
            .unwrap();
    let mut monitor = RxMonitor::new(&b);
    for k in 0..5u64 {
        let cmd = ValveCmdMsg {
            volts: [1.5, -2.25, 9.999],
            enable: [true, false, true],
        };
        let f = enc.encode(&BenchMessage::ValveCmd(cmd)).unwrap().frame;
        let rx = interaction::decode(&b, &f).unwrap();
        assert_eq!(rx.message, valve);
        let got: Vec<(String, f64)> = b.rx[valve]
            .signals
            .iter()
            .zip(&rx.values)
            .map(|(s, v)| (s.port.clone(), v.unwrap()))
            .collect();
        assert_eq!(
            got,
            [
                ("arm.valve_command".to_string(), 0.0),
                ("boom.valve_command".to_string(), 9.999),
                ("bucket.valve_command".to_string(), 1.5),
            ]
        );
        assert_eq!(rx.checked.counter, Some(k));
        assert!(
            monitor
                .observe(valve, &rx.checked, Duration::from_millis(2 * k))
                .is_empty()
        );
    }
    // A counter gap is an event; a lost frame counted.
    enc.encode(&BenchMessage::ValveCmd(ValveCmdMsg::default()))
        .unwrap();
    let f = enc
        .encode(&BenchMessage::ValveCmd(ValveCmdMsg::default()))
        .unwrap()
        .frame;
    let rx = interaction::decode(&b, &f).unwrap();
    let events = monitor.observe(valve, &rx.checked, Duration::from_millis(12));
    assert!(matches!(events[..], [RxEvent::Counter(_)]), "{events:?}");
    assert_eq!(monitor.counts(valve).lost, 1);
    // A flipped bit fails the CRC; a plant message, an unknown id, a short frame.
    let mut data = bench_can::frame::payload(&f).to_vec();
    data[3] ^= 1;
    let bad = bench_can::frame::build(0x020, &data, false, 0).unwrap();
    assert!(matches!(
        interaction::decode(&b, &bad),
        Err(RxError::Crc { .. })
    ));
    let sync = enc
        .encode(&BenchMessage::Sync(SyncMsg {
            tick: 1,
            period: 0.002,
        }))
        .unwrap()
        .frame;
    assert!(matches!(
        interaction::decode(&b, &sync),
        Err(RxError::Unexpected { .. })
    ));
    let unknown = bench_can::frame::build(0x7AB, &[1, 2], false, 0).unwrap();
    assert!(matches!(
        interaction::decode(&b, &unknown),
        Err(RxError::UnknownId { .. })
    ));
    let short = bench_can::frame::build(0x020, &data[..4], false, 0).unwrap();
    assert_eq!(
        interaction::decode(&b, &short).unwrap_err().to_string(),
        "frame 020 (Valve_Cmd): 4 bytes, the DBC says 8"
    );
    // Silence past the timeout (3 cycles of 20 ms for the heartbeat) makes it stale.
    let hb =
        b.rx.iter()
            .position(|m| b.rx_def(m).name() == "Ctrl_Heartbeat")
            .unwrap();
    let stale = monitor.timeouts(&b, Duration::from_millis(61), Duration::ZERO);
    assert!(stale.contains(&hb), "{stale:?}");
    assert!(monitor.is_stale(hb));
    assert!(
        monitor
            .timeouts(&b, Duration::from_millis(90), Duration::ZERO)
            .is_empty(),
        "once"
    );
}

const TIMED: &str = "VERSION \"\"\n\nBU_: Plant\n\n\
BO_ 1 Fast: 1 Plant\n SG_ A : 0|8@1+ (1,0) [0|255] \"\" Plant\n\n\
BO_ 2 Slow: 1 Plant\n SG_ B : 0|8@1+ (1,0) [0|255] \"\" Plant\n\n\
BO_ 3 Change: 1 Plant\n SG_ C : 0|8@1+ (1,0) [0|255] \"\" Plant\n\n\
BO_ 4 Req: 1 Plant\n SG_ D : 0|8@1+ (1,0) [0|255] \"\" Plant\n\n\
BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\n\
BA_DEF_ BO_ \"GenMsgStartDelayTime\" INT 0 65535;\n\
BA_DEF_ BO_ \"GenMsgDelayTime\" INT 0 65535;\n\
BA_DEF_ BO_ \"GenMsgSendType\" ENUM \"Cyclic\",\"OnChange\",\"CyclicIfActive\";\n\
BA_DEF_DEF_ \"GenMsgCycleTime\" 0;\n\
BA_DEF_DEF_ \"GenMsgStartDelayTime\" 0;\n\
BA_DEF_DEF_ \"GenMsgDelayTime\" 0;\n\
BA_DEF_DEF_ \"GenMsgSendType\" \"Cyclic\";\n\
BA_ \"GenMsgCycleTime\" BO_ 1 2;\n\
BA_ \"GenMsgCycleTime\" BO_ 2 10;\n\
BA_ \"GenMsgStartDelayTime\" BO_ 2 4;\n\
BA_ \"GenMsgSendType\" BO_ 3 1;\n\
BA_ \"GenMsgDelayTime\" BO_ 3 6;\n\
BA_ \"GenMsgSendType\" BO_ 4 2;\n\
BA_ \"GenMsgCycleTime\" BO_ 4 10;\n";

#[test]
fn messages_go_by_their_send_type_and_cycle_time() {
    let file: BindingFile = toml::from_str(
        "dbc = \"t.dbc\"\n\
         [[tx]]\nmessage = \"Fast\"\n[tx.signals]\nA = \"x\"\n\
         [[tx]]\nmessage = \"Slow\"\n[tx.signals]\nB = \"x\"\n\
         [[tx]]\nmessage = \"Change\"\n[tx.signals]\nC = \"x\"\n\
         [[tx]]\nmessage = \"Req\"\n[tx.signals]\nD = \"x\"\n",
    )
    .unwrap();
    let b = Binding::resolve(&file, Dbc::parse(TIMED, "t.dbc").unwrap()).unwrap();
    let mut s = TxSchedule::new(&b);
    let mut sent: Vec<Vec<u64>> = vec![Vec::new(); 4];
    for tick in 0..30u64 {
        let now = Duration::from_millis(2 * tick);
        // C changes at ticks 5, 6 and 12; D is active from tick 8 to 18.
        let c = [0.0, 1.0, 2.0, 3.0]
            [usize::from(tick >= 5) + usize::from(tick >= 6) + usize::from(tick >= 12)];
        let d = if (8..18).contains(&tick) { 1.0 } else { 0.0 };
        for (m, v) in [1.0, 1.0, c, d].iter().enumerate() {
            if s.due(m, &b.tx[m], now, &[*v]) {
                sent[m].push(tick);
            }
        }
    }
    assert_eq!(
        sent[0],
        (0..30).collect::<Vec<_>>(),
        "Fast: every 2 ms tick"
    );
    assert_eq!(
        sent[1],
        [2, 7, 12, 17, 22, 27],
        "Slow: every 10 ms from 4 ms"
    );
    // On change, but no closer than 6 ms (3 ticks): the change at tick 6 waits for 8.
    assert_eq!(sent[2], [0, 5, 8, 12], "Change");
    assert_eq!(sent[3], [8, 13], "Req: every 10 ms while active");
}
