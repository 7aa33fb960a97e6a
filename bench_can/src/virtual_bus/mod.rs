//! The user-space virtual CAN bus: a real multi-process bus for kernels without CAN.
//!
//! Most machines that build and test this project (containers, CI runners, WSL) have no
//! `vcan` module, yet the controller under test is a separate process that must join the
//! same bus as the plant. This bus serves there:
//!
//! * A **broker** ([`Host`]) owns a `SOCK_SEQPACKET` Unix socket at
//!   `<dir>/<name>.sock`, where `<dir>` is private to the user (mode 0700, not a
//!   symlink, checked before every use: see [`socket_dir`]). Any number of processes join it as [`Client`]s. A stale socket
//!   left by a dead broker is detected (nobody answers) and replaced, and the first
//!   broker of a process clears the directory of the stale sockets of dead processes'
//!   fresh names ([`remove_stale_sockets`]).
//! * Frames travel in SocketCAN's `can_frame`/`canfd_frame` byte layout
//!   ([`message`]), and are delivered to every *other* participant in the order the
//!   wire carries them, with SocketCAN semantics: per-participant filters applied in the
//!   broker, receive-own-messages off by default, error frames only on request.
//! * The broker **models the wire** ([`crate::wire_model`]): bit rate (default 1 Mbit/s),
//!   each frame's exact length with stuff bits, arbitration by id among frames pending
//!   at the same time, per-frame wire time, bus load. Receive timestamps are the modelled
//!   end of frame.
//! * **Virtual time**: once a participant (the lockstep runner) sets the clock, the bus
//!   stamps frames from that clock instead of the wall clock, so a lockstep run's log
//!   is the same bit for bit every time.
//! * **Batched delivery** (opt-in, [`HostConfig::batch_sends`]): the frames a hosting
//!   runner sends in one tick reach each participant as one socket record
//!   ([`message::Kind::FrameBatch`]) when the host next waits, instead of one record per
//!   frame — one `send(2)`/`recv(2)` pair per tick, same order, stamps and filters.
//! * **Waiting**: a participant that waits first spins for a short window
//!   (`HIL_VBUS_SPIN_US`, default 200 us) of non-blocking polls with a `sched_yield`
//!   between them — quick to answer on an idle machine, polite on a loaded one — then
//!   blocks.
//!
//! The broker can be embedded ([`Host`], driven by the thread that owns it — the harness
//! hosts the bus itself and so reaches the controller in one socket hop — or
//! [`BrokerThread`], on a thread of its own) or run standalone (`hil bus serve NAME`).
//! A participant that stops reading does not stall the others: the broker keeps a
//! bounded backlog per participant and counts what it had to drop.

mod broker;
mod client;
pub mod message;
mod seqpacket;

use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::path::{Path, PathBuf};

pub use broker::{BrokerEvent, BrokerThread, EventKind, Host, HostConfig};
pub use client::Client;
pub use message::Stats;

use crate::error::OpenError;
use crate::sys;

/// Environment variable that overrides the socket directory.
pub const DIR_ENV: &str = "HIL_VBUS_DIR";

/// The directory holding the bus sockets: `$HIL_VBUS_DIR`, else
/// `$XDG_RUNTIME_DIR/hil-vbus` (when `$XDG_RUNTIME_DIR` is an absolute path to a
/// directory of ours that nobody else may write to, as the XDG spec has it), else
/// `$TMPDIR/hil-vbus-<uid>` (`/tmp/hil-vbus-<uid>`). It must pass
/// [`ensure_private_dir`]: whoever can create sockets there could impersonate the plant.
pub fn socket_dir() -> Result<PathBuf, OpenError> {
    let uid = sys::euid();
    let dir = if let Some(d) = std::env::var_os(DIR_ENV) {
        PathBuf::from(d)
    } else if let Some(x) = runtime_dir(uid) {
        x.join("hil-vbus")
    } else {
        std::env::temp_dir().join(format!("hil-vbus-{uid}"))
    };
    ensure_private_dir(&dir)?;
    Ok(dir)
}

/// `$XDG_RUNTIME_DIR` if it can be trusted: absolute, a directory, ours, not writable by
/// group or others. (Under `sudo -E` it is the invoking user's: then not ours, and the
/// sockets go to the temporary directory instead.)
fn runtime_dir(uid: u32) -> Option<PathBuf> {
    let x = PathBuf::from(std::env::var_os("XDG_RUNTIME_DIR")?);
    let meta = std::fs::metadata(&x).ok()?;
    (x.is_absolute() && meta.is_dir() && meta.uid() == uid && meta.mode() & 0o022 == 0).then_some(x)
}

/// Makes sure `dir` is a directory private to this user, creating it if need be, and
/// refuses it otherwise: created with `mkdir(dir, 0700)` (its parents with the usual
/// mode), then checked with `lstat` — not a symbolic link, a directory, owned by our
/// effective uid, no access for group or others. Nothing is changed in a directory
/// that fails: a symlink planted as `/tmp/hil-vbus-0` by another user must not make
/// root chmod, or create sockets in, whatever it points to.
///
/// Why checking once is enough: to swap the directory for another after the check one
/// must rename or remove it in its parent, which the sticky `/tmp` allows only its owner
/// (us) and root, `$XDG_RUNTIME_DIR` (ours) only us; `$HIL_VBUS_DIR` is the user's
/// choice, its parent should be as safe.
pub fn ensure_private_dir(dir: &Path) -> Result<(), OpenError> {
    let bad = |what: String| OpenError::BadDirectory {
        path: dir.to_path_buf(),
        what,
    };
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| {
            bad(format!(
                "cannot create its parent {}: {e}",
                parent.display()
            ))
        })?;
    }
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(bad(format!("cannot create: {e}"))),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(|e| bad(e.to_string()))?;
    let uid = sys::euid();
    let remedy = "remove it (after looking at who made it and why) or set HIL_VBUS_DIR to a \
                  private directory";
    if meta.file_type().is_symlink() {
        let to = std::fs::read_link(dir)
            .map(|t| format!(" (to {})", t.display()))
            .unwrap_or_default();
        return Err(bad(format!(
            "is a symbolic link{to}, owned by uid {}; refusing to follow it: {remedy}",
            meta.uid()
        )));
    }
    if !meta.is_dir() {
        return Err(bad(format!("is not a directory: {remedy}")));
    }
    if meta.uid() != uid {
        return Err(bad(format!(
            "owned by uid {}, not by us (uid {uid}): {remedy}",
            meta.uid()
        )));
    }
    if meta.mode() & 0o077 != 0 {
        return Err(bad(format!(
            "mode {:04o} lets group or others in (they could have planted sockets): check \
             what is in it, then `chmod 700 {}`, or remove it",
            meta.mode() & 0o7777,
            dir.display()
        )));
    }
    Ok(())
}

/// A socket file younger than this is never taken for stale: a broker binds its socket
/// and listens on it a moment later, and in between nobody answers it either.
const STALE_AFTER: std::time::Duration = std::time::Duration::from_secs(5);

/// Removes from `dir` the sockets of crashed brokers under [`fresh_name`]s and returns
/// them: `hil run`'s `hil-run-<pid>-<n>.sock` of a run killed by SIGKILL or a power cut,
/// which no later run reuses (a bus served under a name of its own is replaced when it is
/// next served). Such a socket is removed only when all of these hold: the process
/// `<pid>` is gone, the file is older than a few seconds, and a connect to it is refused
/// (`ECONNREFUSED`: no listener). A live one answers otherwise (even one too busy to
/// accept, its queue full) and is kept; live processes' buses are not even knocked on.
/// [`Host::bind`] does this once per process.
pub fn remove_stale_sockets(dir: &Path) -> Vec<PathBuf> {
    use std::os::unix::fs::FileTypeExt;
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let Some(pid) = fresh_name_pid(&path) else {
            continue;
        };
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let old = meta
            .modified()
            .ok()
            .and_then(|m| m.elapsed().ok())
            .is_some_and(|age| age >= STALE_AFTER);
        if meta.file_type().is_socket()
            && old
            && !sys::process_exists(pid)
            && matches!(seqpacket::probe(&path), seqpacket::Probe::Nobody)
            && std::fs::remove_file(&path).is_ok()
        {
            removed.push(path);
        }
    }
    removed
}

/// The pid in a socket named by [`fresh_name`], `<prefix>-<pid>-<counter>.sock`.
fn fresh_name_pid(path: &Path) -> Option<i32> {
    if path.extension()? != "sock" {
        return None;
    }
    let stem = path.file_stem()?.to_str()?;
    let mut parts = stem.rsplitn(3, '-');
    let (counter, pid, prefix) = (parts.next()?, parts.next()?, parts.next()?);
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    (digits(counter) && !prefix.is_empty())
        .then(|| pid.parse().ok().filter(|_| digits(pid)))
        .flatten()
}

/// The socket of bus `name`.
pub fn socket_path(name: &str) -> Result<PathBuf, OpenError> {
    let path = socket_dir()?.join(format!("{name}.sock"));
    // sun_path holds 108 bytes including the NUL.
    if path.as_os_str().len() > 107 {
        return Err(OpenError::BadDirectory {
            path: path.clone(),
            what: format!(
                "socket path is {} bytes; Unix sockets allow 107: set {DIR_ENV} shorter",
                path.as_os_str().len()
            ),
        });
    }
    Ok(path)
}

/// A bus name nobody else uses: `<prefix>-<pid>-<counter>`.
pub fn fresh_name(prefix: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    format!(
        "{prefix}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}
