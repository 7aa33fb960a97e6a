//! `hil bus send BUS ID#DATA`: cansend.

use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use bench_can::CanBus;
use bench_can::log::parse_frame;

use super::super::{Classify, CliResult, Failure};

/// How long to wait for the bus to echo the frame back.
const CONFIRM: Duration = Duration::from_secs(2);

/// Arguments of `hil bus send`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The bus: virtual:NAME or socketcan:IFACE.
    bus: String,
    /// The frame in cansend syntax: 123#DEADBEEF, 123#DE.AD.BE.EF, 12345678#01 (extended),
    /// 123#R4 (remote), 123##1DEADBEEF (CAN FD, flags 1 = BRS).
    #[arg(value_name = "ID#DATA")]
    frame: String,
}

/// Sends the frame and waits until the bus has carried it (its own echo comes back), so
/// that exit 0 means the frame was on the bus.
pub fn run(args: Args) -> CliResult {
    let frame = parse_frame(&args.frame)
        .map_err(|e| Failure::input(format!("invalid frame \"{}\": {e}", args.frame)))?;
    let mut bus = super::open(&args.bus)?;
    bus.set_recv_own(true).runtime()?;
    bus.send(&frame)
        .with_context(|| format!("sending {}", args.frame))
        .runtime()?;
    let deadline = Instant::now() + CONFIRM;
    loop {
        match bus.recv(Some(deadline)).runtime()? {
            Some(rx) if rx.own && rx.frame == frame => return Ok(()),
            Some(_) => {}
            None => {
                return Err(anyhow!(
                    "{}: frame sent but not seen on the bus within {CONFIRM:?}",
                    args.bus
                ))
                .runtime();
            }
        }
    }
}
