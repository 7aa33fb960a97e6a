//! can-utils under the library.

use std::time::Duration;

use bench_can::log::{LogWriter, Record, parse_frame};
use bench_can::{CanBus, Timestamp};

use super::{Bus, finish, frame_text, interrupt, tool};

/// `candump -L vcan0` logs what the bus carries — classical, extended, remote and CAN FD
/// frames, in order, named `vcan0`, stamped with the bus's (virtual) time — and
/// `candump -L vcan0,100:7FF` only the frames its filter passes, as with the kernel.
#[test]
fn candump_logs_the_bus_with_filters_fd_frames_and_timestamps() {
    let Some(candump) = tool("candump", "candump") else {
        return;
    };
    let mut bus = Bus::new();
    // Virtual time: each frame's stamp is its modelled end of frame after t = 5 s.
    bus.host.set_virtual_time(5_000_000_000);
    let all = bus.command(&candump).args(["-L", "vcan0"]).spawn().unwrap();
    let only = bus
        .command(&candump)
        .args(["-L", "vcan0,100:7FF"])
        .spawn()
        .unwrap();
    bus.await_participants(2);
    let frames = [
        "100#1122",
        "101#33",
        "12345678#DEADBEEF",
        "100#R",
        "100##100112233445566778899AABB",
        "7FF##0AABB",
    ];
    for f in frames {
        bus.send(f);
    }
    bus.serve(Duration::from_millis(300));
    interrupt(&all);
    interrupt(&only);
    let (_, out_all, err_all) = finish(all, Duration::from_secs(10));
    let (_, out_only, _) = finish(only, Duration::from_secs(10));
    let lines: Vec<&str> = out_all.lines().collect();
    assert_eq!(lines.len(), frames.len(), "{out_all}\nstderr: {err_all}");
    let mut last = 0.0;
    for (line, sent) in lines.iter().zip(frames) {
        let rec = Record::parse(line).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert_eq!(rec.interface, "vcan0", "{line}");
        // candump prints what it read, in the kernel's text: the frame we sent.
        assert_eq!(
            frame_text(&rec.frame),
            frame_text(&parse_frame(sent).unwrap())
        );
        let t = rec.timestamp.as_secs_f64();
        assert!(
            (5.0..5.01).contains(&t) && t > last,
            "{line}: stamp {t} s is not the bus's time after 5 s, in order"
        );
        last = t;
    }
    let filtered: Vec<String> = out_only
        .lines()
        .map(|l| frame_text(&Record::parse(l).unwrap().frame))
        .collect();
    let want: Vec<String> = ["100#1122", "100#R", "100##100112233445566778899AABB"]
        .iter()
        .map(|f| frame_text(&parse_frame(f).unwrap()))
        .collect();
    assert_eq!(filtered, want, "candump vcan0,100:7FF");
}

/// `cansend vcan0 ...` puts its frame on the bus: classical, extended, remote, CAN FD
/// (cansend checks the interface's MTU for FD, which the library gives as a vcan's 72).
#[test]
fn cansend_puts_its_frames_on_the_bus() {
    let Some(cansend) = tool("cansend", "cansend") else {
        return;
    };
    let mut bus = Bus::new();
    for text in [
        "123#DEADBEEF",
        "1ABCDEF0#01",
        "7FF#R",
        "321##2112233445566778899AABBCC",
    ] {
        let child = bus.command(&cansend).args(["vcan0", text]).spawn().unwrap();
        let got = bus.receive(1, Duration::from_secs(10));
        let (status, _, err) = finish(child, Duration::from_secs(10));
        assert!(status.success(), "cansend {text}: {status}: {err}");
        assert_eq!(
            got.len(),
            1,
            "cansend {text}: nothing arrived; stderr: {err}"
        );
        assert_eq!(frame_text(&got[0]), frame_text(&parse_frame(text).unwrap()));
    }
}

/// `cangen vcan0 -g 0` (no gap: as fast as it can write) for 5 s: every frame it wrote
/// arrives, in order — its data is a counter (`-D i`), so a lost frame would be a gap —
/// and the broker dropped none.
#[test]
fn cangen_at_full_speed_for_five_seconds_loses_no_frame() {
    let Some(cangen) = tool("cangen", "cangen") else {
        return;
    };
    let mut bus = Bus::new();
    let child = bus
        .command(&cangen)
        .args(["vcan0", "-g", "0", "-I", "42", "-L", "8", "-D", "i"])
        .spawn()
        .unwrap();
    bus.await_participants(1);
    let start = std::time::Instant::now();
    let mut n = 0u64;
    let mut stopped = false;
    loop {
        if !stopped && start.elapsed() >= Duration::from_secs(5) {
            interrupt(&child);
            stopped = true;
        }
        // After the interrupt, what is still in flight arrives within a second.
        let wait = if stopped { 1000 } else { 100 };
        let Some(r) = bus
            .host
            .recv(Some(
                std::time::Instant::now() + Duration::from_millis(wait),
            ))
            .unwrap()
        else {
            if stopped {
                break;
            }
            continue;
        };
        let data = bench_can::frame::payload(&r.frame);
        let counter = data[0];
        assert_eq!(
            counter,
            (n % 256) as u8,
            "frame {n}: data {data:02X?} — a frame before it was lost"
        );
        n += 1;
    }
    let (_, _, err) = finish(child, Duration::from_secs(10));
    let stats = bus.host.stats();
    eprintln!(
        "cangen -g 0 for 5 s: {n} frames ({:.0} frames/s), broker dropped {}",
        n as f64 / 5.0,
        stats.dropped
    );
    assert!(n > 1000, "only {n} frames in 5 s; cangen said: {err}");
    assert_eq!(stats.dropped, 0, "the broker dropped frames");
    assert_eq!(
        stats.frames, n,
        "the broker carried {} frames, we read {n}",
        stats.frames
    );
}

/// `canplayer` replays a log the harness's own writer made (`bus.log` format) onto
/// `vcan0`: every frame arrives in order. canplayer sends each frame with `sendto` to
/// the interface index its `vcan0=LOGIF` assignment names, from a socket bound to all.
#[test]
fn canplayer_replays_a_harness_log() {
    let Some(canplayer) = tool("canplayer", "canplayer") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("bus.log");
    let frames = [
        "100#0102",
        "18FF0001#AABBCCDD",
        "200##0112233",
        "7FF#R",
        "101#",
    ];
    {
        let mut w = LogWriter::create(&log).unwrap();
        for (i, f) in frames.iter().enumerate() {
            let frame = parse_frame(f).unwrap();
            w.write(Timestamp(1_000_000 * (i as u64 + 1)), "hilrun", &frame)
                .unwrap();
        }
        w.finish().unwrap();
    }
    let mut bus = Bus::new();
    let child = bus
        .command(&canplayer)
        .arg("-I")
        .arg(&log)
        .arg("vcan0=hilrun")
        .spawn()
        .unwrap();
    let got = bus.receive(frames.len(), Duration::from_secs(20));
    let (status, _, err) = finish(child, Duration::from_secs(10));
    assert!(status.success(), "canplayer: {status}: {err}");
    let got: Vec<String> = got.iter().map(frame_text).collect();
    let want: Vec<String> = frames
        .iter()
        .map(|f| frame_text(&parse_frame(f).unwrap()))
        .collect();
    assert_eq!(got, want, "canplayer stderr: {err}");
}
