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
//! cannot corrupt the summary and its output is evidence kept with the run; each
//! through a cap ([`output`]), so that it cannot fill the disk either.
//!
//! Why a death watch: if `hil` itself is killed (SIGKILL, an OOM kill, a CI runner's
//! timeout) it cannot stop anything, and a controller that ignores the bus would run on.
//! Between fork and exec the controller forks a tiny watcher of its own group, which
//! blocks reading a pipe only `hil` holds the writing end of: when `hil` is gone the read
//! returns, and the watcher kills the group (SIGTERM, a second, SIGKILL). It does nothing
//! but async-signal-safe calls, and dies with the group when `hil` stops it normally.

pub mod output;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::PipeWriter;
use std::os::fd::{AsRawFd, OwnedFd};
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
    /// Cap on each of stdout and stderr, bytes ([`output`]).
    pub output_limit: u64,
}

/// A running (or finished) controller process, leader of its own process group.
#[derive(Debug)]
pub struct Supervised {
    child: Child,
    pgid: libc::pid_t,
    ended: Option<Ended>,
    stopped_by_us: bool,
    copiers: Vec<output::Copier>,
    /// The writing end of the death watch's pipe: dropped, the watcher kills the group.
    _watch: PipeWriter,
}

impl Supervised {
    /// Starts the controller with stdout/stderr to `controller.stdout`/`.stderr` in `dir`.
    pub fn spawn(spec: &ControllerSpec, dir: &Path) -> Result<Supervised, SuperviseError> {
        let file = |name: &str| {
            let path = dir.join(name);
            File::create(&path).map_err(|source| SuperviseError::OutputFile { path, source })
        };
        let (out, err) = (file("controller.stdout")?, file("controller.stderr")?);
        let pipe = |what: &str| {
            std::io::pipe().map_err(|source| SuperviseError::Spawn {
                program: format!("{} ({what})", spec.argv[0]),
                source,
            })
        };
        let (out_r, out_w) = pipe("stdout pipe")?;
        let (err_r, err_w) = pipe("stderr pipe")?;
        let (watch_r, watch_w) = pipe("death watch")?;
        let watch_fd: OwnedFd = watch_r.into();
        let (watch_raw, keep) = (watch_fd.as_raw_fd(), watch_w.as_raw_fd());
        let mut cmd = Command::new(&spec.argv[0]);
        cmd.args(&spec.argv[1..])
            .envs(&spec.env)
            .stdin(Stdio::null())
            .stdout(out_w)
            .stderr(err_w)
            .process_group(0);
        if let Some(c) = &spec.cwd {
            cmd.current_dir(c);
        }
        // SAFETY: the closure runs in the forked child before exec and calls only
        // async-signal-safe functions (close, fork, read, kill, nanosleep, _exit).
        unsafe {
            cmd.pre_exec(move || {
                death_watch(watch_raw, keep);
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
            program: spec.argv[0].clone(),
            source,
        })?;
        drop(cmd);
        drop(watch_fd);
        let pgid = child.id() as libc::pid_t;
        let copiers = vec![
            output::Copier::start(out_r, out, spec.output_limit),
            output::Copier::start(err_r, err, spec.output_limit),
        ];
        Ok(Supervised {
            child,
            pgid,
            ended: None,
            stopped_by_us: false,
            copiers,
            _watch: watch_w,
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
        // The group is gone: its output ends; the files complete.
        for c in &mut self.copiers {
            c.finish(Duration::from_secs(1));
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

/// In the forked child, before exec: forks the watcher of the child's process group (see
/// the module docs). `watch` is the reading end of the death watch's pipe, `keep` the
/// writing end, which only `hil` may hold (closed here in both processes).
fn death_watch(watch: libc::c_int, keep: libc::c_int) {
    // SAFETY: plain syscalls on descriptors this process owns; only async-signal-safe
    // calls, as between fork and exec in a multithreaded program.
    unsafe {
        libc::close(keep);
        match libc::fork() {
            0 => {
                // The watcher: in the child's process group (set before pre_exec runs).
                // It holds nothing but its pipe, so that no other stream or socket of
                // this run (or of another run spawning at the same time) waits for it.
                let w = watch as libc::c_uint;
                if w > 0 {
                    libc::syscall(libc::SYS_close_range, 0u32, w - 1, 0u32);
                }
                libc::syscall(libc::SYS_close_range, w + 1, u32::MAX, 0u32);
                let mut b = 0u8;
                loop {
                    let n = libc::read(watch, (&raw mut b).cast(), 1);
                    if n >= 0 || *libc::__errno_location() != libc::EINTR {
                        break;
                    }
                }
                // EOF (hil is gone) or an error: the group goes.
                libc::kill(0, libc::SIGTERM);
                let second = libc::timespec {
                    tv_sec: 1,
                    tv_nsec: 0,
                };
                libc::nanosleep(&second, std::ptr::null_mut());
                libc::kill(0, libc::SIGKILL);
                libc::_exit(0);
            }
            _ => {
                // The controller (or, if fork failed, still the controller, unwatched).
                libc::close(watch);
            }
        }
    }
}
