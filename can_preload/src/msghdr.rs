//! Filling the program's buffers: a frame into its `iovec`s, the sender's address, and the
//! ancillary data (`SCM_TIMESTAMP`, `SCM_TIMESTAMPNS`, `SCM_TIMESTAMPING`, `SO_RXQ_OVFL`)
//! a `recvmsg` on a CAN socket carries.

use std::ffi::c_int;

use libc::{iovec, msghdr, sockaddr, socklen_t};

use crate::bus::Rx;
use crate::table::CanSocket;

/// `struct sockaddr_can`: family, interface index, and a 16-byte union the raw protocol
/// leaves zero.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct SockaddrCan {
    /// `AF_CAN`.
    pub family: libc::sa_family_t,
    /// The interface.
    pub ifindex: c_int,
    /// `can_addr` (transport protocols only).
    pub addr: [u8; 16],
}

impl SockaddrCan {
    /// The address of interface `ifindex`.
    pub fn of(ifindex: c_int) -> SockaddrCan {
        SockaddrCan {
            family: libc::AF_CAN as libc::sa_family_t,
            ifindex,
            addr: [0; 16],
        }
    }
}

/// The interface index of a `sockaddr_can` of `len` bytes (`bind`, `sendto`): at least
/// up to `can_ifindex` (the kernel's `RAW_MIN_NAMELEN`), family `AF_CAN`, else EINVAL.
///
/// # Safety
///
/// `addr` valid for `len` bytes (or null).
pub unsafe fn read_addr(addr: *const sockaddr, len: socklen_t) -> Result<c_int, crate::bus::Errno> {
    if addr.is_null() || (len as usize) < 8 {
        return Err(libc::EINVAL);
    }
    // SAFETY: at least 8 bytes.
    let (family, ifindex) = unsafe {
        (
            addr.cast::<libc::sa_family_t>().read_unaligned(),
            addr.cast::<u8>().add(4).cast::<c_int>().read_unaligned(),
        )
    };
    if c_int::from(family) != libc::AF_CAN {
        return Err(libc::EINVAL);
    }
    Ok(ifindex)
}

/// `SOF_TIMESTAMPING_RX_SOFTWARE | SOF_TIMESTAMPING_SOFTWARE`: software stamps wanted.
const SOF_SOFTWARE: u32 = (1 << 3) | (1 << 4);
/// `SOF_TIMESTAMPING_RX_HARDWARE | SOF_TIMESTAMPING_RAW_HARDWARE`: hardware stamps wanted.
const SOF_HARDWARE: u32 = (1 << 2) | (1 << 6);

/// Writes an address to the program's buffer, cut to its length, and sets the length to
/// the address's full size, as the kernel does.
///
/// # Safety
///
/// `addr` valid for `*len` bytes (or null), `len` valid (or null).
pub unsafe fn put_addr(a: &SockaddrCan, addr: *mut sockaddr, len: *mut socklen_t) {
    if addr.is_null() || len.is_null() {
        return;
    }
    let size = std::mem::size_of::<SockaddrCan>();
    // SAFETY: the caller's promises.
    unsafe {
        let n = (*len as usize).min(size);
        std::ptr::copy_nonoverlapping((a as *const SockaddrCan).cast::<u8>(), addr.cast::<u8>(), n);
        *len = size as socklen_t;
    }
}

/// Scatters `data` over `iov`; returns the bytes copied.
///
/// # Safety
///
/// `iov` valid for `n` entries, each valid for its length.
pub unsafe fn scatter(data: &[u8], iov: *const iovec, n: usize) -> usize {
    let mut done = 0;
    for i in 0..n {
        if done == data.len() {
            break;
        }
        // SAFETY: the caller's promises.
        let v = unsafe { &*iov.add(i) };
        let k = v.iov_len.min(data.len() - done);
        if k > 0 {
            unsafe { std::ptr::copy_nonoverlapping(data[done..].as_ptr(), v.iov_base.cast(), k) };
        }
        done += k;
    }
    done
}

/// Gathers `iov` into one buffer (at most `max` bytes, then one more to show it was
/// longer).
///
/// # Safety
///
/// `iov` valid for `n` entries, each valid for its length.
pub unsafe fn gather(iov: *const iovec, n: usize, max: usize) -> Vec<u8> {
    let mut out = Vec::new();
    for i in 0..n {
        // SAFETY: the caller's promises.
        let v = unsafe { &*iov.add(i) };
        let room = (max + 1).saturating_sub(out.len());
        let k = v.iov_len.min(room);
        if k > 0 {
            out.extend_from_slice(unsafe {
                std::slice::from_raw_parts(v.iov_base.cast::<u8>(), k)
            });
        }
    }
    out
}

/// Fills a `recvmsg` result from a received frame and returns its return value.
///
/// # Safety
///
/// `msg` and everything it points to valid as `recvmsg(2)` requires.
pub unsafe fn fill(msg: *mut msghdr, rx: &Rx, sock: &CanSocket, flags: c_int) -> isize {
    // SAFETY: the caller's promises, for every access below.
    let m = unsafe { &mut *msg };
    // `as usize`: size_t in glibc, int in musl.
    #[allow(clippy::unnecessary_cast)]
    let copied = unsafe { scatter(&rx.raw[..rx.len], m.msg_iov, m.msg_iovlen as usize) };
    m.msg_flags = libc::MSG_DONTROUTE;
    if rx.own {
        m.msg_flags |= libc::MSG_CONFIRM;
    }
    if copied < rx.len {
        m.msg_flags |= libc::MSG_TRUNC;
    }
    if !m.msg_name.is_null() {
        let a = SockaddrCan::of(sock.ifindex.unwrap_or(0));
        unsafe { put_addr(&a, m.msg_name.cast(), &mut m.msg_namelen) };
    } else {
        m.msg_namelen = 0;
    }
    let mut c = Cmsgs::new(m);
    let ns = rx.timestamp_ns;
    let ts = libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    };
    if sock.timestamp_ns {
        c.push(libc::SOL_SOCKET, libc::SCM_TIMESTAMPNS, as_bytes(&ts));
    } else if sock.timestamp {
        let tv = libc::timeval {
            tv_sec: ts.tv_sec,
            tv_usec: (ts.tv_nsec / 1000) as libc::suseconds_t,
        };
        c.push(libc::SOL_SOCKET, libc::SCM_TIMESTAMP, as_bytes(&tv));
    }
    if sock.timestamping & (SOF_SOFTWARE | SOF_HARDWARE) != 0 {
        // [software, deprecated, raw hardware]: the modelled end of frame is both the
        // stamp the stack would take and the one the controller would.
        let zero = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        let soft = if sock.timestamping & SOF_SOFTWARE != 0 {
            ts
        } else {
            zero
        };
        let hard = if sock.timestamping & SOF_HARDWARE != 0 {
            ts
        } else {
            zero
        };
        let three = [soft, zero, hard];
        c.push(libc::SOL_SOCKET, libc::SCM_TIMESTAMPING, as_bytes(&three));
    }
    if sock.rxq_ovfl {
        // The broker keeps no per-socket drop count to hand out yet: none dropped.
        c.push(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, &0u32.to_ne_bytes());
    }
    c.finish(m);
    if flags & libc::MSG_TRUNC != 0 {
        rx.len as isize
    } else {
        copied as isize
    }
}

fn as_bytes<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: plain C structs of integers, read as bytes.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// Control messages written into a `msghdr`'s buffer, `CMSG_*` style.
struct Cmsgs {
    base: *mut u8,
    cap: usize,
    used: usize,
    truncated: bool,
}

impl Cmsgs {
    fn new(m: &msghdr) -> Cmsgs {
        Cmsgs {
            base: m.msg_control.cast(),
            cap: if m.msg_control.is_null() {
                0
            } else {
                m.msg_controllen
            },
            used: 0,
            truncated: false,
        }
    }

    fn push(&mut self, level: c_int, ty: c_int, data: &[u8]) {
        // SAFETY: pure arithmetic macros of libc.
        let (space, len) = unsafe {
            (
                libc::CMSG_SPACE(data.len() as u32) as usize,
                libc::CMSG_LEN(data.len() as u32) as usize,
            )
        };
        if self.used + len > self.cap {
            self.truncated = true;
            return;
        }
        let hdr = libc::cmsghdr {
            cmsg_len: len as _,
            cmsg_level: level,
            cmsg_type: ty,
        };
        let head = std::mem::size_of::<libc::cmsghdr>();
        // SAFETY: `used + len <= cap` bytes of the program's control buffer; the header is
        // written unaligned in case the buffer is not.
        unsafe {
            let at = self.base.add(self.used);
            std::ptr::write_unaligned(at.cast::<libc::cmsghdr>(), hdr);
            let data_at = at.add(len - data.len());
            debug_assert_eq!(
                len - data.len(),
                head.next_multiple_of(std::mem::size_of::<usize>())
            );
            std::ptr::copy_nonoverlapping(data.as_ptr(), data_at, data.len());
        }
        self.used = (self.used + space).min(self.cap);
    }

    fn finish(self, m: &mut msghdr) {
        m.msg_controllen = self.used as _;
        if self.truncated {
            m.msg_flags |= libc::MSG_CTRUNC;
        }
    }
}
