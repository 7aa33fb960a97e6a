//! Bus faults as decorators: drops, delays, duplicates, reordering, corruption, frozen
//! payloads, a silenced sender, a babbling node, bus-off.
//!
//! A fault-injection campaign asks which CAN faults the controller survives. The faults
//! must hit the frames the controller really exchanges, at known times, the same way
//! every run — so they are not random noise in the transport but a [`FaultPlan`] applied
//! by a decorator, [`FaultyBus`], around any [`CanBus`](crate::CanBus) (a `Host`, a `Client`,
//! SocketCAN, or a `Box<dyn CanBus>`). The harness wraps *its own* side of the bus: the
//! sensor frames it sends to the controller and the command frames it receives back pass
//! through the faults, which is what a faulty wire, gateway or node looks like from the
//! controller's side. Nothing in the controller changes.
//!
//! ## Time, seeds, determinism
//!
//! Each fault has a window `[start_s, end_s)` on the **bus clock**, [`CanBus::now`](crate::CanBus::now):
//! the virtual clock under lockstep, so a window means the same simulated instant in
//! every run (counted from [`FaultyBus::set_origin`], 0 by default). Random choices come
//! from ChaCha8 seeded by [`FaultPlan::seed`], one stream per fault, drawn only for frames
//! a fault acts on. Under virtual time the same seed, plan and traffic give the same
//! frames and the same [`FaultEvent`]s, bit for bit.
//!
//! ## What each kind does, and on which side
//!
//! `direction` chooses the side for the kinds that take it: `send` (frames sent through
//! the decorator — the default), `recv` (frames received through it) or `both`.
//!
//! | kind        | side               | effect                                                                 |
//! |-------------|--------------------|------------------------------------------------------------------------|
//! | `drop`      | `direction`        | the frame vanishes, with `probability` and/or every `every`-th match     |
//! | `delay`     | `direction`        | held `delay_s` + uniform `0..=jitter_s`, released on the first `send`/`recv`/[`pump`](FaultyBus::pump) call at or after that bus time (a received frame then carries the release time as its timestamp) |
//! | `duplicate` | `direction`        | delivered `1 + copies` times                                           |
//! | `reorder`   | `direction`        | held until the next frame (any id) has passed that point, then follows it; released when the window closes if none came |
//! | `corrupt`   | `direction`        | `bits` distinct payload bits flipped *after* the sender computed the protocol CRC, so it is stale: the receiver's CRC check must catch it (the CAN CRC is fine — the damage happened before the controller, as in a faulty gateway) |
//! | `freeze`    | `direction`        | each matching id repeats the last frame seen before the window instead of the new one (alive counter and CRC included) |
//! | `silence`   | send               | every matching frame from this side vanishes: one sender goes quiet    |
//! | `flood`     | send (injection)   | a babbling node: `frame` is sent at `rate_hz` of bus time while the window is open, at `start_s`, `start_s + 1/rate`, ...; injections due are sent on each call, at most 10 000 per call |
//! | `bus_off`   | both               | `send` fails with [`BusError::BusOff`](crate::BusError::BusOff), received frames are consumed and lost, [`CanBus::state`](crate::CanBus::state) is `BusOff`; after the window the node is error-active again |
//!
//! A frame passes the faults in plan order; what one fault outputs is what the next
//! sees (a duplicated frame may then be dropped, a delayed one continues through the
//! later faults when it is released). Error frames are never matched by `ids`.
//!
//! Every action is recorded as a [`FaultEvent`] (time, fault index, kind, side, id,
//! detail); [`FaultyBus::take_events`] drains them.
//!
//! ## Specs
//!
//! Faults are written as [`FaultSpec`]s, deserialisable from scenario files:
//!
//! ```
//! use bench_can::faults::FaultPlan;
//! let plan: FaultPlan = toml::from_str(r#"
//!     seed = 7
//!     faults = [
//!       { kind = "drop", probability = 0.05, ids = "0x180/0x7F0", start_s = 1.0, end_s = 2.0 },
//!       { kind = "bus_off", start_s = 3.0, end_s = 3.5 },
//!     ]
//! "#).unwrap();
//! assert_eq!(plan.faults.len(), 2);
//! let bad = toml::from_str::<FaultPlan>(r#"faults = [{ kind = "drop", probability = 1.5 }]"#);
//! assert!(bad.unwrap_err().to_string().contains("probability = 1.5: must be between 0 and 1"));
//! ```
//!
//! An invalid spec is a [`FaultSpecError`] naming the field: a probability outside
//! 0..1, `end_s` not after `start_s`, a bad id or mask, a field the kind does not take.

mod bus;
mod event;
mod spec;

pub use bus::FaultyBus;
pub use event::FaultEvent;
pub use spec::{
    Action, Direction, Fault, FaultKind, FaultPlan, FaultSpec, FaultSpecError, IdMatch, IdsSpec,
    PlanError, Window,
};
