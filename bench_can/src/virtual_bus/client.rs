//! A participant in another process (or thread) than the broker.

use std::collections::VecDeque;
use std::io;
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use socket2::Socket;

use super::message::{self, MAX_MESSAGE, Message, Stats};
use super::seqpacket::{self, Recv};
use crate::bus::{BusState, CanBus, Received, Timestamp};
use crate::error::{BusError, OpenError};
use crate::filter::CanFilter;
use crate::frame::CanAnyFrame;
use crate::sys;

/// How long to wait for the broker's answer to a request.
const REPLY_TIMEOUT: Duration = Duration::from_secs(5);

/// What one read from the socket gave.
enum Read {
    /// A message.
    Message(Message),
    /// A frame batch, now at the end of the queue.
    Queued,
}

/// One participant on a virtual bus served elsewhere.
pub struct Client {
    spec: String,
    sock: Socket,
    queue: VecDeque<Received>,
    now_ns: u64,
    virtual_time: bool,
    participant: u32,
    enc: Vec<u8>,
    rx: Vec<u8>,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("bus", &self.spec)
            .field("participant", &self.participant)
            .finish()
    }
}

impl Client {
    /// Joins bus `name`.
    pub fn connect(name: &str) -> Result<Client, OpenError> {
        let exe = std::env::current_exe()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_default();
        Self::connect_as(name, &format!("pid {} {exe}", std::process::id()))
    }

    /// Joins bus `name` under a label the broker shows in its events.
    pub fn connect_as(name: &str, label: &str) -> Result<Client, OpenError> {
        let spec = format!("virtual:{name}");
        let path = super::socket_path(name)?;
        let sock = seqpacket::connect(&path).map_err(|e| match e.raw_os_error() {
            Some(libc::ENOENT) | Some(libc::ECONNREFUSED) => OpenError::NoSuchVirtualBus {
                spec: spec.clone(),
                name: name.to_string(),
                path: path.clone(),
            },
            _ if sys::out_of_descriptors(&e) => OpenError::NoDescriptors {
                spec: spec.clone(),
                what: sys::out_of_descriptors_text("this process", &e),
            },
            _ => OpenError::Io {
                spec: spec.clone(),
                source: e,
            },
        })?;
        let mut c = Client {
            spec,
            sock,
            queue: VecDeque::new(),
            now_ns: 0,
            virtual_time: false,
            participant: 0,
            enc: Vec::with_capacity(MAX_MESSAGE),
            rx: vec![0u8; MAX_MESSAGE + 1],
        };
        // The Welcome is taken whenever it arrives: waiting for it here would deadlock a
        // client whose broker is a `Host` driven by the same thread.
        c.write(&Message::Hello(message::Hello::new(label)))
            .map_err(|e| OpenError::Handshake {
                spec: c.spec.clone(),
                what: e.to_string(),
            })?;
        Ok(c)
    }

    fn welcome(&mut self, w: message::Welcome) {
        self.participant = w.participant;
        self.now_ns = self.now_ns.max(w.now_ns);
        self.virtual_time = w.virtual_time;
    }

    /// This participant's number on the bus.
    pub fn participant(&self) -> u32 {
        self.participant
    }

    /// Whether the bus ran on virtual time when we last heard.
    pub fn is_virtual_time(&self) -> bool {
        self.virtual_time
    }

    fn write(&mut self, msg: &Message) -> Result<(), BusError> {
        message::encode(msg, &mut self.enc);
        match seqpacket::send(self.sock.as_raw_fd(), &self.enc, false) {
            Ok(_) => Ok(()),
            Err(e) => Err(self.refusal().unwrap_or_else(|| self.io(e))),
        }
    }

    /// The broker's refusal, if it hung up on us after one ([`Message::Error`] first in
    /// the queue, left there): a participant that only sends learns why, too.
    fn refusal(&mut self) -> Option<BusError> {
        match seqpacket::peek(self.sock.as_raw_fd(), &mut self.rx) {
            Ok(Recv::Record(n)) if n <= MAX_MESSAGE => match message::decode(&self.rx[..n]) {
                Ok(Message::Error(what)) => Some(BusError::Refused {
                    bus: self.spec.clone(),
                    what,
                }),
                _ => None,
            },
            _ => None,
        }
    }

    fn io(&self, e: io::Error) -> BusError {
        match e.kind() {
            io::ErrorKind::BrokenPipe
            | io::ErrorKind::ConnectionReset
            | io::ErrorKind::NotConnected => BusError::Disconnected {
                bus: self.spec.clone(),
                what: format!("broker gone: {e}"),
            },
            _ => BusError::Io {
                bus: self.spec.clone(),
                source: e,
            },
        }
    }

    /// Reads one message, waiting until `deadline`.
    fn read_message(&mut self, deadline: Option<Instant>) -> Result<Option<Read>, BusError> {
        let spin_end = sys::spin_until(deadline);
        loop {
            match seqpacket::recv(self.sock.as_raw_fd(), &mut self.rx, true)
                .map_err(|e| self.io(e))?
            {
                Recv::Record(n) if n > MAX_MESSAGE => {
                    return Err(BusError::Protocol {
                        bus: self.spec.clone(),
                        what: format!("record of {n} bytes, longer than any message"),
                    });
                }
                Recv::Record(n) if message::is_batch(&self.rx[..n]) => {
                    // A batch of frames (the host's tick): straight into the queue,
                    // without the allocation of the generic decode.
                    let (rx, queue) = (&self.rx[..n], &mut self.queue);
                    let mut latest = 0;
                    message::decode_batch(rx, |f| {
                        latest = latest.max(f.timestamp);
                        queue.push_back(Received {
                            frame: f.frame,
                            timestamp: Timestamp(f.timestamp),
                            own: f.own,
                        });
                    })
                    .map_err(|e| BusError::Protocol {
                        bus: self.spec.clone(),
                        what: e.to_string(),
                    })?;
                    self.now_ns = self.now_ns.max(latest);
                    return Ok(Some(Read::Queued));
                }
                Recv::Record(n) => {
                    return message::decode(&self.rx[..n])
                        .map(|m| Some(Read::Message(m)))
                        .map_err(|e| BusError::Protocol {
                            bus: self.spec.clone(),
                            what: e.to_string(),
                        });
                }
                Recv::Closed => {
                    return Err(BusError::Disconnected {
                        bus: self.spec.clone(),
                        what: "the broker closed the connection (it stopped or died)".into(),
                    });
                }
                Recv::WouldBlock => {}
            }
            if sys::passed(deadline) {
                return Ok(None);
            }
            if Instant::now() < spin_end {
                // Yield rather than burn the CPU: on a machine with more runnable tasks
                // than cores (a loaded 2-core CI runner) the peer we are waiting for may
                // need this very CPU, and a plain spin kept it off for a whole time
                // slice (lockstep round trips of ~0.4 ms instead of ~15 us). On an idle
                // machine `sched_yield` returns at once and the spin is as quick.
                std::thread::yield_now();
                continue;
            }
            let mut pfd = libc::pollfd {
                fd: self.sock.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            sys::poll_until(std::slice::from_mut(&mut pfd), deadline).map_err(|e| self.io(e))?;
        }
    }

    /// Asks the broker for the wire statistics (frames read meanwhile are kept).
    pub fn stats(&mut self) -> Result<Stats, BusError> {
        self.write(&Message::StatsRequest)?;
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            let msg = match self.read_message(Some(deadline))? {
                Some(Read::Queued) => continue,
                Some(Read::Message(m)) => Some(m),
                None => None,
            };
            match msg {
                Some(Message::StatsReply(s)) => return Ok(s),
                // A frame that arrived before the reply is the application's: keep it.
                Some(m) => {
                    if let Some(r) = self.take_unasked(m)? {
                        self.queue.push_back(r);
                    }
                }
                None => {
                    return Err(BusError::NoReply {
                        bus: self.spec.clone(),
                        what: "a statistics request".into(),
                        waited: REPLY_TIMEOUT,
                    });
                }
            }
        }
    }

    /// Takes a message the broker sent of its own accord, the same way whichever call
    /// is waiting: a frame comes back as [`Received`] for the caller to hand out or
    /// keep, a Welcome updates this participant, an Error is the broker's refusal.
    fn take_unasked(&mut self, msg: Message) -> Result<Option<Received>, BusError> {
        match msg {
            Message::Frame {
                frame,
                timestamp,
                own,
            } => Ok(Some(Received {
                frame,
                timestamp: Timestamp(timestamp),
                own,
            })),
            Message::Error(what) => Err(BusError::Refused {
                bus: self.spec.clone(),
                what,
            }),
            Message::Welcome(w) => {
                self.welcome(w);
                Ok(None)
            }
            _ => Ok(None),
        }
    }

    /// Waits until the broker has handled everything sent so far, so that a setting
    /// takes effect before this returns, as `setsockopt` does on SocketCAN.
    fn sync(&mut self) -> Result<(), BusError> {
        self.stats().map(|_| ())
    }

    /// Sets the bus's virtual clock (ns), switching it to virtual time.
    pub fn set_virtual_time(&mut self, ns: u64) -> Result<(), BusError> {
        self.virtual_time = true;
        self.now_ns = self.now_ns.max(ns);
        self.write(&Message::SetTime(ns))
    }
}

/// Error frames are reports of a CAN controller, not something a node transmits: the
/// kernel refuses them from user space, and so does the virtual bus.
pub(super) fn refuse_error_frame(spec: &str, frame: &CanAnyFrame) -> Result<(), BusError> {
    if matches!(frame, CanAnyFrame::Error(_)) {
        return Err(BusError::FrameRefused {
            bus: spec.to_string(),
            what: "error frames are generated by CAN controllers and cannot be sent".into(),
        });
    }
    Ok(())
}

impl CanBus for Client {
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError> {
        refuse_error_frame(&self.spec, frame)?;
        self.write(&Message::Frame {
            frame: *frame,
            timestamp: 0,
            own: false,
        })
    }

    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError> {
        if let Some(r) = self.queue.pop_front() {
            return Ok(Some(r));
        }
        loop {
            let msg = match self.read_message(deadline)? {
                None => return Ok(None),
                Some(Read::Queued) => {
                    if let Some(r) = self.queue.pop_front() {
                        return Ok(Some(r));
                    }
                    continue;
                }
                Some(Read::Message(m)) => m,
            };
            if let Some(r) = self.take_unasked(msg)? {
                self.now_ns = self.now_ns.max(r.timestamp.0);
                return Ok(Some(r));
            }
        }
    }

    fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), BusError> {
        if filters.len() > message::MAX_FILTERS {
            return Err(BusError::FrameRefused {
                bus: self.spec.clone(),
                what: format!(
                    "{} filters; the virtual bus takes at most {}",
                    filters.len(),
                    message::MAX_FILTERS
                ),
            });
        }
        self.write(&Message::SetFilters(filters.to_vec()))?;
        self.sync()
    }

    fn set_error_mask(&mut self, mask: u32) -> Result<(), BusError> {
        self.write(&Message::SetErrorMask(mask))?;
        self.sync()
    }

    fn set_recv_own(&mut self, on: bool) -> Result<(), BusError> {
        self.write(&Message::SetRecvOwn(on))?;
        self.sync()
    }

    fn state(&self) -> BusState {
        BusState::ErrorActive
    }

    fn now(&self) -> Timestamp {
        if self.virtual_time {
            Timestamp(self.now_ns)
        } else {
            Timestamp::wall_now()
        }
    }

    fn name(&self) -> &str {
        &self.spec
    }
}
