//! Exit codes and the error type subcommands return.

use std::fmt::Display;
use std::process::ExitCode;

/// What kind of failure ended `hil`, and so its exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// 0: success.
    Ok,
    /// 1: the world failed (bus gone, I/O error, no such bus).
    Runtime,
    /// 2: the input is wrong (arguments, frame syntax, a malformed file).
    Input,
    /// 3: the controller under test failed to start or died.
    ControllerFault,
    /// 4: a bug in `hil`.
    Internal,
    /// `hil run`'s verdict (1 fail, 3 controller fault, 130 aborted).
    Verdict(u8),
}

impl Exit {
    /// The numeric code.
    pub fn code(self) -> u8 {
        match self {
            Exit::Ok => 0,
            Exit::Runtime => 1,
            Exit::Input => 2,
            Exit::ControllerFault => 3,
            Exit::Internal => 4,
            Exit::Verdict(c) => c,
        }
    }
}

impl From<Exit> for ExitCode {
    fn from(e: Exit) -> Self {
        ExitCode::from(e.code())
    }
}

/// A failure with its class.
#[derive(Debug)]
pub struct Failure {
    /// The exit code it gives.
    pub exit: Exit,
    /// What happened.
    pub error: anyhow::Error,
}

impl Failure {
    /// Invalid input with this message.
    pub fn input(msg: impl Display) -> Self {
        Failure {
            exit: Exit::Input,
            error: anyhow::anyhow!("{msg}"),
        }
    }
}

/// What subcommands return.
pub type CliResult<T = ()> = Result<T, Failure>;

/// Classifies an error by where it came from.
pub trait Classify<T> {
    /// The user's input is wrong: exit 2.
    fn input(self) -> CliResult<T>;
    /// The world failed: exit 1.
    fn runtime(self) -> CliResult<T>;
    /// `hil` itself is wrong: exit 4.
    fn internal(self) -> CliResult<T>;
}

impl<T, E: Into<anyhow::Error>> Classify<T> for Result<T, E> {
    fn input(self) -> CliResult<T> {
        self.map_err(|e| Failure {
            exit: Exit::Input,
            error: e.into(),
        })
    }
    fn runtime(self) -> CliResult<T> {
        self.map_err(|e| Failure {
            exit: Exit::Runtime,
            error: e.into(),
        })
    }
    fn internal(self) -> CliResult<T> {
        self.map_err(|e| Failure {
            exit: Exit::Internal,
            error: e.into(),
        })
    }
}
