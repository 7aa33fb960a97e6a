//! The controller process: spawned, watched, always stopped and reaped.
//!
//! Why a process group: a controller is often a shell script or a launcher that starts
//! the real binary as a child. Killing only the pid we spawned would orphan the real
//! controller, which would then sit on the bus of the next run. The controller is
//! therefore the leader of its own process group (`process_group(0)`), and stopping it
//! signals the whole group: SIGTERM, a grace period, then SIGKILL, then `wait` so that
//! no zombie is left. Its own group also keeps a Ctrl-C at the terminal from reaching
//! it directly: the harness decides when the controller stops, after it has flushed
//! what it recorded.
//!
//! Its stdout and stderr go to files in the run directory (`controller.stdout`,
//! `controller.stderr`), never to the harness's terminal, so that a chatty controller
//! cannot corrupt the summary and its output is evidence kept with the run.

use std::collections::BTreeMap;
use std::fs::File;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;

/// Why the controller could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// Its output files could not be created.
    #[error("cannot create {}: {source}", path.display())]
    OutputFile {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `exec` failed.
    #[error("cannot start controller `{program}`: {source}")]
    Spawn {
        /// argv\[0\].
        program: String,
        /// Why.
        source: std::io::Error,
    },
}

/// How the controller ended, as reports say it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ended {
    /// Exited with this code.
    Exited(i32),
    /// Killed by this signal.
    Signalled(i32),
}

impl Ended {
    fn from_status(s: ExitStatus) -> Ended {
        match (s.code(), s.signal()) {
            (Some(c), _) => Ended::Exited(c),
            (None, Some(sig)) => Ended::Signalled(sig),
            (None, None) => Ended::Exited(-1),
        }
    }
}

impl std::fmt::Display for Ended {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Ended::Exited(c) => write!(f, "exited with status {c}"),
            Ended::Signalled(s) => write!(f, "killed by signal {s} ({})", signal_name(*s)),
        }
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGABRT => "SIGABRT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGILL => "SIGILL",
        libc::SIGPIPE => "SIGPIPE",
        _ => "signal",
    }
}

/// What to start.
#[derive(Debug, Clone)]
pub struct ControllerSpec {
    /// argv, placeholders already substituted.
    pub argv: Vec<String>,
    /// Extra environment.
    pub env: BTreeMap<String, String>,
    /// Working directory.
    pub cwd: Option<PathBuf>,
}

/// A running (or finished) controller process, leader of its own process group.
#[derive(Debug)]
pub struct Supervised {
    child: Child,
    pgid: libc::pid_t,
    ended: Option<Ended>,
    stopped_by_us: bool,
}

impl Supervised {
    /// Starts the controller with stdout/stderr to `controller.stdout`/`.stderr` in `dir`.
    pub fn spawn(spec: &ControllerSpec, dir: &Path) -> Result<Supervised, SuperviseError> {
        let file = |name: &str| {
            let path = dir.join(name);
            File::create(&path).map_err(|source| SuperviseError::OutputFile { path, source })
        };
        let (out, err) = (file("controller.stdout")?, file("controller.stderr")?);
        let mut cmd = Command::new(&spec.argv[0]);
        cmd.args(&spec.argv[1..])
            .envs(&spec.env)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .process_group(0);
        if let Some(c) = &spec.cwd {
            cmd.current_dir(c);
        }
        let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
            program: spec.argv[0].clone(),
            source,
        })?;
        let pgid = child.id() as libc::pid_t;
        Ok(Supervised {
            child,
            pgid,
            ended: None,
            stopped_by_us: false,
        })
    }

    /// Pins the controller process to `cpu` (`sched_setaffinity`); what it starts from
    /// now on inherits the pinning.
    pub fn pin(&self, cpu: usize) -> std::io::Result<()> {
        crate::realtime::sched::pin(self.pgid, cpu)
    }

    /// Puts the controller's main thread under `SCHED_FIFO` at `priority`.
    pub fn set_fifo(&self, priority: i32) -> std::io::Result<()> {
        crate::realtime::sched::set_fifo(self.pgid, priority)
    }

    /// The controller's pid (= its process group id).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it has ended, without blocking (`try_wait`). Once seen, the end is kept.
    pub fn poll(&mut self) -> Option<&Ended> {
        if self.ended.is_none()
            && let Ok(Some(s)) = self.child.try_wait()
        {
            self.ended = Some(Ended::from_status(s));
        }
        self.ended.as_ref()
    }

    /// Gives the controller up to `wait` to exit by itself (after it was told the run is
    /// over), then [`stop`](Self::stop)s it.
    pub fn finish(&mut self, wait: Duration, grace: Duration) -> (Ended, bool) {
        let deadline = Instant::now() + wait;
        while self.poll().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
        }
        self.stop(grace)
    }

    /// Stops the whole process group: SIGTERM, up to `grace` for it to exit, SIGKILL;
    /// then reaps the leader. Returns how the leader ended, and whether it ended on its
    /// own before we stopped it (`false`) or because we did (`true`).
    pub fn stop(&mut self, grace: Duration) -> (Ended, bool) {
        if self.poll().is_none() {
            self.stopped_by_us = true;
            self.signal_group(Signal::SIGTERM);
            let deadline = Instant::now() + grace;
            while self.poll().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        // Whatever the leader did, nothing of its group may outlive the run.
        self.signal_group(Signal::SIGKILL);
        if self.ended.is_none()
            && let Ok(s) = self.child.wait()
        {
            self.ended = Some(Ended::from_status(s));
        }
        (
            self.ended.clone().unwrap_or(Ended::Exited(-1)),
            self.stopped_by_us,
        )
    }

    fn signal_group(&self, sig: Signal) {
        // The group we created; ESRCH (group gone) is fine.
        let _ = killpg(Pid::from_raw(self.pgid), sig);
    }
}

impl Drop for Supervised {
    fn drop(&mut self) {
        self.stop(Duration::from_millis(200));
    }
}
