//! Helpers shared by the integration tests.

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use bench_can::virtual_bus::{BrokerThread, HostConfig, fresh_name};

/// The `vbus-tool` binary built with this crate.
pub fn vbus_tool() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vbus-tool"))
}

/// A bus served on a thread of this process, with a unique name.
pub fn served_bus(prefix: &str) -> (BrokerThread, String) {
    let name = fresh_name(prefix);
    let broker = BrokerThread::spawn(&name, HostConfig::default()).expect("broker starts");
    (broker, name)
}

/// A running `vbus-tool` that has joined its bus.
pub struct Tool {
    /// The process.
    pub child: Child,
    out: BufReader<ChildStdout>,
}

/// Starts `vbus-tool ARGS...` and waits for its "ready" line (it has joined the bus).
pub fn spawn_tool(args: &[&str]) -> Tool {
    let mut child = vbus_tool()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("vbus-tool starts");
    let mut out = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    out.read_line(&mut line).expect("read ready line");
    assert_eq!(
        line.trim(),
        "ready",
        "vbus-tool {args:?} did not join its bus"
    );
    Tool { child, out }
}

impl Tool {
    /// Waits for the tool to exit (killing it after `timeout`, which fails the test) and
    /// returns its status and the rest of its output.
    pub fn finish(mut self, timeout: Duration) -> (ExitStatus, String) {
        let mut rest = String::new();
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                self.out.read_to_string(&mut rest).expect("read output");
                return (status, rest);
            }
            if Instant::now() > deadline {
                panic!("vbus-tool overran {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Kills the process at once (SIGKILL), as a crash would.
    pub fn kill(self) {
        drop(self);
    }
}

impl Drop for Tool {
    /// A failing test must not leave processes behind (they would hold the test
    /// runner's output pipe open).
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
