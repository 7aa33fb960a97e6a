//! The TCP side: listener, one session per client, two threads per session.

use std::io::{self, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use thiserror::Error;

use super::protocol;
use super::session::Session;
use crate::bus::CanBus;
use crate::error::OpenError;
use crate::sys;

/// Opens one participant on the served bus; called twice per client (see the module
/// documentation), e.g. `Arc::new(|| bench_can::open("virtual:bench"))`.
pub type OpenBus = dyn Fn() -> Result<Box<dyn CanBus>, OpenError> + Send + Sync;

/// Receives the server's events (from its threads: keep it short).
pub type EventSink = dyn Fn(Event) + Send + Sync;

/// How often blocked loops look at their stop flags.
pub(super) const POLL: Duration = Duration::from_millis(100);

/// Who may open the channel, and so put frames on the bus and read all of it.
///
/// A TCP port, even on loopback, is open to every local user, whatever protects the bus
/// behind it (the virtual bus's private directory): hence a token by default.
#[derive(Clone, PartialEq, Eq)]
pub enum Access {
    /// A client that gives this token after the channel name, `< open CHANNEL TOKEN >`
    /// (python-can sends its `channel` as it is: `channel="vcan0 TOKEN"`). Anything
    /// else is refused before the bus is opened for it.
    Token(String),
    /// Whoever reaches the port: on loopback every local user, elsewhere every host
    /// that can route to it.
    Anyone,
}

impl std::fmt::Debug for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            // Never in a log.
            Access::Token(_) => f.write_str("Token(..)"),
            Access::Anyone => f.write_str("Anyone"),
        }
    }
}

impl Access {
    /// A fresh random token: 128 bits from the kernel (`getrandom`), 32 hex digits.
    pub fn random() -> Result<Access, SocketcandError> {
        let mut bytes = [0u8; 16];
        let mut got = 0;
        while got < bytes.len() {
            // SAFETY: the buffer is valid for the remaining bytes.
            let n =
                unsafe { libc::getrandom(bytes[got..].as_mut_ptr().cast(), bytes.len() - got, 0) };
            if n < 0 {
                let e = io::Error::last_os_error();
                if e.kind() != io::ErrorKind::Interrupted {
                    return Err(SocketcandError::Random(e));
                }
                continue;
            }
            got += n as usize;
        }
        Ok(Access::Token(
            bytes.iter().map(|b| format!("{b:02x}")).collect(),
        ))
    }

    /// A token of the caller's: 16 to [`protocol::MAX_TOKEN`] printable characters
    /// without spaces, `<` or `>`.
    pub fn token(token: &str) -> Result<Access, SocketcandError> {
        let ok = (16..=protocol::MAX_TOKEN).contains(&token.len())
            && token
                .bytes()
                .all(|b| b.is_ascii_graphic() && b != b'<' && b != b'>');
        if ok {
            Ok(Access::Token(token.to_string()))
        } else {
            Err(SocketcandError::BadToken {
                what: format!(
                    "expected 16 to {} printable characters without spaces, '<' or '>'",
                    protocol::MAX_TOKEN
                ),
            })
        }
    }

    /// Whether `given` opens the channel (compared in constant time).
    pub(super) fn admits(&self, given: Option<&str>) -> bool {
        match (self, given) {
            (Access::Anyone, _) => true,
            (Access::Token(t), Some(g)) => {
                t.len() == g.len()
                    && t.bytes().zip(g.bytes()).fold(0u8, |d, (a, b)| d | (a ^ b)) == 0
            }
            (Access::Token(_), None) => false,
        }
    }
}

/// Settings of a [`Server`].
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// The channel name clients `open` (python-can's `channel=`), e.g. `vcan0`.
    pub channel: String,
    /// Who may open it.
    pub access: Access,
    /// How long frames are held back after the `< ok >` of `< rawmode >` unless the
    /// client speaks first (see the module documentation). Zero disables holding.
    pub rawmode_settle: Duration,
    /// A client whose socket accepts nothing for this long is disconnected.
    pub write_timeout: Duration,
    /// Clients served at once; one more is answered `< error too many clients ... >`
    /// and disconnected. Each costs two threads, two bus participants and five file
    /// descriptors.
    pub max_clients: usize,
    /// The idle timeout: a client that has not opened the channel this long after it
    /// connected is disconnected (it holds a connection, a thread and descriptors, and
    /// serves no one). Once the channel is open, only [`ServerConfig::write_timeout`]
    /// applies: a client in raw mode may listen without a word for as long as it likes.
    pub idle_timeout: Duration,
}

impl ServerConfig {
    /// Defaults for a channel name: 50 ms settle, 2 s write timeout, 64 clients at once,
    /// 10 s to open the channel, and `access`.
    pub fn new(channel: impl Into<String>, access: Access) -> Self {
        ServerConfig {
            channel: channel.into(),
            access,
            rawmode_settle: Duration::from_millis(50),
            write_timeout: Duration::from_secs(2),
            max_clients: 64,
            idle_timeout: Duration::from_secs(10),
        }
    }
}

/// Why a server could not start.
#[derive(Debug, Error)]
pub enum SocketcandError {
    /// Something else listens on that address.
    #[error(
        "cannot listen on {addr}: address already in use (another socketcand or `hil bus \
         socketcand` listens there); choose another with --listen HOST:PORT (port 0 = any free port)"
    )]
    AddrInUse {
        /// The address asked for.
        addr: SocketAddr,
    },
    /// Any other failure to listen.
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        /// The address asked for.
        addr: SocketAddr,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// The serving thread could not be started.
    #[error("cannot start the server's thread: {0}")]
    Thread(#[source] io::Error),
    /// No random token could be had from the kernel.
    #[error("cannot make an access token (getrandom): {0}")]
    Random(#[source] io::Error),
    /// A token of the caller's is unusable.
    #[error("access token: {what}")]
    BadToken {
        /// What is wrong (never the token itself).
        what: String,
    },
    /// The channel name cannot be opened by a client.
    #[error("channel name '{channel}': {what}")]
    BadChannel {
        /// The name.
        channel: String,
        /// What is wrong.
        what: String,
    },
}

/// What happened to a client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// It connected (and was greeted with `< hi >`).
    Connected,
    /// It opened the channel.
    Opened,
    /// It switched to raw mode.
    RawMode,
    /// It switched back to BCM mode.
    BcmMode,
    /// It sent something that is not a valid command; answered with `< error ... >`.
    Malformed,
    /// It was turned away, told why, and disconnected: it asked for a channel this
    /// server does not serve, or came when [`ServerConfig::max_clients`] were
    /// connected, or there was no file descriptor or thread left to serve it, or the
    /// bus's broker refused it (it had none left either). The server serves on.
    Refused,
    /// It did not open the channel within [`ServerConfig::idle_timeout`]; disconnected.
    Idle,
    /// A frame it sent could not be transmitted.
    SendFailed,
    /// The bus failed under it (e.g. the broker stopped); disconnected.
    BusError,
    /// It did not read for [`ServerConfig::write_timeout`]; disconnected.
    NotReading,
    /// It went away (the detail says whether in the middle of an element).
    Disconnected,
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            EventKind::Connected => "connected",
            EventKind::Opened => "opened",
            EventKind::RawMode => "raw mode",
            EventKind::BcmMode => "bcm mode",
            EventKind::Malformed => "malformed",
            EventKind::Refused => "refused",
            EventKind::Idle => "idle",
            EventKind::SendFailed => "send failed",
            EventKind::BusError => "bus error",
            EventKind::NotReading => "not reading",
            EventKind::Disconnected => "disconnected",
        })
    }
}

/// One event of one client.
#[derive(Debug, Clone)]
pub struct Event {
    /// The client's number (1, 2, ... in connection order).
    pub client: u64,
    /// Its address.
    pub peer: SocketAddr,
    /// What happened.
    pub kind: EventKind,
    /// Details (the offending text, the error).
    pub detail: String,
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "client {} ({}) {}", self.client, self.peer, self.kind)?;
        if !self.detail.is_empty() {
            write!(f, ": {}", self.detail)?;
        }
        Ok(())
    }
}

/// Counters of a server.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Clients accepted so far.
    pub clients: u64,
    /// Clients connected now.
    pub connected: u64,
    /// Frames clients put on the bus.
    pub frames_to_bus: u64,
    /// Frames written to clients (a frame written to two clients counts twice).
    pub frames_to_clients: u64,
    /// Malformed elements and garbage bytes received.
    pub malformed: u64,
    /// Frames lost: held frames beyond the hold limit, frames of clients disconnected
    /// for not reading.
    pub dropped: u64,
    /// Clients turned away ([`EventKind::Refused`]): a channel not served, over the
    /// connection cap, no descriptor or thread left for them, the broker refused them.
    pub refused: u64,
}

/// The server's counters, shared by its sessions (see [`ServerStats`]).
#[derive(Default)]
pub(super) struct Counters {
    pub(super) clients: AtomicU64,
    pub(super) connected: AtomicU64,
    pub(super) frames_to_bus: AtomicU64,
    pub(super) frames_to_clients: AtomicU64,
    pub(super) malformed: AtomicU64,
    pub(super) dropped: AtomicU64,
    pub(super) refused: AtomicU64,
}

impl Counters {
    fn snapshot(&self) -> ServerStats {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ServerStats {
            clients: g(&self.clients),
            connected: g(&self.connected),
            frames_to_bus: g(&self.frames_to_bus),
            frames_to_clients: g(&self.frames_to_clients),
            malformed: g(&self.malformed),
            dropped: g(&self.dropped),
            refused: g(&self.refused),
        }
    }
    pub(super) fn add(a: &AtomicU64, n: u64) {
        a.fetch_add(n, Ordering::Relaxed);
    }
}

/// A bound, not yet serving socketcand server.
#[derive(Debug)]
pub struct Server {
    listener: TcpListener,
    addr: SocketAddr,
    config: ServerConfig,
}

impl Server {
    /// Listens on `addr` (e.g. `127.0.0.1:29536`, socketcand's port; port 0 picks a free
    /// one, see [`Server::local_addr`]).
    pub fn bind(addr: SocketAddr, config: ServerConfig) -> Result<Server, SocketcandError> {
        let c = &config.channel;
        if c.is_empty()
            || c.len() > protocol::MAX_CHANNEL
            || !c
                .bytes()
                .all(|b| b.is_ascii_graphic() && b != b'<' && b != b'>')
        {
            return Err(SocketcandError::BadChannel {
                channel: c.clone(),
                what: format!(
                    "expected 1 to {} printable characters without spaces, '<' or '>'",
                    protocol::MAX_CHANNEL
                ),
            });
        }
        let listener = TcpListener::bind(addr).map_err(|e| match e.kind() {
            io::ErrorKind::AddrInUse => SocketcandError::AddrInUse { addr },
            _ => SocketcandError::Listen { addr, source: e },
        })?;
        let local = listener
            .local_addr()
            .map_err(|e| SocketcandError::Listen { addr, source: e })?;
        Ok(Server {
            listener,
            addr: local,
            config,
        })
    }

    /// The address clients connect to (the real port when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Starts serving on a thread of its own: every client that opens the channel gets
    /// participants from `open`; events go to `events`. Runs until [`Running::stop`].
    pub fn spawn(
        self,
        open: Arc<OpenBus>,
        events: Arc<EventSink>,
    ) -> Result<Running, SocketcandError> {
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(Counters::default());
        let addr = self.addr;
        let thread = {
            let stop = Arc::clone(&stop);
            let counters = Arc::clone(&counters);
            std::thread::Builder::new()
                .name("socketcand-accept".into())
                .spawn(move || self.accept_loop(&open, &events, &stop, &counters))
                .map_err(SocketcandError::Thread)?
        };
        Ok(Running {
            stop,
            thread: Some(thread),
            counters,
            addr,
        })
    }

    fn accept_loop(
        self,
        open: &Arc<OpenBus>,
        events: &Arc<EventSink>,
        stop: &AtomicBool,
        counters: &Arc<Counters>,
    ) {
        let mut sessions: Vec<(JoinHandle<()>, TcpStream)> = Vec::new();
        let config = Arc::new(self.config);
        let mut reserve = sys::DescriptorReserve::new();
        let mut next = 0u64;
        // Turns a client away before its session begins: told why, disconnected.
        let refuse = |stream: &TcpStream, client: u64, peer: SocketAddr, what: String| {
            let _ = stream.set_nonblocking(true);
            let _ = (&*stream).write_all(protocol::error_element(&what).as_bytes());
            let _ = stream.shutdown(Shutdown::Both);
            Counters::add(&counters.refused, 1);
            events(Event {
                client,
                peer,
                kind: EventKind::Refused,
                detail: what,
            });
        };
        while !stop.load(Ordering::Relaxed) {
            sessions.retain(|(h, _)| !h.is_finished());
            let mut pfd = libc::pollfd {
                fd: self.listener.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd for the duration of the call.
            let n = unsafe { libc::poll(&mut pfd, 1, POLL.as_millis() as libc::c_int) };
            if n <= 0 {
                continue; // timeout, or EINTR: look at the stop flag again
            }
            let (stream, peer) = match self.listener.accept() {
                Ok(s) => s,
                Err(e) if sys::out_of_descriptors(&e) => {
                    // The newcomer stays queued, the listener readable: take it with the
                    // reserve descriptor to tell it why, or rest rather than spin.
                    let what = sys::out_of_descriptors_text("this socketcand server", &e);
                    let listener = &self.listener;
                    let refused = reserve.lend(|| {
                        listener.accept().map(|(stream, peer)| {
                            next += 1;
                            refuse(&stream, next, peer, what);
                        })
                    });
                    if !matches!(refused, Some(Ok(()))) {
                        std::thread::sleep(POLL);
                    }
                    continue;
                }
                Err(_) => continue, // e.g. ECONNABORTED: the client gave up already
            };
            next += 1;
            if sessions.len() >= config.max_clients {
                let what = format!(
                    "too many clients: this server serves at most {} at once",
                    config.max_clients
                );
                refuse(&stream, next, peer, what);
                continue;
            }
            let handle = match stream.try_clone() {
                Ok(h) => h,
                Err(e) => {
                    refuse(&stream, next, peer, no_room(&e));
                    continue;
                }
            };
            Counters::add(&counters.clients, 1);
            let session = Session {
                client: next,
                peer,
                config: Arc::clone(&config),
                open: Arc::clone(open),
                events: Arc::clone(events),
                counters: Arc::clone(counters),
            };
            match std::thread::Builder::new()
                .name(format!("socketcand-{next}"))
                .spawn(move || session.run(stream))
            {
                Ok(h) => sessions.push((h, handle)),
                Err(e) => refuse(&handle, next, peer, format!("no thread to serve it: {e}")),
            }
        }
        for (_, s) in &sessions {
            let _ = s.shutdown(Shutdown::Both);
        }
        for (h, _) in sessions {
            let _ = h.join();
        }
    }
}

/// Why a client cannot be served for lack of something (a descriptor, most likely).
pub(super) fn no_room(e: &io::Error) -> String {
    if sys::out_of_descriptors(e) {
        sys::out_of_descriptors_text("this socketcand server", e)
    } else {
        format!("cannot serve it: {e}")
    }
}

/// A server serving on its own thread.
#[derive(Debug)]
pub struct Running {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    counters: Arc<Counters>,
    addr: SocketAddr,
}

impl std::fmt::Debug for Counters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.snapshot().fmt(f)
    }
}

impl Running {
    /// The address clients connect to.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The counters so far.
    pub fn stats(&self) -> ServerStats {
        self.counters.snapshot()
    }

    /// Disconnects every client, stops listening and returns the final counters.
    pub fn stop(mut self) -> ServerStats {
        self.halt();
        self.counters.snapshot()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.halt();
    }
}
