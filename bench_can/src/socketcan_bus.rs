//! Linux SocketCAN through the `socketcan` crate.
//!
//! One `CAN_RAW` socket with FD frames enabled, so classical and FD frames both pass
//! (an FD frame on an interface whose MTU is classical is refused by the kernel with
//! `EINVAL`, reported as [`BusError::FrameRefused`]). Receive timestamps are the
//! kernel's (`SO_TIMESTAMPNS`), taken when the frame arrived, not when we read it.
//!
//! On a kernel without CAN, `socket(PF_CAN)` fails with `EAFNOSUPPORT` and a missing
//! interface with `ENODEV`; both become [`OpenError`]s that say what to do instead.

use std::io;
use std::os::fd::AsRawFd;
use std::time::Instant;

use socketcan::{CanFdSocket, Socket, SocketOptions};

use crate::bus::{BusState, CanBus, Received, Timestamp};
use crate::error::{BusError, OpenError};
use crate::filter::CanFilter;
use crate::frame::{CanAnyFrame, ERR_FLAG};
use crate::sys;

/// Error-class bits of `CAN_ERR_*` that tell the controller state.
const CAN_ERR_CRTL: u32 = 0x0000_0004;
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
const CAN_ERR_RESTARTED: u32 = 0x0000_0100;

/// A SocketCAN interface.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanFdSocket,
    name: String,
    state: BusState,
}

/// Maps an OS error from opening to the typed error a user can act on.
fn map_open_error(spec: &str, iface: &str, e: io::Error) -> OpenError {
    match e.raw_os_error() {
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => OpenError::NoCanInKernel {
            spec: spec.to_string(),
        },
        Some(libc::ENODEV) => OpenError::NoSuchInterface {
            spec: spec.to_string(),
            iface: iface.to_string(),
        },
        _ if crate::sys::out_of_descriptors(&e) => OpenError::NoDescriptors {
            spec: spec.to_string(),
            what: crate::sys::out_of_descriptors_text("this process", &e),
        },
        _ => OpenError::Io {
            spec: spec.to_string(),
            source: e,
        },
    }
}

impl SocketCanBus {
    /// Opens `iface` (e.g. `vcan0`).
    pub fn open(iface: &str) -> Result<Self, OpenError> {
        let spec = format!("socketcan:{iface}");
        // Probe the address family first: on a kernel without CAN the interface lookup
        // would report a misleading "no such device".
        // SAFETY: plain socket(2) call; the descriptor is closed right away.
        let probe = unsafe { libc::socket(libc::PF_CAN, libc::SOCK_RAW, libc::CAN_RAW) };
        if probe < 0 {
            return Err(map_open_error(&spec, iface, io::Error::last_os_error()));
        }
        // SAFETY: `probe` is a descriptor we own.
        unsafe { libc::close(probe) };
        let socket = CanFdSocket::open(iface).map_err(|e| map_open_error(&spec, iface, e))?;
        socket.set_recv_timestamp(true).map_err(|e| OpenError::Io {
            spec: spec.clone(),
            source: e,
        })?;
        Ok(SocketCanBus {
            socket,
            name: spec,
            state: BusState::ErrorActive,
        })
    }

    fn io(&self, e: io::Error) -> BusError {
        match e.raw_os_error() {
            Some(libc::ENOBUFS) => BusError::TxQueueFull {
                bus: self.name.clone(),
            },
            Some(libc::ENETDOWN) | Some(libc::ENODEV) => BusError::Disconnected {
                bus: self.name.clone(),
                what: e.to_string(),
            },
            Some(libc::EINVAL) => BusError::FrameRefused {
                bus: self.name.clone(),
                what: format!("{e} (CAN FD frame on a classical interface? set `mtu 72`)"),
            },
            _ => BusError::Io {
                bus: self.name.clone(),
                source: e,
            },
        }
    }

    /// One `recvmsg`: the frame, its `SCM_TIMESTAMPNS` receive time (ns since the
    /// epoch), and whether the kernel flagged it `MSG_CONFIRM` (our own frame, echoed
    /// because receive-own-messages is on). The socketcan crate does not expose the
    /// message flags, hence the raw call.
    fn read_raw(&self) -> Result<(CanAnyFrame, u64, bool), BusError> {
        let mut buf = [0u8; crate::frame::CANFD_MTU];
        let mut iov = libc::iovec {
            iov_base: buf.as_mut_ptr().cast(),
            iov_len: buf.len(),
        };
        // Room for one timespec cmsg and more; u64 for alignment.
        let mut control = [0u64; 16];
        // SAFETY: a zeroed msghdr is valid; the pointers below outlive the call.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control.as_mut_ptr().cast();
        msg.msg_controllen = std::mem::size_of_val(&control) as _;
        // SAFETY: `msg` describes valid buffers owned by this frame.
        let n = unsafe { libc::recvmsg(self.socket.as_raw_fd(), &mut msg, 0) };
        if n < 0 {
            return Err(self.io(io::Error::last_os_error()));
        }
        let frame = crate::frame::from_raw_bytes(&buf[..n as usize]).map_err(|source| {
            BusError::RawFrame {
                bus: self.name.clone(),
                source,
            }
        })?;
        let mut ns = 0u64;
        // SAFETY: standard cmsg walk over the control buffer the kernel filled.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                    let ts: libc::timespec =
                        std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                    ns = ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
        }
        if ns == 0 {
            ns = Timestamp::wall_now().0;
        }
        Ok((frame, ns, msg.msg_flags & libc::MSG_CONFIRM != 0))
    }

    fn track_state(&mut self, frame: &CanAnyFrame) {
        if let CanAnyFrame::Error(e) = frame {
            let class = e.error_bits() & !ERR_FLAG;
            if class & CAN_ERR_BUSOFF != 0 {
                self.state = BusState::BusOff;
            } else if class & CAN_ERR_RESTARTED != 0 {
                self.state = BusState::ErrorActive;
            } else if class & CAN_ERR_CRTL != 0 {
                // data[1] carries CAN_ERR_CRTL_* detail bits.
                let d1 = socketcan::EmbeddedFrame::data(e)
                    .get(1)
                    .copied()
                    .unwrap_or(0);
                self.state = if d1 & 0x30 != 0 {
                    BusState::ErrorPassive
                } else if d1 & 0x0C != 0 {
                    BusState::ErrorWarning
                } else {
                    BusState::ErrorActive
                };
            }
        }
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError> {
        if self.state == BusState::BusOff {
            return Err(BusError::BusOff {
                bus: self.name.clone(),
            });
        }
        let r = match frame {
            CanAnyFrame::Normal(f) => self.socket.write_frame(f),
            CanAnyFrame::Remote(f) => self.socket.write_frame(f),
            CanAnyFrame::Fd(f) => self.socket.write_frame(f),
            CanAnyFrame::Error(_) => {
                return Err(BusError::FrameRefused {
                    bus: self.name.clone(),
                    what: "error frames are generated by controllers, not sent".into(),
                });
            }
        };
        r.map_err(|e| self.io(e))
    }

    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError> {
        loop {
            let mut pfd = libc::pollfd {
                fd: self.socket.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            let n = sys::poll_until(std::slice::from_mut(&mut pfd), deadline)
                .map_err(|e| self.io(e))?;
            if n == 0 {
                if sys::passed(deadline) {
                    return Ok(None);
                }
                continue;
            }
            let (frame, ns, own) = self.read_raw()?;
            self.track_state(&frame);
            return Ok(Some(Received {
                frame,
                timestamp: Timestamp(ns),
                own,
            }));
        }
    }

    fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), BusError> {
        let fs: Vec<socketcan::CanFilter> = filters.iter().map(|f| (*f).into()).collect();
        let r = if fs.is_empty() {
            self.socket.set_filter_drop_all()
        } else {
            self.socket.set_filters(&fs)
        };
        r.map_err(|e| self.io(e))
    }

    fn set_error_mask(&mut self, mask: u32) -> Result<(), BusError> {
        self.socket.set_error_filter(mask).map_err(|e| self.io(e))
    }

    fn set_recv_own(&mut self, on: bool) -> Result<(), BusError> {
        self.socket.set_recv_own_msgs(on).map_err(|e| self.io(e))
    }

    fn state(&self) -> BusState {
        self.state
    }

    fn now(&self) -> Timestamp {
        Timestamp::wall_now()
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn os_errors_map_to_actionable_messages() {
        let e = map_open_error(
            "socketcan:vcan0",
            "vcan0",
            io::Error::from_raw_os_error(libc::EAFNOSUPPORT),
        );
        let s = e.to_string();
        assert!(matches!(e, OpenError::NoCanInKernel { .. }));
        assert!(
            s.contains("no SocketCAN support") && s.contains("virtual:NAME"),
            "{s}"
        );
        let e = map_open_error(
            "socketcan:can7",
            "can7",
            io::Error::from_raw_os_error(libc::ENODEV),
        );
        assert!(
            e.to_string().contains("ip link add dev can7 type vcan"),
            "{e}"
        );
    }
}
