//! One client's session: the command reader on the connection's thread, the receiver
//! thread that forwards the bus's frames, and the output both share.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::protocol::{self, Command, ECHO, Framer, HI, OK, Piece};
use crate::bus::CanBus;
use crate::error::{BusError, OpenError};
use crate::frame::CanAnyFrame;

use super::server::{Counters, Event, EventKind, EventSink, OpenBus, POLL, ServerConfig, no_room};

/// An echo of our own transmission not seen after this long is forgotten.
const ECHO_TTL: Duration = Duration::from_secs(2);
/// Frames held after `< rawmode >` beyond this many are dropped (and counted).
const MAX_HELD: usize = 4096;
/// Frames gathered into one TCP write when several are waiting.
const BATCH: usize = 64;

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

pub(super) struct Session {
    pub(super) client: u64,
    pub(super) peer: SocketAddr,
    pub(super) config: Arc<ServerConfig>,
    pub(super) open: Arc<OpenBus>,
    pub(super) events: Arc<EventSink>,
    pub(super) counters: Arc<Counters>,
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

    pub(super) fn run(self, stream: TcpStream) {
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
