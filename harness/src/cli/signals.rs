//! SIGINT and SIGTERM as a flag that long-running loops poll.
//!
//! `signal-hook` rather than `ctrlc`: it handles SIGTERM (what `kill`, systemd and CI
//! runners send) as well as SIGINT without extra features, sets an atomic flag from the
//! handler instead of running a closure on a thread of its own, and lets a second signal
//! end the process at once when a stop hangs. The loops (`serve`, `dump`) already wake
//! every 100 ms, so polling a flag costs nothing and keeps shutdown on the main thread,
//! where the socket is removed and the log is flushed.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use signal_hook::flag;

/// Set once SIGINT, SIGTERM or SIGHUP has arrived.
#[derive(Debug, Clone)]
pub struct Stop(Arc<AtomicBool>);

impl Stop {
    /// Installs the handlers. A second signal exits with status 1 at once.
    pub fn install() -> std::io::Result<Stop> {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [SIGINT, SIGTERM, SIGHUP] {
            // Order matters: the conditional shutdown sees the flag the first signal set.
            flag::register_conditional_shutdown(sig, 1, Arc::clone(&flag))?;
            flag::register(sig, Arc::clone(&flag))?;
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
