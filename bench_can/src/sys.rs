//! Small POSIX helpers shared by the socket backends.

use std::io;
use std::time::Instant;

/// Whether `e` is running out of file descriptors: this process's (`EMFILE`, its
/// `RLIMIT_NOFILE`) or the system's (`ENFILE`).
pub fn out_of_descriptors(e: &io::Error) -> bool {
    matches!(e.raw_os_error(), Some(libc::EMFILE) | Some(libc::ENFILE))
}

/// This process's limit of open files (soft `RLIMIT_NOFILE`), if it has one.
pub fn descriptor_limit() -> Option<libc::rlim_t> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one rlimit.
    let ok = unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut r) } == 0;
    (ok && r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// What to say when `who` has run out of file descriptors (`e`), naming the limit.
pub fn out_of_descriptors_text(who: &str, e: &io::Error) -> String {
    let limit = match descriptor_limit() {
        Some(n) => format!("its limit, RLIMIT_NOFILE, is {n} open files"),
        None => "RLIMIT_NOFILE is unlimited: the system's table is full".into(),
    };
    format!(
        "{who} has no file descriptor left ({e}; {limit}): raise the limit where it runs \
         (`ulimit -n`), or have fewer clients at once"
    )
}

/// One file descriptor held back for the moment a server runs out of them: then a
/// listener stays readable for ever (`accept` fails with `EMFILE` and the newcomer
/// waits in the queue), so a poll loop spins and the newcomer waits without a word.
/// Lending the reserve lets the server accept the newcomer, tell it why it is turned
/// away and hang up, which empties the queue.
pub struct DescriptorReserve(Option<std::fs::File>);

impl DescriptorReserve {
    /// Takes the reserve descriptor (of `/dev/null`).
    pub fn new() -> Self {
        DescriptorReserve(std::fs::File::open("/dev/null").ok())
    }

    /// Frees the reserve, runs `f` (which may take one descriptor, and must give it back
    /// before it returns), and takes the reserve again. `None` when there was no reserve
    /// to free (it could not be taken back last time).
    pub fn lend<T>(&mut self, f: impl FnOnce() -> T) -> Option<T> {
        drop(self.0.take()?);
        let r = f();
        *self = DescriptorReserve::new();
        Some(r)
    }
}

/// Whether process `pid` exists (ours or another user's).
pub fn process_exists(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission.
    pid > 0
        && (unsafe { libc::kill(pid, 0) } == 0
            || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
}

/// This process's effective uid.
pub fn euid() -> u32 {
    // SAFETY: geteuid has no failure mode.
    unsafe { libc::geteuid() }
}

/// Waits until one of `fds` is ready or `deadline` passes (`None`: for ever), with
/// nanosecond resolution (`ppoll`; `poll`'s milliseconds are too coarse for a 2 ms
/// control period). Returns the number of ready descriptors; `EINTR` counts as zero,
/// so callers loop until their deadline.
pub fn poll_until(fds: &mut [libc::pollfd], deadline: Option<Instant>) -> io::Result<usize> {
    let ts;
    let tsp = match deadline {
        None => std::ptr::null(),
        Some(d) => {
            let left = d.saturating_duration_since(Instant::now());
            ts = libc::timespec {
                tv_sec: left.as_secs() as libc::time_t,
                tv_nsec: left.subsec_nanos() as libc::c_long,
            };
            &ts as *const libc::timespec
        }
    };
    // SAFETY: `fds` is a valid array of pollfd; `tsp` is null or points to `ts`.
    let n = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            tsp,
            std::ptr::null(),
        )
    };
    if n < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::Interrupted {
            return Ok(0);
        }
        return Err(e);
    }
    Ok(n as usize)
}

/// Whether `deadline` has passed.
pub fn passed(deadline: Option<Instant>) -> bool {
    deadline.is_some_and(|d| Instant::now() >= d)
}

/// How long a waiting participant polls without blocking before it sleeps in `ppoll`.
///
/// Waking a process that sleeps in `ppoll` costs tens of microseconds on a loaded or
/// virtualised machine, which would dominate a lockstep tick whose answer comes back
/// within microseconds. A short spin catches that answer without a wake-up; past it,
/// the participant blocks as usual, so an idle bus costs no CPU. Set by
/// `HIL_VBUS_SPIN_US` (0 disables; default 200: long enough to bridge the harness's own work between two lockstep ticks).
pub fn spin_window() -> std::time::Duration {
    use std::sync::OnceLock;
    static SPIN: OnceLock<std::time::Duration> = OnceLock::new();
    *SPIN.get_or_init(|| {
        let us = std::env::var("HIL_VBUS_SPIN_US")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(200u64);
        std::time::Duration::from_micros(us)
    })
}

/// The end of the spin phase of a wait that started now: the spin window, but never
/// past the caller's own deadline.
pub fn spin_until(deadline: Option<Instant>) -> Instant {
    let end = Instant::now() + spin_window();
    match deadline {
        Some(d) if d < end => d,
        _ => end,
    }
}
