//! The TCP side: listener, one session per client, two threads per session.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use thiserror::Error;

use super::protocol::{self, Command, ECHO, Framer, HI, OK, Piece};
use crate::bus::CanBus;
use crate::error::{BusError, OpenError};
use crate::frame::CanAnyFrame;
use crate::sys;

/// Opens one participant on the served bus; called twice per client (see the module
/// documentation), e.g. `Arc::new(|| bench_can::open("virtual:bench"))`.
pub type OpenBus = dyn Fn() -> Result<Box<dyn CanBus>, OpenError> + Send + Sync;

/// Receives the server's events (from its threads: keep it short).
pub type EventSink = dyn Fn(Event) + Send + Sync;

/// How often blocked loops look at their stop flags.
const POLL: Duration = Duration::from_millis(100);
/// An echo of our own transmission not seen after this long is forgotten.
const ECHO_TTL: Duration = Duration::from_secs(2);
/// Frames held after `< rawmode >` beyond this many are dropped (and counted).
const MAX_HELD: usize = 4096;
/// Frames gathered into one TCP write when several are waiting.
const BATCH: usize = 64;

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
    fn admits(&self, given: Option<&str>) -> bool {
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

#[derive(Default)]
struct Counters {
    clients: AtomicU64,
    connected: AtomicU64,
    frames_to_bus: AtomicU64,
    frames_to_clients: AtomicU64,
    malformed: AtomicU64,
    dropped: AtomicU64,
    refused: AtomicU64,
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
    fn add(a: &AtomicU64, n: u64) {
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
fn no_room(e: &io::Error) -> String {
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

/// The client's mode, as socketcand's states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    NoBus,
    Bcm,
    Raw,
}

/// What both threads of a session write through, under one lock.
struct Out {
    stream: TcpStream,
    mode: Mode,
    /// Raw mode, frames held until then (see the module documentation).
    hold_until: Option<Instant>,
    held: Vec<String>,
}

impl Out {
    fn write(&mut self, text: &str) -> io::Result<()> {
        self.stream.write_all(text.as_bytes())
    }

    /// Ends the hold: the held frames go out now.
    fn release(&mut self) -> io::Result<usize> {
        self.hold_until = None;
        let n = self.held.len();
        if n > 0 {
            let text = std::mem::take(&mut self.held).concat();
            self.write(&text)?;
        }
        Ok(n)
    }
}

struct Shared {
    out: Mutex<Out>,
    closed: AtomicBool,
    /// Frames this client transmitted whose echo on the receiving handle is still due.
    echoes: Mutex<VecDeque<(CanAnyFrame, Instant)>>,
}

impl Shared {
    fn out(&self) -> MutexGuard<'_, Out> {
        // A panic while holding it would be a bug elsewhere; the data is still usable.
        self.out.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn echoes(&self) -> MutexGuard<'_, VecDeque<(CanAnyFrame, Instant)>> {
        self.echoes.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Whether `frame` is the echo of one of ours (and forgets it if so).
    fn is_echo(&self, frame: &CanAnyFrame) -> bool {
        let mut q = self.echoes();
        while q.front().is_some_and(|(_, at)| at.elapsed() > ECHO_TTL) {
            q.pop_front();
        }
        match q.iter().position(|(f, _)| f == frame) {
            Some(i) => {
                q.remove(i);
                true
            }
            None => false,
        }
    }

    fn close(&self) {
        self.closed.store(true, Ordering::Relaxed);
        let _ = self.out().stream.shutdown(Shutdown::Both);
    }
}

struct Session {
    client: u64,
    peer: SocketAddr,
    config: Arc<ServerConfig>,
    open: Arc<OpenBus>,
    events: Arc<EventSink>,
    counters: Arc<Counters>,
}

/// What a command asks of the session loop.
enum Next {
    Continue,
    Close,
}

impl Session {
    fn event(&self, kind: EventKind, detail: impl Into<String>) {
        if kind == EventKind::Refused {
            Counters::add(&self.counters.refused, 1);
        }
        (self.events)(Event {
            client: self.client,
            peer: self.peer,
            kind,
            detail: detail.into(),
        });
    }

    fn run(self, stream: TcpStream) {
        Counters::add(&self.counters.connected, 1);
        let _ = stream.set_nodelay(true);
        let _ = stream.set_write_timeout(Some(self.config.write_timeout));
        let mut reader = match stream.try_clone() {
            Ok(r) => r,
            Err(e) => {
                let what = no_room(&e);
                let _ = (&stream).write_all(protocol::error_element(&what).as_bytes());
                self.event(EventKind::Refused, what);
                self.counters.connected.fetch_sub(1, Ordering::Relaxed);
                return;
            }
        };
        let shared = Arc::new(Shared {
            out: Mutex::new(Out {
                stream,
                mode: Mode::NoBus,
                hold_until: None,
                held: Vec::new(),
            }),
            closed: AtomicBool::new(false),
            echoes: Mutex::new(VecDeque::new()),
        });
        self.event(EventKind::Connected, "");
        let mut tx: Option<Box<dyn CanBus>> = None;
        let mut rx_thread: Option<JoinHandle<()>> = None;
        // (The guard must not live through `serve`: a temporary in the match would.)
        let greeted = shared.out().write(HI);
        let why = match greeted {
            Ok(()) => self.serve(&mut reader, &shared, &mut tx, &mut rx_thread),
            Err(e) => format!("could not greet it: {e}"),
        };
        shared.close();
        if let Some(t) = rx_thread {
            let _ = t.join();
        }
        self.counters.connected.fetch_sub(1, Ordering::Relaxed);
        if !why.is_empty() {
            self.event(EventKind::Disconnected, why);
        }
    }

    /// Reads and carries out commands until the client leaves or must be dropped;
    /// returns how it ended (empty when an event already said so).
    fn serve(
        &self,
        reader: &mut TcpStream,
        shared: &Arc<Shared>,
        tx: &mut Option<Box<dyn CanBus>>,
        rx_thread: &mut Option<JoinHandle<()>>,
    ) -> String {
        let mut framer = Framer::new();
        let mut buf = [0u8; 4096];
        let open_by = Instant::now() + self.config.idle_timeout;
        let mut waiting_for_open = true;
        loop {
            if waiting_for_open {
                if shared.out().mode != Mode::NoBus {
                    waiting_for_open = false;
                    let _ = reader.set_read_timeout(None);
                } else {
                    let left = open_by.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return self.idle(shared);
                    }
                    let _ = reader.set_read_timeout(Some(left));
                }
            }
            let n = match reader.read(&mut buf) {
                Ok(0) => {
                    return match framer.pending() {
                        [] => "closed the connection".to_string(),
                        p => format!(
                            "closed the connection in the middle of an element: '{}' ({} bytes, dropped)",
                            protocol::show(p),
                            p.len()
                        ),
                    };
                }
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::Interrupted
                            | io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                    ) =>
                {
                    continue; // the idle check above decides
                }
                Err(_) if shared.closed.load(Ordering::Relaxed) => {
                    return String::new(); // closed by us: the event was sent
                }
                Err(e) => return format!("connection failed: {e}"),
            };
            framer.push(&buf[..n]);
            while let Some(piece) = framer.next_piece() {
                if shared.closed.load(Ordering::Relaxed) {
                    return String::new();
                }
                {
                    let mut out = shared.out();
                    if out.hold_until.is_some() {
                        match out.release() {
                            Ok(n) => Counters::add(&self.counters.frames_to_clients, n as u64),
                            Err(_) => {
                                drop(out);
                                return self.not_reading(shared);
                            }
                        }
                    }
                }
                let next = match piece {
                    Piece::Garbage(g) => {
                        Counters::add(&self.counters.malformed, 1);
                        let what = format!("'{}' is not inside < >: ignored", protocol::show(&g));
                        self.event(EventKind::Malformed, what.clone());
                        self.reply(shared, &protocol::error_element(&what))
                    }
                    Piece::Element(e) => match protocol::parse_command(&e) {
                        Ok(cmd) => self.command(cmd, shared, tx, rx_thread),
                        Err(err) => {
                            Counters::add(&self.counters.malformed, 1);
                            self.event(
                                EventKind::Malformed,
                                format!("'{}': {err}", protocol::show(&e)),
                            );
                            self.reply(shared, &err.reply())
                        }
                    },
                };
                if let Next::Close = next {
                    return String::new();
                }
            }
        }
    }

    fn reply(&self, shared: &Shared, text: &str) -> Next {
        let r = shared.out().write(text);
        match r {
            Ok(()) => Next::Continue,
            Err(_) => {
                let _ = self.not_reading(shared);
                Next::Close
            }
        }
    }

    /// The idle timeout: the channel was not opened in time.
    fn idle(&self, shared: &Shared) -> String {
        let what = format!(
            "did not open the channel within {:?} of connecting: disconnected",
            self.config.idle_timeout
        );
        let _ = shared.out().write(&protocol::error_element(&what));
        self.event(EventKind::Idle, what);
        shared.close();
        String::new()
    }

    fn not_reading(&self, shared: &Shared) -> String {
        if !shared.closed.load(Ordering::Relaxed) {
            self.event(
                EventKind::NotReading,
                format!(
                    "a write to it did not complete within {:?}: disconnected",
                    self.config.write_timeout
                ),
            );
            shared.close();
        }
        String::new()
    }

    fn command(
        &self,
        cmd: Command,
        shared: &Arc<Shared>,
        tx: &mut Option<Box<dyn CanBus>>,
        rx_thread: &mut Option<JoinHandle<()>>,
    ) -> Next {
        let mode = shared.out().mode;
        let no_bus = || protocol::error_element("no bus is open: send < open CHANNEL > first");
        match cmd {
            Command::Echo => self.reply(shared, ECHO),
            Command::Open { channel, token } => {
                if mode != Mode::NoBus {
                    return self.reply(
                        shared,
                        &protocol::error_element("a bus is already open on this connection"),
                    );
                }
                if channel != self.config.channel {
                    self.event(
                        EventKind::Refused,
                        format!(
                            "asked for channel '{channel}'; this server serves '{}'",
                            self.config.channel
                        ),
                    );
                    let _ = self.reply(shared, "< error could not open bus >");
                    return Next::Close;
                }
                if !self.config.access.admits(token.as_deref()) {
                    let (event, hint) = match token {
                        None => ("gave no access token", "this server needs its access token"),
                        Some(_) => ("gave a wrong access token", "wrong access token"),
                    };
                    self.event(EventKind::Refused, event);
                    let what = format!("could not open bus: {hint}: < open {channel} TOKEN >");
                    let _ = self.reply(shared, &protocol::error_element(&what));
                    return Next::Close;
                }
                let opened = (self.open)().and_then(|t| Ok((t, (self.open)()?)));
                let (t, mut r) = match opened {
                    Ok(pair) => pair,
                    Err(e) => {
                        // Out of descriptors is this client's bad luck, not the bus gone.
                        let kind = match e {
                            OpenError::NoDescriptors { .. } => EventKind::Refused,
                            _ => EventKind::BusError,
                        };
                        self.event(kind, format!("cannot open the bus: {e}"));
                        let _ = self.reply(
                            shared,
                            &protocol::error_element(&format!("could not open bus: {e}")),
                        );
                        return Next::Close;
                    }
                };
                // Settles the receiving handle on the bus before `< ok >`: nothing sent
                // after the client's raw mode can be missed.
                if let Err(e) = r.set_recv_own(false) {
                    // A broker that turns us away (out of descriptors) or does not
                    // answer is not a bus that is gone.
                    let kind = match e {
                        BusError::Refused { .. } | BusError::NoReply { .. } => EventKind::Refused,
                        _ => EventKind::BusError,
                    };
                    self.event(kind, format!("cannot join the bus: {e}"));
                    let _ = self.reply(
                        shared,
                        &protocol::error_element(&format!("could not open bus: {e}")),
                    );
                    return Next::Close;
                }
                match self.spawn_receiver(r, shared) {
                    Ok(h) => *rx_thread = Some(h),
                    Err(e) => {
                        let what = format!("no thread to serve it: {e}");
                        let _ = self.reply(shared, &protocol::error_element(&what));
                        self.event(EventKind::Refused, what);
                        return Next::Close;
                    }
                }
                *tx = Some(t);
                shared.out().mode = Mode::Bcm;
                self.event(EventKind::Opened, format!("channel '{channel}'"));
                self.reply(shared, OK)
            }
            Command::RawMode | Command::BcmMode if mode == Mode::NoBus => {
                self.reply(shared, &no_bus())
            }
            Command::RawMode => {
                let r = {
                    let mut out = shared.out();
                    out.mode = Mode::Raw;
                    if !self.config.rawmode_settle.is_zero() && mode != Mode::Raw {
                        out.hold_until = Some(Instant::now() + self.config.rawmode_settle);
                    }
                    out.write(OK)
                };
                if r.is_err() {
                    let _ = self.not_reading(shared);
                    return Next::Close;
                }
                self.event(EventKind::RawMode, "");
                Next::Continue
            }
            Command::BcmMode => {
                {
                    let mut out = shared.out();
                    out.mode = Mode::Bcm;
                    out.hold_until = None;
                    out.held.clear();
                }
                self.event(EventKind::BcmMode, "");
                self.reply(shared, OK)
            }
            Command::Send(_) if mode == Mode::NoBus => self.reply(shared, &no_bus()),
            Command::Send(frame) => {
                let Some(bus) = tx.as_mut() else {
                    return self.reply(shared, &no_bus());
                };
                // Registered before sending: the echo may come back before send returns.
                shared.echoes().push_back((frame, Instant::now()));
                match bus.send(&frame) {
                    Ok(()) => {
                        Counters::add(&self.counters.frames_to_bus, 1);
                        Next::Continue
                    }
                    Err(e) => {
                        {
                            let mut q = shared.echoes();
                            if let Some(i) = q.iter().rposition(|(f, _)| *f == frame) {
                                q.remove(i);
                            }
                        }
                        let text = format!("{}: {e}", crate::log::format_frame(&frame));
                        if let BusError::Disconnected { .. } = e {
                            self.event(EventKind::BusError, text.clone());
                            let _ = self.reply(shared, &protocol::error_element(&text));
                            return Next::Close;
                        }
                        self.event(EventKind::SendFailed, text.clone());
                        self.reply(
                            shared,
                            &protocol::error_element(&format!("send failed: {text}")),
                        )
                    }
                }
            }
        }
    }

    fn spawn_receiver(
        &self,
        bus: Box<dyn CanBus>,
        shared: &Arc<Shared>,
    ) -> io::Result<JoinHandle<()>> {
        let shared = Arc::clone(shared);
        let receiver = Receiver {
            bus,
            shared,
            client: self.client,
            peer: self.peer,
            events: Arc::clone(&self.events),
            counters: Arc::clone(&self.counters),
            write_timeout: self.config.write_timeout,
        };
        std::thread::Builder::new()
            .name(format!("socketcand-{}-rx", self.client))
            .spawn(move || receiver.run())
    }
}

/// The bus-to-client direction of a session.
struct Receiver {
    bus: Box<dyn CanBus>,
    shared: Arc<Shared>,
    client: u64,
    peer: SocketAddr,
    events: Arc<EventSink>,
    counters: Arc<Counters>,
    write_timeout: Duration,
}

impl Receiver {
    fn event(&self, kind: EventKind, detail: String) {
        (self.events)(Event {
            client: self.client,
            peer: self.peer,
            kind,
            detail,
        });
    }

    fn run(mut self) {
        let mut lines: Vec<String> = Vec::with_capacity(BATCH);
        while !self.shared.closed.load(Ordering::Relaxed) {
            let mut deadline = Instant::now() + POLL;
            let hold = self.shared.out().hold_until;
            if let Some(h) = hold {
                deadline = deadline.min(h);
            }
            // One blocking wait, then whatever else is already waiting, in one write.
            let mut got = self.bus.recv(Some(deadline));
            while let Ok(Some(rx)) = got {
                if !self.shared.is_echo(&rx.frame) {
                    lines.push(protocol::format_frame(&rx.frame, rx.timestamp));
                }
                got = if lines.len() < BATCH {
                    self.bus.try_recv()
                } else {
                    Ok(None)
                };
            }
            if let Err(e) = got {
                if !self.shared.closed.load(Ordering::Relaxed) {
                    self.event(
                        EventKind::BusError,
                        format!("{e}: disconnecting the client"),
                    );
                    self.shared.close();
                }
                return;
            }
            if self.deliver(&mut lines).is_err() {
                if !self.shared.closed.load(Ordering::Relaxed) {
                    self.event(
                        EventKind::NotReading,
                        format!(
                            "a write to it did not complete within {:?}: disconnected",
                            self.write_timeout
                        ),
                    );
                    self.shared.close();
                }
                return;
            }
        }
    }

    /// Writes (or holds, or discards outside raw mode) the frames gathered.
    fn deliver(&self, lines: &mut Vec<String>) -> io::Result<()> {
        let mut out = self.shared.out();
        if out.mode != Mode::Raw {
            lines.clear();
            return Ok(());
        }
        if out.hold_until.is_some_and(|h| Instant::now() >= h) {
            let n = out.release()?;
            Counters::add(&self.counters.frames_to_clients, n as u64);
        }
        if lines.is_empty() {
            return Ok(());
        }
        if out.hold_until.is_some() {
            let room = MAX_HELD.saturating_sub(out.held.len());
            let lost = lines.len().saturating_sub(room);
            Counters::add(&self.counters.dropped, lost as u64);
            out.held.extend(lines.drain(..).take(room));
            return Ok(());
        }
        let n = lines.len() as u64;
        let text = lines.concat();
        lines.clear();
        match out.write(&text) {
            Ok(()) => {
                Counters::add(&self.counters.frames_to_clients, n);
                Ok(())
            }
            Err(e) => {
                Counters::add(&self.counters.dropped, n);
                Err(e)
            }
        }
    }
}
