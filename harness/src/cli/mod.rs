//! Parsing, dispatch and exit codes of `hil`.
//!
//! Subcommand groups are modules (`bus` now; `run`, `check` and the rest join them as
//! siblings): each declares its clap arguments and a `run` returning [`CliResult`], and
//! says by the error's [`Exit`] class whether a failure is the user's input (2) or the
//! world (1). A panic is a bug in `hil` and exits 4.

mod bus;
mod exit;
mod signals;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub use exit::{Classify, CliResult, Exit, Failure};

const EXIT_CODES: &str = "\
Exit codes:
  0  success
  1  runtime failure (bus gone, no such bus or interface, I/O error)
  2  invalid input (bad arguments, malformed ID#DATA or filter, unreadable log or DBC, with file:line)
  4  internal error (a bug in hil: please report it)";

/// The excavator HIL harness.
#[derive(Debug, Parser)]
#[command(name = "hil", version, about, long_about = None, after_help = EXIT_CODES, after_long_help = EXIT_CODES)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// CAN bus tools: serve a virtual bus, dump, send, decode logs (like can-utils).
    #[command(subcommand, after_help = EXIT_CODES)]
    Bus(bus::BusCommand),
}

fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Bus(cmd) => bus::run(cmd),
    }
}

/// An error and its causes on one line, each cause once: library errors often repeat
/// their source's text in their own message.
fn render(error: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in error.chain() {
        let msg = cause.to_string();
        if !text.contains(&msg) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&msg);
        }
    }
    text
}

/// Runs `hil` and returns its exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            // --help and --version are not errors.
            return if e.use_stderr() {
                Exit::Input.into()
            } else {
                Exit::Ok.into()
            };
        }
    };
    std::panic::set_hook(Box::new(|info| {
        eprintln!("hil: internal error (a bug in hil, please report it): {info}");
    }));
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(cli))) {
        Ok(Ok(())) => Exit::Ok.into(),
        Ok(Err(Failure { exit, error })) => {
            eprintln!("hil: {}", render(&error));
            exit.into()
        }
        Err(_) => Exit::Internal.into(),
    }
}
