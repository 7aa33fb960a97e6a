//! Parsing, dispatch and exit codes of `hil`.
//!
//! Subcommand groups are modules (`bus`, `run`, `check`; the rest join them as
//! siblings): each declares its clap arguments and a `run` returning [`CliResult`], and
//! says by the error's [`Exit`] class whether a failure is the user's input (2) or the
//! world (1). A panic is a bug in `hil` and exits 4. The work itself is in the
//! `harness` library; these modules only parse, dispatch and print.

mod bus;
mod campaign;
mod check;
mod exit;
mod identify;
mod paper;
mod rerun;
mod run;
mod signals;
mod tune;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub use exit::{Classify, CliResult, Exit, Failure};

const EXIT_CODES: &str = "\
Exit codes:
  0  success (hil run: every criterion passed)
  1  runtime failure (bus gone, no such bus, I/O error); hil run: a criterion failed
  2  invalid input (bad arguments or scenario, malformed ID#DATA or filter, unreadable log
     or DBC; with file:line:field)
  3  hil run: controller fault (crash, exit, no heartbeat, safe-state trip)
  4  internal error (a bug in hil, or the run could not be carried out: please report it)
  130  hil run: aborted by SIGINT/SIGTERM (report.json says `aborted`)";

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
    /// Run a scenario against a controller (lockstep) and report the verdict.
    #[command(after_help = EXIT_CODES)]
    Run(run::Args),
    /// Run a campaign (fault matrix, sweep, Monte Carlo) in parallel, resumable, sharded;
    /// `merge` joins shards. Exit: 0 pass, 1 campaign criteria failed, 2 invalid input,
    /// 4 a run could not be carried out, 130 interrupted.
    Campaign(campaign::Args),
    /// Validate a scenario (.toml) or a DBC (.dbc) without running it.
    #[command(after_help = EXIT_CODES)]
    Check(check::Args),
    /// Identify the plant (or a recorded signals file): fit the paper's G1 and G2 and
    /// print them beside the paper's.
    #[command(after_help = EXIT_CODES)]
    Identify(identify::Args),
    /// Tune a controller's gains by the paper's PSO, one lockstep run per particle and scenario.
    #[command(after_help = EXIT_CODES)]
    Tune(tune::Args),
    /// Reproduce the paper's comparison: PID, PSO-SMBC, PSO-NNDO-SMBC on its four cases.
    #[command(after_help = paper::EXIT_CODES)]
    Paper(paper::Args),
    /// Build the rerun recording of a finished run from its files (default:
    /// recording.rrd in the run directory), or stream it to a viewer.
    #[command(after_help = EXIT_CODES)]
    View(rerun::ViewArgs),
}

fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Bus(cmd) => bus::run(cmd),
        Command::Run(a) => run::run(a),
        Command::Campaign(a) => campaign::run(a),
        Command::Check(a) => check::run(a),
        Command::Identify(a) => identify::run(a),
        Command::Tune(a) => tune::run(a),
        Command::Paper(a) => paper::run(a),
        Command::View(a) => rerun::view(a),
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
