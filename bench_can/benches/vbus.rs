//! Virtual-bus benchmark: round trip and one-way throughput between two processes.
//!
//! A bench binary rather than criterion, because what matters is the latency
//! *distribution* (median, p99) of single round trips, which criterion's mean over
//! batches hides. Run with:
//!
//! ```text
//! cargo bench -p bench_can --bench vbus
//! ```
//!
//! Round trip: this process hosts the bus ([`Host`], as the harness does) and sends one
//! frame; a `vbus-tool echo` process answers it; we time send-to-answer. Throughput:
//! a `vbus-tool gen` process sends frames as fast as it can; we count what arrives.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bench_can::virtual_bus::{Host, HostConfig, fresh_name};
use bench_can::{CanBus, frame};

fn tool() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vbus-tool"))
}

fn wait_ready(child: &mut std::process::Child) {
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().expect("stdout"))
        .read_line(&mut line)
        .expect("ready");
    assert_eq!(line.trim(), "ready");
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let name = fresh_name("bench");
    let mut host = Host::bind(&name, HostConfig::default()).expect("bind");
    let bus = format!("virtual:{name}");

    // Round trip.
    let mut echo = tool()
        .args(["echo", &bus])
        .stdout(Stdio::piped())
        .spawn()
        .expect("vbus-tool echo");
    wait_ready(&mut echo);
    assert!(
        host.wait_for_participants(1, Duration::from_secs(5)),
        "echo joins"
    );
    let f = frame::build(0x100, &[0xA5; 8], false, 0).unwrap();
    let n = 20_000;
    let mut rtt = Vec::with_capacity(n);
    for i in 0..n + 1000 {
        let t0 = Instant::now();
        host.send(&f).unwrap();
        let rx = host
            .recv(Some(t0 + Duration::from_secs(2)))
            .unwrap()
            .expect("echo answers");
        let dt = t0.elapsed().as_secs_f64() * 1e6;
        assert_eq!(frame::raw_id(&rx.frame), 0x101);
        if i >= 1000 {
            rtt.push(dt);
        }
    }
    let _ = echo.kill();
    let _ = echo.wait();
    rtt.sort_by(f64::total_cmp);
    println!(
        "virtual bus round trip (host -> echo process -> host), {n} samples: median {:.1} us, p90 {:.1} us, p99 {:.1} us, max {:.1} us",
        percentile(&rtt, 0.5),
        percentile(&rtt, 0.9),
        percentile(&rtt, 0.99),
        rtt[rtt.len() - 1]
    );

    // One-way throughput.
    let count = 500_000u64;
    let mut gen_ = tool()
        .args(["gen", &bus, &count.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .expect("gen");
    wait_ready(&mut gen_);
    let t0 = Instant::now();
    let mut got = 0u64;
    let mut first = None;
    while got < count {
        match host
            .recv(Some(Instant::now() + Duration::from_secs(5)))
            .unwrap()
        {
            Some(_) => {
                first.get_or_insert_with(Instant::now);
                got += 1;
            }
            None => break,
        }
    }
    let secs = first
        .map(|f| f.elapsed())
        .unwrap_or(t0.elapsed())
        .as_secs_f64();
    let _ = gen_.wait();
    println!(
        "virtual bus one-way throughput (gen process -> host): {got} frames in {secs:.3} s = {:.0} frames/s",
        got as f64 / secs
    );
}
