//! `hil bus`: CAN tools in the manner of can-utils (candump, cansend, a bus server and a
//! DBC log decoder), on any bus the registry opens (`virtual:NAME`, `socketcan:vcan0`).

mod decode;
mod dump;
mod send;
mod serve;
mod socketcand;

use clap::Subcommand;

use super::{CliResult, Failure};
use bench_can::{CanBus, OpenError};

/// The `hil bus` subcommands.
#[derive(Debug, Subcommand)]
pub enum BusCommand {
    /// Serve a virtual bus in the foreground until SIGINT/SIGTERM.
    Serve(serve::Args),
    /// Print every frame in candump -L log format (to stdout or a file).
    Dump(dump::Args),
    /// Send one frame given in cansend syntax (ID#DATA).
    Send(send::Args),
    /// Decode a candump log through a DBC: one line per frame with its signals.
    Decode(decode::Args),
    /// Serve the bus to socketcand clients (python-can's interface="socketcand") over TCP.
    Socketcand(socketcand::Args),
}

/// Runs a `hil bus` subcommand.
pub fn run(cmd: BusCommand) -> CliResult {
    match cmd {
        BusCommand::Serve(a) => serve::run(a),
        BusCommand::Dump(a) => dump::run(a),
        BusCommand::Send(a) => send::run(a),
        BusCommand::Decode(a) => decode::run(a),
        BusCommand::Socketcand(a) => socketcand::run(a),
    }
}

/// Exit class of an open error: a malformed bus string is the user's input (2); a bus
/// that is not there is the world's state (1).
pub(super) fn open_failure(e: OpenError) -> Failure {
    let exit = match e {
        OpenError::Malformed { .. }
        | OpenError::UnknownBackend { .. }
        | OpenError::BadChannel { .. } => super::Exit::Input,
        _ => super::Exit::Runtime,
    };
    Failure {
        exit,
        error: e.into(),
    }
}

/// Opens a bus by its string.
pub(super) fn open(spec: &str) -> CliResult<Box<dyn CanBus>> {
    bench_can::open(spec).map_err(open_failure)
}
