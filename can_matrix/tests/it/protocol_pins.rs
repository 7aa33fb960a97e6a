//! The typed bench layer's outputs pinned to the bit: the frames an [`Encoder`] sends
//! for every message (sample content, counters, shared reference counters, clamping),
//! what they decode to, and the text of every binding and decoding error. A
//! restructuring of the protocol module must leave every line here unchanged.

use bench_can::frame;
use bench_can::log::format_frame;
use bench_can::{CanAnyFrame, CanDataFrame, CanFdFrame, CanRemoteFrame, EmbeddedFrame};
use can_matrix::protocol::{
    AliveMonitor, BENCH_DBC, BenchMessage, BusProfile, Cylinder, Encoder, MessageKind, MotionMsg,
    Protocol, ReferenceAssembler, ReferenceMsg, ValveCmdMsg, crc8,
};

/// Compares line by line, so that a failure names the first line that moved.
fn assert_lines(actual: &[String], expected: &str) {
    let expected: Vec<&str> = expected.lines().collect();
    for (i, (a, e)) in actual.iter().zip(&expected).enumerate() {
        assert_eq!(a, e, "line {}", i + 1);
    }
    assert_eq!(
        actual.len(),
        expected.len(),
        "line count; actual:\n{}",
        actual.join("\n")
    );
}

fn p() -> &'static Protocol {
    Protocol::bench()
}

/// Two rounds of every message through one encoder, then two classical references per
/// cylinder, then a clamped command: the frames in candump syntax with their counter.
fn encoder_frames() -> Vec<(CanAnyFrame, String)> {
    let mut enc = Encoder::new(p());
    let mut out = Vec::new();
    let mut push = |f: can_matrix::protocol::EncodedFrame| {
        let line = format!(
            "{} {} alive {} clamped {:?}",
            f.kind,
            format_frame(&f.frame),
            f.alive,
            f.clamped
        );
        out.push((f.frame, line));
    };
    for _ in 0..2 {
        for kind in MessageKind::ALL {
            push(enc.encode(&BenchMessage::sample(kind)).unwrap());
        }
    }
    for round in 0..2 {
        for c in Cylinder::ALL {
            let r = ReferenceMsg {
                position: 0.3 + 0.01 * round as f64,
                velocity: -0.02,
                acceleration: 1.5,
                jerk: -7.25,
            };
            let [a, b] = enc.encode_reference(c, &r).unwrap();
            push(a);
            push(b);
        }
    }
    push(
        enc.encode(&BenchMessage::ValveCmd(ValveCmdMsg {
            volts: [12.0, -25.0, 3.0],
            enable: [true, false, true],
        }))
        .unwrap(),
    );
    push(
        enc.encode(&BenchMessage::Motion(
            Cylinder::Arm,
            MotionMsg {
                position: -0.01,
                velocity: 0.0,
                force: 1e9,
            },
        ))
        .unwrap(),
    );
    out
}

#[test]
fn encoded_frames_are_pinned_to_the_bit() {
    let lines: Vec<String> = encoder_frames().into_iter().map(|(_, l)| l).collect();
    assert_lines(&lines, ENCODED);
}

#[test]
fn decoded_frames_are_pinned_to_the_bit() {
    let mut monitor = AliveMonitor::new();
    let mut asm = ReferenceAssembler::new();
    let mut lines = Vec::new();
    for (f, _) in encoder_frames() {
        let d = p().decode(&f).unwrap();
        let event = monitor.observe(&d);
        let complete = asm.update(&d);
        lines.push(format!("{:?} {event:?} {complete}", d));
    }
    for c in Cylinder::ALL {
        lines.push(format!("{c}: {:?}", asm.reference(c)));
    }
    for kind in [MessageKind::Sync, MessageKind::Ref(Cylinder::Arm)] {
        let s = monitor.tracker(kind).unwrap().stats();
        lines.push(format!("{kind}: {s:?}"));
    }
    for profile in BusProfile::ALL {
        for (f, period) in p().profile_frames(profile).unwrap() {
            lines.push(format!("{profile:?} {} {period:?}", format_frame(&f)));
        }
    }
    assert_lines(&lines, DECODED);
}

fn with_crc(id: bench_can::Id, mut data: Vec<u8>) -> CanAnyFrame {
    data[0] = crc8(id, &data);
    CanAnyFrame::Normal(CanDataFrame::new(id, &data).unwrap())
}

#[test]
fn error_texts_are_pinned() {
    let pr = p();
    let mut lines = Vec::new();
    let mut err = |what: &str, e: can_matrix::protocol::ProtocolError| {
        // One entry a line: a DBC syntax error quotes its line under the message.
        lines.extend(format!("{what}: {e}").lines().map(str::to_string));
    };
    let sample = |kind| pr.encode(&BenchMessage::sample(kind), 5).unwrap().frame;
    let motion = sample(MessageKind::Motion(Cylinder::Bucket));
    let ref_all = sample(MessageKind::RefAll);

    // Decoding, in the order of the checks.
    let unknown = frame::build(0x7AB, &[0; 8], false, 0).unwrap();
    err("unknown", pr.decode(&unknown).unwrap_err());
    let ext = frame::build(0x1234_5678 | frame::EFF_FLAG, &[0; 8], false, 0).unwrap();
    err("extended", pr.decode(&ext).unwrap_err());
    let remote = CanAnyFrame::Remote(CanRemoteFrame::new_remote(motion.id(), 8).unwrap());
    err("remote", pr.decode(&remote).unwrap_err());
    let error = frame::build(frame::ERR_FLAG | 0x4, &[0; 8], false, 0).unwrap();
    err("error", pr.decode(&error).unwrap_err());
    let as_fd = CanAnyFrame::Fd(CanFdFrame::new(motion.id(), motion.data()).unwrap());
    err("as fd", pr.decode(&as_fd).unwrap_err());
    let as_classical =
        CanAnyFrame::Normal(CanDataFrame::new(ref_all.id(), &ref_all.data()[..8]).unwrap());
    err("as classical", pr.decode(&as_classical).unwrap_err());
    let short = CanAnyFrame::Normal(CanDataFrame::new(motion.id(), &motion.data()[..6]).unwrap());
    err("short", pr.decode(&short).unwrap_err());
    let fd_short = CanAnyFrame::Fd(CanFdFrame::new(ref_all.id(), &ref_all.data()[..32]).unwrap());
    err("fd short", pr.decode(&fd_short).unwrap_err());
    let mut flipped = motion.data().to_vec();
    flipped[3] ^= 0x10;
    let flipped = CanAnyFrame::Normal(CanDataFrame::new(motion.id(), &flipped).unwrap());
    err("crc", pr.decode(&flipped).unwrap_err());
    let def = pr.message(MessageKind::ValveCmd).unwrap();
    let mut data = sample(MessageKind::ValveCmd).data().to_vec();
    let s = def.signal("Valve_Arm_Cmd").unwrap();
    // -20 V: the raw word is 16-bit two's complement.
    s.insert_bits(&mut data, (-20_000i64 as u64) & 0xFFFF)
        .unwrap();
    err("range", pr.decode(&with_crc(def.id(), data)).unwrap_err());
    let def = pr.message(MessageKind::Heartbeat).unwrap();
    let mut data = sample(MessageKind::Heartbeat).data().to_vec();
    def.signal("Ctrl_State")
        .unwrap()
        .insert_bits(&mut data, 7)
        .unwrap();
    err(
        "heartbeat range",
        pr.decode(&with_crc(def.id(), data)).unwrap_err(),
    );

    // Values a wider DBC lets through but the Rust types cannot hold.
    let wide = BENCH_DBC
        .replace(
            "SG_ Plant_Mode : 12|4@1+ (1,0) [0|6]",
            "SG_ Plant_Mode : 12|4@1+ (1,0) [0|15]",
        )
        .replace(
            "SG_ EStop_Reason : 16|8@1+ (1,0) [0|5]",
            "SG_ EStop_Reason : 16|8@1+ (1,0) [0|255]",
        );
    let user = Protocol::parse(&wide, "wide.dbc").unwrap();
    for (kind, signal, raw) in [
        (MessageKind::PlantStatus, "Plant_Mode", 9),
        (MessageKind::EStopReq, "EStop_Reason", 200),
    ] {
        let def = user.message(kind).unwrap();
        let mut data = user
            .encode(&BenchMessage::sample(kind), 0)
            .unwrap()
            .frame
            .data()
            .to_vec();
        def.signal(signal)
            .unwrap()
            .insert_bits(&mut data, raw)
            .unwrap();
        err("enum", user.decode(&with_crc(def.id(), data)).unwrap_err());
    }

    // Encoding.
    let nan = BenchMessage::Motion(
        Cylinder::Boom,
        MotionMsg {
            position: f64::NAN,
            ..MotionMsg::default()
        },
    );
    err("nan", pr.encode(&nan, 0).unwrap_err());
    let only = "VERSION \"\"\n\nBO_ 16 Sync: 8 P\n SG_ Sync_CRC : 0|8@1+ (1,0) [0|255] \"\" C\n SG_ Sync_Alive : 8|4@1+ (1,0) [0|15] \"\" C\n SG_ Sync_Tick : 12|32@1+ (1,0) [0|4294967295] \"\" C\n SG_ Sync_Period : 44|20@1+ (1e-06,0) [1e-06|1.048575] \"s\" C\n";
    let user = Protocol::parse(only, "only.dbc").unwrap();
    err(
        "not in dbc",
        user.encode(&BenchMessage::sample(MessageKind::ValveCmd), 0)
            .unwrap_err(),
    );
    let mut enc = Encoder::new(&user);
    err(
        "encoder not in dbc",
        enc.encode(&BenchMessage::sample(MessageKind::Heartbeat))
            .unwrap_err(),
    );
    err(
        "reference not in dbc",
        enc.encode_reference(Cylinder::Bucket, &ReferenceMsg::default())
            .unwrap_err(),
    );
    let counters = format!(
        "counters after failures: {} {} {}",
        enc.next_alive(MessageKind::Heartbeat),
        enc.next_alive(MessageKind::Ref(Cylinder::Bucket)),
        enc.next_alive(MessageKind::RefDyn(Cylinder::Bucket)),
    );

    // Binding.
    let bad = |from: &str, to: &str| {
        let text = BENCH_DBC.replace(from, to);
        assert_ne!(text, BENCH_DBC, "{from}");
        Protocol::parse(&text, "user.dbc").unwrap_err()
    };
    // A signal renamed everywhere the DBC names it (its definition and its comment).
    let renamed = |message_id: u32, from: &str, to: &str| {
        let text = BENCH_DBC
            .replace(&format!("SG_ {from} :"), &format!("SG_ {to} :"))
            .replace(
                &format!("CM_ SG_ {message_id} {from} "),
                &format!("CM_ SG_ {message_id} {to} "),
            );
        Protocol::parse(&text, "user.dbc").unwrap_err()
    };
    err("renamed", renamed(256, "Bucket_Vel", "Bucket_Velocity"));
    err("crc signal", renamed(16, "Sync_CRC", "Sync_Crc"));
    err("alive signal", renamed(16, "Sync_Alive", "Sync_Live"));
    err(
        "crc position",
        bad("SG_ Sync_CRC : 0|8@1+ (1,0)", "SG_ Sync_CRC : 0|8@1+ (2,0)"),
    );
    err(
        "alive width",
        bad("SG_ Sync_Alive : 8|4@1+", "SG_ Sync_Alive : 8|3@1+"),
    );
    err(
        "no cycle time",
        bad(
            "BA_ \"GenMsgCycleTime\" BO_ 16 2;",
            "BA_ \"GenMsgCycleTime\" BO_ 16 0;",
        ),
    );
    err(
        "no bench messages",
        Protocol::parse("VERSION \"\"\n\nBO_ 1 Other: 8 P\n", "other.dbc").unwrap_err(),
    );
    err(
        "parse",
        Protocol::parse("VERSION \"\"\n\nBO_ x", "broken.dbc").unwrap_err(),
    );
    lines.push(counters);
    assert_lines(&lines, ERRORS);
}

// What the code gave before the protocol module was split; regenerate only for an
// intended change of the wire format, and say so in the commit.
const ENCODED: &str = include_str!("pins/encoded.txt");
const DECODED: &str = include_str!("pins/decoded.txt");
const ERRORS: &str = include_str!("pins/errors.txt");
