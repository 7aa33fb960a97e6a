//! Absolute-deadline pacing: sleep on `CLOCK_MONOTONIC` until shortly before the
//! deadline, then spin the last stretch.
//!
//! Why absolute deadlines: tick `k` is due at `t0 + k * period`, computed from the tick
//! number, never from the previous wake-up. A relative sleep ("period minus the work")
//! accumulates every wake-up error into drift; an absolute one does not, and a late tick
//! does not move the ticks after it.
//!
//! Why sleep-then-spin: `clock_nanosleep(TIMER_ABSTIME)` wakes the thread some tens of
//! microseconds after the deadline on a general-purpose kernel (timer slack, the
//! scheduler's wake-up path, a cold cache; more under a hypervisor). Sleeping until
//! `deadline - spin` and spinning on the clock from there turns that wake-up latency into
//! CPU time spent before the deadline: lateness is then bounded by how long a clock read
//! takes, as long as the wake-up error is below the spin window. The window is
//! configurable (`--spin-us`): larger costs CPU each period, smaller risks late wake-ups.

use std::time::{Duration, Instant};

/// Now on `CLOCK_MONOTONIC`, ns (the clock `std::time::Instant` uses on Linux).
pub fn mono_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The `Instant` of a `CLOCK_MONOTONIC` time in ns (for the bus's receive deadlines),
/// never before it.
pub fn instant_at(ns: u64) -> Instant {
    // The clock first, then the Instant: the Instant is then never early (by the few ns
    // between the two reads, it is late), so a wait until it never ends before `ns`.
    let now_ns = mono_now_ns();
    let now_i = Instant::now();
    if ns >= now_ns {
        now_i + Duration::from_nanos(ns - now_ns)
    } else {
        now_i
            .checked_sub(Duration::from_nanos(now_ns - ns))
            .unwrap_or(now_i)
    }
}

/// What to do next to meet a deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// Sleep until this absolute time, ns (the deadline minus the spin window).
    Sleep(u64),
    /// Inside the spin window: read the clock again.
    Spin,
    /// The deadline has passed (by `now - deadline` ns): go.
    Go,
}

/// The pacing decision at `now` for `deadline` with a spin window of `spin` (all ns).
pub fn next(now: u64, deadline: u64, spin: u64) -> Next {
    if now >= deadline {
        Next::Go
    } else if deadline - now > spin {
        Next::Sleep(deadline - spin)
    } else {
        Next::Spin
    }
}

/// The deadlines of a run: tick `k` at `t0 + k * period`, ns on `CLOCK_MONOTONIC`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// Tick 0's deadline.
    pub t0: u64,
    /// The period, ns.
    pub period: u64,
}

impl Schedule {
    /// Tick `k`'s deadline.
    pub fn deadline(&self, k: u64) -> u64 {
        self.t0 + k * self.period
    }
}

/// Waits for deadlines by sleeping, then spinning.
#[derive(Debug, Clone, Copy)]
pub struct Pacer {
    spin_ns: u64,
}

impl Pacer {
    /// A pacer that spins the last `spin` before each deadline.
    pub fn new(spin: Duration) -> Pacer {
        Pacer {
            spin_ns: spin.as_nanos() as u64,
        }
    }

    /// The spin window.
    pub fn spin(&self) -> Duration {
        Duration::from_nanos(self.spin_ns)
    }

    /// Returns at or after `deadline` (ns on `CLOCK_MONOTONIC`), with the time it woke.
    /// A deadline already passed returns at once.
    pub fn wait_until(&self, deadline: u64) -> u64 {
        loop {
            let now = mono_now_ns();
            match next(now, deadline, self.spin_ns) {
                Next::Go => return now,
                Next::Spin => std::hint::spin_loop(),
                Next::Sleep(until) => {
                    let ts = libc::timespec {
                        tv_sec: (until / 1_000_000_000) as libc::time_t,
                        tv_nsec: (until % 1_000_000_000) as libc::c_long,
                    };
                    // SAFETY: an absolute sleep on a valid timespec; EINTR just loops.
                    unsafe {
                        libc::clock_nanosleep(
                            libc::CLOCK_MONOTONIC,
                            libc::TIMER_ABSTIME,
                            &ts,
                            std::ptr::null_mut(),
                        );
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_to_the_spin_window_then_spins_then_goes() {
        // 1 ms before a deadline with a 200 us window: sleep until 200 us before it.
        assert_eq!(next(0, 1_000_000, 200_000), Next::Sleep(800_000));
        assert_eq!(next(800_000, 1_000_000, 200_000), Next::Spin);
        assert_eq!(next(999_999, 1_000_000, 200_000), Next::Spin);
        assert_eq!(next(1_000_000, 1_000_000, 200_000), Next::Go);
        assert_eq!(next(1_500_000, 1_000_000, 200_000), Next::Go);
        // No spin window: sleep right up to the deadline.
        assert_eq!(next(0, 1_000_000, 0), Next::Sleep(1_000_000));
    }

    #[test]
    fn deadlines_are_absolute_and_do_not_drift() {
        let s = Schedule {
            t0: 5_000,
            period: 2_000_000,
        };
        assert_eq!(s.deadline(0), 5_000);
        // 30 000 ticks of 2 ms = 60 s exactly, whatever happened in between.
        assert_eq!(s.deadline(30_000), 5_000 + 60_000_000_000);
    }

    #[test]
    fn never_returns_before_the_deadline() {
        let p = Pacer::new(Duration::from_micros(100));
        for spin in [0, 100] {
            let p2 = Pacer::new(Duration::from_micros(spin));
            let d = mono_now_ns() + 1_000_000;
            let woke = p2.wait_until(d);
            assert!(woke >= d && mono_now_ns() >= d);
        }
        // A passed deadline returns at once, with the time it was seen.
        let past = mono_now_ns() - 1;
        assert!(p.wait_until(past) > past);
    }

    #[test]
    fn instants_follow_the_monotonic_clock() {
        let ns = mono_now_ns() + 50_000_000;
        let i = instant_at(ns);
        let left = i.saturating_duration_since(Instant::now());
        // Up to 50 ms (less whatever time passed since), never more.
        assert!(left <= Duration::from_millis(50), "{left:?}");
        assert!(instant_at(mono_now_ns() - 1_000_000) <= Instant::now());
    }
}
