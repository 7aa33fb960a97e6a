//! `vbus-tool`: a minimal participant for the virtual bus, in the spirit of can-utils'
//! `cangen`/`candump`, used by the tests and benchmarks to put real, separate processes
//! on a bus. It depends on nothing but `bench_can`, like a controller would.
//!
//! ```text
//! vbus-tool gen BUS COUNT [RATE_HZ] [ID]   send COUNT frames carrying a u64 sequence number
//! vbus-tool count BUS COUNT [TIMEOUT_S] [FILTER]
//!                                          receive until COUNT frames; print "count N order ok|broken";
//!                                          FILTER is ID:MASK in hex, ~ID:MASK inverted (candump's syntax)
//! vbus-tool echo BUS                       send back each frame with id + 1 (until the bus goes)
//! vbus-tool idle BUS                       join and never read (a stuck participant)
//! vbus-tool serve-forever NAME              serve virtual bus NAME (a broker in its own process)
//! ```
//! Exit codes: 0 done, 1 bus error or incomplete, 2 bad arguments.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use bench_can::{CanAnyFrame, CanBus, CanDataFrame, EmbeddedFrame, StandardId};

fn usage() -> ExitCode {
    eprintln!("usage: vbus-tool gen|count|echo|idle BUS [ARGS]  (see the source's docs)");
    ExitCode::from(2)
}

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: Option<T>) -> Option<T> {
    match args.get(i) {
        Some(s) => s.parse().ok(),
        None => default,
    }
}

/// Tells whoever started us that we are on the bus, with our settings in force.
fn ready() {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "ready");
    let _ = out.flush();
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(cmd), Some(bus)) = (args.first(), args.get(1)) else {
        return usage();
    };
    if cmd == "serve-forever" {
        let cfg = bench_can::virtual_bus::HostConfig::default();
        return match bench_can::virtual_bus::Host::bind(bus, cfg) {
            Ok(mut host) => {
                ready();
                match host.serve_until(None) {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("vbus-tool: {e}");
                        ExitCode::from(1)
                    }
                }
            }
            Err(e) => {
                eprintln!("vbus-tool: {e}");
                ExitCode::from(1)
            }
        };
    }
    let mut bus = match bench_can::open(bus) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("vbus-tool: {e}");
            return ExitCode::from(1);
        }
    };
    let r = match cmd.as_str() {
        "gen" => {
            let (Some(count), Some(rate), Some(id)) = (
                arg::<u64>(&args, 2, None),
                arg::<f64>(&args, 3, Some(0.0)),
                arg::<u16>(&args, 4, Some(0x100)),
            ) else {
                return usage();
            };
            ready();
            generate(bus.as_mut(), count, rate, id)
        }
        "count" => {
            let (Some(count), Some(timeout)) =
                (arg::<u64>(&args, 2, None), arg::<f64>(&args, 3, Some(30.0)))
            else {
                return usage();
            };
            if let Some(spec) = args.get(4) {
                let Some(filter) = parse_filter(spec) else {
                    return usage();
                };
                if let Err(e) = bus.set_filters(&[filter]) {
                    eprintln!("vbus-tool: {e}");
                    return ExitCode::from(1);
                }
            }
            ready();
            return count_frames(bus.as_mut(), count, timeout);
        }
        "echo" => {
            ready();
            echo(bus.as_mut())
        }
        "idle" => {
            ready();
            loop {
                std::thread::sleep(Duration::from_secs(3600));
            }
        }
        _ => return usage(),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vbus-tool: {e}");
            ExitCode::from(1)
        }
    }
}

/// `ID:MASK` or `~ID:MASK`, hex.
fn parse_filter(spec: &str) -> Option<bench_can::CanFilter> {
    let (inv, rest) = match spec.strip_prefix('~') {
        Some(r) => (true, r),
        None => (false, spec),
    };
    let (id, mask) = rest.split_once(':')?;
    let id = u32::from_str_radix(id, 16).ok()?;
    let mask = u32::from_str_radix(mask, 16).ok()?;
    Some(if inv {
        bench_can::CanFilter::new_inverted(id, mask)
    } else {
        bench_can::CanFilter::new(id, mask)
    })
}

fn generate(
    bus: &mut dyn CanBus,
    count: u64,
    rate: f64,
    id: u16,
) -> Result<(), bench_can::BusError> {
    let id = StandardId::new(id).unwrap_or(StandardId::ZERO);
    let start = Instant::now();
    for seq in 0..count {
        if rate > 0.0 {
            let due = start + Duration::from_secs_f64(seq as f64 / rate);
            while Instant::now() < due {
                std::hint::spin_loop();
            }
        }
        let f = CanDataFrame::new(id, &seq.to_le_bytes()).expect("8 bytes");
        bus.send(&CanAnyFrame::Normal(f))?;
    }
    Ok(())
}

fn count_frames(bus: &mut dyn CanBus, count: u64, timeout: f64) -> ExitCode {
    let deadline = Instant::now() + Duration::from_secs_f64(timeout);
    let mut n = 0u64;
    let mut in_order = true;
    let mut last_ts = 0u64;
    while n < count {
        match bus.recv(Some(deadline)) {
            Ok(Some(rx)) => {
                let data = bench_can::frame::payload(&rx.frame);
                let seq = data
                    .get(..8)
                    .map(|b| u64::from_le_bytes(b.try_into().expect("8")));
                if seq != Some(n) || rx.timestamp.0 < last_ts {
                    in_order = false;
                }
                last_ts = rx.timestamp.0;
                n += 1;
            }
            Ok(None) => break,
            Err(e) => {
                eprintln!("vbus-tool: {e}");
                break;
            }
        }
    }
    println!("count {n} order {}", if in_order { "ok" } else { "broken" });
    if n == count && in_order {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

fn echo(bus: &mut dyn CanBus) -> Result<(), bench_can::BusError> {
    loop {
        if let Some(rx) = bus.recv(None)? {
            let id = (bench_can::frame::raw_id(&rx.frame) + 1) & 0x7FF;
            let data = bench_can::frame::payload(&rx.frame);
            let f = bench_can::frame::build(id, data, false, 0).expect("valid frame");
            bus.send(&f)?;
        }
    }
}
