//! Thin, checked wrappers over `send(2)`/`recv(2)` on `SOCK_SEQPACKET` Unix sockets.
//!
//! The standard library has no sequenced-packet sockets; `socket2` creates and connects
//! them, and these two calls move one record each, reporting truncation (a record larger
//! than the buffer) instead of silently cutting it.

use std::io;
use std::os::fd::RawFd;
use std::path::Path;

use socket2::{Domain, SockAddr, Socket, Type};

/// Outcome of one receive.
#[derive(Debug, PartialEq, Eq)]
pub enum Recv {
    /// A record of this many bytes (possibly more than the buffer: then truncated).
    Record(usize),
    /// Nothing waiting (non-blocking).
    WouldBlock,
    /// The peer closed the connection.
    Closed,
}

/// A new sequenced-packet Unix socket, close-on-exec.
pub fn new_socket() -> io::Result<Socket> {
    let s = Socket::new(Domain::UNIX, Type::SEQPACKET.cloexec(), None)?;
    Ok(s)
}

/// Connects to the listener at `path`.
pub fn connect(path: &Path) -> io::Result<Socket> {
    let s = new_socket()?;
    s.connect(&SockAddr::unix(path)?)?;
    Ok(s)
}

/// Sends one record. `MSG_NOSIGNAL`: a dead peer is an `EPIPE` error, not a signal.
pub fn send(fd: RawFd, bytes: &[u8], nonblocking: bool) -> io::Result<bool> {
    let flags = libc::MSG_NOSIGNAL | if nonblocking { libc::MSG_DONTWAIT } else { 0 };
    loop {
        // SAFETY: the buffer is valid for `bytes.len()` bytes.
        let n = unsafe { libc::send(fd, bytes.as_ptr().cast(), bytes.len(), flags) };
        if n >= 0 {
            return Ok(true);
        }
        let e = io::Error::last_os_error();
        match e.kind() {
            io::ErrorKind::Interrupted => continue,
            io::ErrorKind::WouldBlock => return Ok(false),
            _ => return Err(e),
        }
    }
}

/// Receives one record into `buf`.
pub fn recv(fd: RawFd, buf: &mut [u8], nonblocking: bool) -> io::Result<Recv> {
    recv_flags(fd, buf, if nonblocking { libc::MSG_DONTWAIT } else { 0 })
}

/// Copies the next record into `buf` without taking it off the queue, without waiting.
pub fn peek(fd: RawFd, buf: &mut [u8]) -> io::Result<Recv> {
    recv_flags(fd, buf, libc::MSG_DONTWAIT | libc::MSG_PEEK)
}

fn recv_flags(fd: RawFd, buf: &mut [u8], flags: libc::c_int) -> io::Result<Recv> {
    let flags = libc::MSG_TRUNC | flags;
    loop {
        // SAFETY: the buffer is valid for `buf.len()` bytes.
        let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), flags) };
        if n > 0 {
            return Ok(Recv::Record(n as usize));
        }
        if n == 0 {
            return Ok(Recv::Closed);
        }
        let e = io::Error::last_os_error();
        match e.kind() {
            // A peer that closes with unread data in its own queue sets ECONNRESET on
            // us, and the kernel reports that error *before* the records still queued
            // for us (`sock_error` is checked first). Reading on returns them, then 0:
            // treating the error as the end would lose the peer's last frames.
            io::ErrorKind::Interrupted | io::ErrorKind::ConnectionReset => continue,
            io::ErrorKind::WouldBlock => return Ok(Recv::WouldBlock),
            _ => return Err(e),
        }
    }
}

/// Asks for a larger send buffer; root may exceed `wmem_max` with `SO_SNDBUFFORCE`.
pub fn grow_send_buffer(s: &Socket, bytes: usize) {
    let v = bytes as libc::c_int;
    // SAFETY: setsockopt with a valid int.
    let forced = unsafe {
        libc::setsockopt(
            std::os::fd::AsRawFd::as_raw_fd(s),
            libc::SOL_SOCKET,
            libc::SO_SNDBUFFORCE,
            (&v as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if forced != 0 {
        let _ = s.set_send_buffer_size(bytes);
    }
}

/// Who answers at a socket path, asked without blocking and without joining.
#[derive(Debug)]
pub enum Probe {
    /// A listener accepted the connection, or would but for its full queue.
    Listening,
    /// The connection was refused: nobody listens (a dead broker's socket).
    Nobody,
    /// There is nothing at the path.
    Absent,
    /// Something else went wrong.
    Failed(io::Error),
}

/// Connects to `path` without blocking and hangs up at once (the broker sees a
/// participant join and leave).
pub fn probe(path: &Path) -> Probe {
    let result = new_socket().and_then(|s| {
        s.set_nonblocking(true)?;
        s.connect(&SockAddr::unix(path)?)
    });
    match result {
        Ok(()) => Probe::Listening,
        Err(e) => match e.raw_os_error() {
            Some(libc::EAGAIN) | Some(libc::EINPROGRESS) => Probe::Listening,
            Some(libc::ECONNREFUSED) => Probe::Nobody,
            Some(libc::ENOENT) => Probe::Absent,
            _ => Probe::Failed(e),
        },
    }
}
