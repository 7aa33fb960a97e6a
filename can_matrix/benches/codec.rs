//! Codec benchmark: what the bench protocol costs per frame and per 2 ms tick.
//!
//! Every frame goes through the parsed DBC (signal lookup by index, bit walks, CRC),
//! not through hand-written shifts; this measures that the price is small against the
//! 2 ms control period. Run with:
//!
//! ```text
//! cargo bench -p can_matrix --bench codec
//! ```
//!
//! Prints the median and 99th percentile of: encoding one frame of each bench message,
//! decoding it (all checks: id, length, CRC, ranges), its exact length on the wire
//! ([`frame_bits`]: stuff bits over the real CRC, which the virtual bus computes for every
//! frame it carries), and a whole `ThreeCylinders` tick (every frame of the profile
//! encoded and decoded).

use std::hint::black_box;
use std::time::{Duration, Instant};

use bench_can::wire_model::frame_bits;
use can_matrix::protocol::{BenchMessage, BusProfile, Encoder, MessageKind, Protocol};

fn stats(mut samples: Vec<Duration>) -> (Duration, Duration) {
    samples.sort();
    let median = samples[samples.len() / 2];
    let p99 = samples[samples.len() * 99 / 100];
    (median, p99)
}

fn time<F: FnMut()>(runs: usize, batch: u32, mut f: F) -> (Duration, Duration) {
    for _ in 0..runs / 10 {
        f();
    }
    let samples = (0..runs)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..batch {
                f();
            }
            t.elapsed() / batch
        })
        .collect();
    stats(samples)
}

fn main() {
    let p = Protocol::bench();
    println!(
        "{:<18} {:>12} {:>12} {:>12} {:>12} {:>12}",
        "message", "enc median", "enc p99", "dec median", "dec p99", "wire bits"
    );
    for kind in MessageKind::ALL {
        let m = BenchMessage::sample(kind);
        let frame = p.encode(&m, 0).expect("encode").frame;
        let (em, ep) = time(2000, 50, || {
            black_box(p.encode(black_box(&m), 3).expect("encode"));
        });
        let (dm, dp) = time(2000, 50, || {
            black_box(p.decode(black_box(&frame)).expect("decode"));
        });
        let (wm, _) = time(2000, 50, || {
            black_box(frame_bits(black_box(&frame)));
        });
        println!(
            "{:<18} {:>12.2?} {:>12.2?} {:>12.2?} {:>12.2?} {:>12.2?}",
            kind.dbc_name(),
            em,
            ep,
            dm,
            dp,
            wm
        );
    }
    let entries = p.profile(BusProfile::ThreeCylinders).expect("profile");
    let messages: Vec<BenchMessage> = entries
        .iter()
        .map(|e| BenchMessage::sample(e.kind))
        .collect();
    let mut enc = Encoder::new(p);
    let (tm, tp) = time(2000, 10, || {
        for m in &messages {
            let f = enc.encode(m).expect("encode").frame;
            black_box(p.decode(&f).expect("decode"));
        }
    });
    println!(
        "ThreeCylinders tick ({} frames encoded + decoded): median {tm:.2?}, p99 {tp:.2?} \
         ({:.3} % of the 2 ms period)",
        messages.len(),
        tm.as_secs_f64() / 0.002 * 100.0
    );
}
