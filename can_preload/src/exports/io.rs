//! Frames in and out: `read`, `readv`, `recv`, `recvfrom`, `recvmsg`, `recvmmsg` (and the
//! fortified `__read_chk`, `__recv_chk`, `__recvfrom_chk` that `_FORTIFY_SOURCE` builds
//! such as Debian's can-utils call), `write`, `writev`, `send`, `sendto`, `sendmsg`,
//! `sendmmsg`.

use std::ffi::{c_int, c_uint, c_void};
use std::time::{Duration, Instant};

use libc::{iovec, mmsghdr, msghdr, size_t, sockaddr, socklen_t, ssize_t, timespec};

use super::{int, size};
use crate::bus::{self, Errno, Rx};
use crate::msghdr::{self as hdr, SockaddrCan, put_addr, read_addr};
use crate::table::{self, CanSocket, Shared};
use crate::{Mapping, mapping, real};

/// Reads one frame for the program and remembers its time (`SIOCGSTAMP`).
fn recv_one(fd: c_int, sh: &Shared, flags: c_int) -> Result<Rx, Errno> {
    let view = table::lock(sh).rx_view();
    let rx = bus::recv_frame(fd, &view, flags)?;
    table::lock(sh).last_rx_ns = Some(rx.timestamp_ns);
    Ok(rx)
}

/// Reads a frame into one buffer: the bytes copied, or the frame's size with
/// `MSG_TRUNC` in `flags`.
///
/// # Safety
///
/// `buf` valid for `n` bytes.
unsafe fn recv_into(
    fd: c_int,
    sh: &Shared,
    buf: *mut c_void,
    n: size_t,
    flags: c_int,
) -> Result<(Rx, usize), Errno> {
    let rx = recv_one(fd, sh, flags)?;
    let k = n.min(rx.len);
    if k > 0 {
        // SAFETY: the caller's promise.
        unsafe { std::ptr::copy_nonoverlapping(rx.raw.as_ptr(), buf.cast(), k) };
    }
    let ret = if flags & libc::MSG_TRUNC != 0 {
        rx.len
    } else {
        k
    };
    Ok((rx, ret))
}

fn sender_addr(sh: &Shared) -> SockaddrCan {
    SockaddrCan::of(table::lock(sh).ifindex.unwrap_or(0))
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn read(fd: c_int, buf: *mut c_void, n: size_t) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `buf`.
        return size(unsafe { recv_into(fd, &sh, buf, n, 0) }.map(|r| r.1));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::read()(fd, buf, n) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn __read_chk(
    fd: c_int,
    buf: *mut c_void,
    n: size_t,
    buflen: size_t,
) -> ssize_t {
    if table::get(fd).is_some() && n <= buflen {
        // SAFETY: as `read`.
        return unsafe { read(fd, buf, n) };
    }
    // SAFETY: the program's call, passed on (the C library's check included).
    unsafe { real::__read_chk()(fd, buf, n, buflen) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn recv(fd: c_int, buf: *mut c_void, n: size_t, flags: c_int) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `buf`.
        return size(unsafe { recv_into(fd, &sh, buf, n, flags) }.map(|r| r.1));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::recv()(fd, buf, n, flags) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn __recv_chk(
    fd: c_int,
    buf: *mut c_void,
    n: size_t,
    buflen: size_t,
    flags: c_int,
) -> ssize_t {
    if table::get(fd).is_some() && n <= buflen {
        // SAFETY: as `recv`.
        return unsafe { recv(fd, buf, n, flags) };
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::__recv_chk()(fd, buf, n, buflen, flags) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn recvfrom(
    fd: c_int,
    buf: *mut c_void,
    n: size_t,
    flags: c_int,
    addr: *mut sockaddr,
    alen: *mut socklen_t,
) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promises on `buf`, `addr` and `alen`.
        let r = unsafe { recv_into(fd, &sh, buf, n, flags) };
        if r.is_ok() {
            unsafe { put_addr(&sender_addr(&sh), addr, alen) };
        }
        return size(r.map(|r| r.1));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::recvfrom()(fd, buf, n, flags, addr, alen) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn __recvfrom_chk(
    fd: c_int,
    buf: *mut c_void,
    n: size_t,
    buflen: size_t,
    flags: c_int,
    addr: *mut sockaddr,
    alen: *mut socklen_t,
) -> ssize_t {
    if table::get(fd).is_some() && n <= buflen {
        // SAFETY: as `recvfrom`.
        return unsafe { recvfrom(fd, buf, n, flags, addr, alen) };
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::__recvfrom_chk()(fd, buf, n, buflen, flags, addr, alen) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn readv(fd: c_int, iov: *const iovec, n: c_int) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        return size(recv_one(fd, &sh, 0).map(|rx| {
            // SAFETY: the program's promise on `iov`.
            unsafe { hdr::scatter(&rx.raw[..rx.len], iov, n.max(0) as usize) }
        }));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::readv()(fd, iov, n) }
}

/// `recvmsg` on a CAN socket.
///
/// # Safety
///
/// `msg` as `recvmsg(2)` requires.
unsafe fn can_recvmsg(
    fd: c_int,
    sh: &Shared,
    msg: *mut msghdr,
    flags: c_int,
) -> Result<usize, Errno> {
    if msg.is_null() {
        return Err(libc::EFAULT);
    }
    let rx = recv_one(fd, sh, flags)?;
    let s = table::lock(sh);
    // SAFETY: the caller's promise.
    Ok(unsafe { hdr::fill(msg, &rx, &s, flags) } as usize)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn recvmsg(fd: c_int, msg: *mut msghdr, flags: c_int) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `msg`.
        return size(unsafe { can_recvmsg(fd, &sh, msg, flags) });
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::recvmsg()(fd, msg, flags) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn recvmmsg(
    fd: c_int,
    vec: *mut mmsghdr,
    vlen: c_uint,
    flags: c_int,
    timeout: *mut timespec,
) -> c_int {
    let Some(sh) = table::get(fd) else {
        // SAFETY: the program's call, passed on.
        return unsafe { real::recvmmsg()(fd, vec, vlen, flags, timeout) };
    };
    if vec.is_null() {
        return int(Err(libc::EFAULT));
    }
    // As the kernel: the timeout is looked at after each message.
    let until = (!timeout.is_null()).then(|| {
        // SAFETY: the program's promise on `timeout`.
        let t = unsafe { *timeout };
        Instant::now()
            + Duration::new(
                t.tv_sec.max(0) as u64,
                t.tv_nsec.clamp(0, 999_999_999) as u32,
            )
    });
    let mut got = 0u32;
    while got < vlen {
        let f = if got > 0 && flags & libc::MSG_WAITFORONE != 0 {
            flags | libc::MSG_DONTWAIT
        } else {
            flags
        } & !libc::MSG_WAITFORONE;
        // SAFETY: the program's promise on `vec`.
        let m = unsafe { &mut *vec.add(got as usize) };
        match unsafe { can_recvmsg(fd, &sh, &mut m.msg_hdr, f) } {
            Ok(n) => {
                m.msg_len = n as c_uint;
                got += 1;
            }
            Err(e) if got == 0 => return int(Err(e)),
            Err(_) => break,
        }
        if until.is_some_and(|u| Instant::now() >= u) {
            break;
        }
    }
    got as c_int
}

/// The descriptor a frame for interface `dest` leaves by: the socket's own connection,
/// or a send-only one to that interface's bus (made on first use).
fn outlet(fd: c_int, sh: &Shared, dest: Option<c_int>) -> Result<c_int, Errno> {
    let mut s = table::lock(sh);
    let Some(dest) = dest.filter(|&d| d != 0 && Some(d) != s.ifindex) else {
        return Ok(fd);
    };
    if let Some(&(_, side)) = s.sides.iter().find(|(i, _)| *i == dest) {
        return Ok(side);
    }
    let Mapping::On(map) = mapping() else {
        return Err(libc::ENODEV);
    };
    let iface = map.by_index(dest).ok_or(libc::ENODEV)?;
    // SAFETY: plain socket creation.
    let side =
        unsafe { real::socket()(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0) };
    if side < 0 {
        return Err(bus::errno());
    }
    // Send-only: it receives nothing.
    let quiet = CanSocket {
        filters: Vec::new(),
        ..CanSocket::default()
    };
    if let Err(e) = bus::join(side, iface, &quiet) {
        // SAFETY: our own descriptor.
        unsafe { real::close()(side) };
        return Err(e);
    }
    s.sides.push((dest, side));
    Ok(side)
}

fn send_one(
    fd: c_int,
    sh: &Shared,
    bytes: &[u8],
    flags: c_int,
    dest: Option<c_int>,
) -> Result<usize, Errno> {
    let out = outlet(fd, sh, dest)?;
    let mut view = table::lock(sh).rx_view();
    if out != fd {
        view.ifindex = dest;
    }
    bus::send_frame(out, &view, bytes, flags)
}

/// The interface a destination address names (`None`: no address, the bound one).
///
/// # Safety
///
/// `addr` valid for `len` bytes (or null).
unsafe fn dest_of(addr: *const sockaddr, len: socklen_t) -> Result<Option<c_int>, Errno> {
    if addr.is_null() {
        return Ok(None);
    }
    // SAFETY: the caller's promise.
    unsafe { read_addr(addr, len) }.map(Some)
}

/// The bytes of one buffer (cut at one more than a CAN FD frame: longer is wrong anyway).
///
/// # Safety
///
/// `buf` valid for `n` bytes.
unsafe fn bytes<'a>(buf: *const c_void, n: size_t) -> Result<&'a [u8], Errno> {
    if buf.is_null() && n > 0 {
        return Err(libc::EFAULT);
    }
    if n == 0 {
        return Ok(&[]);
    }
    // SAFETY: the caller's promise.
    Ok(unsafe {
        std::slice::from_raw_parts(buf.cast::<u8>(), n.min(bench_can::frame::CANFD_MTU + 1))
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn write(fd: c_int, buf: *const c_void, n: size_t) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `buf`.
        return size(unsafe { bytes(buf, n) }.and_then(|b| send_one(fd, &sh, b, 0, None)));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::write()(fd, buf, n) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn send(fd: c_int, buf: *const c_void, n: size_t, flags: c_int) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `buf`.
        return size(unsafe { bytes(buf, n) }.and_then(|b| send_one(fd, &sh, b, flags, None)));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::send()(fd, buf, n, flags) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn sendto(
    fd: c_int,
    buf: *const c_void,
    n: size_t,
    flags: c_int,
    addr: *const sockaddr,
    alen: socklen_t,
) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promises on `buf` and `addr`.
        let r = unsafe { dest_of(addr, alen) }
            .and_then(|d| unsafe { bytes(buf, n) }.and_then(|b| send_one(fd, &sh, b, flags, d)));
        return size(r);
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::sendto()(fd, buf, n, flags, addr, alen) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn writev(fd: c_int, iov: *const iovec, n: c_int) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `iov`.
        let b = unsafe { hdr::gather(iov, n.max(0) as usize, bench_can::frame::CANFD_MTU) };
        return size(send_one(fd, &sh, &b, 0, None));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::writev()(fd, iov, n) }
}

/// `sendmsg` on a CAN socket (ancillary data is ignored, as CAN_RAW does).
///
/// # Safety
///
/// `msg` as `sendmsg(2)` requires.
unsafe fn can_sendmsg(
    fd: c_int,
    sh: &Shared,
    msg: *const msghdr,
    flags: c_int,
) -> Result<usize, Errno> {
    if msg.is_null() {
        return Err(libc::EFAULT);
    }
    // SAFETY: the caller's promise.
    let m = unsafe { &*msg };
    let dest = unsafe { dest_of(m.msg_name.cast(), m.msg_namelen) }?;
    // `as usize`: size_t in glibc, int in musl.
    #[allow(clippy::unnecessary_cast)]
    let b = unsafe {
        hdr::gather(
            m.msg_iov,
            m.msg_iovlen as usize,
            bench_can::frame::CANFD_MTU,
        )
    };
    send_one(fd, sh, &b, flags, dest)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn sendmsg(fd: c_int, msg: *const msghdr, flags: c_int) -> ssize_t {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `msg`.
        return size(unsafe { can_sendmsg(fd, &sh, msg, flags) });
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::sendmsg()(fd, msg, flags) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn sendmmsg(
    fd: c_int,
    vec: *mut mmsghdr,
    vlen: c_uint,
    flags: c_int,
) -> c_int {
    let Some(sh) = table::get(fd) else {
        // SAFETY: the program's call, passed on.
        return unsafe { real::sendmmsg()(fd, vec, vlen, flags) };
    };
    if vec.is_null() {
        return int(Err(libc::EFAULT));
    }
    let mut sent = 0u32;
    while sent < vlen {
        // SAFETY: the program's promise on `vec`.
        let m = unsafe { &mut *vec.add(sent as usize) };
        match unsafe { can_sendmsg(fd, &sh, &m.msg_hdr, flags) } {
            Ok(n) => {
                m.msg_len = n as c_uint;
                sent += 1;
            }
            Err(e) if sent == 0 => return int(Err(e)),
            Err(_) => break,
        }
    }
    sent as c_int
}
