//! The SocketCAN backend against a real kernel: `vcan` interfaces.
//!
//! The build and CI machines have no CAN in their kernel, so these tests run inside the
//! microVM (`tests/microvm/run.sh`), which boots Debian's kernel with the can, can-raw,
//! can-dev and vcan modules, creates `vcan0` (classical MTU) and `vcan1` (`mtu 72`,
//! CAN FD), and runs this binary with `HIL_VCAN_TESTS=1 -- --test-threads=1 vcan::`.
//!
//! Without `HIL_VCAN_TESTS` every test here returns at once with a note (the normal
//! `cargo test` run; `socketcan.rs` checks the no-CAN error there). With it set, a
//! missing interface is a failure, not a skip.
//!
//! Interfaces: `VCAN_IFACE` (default `vcan0`, classical) and `VCAN_FD_IFACE` (default
//! `vcan1`, FD MTU). The tests assume they are the only traffic on those interfaces
//! (`--test-threads=1`, nothing else running), and they avoid sleeping to prove that
//! a frame did *not* arrive: a frame that must be dropped is followed by a sentinel
//! frame that must arrive, and the kernel delivers one socket's frames in order.

use std::time::{Duration, Instant};

use bench_can::frame::{self, EFF_FLAG, RTR_FLAG};
use bench_can::{
    BusError, CanAnyFrame, CanBus, CanFilter, FilterSet, OpenError, Received, Timestamp, open,
};

/// How long an expected frame may take (an emulated CPU is slow, but vcan is not a wire).
const ARRIVAL: Duration = Duration::from_secs(2);

/// The sentinel id used to prove that nothing else is queued in front of it.
const SENTINEL: u32 = 0x7FF;

/// The interfaces under test, or `None` (with a note) when `HIL_VCAN_TESTS` is unset.
struct Ifaces {
    classic: String,
    fd: String,
}

fn ifaces(test: &str) -> Option<Ifaces> {
    if std::env::var_os("HIL_VCAN_TESTS").is_none() {
        eprintln!(
            "note: vcan::{test} skipped: HIL_VCAN_TESTS is unset (it needs a kernel with vcan; \
             tests/microvm/run.sh runs it in a VM)"
        );
        return None;
    }
    let env = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.to_string());
    Some(Ifaces {
        classic: env("VCAN_IFACE", "vcan0"),
        fd: env("VCAN_FD_IFACE", "vcan1"),
    })
}

fn bus(iface: &str) -> Box<dyn CanBus> {
    let spec = format!("socketcan:{iface}");
    open(&spec).unwrap_or_else(|e| panic!("HIL_VCAN_TESTS is set but {spec} does not open: {e}"))
}

fn classic(id_word: u32, data: &[u8]) -> CanAnyFrame {
    frame::build(id_word, data, false, 0).expect("valid classical frame")
}

fn fd(id_word: u32, data: &[u8], flags: u8) -> CanAnyFrame {
    frame::build(id_word, data, true, flags).expect("valid FD frame")
}

/// What a frame is on the wire, for comparison: id word, length field, payload, and for
/// FD frames BRS/ESI (the kernel may add its own FDF marker to the flags byte).
fn key(f: &CanAnyFrame) -> (u32, usize, Vec<u8>, Option<(bool, bool)>) {
    let fdflags = match f {
        CanAnyFrame::Fd(f) => Some((f.is_brs(), f.is_esi())),
        _ => None,
    };
    (
        frame::id_word(f),
        frame::len_field(f),
        frame::payload(f).to_vec(),
        fdflags,
    )
}

fn recv_one(bus: &mut dyn CanBus, what: &str) -> Received {
    match bus.recv_timeout(ARRIVAL) {
        Ok(Some(r)) => r,
        Ok(None) => panic!("{}: no frame within {ARRIVAL:?} ({what})", bus.name()),
        Err(e) => panic!("{}: recv failed ({what}): {e}", bus.name()),
    }
}

/// Receives until the sentinel arrives; returns what came before it.
fn recv_until_sentinel(bus: &mut dyn CanBus) -> Vec<CanAnyFrame> {
    let mut got = Vec::new();
    loop {
        let r = recv_one(bus, "waiting for the sentinel");
        if frame::id_word(&r.frame) == SENTINEL {
            return got;
        }
        got.push(r.frame);
        assert!(got.len() < 1000, "sentinel never came");
    }
}

/// Reads whatever is already queued, so a test starts from an empty socket.
fn drain(bus: &mut dyn CanBus) {
    while let Ok(Some(_)) = bus.try_recv() {}
}

fn ids(frames: &[CanAnyFrame]) -> Vec<String> {
    frames
        .iter()
        .map(|f| format!("{:08X}", frame::id_word(f)))
        .collect()
}

#[test]
fn frames_sent_on_one_bus_arrive_on_another_unchanged_and_in_order() {
    let Some(i) = ifaces("frames_sent_on_one_bus_arrive_on_another_unchanged_and_in_order") else {
        return;
    };
    let mut a = bus(&i.classic);
    let mut b = bus(&i.classic);
    assert_eq!(a.name(), format!("socketcan:{}", i.classic));
    let sent = vec![
        classic(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]),
        classic(0x000, &[]),
        classic(0x7FE, &[1, 2, 3, 4, 5, 6, 7, 8]),
        classic(0x1ABC_DE0F | EFF_FLAG, &[0x55]),
        classic(0x321 | RTR_FLAG, &[0; 4]),
        classic(0x0000_0001 | EFF_FLAG | RTR_FLAG, &[]),
    ];
    for f in &sent {
        a.send(f).expect("send on vcan");
    }
    // A burst larger than one tick of the bench protocol, back to back.
    let burst: Vec<CanAnyFrame> = (0..100u32)
        .map(|n| classic(0x100 + (n % 16), &n.to_le_bytes()))
        .collect();
    for f in &burst {
        a.send(f).expect("send burst on vcan");
    }
    for (n, want) in sent.iter().chain(&burst).enumerate() {
        let r = recv_one(b.as_mut(), &format!("frame {n}"));
        assert_eq!(key(&r.frame), key(want), "frame {n}");
        assert!(!r.own, "frame {n} from another socket is flagged own");
    }
    // The sender does not get its own frames by default (SocketCAN's default).
    b.send(&classic(SENTINEL, &[])).unwrap();
    assert_eq!(
        ids(&recv_until_sentinel(a.as_mut())),
        Vec::<String>::new(),
        "own frames echoed with receive-own-messages off"
    );
}

/// The kernel's CAN_RAW_FILTER decisions must equal bench_can's `FilterSet::accepts`,
/// which the virtual bus applies in user space: one semantics on both backends.
#[test]
fn kernel_filters_agree_with_the_virtual_bus_filter_semantics() {
    let Some(i) = ifaces("kernel_filters_agree_with_the_virtual_bus_filter_semantics") else {
        return;
    };
    let mut a = bus(&i.classic);
    let mut b = bus(&i.classic);
    let frames = vec![
        classic(0x123, &[1]),
        classic(0x124, &[2]),
        classic(0x12F, &[3]),
        classic(0x200, &[4]),
        classic(0x123 | RTR_FLAG, &[0; 2]),
        classic(0x123 | EFF_FLAG, &[5]),
        classic(0x1234_5678 | EFF_FLAG, &[6]),
        classic(0x000, &[7]),
    ];
    let sff_exact_data = CanFilter::new(0x123, frame::SFF_MASK | EFF_FLAG | RTR_FLAG);
    let cases: Vec<(&str, Vec<CanFilter>, Vec<u32>)> = vec![
        (
            "exact standard 0x123",
            vec![CanFilter::standard(0x123)],
            vec![0x123, 0x123 | RTR_FLAG],
        ),
        (
            "exact standard 0x123, data frames only",
            vec![sff_exact_data],
            vec![0x123],
        ),
        (
            "exact extended 0x12345678",
            vec![CanFilter::extended(0x1234_5678)],
            vec![0x1234_5678 | EFF_FLAG],
        ),
        (
            "two filters OR-ed",
            vec![CanFilter::standard(0x124), CanFilter::standard(0x200)],
            vec![0x124, 0x200],
        ),
        (
            "range 0x120..0x12F",
            vec![CanFilter::new(0x120, 0x7F0)],
            vec![0x123, 0x124, 0x12F, 0x123 | RTR_FLAG, 0x123 | EFF_FLAG],
        ),
        (
            "inverted 0x120..0x12F",
            vec![CanFilter::new_inverted(0x120, 0x7F0)],
            vec![0x200, 0x1234_5678 | EFF_FLAG, 0x000],
        ),
        (
            "inverted exact standard 0x123",
            vec![CanFilter::new_inverted(0x123, frame::SFF_MASK | EFF_FLAG)],
            vec![
                0x124,
                0x12F,
                0x200,
                0x123 | EFF_FLAG,
                0x1234_5678 | EFF_FLAG,
                0x000,
            ],
        ),
        (
            "accept all",
            vec![CanFilter::accept_all()],
            frames.iter().map(frame::id_word).collect(),
        ),
    ];
    for (what, filters, want_ids) in cases {
        // The sentinel gets a filter of its own; with an empty list, it is the only one.
        let mut with_sentinel = filters.clone();
        with_sentinel.push(CanFilter::new(
            SENTINEL,
            frame::SFF_MASK | EFF_FLAG | RTR_FLAG,
        ));
        b.set_filters(&with_sentinel).expect("set_filters");
        drain(b.as_mut());
        for f in &frames {
            a.send(f).unwrap();
        }
        a.send(&classic(SENTINEL, &[])).unwrap();
        let got = recv_until_sentinel(b.as_mut());
        let got_ids: Vec<u32> = got.iter().map(frame::id_word).collect();
        assert_eq!(got_ids, want_ids, "kernel filter '{what}'");
        let user_space = FilterSet {
            filters,
            error_mask: 0,
        };
        let model: Vec<u32> = frames
            .iter()
            .filter(|f| user_space.accepts(f))
            .map(frame::id_word)
            .collect();
        assert_eq!(
            model, got_ids,
            "FilterSet::accepts disagrees with the kernel for '{what}'"
        );
    }
    // An empty list receives nothing (set_filter_drop_all). No sentinel can pass it, so a
    // third socket that accepts everything sees the sentinel: the kernel hands a frame to
    // every socket in one pass, so by then the frames before it reached `b` or were dropped.
    let mut c = bus(&i.classic);
    b.set_filters(&[]).expect("set_filters(&[])");
    drain(b.as_mut());
    for f in &frames {
        a.send(f).unwrap();
    }
    a.send(&classic(SENTINEL, &[])).unwrap();
    assert_eq!(recv_until_sentinel(c.as_mut()).len(), frames.len());
    let leaked: Vec<u32> = std::iter::from_fn(|| b.try_recv().ok().flatten())
        .map(|r| frame::id_word(&r.frame))
        .collect();
    assert!(
        leaked.is_empty(),
        "an empty filter list let through {leaked:08X?}"
    );
    assert!(
        !FilterSet {
            filters: vec![],
            error_mask: 0
        }
        .accepts(&frames[0])
    );
}

#[test]
fn receive_own_messages_switches_the_echo_on_and_off() {
    let Some(i) = ifaces("receive_own_messages_switches_the_echo_on_and_off") else {
        return;
    };
    let mut a = bus(&i.classic);
    let mut b = bus(&i.classic);
    a.set_recv_own(true).expect("set_recv_own(true)");
    let f = classic(0x555, &[0xAA; 3]);
    a.send(&f).unwrap();
    let echo = recv_one(a.as_mut(), "own frame with receive-own on");
    assert_eq!(key(&echo.frame), key(&f));
    let other = recv_one(b.as_mut(), "the same frame on the other socket");
    assert_eq!(key(&other.frame), key(&f));
    assert!(!other.own);

    a.set_recv_own(false).expect("set_recv_own(false)");
    a.send(&classic(0x556, &[1])).unwrap();
    assert_eq!(
        frame::id_word(&recv_one(b.as_mut(), "second frame").frame),
        0x556
    );
    b.send(&classic(SENTINEL, &[])).unwrap();
    assert_eq!(
        ids(&recv_until_sentinel(a.as_mut())),
        Vec::<String>::new(),
        "own frame echoed after receive-own was switched off"
    );
}

/// `Received::own` is "the frame is this participant's own" (SocketCAN's MSG_CONFIRM):
/// the backend reads the message flags with `recvmsg`. It used to report `false` always,
/// which made `hil bus send socketcan:...` wait for an echo it never recognised.
#[test]
fn own_frames_echoed_by_the_kernel_are_flagged_own() {
    let Some(i) = ifaces("own_frames_echoed_by_the_kernel_are_flagged_own") else {
        return;
    };
    let mut a = bus(&i.classic);
    a.set_recv_own(true).unwrap();
    a.send(&classic(0x555, &[1])).unwrap();
    assert!(
        recv_one(a.as_mut(), "own echo").own,
        "own echo not flagged own"
    );
}

#[test]
fn kernel_timestamps_increase_and_follow_the_wall_clock() {
    let Some(i) = ifaces("kernel_timestamps_increase_and_follow_the_wall_clock") else {
        return;
    };
    let mut a = bus(&i.classic);
    let mut b = bus(&i.classic);
    // Kernel and user space read the same CLOCK_REALTIME; allow for its granularity.
    let slack = 2_000_000u64; // 2 ms in ns
    let before = Timestamp::wall_now();
    let mut stamps = Vec::new();
    for n in 0..20u8 {
        a.send(&classic(0x300, &[n])).unwrap();
        let r = recv_one(b.as_mut(), "timestamped frame");
        stamps.push(r.timestamp);
        std::thread::sleep(Duration::from_millis(1));
    }
    let after = Timestamp::wall_now();
    for w in stamps.windows(2) {
        assert!(
            w[1] > w[0],
            "timestamps not increasing: {} then {}",
            w[0],
            w[1]
        );
    }
    assert!(
        stamps[0].0 + slack >= before.0 && stamps[19].0 <= after.0 + slack,
        "timestamps {}..{} outside the wall-clock window {before}..{after}",
        stamps[0],
        stamps[19]
    );
    // The stamp is taken when the kernel received the frame, not when we read it.
    let hold = Duration::from_millis(300);
    a.send(&classic(0x301, &[])).unwrap();
    let sent_at = Timestamp::wall_now();
    std::thread::sleep(hold);
    let r = recv_one(b.as_mut(), "held frame");
    let read_at = Timestamp::wall_now();
    assert!(
        r.timestamp.0 <= sent_at.0 + slack,
        "timestamp {} is later than the send ({sent_at}): taken at read time?",
        r.timestamp
    );
    assert!(
        read_at.0 - r.timestamp.0 >= hold.as_nanos() as u64 - slack,
        "frame held {hold:?} in the socket, but stamped {} before the read",
        read_at.0 - r.timestamp.0
    );
    // The bus clock is the wall clock on SocketCAN.
    let now = b.now();
    assert!(now >= r.timestamp && now.0 <= Timestamp::wall_now().0 + slack);
}

#[test]
fn fd_frames_pass_on_an_fd_mtu_interface() {
    let Some(i) = ifaces("fd_frames_pass_on_an_fd_mtu_interface") else {
        return;
    };
    let mut a = bus(&i.fd);
    let mut b = bus(&i.fd);
    let data48: Vec<u8> = (0..48).collect();
    let data64: Vec<u8> = (0..64).map(|n| 0xFF - n).collect();
    let sent = vec![
        fd(0x230, &data48, 1),                   // Ref_All's shape: 48 bytes, BRS
        fd(0x231, &data64, 0),                   // 64 bytes, no BRS
        fd(0x1000_0001 | EFF_FLAG, &[9; 12], 3), // extended, BRS + ESI
        fd(0x232, &[1, 2, 3], 0),                // short FD frame: still FD
        classic(0x123, &[0xDE, 0xAD]),           // classical frames share an FD interface
    ];
    for f in &sent {
        a.send(f)
            .unwrap_or_else(|e| panic!("send on {} (mtu 72): {e}", i.fd));
    }
    for (n, want) in sent.iter().enumerate() {
        let r = recv_one(b.as_mut(), &format!("FD frame {n}"));
        assert_eq!(key(&r.frame), key(want), "frame {n}");
        assert_eq!(
            matches!(r.frame, CanAnyFrame::Fd(_)),
            matches!(want, CanAnyFrame::Fd(_)),
            "frame {n}: FD-ness changed"
        );
    }
}

#[test]
fn fd_frame_on_a_classical_interface_is_refused() {
    let Some(i) = ifaces("fd_frame_on_a_classical_interface_is_refused") else {
        return;
    };
    let mut a = bus(&i.classic);
    let mut b = bus(&i.classic);
    match a.send(&fd(0x230, &[0; 48], 1)) {
        Err(BusError::FrameRefused { bus, what }) => {
            assert_eq!(bus, format!("socketcan:{}", i.classic));
            assert!(what.contains("mtu 72"), "{what}");
        }
        other => panic!(
            "FD frame on {} (classical MTU): expected FrameRefused, got {other:?}",
            i.classic
        ),
    }
    // The socket is still usable afterwards, and nothing of the FD frame went out.
    a.send(&classic(SENTINEL, &[])).unwrap();
    assert_eq!(ids(&recv_until_sentinel(b.as_mut())), Vec::<String>::new());
    assert_eq!(a.state(), bench_can::BusState::ErrorActive);
}

#[test]
fn a_missing_interface_is_no_such_interface_with_the_fix() {
    let Some(_) = ifaces("a_missing_interface_is_no_such_interface_with_the_fix") else {
        return;
    };
    match open("socketcan:nosuch0") {
        Err(e @ OpenError::NoSuchInterface { .. }) => {
            let msg = e.to_string();
            let OpenError::NoSuchInterface { iface, spec } = e else {
                unreachable!()
            };
            assert_eq!(
                (iface.as_str(), spec.as_str()),
                ("nosuch0", "socketcan:nosuch0")
            );
            assert!(msg.contains("ip link add dev nosuch0 type vcan"), "{msg}");
        }
        Err(e) => panic!("socketcan:nosuch0: expected NoSuchInterface, got {e:?}"),
        Ok(_) => panic!("socketcan:nosuch0 opened"),
    }
}

#[test]
fn recv_deadline_passes_on_a_quiet_interface() {
    let Some(i) = ifaces("recv_deadline_passes_on_a_quiet_interface") else {
        return;
    };
    let mut b = bus(&i.classic);
    drain(b.as_mut());
    let t0 = Instant::now();
    let r = b.recv_timeout(Duration::from_millis(100)).expect("recv");
    let waited = t0.elapsed();
    assert!(r.is_none(), "a frame on a quiet interface: {r:?}");
    assert!(
        waited >= Duration::from_millis(100),
        "returned early after {waited:?}"
    );
}
