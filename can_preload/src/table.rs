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
//! case — no CAN socket at all — is one relaxed atomic load.

use std::collections::HashMap;
use std::ffi::c_int;
use std::sync::atomic::{AtomicBool, Ordering};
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

static ANY: AtomicBool = AtomicBool::new(false);
static TABLE: Mutex<Option<HashMap<c_int, Shared>>> = Mutex::new(None);

fn table() -> MutexGuard<'static, Option<HashMap<c_int, Shared>>> {
    // A thread that panicked while holding it left a consistent map (single inserts
    // and removes): keep going.
    TABLE.lock().unwrap_or_else(|e| e.into_inner())
}

/// The CAN socket behind `fd`, if it is one.
pub fn get(fd: c_int) -> Option<Shared> {
    if !ANY.load(Ordering::Relaxed) {
        return None;
    }
    table().as_ref()?.get(&fd).cloned()
}

/// Records `fd` as a CAN socket.
pub fn insert(fd: c_int, sock: Shared) {
    ANY.store(true, Ordering::Relaxed);
    table().get_or_insert_with(HashMap::new).insert(fd, sock);
}

/// Forgets `fd` (closed, or replaced by `dup2`).
pub fn remove(fd: c_int) -> Option<Shared> {
    if !ANY.load(Ordering::Relaxed) {
        return None;
    }
    table().as_mut()?.remove(&fd)
}

/// Locks one socket's settings.
pub fn lock(sock: &Shared) -> MutexGuard<'_, CanSocket> {
    sock.lock().unwrap_or_else(|e| e.into_inner())
}
