//! `libhil_can_preload.so`: unmodified SocketCAN programs on the project's virtual CAN bus.
//!
//! ```text
//! HIL_CAN_MAP=vcan0=virtual:bench LD_PRELOAD=libhil_can_preload.so candump -L vcan0
//! ```
//!
//! Why: most machines that run this harness (containers, CI runners, WSL, laptops) have no
//! CAN in their kernel, yet the controller a team wants to test is an ordinary Linux
//! program that opens `socket(PF_CAN, SOCK_RAW, CAN_RAW)`. Loaded with `LD_PRELOAD`, this
//! library gives such a program the CAN sockets the kernel lacks: each is a real
//! `AF_UNIX`/`SOCK_SEQPACKET` socket connected to the virtual bus's broker, which carries
//! one frame per record in the kernel's `can_frame`/`canfd_frame` layout. Because the
//! descriptor is a real socket, everything that only waits on it — `poll`, `select`,
//! `epoll`, `O_NONBLOCK`, `SO_RCVTIMEO`, `fork` — is the kernel's own; the library
//! intercepts only what gives the socket its CAN meaning: creating and binding it (the
//! interface names of [`map`]), its options ([`sockopt`]), reading and writing frames
//! ([`bus`], with timestamps and addresses in [`msghdr`]), and the interface calls
//! ([`ifreq`]). Sockets of every other family go to the kernel untouched.
//!
//! What differs from the kernel is in `docs/preload.md`.

pub mod bus;
pub mod ifreq;
pub mod map;
pub mod msghdr;
mod real;
pub mod sockopt;
pub mod table;

#[cfg(not(test))]
mod exports;

use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

use map::{Map, MapError};

/// What `HIL_CAN_MAP` says.
pub enum Mapping {
    /// Unset: the library changes nothing, CAN sockets are the kernel's.
    Off,
    /// Set but unreadable: CAN sockets fail with EINVAL and this message.
    Bad(MapError),
    /// The mapped interfaces.
    On(Map),
}

/// The process's mapping, read once.
pub fn mapping() -> &'static Mapping {
    static M: OnceLock<Mapping> = OnceLock::new();
    M.get_or_init(|| match std::env::var(map::ENV) {
        Err(_) => Mapping::Off,
        Ok(text) => match Map::parse(&text) {
            Ok(m) => Mapping::On(m),
            Err(e) => Mapping::Bad(e),
        },
    })
}

/// One line on stderr, `hil-can-preload: ...`, written with the C library's own
/// `write` (not through ours).
pub fn warn(msg: &str) {
    let line = format!("hil-can-preload: {msg}\n");
    // SAFETY: a valid buffer; a failed write to stderr has nowhere to be reported.
    unsafe { real::write()(2, line.as_ptr().cast(), line.len()) };
}

/// [`warn`], once per process for each flag.
pub fn warn_once(flag: &AtomicBool, msg: &str) {
    if !flag.swap(true, Ordering::Relaxed) {
        warn(msg);
    }
}

/// The broker of a bound socket went away.
pub static BUS_GONE: AtomicBool = AtomicBool::new(false);
/// A program tried to send an error frame.
pub static ERROR_FRAME: AtomicBool = AtomicBool::new(false);
/// A socket bound to every interface while several are mapped.
pub static ANY_SEVERAL: AtomicBool = AtomicBool::new(false);
