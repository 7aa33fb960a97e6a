//! The virtual bus between real processes: order, filters, isolation, failures.

use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use bench_can::virtual_bus::{
    Client, Host, HostConfig, ensure_private_dir, fresh_name, message, socket_path,
};
use bench_can::{CanAnyFrame, CanBus, CanFilter, OpenError, frame};

use crate::common::{served_bus, spawn_tool};

fn data_frame(id: u32, data: &[u8]) -> CanAnyFrame {
    frame::build(id, data, false, 0).unwrap()
}

/// The bench sends about 8 frames per 2 ms tick (4 kframe/s); ten times that, from one
/// process to two others, for two seconds, keeps every frame in order.
#[test]
fn count_and_order_kept_at_ten_times_bench_traffic() {
    let (broker, name) = served_bus("order");
    let bus = format!("virtual:{name}");
    let n = 80_000u64;
    let rx1 = spawn_tool(&["count", &bus, &n.to_string(), "30"]);
    let rx2 = spawn_tool(&["count", &bus, &n.to_string(), "30"]);
    let tx = spawn_tool(&["gen", &bus, &n.to_string(), "40000"]);
    let (st, _) = tx.finish(Duration::from_secs(30));
    assert!(st.success());
    for rx in [rx1, rx2] {
        let (st, out) = rx.finish(Duration::from_secs(30));
        assert_eq!(out.trim(), format!("count {n} order ok"));
        assert!(st.success());
    }
    let host = broker.stop().unwrap();
    assert_eq!(host.stats().frames, n);
    assert_eq!(host.stats().dropped, 0);
}

#[test]
fn filters_apply_per_participant_across_processes() {
    let (_broker, name) = served_bus("filter");
    let bus = format!("virtual:{name}");
    // 0x100 only; everything but 0x100..0x10F; and all.
    let exact = spawn_tool(&["count", &bus, "50", "10", "100:7FF"]);
    let inverted = spawn_tool(&["count", &bus, "50", "10", "~100:7F0"]);
    let mut sender = Client::connect(&name).unwrap();
    for seq in 0u64..50 {
        sender.send(&data_frame(0x100, &seq.to_le_bytes())).unwrap();
        sender.send(&data_frame(0x105, &[0xEE; 8])).unwrap();
        sender.send(&data_frame(0x200, &seq.to_le_bytes())).unwrap();
    }
    let (st, out) = exact.finish(Duration::from_secs(10));
    assert!(st.success(), "{out}");
    assert_eq!(
        out.trim(),
        "count 50 order ok",
        "only 0x100 frames, each seq once"
    );
    let (st, out) = inverted.finish(Duration::from_secs(10));
    assert!(st.success(), "{out}");
    assert_eq!(out.trim(), "count 50 order ok", "only 0x200 frames");
}

#[test]
fn filters_and_own_messages_in_process() {
    let (_broker, name) = served_bus("own");
    let mut a = Client::connect(&name).unwrap();
    let mut b = Client::connect(&name).unwrap();
    b.set_filters(&[CanFilter::extended(0x1234_5678)]).unwrap();
    a.set_recv_own(true).unwrap();
    a.send(&data_frame(0x123, &[1])).unwrap();
    a.send(&data_frame(0x1234_5678 | frame::EFF_FLAG, &[2]))
        .unwrap();
    let own = a.recv_timeout(Duration::from_secs(2)).unwrap().unwrap();
    assert!(own.own && own.id() == 0x123);
    let got = b.recv_timeout(Duration::from_secs(2)).unwrap().unwrap();
    assert_eq!(got.id(), 0x1234_5678);
    assert!(!got.own);
    assert!(b.recv_timeout(Duration::from_millis(50)).unwrap().is_none());
    // An empty filter list receives nothing.
    b.set_filters(&[]).unwrap();
    a.send(&data_frame(0x1234_5678 | frame::EFF_FLAG, &[3]))
        .unwrap();
    assert!(b.recv_timeout(Duration::from_millis(50)).unwrap().is_none());
}

#[test]
fn two_buses_with_different_names_are_isolated() {
    let (_b1, n1) = served_bus("iso");
    let (_b2, n2) = served_bus("iso");
    let mut a1 = Client::connect(&n1).unwrap();
    let mut r1 = Client::connect(&n1).unwrap();
    let mut r2 = Client::connect(&n2).unwrap();
    // A participant joins when its broker accepts it, which can be after a frame sent in
    // the same round (as a SocketCAN socket opened during a send may miss it): a round
    // trip to each broker first, so that both receivers are on their bus. (Without it
    // this test failed about once in a few hundred runs.)
    r1.stats().unwrap();
    r2.stats().unwrap();
    a1.send(&data_frame(0x10, &[1])).unwrap();
    assert!(r1.recv_timeout(Duration::from_secs(2)).unwrap().is_some());
    assert!(
        r2.recv_timeout(Duration::from_millis(100))
            .unwrap()
            .is_none()
    );
}

/// A receiver killed mid-run, and one that never reads, do not stall the others.
#[test]
fn killed_or_stuck_participant_does_not_stall_the_others() {
    let (broker, name) = served_bus("kill");
    let bus = format!("virtual:{name}");
    let n = 20_000u64;
    let stuck = spawn_tool(&["idle", &bus]);
    let victim = spawn_tool(&["count", &bus, &n.to_string(), "30"]);
    let survivor = spawn_tool(&["count", &bus, &n.to_string(), "30"]);
    let tx = spawn_tool(&["gen", &bus, &n.to_string(), "20000"]);
    std::thread::sleep(Duration::from_millis(200));
    victim.kill();
    let (st, _) = tx.finish(Duration::from_secs(30));
    assert!(st.success());
    let (st, out) = survivor.finish(Duration::from_secs(30));
    stuck.kill();
    let mut host = broker.stop().unwrap();
    assert_eq!(
        host.stats().frames,
        n,
        "every frame of the sender went on the wire"
    );
    assert_eq!(out.trim(), format!("count {n} order ok"));
    assert!(st.success());
    let events = host.take_events();
    assert!(
        events
            .iter()
            .any(|e| e.kind == bench_can::virtual_bus::EventKind::Left),
        "the killed participant is recorded as gone: {events:?}"
    );
}

#[test]
fn client_of_a_dead_broker_gets_an_error_not_a_hang() {
    let (broker, name) = served_bus("gone");
    let mut c = Client::connect(&name).unwrap();
    drop(broker);
    let t0 = Instant::now();
    let r = c.recv(None);
    assert!(
        matches!(r, Err(bench_can::BusError::Disconnected { .. })),
        "{r:?}"
    );
    assert!(t0.elapsed() < Duration::from_secs(5));
    let e = c.send(&data_frame(1, &[])).unwrap_err();
    assert!(
        e.to_string().contains("disconnected") || e.to_string().contains("broker"),
        "{e}"
    );
    // And nobody serves it any more.
    let e = Client::connect(&name).unwrap_err();
    assert!(matches!(e, OpenError::NoSuchVirtualBus { .. }), "{e}");
    assert!(e.to_string().contains("hil bus serve"), "{e}");
}

#[test]
fn stale_socket_of_a_dead_broker_is_replaced() {
    let name = fresh_name("stale");
    let path = socket_path(&name).unwrap();
    // A broker in a child process that dies without cleaning up (SIGKILL).
    let mut child = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "exec {} serve-forever {name}",
            env!("CARGO_BIN_EXE_vbus-tool")
        ))
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !path.exists() {
        assert!(Instant::now() < deadline, "child broker never bound");
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(path.exists(), "SIGKILL leaves the socket behind");
    let e = Client::connect(&name).unwrap_err();
    assert!(matches!(e, OpenError::NoSuchVirtualBus { .. }), "{e}");
    let host = Host::bind(&name, HostConfig::default()).expect("stale socket replaced");
    let e = Host::bind(&name, HostConfig::default())
        .err()
        .expect("second broker refused");
    assert!(matches!(e, OpenError::AlreadyServed { .. }), "{e}");
    drop(host);
    assert!(!path.exists(), "a broker removes its socket when it stops");
}

/// A listening `SOCK_SEQPACKET` socket bound at `path`.
fn listener_at(path: &std::path::Path) -> socket2::Socket {
    let s = socket2::Socket::new(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None).unwrap();
    s.bind(&socket2::SockAddr::unix(path).unwrap()).unwrap();
    s.listen(1).unwrap();
    s
}

/// Sets the modification time of `path` (not following a link) a minute back.
fn age(path: &std::path::Path) {
    let ok = std::process::Command::new("touch")
        .args(["-h", "-d", "1 minute ago"])
        .arg(path)
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "touch -h {}", path.display());
}

/// Item 10: the sockets of crashed brokers (`hil-run-<pid>-<n>.sock`, never reused) piled
/// up. Now those of dead processes that nobody listens on are removed; a live one (even
/// under a dead pid), one of a live process, one just made (its broker may be between
/// bind and listen), a bus of its own name and anything not a socket are kept.
#[test]
fn regression_stale_sockets_are_removed_and_live_ones_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // No process has a pid beyond pid_max (at most 2^22).
    let dead = 999_999_999;
    let at = |name: String| dir.join(name);
    let stale = at(format!("hil-run-{dead}-0.sock"));
    let young = at(format!("hil-run-{dead}-1.sock"));
    let ours = at(format!("hil-run-{}-0.sock", std::process::id()));
    let named = at("bench.sock".into());
    let live = at(format!("hil-run-{}-0.sock", dead - 1));
    for p in [&stale, &young, &ours, &named] {
        drop(listener_at(p));
    }
    let _listening = listener_at(&live);
    let file = at(format!("notes-{dead}-0.sock"));
    std::fs::write(&file, "").unwrap();
    for p in [&stale, &ours, &named, &live, &file] {
        age(p);
    }
    assert_eq!(
        bench_can::virtual_bus::remove_stale_sockets(dir),
        std::slice::from_ref(&stale)
    );
    assert!(!stale.exists());
    for kept in [&young, &ours, &named, &live, &file] {
        assert!(kept.exists(), "{} removed", kept.display());
    }
    socket2::Socket::new(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None)
        .unwrap()
        .connect(&socket2::SockAddr::unix(&live).unwrap())
        .expect("the live socket still answers");
}

#[test]
fn garbage_on_the_socket_is_refused_with_a_reason_and_the_bus_goes_on() {
    let (_broker, name) = served_bus("junk");
    let mut good = Client::connect(&name).unwrap();
    let mut other = Client::connect(&name).unwrap();
    let raw = socket2::Socket::new(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None).unwrap();
    raw.connect(&socket2::SockAddr::unix(socket_path(&name).unwrap()).unwrap())
        .unwrap();
    for junk in [
        &b"GET / HTTP/1.1\r\n\r\n"[..],
        &[0xCB, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 2][..],
        &[0u8; 3][..],
    ] {
        raw.send(junk).unwrap();
        let mut buf = [0u8; 1024];
        let mut pfd = libc::pollfd {
            fd: raw.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        assert_eq!(
            unsafe { libc::poll(&mut pfd, 1, 5000) },
            1,
            "broker answers garbage"
        );
        // SAFETY: valid buffer.
        let n = unsafe { libc::recv(raw.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len(), 0) };
        match message::decode(&buf[..n as usize]).unwrap() {
            message::Message::Error(text) => assert!(text.contains("malformed"), "{text}"),
            m => panic!("expected an error reply, got {m:?}"),
        }
    }
    good.send(&data_frame(0x42, &[1, 2, 3])).unwrap();
    let rx = other.recv_timeout(Duration::from_secs(2)).unwrap().unwrap();
    assert_eq!(frame::payload(&rx.frame), &[1, 2, 3]);
}

#[test]
fn virtual_time_stamps_are_reproducible_and_model_the_wire() {
    let run = || {
        let name = fresh_name("vt");
        let mut host = Host::bind(
            &name,
            HostConfig {
                virtual_time: true,
                ..HostConfig::default()
            },
        )
        .unwrap();
        let mut c = Client::connect(&name).unwrap();
        assert!(host.wait_for_participants(1, Duration::from_secs(5)));
        let mut stamps = Vec::new();
        for tick in 0..50u64 {
            host.set_virtual_time(tick * 2_000_000);
            host.send(&data_frame(0x010, &tick.to_le_bytes())).unwrap();
            host.send(&data_frame(0x011, &[0xFF; 8])).unwrap();
            for _ in 0..2 {
                stamps.push(
                    c.recv_timeout(Duration::from_secs(2))
                        .unwrap()
                        .unwrap()
                        .timestamp
                        .0,
                );
            }
            c.send(&data_frame(0x020, &[tick as u8])).unwrap();
            stamps.push(
                host.recv_timeout(Duration::from_secs(2))
                    .unwrap()
                    .unwrap()
                    .timestamp
                    .0,
            );
        }
        (stamps, host.stats())
    };
    let (a, sa) = run();
    let (b, sb) = run();
    assert_eq!(a, b, "same traffic, same virtual timestamps");
    assert_eq!(
        (sa.frames, sa.bits, sa.busy_ns),
        (sb.frames, sb.bits, sb.busy_ns)
    );
    // Second frame of a tick ends one frame time after the first: back to back.
    let second = frame::build(0x011, &[0xFF; 8], false, 0).unwrap();
    let d = bench_can::wire_model::frame_bits(&second).duration_ns(&Default::default());
    assert_eq!(a[1] - a[0], d);
    assert!(
        a[0] > 0 && a[0] < 200_000,
        "first frame ends within its wire time: {}",
        a[0]
    );
    // Three frames per 2 ms at ~120 us each is roughly 18 % load.
    let load = sa.load_percent();
    assert!((10.0..25.0).contains(&load), "bus load {load}");
}

#[test]
fn frames_pending_together_go_out_by_arbitration() {
    let name = fresh_name("arb");
    let mut host = Host::bind(
        &name,
        HostConfig {
            virtual_time: true,
            ..HostConfig::default()
        },
    )
    .unwrap();
    let mut hi = Client::connect(&name).unwrap();
    let mut lo = Client::connect(&name).unwrap();
    assert!(host.wait_for_participants(2, Duration::from_secs(5)));
    // Both are in the broker's sockets before it next looks: one round, two senders.
    lo.send(&data_frame(0x300, &[3])).unwrap();
    lo.send(&data_frame(0x301, &[4])).unwrap();
    hi.send(&data_frame(0x050, &[1])).unwrap();
    let mut ids = Vec::new();
    while ids.len() < 3 {
        ids.push(
            host.recv_timeout(Duration::from_secs(2))
                .unwrap()
                .unwrap()
                .id(),
        );
    }
    assert_eq!(
        ids,
        vec![0x050, 0x300, 0x301],
        "lowest id first, each sender in its own order"
    );
}

#[test]
fn unknown_bus_and_bad_names_are_clear_errors() {
    let e = bench_can::open("virtual:does-not-exist-xyz").err().unwrap();
    assert!(
        e.to_string()
            .contains("no virtual bus named 'does-not-exist-xyz'"),
        "{e}"
    );
    let e = bench_can::open("virtual:").err().unwrap();
    assert!(e.to_string().contains("missing bus name"), "{e}");
}

/// A sender that exits with unread data in its own queue (here: the broker's Welcome)
/// makes the kernel report ECONNRESET to the broker *before* the sender's last records.
/// The broker used to take that for the end and lose those frames.
#[test]
fn regression_sender_exiting_with_unread_data_keeps_its_last_frames() {
    let name = fresh_name("reset");
    let mut host = Host::bind(&name, HostConfig::default()).unwrap();
    let mut tx = Client::connect(&name).unwrap();
    assert!(host.wait_for_participants(1, Duration::from_secs(5)));
    // Serve until the Hello is answered: the Welcome now waits, unread, in tx's queue.
    host.serve_until(Some(Instant::now() + Duration::from_millis(50)))
        .unwrap();
    for seq in 0u64..100 {
        tx.send(&data_frame(0x100, &seq.to_le_bytes())).unwrap();
    }
    drop(tx);
    let mut seqs = Vec::new();
    while let Some(rx) = host.recv_timeout(Duration::from_millis(500)).unwrap() {
        seqs.push(u64::from_le_bytes(
            frame::payload(&rx.frame).try_into().unwrap(),
        ));
    }
    assert_eq!(seqs, (0..100).collect::<Vec<_>>());
}

#[test]
fn socket_directory_is_private_to_the_user() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let dir = bench_can::virtual_bus::socket_dir().unwrap();
    let meta = std::fs::symlink_metadata(&dir).unwrap();
    assert!(meta.is_dir());
    assert_eq!(meta.mode() & 0o077, 0);
    // SAFETY: geteuid cannot fail.
    assert_eq!(meta.uid(), unsafe { libc::geteuid() });

    // Made where missing (parents too), 0700 whatever the umask allows others.
    let tmp = tempfile::tempdir().unwrap();
    let fresh = tmp.path().join("a/b/vbus");
    ensure_private_dir(&fresh).unwrap();
    assert_eq!(std::fs::metadata(&fresh).unwrap().mode() & 0o777, 0o700);
    ensure_private_dir(&fresh).expect("and accepted as it is the next time");
    // Refused, and left alone: open to others, a symlink to a private directory, a file.
    let open = tmp.path().join("open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o750)).unwrap();
    let e = ensure_private_dir(&open).unwrap_err().to_string();
    assert!(e.contains("mode 0750 lets group or others in"), "{e}");
    assert_eq!(std::fs::metadata(&open).unwrap().mode() & 0o777, 0o750);
    let link = tmp.path().join("link");
    std::os::unix::fs::symlink(&fresh, &link).unwrap();
    let e = ensure_private_dir(&link).unwrap_err().to_string();
    assert!(
        e.contains("is a symbolic link") && e.contains("a/b/vbus"),
        "{e}"
    );
    let file = tmp.path().join("file");
    std::fs::write(&file, "").unwrap();
    let e = ensure_private_dir(&file).unwrap_err().to_string();
    assert!(e.contains("is not a directory"), "{e}");
}

/// What the client received: (id, data, timestamp) per frame.
type ClientTraffic = Vec<(u32, Vec<u8>, u64)>;
/// What the host received: (id, timestamp, own echo?) per frame.
type HostTraffic = Vec<(u32, u64, bool)>;

/// Virtual-time traffic of a lockstep-like host: per tick, ten frames from the host
/// (one filtered out for the client) and an answer from the client. Returns what the
/// client and the host received, with timestamps.
fn lockstep_traffic(batch_sends: bool) -> (ClientTraffic, HostTraffic) {
    let name = fresh_name("batch");
    let mut host = Host::bind(
        &name,
        HostConfig {
            virtual_time: true,
            batch_sends,
            ..HostConfig::default()
        },
    )
    .unwrap();
    host.set_recv_own(true).unwrap();
    let mut c = Client::connect(&name).unwrap();
    assert!(host.wait_for_participants(1, Duration::from_secs(5)));
    // Everything but 0x0FF. Setting filters waits for the broker: serve meanwhile.
    std::thread::scope(|s| {
        let t = s.spawn(|| c.set_filters(&[CanFilter::new_inverted(0x0FF, 0x7FF)]));
        while !t.is_finished() {
            host.service(Some(Instant::now() + Duration::from_millis(1)))
                .unwrap();
        }
        t.join().unwrap().unwrap();
    });
    let (mut at_client, mut at_host) = (Vec::new(), Vec::new());
    for tick in 0..40u64 {
        host.set_virtual_time(tick * 2_000_000);
        for i in 0..10u32 {
            let id = if i == 4 { 0x0FF } else { 0x010 + i };
            let f = if i == 9 {
                frame::build(id, &[tick as u8; 48], true, 1).unwrap()
            } else {
                data_frame(id, &[tick as u8, i as u8])
            };
            host.send(&f).unwrap();
        }
        // The host waits for the answer (and so hands its batch over) while the client
        // reads the tick's frames and answers.
        let client = std::thread::scope(|s| {
            let t = s.spawn(|| {
                let mut got = Vec::new();
                while got.len() < 9 {
                    let rx = c.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
                    got.push((rx.id(), frame::payload(&rx.frame).to_vec(), rx.timestamp.0));
                }
                c.send(&data_frame(0x020, &[tick as u8])).unwrap();
                got
            });
            loop {
                let rx = host.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
                at_host.push((rx.id(), rx.timestamp.0, rx.own));
                if !rx.own {
                    break;
                }
            }
            t.join().unwrap()
        });
        at_client.extend(client);
    }
    (at_client, at_host)
}

#[test]
fn batched_sends_keep_order_stamps_filters_and_echoes() {
    let plain = lockstep_traffic(false);
    let batched = lockstep_traffic(true);
    assert_eq!(
        plain.0.len(),
        40 * 9,
        "the filtered id never reaches the client"
    );
    assert!(plain.0.iter().all(|(id, _, _)| *id != 0x0FF));
    assert_eq!(plain.1.len(), 40 * 11, "ten echoes and the answer per tick");
    assert_eq!(
        batched, plain,
        "batching changes when frames leave, nothing else"
    );
}

#[test]
fn batched_sends_reach_a_participant_as_one_record_after_the_host_waits() {
    let name = fresh_name("batchrec");
    let mut host = Host::bind(
        &name,
        HostConfig {
            virtual_time: true,
            batch_sends: true,
            ..HostConfig::default()
        },
    )
    .unwrap();
    let raw = socket2::Socket::new(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None).unwrap();
    raw.connect(&socket2::SockAddr::unix(socket_path(&name).unwrap()).unwrap())
        .unwrap();
    raw.set_nonblocking(true).unwrap();
    assert!(host.wait_for_participants(1, Duration::from_secs(5)));
    let mut buf = vec![0u8; message::MAX_MESSAGE + 1];
    let mut read = || {
        // SAFETY: valid buffer of buf.len() bytes.
        let r = unsafe {
            libc::recv(
                raw.as_raw_fd(),
                buf.as_mut_ptr().cast(),
                buf.len(),
                libc::MSG_DONTWAIT,
            )
        };
        (r > 0).then(|| message::decode(&buf[..r as usize]).unwrap())
    };
    let batches = |read: &mut dyn FnMut() -> Option<message::Message>| {
        let mut seen = Vec::new();
        while let Some(m) = read() {
            match m {
                message::Message::FrameBatch(fs) => {
                    assert!(fs.iter().all(|f| !f.own));
                    seen.push(fs.len());
                }
                m => panic!("expected a frame batch, got {m:?}"),
            }
        }
        seen
    };
    let mut sent = 0u8;
    let mut send = |host: &mut Host, n: usize| {
        for _ in 0..n {
            host.send(&data_frame(0x100, &[sent])).unwrap();
            sent += 1;
        }
    };
    send(&mut host, 3);
    assert_eq!(
        batches(&mut read),
        [0usize; 0],
        "nothing leaves before the host waits"
    );
    host.flush_sends();
    assert_eq!(batches(&mut read), [3], "one record at the flush");
    // A full batch leaves without waiting; the rest at the host's next wait.
    send(&mut host, message::MAX_BATCH_FRAMES + 2);
    assert_eq!(batches(&mut read), [message::MAX_BATCH_FRAMES]);
    assert!(host.try_recv().unwrap().is_none());
    assert_eq!(batches(&mut read), [2]);
}

/// What a client does with what the broker sends of its own accord, whichever call is
/// waiting: frames are kept in order, a Welcome is taken, an Error is the refusal.
#[test]
fn a_client_takes_unasked_messages_the_same_way_in_recv_and_stats() {
    let name = fresh_name("unasked");
    let path = socket_path(&name).unwrap();
    let listener =
        socket2::Socket::new(socket2::Domain::UNIX, socket2::Type::SEQPACKET, None).unwrap();
    listener
        .bind(&socket2::SockAddr::unix(&path).unwrap())
        .unwrap();
    listener.listen(1).unwrap();
    let mut client = Client::connect_as(&name, "unasked").unwrap();
    let (broker, _) = listener.accept().unwrap();
    let mut hello = [0u8; 256];
    // SAFETY: valid buffer.
    let n = unsafe { libc::recv(broker.as_raw_fd(), hello.as_mut_ptr().cast(), 256, 0) };
    assert_eq!(
        message::decode(&hello[..n as usize]).unwrap(),
        message::Message::Hello(message::Hello::new("unasked"))
    );
    let send = |m: message::Message| {
        let mut buf = Vec::new();
        message::encode(&m, &mut buf);
        broker.send(&buf).unwrap();
    };
    let frame_at = |ts: u64, byte: u8| message::Message::Frame {
        frame: data_frame(0x100, &[byte]),
        timestamp: ts,
        own: false,
    };
    let stats = message::Stats {
        frames: 3,
        now_ns: 90,
        ..message::Stats::default()
    };

    // While stats() waits for its reply: a Welcome is taken, frames are queued.
    send(message::Message::Welcome(message::Welcome {
        participant: 4,
        now_ns: 50,
        virtual_time: true,
        bitrate: 1_000_000,
        data_bitrate: 4_000_000,
    }));
    send(frame_at(70, 1));
    send(message::Message::SetTime(1));
    send(frame_at(80, 2));
    send(message::Message::StatsReply(stats));
    assert_eq!(client.stats().unwrap(), stats);
    assert_eq!(client.participant(), 4);
    // As it always was: a frame queued while stats() waits does not move the clock
    // (one that arrives in recv() or in a batch does). Pinned here, not endorsed.
    assert_eq!(client.now().0, 50);
    for (ts, byte) in [(70, 1), (80, 2)] {
        let r = client
            .recv_timeout(Duration::from_secs(1))
            .unwrap()
            .unwrap();
        assert_eq!((r.timestamp.0, frame::payload(&r.frame)), (ts, &[byte][..]));
    }

    // While recv() waits: a frame moves the clock; an Error is the refusal, in both.
    send(frame_at(120, 3));
    let r = client
        .recv_timeout(Duration::from_secs(1))
        .unwrap()
        .unwrap();
    assert_eq!((r.timestamp.0, client.now().0), (120, 120));
    send(message::Message::Error("not now".into()));
    let e = client.recv_timeout(Duration::from_secs(1)).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("bus 'virtual:{name}': the broker refused: not now")
    );
    send(message::Message::Error("nor now".into()));
    let e = client.stats().unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("bus 'virtual:{name}': the broker refused: nor now")
    );
    drop(broker);
    let _ = std::fs::remove_file(&path);
}
