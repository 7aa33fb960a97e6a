//! Which file descriptors are CAN sockets, and each socket's settings.
//!
//! A CAN socket here is a real `AF_UNIX`/`SOCK_SEQPACKET` socket connected to the bus's
//! broker, so the kernel itself answers `poll`, `select`, `epoll`, `O_NONBLOCK`,
//! `SO_RCVTIMEO`, `fork` and the rest for it; this table only remembers what makes it a
//! CAN socket: the interface it is bound to and the socket options the program set.
//! Descriptors that `dup` made share one [`CanSocket`], as they share one socket in the
//! kernel.
//!
//! Every call of the program on *any* descriptor asks this table first, so the common
//! case — not a CAN socket — is one atomic load of a bit, without a lock.

use std::collections::HashMap;
use std::ffi::c_int;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use bench_can::CanFilter;

/// Most filters the broker applies itself; beyond that, or with `CAN_RAW_JOIN_FILTERS`,
/// the library filters what the broker lets through.
pub const BROKER_FILTERS: usize = bench_can::virtual_bus::message::MAX_FILTERS;

/// `CAN_RAW_FILTER_MAX`: the kernel's limit on one socket's filters.
pub const KERNEL_FILTERS: usize = 512;

/// What the program asked of one CAN socket.
#[derive(Debug, Clone)]
pub struct CanSocket {
    /// The interface bound to (its index), `None` before `bind`.
    pub ifindex: Option<i32>,
    /// `CAN_RAW_FILTER` (default: one accept-all filter).
    pub filters: Vec<CanFilter>,
    /// `CAN_RAW_ERR_FILTER`.
    pub err_mask: u32,
    /// `CAN_RAW_LOOPBACK` (default on).
    pub loopback: bool,
    /// `CAN_RAW_RECV_OWN_MSGS` (default off).
    pub recv_own: bool,
    /// `CAN_RAW_FD_FRAMES` (default off).
    pub fd_frames: bool,
    /// `CAN_RAW_JOIN_FILTERS` (default off).
    pub join_filters: bool,
    /// `SO_TIMESTAMP`.
    pub timestamp: bool,
    /// `SO_TIMESTAMPNS`.
    pub timestamp_ns: bool,
    /// `SO_TIMESTAMPING` flags.
    pub timestamping: u32,
    /// `SO_RXQ_OVFL`.
    pub rxq_ovfl: bool,
    /// Bus time of the last frame read, ns (`SIOCGSTAMP`).
    pub last_rx_ns: Option<u64>,
    /// Send-only connections to other interfaces' buses, for `sendto` with another
    /// interface's address (canplayer's way): `(ifindex, fd)`.
    pub sides: Vec<(c_int, c_int)>,
}

impl Default for CanSocket {
    fn default() -> Self {
        CanSocket {
            ifindex: None,
            filters: vec![CanFilter::accept_all()],
            err_mask: 0,
            loopback: true,
            recv_own: false,
            fd_frames: false,
            join_filters: false,
            timestamp: false,
            timestamp_ns: false,
            timestamping: 0,
            rxq_ovfl: false,
            last_rx_ns: None,
            sides: Vec::new(),
        }
    }
}

impl CanSocket {
    /// Whether the broker's filtering is not the whole story: more filters than it
    /// takes, or filters that must all match.
    pub fn filters_locally(&self) -> bool {
        self.join_filters || self.filters.len() > BROKER_FILTERS
    }

    /// What a read needs, copied out so that no lock is held while it blocks: the
    /// filters only where the library applies them.
    pub fn rx_view(&self) -> CanSocket {
        CanSocket {
            filters: if self.filters_locally() {
                self.filters.clone()
            } else {
                Vec::new()
            },
            sides: Vec::new(),
            ..*self
        }
    }

    /// The filters to give the broker: the program's, or accept-all when the library
    /// filters itself.
    pub fn broker_filters(&self) -> Vec<CanFilter> {
        if self.filters_locally() {
            vec![CanFilter::accept_all()]
        } else {
            self.filters.clone()
        }
    }
}

/// A CAN socket's settings, shared by the descriptors that `dup` made of it.
pub type Shared = Arc<Mutex<CanSocket>>;

/// One bit per descriptor below [`MARKED`]: set while it is a CAN socket. Reads and writes
/// of every other descriptor look here and go on without taking a lock, so that a signal
/// handler's `write` (a self-pipe, Python's wakeup fd) cannot deadlock on a lock the code
/// it interrupted holds.
static MARKS: [AtomicU64; MARKED / 64] = [const { AtomicU64::new(0) }; MARKED / 64];
/// Descriptors at or above this are looked up in the table itself.
const MARKED: usize = 65_536;
static TABLE: Mutex<Option<HashMap<c_int, Shared>>> = Mutex::new(None);

fn table() -> MutexGuard<'static, Option<HashMap<c_int, Shared>>> {
    // A thread that panicked while holding it left a consistent map (single inserts
    // and removes): keep going.
    TABLE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Whether `fd` may be a CAN socket (`false`: certainly not).
fn marked(fd: c_int) -> bool {
    match usize::try_from(fd) {
        Ok(i) if i < MARKED => MARKS[i / 64].load(Ordering::Acquire) & (1 << (i % 64)) != 0,
        Ok(_) => ANY_HIGH.load(Ordering::Acquire),
        Err(_) => false,
    }
}

fn mark(fd: c_int, on: bool) {
    match usize::try_from(fd) {
        Ok(i) if i < MARKED => {
            let bit = 1u64 << (i % 64);
            if on {
                MARKS[i / 64].fetch_or(bit, Ordering::Release);
            } else {
                MARKS[i / 64].fetch_and(!bit, Ordering::Release);
            }
        }
        Ok(_) if on => ANY_HIGH.store(true, Ordering::Release),
        _ => {}
    }
}

/// Some CAN socket has a descriptor at or above [`MARKED`].
static ANY_HIGH: AtomicBool = AtomicBool::new(false);

/// The CAN socket behind `fd`, if it is one.
pub fn get(fd: c_int) -> Option<Shared> {
    if !marked(fd) {
        return None;
    }
    table().as_ref()?.get(&fd).cloned()
}

/// Records `fd` as a CAN socket.
pub fn insert(fd: c_int, sock: Shared) {
    table().get_or_insert_with(HashMap::new).insert(fd, sock);
    mark(fd, true);
}

/// Forgets `fd` (closed, or replaced by `dup2`).
pub fn remove(fd: c_int) -> Option<Shared> {
    if !marked(fd) {
        return None;
    }
    mark(fd, false);
    table().as_mut()?.remove(&fd)
}

/// Locks one socket's settings.
pub fn lock(sock: &Shared) -> MutexGuard<'_, CanSocket> {
    sock.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Descriptors are CAN sockets exactly between `insert` and `remove`, below and above
    /// the marked range; duplicates share one socket's settings.
    #[test]
    fn descriptors_are_marked_from_insert_to_remove() {
        for fd in [7, 63, 64, 65_535, 70_000] {
            assert!(get(fd).is_none());
            let sh: Shared = Arc::new(Mutex::new(CanSocket::default()));
            insert(fd, sh.clone());
            lock(&get(fd).unwrap()).recv_own = true;
            assert!(lock(&sh).recv_own, "fd {fd}: one socket");
            assert!(get(fd + 1).is_none(), "fd {fd}: only itself");
            assert!(remove(fd).is_some());
            assert!(get(fd).is_none() && remove(fd).is_none(), "fd {fd}");
        }
    }
}
