//! The [`CanBus`] trait: what every backend offers.
//!
//! The trait follows SocketCAN's semantics, because that is what a controller on a real
//! bench sees: a frame sent is delivered to every *other* participant; the sender sees
//! its own frame only with receive-own-messages switched on; filters are id/mask pairs,
//! optionally inverted, OR-ed together; error frames are delivered only to those who
//! asked for them. Receiving takes an absolute deadline so that a real-time loop can
//! wait "until the end of this period" without recomputing timeouts.

use std::fmt;
use std::time::{Duration, Instant};

use crate::error::BusError;
use crate::filter::CanFilter;
use crate::frame::{self, CanAnyFrame};

/// A point in bus time, in nanoseconds.
///
/// On SocketCAN and on a virtual bus in real-time mode this is wall-clock time since
/// the Unix epoch (what `candump -L` prints). On a virtual bus in virtual-time mode it
/// is the virtual clock the lockstep runner sets, starting at zero, which is what makes
/// lockstep logs reproducible.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(pub u64);

impl Timestamp {
    /// From seconds (rounded to the nanosecond).
    pub fn from_secs_f64(s: f64) -> Self {
        Timestamp((s * 1e9).round().max(0.0) as u64)
    }
    /// As seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }
    /// Nanoseconds.
    pub fn as_nanos(self) -> u64 {
        self.0
    }
    /// Now on the wall clock (`CLOCK_REALTIME`).
    pub fn wall_now() -> Self {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Timestamp(d.as_nanos() as u64)
    }
}

impl fmt::Display for Timestamp {
    /// `seconds.microseconds`, as candump prints it.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{:06}",
            self.0 / 1_000_000_000,
            (self.0 % 1_000_000_000) / 1_000
        )
    }
}

/// A frame as received, with when it completed on the wire and whether we sent it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    /// The frame.
    pub frame: CanAnyFrame,
    /// When the frame completed on the bus (end of frame).
    pub timestamp: Timestamp,
    /// The frame is this participant's own, echoed because receive-own-messages is on
    /// (SocketCAN's `MSG_CONFIRM`).
    pub own: bool,
}

impl Received {
    /// The raw id (no flags).
    pub fn id(&self) -> u32 {
        frame::raw_id(&self.frame)
    }
    /// The id as candump writes it: three hex digits for standard, eight for extended.
    pub fn frame_id_hex(&self) -> String {
        if frame::is_extended(&self.frame) {
            format!("{:08X}", self.id())
        } else {
            format!("{:03X}", self.id())
        }
    }
}

/// The bus's fault-confinement state, as a CAN controller reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BusState {
    /// Normal operation.
    #[default]
    ErrorActive,
    /// Error counters above 96 (warning level).
    ErrorWarning,
    /// Error counters above 127: the node may only send passive error flags.
    ErrorPassive,
    /// Transmit error counter above 255: the node is off the bus.
    BusOff,
}

impl fmt::Display for BusState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BusState::ErrorActive => "error-active",
            BusState::ErrorWarning => "error-warning",
            BusState::ErrorPassive => "error-passive",
            BusState::BusOff => "bus-off",
        })
    }
}

/// A CAN bus, whatever carries it.
///
/// Implementations are `Send` so that a bus can be handed to a worker thread; they are
/// not `Sync`: one participant is used from one thread at a time, like a socket.
pub trait CanBus: Send {
    /// Queues a frame for transmission. Never blocks for long: a full transmit queue is
    /// [`BusError::TxQueueFull`], as `ENOBUFS` is on SocketCAN.
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError>;

    /// Waits for the next frame that passes this participant's filters, until
    /// `deadline` (`None`: wait for ever). `Ok(None)` means the deadline passed.
    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError>;

    /// Replaces the receive filters. An empty list receives nothing; the default is
    /// one filter that accepts everything (SocketCAN's default).
    fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), BusError>;

    /// Which error frames to receive (`CAN_RAW_ERR_FILTER` mask; 0 = none, the default).
    fn set_error_mask(&mut self, mask: u32) -> Result<(), BusError>;

    /// Receive the frames this participant sends (off by default, as on SocketCAN).
    fn set_recv_own(&mut self, on: bool) -> Result<(), BusError>;

    /// The controller state of this participant.
    fn state(&self) -> BusState;

    /// The bus's current time (see [`Timestamp`]): the virtual clock under virtual time.
    fn now(&self) -> Timestamp;

    /// The string this bus was opened from, e.g. `virtual:bench`.
    fn name(&self) -> &str;

    /// Waits at most `timeout` for a frame.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Received>, BusError> {
        self.recv(Some(Instant::now() + timeout))
    }

    /// Returns a frame if one is already waiting.
    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        self.recv(Some(Instant::now()))
    }
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, frame: &CanAnyFrame) -> Result<(), BusError> {
        (**self).send(frame)
    }
    fn recv(&mut self, deadline: Option<Instant>) -> Result<Option<Received>, BusError> {
        (**self).recv(deadline)
    }
    fn set_filters(&mut self, filters: &[CanFilter]) -> Result<(), BusError> {
        (**self).set_filters(filters)
    }
    fn set_error_mask(&mut self, mask: u32) -> Result<(), BusError> {
        (**self).set_error_mask(mask)
    }
    fn set_recv_own(&mut self, on: bool) -> Result<(), BusError> {
        (**self).set_recv_own(on)
    }
    fn state(&self) -> BusState {
        (**self).state()
    }
    fn now(&self) -> Timestamp {
        (**self).now()
    }
    fn name(&self) -> &str {
        (**self).name()
    }
}
