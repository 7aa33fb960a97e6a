//! SIGINT, SIGTERM and SIGHUP as a flag that long-running loops poll.
//!
//! `signal-hook` rather than `ctrlc`: it handles SIGTERM (what `kill`, systemd and CI
//! runners send) as well as SIGINT without extra features, and sets an atomic from the
//! handler instead of running a closure on a thread of its own. The loops (`serve`,
//! `dump`, the runner's ticks) poll the flag, so shutdown stays on the main thread, where
//! the controller is stopped, the socket removed and the logs flushed.
//!
//! Why a count, not "a second signal exits at once": an impatient user (or a CI runner
//! that sends SIGTERM twice) must still get the report of the aborted run, exit 130 and a
//! reaped controller; the stop it asks for is bounded anyway (the controller gets at most
//! a second between SIGTERM and SIGKILL). Only a third signal gives up on that and exits
//! with 130 at once, for the case where a stop really hangs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};

/// Signals after which `hil` exits at once, without finishing the stop.
const SIGNALS_TO_EXIT: usize = 3;

/// Set once SIGINT, SIGTERM or SIGHUP has arrived.
#[derive(Debug, Clone)]
pub struct Stop(Arc<AtomicBool>);

impl Stop {
    /// Installs the handlers: each signal sets the flag; the third exits with status 130
    /// at once.
    pub fn install() -> std::io::Result<Stop> {
        let flag = Arc::new(AtomicBool::new(false));
        let count = Arc::new(AtomicUsize::new(0));
        for sig in [SIGINT, SIGTERM, SIGHUP] {
            let (flag, count) = (Arc::clone(&flag), Arc::clone(&count));
            // SAFETY: the handler only touches atomics and calls `_exit` (through
            // `low_level::exit`), all async-signal-safe.
            unsafe {
                signal_hook::low_level::register(sig, move || {
                    flag.store(true, Ordering::SeqCst);
                    if count.fetch_add(1, Ordering::SeqCst) + 1 >= SIGNALS_TO_EXIT {
                        signal_hook::low_level::exit(130);
                    }
                })?;
            }
        }
        Ok(Stop(flag))
    }

    /// The flag itself, for library loops that poll it (the runner).
    pub fn flag(&self) -> &AtomicBool {
        &self.0
    }

    /// Whether a stop was asked for.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}
