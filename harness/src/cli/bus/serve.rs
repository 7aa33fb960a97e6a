//! `hil bus serve NAME`: a virtual bus in the foreground.

use std::time::{Duration, Instant};

use anyhow::Context;
use bench_can::CanBus;
use bench_can::virtual_bus::{EventKind, Host, HostConfig};
use bench_can::wire_model::WireConfig;

use super::super::signals::Stop;
use super::super::{Classify, CliResult};
use super::open_failure;

/// Arguments of `hil bus serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bus name (letters, digits, '_', '-', '.'); participants join it as virtual:NAME.
    name: String,
    /// Nominal (arbitration) bit rate of the modelled wire, bit/s.
    #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u32).range(1_000..=1_000_000))]
    bitrate: u32,
    /// CAN FD data-phase bit rate for frames with BRS, bit/s.
    #[arg(long, default_value_t = 2_000_000, value_parser = clap::value_parser!(u32).range(1_000..=20_000_000))]
    data_bitrate: u32,
    /// Start on virtual time at 0: frames are stamped from the clock a participant sets
    /// (lockstep), not the wall clock.
    #[arg(long)]
    virtual_time: bool,
}

fn describe(kind: &EventKind) -> &'static str {
    match kind {
        EventKind::Joined => "joined",
        EventKind::Identified => "is",
        EventKind::Left => "left",
        EventKind::Malformed => "sent a malformed message",
        EventKind::Overflow => "is not reading",
        EventKind::Refused => "(a newcomer) refused:",
    }
}

/// Serves until SIGINT/SIGTERM, printing participant events to stderr; the socket is
/// removed on the way out.
pub fn run(args: Args) -> CliResult {
    let stop = Stop::install()
        .context("installing signal handlers")
        .internal()?;
    let cfg = HostConfig {
        wire: WireConfig {
            bitrate: args.bitrate,
            data_bitrate: args.data_bitrate,
        },
        virtual_time: args.virtual_time,
        ..HostConfig::default()
    };
    let mut host = Host::bind(&args.name, cfg).map_err(open_failure)?;
    // The server itself reads nothing; without this its own inbox would fill up.
    host.set_filters(&[]).runtime()?;
    eprintln!(
        "hil bus serve: serving virtual:{} at {} ({} bit/s, FD data {} bit/s, {} time); stop with Ctrl-C",
        args.name,
        host.socket_path().display(),
        args.bitrate,
        args.data_bitrate,
        if args.virtual_time {
            "virtual"
        } else {
            "wall-clock"
        },
    );
    let mut result = Ok(());
    while !stop.requested() {
        if let Err(e) = host.service(Some(Instant::now() + Duration::from_millis(100))) {
            result = Err(e).context("serving the bus").runtime();
            break;
        }
        for e in host.take_events() {
            let sep = if e.detail.is_empty() { "" } else { " " };
            eprintln!(
                "hil bus serve: [{}] participant {} {}{sep}{}",
                e.at,
                e.participant,
                describe(&e.kind),
                e.detail
            );
        }
    }
    let stats = host.stats();
    let path = host.socket_path().to_path_buf();
    drop(host);
    eprintln!(
        "hil bus serve: stopped: {} frames, {:.1} % bus load, {} dropped; removed {}",
        stats.frames,
        stats.load_percent(),
        stats.dropped,
        path.display()
    );
    result
}
