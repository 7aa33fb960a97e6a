//! The broker: accepts participants, models the wire, delivers frames.
//!
//! [`Host`] is the broker *and* a participant of its own, driven by the thread that owns
//! it: whenever that thread sends or waits for a frame, the broker's sockets are served
//! too. The lockstep runner uses this to reach the controller in one socket hop each
//! way. [`BrokerThread`] runs a `Host` on a thread of its own for processes that just
//! want a bus to exist (tests, `hil bus serve`).
//!
//! Each service round reads every waiting message from every participant, then puts the
//! frames on the modelled wire: among the frames pending in that round, the head of each
//! sender's queue with the lowest arbitration key goes first (a sender's own frames stay
//! in its order, as a SocketCAN transmit queue keeps them).

use std::collections::VecDeque;
use std::io;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use socket2::{SockAddr, Socket};

use super::message::{self, MAX_MESSAGE, Message, Stats, Welcome};
use super::seqpacket::{self, Probe, Recv};
use crate::bus::{BusState, CanBus, Received, Timestamp};
use crate::error::{BusError, OpenError};
use crate::filter::{CanFilter, FilterSet};
use crate::frame::CanAnyFrame;
use crate::sys;
use crate::wire_model::{Wire, WireConfig, arbitration_key};

/// How the broker is set up.
#[derive(Debug, Clone)]
pub struct HostConfig {
    /// Bit rates of the modelled wire.
    pub wire: WireConfig,
    /// Start on virtual time at 0 (otherwise wall-clock time until someone sets it).
    pub virtual_time: bool,
    /// Messages kept per participant that is not reading fast enough before frames
    /// are dropped (counted in [`Stats::dropped`] and reported as an event). The default,
    /// 2^20 messages (about 100 MB at worst), rides out a reader starved of CPU for
    /// tens of seconds at bench rates: a test bus should not lose frames because the
    /// machine is busy, but memory must stay bounded.
    pub backlog_limit: usize,
    /// Deliver the frames the host itself sends in batches: they are put on the
    /// modelled wire (stamped, arbitrated, counted) at once, but reach each other
    /// participant as one socket record ([`message::Kind::FrameBatch`]) when the host
    /// next waits — [`CanBus::recv`], [`Host::service`] — or on [`Host::flush_sends`]
    /// (and when dropped), instead of one record each at `send`.
    ///
    /// Why: a lockstep tick sends six to ten frames and then waits for the answer; one
    /// `send(2)` here and one `recv(2)` in the controller instead of one pair per frame
    /// is most of a tick's cost outside the plant. Order, timestamps, filters and
    /// receive-own are unchanged; only the moment the frames leave this process moves
    /// to the host's next wait, which is the moment a lockstep runner waits for the
    /// answer anyway. Off by default: a host that sends without ever waiting (or
    /// flushing) would hold its frames. Participants must be [`super::Client`]s of
    /// this version (older ones refuse the batch record).
    pub batch_sends: bool,
}

impl Default for HostConfig {
    fn default() -> Self {
        HostConfig {
            wire: WireConfig::default(),
            virtual_time: false,
            backlog_limit: 1 << 20,
            batch_sends: false,
        }
    }
}

/// What happened on the bus, for logs and tests.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EventKind {
    /// A participant connected.
    Joined,
    /// A participant said who it is.
    Identified,
    /// A participant left or was dropped.
    Left,
    /// A participant sent bytes that are not a valid message.
    Malformed,
    /// Frames were dropped because a participant did not read.
    Overflow,
    /// A newcomer was turned away (told why, and hung up on): the broker had no file
    /// descriptor left for it. Its participant number is 0.
    Refused,
}

/// One broker event.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrokerEvent {
    /// Bus time.
    pub at: Timestamp,
    /// The participant concerned.
    pub participant: u32,
    /// What happened.
    pub kind: EventKind,
    /// Details.
    pub detail: String,
}

struct Participant {
    id: u32,
    label: String,
    sock: Socket,
    filters: FilterSet,
    recv_own: bool,
    /// Takes the host's frames in [`message::Kind::FrameBatch`] records (Hello's
    /// `one_frame_per_record` clears it).
    batches: bool,
    /// Takes CAN FD frames (SocketCAN's `CAN_RAW_FD_FRAMES`; on unless Hello said
    /// `classic_only`).
    fd_frames: bool,
    backlog: VecDeque<Vec<u8>>,
    dropped: u64,
    dead: Option<String>,
    pending: VecDeque<CanAnyFrame>,
    /// The host's own frames not yet handed to the socket: a [`message::Kind::FrameBatch`]
    /// record being filled (empty: none), see [`HostConfig::batch_sends`].
    batch: Vec<u8>,
}

impl Participant {
    /// Whether this participant's filters and options let a frame through.
    fn wants(&self, frame: &CanAnyFrame) -> bool {
        (self.fd_frames || !matches!(frame, CanAnyFrame::Fd(_))) && self.filters.accepts(frame)
    }

    /// Adds one of the host's frames to this participant's batch, handing the batch to
    /// the socket first if it is full.
    fn batch_frame(&mut self, frame: &CanAnyFrame, ts: u64, own: bool, limit: usize) {
        if self.dead.is_some() {
            return;
        }
        if !self.batch.is_empty() && message::batch_is_full(&self.batch) {
            self.flush_batch(limit);
        }
        if self.batch.is_empty() {
            message::begin_batch(&mut self.batch);
        }
        message::push_batch_entry(&mut self.batch, frame, ts, own);
    }

    /// Hands the pending batch to the socket (or the backlog).
    fn flush_batch(&mut self, limit: usize) {
        if self.batch.is_empty() {
            return;
        }
        let mut batch = std::mem::take(&mut self.batch);
        if !self.push(&batch, limit) {
            // `push` counted the record; every frame in it is lost.
            self.dropped += message::batch_len(&batch) as u64 - 1;
        }
        // Keep the allocation for the next batch.
        batch.clear();
        self.batch = batch;
    }

    /// Queues one encoded message, sending at once when nothing is waiting.
    fn push(&mut self, bytes: &[u8], limit: usize) -> bool {
        if self.dead.is_some() {
            return true;
        }
        if self.backlog.is_empty() {
            match seqpacket::send(self.sock.as_raw_fd(), bytes, true) {
                Ok(true) => return true,
                Ok(false) => {}
                Err(e) => {
                    self.dead = Some(e.to_string());
                    return true;
                }
            }
        }
        if self.backlog.len() < limit {
            self.backlog.push_back(bytes.to_vec());
            true
        } else {
            self.dropped += 1;
            false
        }
    }

    fn flush(&mut self) {
        while let Some(b) = self.backlog.front() {
            match seqpacket::send(self.sock.as_raw_fd(), b, true) {
                Ok(true) => {
                    self.backlog.pop_front();
                }
                Ok(false) => break,
                Err(e) => {
                    self.dead = Some(e.to_string());
                    self.backlog.clear();
                    break;
                }
            }
        }
    }
}

/// Encodes one frame record into `out`.
fn encode_frame(out: &mut Vec<u8>, frame: &CanAnyFrame, timestamp: u64, own: bool) {
    message::encode(
        &Message::Frame {
            frame: *frame,
            timestamp,
            own,
        },
        out,
    );
}

/// Who sent a frame.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Sender {
    Local,
    Remote(usize),
}

/// The broker of one virtual bus, and a participant on it.
pub struct Host {
    spec: String,
    bus: String,
    path: PathBuf,
    listener: Socket,
    cfg: HostConfig,
    participants: Vec<Participant>,
    next_id: u32,
    virtual_now: Option<u64>,
    wire: Wire,
    local_filters: FilterSet,
    local_recv_own: bool,
    inbox: VecDeque<Received>,
    events: Vec<BrokerEvent>,
    dropped: u64,
    enc: Vec<u8>,
    enc_own: Vec<u8>,
    rx: Vec<u8>,
    /// The poll set of [`Host::service`], kept to be reused.
    fds: Vec<libc::pollfd>,
    /// Lent to accept a newcomer only to refuse it, when out of descriptors.
    reserve: sys::DescriptorReserve,
    /// Out of descriptors without a reserve: the listener is left alone until then
    /// (a readable listener that cannot be accepted from would make `poll` spin).
    accept_paused_until: Option<Instant>,
}

/// How long the listener rests when a newcomer can be neither accepted nor refused.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(100);

/// Most events kept; later ones are counted in the last.
const MAX_EVENTS: usize = 10_000;

impl Host {
    /// Serves bus `name` (its socket at [`super::socket_path`]).
    pub fn bind(name: &str, cfg: HostConfig) -> Result<Host, OpenError> {
        let spec = format!("virtual:{name}");
        crate::registry::BusSpec::parse(&spec)?;
        let path = super::socket_path(name)?;
        let io_err = |e: io::Error| OpenError::Io {
            spec: spec.clone(),
            source: e,
        };
        static CLEARED: std::sync::Once = std::sync::Once::new();
        if let Some(dir) = path.parent() {
            CLEARED.call_once(|| drop(super::remove_stale_sockets(dir)));
        }
        match seqpacket::probe(&path) {
            Probe::Absent => {}
            Probe::Listening => {
                return Err(OpenError::AlreadyServed {
                    name: name.to_string(),
                    path,
                });
            }
            // Nobody answers: a broker died and left its socket behind.
            Probe::Nobody => std::fs::remove_file(&path).map_err(io_err)?,
            Probe::Failed(e) => return Err(io_err(e)),
        }
        let listener = seqpacket::new_socket().map_err(io_err)?;
        listener
            .bind(&SockAddr::unix(&path).map_err(io_err)?)
            .map_err(|e| {
                if e.kind() == io::ErrorKind::AddrInUse {
                    OpenError::AlreadyServed {
                        name: name.to_string(),
                        path: path.clone(),
                    }
                } else {
                    OpenError::Io {
                        spec: spec.clone(),
                        source: e,
                    }
                }
            })?;
        listener.listen(64).map_err(io_err)?;
        listener.set_nonblocking(true).map_err(io_err)?;
        let virtual_now = cfg.virtual_time.then_some(0);
        Ok(Host {
            spec,
            bus: name.to_string(),
            path,
            listener,
            wire: Wire::new(cfg.wire),
            cfg,
            participants: Vec::new(),
            next_id: 1,
            virtual_now,
            local_filters: FilterSet::default(),
            local_recv_own: false,
            inbox: VecDeque::new(),
            events: Vec::new(),
            dropped: 0,
            enc: Vec::with_capacity(MAX_MESSAGE),
            enc_own: Vec::with_capacity(MAX_MESSAGE),
            rx: vec![0u8; MAX_MESSAGE + 1],
            fds: Vec::new(),
            reserve: sys::DescriptorReserve::new(),
            accept_paused_until: None,
        })
    }

    /// The bus name.
    pub fn bus_name(&self) -> &str {
        &self.bus
    }

    /// Where the socket is.
    pub fn socket_path(&self) -> &std::path::Path {
        &self.path
    }

    /// Switches to virtual time and sets the clock (ns). Frames sent from now on are
    /// stamped from it. Time may not go backwards; an earlier value is ignored.
    pub fn set_virtual_time(&mut self, ns: u64) {
        let now = self.virtual_now.unwrap_or(0);
        self.virtual_now = Some(ns.max(now));
    }

    /// Whether the bus runs on virtual time.
    pub fn is_virtual_time(&self) -> bool {
        self.virtual_now.is_some()
    }

    /// Participants connected now (not counting the host).
    pub fn participant_count(&self) -> usize {
        self.participants
            .iter()
            .filter(|p| p.dead.is_none())
            .count()
    }

    /// Labels of the connected participants.
    pub fn participant_labels(&self) -> Vec<String> {
        self.participants
            .iter()
            .filter(|p| p.dead.is_none())
            .map(|p| p.label.clone())
            .collect()
    }

    /// Wire statistics.
    pub fn stats(&self) -> Stats {
        let s = self.wire.stats();
        let now = self.clock_ns().max(s.last_end_ns);
        Stats {
            frames: s.frames,
            bits: s.bits,
            busy_ns: s.busy_ns,
            first_ns: s.first_ns.unwrap_or(0),
            now_ns: now,
            dropped: self.dropped + self.participants.iter().map(|p| p.dropped).sum::<u64>(),
        }
    }

    /// Takes the events recorded since the last call.
    pub fn take_events(&mut self) -> Vec<BrokerEvent> {
        std::mem::take(&mut self.events)
    }

    fn clock_ns(&self) -> u64 {
        self.virtual_now.unwrap_or_else(|| Timestamp::wall_now().0)
    }

    fn event(&mut self, participant: u32, kind: EventKind, detail: String) {
        if self.events.len() < MAX_EVENTS {
            let at = Timestamp(self.clock_ns());
            self.events.push(BrokerEvent {
                at,
                participant,
                kind,
                detail,
            });
        }
    }

    /// Puts a frame on the wire and hands it to everyone who should see it.
    fn transmit(&mut self, frame: &CanAnyFrame, from: Sender) {
        let slot = self.wire.transmit(self.clock_ns(), frame);
        let ts = slot.end_ns;
        let limit = self.cfg.backlog_limit;
        if from == Sender::Local && self.cfg.batch_sends {
            // Into each receiver's batch; it leaves at the host's next wait.
            let mut single = false;
            for p in &mut self.participants {
                if p.wants(frame) {
                    if p.batches {
                        p.batch_frame(frame, ts, false, limit);
                    } else {
                        single = true;
                    }
                }
            }
            if single {
                encode_frame(&mut self.enc, frame, ts, false);
                for p in self.participants.iter_mut().filter(|p| !p.batches) {
                    if p.wants(frame) {
                        p.push(&self.enc, limit);
                    }
                }
            }
            self.deliver_local(frame, ts, true);
            return;
        }
        encode_frame(&mut self.enc, frame, ts, false);
        encode_frame(&mut self.enc_own, frame, ts, true);
        for (i, p) in self.participants.iter_mut().enumerate() {
            let own = from == Sender::Remote(i);
            if (own && !p.recv_own) || !p.wants(frame) {
                continue;
            }
            // The host's batched frames went on the wire first: they go out first.
            p.flush_batch(limit);
            p.push(if own { &self.enc_own } else { &self.enc }, limit);
        }
        self.deliver_local(frame, ts, from == Sender::Local);
    }

    /// Hands the host's own participant a frame, if its filters (and receive-own, for
    /// `own` frames) let it through.
    fn deliver_local(&mut self, frame: &CanAnyFrame, ts: u64, own: bool) {
        let limit = self.cfg.backlog_limit;
        if (!own || self.local_recv_own) && self.local_filters.accepts(frame) {
            if self.inbox.len() < limit {
                self.inbox.push_back(Received {
                    frame: *frame,
                    timestamp: Timestamp(ts),
                    own,
                });
            } else {
                self.dropped += 1;
            }
        }
    }

    /// Transmits the frames read in this round, arbitrating between senders.
    fn drain_pending(&mut self) {
        loop {
            let winner = self
                .participants
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.pending.front().map(|f| (arbitration_key(f), i)))
                .min();
            let Some((_, i)) = winner else { break };
            let frame = self.participants[i]
                .pending
                .pop_front()
                .expect("head exists");
            self.transmit(&frame, Sender::Remote(i));
        }
    }

    fn reply(&mut self, i: usize, msg: &Message) {
        let mut buf = Vec::with_capacity(64);
        message::encode(msg, &mut buf);
        let limit = self.cfg.backlog_limit;
        self.participants[i].push(&buf, limit);
    }

    fn handle(&mut self, i: usize, len: usize) {
        let id = self.participants[i].id;
        if len > MAX_MESSAGE {
            let what = format!(
                "message of {len} bytes is longer than any valid message ({MAX_MESSAGE} bytes)"
            );
            self.event(id, EventKind::Malformed, what.clone());
            self.reply(i, &Message::Error(what));
            return;
        }
        let msg = match message::decode(&self.rx[..len]) {
            Ok(m) => m,
            Err(e) => {
                let what = format!(
                    "malformed message from participant {id} ({}): {e}",
                    self.participants[i].label
                );
                self.event(id, EventKind::Malformed, what.clone());
                self.reply(i, &Message::Error(what));
                return;
            }
        };
        match msg {
            Message::Frame {
                frame: CanAnyFrame::Error(_),
                ..
            } => {
                let what =
                    format!("participant {id} sent an error frame; error frames cannot be sent");
                self.event(id, EventKind::Malformed, what.clone());
                self.reply(i, &Message::Error(what));
            }
            Message::Frame { frame, .. } => self.participants[i].pending.push_back(frame),
            Message::SetFilters(fs) => self.participants[i].filters.filters = fs,
            Message::SetErrorMask(m) => self.participants[i].filters.error_mask = m,
            Message::SetRecvOwn(on) => self.participants[i].recv_own = on,
            Message::SetFdFrames(on) => self.participants[i].fd_frames = on,
            Message::SetTime(t) => {
                // Frames already read were sent before the clock moved.
                self.drain_pending();
                self.set_virtual_time(t);
            }
            Message::StatsRequest => {
                let s = self.stats();
                self.reply(i, &Message::StatsReply(s));
            }
            Message::Hello(hello) => {
                let limit = self.cfg.backlog_limit;
                let p = &mut self.participants[i];
                // Frames batched before it said how it wants them go first, as a batch,
                // before the Welcome: what came before the Welcome came before it joined.
                p.flush_batch(limit);
                p.batches = !hello.one_frame_per_record;
                p.fd_frames = !hello.classic_only;
                let label = hello
                    .label
                    .chars()
                    .filter(|c| !c.is_control())
                    .take(200)
                    .collect::<String>();
                self.event(id, EventKind::Identified, label.clone());
                self.participants[i].label = label;
                let w = Welcome {
                    participant: id,
                    now_ns: self.clock_ns(),
                    virtual_time: self.is_virtual_time(),
                    bitrate: self.cfg.wire.bitrate,
                    data_bitrate: self.cfg.wire.data_bitrate,
                };
                self.reply(i, &Message::Welcome(w));
            }
            other => {
                let what = format!("participant {id} sent {other:?}, which only the broker sends");
                self.event(id, EventKind::Malformed, what.clone());
                self.reply(i, &Message::Error(what));
            }
        }
    }

    fn accept_all(&mut self) {
        loop {
            match self.listener.accept() {
                Ok((sock, _)) => {
                    if sock.set_nonblocking(true).is_err() {
                        continue;
                    }
                    seqpacket::grow_send_buffer(&sock, 4 << 20);
                    let id = self.next_id;
                    self.next_id += 1;
                    self.participants.push(Participant {
                        id,
                        label: format!("participant {id}"),
                        sock,
                        filters: FilterSet::default(),
                        recv_own: false,
                        batches: true,
                        fd_frames: true,
                        backlog: VecDeque::new(),
                        dropped: 0,
                        dead: None,
                        pending: VecDeque::new(),
                        batch: Vec::new(),
                    });
                    self.event(id, EventKind::Joined, String::new());
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) if sys::out_of_descriptors(&e) => {
                    if !self.refuse_newcomer(&e) {
                        self.accept_paused_until = Some(Instant::now() + ACCEPT_BACKOFF);
                        break;
                    }
                }
                Err(_) => break,
            }
        }
    }

    /// Out of descriptors (`e`) with a newcomer waiting: accepts it with the reserve
    /// descriptor, tells it why it cannot join ([`Message::Error`], which its
    /// [`super::Client`] reports as [`BusError::Refused`]) and hangs up. Whether it was
    /// refused (false: no reserve, or still no descriptor).
    fn refuse_newcomer(&mut self, e: &io::Error) -> bool {
        let what = sys::out_of_descriptors_text(&format!("the broker of {}", self.spec), e);
        let mut bytes = Vec::new();
        message::encode(&Message::Error(what.clone()), &mut bytes);
        let listener = &self.listener;
        // The accepted socket is closed inside: the reserve is taken back after.
        let refused = self.reserve.lend(|| {
            let (sock, _) = listener.accept()?;
            seqpacket::send(sock.as_raw_fd(), &bytes, true)
        });
        match refused {
            Some(Ok(_)) => {
                self.event(0, EventKind::Refused, what);
                true
            }
            _ => false,
        }
    }

    /// Hands the frames the host sent and batched ([`HostConfig::batch_sends`]) to the
    /// sockets: one record per participant. [`CanBus::recv`] and [`Host::service`] do
    /// this first; call it where the host sends and then does not wait.
    pub fn flush_sends(&mut self) {
        let limit = self.cfg.backlog_limit;
        for p in &mut self.participants {
            p.flush_batch(limit);
        }
    }

    /// Serves the sockets once: waits until something is ready or `deadline` passes,
    /// accepts newcomers, reads and handles every waiting message, delivers frames.
    pub fn service(&mut self, deadline: Option<Instant>) -> io::Result<()> {
        self.flush_sends();
        // The poll set is rebuilt in a buffer kept across calls: a spinning receive
        // calls this in a tight loop, and must not allocate every round.
        let mut fds = std::mem::take(&mut self.fds);
        let result = self.service_with(&mut fds, deadline);
        self.fds = fds;
        result
    }

    fn service_with(
        &mut self,
        fds: &mut Vec<libc::pollfd>,
        deadline: Option<Instant>,
    ) -> io::Result<()> {
        fds.clear();
        let paused = self.accept_paused_until.filter(|&t| t > Instant::now());
        self.accept_paused_until = paused;
        fds.push(libc::pollfd {
            // A negative fd is left out of the poll.
            fd: if paused.is_some() {
                -1
            } else {
                self.listener.as_raw_fd()
            },
            events: libc::POLLIN,
            revents: 0,
        });
        // Wake up to try the listener again.
        let deadline = match (deadline, paused) {
            (Some(d), Some(p)) => Some(d.min(p)),
            (d, p) => d.or(p),
        };
        for p in &self.participants {
            let mut events = libc::POLLIN;
            if !p.backlog.is_empty() {
                events |= libc::POLLOUT;
            }
            fds.push(libc::pollfd {
                fd: p.sock.as_raw_fd(),
                events,
                revents: 0,
            });
        }
        if sys::poll_until(fds, deadline)? == 0 {
            return Ok(());
        }
        let count = self.participants.len();
        for (i, fd) in fds.iter().enumerate().skip(1).take(count) {
            let i = i - 1;
            if fd.revents & libc::POLLOUT != 0 {
                self.participants[i].flush();
            }
            if fd.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0 {
                // A bounded number per round keeps one chatty participant from
                // starving the others.
                for _ in 0..1024 {
                    let raw = self.participants[i].sock.as_raw_fd();
                    match seqpacket::recv(raw, &mut self.rx, true) {
                        Ok(Recv::Record(n)) => self.handle(i, n),
                        Ok(Recv::WouldBlock) => break,
                        Ok(Recv::Closed) => {
                            self.participants[i]
                                .dead
                                .get_or_insert_with(|| "closed the connection".into());
                            break;
                        }
                        Err(e) => {
                            self.participants[i].dead = Some(e.to_string());
                            break;
                        }
                    }
                }
            }
        }
        self.drain_pending();
        if fds[0].revents & libc::POLLIN != 0 {
            self.accept_all();
        }
        self.reap();
        Ok(())
    }

    fn reap(&mut self) {
        let mut i = 0;
        while i < self.participants.len() {
            if let Some(why) = self.participants[i].dead.clone() {
                let p = self.participants.remove(i);
                self.dropped += p.dropped;
                self.event(p.id, EventKind::Left, format!("{}: {why}", p.label));
            } else {
                if self.participants[i].dropped > 0 {
                    let (id, n) = (self.participants[i].id, self.participants[i].dropped);
                    self.dropped += n;
                    self.participants[i].dropped = 0;
                    self.event(
                        id,
                        EventKind::Overflow,
                        format!("{n} frames dropped: participant not reading"),
                    );
                }
                i += 1;
            }
        }
    }

    /// Serves until `deadline` (or for ever), then returns.
    pub fn serve_until(&mut self, deadline: Option<Instant>) -> io::Result<()> {
        while !sys::passed(deadline) {
            self.service(deadline)?;
        }
        Ok(())
    }

    /// Waits until at least `n` participants have joined, serving meanwhile.
    pub fn wait_for_participants(&mut self, n: usize, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while self.participant_count() < n {
            if Instant::now() >= deadline || self.service(Some(deadline)).is_err() {
                return self.participant_count() >= n;
            }
        }
        true
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        self.flush_sends();
        let _ = std::fs::remove_file(&self.path);
    }
}

impl CanBus for Host {
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError> {
        super::client::refuse_error_frame(&self.spec, frame)?;
        self.transmit(frame, Sender::Local);
        Ok(())
    }

    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError> {
        // Batched frames leave before we look at our own inbox: the others must not
        // wait while we read our echoes.
        self.flush_sends();
        let spin_end = sys::spin_until(deadline);
        loop {
            if let Some(r) = self.inbox.pop_front() {
                return Ok(Some(r));
            }
            let now = Instant::now();
            // Spin (non-blocking rounds) first, then block until the deadline; one last
            // non-blocking round once it has passed picks up what is already waiting.
            let wait = if sys::passed(deadline) || now < spin_end {
                Some(now)
            } else {
                deadline
            };
            self.service(wait).map_err(|e| BusError::Io {
                bus: self.spec.clone(),
                source: e,
            })?;
            if sys::passed(deadline) {
                return Ok(self.inbox.pop_front());
            }
            if self.inbox.is_empty() && wait == Some(now) {
                // Spinning: yield between rounds so that a peer waiting for this CPU on a
                // loaded machine gets it (see `Client`'s wait; free on an idle one).
                std::thread::yield_now();
            }
        }
    }

    fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), BusError> {
        self.local_filters.filters = filters.to_vec();
        Ok(())
    }

    fn set_error_mask(&mut self, mask: u32) -> Result<(), BusError> {
        self.local_filters.error_mask = mask;
        Ok(())
    }

    fn set_recv_own(&mut self, on: bool) -> Result<(), BusError> {
        self.local_recv_own = on;
        Ok(())
    }

    fn state(&self) -> BusState {
        BusState::ErrorActive
    }

    fn now(&self) -> Timestamp {
        Timestamp(self.clock_ns())
    }

    fn name(&self) -> &str {
        &self.spec
    }
}

/// A [`Host`] on a thread of its own, for processes that only need the bus to exist.
pub struct BrokerThread {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Host>>,
    path: PathBuf,
}

impl BrokerThread {
    /// Binds bus `name` and serves it on a new thread.
    pub fn spawn(name: &str, cfg: HostConfig) -> Result<BrokerThread, OpenError> {
        let mut host = Host::bind(name, cfg)?;
        // Nobody reads the host's own inbox here.
        host.local_filters.filters.clear();
        let path = host.path.clone();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name(format!("vbus-{name}"))
            .spawn(move || {
                while !flag.load(Ordering::Relaxed) {
                    if host
                        .service(Some(Instant::now() + Duration::from_millis(20)))
                        .is_err()
                    {
                        break;
                    }
                }
                host
            })
            .map_err(|e| OpenError::Io {
                spec: format!("virtual:{name}"),
                source: e,
            })?;
        Ok(BrokerThread {
            stop,
            handle: Some(handle),
            path,
        })
    }

    /// The socket path.
    pub fn socket_path(&self) -> &std::path::Path {
        &self.path
    }

    /// Stops the thread and returns the broker (for its statistics and events); the bus
    /// goes away when the returned `Host` is dropped.
    pub fn stop(mut self) -> Option<Host> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().and_then(|h| h.join().ok())
    }
}

impl Drop for BrokerThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
