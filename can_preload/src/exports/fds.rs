//! Descriptor life: `close`, `dup`, `dup2`, `dup3`, `fcntl(F_DUPFD)`, and the sockets a
//! program inherits across `exec`.

use std::ffi::c_int;
use std::os::unix::ffi::OsStrExt;
use std::sync::Arc;

use crate::map::Map;
use crate::real;
use crate::table::{self, CanSocket, Shared};

/// Forgets `fd`; the last descriptor of a socket takes its side connections along.
fn forget(fd: c_int) {
    if let Some(sh) = table::remove(fd)
        && Arc::strong_count(&sh) == 1
    {
        for (_, side) in std::mem::take(&mut table::lock(&sh).sides) {
            // SAFETY: our own descriptor.
            unsafe { real::close()(side) };
        }
    }
}

/// After a successful duplication of `old` to `new`.
fn duplicated(old: c_int, new: c_int) {
    if let Some(sh) = table::get(old) {
        table::insert(new, sh);
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn close(fd: c_int) -> c_int {
    forget(fd);
    // SAFETY: the program's call, passed on.
    unsafe { real::close()(fd) }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn dup(fd: c_int) -> c_int {
    // SAFETY: the program's call, passed on.
    let new = unsafe { real::dup()(fd) };
    if new >= 0 {
        duplicated(fd, new);
    }
    new
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn dup2(old: c_int, new: c_int) -> c_int {
    // SAFETY: the program's call, passed on.
    let r = unsafe { real::dup2()(old, new) };
    if r >= 0 && old != new {
        forget(new);
        duplicated(old, new);
    }
    r
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn dup3(old: c_int, new: c_int, flags: c_int) -> c_int {
    // SAFETY: the program's call, passed on.
    let r = unsafe { real::dup3()(old, new, flags) };
    if r >= 0 {
        forget(new);
        duplicated(old, new);
    }
    r
}

fn fcntl_with(
    f: unsafe extern "C" fn(c_int, c_int, ...) -> c_int,
    fd: c_int,
    cmd: c_int,
    arg: real::VarArg,
) -> c_int {
    // SAFETY: the program's call, passed on; every fcntl argument fits a long.
    let r = unsafe { f(fd, cmd, arg) };
    if r >= 0 && (cmd == libc::F_DUPFD || cmd == libc::F_DUPFD_CLOEXEC) {
        duplicated(fd, r);
    }
    r
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fcntl(fd: c_int, cmd: c_int, arg: real::VarArg) -> c_int {
    fcntl_with(real::fcntl(), fd, cmd, arg)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fcntl64(fd: c_int, cmd: c_int, arg: real::VarArg) -> c_int {
    fcntl_with(real::fcntl64(), fd, cmd, arg)
}

/// An `int` socket option through the C library's `getsockopt`.
fn int_opt(fd: c_int, name: c_int) -> Option<c_int> {
    let mut v: c_int = 0;
    let mut len = std::mem::size_of::<c_int>() as libc::socklen_t;
    // SAFETY: valid buffers.
    let r =
        unsafe { real::getsockopt()(fd, libc::SOL_SOCKET, name, (&raw mut v).cast(), &mut len) };
    (r == 0).then_some(v)
}

/// The sockets connected to a mapped bus's broker that this process holds at start:
/// inherited across `exec` from a parent under the library, whose table the new program
/// does not have. They are bound to that interface with the options the broker keeps
/// (filters, error mask, own messages); the library's own ones start afresh, FD frames
/// allowed.
pub fn adopt_inherited(map: &Map) {
    let Ok(dir) = std::fs::read_dir("/proc/self/fd") else {
        return;
    };
    let fds: Vec<c_int> = dir
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse().ok())
        .collect();
    let paths: Vec<_> = map
        .ifaces()
        .iter()
        .filter_map(|f| Some((f.ifindex, bench_can::virtual_bus::socket_path(&f.bus).ok()?)))
        .collect();
    for fd in fds {
        if int_opt(fd, libc::SO_DOMAIN) != Some(libc::AF_UNIX)
            || int_opt(fd, libc::SO_TYPE) != Some(libc::SOCK_SEQPACKET)
        {
            continue;
        }
        // SAFETY: a zeroed sockaddr_un is valid; getpeername fills at most `len` bytes.
        let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
        let mut len = std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t;
        if unsafe { real::getpeername()(fd, (&raw mut addr).cast(), &mut len) } != 0 {
            continue;
        }
        let bytes: Vec<u8> = addr
            .sun_path
            .iter()
            .take_while(|&&c| c != 0)
            .map(|&c| c as u8)
            .collect();
        let peer = std::path::Path::new(std::ffi::OsStr::from_bytes(&bytes));
        if let Some((ifindex, _)) = paths.iter().find(|(_, p)| p == peer) {
            let sock = CanSocket {
                ifindex: Some(*ifindex),
                fd_frames: true,
                ..CanSocket::default()
            };
            let sh: Shared = Arc::new(std::sync::Mutex::new(sock));
            table::insert(fd, sh);
        }
    }
}
