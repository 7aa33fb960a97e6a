//! The preload library against programs the project did not write: Debian's can-utils
//! (`candump`, `cansend`, `cangen`, `canplayer`) and python-can in an unmodified
//! `python3`, each started with `LD_PRELOAD` on this machine's kernel, which has no CAN.
//! The other end of the bus is the project's broker, hosted by the test itself.
//!
//! can-utils missing: each test says SKIPPED and passes, except under
//! `HIL_REQUIRE_CAN_UTILS=1` (set by `scripts/test`, which installs them), where it
//! fails. Python: `$HIL_PYTHON` (scripts/test's `.venv` with python-can).

mod errors;
mod python;
mod tools;

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use bench_can::virtual_bus::{Host, HostConfig, fresh_name};
use bench_can::{CanAnyFrame, CanBus};

/// The library this build made: `target/<profile>/deps/libhil_can_preload.so`, beside
/// this test binary (cargo builds it there with this crate's tests; the copy in
/// `target/<profile>/` is refreshed by `cargo build` only).
pub fn library() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let deps = exe.parent().expect("target/<profile>/deps/it-*");
    let lib = deps.join("libhil_can_preload.so");
    assert!(
        lib.exists(),
        "{} is missing: cargo builds it with this crate's tests",
        lib.display()
    );
    lib
}

/// A program on `PATH`, or `None` after saying why the test does nothing.
pub fn tool(test: &str, name: &str) -> Option<PathBuf> {
    let found = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(name))
            .find(|f| f.is_file())
    });
    if found.is_none() {
        assert!(
            std::env::var_os("HIL_REQUIRE_CAN_UTILS").is_none(),
            "HIL_REQUIRE_CAN_UTILS is set but {name} is not on PATH (apt install can-utils)"
        );
        eprintln!("{test}: SKIPPED: {name} is not on PATH (apt install can-utils)");
    }
    found
}

/// A bus hosted by the test thread (it is served while the test waits on it).
pub struct Bus {
    pub host: Host,
    pub name: String,
}

impl Default for Bus {
    fn default() -> Bus {
        Bus::new()
    }
}

impl Bus {
    pub fn new() -> Bus {
        let name = fresh_name("preload");
        let host = Host::bind(&name, HostConfig::default()).expect("host the bus");
        Bus { host, name }
    }

    /// `HIL_CAN_MAP` mapping `vcan0` to this bus.
    pub fn map(&self) -> String {
        format!("vcan0=virtual:{}", self.name)
    }

    /// A command under the library with this bus as `vcan0`.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("LD_PRELOAD", library())
            .env("HIL_CAN_MAP", self.map())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    }

    /// Serves until `n` participants have joined through the library and said hello (so
    /// their options are in place), or panics.
    pub fn await_participants(&mut self, n: usize) {
        let deadline = Instant::now() + Duration::from_secs(20);
        let joined = |h: &Host| {
            h.participant_labels()
                .iter()
                .filter(|l| l.contains("LD_PRELOAD"))
                .count()
        };
        while joined(&self.host) < n {
            assert!(
                Instant::now() < deadline,
                "{n} participants did not join bus {} within 20 s: {:?}",
                self.name,
                self.host.participant_labels()
            );
            self.serve(Duration::from_millis(10));
        }
        // The options they sent after their Hello are read in the next rounds.
        self.serve(Duration::from_millis(50));
    }

    /// Serves the bus for `d`.
    pub fn serve(&mut self, d: Duration) {
        self.host
            .serve_until(Some(Instant::now() + d))
            .expect("serve the bus");
    }

    /// Receives frames until `n` arrived or `timeout` passed.
    pub fn receive(&mut self, n: usize, timeout: Duration) -> Vec<CanAnyFrame> {
        let deadline = Instant::now() + timeout;
        let mut got = Vec::new();
        while got.len() < n {
            match self.host.recv(Some(deadline)).expect("receive") {
                Some(r) => got.push(r.frame),
                None => break,
            }
        }
        got
    }

    pub fn send(&mut self, frame: &str) {
        let f = bench_can::log::parse_frame(frame).expect("frame text");
        self.host.send(&f).expect("send");
    }
}

/// Waits for a child with a timeout (killing it then) and returns stdout and stderr.
pub fn finish(mut child: Child, timeout: Duration) -> (std::process::ExitStatus, String, String) {
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            break child.wait().expect("wait");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let out = child.wait_with_output().expect("output");
    (
        status,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Sends SIGINT (candump and cangen stop and flush on it).
pub fn interrupt(child: &Child) {
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
}

/// The frame of a `candump -L` line's `ID#DATA` field.
pub fn frame_text(f: &CanAnyFrame) -> String {
    bench_can::log::format_frame(f)
}
