//! A CAN socket's connection to its bus: joining the broker, options, frames in and out.
//!
//! The records are the broker's own ([`bench_can::virtual_bus::message`]): a 16-byte
//! header before a 16-byte `can_frame` or a 72-byte `canfd_frame` in the kernel's layout.
//! The library joins with Hello's `one_frame_per_record` (so one readable record is one
//! frame and the kernel's readiness is the socket's) and `classic_only` until the
//! program sets `CAN_RAW_FD_FRAMES`, as the kernel withholds FD frames until then.

use std::ffi::c_int;

use bench_can::frame::{self, CAN_MTU, CANFD_MTU};
use bench_can::virtual_bus::message::{self, HEADER, Hello, MAGIC, Message};
use bench_can::{CanAnyFrame, CanFilter, FilterSet};

use crate::map::Iface;
use crate::real;
use crate::table::CanSocket;

/// An errno value.
pub type Errno = c_int;

/// How long `bind` waits for the broker's Welcome.
const WELCOME_TIMEOUT_MS: c_int = 5_000;

/// A record buffer: the largest record the broker sends a participant that asked for
/// single frames (an Error text is the longest).
const RECORD: usize = 1024;

/// One frame read from the bus.
pub struct Rx {
    /// The frame in the kernel's layout.
    pub raw: [u8; CANFD_MTU],
    /// Its size: [`CAN_MTU`] or [`CANFD_MTU`].
    pub len: usize,
    /// End of frame on the wire, ns of bus time.
    pub timestamp_ns: u64,
    /// The program's own frame, echoed (`CAN_RAW_RECV_OWN_MSGS`).
    pub own: bool,
}

/// The calling thread's errno.
pub fn errno() -> Errno {
    std::io::Error::last_os_error()
        .raw_os_error()
        .unwrap_or(libc::EIO)
}

fn send_record(fd: c_int, msg: &Message, flags: c_int) -> Result<(), Errno> {
    let mut buf = Vec::with_capacity(HEADER + CANFD_MTU);
    message::encode(msg, &mut buf);
    // SAFETY: `buf` is valid for its length.
    let n = unsafe {
        real::send()(
            fd,
            buf.as_ptr().cast(),
            buf.len(),
            flags | libc::MSG_NOSIGNAL,
        )
    };
    if n < 0 { Err(errno()) } else { Ok(()) }
}

/// The broker's records that set a socket's receive options, for what `sock` holds
/// (on a fresh connection, only what differs from the broker's defaults).
fn option_records(sock: &CanSocket, all: bool) -> Vec<Message> {
    let mut out = Vec::new();
    let filters = sock.broker_filters();
    if all || filters != [CanFilter::accept_all()] {
        out.push(Message::SetFilters(filters));
    }
    if all || sock.err_mask != 0 {
        out.push(Message::SetErrorMask(sock.err_mask));
    }
    if all || sock.recv_own {
        out.push(Message::SetRecvOwn(sock.recv_own));
    }
    if all {
        out.push(Message::SetFdFrames(sock.fd_frames));
    }
    out
}

/// Sends the receive options of `sock` to its broker (after a `setsockopt`).
pub fn push_options(fd: c_int, sock: &CanSocket) -> Result<(), Errno> {
    for m in option_records(sock, true) {
        send_record(fd, &m, 0).map_err(gone)?;
    }
    Ok(())
}

/// A broken connection to the broker is a network that went down.
fn gone(e: Errno) -> Errno {
    match e {
        libc::EPIPE | libc::ECONNRESET | libc::ENOTCONN => libc::ENETDOWN,
        e => e,
    }
}

/// Connects `fd` (an unconnected `AF_UNIX`/`SOCK_SEQPACKET` socket) to the broker of
/// `iface`'s bus, joins, and sends the options already set.
pub fn join(fd: c_int, iface: &Iface, sock: &CanSocket) -> Result<(), Errno> {
    let path = bench_can::virtual_bus::socket_path(&iface.bus).map_err(|e| {
        crate::warn(&format!("{} = virtual:{}: {e}", iface.name, iface.bus));
        libc::ENETDOWN
    })?;
    // SAFETY: a zeroed sockaddr_un is valid; the path fits (socket_path checked it).
    let mut addr: libc::sockaddr_un = unsafe { std::mem::zeroed() };
    addr.sun_family = libc::AF_UNIX as libc::sa_family_t;
    let bytes = path.as_os_str().as_encoded_bytes();
    for (d, s) in addr.sun_path.iter_mut().zip(bytes) {
        *d = *s as libc::c_char;
    }
    let len = (std::mem::size_of::<libc::sa_family_t>() + bytes.len() + 1) as libc::socklen_t;
    // SAFETY: `addr` is a valid sockaddr_un of `len` bytes.
    let r = unsafe { real::connect()(fd, (&raw const addr).cast(), len) };
    if r < 0 {
        let e = errno();
        crate::warn(&format!(
            "{} = virtual:{}: no broker serves bus '{}' at {} ({}): start `hil bus serve {}` \
             or the run that hosts it first",
            iface.name,
            iface.bus,
            iface.bus,
            path.display(),
            std::io::Error::from_raw_os_error(e),
            iface.bus
        ));
        return Err(libc::ENETDOWN);
    }
    let hello = Hello {
        label: format!("{} (LD_PRELOAD, {})", program_name(), iface.name),
        one_frame_per_record: true,
        classic_only: !sock.fd_frames,
    };
    send_record(fd, &Message::Hello(hello), 0).map_err(gone)?;
    for m in option_records(sock, false) {
        send_record(fd, &m, 0).map_err(gone)?;
    }
    await_welcome(fd, iface)
}

/// Reads up to the broker's Welcome; frames before it (sent before we joined) are
/// dropped, an Error is the broker's refusal.
fn await_welcome(fd: c_int, iface: &Iface) -> Result<(), Errno> {
    let mut buf = [0u8; RECORD];
    loop {
        let mut p = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        let r = unsafe { real::poll()(&mut p, 1, WELCOME_TIMEOUT_MS) };
        if r < 0 {
            let e = errno();
            if e == libc::EINTR {
                continue;
            }
            return Err(e);
        }
        if r == 0 {
            crate::warn(&format!(
                "{} = virtual:{}: the broker did not answer within {WELCOME_TIMEOUT_MS} ms",
                iface.name, iface.bus
            ));
            return Err(libc::ETIMEDOUT);
        }
        // SAFETY: `buf` is valid for its length.
        let n = unsafe { real::recv()(fd, buf.as_mut_ptr().cast(), buf.len(), libc::MSG_DONTWAIT) };
        if n < 0 {
            let e = errno();
            if e == libc::EAGAIN || e == libc::EINTR {
                continue;
            }
            return Err(gone(e));
        }
        if n == 0 {
            crate::warn(&format!(
                "{} = virtual:{}: the broker hung up before it welcomed us",
                iface.name, iface.bus
            ));
            return Err(libc::ENETDOWN);
        }
        match message::decode(&buf[..n as usize]) {
            Ok(Message::Welcome(_)) => return Ok(()),
            Ok(Message::Error(text)) => {
                crate::warn(&format!(
                    "{} = virtual:{}: the broker refused us: {text}",
                    iface.name, iface.bus
                ));
                return Err(libc::ENETDOWN);
            }
            _ => {}
        }
    }
}

/// Reads the next frame for the program: records that are not frames are skipped (a
/// broker's Error is shown on stderr), as are frames the socket's own filters or
/// options reject. `flags` may carry `MSG_DONTWAIT` and `MSG_PEEK`.
pub fn recv_frame(fd: c_int, sock: &CanSocket, flags: c_int) -> Result<Rx, Errno> {
    let mut buf = [0u8; RECORD];
    let flags = flags & (libc::MSG_DONTWAIT | libc::MSG_PEEK);
    loop {
        // SAFETY: `buf` is valid for its length.
        let n = unsafe { real::recv()(fd, buf.as_mut_ptr().cast(), buf.len(), flags) };
        if n < 0 {
            return Err(gone(errno()));
        }
        if n == 0 {
            crate::warn_once(
                &crate::BUS_GONE,
                "the broker of a bound interface is gone (its run ended?): reads and writes \
                 fail with ENETDOWN",
            );
            return Err(libc::ENETDOWN);
        }
        let rec = &buf[..n as usize];
        let take = match frame_of(rec) {
            Some((body, ts, own)) if wanted(sock, body) => {
                let mut raw = [0u8; CANFD_MTU];
                raw[..body.len()].copy_from_slice(body);
                Some(Rx {
                    raw,
                    len: body.len(),
                    timestamp_ns: ts,
                    own,
                })
            }
            Some(_) => None,
            None => {
                if let Ok(Message::Error(text)) = message::decode(rec) {
                    crate::warn(&format!("the virtual bus says: {text}"));
                }
                None
            }
        };
        if flags & libc::MSG_PEEK != 0 {
            if take.is_some() {
                return take.ok_or(libc::EIO);
            }
            // Consume what was only peeked at, then look again.
            // SAFETY: as above.
            unsafe { real::recv()(fd, buf.as_mut_ptr().cast(), buf.len(), libc::MSG_DONTWAIT) };
            continue;
        }
        if let Some(rx) = take {
            return Ok(rx);
        }
    }
}

/// The frame, timestamp and own flag of a Frame record (not checked further: the
/// broker checked what it relays).
fn frame_of(rec: &[u8]) -> Option<(&[u8], u64, bool)> {
    if rec.len() < HEADER || rec[0] != MAGIC || rec[1] != message::Kind::Frame as u8 {
        return None;
    }
    let body = &rec[HEADER..];
    if body.len() != CAN_MTU && body.len() != CANFD_MTU {
        return None;
    }
    let ts = u64::from_le_bytes(rec[8..16].try_into().ok()?);
    Some((body, ts, rec[2] & 1 != 0))
}

/// Whether the program wants a frame the broker passed: FD frames only with
/// `CAN_RAW_FD_FRAMES`, and the socket's filters where the broker could not apply them.
fn wanted(sock: &CanSocket, body: &[u8]) -> bool {
    if body.len() == CANFD_MTU && !sock.fd_frames {
        return false;
    }
    if !sock.filters_locally() {
        return true;
    }
    let Ok(f) = frame::from_raw_bytes(body) else {
        return false;
    };
    accepts(sock, &f)
}

/// The socket's filters and error mask on a frame, `CAN_RAW_JOIN_FILTERS` included.
pub fn accepts(sock: &CanSocket, f: &CanAnyFrame) -> bool {
    let set = FilterSet {
        filters: sock.filters.clone(),
        error_mask: sock.err_mask,
    };
    if !sock.join_filters || frame::id_word(f) & frame::ERR_FLAG != 0 {
        return set.accepts(f);
    }
    let word = frame::id_word(f) & (frame::EFF_MASK | frame::EFF_FLAG | frame::RTR_FLAG);
    !sock.filters.is_empty() && sock.filters.iter().all(|x| x.matches_word(word))
}

/// Checks a frame the program writes as the kernel does (size, length field, no error
/// frames) and sends it. Returns the bytes written.
pub fn send_frame(fd: c_int, sock: &CanSocket, bytes: &[u8], flags: c_int) -> Result<usize, Errno> {
    if sock.ifindex.is_none() {
        return Err(libc::ENXIO);
    }
    if bytes.len() != CAN_MTU && !(bytes.len() == CANFD_MTU && sock.fd_frames) {
        return Err(libc::EINVAL);
    }
    let frame = frame::from_raw_bytes(bytes).map_err(|_| libc::EINVAL)?;
    if frame::id_word(&frame) & frame::ERR_FLAG != 0 {
        crate::warn_once(
            &crate::ERROR_FRAME,
            "error frames cannot be sent on the virtual bus (EINVAL)",
        );
        return Err(libc::EINVAL);
    }
    let msg = Message::Frame {
        frame,
        timestamp: 0,
        own: false,
    };
    match send_record(fd, &msg, flags & libc::MSG_DONTWAIT) {
        Ok(()) => Ok(bytes.len()),
        // A full socket buffer is a full transmit queue: ENOBUFS, as CAN programs expect.
        Err(libc::EAGAIN) => Err(libc::ENOBUFS),
        Err(e) => Err(gone(e)),
    }
}

/// The program's name for the broker's participant list.
fn program_name() -> String {
    let comm = std::fs::read_to_string("/proc/self/comm").unwrap_or_default();
    format!("pid {} {}", std::process::id(), comm.trim())
}
