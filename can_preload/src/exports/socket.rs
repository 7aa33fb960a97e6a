//! Socket calls: `socket`, `bind`, `connect`, `getsockname`, `getpeername`,
//! `setsockopt`, `getsockopt`, `ioctl`, `if_nametoindex`, `if_indextoname`.

use std::ffi::{c_char, c_int, c_uint, c_ulong, c_void};
use std::sync::{Arc, Mutex};

use libc::{sockaddr, socklen_t};

use super::int;
use crate::bus::{self, Errno};
use crate::ifreq::{self, Outcome};
use crate::map::{Iface, Map};
use crate::msghdr::{SockaddrCan, put_addr, read_addr};
use crate::sockopt::{self, Set};
use crate::table::{self, CanSocket, Shared};
use crate::{Mapping, mapping, real, warn};

/// CAN protocol numbers and what they are called, for the unsupported ones' message.
fn protocol_name(p: c_int) -> Option<&'static str> {
    Some(match p {
        2 => "CAN_BCM (broadcast manager)",
        3 => "CAN_TP16",
        4 => "CAN_TP20",
        5 => "CAN_MCNET",
        6 => "CAN_ISOTP",
        7 => "CAN_J1939",
        _ => return None,
    })
}

fn can_socket(ty: c_int, protocol: c_int) -> Result<c_int, Errno> {
    let flags = ty & (libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC);
    let base = ty & !(libc::SOCK_NONBLOCK | libc::SOCK_CLOEXEC);
    if protocol != libc::CAN_RAW {
        if let Some(name) = protocol_name(protocol) {
            warn(&format!(
                "{name} sockets are not supported on the virtual bus (only CAN_RAW): \
                 EPROTONOSUPPORT"
            ));
        }
        return Err(libc::EPROTONOSUPPORT);
    }
    if base != libc::SOCK_RAW {
        return Err(libc::EPROTOTYPE);
    }
    // SAFETY: plain socket creation.
    let fd = unsafe { real::socket()(libc::AF_UNIX, libc::SOCK_SEQPACKET | flags, 0) };
    if fd < 0 {
        return Err(bus::errno());
    }
    table::insert(fd, Arc::new(Mutex::new(CanSocket::default())));
    Ok(fd)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn socket(domain: c_int, ty: c_int, protocol: c_int) -> c_int {
    if domain == libc::AF_CAN {
        match mapping() {
            Mapping::Off => {}
            Mapping::Bad(e) => {
                warn(&e.to_string());
                return int(Err(libc::EINVAL));
            }
            Mapping::On(_) => return int(can_socket(ty, protocol)),
        }
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::socket()(domain, ty, protocol) }
}

/// The interface a `bind` names: a mapped index, or 0 for all (the first mapped: one
/// socket joins one bus).
fn bind_target(map: &Map, ifindex: c_int) -> Result<&Iface, Errno> {
    if ifindex == 0 {
        let first = map.ifaces().first().ok_or(libc::ENODEV)?;
        if map.ifaces().len() > 1 {
            crate::warn_once(
                &crate::ANY_SEVERAL,
                &format!(
                    "a socket bound to every interface (ifindex 0) receives {} only: on the \
                     virtual bus a socket joins one bus",
                    first.name
                ),
            );
        }
        return Ok(first);
    }
    map.by_index(ifindex).ok_or_else(|| {
        warn(&format!(
            "bind: interface index {ifindex} is no mapped CAN interface ({}=…): ENODEV",
            crate::map::ENV
        ));
        libc::ENODEV
    })
}

fn can_bind(fd: c_int, sh: &Shared, ifindex: c_int) -> Result<c_int, Errno> {
    let Mapping::On(map) = mapping() else {
        return Err(libc::ENODEV);
    };
    let iface = bind_target(map, ifindex)?;
    let snapshot = table::lock(sh).clone();
    match snapshot.ifindex {
        Some(i) if i == iface.ifindex => return Ok(0),
        Some(_) => rebind(fd, iface, &snapshot)?,
        None => bus::join(fd, iface, &snapshot)?,
    }
    table::lock(sh).ifindex = Some(iface.ifindex);
    Ok(0)
}

/// A bound socket bound again to another interface, as CAN_RAW allows: a fresh
/// connection put in the descriptor's place, with its status flags. (An `epoll` set
/// that holds the descriptor still watches the old connection: register it again.)
fn rebind(fd: c_int, iface: &Iface, sock: &CanSocket) -> Result<(), Errno> {
    // SAFETY: plain descriptor calls on our own and the program's socket.
    unsafe {
        let new = real::socket()(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0);
        if new < 0 {
            return Err(bus::errno());
        }
        let joined = bus::join(new, iface, sock);
        let fl = real::fcntl()(fd, libc::F_GETFL);
        let fdfl = real::fcntl()(fd, libc::F_GETFD);
        let ok = joined.is_ok()
            && real::dup3()(
                new,
                fd,
                if fdfl & libc::FD_CLOEXEC != 0 {
                    libc::O_CLOEXEC
                } else {
                    0
                },
            ) >= 0;
        let e = bus::errno();
        real::close()(new);
        joined?;
        if !ok {
            return Err(e);
        }
        real::fcntl()(fd, libc::F_SETFL, fl as real::VarArg);
    }
    Ok(())
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn bind(fd: c_int, addr: *const sockaddr, len: socklen_t) -> c_int {
    if let Some(sh) = table::get(fd) {
        // SAFETY: the program's promise on `addr`.
        return int(unsafe { read_addr(addr, len) }.and_then(|i| can_bind(fd, &sh, i)));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::bind()(fd, addr, len) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn connect(fd: c_int, addr: *const sockaddr, len: socklen_t) -> c_int {
    if table::get(fd).is_some() {
        // CAN_RAW has no connect (sock_no_connect).
        return int(Err(libc::EOPNOTSUPP));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::connect()(fd, addr, len) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn getsockname(fd: c_int, addr: *mut sockaddr, len: *mut socklen_t) -> c_int {
    if let Some(sh) = table::get(fd) {
        if addr.is_null() || len.is_null() {
            return int(Err(libc::EFAULT));
        }
        let a = SockaddrCan::of(table::lock(&sh).ifindex.unwrap_or(0));
        // SAFETY: the program's promise on `addr` and `len`.
        unsafe { put_addr(&a, addr, len) };
        return 0;
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::getsockname()(fd, addr, len) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn getpeername(fd: c_int, addr: *mut sockaddr, len: *mut socklen_t) -> c_int {
    if table::get(fd).is_some() {
        return int(Err(libc::EOPNOTSUPP));
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::getpeername()(fd, addr, len) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn setsockopt(
    fd: c_int,
    level: c_int,
    name: c_int,
    val: *const c_void,
    len: socklen_t,
) -> c_int {
    if let Some(sh) = table::get(fd) {
        let mut s = table::lock(&sh);
        // SAFETY: the program's promise on `val`.
        match unsafe { sockopt::set(&mut s, level, name, val, len) } {
            Err(e) => return int(Err(e)),
            Ok(Set::Local) => return 0,
            Ok(Set::Receive) => {
                return int(if s.ifindex.is_some() {
                    bus::push_options(fd, &s).map(|()| 0)
                } else {
                    Ok(0)
                });
            }
            Ok(Set::Kernel) => {}
        }
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::setsockopt()(fd, level, name, val, len) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn getsockopt(
    fd: c_int,
    level: c_int,
    name: c_int,
    val: *mut c_void,
    len: *mut socklen_t,
) -> c_int {
    if let Some(sh) = table::get(fd) {
        let s = table::lock(&sh);
        // SAFETY: the program's promise on `val` and `len`.
        if let Some(r) = unsafe { sockopt::get(&s, level, name, val, len) } {
            return int(r.map(|()| 0));
        }
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::getsockopt()(fd, level, name, val, len) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn ioctl(fd: c_int, req: c_ulong, arg: *mut c_void) -> c_int {
    let sh = table::get(fd);
    if let Mapping::On(map) = mapping() {
        // SAFETY: the program's promise on `arg`.
        if let Outcome::Done(r) = unsafe { ifreq::interface(map, req, arg, sh.is_some()) } {
            return int(r);
        }
    }
    if let Some(sh) = &sh {
        // SAFETY: as above.
        if let Outcome::Done(r) = unsafe { ifreq::stamp(&table::lock(sh), req, arg) } {
            return int(r);
        }
        if req == libc::FIONREAD && !arg.is_null() {
            // The next record's size, less the broker's header.
            // SAFETY: as above; FIONREAD takes an int *.
            let r = unsafe { real::ioctl()(fd, req, arg) };
            if r == 0 {
                let n = unsafe { &mut *arg.cast::<c_int>() };
                *n = (*n - bench_can::virtual_bus::message::HEADER as c_int).max(0);
            }
            return r;
        }
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::ioctl()(fd, req, arg) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn if_nametoindex(name: *const c_char) -> c_uint {
    if let Mapping::On(map) = mapping()
        // SAFETY: the program's promise on `name`.
        && let Some(i) = unsafe { ifreq::index_of(map, name) }
    {
        return i;
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::if_nametoindex()(name) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn if_indextoname(index: c_uint, buf: *mut c_char) -> *mut c_char {
    if let Mapping::On(map) = mapping()
        // SAFETY: the program's promise on `buf`.
        && let Some(p) = unsafe { ifreq::name_into(map, index, buf) }
    {
        return p;
    }
    // SAFETY: the program's call, passed on.
    unsafe { real::if_indextoname()(index, buf) }
}
