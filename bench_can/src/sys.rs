//! Small POSIX helpers shared by the socket backends.

use std::io;
use std::time::Instant;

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
