//! Bus faults over the in-process virtual bus under virtual time: each kind shows its
//! effect and its events, only inside its window, the same way for the same seed.
//!
//! The rig is what the harness does: a `Host` on virtual time (the plant's side, wrapped
//! in a `FaultyBus`) and a `Client` (the controller's side) in the same thread. Ticks are
//! 1 ms of virtual time. Frames carry a sequence number and a CRC-8 over it, as bench
//! frames do.

use std::time::Duration;

use bench_can::faults::Direction as Side;
use bench_can::faults::{FaultEvent, FaultKind, FaultPlan, FaultyBus};
use bench_can::virtual_bus::{Client, Host, HostConfig, fresh_name};
use bench_can::{BusError, BusState, CanAnyFrame, CanBus, Received, frame};

const MS: u64 = 1_000_000;
/// Sent around the faults (or outside every fault's ids) to mark the end of a batch.
const SENTINEL: u32 = 0x7FF;
const CRC8: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);

/// A bench-like frame: byte 0 is the CRC-8 of bytes 1..8, which hold `seq`.
fn data(id: u32, seq: u64) -> CanAnyFrame {
    let mut p = [0u8; 8];
    p[1..].copy_from_slice(&seq.to_le_bytes()[..7]);
    p[0] = CRC8.checksum(&p[1..]);
    frame::build(id, &p, false, 0).unwrap()
}

fn seq(f: &CanAnyFrame) -> u64 {
    let mut b = [0u8; 8];
    b[..7].copy_from_slice(&frame::payload(f)[1..8]);
    u64::from_le_bytes(b)
}

fn crc_ok(f: &CanAnyFrame) -> bool {
    let p = frame::payload(f);
    CRC8.checksum(&p[1..]) == p[0]
}

fn id(r: &Received) -> u32 {
    frame::raw_id(&r.frame)
}

struct Rig {
    bus: FaultyBus<Host>,
    client: Client,
}

impl Rig {
    fn new(plan: &str) -> Rig {
        let plan: FaultPlan = toml::from_str(plan).unwrap_or_else(|e| panic!("plan: {e}"));
        let name = fresh_name("faults");
        let mut host = Host::bind(
            &name,
            HostConfig {
                virtual_time: true,
                ..HostConfig::default()
            },
        )
        .unwrap();
        let client = Client::connect(&name).unwrap();
        assert!(host.wait_for_participants(1, Duration::from_secs(5)));
        Rig {
            bus: FaultyBus::new(host, plan),
            client,
        }
    }

    fn at(&mut self, ms: u64) {
        self.bus.inner_mut().set_virtual_time(ms * MS);
    }

    /// Tick `t` from `from` to `to` (ms): set the clock, send `frames(t)` through the
    /// faults, pump. Returns the send results.
    fn send_ticks(
        &mut self,
        ticks: std::ops::Range<u64>,
        frames: impl Fn(u64) -> Vec<CanAnyFrame>,
    ) -> Vec<(u64, Result<(), BusError>)> {
        let mut results = Vec::new();
        for t in ticks {
            self.at(t);
            for f in frames(t) {
                results.push((t, self.bus.send(&f)));
            }
            self.bus.pump();
        }
        results
    }

    /// What the controller side got: everything up to a sentinel sent around the faults.
    fn client_frames(&mut self) -> Vec<Received> {
        self.bus.inner_mut().send(&data(SENTINEL, 0)).unwrap();
        let mut out = Vec::new();
        loop {
            let r = self
                .client
                .recv_timeout(Duration::from_secs(5))
                .unwrap()
                .expect("sentinel arrives");
            if id(&r) == SENTINEL {
                return out;
            }
            out.push(r);
        }
    }

    /// At tick `t`, the controller sends `frames` and a sentinel; the harness side
    /// receives through the faults until the sentinel (or a quiet 200 ms).
    fn recv_tick(&mut self, t: u64, frames: &[CanAnyFrame]) -> Vec<Received> {
        self.at(t);
        for f in frames {
            self.client.send(f).unwrap();
        }
        self.client.send(&data(SENTINEL, t)).unwrap();
        let mut out = Vec::new();
        while let Some(r) = self.bus.recv_timeout(Duration::from_millis(200)).unwrap() {
            if id(&r) == SENTINEL {
                break;
            }
            out.push(r);
        }
        out
    }

    fn events(&mut self) -> Vec<FaultEvent> {
        self.bus.take_events()
    }
}

fn in_window(e: &FaultEvent, from_ms: u64, to_ms: u64) -> bool {
    (from_ms * MS..to_ms * MS).contains(&e.at.0)
}

#[test]
fn drop_every_nth_acts_on_matching_ids_inside_the_window_only() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "drop", every = 3, ids = "0x180/0x7F0", start_s = 0.010, end_s = 0.040 }]"#,
    );
    rig.send_ticks(0..60, |t| vec![data(0x181, t), data(0x200, t)]);
    let got = rig.client_frames();
    let seqs = |i: u32| {
        got.iter()
            .filter(|r| id(r) == i)
            .map(|r| seq(&r.frame))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        seqs(0x200),
        (0..60).collect::<Vec<_>>(),
        "other ids untouched"
    );
    // Matching frames 3, 6, 9 ... of the window [10, 40) are the ticks 12, 15, ... 39.
    let dropped: Vec<u64> = (10..40).filter(|t| (t - 10 + 1) % 3 == 0).collect();
    let expected: Vec<u64> = (0..60).filter(|t| !dropped.contains(t)).collect();
    assert_eq!(seqs(0x181), expected);
    let events = rig.events();
    assert_eq!(events.len(), dropped.len());
    for (e, t) in events.iter().zip(&dropped) {
        assert_eq!(
            (e.kind, e.direction, e.id, e.at.0, e.fault),
            (FaultKind::Drop, Some(Side::Send), Some(0x181), t * MS, 0)
        );
        assert!(e.detail.contains("every 3"), "{e}");
    }
}

#[test]
fn drop_by_probability_on_the_receive_side() {
    let mut rig = Rig::new(
        r#"seed = 11
           faults = [{ kind = "drop", probability = 0.5, ids = "0x180", direction = "recv", start_s = 0.005, end_s = 0.085 }]"#,
    );
    let mut got = Vec::new();
    for t in 0..100 {
        got.extend(rig.recv_tick(t, &[data(0x180, t), data(0x181, t)]));
    }
    let events = rig.events();
    let lost: Vec<u64> = (0..100)
        .filter(|t| !got.iter().any(|r| id(r) == 0x180 && seq(&r.frame) == *t))
        .collect();
    assert!(
        (20..=60).contains(&lost.len()),
        "about half of 80 frames lost: {}",
        lost.len()
    );
    assert!(
        lost.iter().all(|t| (5..85).contains(t)),
        "only inside the window: {lost:?}"
    );
    assert_eq!(
        got.iter().filter(|r| id(r) == 0x181).count(),
        100,
        "0x181 does not match the exact id 0x180"
    );
    assert_eq!(events.iter().map(|e| e.at.0 / MS).collect::<Vec<_>>(), lost);
    assert!(
        events
            .iter()
            .all(|e| e.direction == Some(Side::Recv) && e.id == Some(0x180))
    );
}

#[test]
fn delay_with_jitter_holds_frames_until_their_release_time() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "delay", delay_s = 0.005, jitter_s = 0.002, ids = "0x180", start_s = 0.010, end_s = 0.020 }]"#,
    );
    rig.send_ticks(0..40, |t| vec![data(0x180, t)]);
    let got = rig.client_frames();
    assert_eq!(got.len(), 40, "nothing lost");
    let events = rig.events();
    assert_eq!(events.len(), 10);
    for r in &got {
        let sent = seq(&r.frame);
        let late_ms = r.timestamp.0 / MS - sent;
        if (10..20).contains(&sent) {
            // Released on the first tick at or after send + 5 ms + jitter (0..=2 ms).
            assert!(
                (5..=7).contains(&late_ms),
                "frame {sent} arrived {late_ms} ms late"
            );
        } else {
            assert_eq!(late_ms, 0, "frame {sent} outside the window is not delayed");
        }
    }
    for e in &events {
        assert_eq!((e.kind, e.id), (FaultKind::Delay, Some(0x180)));
        assert!(in_window(e, 10, 20) && e.detail.starts_with("held "), "{e}");
    }
    // Jitter reorders some frames among themselves, and the seed decides which.
    let order: Vec<u64> = got.iter().map(|r| seq(&r.frame)).collect();
    assert_ne!(
        order,
        (0..40).collect::<Vec<_>>(),
        "with jitter some delayed frames overtake others"
    );
}

#[test]
fn delay_on_the_receive_side_stamps_the_release_time() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "delay", delay_s = 0.003, ids = "0x100/0x700", direction = "recv" }]"#,
    );
    let mut got = Vec::new();
    for t in 0..10 {
        got.extend(rig.recv_tick(t, &[data(0x123, t)]));
    }
    // Frame t (sent at t ms) is released at t + 3 ms: ticks 3..9 deliver frames 0..6.
    assert_eq!(
        got.iter().map(|r| seq(&r.frame)).collect::<Vec<_>>(),
        (0..7).collect::<Vec<_>>()
    );
    for r in &got {
        assert_eq!(r.timestamp.0, (seq(&r.frame) + 3) * MS);
    }
    assert_eq!(rig.bus.held(), 3);
    assert_eq!(rig.events().len(), 10);
}

#[test]
fn duplicate_delivers_extra_copies() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "duplicate", copies = 2, ids = "0x180", start_s = 0.003, end_s = 0.006 }]"#,
    );
    rig.send_ticks(0..10, |t| vec![data(0x180, t), data(0x190, t)]);
    let got = rig.client_frames();
    let seqs: Vec<u64> = got
        .iter()
        .filter(|r| id(r) == 0x180)
        .map(|r| seq(&r.frame))
        .collect();
    assert_eq!(seqs, [0, 1, 2, 3, 3, 3, 4, 4, 4, 5, 5, 5, 6, 7, 8, 9]);
    assert_eq!(got.iter().filter(|r| id(r) == 0x190).count(), 10);
    let events = rig.events();
    assert_eq!(
        events.iter().map(|e| e.at.0 / MS).collect::<Vec<_>>(),
        [3, 4, 5]
    );
    assert!(
        events
            .iter()
            .all(|e| e.kind == FaultKind::Duplicate && e.detail == "2 extra copies")
    );
}

#[test]
fn reorder_swaps_a_frame_with_the_next_one() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "reorder", ids = "0x180", start_s = 0.002, end_s = 0.004 }]"#,
    );
    rig.send_ticks(0..6, |t| vec![data(0x180, t), data(0x200, t)]);
    let got = rig.client_frames();
    let order: Vec<(u32, u64)> = got.iter().map(|r| (id(r), seq(&r.frame))).collect();
    assert_eq!(
        order,
        [
            (0x180, 0),
            (0x200, 0),
            (0x180, 1),
            (0x200, 1),
            (0x200, 2),
            (0x180, 2),
            (0x200, 3),
            (0x180, 3),
            (0x180, 4),
            (0x200, 4),
            (0x180, 5),
            (0x200, 5),
        ]
    );
    let events = rig.events();
    assert_eq!(
        events
            .iter()
            .map(|e| (e.at.0 / MS, e.id))
            .collect::<Vec<_>>(),
        [(2, Some(0x180)), (3, Some(0x180))]
    );

    // On the receive side too; a held frame with no successor goes when the window closes.
    let mut rig = Rig::new(
        r#"faults = [{ kind = "reorder", ids = "0x180", direction = "recv", end_s = 0.002 }]"#,
    );
    let tick0 = rig.recv_tick(0, &[data(0x180, 0), data(0x181, 0)]);
    assert_eq!(tick0.iter().map(id).collect::<Vec<_>>(), [0x181, 0x180]);
    rig.at(1);
    rig.client.send(&data(0x180, 1)).unwrap();
    assert!(
        rig.bus
            .recv_timeout(Duration::from_millis(50))
            .unwrap()
            .is_none(),
        "held, nothing after it"
    );
    assert_eq!(rig.bus.held(), 1);
    let tick2 = rig.recv_tick(2, &[]);
    assert_eq!(
        tick2.iter().map(|r| seq(&r.frame)).collect::<Vec<_>>(),
        [1],
        "released as the window closed"
    );
    assert_eq!(rig.events().len(), 2);
}

#[test]
fn corrupt_flips_payload_bits_and_leaves_the_crc_stale() {
    let mut rig = Rig::new(
        r#"seed = 3
           faults = [{ kind = "corrupt", bits = 2, probability = 0.3, ids = "0x180", start_s = 0.010, end_s = 0.090 }]"#,
    );
    rig.send_ticks(0..100, |t| vec![data(0x180, t)]);
    let got = rig.client_frames();
    assert_eq!(got.len(), 100);
    let events = rig.events();
    assert!(
        (10..=40).contains(&events.len()),
        "about 30% of 80: {}",
        events.len()
    );
    let corrupted: Vec<u64> = events.iter().map(|e| e.at.0 / MS).collect();
    for (t, r) in got.iter().enumerate() {
        let t = t as u64;
        let original = data(0x180, t);
        let diff: u32 = frame::payload(&r.frame)
            .iter()
            .zip(frame::payload(&original))
            .map(|(a, b)| (a ^ b).count_ones())
            .sum();
        if corrupted.contains(&t) {
            assert_eq!(diff, 2, "frame {t}: exactly two bits flipped");
            assert!(
                !crc_ok(&r.frame),
                "frame {t}: the receiver's CRC check catches it"
            );
        } else {
            assert_eq!(r.frame, original, "frame {t} untouched");
            assert!(crc_ok(&r.frame));
        }
    }
    assert!(
        events
            .iter()
            .all(|e| in_window(e, 10, 90) && e.detail.starts_with("bits "))
    );
}

#[test]
fn freeze_repeats_the_last_payload_before_the_window() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "freeze", ids = ["0x180", "0x181"], start_s = 0.005, end_s = 0.010 }]"#,
    );
    rig.send_ticks(0..15, |t| {
        vec![data(0x180, t), data(0x181, 100 + t), data(0x200, t)]
    });
    let got = rig.client_frames();
    let seqs = |i: u32| {
        got.iter()
            .filter(|r| id(r) == i)
            .map(|r| seq(&r.frame))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        seqs(0x180),
        [0, 1, 2, 3, 4, 4, 4, 4, 4, 4, 10, 11, 12, 13, 14]
    );
    assert_eq!(
        seqs(0x181),
        [
            100, 101, 102, 103, 104, 104, 104, 104, 104, 104, 110, 111, 112, 113, 114
        ]
    );
    assert_eq!(seqs(0x200), (0..15).collect::<Vec<_>>());
    let events = rig.events();
    assert_eq!(events.len(), 10);
    assert!(events.iter().all(|e| e.kind == FaultKind::Freeze
        && in_window(e, 5, 10)
        && e.detail.contains("repeated")));
}

#[test]
fn silence_makes_one_sender_vanish() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "silence", ids = "0x300/0x7F0", start_s = 0.002, end_s = 0.005 }]"#,
    );
    rig.send_ticks(0..8, |t| {
        vec![data(0x301, t), data(0x30F, t), data(0x310, t)]
    });
    let got = rig.client_frames();
    let seqs = |i: u32| {
        got.iter()
            .filter(|r| id(r) == i)
            .map(|r| seq(&r.frame))
            .collect::<Vec<_>>()
    };
    assert_eq!(seqs(0x301), [0, 1, 5, 6, 7]);
    assert_eq!(seqs(0x30F), [0, 1, 5, 6, 7]);
    assert_eq!(seqs(0x310), (0..8).collect::<Vec<_>>());
    let events = rig.events();
    assert_eq!(events.len(), 6);
    assert!(
        events
            .iter()
            .all(|e| e.kind == FaultKind::Silence && e.detail == "silenced" && in_window(e, 2, 5))
    );
}

#[test]
fn flood_injects_a_babbling_node_at_its_rate_in_bus_time() {
    let mut rig = Rig::new(
        r#"faults = [{ kind = "flood", frame = "000#FFFFFFFFFFFFFFFF", rate_hz = 2000, start_s = 0.010, end_s = 0.020 }]"#,
    );
    rig.send_ticks(0..30, |t| vec![data(0x180, t)]);
    let got = rig.client_frames();
    let flood: Vec<&Received> = got.iter().filter(|r| id(r) == 0).collect();
    assert_eq!(flood.len(), 20, "2 kHz for 10 ms");
    assert!(flood.iter().all(|r| frame::payload(&r.frame) == [0xFF; 8]));
    assert_eq!(got.iter().filter(|r| id(r) == 0x180).count(), 30);
    let events = rig.events();
    let at: Vec<u64> = events.iter().map(|e| e.at.0).collect();
    assert_eq!(
        at,
        (0..20).map(|k| 10 * MS + k * 500_000).collect::<Vec<_>>(),
        "scheduled every 0.5 ms"
    );
    assert!(
        events
            .iter()
            .all(|e| e.kind == FaultKind::Flood && e.id == Some(0))
    );
    // The babbler takes the wire: while it floods, the bench frame waits behind it.
    let bench_delay = |t: u64| {
        got.iter()
            .find(|r| id(r) == 0x180 && seq(&r.frame) == t)
            .unwrap()
            .timestamp
            .0
            - t * MS
    };
    assert!(
        bench_delay(15) > bench_delay(5),
        "{} vs {}",
        bench_delay(15),
        bench_delay(5)
    );
}

#[test]
fn bus_off_fails_sends_loses_frames_and_recovers() {
    let mut rig = Rig::new(r#"faults = [{ kind = "bus_off", start_s = 0.003, end_s = 0.006 }]"#);
    let mut states = Vec::new();
    let mut results = Vec::new();
    let mut received = Vec::new();
    for t in 0..9 {
        rig.at(t);
        states.push(rig.bus.state());
        results.push(rig.bus.send(&data(0x180, t)));
        received.push(rig.recv_tick(t, &[data(0x190, t)]).len());
    }
    use BusState::*;
    assert_eq!(
        states,
        [
            ErrorActive,
            ErrorActive,
            ErrorActive,
            BusOff,
            BusOff,
            BusOff,
            ErrorActive,
            ErrorActive,
            ErrorActive
        ]
    );
    for (t, r) in results.iter().enumerate() {
        match r {
            Err(BusError::BusOff { .. }) => assert!((3..6).contains(&t), "tick {t}"),
            Ok(()) => assert!(!(3..6).contains(&t), "tick {t}"),
            Err(e) => panic!("tick {t}: {e}"),
        }
    }
    assert_eq!(
        received,
        [1, 1, 1, 0, 0, 0, 1, 1, 1],
        "nothing received while bus-off"
    );
    let got = rig.client_frames();
    assert_eq!(
        got.iter().map(|r| seq(&r.frame)).collect::<Vec<_>>(),
        [0, 1, 2, 6, 7, 8]
    );
    let events = rig.events();
    let summary: Vec<(u64, Option<Side>, &str)> = events
        .iter()
        .map(|e| (e.at.0 / MS, e.direction, e.detail.as_str()))
        .collect();
    assert_eq!(
        summary[0],
        (3, None, "node bus-off: sends fail, nothing received")
    );
    assert_eq!(
        summary[1],
        (3, Some(Side::Send), "send refused: node bus-off")
    );
    assert_eq!(
        summary.last().unwrap(),
        &(6, None, "node recovered: error-active")
    );
    let lost = summary
        .iter()
        .filter(|s| s.2 == "frame lost: node bus-off")
        .count();
    assert_eq!(lost, 6, "three ticks of a frame and a sentinel");
    assert!(events.iter().all(|e| e.kind == FaultKind::BusOff));
}

/// Everything random at once, on both sides, run twice: the same seed gives the same
/// frames (payloads and timestamps) and events, bit for bit; another seed does not.
#[test]
fn same_seed_same_faults_and_frames_bit_for_bit() {
    let run = |seed: u64| {
        let mut rig = Rig::new(&format!(
            r#"seed = {seed}
               faults = [
                 {{ kind = "drop", probability = 0.2, ids = "0x100/0x700", direction = "both" }},
                 {{ kind = "delay", delay_s = 0.001, jitter_s = 0.003, probability = 0.3, direction = "both", ids = "0x100/0x700" }},
                 {{ kind = "duplicate", probability = 0.1, ids = "0x100/0x700" }},
                 {{ kind = "corrupt", bits = 3, probability = 0.2, direction = "both", ids = "0x100/0x700" }},
                 {{ kind = "reorder", probability = 0.1, ids = "0x100/0x700", direction = "recv" }},
                 {{ kind = "flood", frame = "050#01", rate_hz = 700, start_s = 0.02, end_s = 0.03 }},
               ]"#
        ));
        let mut received = Vec::new();
        for t in 0..60 {
            rig.send_ticks(t..t + 1, |t| vec![data(0x110, t), data(0x120, t)]);
            received.extend(rig.recv_tick(t, &[data(0x130, t), data(0x140, t)]));
        }
        rig.send_ticks(100..101, |_| vec![]);
        received.extend(rig.recv_tick(101, &[]));
        let sent = rig.client_frames();
        (rig.events(), received, sent)
    };
    let (ea, ra, sa) = run(42);
    let (eb, rb, sb) = run(42);
    assert!(ea.len() > 40, "the plan does things: {} events", ea.len());
    assert_eq!(ea, eb, "same events");
    assert_eq!(ra, rb, "same frames received, same timestamps");
    assert_eq!(sa, sb, "same frames on the wire, same timestamps");
    let (ec, _, _) = run(43);
    assert_ne!(ea, ec, "another seed, other faults");
}

#[test]
fn invalid_specs_are_typed_errors_naming_the_field() {
    let cases: &[(&str, &str)] = &[
        (
            r#"{ kind = "drop", probability = 1.5 }"#,
            "probability = 1.5: must be between 0 and 1",
        ),
        (
            r#"{ kind = "drop", probability = -0.1 }"#,
            "probability = -0.1",
        ),
        (
            r#"{ kind = "drop", every = 2, start_s = 2.0, end_s = 1.0 }"#,
            "end_s = 1 is not after start_s = 2",
        ),
        (
            r#"{ kind = "drop", every = 2, start_s = -1.0 }"#,
            "start_s = -1: must be a finite number of seconds",
        ),
        (
            r#"{ kind = "drop", every = 2, ids = "0x180/0xFFFF" }"#,
            "ids = \"0x180/0xFFFF\": mask 0xFFFF has bits outside a standard id",
        ),
        (
            r#"{ kind = "drop", every = 2, ids = "0xZZ" }"#,
            "ids = \"0xZZ\": id \"0xZZ\" is not a hex number",
        ),
        (
            r#"{ kind = "drop", every = 2, ids = "0x20000000" }"#,
            "id 0x20000000 is over 29 bits",
        ),
        (
            r#"{ kind = "drop", every = 2, ids = "/0x7F0" }"#,
            "missing id",
        ),
        (
            r#"{ kind = "drop" }"#,
            "kind = \"drop\" needs probability or every",
        ),
        (
            r#"{ kind = "drop", every = 0 }"#,
            "every: must be 1 or more",
        ),
        (r#"{ kind = "delay" }"#, "kind = \"delay\" needs delay_s"),
        (
            r#"{ kind = "delay", delay_s = 0.01, bits = 3 }"#,
            "bits does not apply to kind = \"delay\"",
        ),
        (
            r#"{ kind = "silence", direction = "recv" }"#,
            "direction does not apply to kind = \"silence\"",
        ),
        (
            r#"{ kind = "flood", rate_hz = 0 }"#,
            "rate_hz: 0: must be above 0",
        ),
        (
            r#"{ kind = "flood", rate_hz = 10, frame = "123#ABC" }"#,
            "frame: \"123#ABC\": data \"ABC\": odd number of hex digits",
        ),
        (
            r#"{ kind = "corrupt", bits = 0 }"#,
            "bits: 0: must be 1 to 512",
        ),
        (
            r#"{ kind = "corrupt", bits = 513 }"#,
            "bits: 513: must be 1 to 512",
        ),
        (
            r#"{ kind = "duplicate", copies = 0 }"#,
            "copies: 0: must be 1 to 100",
        ),
        (
            r#"{ kind = "duplicate", copies = 101 }"#,
            "copies: 101: must be 1 to 100",
        ),
        (
            r#"{ kind = "drop", every = 2, probabilty = 0.5 }"#,
            "unknown field `probabilty`",
        ),
        (r#"{ kind = "explode" }"#, "unknown variant `explode`"),
    ];
    for (spec, msg) in cases {
        let text = format!("faults = [{spec}]");
        let e = toml::from_str::<FaultPlan>(&text)
            .expect_err(spec)
            .to_string();
        assert!(e.contains(msg), "{spec}\n  gave: {e}\n  want: {msg}");
    }
    // The typed error, through the programmatic path.
    use bench_can::faults::{FaultSpec, FaultSpecError};
    let spec = FaultSpec {
        probability: Some(2.0),
        ..FaultSpec::new(FaultKind::Drop)
    };
    assert_eq!(
        spec.validate().unwrap_err(),
        FaultSpecError::Probability(2.0)
    );
    let e = FaultPlan::new(0, [FaultSpec::new(FaultKind::Flood)]).unwrap_err();
    assert_eq!((e.index, e.kind), (0, FaultKind::Flood));
    assert_eq!(
        e.to_string(),
        "fault 0 (flood): kind = \"flood\" needs rate_hz"
    );
}

#[test]
fn the_brief_example_spec_parses() {
    let plan: FaultPlan = toml::from_str(
        r#"faults = [{ kind = "drop", probability = 0.05, ids = "0x180/0x7F0", start_s = 1.0, end_s = 2.0 }]"#,
    )
    .unwrap();
    let f = &plan.faults[0];
    assert_eq!(f.kind(), FaultKind::Drop);
    assert_eq!(
        (f.window.start_ns, f.window.end_ns),
        (1_000_000_000, Some(2_000_000_000))
    );
    assert!(f.ids.matches(&data(0x18F, 0)) && !f.ids.matches(&data(0x190, 0)));
    assert!(
        !f.ids
            .matches(&frame::build(0x180 | frame::EFF_FLAG, &[], false, 0).unwrap()),
        "standard spec, extended frame"
    );
}

/// The decorator over a `Box<dyn CanBus>` from the registry, on a wall-clock bus served
/// by a broker thread: windows count from the origin set at the start.
#[test]
fn wraps_a_boxed_bus_on_the_wall_clock() {
    let (_broker, name) = crate::common::served_bus("faults-box");
    let spec = format!("virtual:{name}");
    let mut rx = bench_can::open(&spec).unwrap();
    rx.set_recv_own(false).unwrap(); // joined before anything is sent
    let plan: FaultPlan =
        toml::from_str(r#"faults = [{ kind = "drop", every = 2, end_s = 60.0 }]"#).unwrap();
    let mut tx: FaultyBus<Box<dyn CanBus>> = FaultyBus::new(bench_can::open(&spec).unwrap(), plan);
    tx.set_origin(tx.now());
    for t in 0..10 {
        tx.send(&data(0x123, t)).unwrap();
    }
    tx.inner_mut().send(&data(SENTINEL, 0)).unwrap();
    let mut got = Vec::new();
    loop {
        let r = rx
            .recv_timeout(Duration::from_secs(5))
            .unwrap()
            .expect("sentinel arrives");
        if id(&r) == SENTINEL {
            break;
        }
        got.push(seq(&r.frame));
    }
    assert_eq!(got, [0, 2, 4, 6, 8]);
    assert_eq!(tx.take_events().len(), 5);
    assert_eq!(tx.name(), spec);
    assert_eq!(tx.state(), BusState::ErrorActive);
}
