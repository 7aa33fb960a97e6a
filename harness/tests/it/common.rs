//! Running the real `hil` binary: spawn, watch stderr, signal, collect.

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The `hil` under test: the binary built with this package, or the one `HIL_UNDER_TEST`
/// names — to run the suite against an installed `hil`, or against a build from before a
/// fix to see its regression test fail. The test tools (`p_controller`, the reference
/// controller) stay this build's.
pub fn hil_path() -> std::path::PathBuf {
    std::env::var_os("HIL_UNDER_TEST")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_hil").into())
}

/// A command running [`hil_path`].
pub fn hil() -> Command {
    Command::new(hil_path())
}

/// A finished `hil`.
#[derive(Debug)]
pub struct Done {
    /// Exit code (`None`: killed by a signal).
    pub code: Option<i32>,
    /// Its stdout.
    pub stdout: String,
    /// Its stderr.
    pub stderr: String,
}

impl Done {
    /// Asserts that `hil` exited with `code`, showing its stdout and stderr if not.
    #[track_caller]
    pub fn assert_code(&self, code: i32) {
        assert_eq!(
            self.code,
            Some(code),
            "stdout:\n{}\nstderr:\n{}",
            self.stdout,
            self.stderr
        );
    }
}

/// Runs `hil ARGS` to completion (at most 30 s).
pub fn run(args: &[&str]) -> Done {
    Running::spawn(args).finish(Duration::from_secs(30))
}

/// A `hil` process still running, its stderr read line by line as it comes.
pub struct Running {
    child: Child,
    lines: Receiver<String>,
    stderr: Vec<String>,
    stdout: Option<JoinHandle<String>>,
}

impl Running {
    /// Starts `hil ARGS`.
    pub fn spawn(args: &[&str]) -> Running {
        let mut cmd = hil();
        cmd.args(args);
        Running::start(cmd)
    }

    /// Starts `cmd` (a [`hil`] with arguments, and whatever environment or limits the
    /// test gives it).
    pub fn start(mut cmd: Command) -> Running {
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("hil starts");
        let mut out = child.stdout.take().expect("stdout");
        let stdout = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        });
        let err = BufReader::new(child.stderr.take().expect("stderr"));
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in err.lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Running {
            child,
            lines,
            stderr: Vec::new(),
            stdout: Some(stdout),
        }
    }

    /// Waits for a stderr line containing `needle` and returns it.
    pub fn wait_stderr(&mut self, needle: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.stderr.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {
                    let status = self.child.try_wait().ok().flatten();
                    panic!(
                        "no stderr line with {needle:?} within {timeout:?} (exit: {status:?}); stderr so far:\n{}",
                        self.stderr.join("\n")
                    );
                }
            }
        }
    }

    /// Its pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal (SIGTERM, SIGINT) to this process only.
    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        let rc = unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        assert_eq!(rc, 0, "kill({}, {sig})", self.child.id());
    }

    /// Waits for the exit (killing it and failing the test after `timeout`).
    pub fn finish(mut self, timeout: Duration) -> Done {
        let deadline = Instant::now() + timeout;
        let status: ExitStatus = loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                break s;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "hil overran {timeout:?}; stderr:\n{}",
                    self.stderr.join("\n")
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let stdout = self
            .stdout
            .take()
            .expect("stdout thread")
            .join()
            .expect("stdout read");
        // The stderr thread ends at EOF, which follows the exit.
        while let Ok(line) = self.lines.recv_timeout(Duration::from_secs(5)) {
            self.stderr.push(line);
        }
        Done {
            code: status.code(),
            stdout,
            stderr: self.stderr.join("\n"),
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// `cmd` with `RLIMIT_NOFILE` set to `n` in the child (never in the test process).
pub fn with_descriptor_limit(cmd: &mut Command, n: u64) {
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            let r = libc::rlimit {
                rlim_cur: n as libc::rlim_t,
                rlim_max: n as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &r) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// Asserts that `text` says a process ran out of file descriptors at a limit of `n`.
#[track_caller]
pub fn assert_names_the_descriptor_limit(text: &str, n: u64) {
    assert!(
        text.contains("has no file descriptor left")
            && text.contains(&format!("RLIMIT_NOFILE, is {n} open files"))
            && text.contains("ulimit -n"),
        "{text}"
    );
}

/// `hil bus serve NAME ARGS`, once it is serving.
pub fn serve(name: &str, extra: &[&str]) -> Running {
    let mut args = vec!["bus", "serve", name];
    args.extend_from_slice(extra);
    let mut p = Running::spawn(&args);
    p.wait_stderr("serving virtual:", Duration::from_secs(20));
    p
}

/// `hil bus dump ARGS`, once it has joined its bus.
pub fn dump(args: &[&str]) -> Running {
    let mut all = vec!["bus", "dump"];
    all.extend_from_slice(args);
    let mut p = Running::spawn(&all);
    p.wait_stderr("listening on", Duration::from_secs(20));
    p
}

/// One real-time run at a time across the suite: each puts its controller (and `hil`)
/// under SCHED_FIFO on the 2 cores, and two at once take each other's CPU, so a test
/// that counts deadline misses would count the other run's load.
pub fn realtime_lock() -> std::sync::MutexGuard<'static, ()> {
    static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The workspace root.
pub fn workspace() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The `p_controller` example, built by `cargo test` next to `hil`
/// (`target/<profile>/examples/p_controller`).
pub fn p_controller() -> std::path::PathBuf {
    let hil = std::path::Path::new(env!("CARGO_BIN_EXE_hil"));
    let p = hil
        .parent()
        .expect("target/<profile>")
        .join("examples")
        .join("p_controller");
    assert!(
        p.is_file(),
        "{} is missing: `cargo test --workspace` builds it (or `cargo build -p hil_engine --examples`)",
        p.display()
    );
    p
}

/// `--controller` value running the example with `extra` arguments.
pub fn p_controller_cmd(extra: &str) -> String {
    format!("{} --bus {{bus}} {extra}", p_controller().display())
}

/// Writes a bucket scenario into `dir`: `head` at the top level, the plant's parameter
/// file by absolute path, `controller` lines in `[controller]` (whose command the tests
/// replace with `--controller`), `body` appended (reference, criteria, ...).
pub fn write_scenario(
    dir: &std::path::Path,
    name: &str,
    head: &str,
    controller: &str,
    body: &str,
) -> std::path::PathBuf {
    let params = workspace().join("fixtures/plants/bench_cylinder.toml");
    let text = format!(
        "name = \"{name}\"\nseed = 7\n{head}\n\n[plant]\nname = \"bench_cylinder\"\nparams = \"{}\"\n\
         overrides = [\"initial.position = 0.05\"]\n\n[controller]\ncommand = [\"p_controller\"]\n{controller}\n\n{body}\n",
        params.display()
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write scenario");
    path
}

/// Runs `hil ARGS` to completion within `timeout`.
pub fn run_for(args: &[&str], timeout: Duration) -> Done {
    Running::spawn(args).finish(timeout)
}

/// Parses `DIR/report.json`.
pub fn report(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("report.json")).expect("report.json");
    serde_json::from_str(&text).expect("report.json is JSON")
}

/// The reference controller `bench-controller` beside `hil`, built on demand: `cargo test
/// --workspace` builds it anyway, `cargo test -p harness` alone does not.
pub fn ensure_bench_controller() -> std::path::PathBuf {
    let hil = std::path::Path::new(env!("CARGO_BIN_EXE_hil"));
    let p = hil
        .parent()
        .expect("target/<profile>")
        .join("bench-controller");
    if !p.is_file() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let profile_dir = hil
            .parent()
            .and_then(|d| d.file_name())
            .and_then(|n| n.to_str());
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "-p", "controllers", "--bin", "bench-controller"]);
        if profile_dir == Some("release") {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("cargo runs");
        assert!(status.success(), "building bench-controller failed");
    }
    assert!(p.is_file(), "{} missing after building it", p.display());
    p
}

/// Wall time one `hil run` of these tests may take before it is killed and the test fails.
pub const RUN_TIMEOUT: Duration = Duration::from_secs(120);

/// The bucket step most run tests use, 50 -> 150 mm at 0.2 s (a `[reference.bucket]`
/// table for `write_scenario`'s body).
pub const BUCKET_STEP: &str =
    "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.15\nat = 0.2\n";

/// The arguments of `hil run SCENARIO --out OUT [--controller CMD] EXTRA...`
/// (`controller` `None`: the scenario's own command line).
pub fn run_args<'a>(
    scenario: &'a Path,
    out: &'a Path,
    controller: Option<&'a str>,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        scenario.to_str().expect("UTF-8 scenario path"),
        "--out",
        out.to_str().expect("UTF-8 output path"),
    ];
    if let Some(c) = controller {
        args.extend(["--controller", c]);
    }
    args.extend_from_slice(extra);
    args
}

/// `hil run SCENARIO --out OUT --controller CONTROLLER EXTRA...` to completion (at most
/// [`RUN_TIMEOUT`]).
pub fn hil_run(scenario: &Path, out: &Path, controller: &str, extra: &[&str]) -> Done {
    run_for(
        &run_args(scenario, out, Some(controller), extra),
        RUN_TIMEOUT,
    )
}

/// [`hil_run`] with the `p_controller` example, no extra arguments to it.
pub fn hil_run_p(scenario: &Path, out: &Path, extra: &[&str]) -> Done {
    hil_run(scenario, out, &p_controller_cmd(""), extra)
}

/// A JSON number of a report (fails the test, showing the value, if it is none).
#[track_caller]
pub fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The string field `key` of every object in the JSON array `v`, e.g. the `name` of each
/// of a report's `criteria[]`.
#[track_caller]
pub fn field_strs<'a>(v: &'a serde_json::Value, key: &str) -> Vec<&'a str> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| {
            x[key]
                .as_str()
                .unwrap_or_else(|| panic!("no string {key} in {x}"))
        })
        .collect()
}

/// A file of a run as text (fails the test naming the file if it cannot be read).
#[track_caller]
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
