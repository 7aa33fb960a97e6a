//! `setsockopt`/`getsockopt` of a CAN socket: `SOL_CAN_RAW`'s options as the kernel's
//! `net/can/raw.c` takes them, and the `SOL_SOCKET` options that concern received frames
//! (timestamps, drop counts). Everything else (`SO_RCVBUF`, `SO_RCVTIMEO`, `SO_ERROR`, …)
//! is the underlying socket's and goes to the kernel.

use std::ffi::{c_int, c_void};

use bench_can::CanFilter;
use libc::socklen_t;

use crate::bus::Errno;
use crate::table::{CanSocket, KERNEL_FILTERS};

/// `SOL_CAN_RAW`.
pub const SOL_CAN_RAW: c_int = 101;
const CAN_RAW_FILTER: c_int = 1;
const CAN_RAW_ERR_FILTER: c_int = 2;
const CAN_RAW_LOOPBACK: c_int = 3;
const CAN_RAW_RECV_OWN_MSGS: c_int = 4;
const CAN_RAW_FD_FRAMES: c_int = 5;
const CAN_RAW_JOIN_FILTERS: c_int = 6;
const CAN_RAW_XL_FRAMES: c_int = 7;
/// `CAN_ERR_MASK`: the error classes an error filter can hold.
const CAN_ERR_MASK: u32 = 0x1FFF_FFFF;

/// `SO_TIMESTAMP_NEW` and friends: on 64-bit systems the same layouts as the old ones.
const SO_TIMESTAMP_NEW: c_int = 63;
const SO_TIMESTAMPNS_NEW: c_int = 64;
const SO_TIMESTAMPING_NEW: c_int = 65;

/// What a `setsockopt` did.
pub enum Set {
    /// Not ours: the kernel's socket takes it.
    Kernel,
    /// Taken; the broker must hear of the new receive options.
    Receive,
    /// Taken; nothing for the broker.
    Local,
}

/// Reads an `int` option value the way the kernel does (at least 4 bytes).
///
/// # Safety
///
/// `val` must be valid for `len` bytes.
unsafe fn int_arg(val: *const c_void, len: socklen_t) -> Result<c_int, Errno> {
    if val.is_null() || (len as usize) < std::mem::size_of::<c_int>() {
        return Err(libc::EINVAL);
    }
    // SAFETY: checked non-null and long enough; unaligned read for safety.
    Ok(unsafe { val.cast::<c_int>().read_unaligned() })
}

/// `setsockopt` on a CAN socket.
///
/// # Safety
///
/// `val` must be valid for `len` bytes.
pub unsafe fn set(
    sock: &mut CanSocket,
    level: c_int,
    name: c_int,
    val: *const c_void,
    len: socklen_t,
) -> Result<Set, Errno> {
    // SAFETY (every int_arg below): the caller's promise on `val`.
    match (level, name) {
        (SOL_CAN_RAW, CAN_RAW_FILTER) => {
            let len = len as usize;
            if !len.is_multiple_of(8) || (len > 0 && val.is_null()) {
                return Err(libc::EINVAL);
            }
            let n = len / 8;
            if n > KERNEL_FILTERS {
                return Err(libc::EINVAL);
            }
            sock.filters = (0..n)
                .map(|i| {
                    // SAFETY: `val` holds `n` 8-byte can_filter structs.
                    let w = |k: usize| unsafe { val.cast::<u32>().add(2 * i + k).read_unaligned() };
                    CanFilter {
                        id: w(0),
                        mask: w(1),
                    }
                })
                .collect();
            Ok(Set::Receive)
        }
        (SOL_CAN_RAW, CAN_RAW_ERR_FILTER) => {
            if len as usize != 4 {
                return Err(libc::EINVAL);
            }
            sock.err_mask = unsafe { int_arg(val, len)? } as u32 & CAN_ERR_MASK;
            Ok(Set::Receive)
        }
        (SOL_CAN_RAW, CAN_RAW_LOOPBACK) => {
            sock.loopback = unsafe { int_arg(val, len)? } != 0;
            Ok(Set::Local)
        }
        (SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS) => {
            sock.recv_own = unsafe { int_arg(val, len)? } != 0;
            Ok(Set::Receive)
        }
        (SOL_CAN_RAW, CAN_RAW_FD_FRAMES) => {
            sock.fd_frames = unsafe { int_arg(val, len)? } != 0;
            Ok(Set::Receive)
        }
        (SOL_CAN_RAW, CAN_RAW_JOIN_FILTERS) => {
            sock.join_filters = unsafe { int_arg(val, len)? } != 0;
            Ok(Set::Receive)
        }
        (SOL_CAN_RAW, CAN_RAW_XL_FRAMES) => {
            crate::warn("CAN XL frames (CAN_RAW_XL_FRAMES) are not supported on the virtual bus");
            Err(libc::ENOPROTOOPT)
        }
        (SOL_CAN_RAW, _) => Err(libc::ENOPROTOOPT),
        (libc::SOL_SOCKET, libc::SO_TIMESTAMP | SO_TIMESTAMP_NEW) => {
            sock.timestamp = unsafe { int_arg(val, len)? } != 0;
            if !sock.timestamp {
                sock.timestamp_ns = false;
            }
            Ok(Set::Local)
        }
        (libc::SOL_SOCKET, libc::SO_TIMESTAMPNS | SO_TIMESTAMPNS_NEW) => {
            sock.timestamp_ns = unsafe { int_arg(val, len)? } != 0;
            sock.timestamp = sock.timestamp_ns;
            Ok(Set::Local)
        }
        (libc::SOL_SOCKET, libc::SO_TIMESTAMPING | SO_TIMESTAMPING_NEW) => {
            // An int, or struct so_timestamping whose first member is the flags.
            sock.timestamping = unsafe { int_arg(val, len)? } as u32;
            Ok(Set::Local)
        }
        (libc::SOL_SOCKET, libc::SO_RXQ_OVFL) => {
            sock.rxq_ovfl = unsafe { int_arg(val, len)? } != 0;
            Ok(Set::Local)
        }
        _ => Ok(Set::Kernel),
    }
}

/// `getsockopt` on a CAN socket: `None` when the kernel's socket answers.
///
/// # Safety
///
/// `val` must be valid for `*len` bytes and `len` valid.
pub unsafe fn get(
    sock: &CanSocket,
    level: c_int,
    name: c_int,
    val: *mut c_void,
    len: *mut socklen_t,
) -> Option<Result<(), Errno>> {
    let int = |v: c_int| Some(unsafe { put(&v.to_ne_bytes(), val, len, true) });
    match (level, name) {
        (SOL_CAN_RAW, CAN_RAW_FILTER) => {
            let bytes: Vec<u8> = sock
                .filters
                .iter()
                .flat_map(|f| [f.id.to_ne_bytes(), f.mask.to_ne_bytes()])
                .flatten()
                .collect();
            // The kernel says ERANGE (with the size it needs) rather than cut a list.
            // SAFETY: the caller's promise on `len`.
            if (unsafe { *len } as usize) < bytes.len() {
                unsafe { *len = bytes.len() as socklen_t };
                return Some(Err(libc::ERANGE));
            }
            Some(unsafe { put(&bytes, val, len, false) })
        }
        (SOL_CAN_RAW, CAN_RAW_ERR_FILTER) => int(sock.err_mask as c_int),
        (SOL_CAN_RAW, CAN_RAW_LOOPBACK) => int(c_int::from(sock.loopback)),
        (SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS) => int(c_int::from(sock.recv_own)),
        (SOL_CAN_RAW, CAN_RAW_FD_FRAMES) => int(c_int::from(sock.fd_frames)),
        (SOL_CAN_RAW, CAN_RAW_JOIN_FILTERS) => int(c_int::from(sock.join_filters)),
        (SOL_CAN_RAW, _) => Some(Err(libc::ENOPROTOOPT)),
        (libc::SOL_SOCKET, libc::SO_TYPE) => int(libc::SOCK_RAW),
        (libc::SOL_SOCKET, libc::SO_DOMAIN) => int(libc::AF_CAN),
        (libc::SOL_SOCKET, libc::SO_PROTOCOL) => int(libc::CAN_RAW),
        (libc::SOL_SOCKET, libc::SO_TIMESTAMP | SO_TIMESTAMP_NEW) => {
            int(c_int::from(sock.timestamp && !sock.timestamp_ns))
        }
        (libc::SOL_SOCKET, libc::SO_TIMESTAMPNS | SO_TIMESTAMPNS_NEW) => {
            int(c_int::from(sock.timestamp_ns))
        }
        (libc::SOL_SOCKET, libc::SO_TIMESTAMPING | SO_TIMESTAMPING_NEW) => {
            int(sock.timestamping as c_int)
        }
        (libc::SOL_SOCKET, libc::SO_RXQ_OVFL) => int(c_int::from(sock.rxq_ovfl)),
        _ => None,
    }
}

/// Copies an option value out, cut to the caller's buffer (`int` options need 4 bytes,
/// as the kernel insists).
///
/// # Safety
///
/// `val` valid for `*len` bytes, `len` valid.
unsafe fn put(bytes: &[u8], val: *mut c_void, len: *mut socklen_t, int: bool) -> Result<(), Errno> {
    if len.is_null() {
        return Err(libc::EFAULT);
    }
    // SAFETY: the caller's promises.
    let cap = unsafe { *len } as usize;
    if int && cap < 4 {
        return Err(libc::EINVAL);
    }
    let n = cap.min(bytes.len());
    if n > 0 {
        if val.is_null() {
            return Err(libc::EFAULT);
        }
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), val.cast::<u8>(), n) };
    }
    unsafe { *len = n as socklen_t };
    Ok(())
}
