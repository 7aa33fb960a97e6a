//! The runner's side of the bus: any [`CanBus`], plus the two things the tick loop needs
//! beyond it — a clock to set under lockstep, and wire figures for the report.
//!
//! Why a trait rather than the `Host` everywhere: the same loop runs over the virtual bus
//! it hosts itself (virtual time in lockstep, the wall clock in real time) and over a
//! kernel SocketCAN interface that it only joins (`socketcan:vcan0`, `socketcan:can0`),
//! where the clock is the kernel's and nobody models the wire. The loop is generic over
//! [`RunBus`], so the virtual bus keeps its direct, monomorphised hot path and the
//! SocketCAN side is a `Box<dyn CanBus>` from [`bench_can::open`].

use std::time::Instant;

use bench_can::virtual_bus::{Host, Stats};
use bench_can::wire_model::{WireConfig, frame_bits};
use bench_can::{BusError, BusState, CanAnyFrame, CanBus, CanFilter, Received, Timestamp};

/// What the runner needs of its bus beyond [`CanBus`].
pub trait RunBus: CanBus {
    /// Sets the bus clock to `ns` of virtual time, if the bus runs on virtual time (the
    /// hosted virtual bus under lockstep); otherwise nothing (the bus has its own clock).
    fn set_tick_time(&mut self, ns: u64);

    /// Whether frames are stamped from a virtual clock (and a run is reproducible bit
    /// for bit).
    fn is_virtual_time(&self) -> bool;

    /// Wire figures so far: frames, busy time, load, frames dropped.
    fn wire_stats(&self) -> Stats;

    /// Whether the runner must read up to the echo of its own `Sync` to know what came
    /// before it on the bus: true on a bus whose order is made elsewhere (a kernel
    /// interface, a broker in another process), where a frame can reach the bus after
    /// the runner's last read and before its `Sync`, and the echo is the one mark of
    /// where the `Sync` sits in that order. False where nothing can come between (see
    /// the [`Host`]'s impl).
    fn orders_by_echo(&self) -> bool;
}

impl RunBus for Host {
    fn set_tick_time(&mut self, ns: u64) {
        if self.is_virtual_time() {
            self.set_virtual_time(ns);
        }
    }
    fn is_virtual_time(&self) -> bool {
        Host::is_virtual_time(self)
    }
    fn wire_stats(&self) -> Stats {
        self.stats()
    }
    /// Nothing to wait for: the host puts its own frames on the wire the moment it sends
    /// them, and other participants' frames only when it serves their sockets, which it
    /// does not between the runner's drain (read until a round brings nothing) and its
    /// `Sync`. So every frame before the `Sync` on this bus has been read already.
    fn orders_by_echo(&self) -> bool {
        false
    }
}

/// A bus the runner joined rather than hosts (SocketCAN): its frames are tallied as they
/// are received, with the wire model's exact bit lengths, for the bus load figure.
///
/// Under lockstep its [`now`](CanBus::now) follows the ticks (see [`RunBus::set_tick_time`]),
/// so fault windows mean the same run time as on the virtual bus; frames keep the kernel's
/// timestamps.
///
/// Receive-own-messages is on in the runner, so every frame on the interface reaches
/// [`recv`](CanBus::recv) exactly once (the harness's own as echoes), and the tally sees
/// each frame once. The load is busy time over the time from the first frame to the
/// last, on the kernel's timestamps.
pub struct Joined {
    inner: Box<dyn CanBus>,
    wire: WireConfig,
    frames: u64,
    bits: u64,
    busy_ns: u64,
    first_ns: Option<u64>,
    last_ns: u64,
    /// Lockstep: tick 0's wall time and the current tick's time, ns.
    tick_clock: Option<(u64, u64)>,
}

impl Joined {
    /// Wraps an opened bus; `wire` gives the bit rates used to turn bits into time.
    pub fn new(inner: Box<dyn CanBus>, wire: WireConfig) -> Joined {
        Joined {
            inner,
            wire,
            frames: 0,
            bits: 0,
            busy_ns: 0,
            first_ns: None,
            last_ns: 0,
            tick_clock: None,
        }
    }

    fn tally(&mut self, rx: &Received) {
        let bits = frame_bits(&rx.frame);
        let ns = bits.duration_ns(&self.wire);
        self.frames += 1;
        self.bits += u64::from(bits.total());
        self.busy_ns += ns;
        let end = rx.timestamp.as_nanos();
        let start = end.saturating_sub(ns);
        self.first_ns = Some(self.first_ns.map_or(start, |f| f.min(start)));
        self.last_ns = self.last_ns.max(end);
    }
}

impl CanBus for Joined {
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError> {
        self.inner.send(frame)
    }
    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError> {
        let rx = self.inner.recv(deadline)?;
        if let Some(rx) = &rx {
            self.tally(rx);
        }
        Ok(rx)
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
    fn state(&self) -> BusState {
        self.inner.state()
    }
    /// Under lockstep (once [`RunBus::set_tick_time`] was called): tick 0's wall time
    /// plus the tick's time, so that fault windows and delays count in ticks as on the
    /// virtual bus; otherwise the bus's own clock.
    fn now(&self) -> Timestamp {
        match self.tick_clock {
            Some((origin, ns)) => Timestamp(origin + ns),
            None => self.inner.now(),
        }
    }
    fn name(&self) -> &str {
        self.inner.name()
    }
}

impl RunBus for Joined {
    fn set_tick_time(&mut self, ns: u64) {
        let origin = match self.tick_clock {
            Some((origin, _)) => origin,
            None => self.inner.now().as_nanos().saturating_sub(ns),
        };
        self.tick_clock = Some((origin, ns));
    }
    fn is_virtual_time(&self) -> bool {
        false
    }
    fn wire_stats(&self) -> Stats {
        Stats {
            frames: self.frames,
            bits: self.bits,
            busy_ns: self.busy_ns,
            first_ns: self.first_ns.unwrap_or(0),
            now_ns: self.last_ns,
            dropped: 0,
        }
    }
    fn orders_by_echo(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bench_can::virtual_bus::{BrokerThread, Client, HostConfig, fresh_name};

    /// The tally over a joined bus: every frame once, load = busy / span.
    #[test]
    fn joined_bus_tallies_what_it_receives() {
        let name = fresh_name("runbus-test");
        let broker = BrokerThread::spawn(&name, HostConfig::default()).unwrap();
        let mut a = Joined::new(
            Box::new(Client::connect(&name).unwrap()),
            WireConfig::default(),
        );
        let mut b = Client::connect(&name).unwrap();
        a.set_recv_own(true).unwrap();
        let f = bench_can::log::parse_frame("123#0102030405060708").unwrap();
        for _ in 0..3 {
            b.send(&f).unwrap();
        }
        a.send(&f).unwrap();
        let deadline = Instant::now() + std::time::Duration::from_secs(5);
        let mut n = 0;
        while n < 4 {
            if a.recv(Some(deadline)).unwrap().is_some() {
                n += 1;
            } else {
                panic!("only {n} frames arrived");
            }
        }
        let s = a.wire_stats();
        assert_eq!(s.frames, 4);
        let one = frame_bits(&f);
        assert_eq!(s.bits, 4 * u64::from(one.total()));
        assert_eq!(s.busy_ns, 4 * one.duration_ns(&WireConfig::default()));
        assert!(!a.is_virtual_time());
        assert!(s.load_percent() > 0.0 && s.load_percent() <= 100.0, "{s:?}");
        drop(broker);
    }
}
