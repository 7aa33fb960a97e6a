//! `hil`: the command line of the excavator hardware-in-the-loop harness.
//!
//! Each subcommand lives in its own module under [`cli`]; this file only hands the
//! process's exit code back.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
