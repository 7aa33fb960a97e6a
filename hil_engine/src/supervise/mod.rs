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
//! Right after the spawn `hil` forks a tiny watcher into the controller's process group,
//! which blocks reading a pipe only `hil` holds the writing end of: when `hil` is gone the
//! read returns, and the watcher kills the group (SIGTERM, a second, SIGKILL). It does
//! nothing but async-signal-safe calls, and dies with the group when `hil` stops it
//! normally. It is `hil`'s own child, not the controller's, so that `hil` reaps it: a
//! watcher orphaned to an init that does not reap (a container's) would leave a zombie
//! in the group, and "the group is gone" would never hold.
//!
//! Why a SIGCHLD counter: the tick loop asks after the controller every tick, and a
//! `waitpid` per tick is a system call per tick (a few per cent of a lockstep tick).
//! [`Supervised::poll`] calls it only when a SIGCHLD arrived since it last looked.

pub mod output;
pub mod preload;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::PipeWriter;
use std::os::fd::{AsRawFd, OwnedFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};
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
    /// It cannot run under the CAN preload library ([`preload`]): invalid input.
    #[error("[controller.preload]: {0}")]
    Preload(String),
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
    /// [`CHILD_EVENTS`] when [`poll`](Self::poll) last asked (`None`: ask every time).
    polled_at: Option<usize>,
    stopped_by_us: bool,
    copiers: Vec<output::Copier>,
    /// The death watch ([`DeathWatch`]), reaped in [`stop`](Self::stop).
    watch: Option<DeathWatch>,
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
        // The SIGCHLD counter runs before the child does: its end cannot go uncounted.
        child_events();
        let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
            program: spec.argv[0].clone(),
            source,
        })?;
        drop(cmd);
        let pgid = child.id() as libc::pid_t;
        // Without a watcher (no pipe, fork failed) the run still goes: only the case of
        // `hil` being killed is left uncovered.
        let watch = pipe("death watch")
            .ok()
            .and_then(|(r, w)| DeathWatch::fork(pgid, r, w));
        let copiers = vec![
            output::Copier::start(out_r, out, spec.output_limit),
            output::Copier::start(err_r, err, spec.output_limit),
        ];
        Ok(Supervised {
            child,
            pgid,
            ended: None,
            polled_at: None,
            stopped_by_us: false,
            copiers,
            watch,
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

    /// Whether it has ended, without blocking (`try_wait`, when a SIGCHLD came since the
    /// last look). Once seen, the end is kept.
    pub fn poll(&mut self) -> Option<&Ended> {
        if self.ended.is_none() {
            // Read before the wait: a child ending after it counts for the next look.
            let events = child_events();
            if events.is_none() || events != self.polled_at {
                if let Ok(Some(s)) = self.child.try_wait() {
                    self.ended = Some(Ended::from_status(s));
                }
                self.polled_at = events;
            }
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
        if let Some(w) = self.watch.take() {
            w.reap();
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

/// The watcher of a controller's process group (see the module docs): `hil`'s child, a
/// member of the group, blocked on a pipe whose writing end only `hil` holds.
#[derive(Debug)]
struct DeathWatch {
    pid: libc::pid_t,
    /// Dropped (by `hil`'s death or by [`reap`](Self::reap)), the watcher's read returns.
    _alive: PipeWriter,
}

impl DeathWatch {
    /// Forks the watcher into group `pgid`. `None` if the fork failed.
    fn fork(pgid: libc::pid_t, read: std::io::PipeReader, write: PipeWriter) -> Option<Self> {
        let read: OwnedFd = read.into();
        let fd = read.as_raw_fd();
        // SAFETY: `hil` is multithreaded, so the child calls only async-signal-safe
        // functions (setpgid, prctl, sigaction, close_range, read, kill, nanosleep, _exit)
        // on descriptors and memory it owns, and never returns.
        match unsafe { libc::fork() } {
            0 => unsafe { watch(pgid, fd) },
            -1 => None,
            pid => {
                // SAFETY: the same call as in the child, from our side too, so that the
                // watcher is in the group before anyone looks (the controller's grants).
                unsafe { libc::setpgid(pid, pgid) };
                Some(DeathWatch { pid, _alive: write })
            }
        }
    }

    /// After the group was killed: kills the watcher itself too (had it not joined the
    /// group, it would otherwise wake on the closed pipe and take a second to end) and
    /// reaps it.
    fn reap(self) {
        let pid = self.pid;
        drop(self);
        let mut status = 0;
        // SAFETY: kill and waitpid on our own child, not yet reaped (its pid is not reused).
        unsafe { libc::kill(pid, libc::SIGKILL) };
        while unsafe { libc::waitpid(pid, &mut status, 0) } == -1
            && std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR)
        {}
    }
}

/// SIGCHLDs this process received (see the module's docs).
static CHILD_EVENTS: AtomicUsize = AtomicUsize::new(0);

/// The SIGCHLD count, the handler installed on first use; `None` if it cannot be (then
/// every look is a `waitpid`).
fn child_events() -> Option<usize> {
    static INSTALLED: OnceLock<bool> = OnceLock::new();
    let installed = *INSTALLED.get_or_init(|| {
        // SAFETY: the action is one atomic increment, async-signal-safe; signal-hook
        // chains any handler installed before.
        unsafe {
            signal_hook::low_level::register(libc::SIGCHLD, || {
                CHILD_EVENTS.fetch_add(1, Ordering::SeqCst);
            })
        }
        .is_ok()
    });
    installed.then(|| CHILD_EVENTS.load(Ordering::SeqCst))
}

/// The watcher's whole life, in the forked child of a multithreaded `hil`: joins group
/// `pgid`, waits for EOF on `fd`, then kills the group.
///
/// # Safety
/// Only in the child of `fork`; `fd` the reading end of the watch pipe.
unsafe fn watch(pgid: libc::pid_t, fd: libc::c_int) -> ! {
    // SAFETY: see the caller; only async-signal-safe calls.
    unsafe {
        libc::setpgid(0, pgid);
        // Named so that the real-time grants leave it out.
        libc::prctl(libc::PR_SET_NAME, c"hil-deathwatch".as_ptr());
        // The SIGTERM it sends to its group must not end it before its SIGKILL.
        let mut ignore: libc::sigaction = std::mem::zeroed();
        ignore.sa_sigaction = libc::SIG_IGN;
        libc::sigaction(libc::SIGTERM, &ignore, std::ptr::null_mut());
        libc::sigaction(libc::SIGINT, &ignore, std::ptr::null_mut());
        // It holds nothing but its pipe, so that no stream, socket or other run's pipe
        // waits for it (the test reading hil's stderr to its end, say).
        let w = fd as libc::c_uint;
        if w > 0 {
            libc::syscall(libc::SYS_close_range, 0u32, w - 1, 0u32);
        }
        libc::syscall(libc::SYS_close_range, w + 1, u32::MAX, 0u32);
        let mut b = 0u8;
        loop {
            let n = libc::read(fd, (&raw mut b).cast(), 1);
            if n >= 0 || *libc::__errno_location() != libc::EINTR {
                break;
            }
        }
        // EOF (hil is gone) or an error: the group goes.
        libc::kill(-pgid, libc::SIGTERM);
        let second = libc::timespec {
            tv_sec: 1,
            tv_nsec: 0,
        };
        libc::nanosleep(&second, std::ptr::null_mut());
        libc::kill(-pgid, libc::SIGKILL);
        libc::_exit(0);
    }
}
