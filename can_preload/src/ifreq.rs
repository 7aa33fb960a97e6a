//! The mapped interfaces as the kernel's interface calls show them: `if_nametoindex`,
//! `if_indextoname`, and the `SIOCGIF*` ioctls (index, name, flags, MTU) on any socket,
//! plus a CAN socket's own ioctls (`SIOCGSTAMP`, `SIOCGSTAMPNS`, `FIONREAD`).

use std::ffi::{c_char, c_int, c_ulong, c_void};

use crate::bus::Errno;
use crate::map::{Iface, Map};
use crate::table::CanSocket;

const SIOCGIFNAME: c_ulong = 0x8910;
const SIOCGIFFLAGS: c_ulong = 0x8913;
const SIOCGIFMTU: c_ulong = 0x8921;
const SIOCGIFINDEX: c_ulong = 0x8933;
const SIOCGSTAMP: c_ulong = 0x8906;
const SIOCGSTAMPNS: c_ulong = 0x8907;

/// `struct ifreq`: a name, then a union whose first `int` or `short` is what these
/// requests read or write.
#[repr(C)]
struct Ifreq {
    name: [c_char; 16],
    union: [u8; 24],
}

/// What an ioctl on a (CAN or any) socket comes to.
pub enum Outcome {
    /// Answered.
    Done(Result<c_int, Errno>),
    /// For the kernel.
    Kernel,
}

fn name_of(r: &Ifreq) -> String {
    let bytes: Vec<u8> = r
        .name
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

fn set_name(r: &mut Ifreq, iface: &Iface) {
    r.name = [0; 16];
    for (d, s) in r.name.iter_mut().zip(iface.name.bytes()) {
        *d = s as c_char;
    }
}

fn set_int(r: &mut Ifreq, v: c_int) {
    r.union[..4].copy_from_slice(&v.to_ne_bytes());
}

/// The interface requests on mapped names; `can` says whether `fd` is a CAN socket
/// (then an unmapped name is ENODEV, as the kernel has no such CAN device; on other
/// sockets the kernel answers for its own interfaces).
///
/// # Safety
///
/// `arg` must be what the request takes (a `struct ifreq *` for `SIOCGIF*`).
pub unsafe fn interface(map: &Map, req: c_ulong, arg: *mut c_void, can: bool) -> Outcome {
    if !matches!(req, SIOCGIFNAME | SIOCGIFFLAGS | SIOCGIFMTU | SIOCGIFINDEX) {
        return Outcome::Kernel;
    }
    if arg.is_null() {
        return Outcome::Done(Err(libc::EFAULT));
    }
    // SAFETY: the caller's promise: a struct ifreq.
    let r = unsafe { &mut *arg.cast::<Ifreq>() };
    let iface = if req == SIOCGIFNAME {
        let idx = c_int::from_ne_bytes(r.union[..4].try_into().expect("4 bytes"));
        map.by_index(idx)
    } else {
        map.by_name(&name_of(r))
    };
    let Some(iface) = iface else {
        return if can {
            Outcome::Done(Err(libc::ENODEV))
        } else {
            Outcome::Kernel
        };
    };
    match req {
        SIOCGIFNAME => set_name(r, iface),
        SIOCGIFINDEX => set_int(r, iface.ifindex),
        // A vcan: up, running, no ARP.
        SIOCGIFFLAGS => {
            let f = (libc::IFF_UP | libc::IFF_RUNNING | libc::IFF_NOARP) as i16;
            r.union[..2].copy_from_slice(&f.to_ne_bytes());
        }
        // CAN FD capable (a vcan with `mtu 72`): cansend and cangen check for it.
        _ => set_int(r, bench_can::frame::CANFD_MTU as c_int),
    }
    Outcome::Done(Ok(0))
}

/// A CAN socket's own ioctls: the last frame's timestamp (`ENOENT` before the first,
/// as the kernel says).
///
/// # Safety
///
/// `arg` must be what the request takes.
pub unsafe fn stamp(sock: &CanSocket, req: c_ulong, arg: *mut c_void) -> Outcome {
    if !matches!(req, SIOCGSTAMP | SIOCGSTAMPNS) {
        return Outcome::Kernel;
    }
    if arg.is_null() {
        return Outcome::Done(Err(libc::EFAULT));
    }
    let Some(ns) = sock.last_rx_ns else {
        return Outcome::Done(Err(libc::ENOENT));
    };
    let sec = (ns / 1_000_000_000) as libc::time_t;
    let sub = ns % 1_000_000_000;
    // SAFETY: the caller's promise: a timeval or timespec.
    unsafe {
        if req == SIOCGSTAMP {
            arg.cast::<libc::timeval>().write_unaligned(libc::timeval {
                tv_sec: sec,
                tv_usec: (sub / 1000) as libc::suseconds_t,
            });
        } else {
            arg.cast::<libc::timespec>()
                .write_unaligned(libc::timespec {
                    tv_sec: sec,
                    tv_nsec: sub as libc::c_long,
                });
        }
    }
    Outcome::Done(Ok(0))
}

/// `if_nametoindex` of a mapped name.
///
/// # Safety
///
/// `name` a NUL-terminated string (or null).
pub unsafe fn index_of(map: &Map, name: *const c_char) -> Option<u32> {
    if name.is_null() {
        return None;
    }
    // SAFETY: the caller's promise.
    let s = unsafe { std::ffi::CStr::from_ptr(name) };
    map.by_name(s.to_str().ok()?).map(|f| f.ifindex as u32)
}

/// `if_indextoname` of a mapped index into `buf` (`IF_NAMESIZE` bytes).
///
/// # Safety
///
/// `buf` valid for 16 bytes.
pub unsafe fn name_into(map: &Map, index: u32, buf: *mut c_char) -> Option<*mut c_char> {
    let iface = map.by_index(index as c_int)?;
    if buf.is_null() {
        return None;
    }
    // SAFETY: the caller's promise; names are at most 15 bytes (map.rs).
    unsafe {
        for (i, b) in iface.name.bytes().enumerate() {
            *buf.add(i) = b as c_char;
        }
        *buf.add(iface.name.len()) = 0;
    }
    Some(buf)
}
