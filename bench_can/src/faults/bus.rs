//! [`FaultyBus`]: the decorator that applies a [`FaultPlan`] to a bus.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::event::FaultEvent;
use super::spec::{Action, Direction, Fault, FaultPlan};
use crate::bus::{BusState, CanBus, Received, Timestamp};
use crate::error::BusError;
use crate::filter::CanFilter;
use crate::frame::{self, CanAnyFrame};

/// Most events kept between two [`FaultyBus::take_events`]; later ones are counted.
const MAX_EVENTS: usize = 1_000_000;
/// Most flood frames injected in one call; the rest of a catch-up is skipped.
const MAX_FLOOD_BURST: u64 = 10_000;
/// Shortest wait for a scheduled release inside `recv`, so that a release a few
/// nanoseconds away does not turn the wait into a busy loop.
const MIN_WAIT: Duration = Duration::from_micros(100);

/// Per fault and per side.
#[derive(Default)]
struct Side {
    /// Matching frames seen inside the window (for `every`).
    matched: u64,
    /// The frame a reorder fault holds until the next one has passed.
    reorder_held: Option<Received>,
    /// Freeze: the last frame seen per id word.
    frozen: HashMap<u32, CanAnyFrame>,
}

struct Stage {
    fault: Fault,
    rng: ChaCha8Rng,
    send: Side,
    recv: Side,
    /// Flood: bus time (absolute ns) of the next injection.
    flood_next: Option<u64>,
    /// Bus-off: whether the node was off at the last look.
    bus_off: bool,
}

/// A frame held by a delay fault.
struct Held {
    release: u64,
    seq: u64,
    /// The stage it continues at.
    stage: usize,
    item: Received,
}

/// What a stage does to one frame.
enum Step {
    Pass,
    Vanish(String),
    Hold { release: u64, detail: String },
    Copies { copies: u32, detail: String },
    Replace { frame: CanAnyFrame, detail: String },
    ReorderHold(String),
    ReorderRelease(Received),
}

/// A bus with faults injected on this side of it (see the [module docs](super)).
pub struct FaultyBus<B> {
    inner: B,
    stages: Vec<Stage>,
    origin: u64,
    events: Vec<FaultEvent>,
    events_lost: u64,
    held_send: Vec<Held>,
    held_recv: Vec<Held>,
    ready: VecDeque<Received>,
    seq: u64,
}

impl<B> std::fmt::Debug for FaultyBus<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultyBus")
            .field("faults", &self.stages.len())
            .field("events", &self.events.len())
            .field("held", &(self.held_send.len() + self.held_recv.len()))
            .finish()
    }
}

fn hit(rng: &mut ChaCha8Rng, p: f64) -> bool {
    p >= 1.0 || (p > 0.0 && rng.random::<f64>() < p)
}

/// The same frame with another payload of the same length.
fn with_payload(original: &CanAnyFrame, data: &[u8]) -> CanAnyFrame {
    let (fd, flags) = match original {
        CanAnyFrame::Fd(f) => (true, f.flags().bits() & 0b11),
        _ => (false, 0),
    };
    frame::build(frame::id_word(original), data, fd, flags).unwrap_or(*original)
}

fn next_due(held: &[Held], now: u64) -> Option<usize> {
    held.iter()
        .enumerate()
        .filter(|(_, h)| h.release <= now)
        .min_by_key(|(_, h)| (h.release, h.seq))
        .map(|(i, _)| i)
}

impl<B: CanBus> FaultyBus<B> {
    /// Wraps `inner`. Each fault draws from its own ChaCha8 stream of `plan.seed`, so
    /// adding a fault does not change the choices of the others.
    pub fn new(inner: B, plan: FaultPlan) -> Self {
        let stages = plan
            .faults
            .into_iter()
            .enumerate()
            .map(|(i, fault)| {
                let mut rng = ChaCha8Rng::seed_from_u64(plan.seed);
                rng.set_stream(i as u64);
                Stage {
                    fault,
                    rng,
                    send: Side::default(),
                    recv: Side::default(),
                    flood_next: None,
                    bus_off: false,
                }
            })
            .collect();
        FaultyBus {
            inner,
            stages,
            origin: 0,
            events: Vec::new(),
            events_lost: 0,
            held_send: Vec::new(),
            held_recv: Vec::new(),
            ready: VecDeque::new(),
            seq: 0,
        }
    }

    /// Sets the bus time that windows count from (default 0, right for virtual time,
    /// which starts at 0). On a wall-clock bus, set it to the run's start before the
    /// first send or receive.
    pub fn set_origin(&mut self, origin: Timestamp) {
        self.origin = origin.0;
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The wrapped bus, mutably (frames sent on it directly bypass the faults).
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// Unwraps the bus. Frames still held by delay or reorder faults are lost.
    pub fn into_inner(self) -> B {
        self.inner
    }

    /// The faults, in plan order.
    pub fn faults(&self) -> impl Iterator<Item = &Fault> {
        self.stages.iter().map(|s| &s.fault)
    }

    /// The events recorded since the last call, in the order they happened.
    pub fn take_events(&mut self) -> Vec<FaultEvent> {
        std::mem::take(&mut self.events)
    }

    /// The events recorded and not yet taken.
    pub fn events(&self) -> &[FaultEvent] {
        &self.events
    }

    /// Events not recorded because a million were waiting to be taken.
    pub fn events_lost(&self) -> u64 {
        self.events_lost
    }

    /// Frames held by delay and reorder faults right now.
    pub fn held(&self) -> usize {
        self.held_send.len()
            + self.held_recv.len()
            + self
                .stages
                .iter()
                .map(|s| {
                    usize::from(s.send.reorder_held.is_some())
                        + usize::from(s.recv.reorder_held.is_some())
                })
                .sum::<usize>()
    }

    /// Does what is due at the bus's current time without sending or receiving: releases
    /// delayed frames, injects flood frames, notes bus-off transitions. `send` and `recv`
    /// do this first; a runner calls it once per tick so that nothing waits for the next
    /// frame. Failures to transmit released or injected frames are recorded as events.
    pub fn pump(&mut self) {
        let now = self.inner.now().0;
        self.release_due(now);
    }

    /// [`CanBus::send`], saying how many frames went to the inner bus now: 0 when a
    /// fault dropped the frame or holds it (delay, reorder), 2 when one duplicated it.
    /// The runner needs it to know whether its `Sync` is on the wire (and its echo due).
    pub fn send_through(&mut self, frame: &CanAnyFrame) -> Result<usize, BusError> {
        let now = self.inner.now().0;
        self.release_due(now);
        if let Some(off) = self.bus_off_at(now) {
            let id = Some(frame::raw_id(frame));
            self.record(
                now,
                off,
                Some(Direction::Send),
                id,
                "send refused: node bus-off".into(),
            );
            return Err(BusError::BusOff {
                bus: self.inner.name().to_string(),
            });
        }
        let mut out = Vec::new();
        let item = Received {
            frame: *frame,
            timestamp: Timestamp(now),
            own: false,
        };
        self.process(Direction::Send, 0, item, now, &mut out);
        let mut result = Ok(out.len());
        for f in out {
            if let Err(e) = self.inner.send(&f.frame)
                && result.is_ok()
            {
                result = Err(e);
            }
        }
        result
    }

    fn rel(&self, now: u64) -> u64 {
        now.saturating_sub(self.origin)
    }

    fn record(
        &mut self,
        at: u64,
        fault: usize,
        direction: Option<Direction>,
        id: Option<u32>,
        detail: String,
    ) {
        if self.events.len() >= MAX_EVENTS {
            self.events_lost += 1;
            return;
        }
        let kind = self.stages[fault].fault.kind();
        self.events.push(FaultEvent {
            at: Timestamp(at),
            fault,
            kind,
            direction,
            id,
            detail,
        });
    }

    /// The bus-off fault whose window holds `now`, if any.
    fn bus_off_at(&self, now: u64) -> Option<usize> {
        let t = self.rel(now);
        self.stages
            .iter()
            .position(|s| matches!(s.fault.action, Action::BusOff) && s.fault.window.contains(t))
    }

    /// Decides what stage `i` does to `item`.
    fn step(&mut self, i: usize, way: Direction, item: &Received, now: u64) -> Step {
        let t = self.rel(now);
        let stage = &mut self.stages[i];
        let fault = &stage.fault;
        if !fault.direction.covers(way) {
            return Step::Pass;
        }
        let active = fault.window.contains(t);
        let matches = fault.ids.matches(&item.frame);
        let rng = &mut stage.rng;
        let side = if way == Direction::Send {
            &mut stage.send
        } else {
            &mut stage.recv
        };
        match fault.action {
            Action::Flood { .. } | Action::BusOff => Step::Pass,
            Action::Reorder { probability } => {
                if let Some(held) = side.reorder_held.take() {
                    Step::ReorderRelease(held)
                } else if active && matches && hit(rng, probability) {
                    side.reorder_held = Some(*item);
                    Step::ReorderHold("held until the next frame has passed".into())
                } else {
                    Step::Pass
                }
            }
            Action::Freeze if matches => {
                let key = frame::id_word(&item.frame);
                match side.frozen.get(&key) {
                    Some(old) if active => Step::Replace {
                        frame: *old,
                        detail: format!(
                            "payload {} repeated instead of {}",
                            hex(frame::payload(old)),
                            hex(frame::payload(&item.frame))
                        ),
                    },
                    _ => {
                        // Outside the window, and the first frame inside it when none came
                        // before, set the value that will be repeated.
                        side.frozen.insert(key, item.frame);
                        Step::Pass
                    }
                }
            }
            _ if !active || !matches => Step::Pass,
            Action::Freeze => Step::Pass,
            Action::Drop { probability, every } => {
                side.matched += 1;
                if let Some(n) = every.filter(|n| side.matched % n == 0) {
                    Step::Vanish(format!(
                        "dropped (every {n}: frame {} in the window)",
                        side.matched
                    ))
                } else if hit(rng, probability) {
                    Step::Vanish(format!("dropped (probability {probability})"))
                } else {
                    Step::Pass
                }
            }
            Action::Silence => Step::Vanish("silenced".into()),
            Action::Delay {
                delay_ns,
                jitter_ns,
                probability,
            } => {
                if !hit(rng, probability) {
                    return Step::Pass;
                }
                let jitter = if jitter_ns > 0 {
                    rng.random_range(0..=jitter_ns)
                } else {
                    0
                };
                let release = now.saturating_add(delay_ns + jitter);
                Step::Hold {
                    release,
                    detail: format!(
                        "held {} us, until {}",
                        (delay_ns + jitter) / 1000,
                        Timestamp(release)
                    ),
                }
            }
            Action::Duplicate {
                copies,
                probability,
            } => {
                if hit(rng, probability) {
                    Step::Copies {
                        copies,
                        detail: format!(
                            "{copies} extra cop{}",
                            if copies == 1 { "y" } else { "ies" }
                        ),
                    }
                } else {
                    Step::Pass
                }
            }
            Action::Corrupt { bits, probability } => {
                let payload = frame::payload(&item.frame);
                if payload.is_empty() || !hit(rng, probability) {
                    return Step::Pass;
                }
                let n = payload.len() * 8;
                let mut flipped =
                    rand::seq::index::sample(rng, n, (bits as usize).min(n)).into_vec();
                flipped.sort_unstable();
                let mut data = payload.to_vec();
                for &b in &flipped {
                    data[b / 8] ^= 0x80 >> (b % 8);
                }
                let list = flipped
                    .iter()
                    .map(|b| b.to_string())
                    .collect::<Vec<_>>()
                    .join(", ");
                Step::Replace {
                    frame: with_payload(&item.frame, &data),
                    detail: format!(
                        "bit{} {list} flipped (bit 0 = MSB of byte 0)",
                        if flipped.len() == 1 { "" } else { "s" }
                    ),
                }
            }
        }
    }

    /// Runs `item` through the stages from `from` on; what comes out goes to `out`.
    fn process(
        &mut self,
        way: Direction,
        from: usize,
        mut item: Received,
        now: u64,
        out: &mut Vec<Received>,
    ) {
        let mut i = from;
        while i < self.stages.len() {
            let id = Some(frame::raw_id(&item.frame));
            match self.step(i, way, &item, now) {
                Step::Pass => {}
                Step::Vanish(detail) => {
                    self.record(now, i, Some(way), id, detail);
                    return;
                }
                Step::Hold { release, detail } => {
                    self.record(now, i, Some(way), id, detail);
                    self.seq += 1;
                    let held = Held {
                        release,
                        seq: self.seq,
                        stage: i + 1,
                        item,
                    };
                    if way == Direction::Send {
                        self.held_send.push(held)
                    } else {
                        self.held_recv.push(held)
                    }
                    return;
                }
                Step::Copies { copies, detail } => {
                    self.record(now, i, Some(way), id, detail);
                    for _ in 0..=copies {
                        self.process(way, i + 1, item, now, out);
                    }
                    return;
                }
                Step::Replace { frame, detail } => {
                    self.record(now, i, Some(way), id, detail);
                    item.frame = frame;
                }
                Step::ReorderHold(detail) => {
                    self.record(now, i, Some(way), id, detail);
                    return;
                }
                Step::ReorderRelease(held) => {
                    self.process(way, i + 1, item, now, out);
                    self.process(way, i + 1, held, now, out);
                    return;
                }
            }
            i += 1;
        }
        out.push(item);
    }

    /// Transmits a frame that a fault released or injected; failures become events.
    fn transmit_late(&mut self, frame: &CanAnyFrame, now: u64, cause: usize) {
        let id = Some(frame::raw_id(frame));
        if let Some(off) = self.bus_off_at(now) {
            self.record(
                now,
                off,
                Some(Direction::Send),
                id,
                "released frame lost: node bus-off".into(),
            );
            return;
        }
        if let Err(e) = self.inner.send(frame) {
            self.record(
                now,
                cause,
                Some(Direction::Send),
                id,
                format!("could not be sent: {e}"),
            );
        }
    }

    fn release_due(&mut self, now: u64) {
        let t = self.rel(now);
        // Bus-off transitions first: they decide the fate of what is released below.
        for i in 0..self.stages.len() {
            if matches!(self.stages[i].fault.action, Action::BusOff) {
                let on = self.stages[i].fault.window.contains(t);
                if on != self.stages[i].bus_off {
                    self.stages[i].bus_off = on;
                    let what = if on {
                        "node bus-off: sends fail, nothing received"
                    } else {
                        "node recovered: error-active"
                    };
                    self.record(now, i, None, None, what.into());
                }
            }
        }
        while let Some(k) = next_due(&self.held_send, now) {
            let h = self.held_send.swap_remove(k);
            let mut out = Vec::new();
            self.process(Direction::Send, h.stage, h.item, now, &mut out);
            for f in out {
                self.transmit_late(&f.frame, now, h.stage - 1);
            }
        }
        while let Some(k) = next_due(&self.held_recv, now) {
            let h = self.held_recv.swap_remove(k);
            let mut item = h.item;
            item.timestamp = item.timestamp.max(Timestamp(h.release));
            let mut out = Vec::new();
            self.process(Direction::Recv, h.stage, item, now, &mut out);
            self.ready.extend(out);
        }
        // A reorder window that closed lets its held frame go.
        for i in 0..self.stages.len() {
            if !matches!(self.stages[i].fault.action, Action::Reorder { .. })
                || !self.stages[i].fault.window.is_over(t)
            {
                continue;
            }
            if let Some(item) = self.stages[i].send.reorder_held.take() {
                let mut out = Vec::new();
                self.process(Direction::Send, i + 1, item, now, &mut out);
                for f in out {
                    self.transmit_late(&f.frame, now, i);
                }
            }
            if let Some(item) = self.stages[i].recv.reorder_held.take() {
                let mut out = Vec::new();
                self.process(Direction::Recv, i + 1, item, now, &mut out);
                self.ready.extend(out);
            }
        }
        self.flood(now);
    }

    fn flood(&mut self, now: u64) {
        for i in 0..self.stages.len() {
            let Action::Flood { frame, interval_ns } = self.stages[i].fault.action else {
                continue;
            };
            let w = self.stages[i].fault.window;
            let start = self.origin.saturating_add(w.start_ns);
            let end = w.end_ns.map(|e| self.origin.saturating_add(e));
            let open = |t: u64| end.is_none_or(|e| t < e);
            let mut next = self.stages[i].flood_next.unwrap_or(start);
            let mut sent = 0;
            while next <= now && open(next) && sent < MAX_FLOOD_BURST {
                let id = Some(frame::raw_id(&frame));
                match self.inner.send(&frame) {
                    Ok(()) => self.record(
                        next,
                        i,
                        Some(Direction::Send),
                        id,
                        "babbling frame injected".into(),
                    ),
                    Err(e) => self.record(
                        next,
                        i,
                        Some(Direction::Send),
                        id,
                        format!("injection failed: {e}"),
                    ),
                }
                next += interval_ns;
                sent += 1;
            }
            if next <= now && open(next) {
                let last = end.map_or(now, |e| now.min(e - 1));
                let skipped = (last - next) / interval_ns + 1;
                next += skipped * interval_ns;
                self.record(
                    now,
                    i,
                    Some(Direction::Send),
                    None,
                    format!(
                        "{skipped} injections skipped: more than {MAX_FLOOD_BURST} due at once"
                    ),
                );
            }
            self.stages[i].flood_next = Some(next);
        }
    }

    /// The next bus time (absolute ns, after `now`) at which something is scheduled.
    fn next_wakeup(&self, now: u64) -> Option<u64> {
        let held = self
            .held_send
            .iter()
            .chain(&self.held_recv)
            .map(|h| h.release);
        let floods = self.stages.iter().filter_map(|s| match s.fault.action {
            Action::Flood { .. } => {
                let next = s
                    .flood_next
                    .unwrap_or(self.origin.saturating_add(s.fault.window.start_ns));
                let open = s
                    .fault
                    .window
                    .end_ns
                    .is_none_or(|e| next < self.origin.saturating_add(e));
                open.then_some(next)
            }
            _ => None,
        });
        held.chain(floods).filter(|&t| t > now).min()
    }

    /// The next frame ready for the caller, dropping those a bus-off node cannot see.
    fn pop_ready(&mut self, now: u64) -> Option<Received> {
        while let Some(r) = self.ready.pop_front() {
            match self.bus_off_at(now) {
                Some(off) => {
                    let id = Some(frame::raw_id(&r.frame));
                    self.record(
                        now,
                        off,
                        Some(Direction::Recv),
                        id,
                        "frame lost: node bus-off".into(),
                    );
                }
                None => return Some(r),
            }
        }
        None
    }
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02X}")).collect()
}

impl<B: CanBus> CanBus for FaultyBus<B> {
    /// Sends through the send-side faults. During a bus-off window this fails with
    /// [`BusError::BusOff`] and the frame is not sent.
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError> {
        self.send_through(frame).map(|_| ())
    }

    /// Receives through the receive-side faults. While frames are held, the wait is cut
    /// short at their release time (on the bus clock; under virtual time they are
    /// released once the clock has moved past it). During a bus-off window every frame
    /// is consumed and lost.
    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError> {
        loop {
            let now = self.inner.now().0;
            self.release_due(now);
            if let Some(r) = self.pop_ready(now) {
                return Ok(Some(r));
            }
            let expired = deadline.is_some_and(|d| Instant::now() >= d);
            let wake = self
                .next_wakeup(now)
                .map(|w| Instant::now() + Duration::from_nanos(w - now).max(MIN_WAIT));
            let wait = match (deadline, wake) {
                _ if expired => deadline,
                (Some(d), Some(w)) => Some(d.min(w)),
                (d, None) => d,
                (None, w) => w,
            };
            match self.inner.recv(wait)? {
                Some(r) => {
                    let now = self.inner.now().0;
                    if let Some(off) = self.bus_off_at(now) {
                        let id = Some(frame::raw_id(&r.frame));
                        self.record(
                            now,
                            off,
                            Some(Direction::Recv),
                            id,
                            "frame lost: node bus-off".into(),
                        );
                        continue;
                    }
                    let mut out = Vec::new();
                    self.process(Direction::Recv, 0, r, now, &mut out);
                    self.ready.extend(out);
                }
                None if expired || deadline.is_some_and(|d| Instant::now() >= d) => {
                    let now = self.inner.now().0;
                    self.release_due(now);
                    return Ok(self.pop_ready(now));
                }
                None => {}
            }
        }
    }

    fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), BusError> {
        self.inner.set_filters(filters)
    }

    fn set_error_mask(&mut self, mask: u32) -> Result<(), BusError> {
        self.inner.set_error_mask(mask)
    }

    fn set_recv_own(&mut self, on: bool) -> Result<(), BusError> {
        self.inner.set_recv_own(on)
    }

    /// [`BusState::BusOff`] inside a bus-off window, otherwise the inner bus's state.
    fn state(&self) -> BusState {
        if self.bus_off_at(self.inner.now().0).is_some() {
            BusState::BusOff
        } else {
            self.inner.state()
        }
    }

    fn now(&self) -> Timestamp {
        self.inner.now()
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}
