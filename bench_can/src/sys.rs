//! Small POSIX helpers shared by the socket backends.

use std::io;
use std::time::Instant;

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
