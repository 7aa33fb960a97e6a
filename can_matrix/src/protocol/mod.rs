//! The bench protocol, typed, on top of the parsed DBC.
//!
//! `fixtures/bench.dbc` is the single source of truth of what crosses the bench's bus:
//! ids, bit positions, scaling, ranges, cycle times, which frames are CAN FD. This
//! module compiles that file in ([`BENCH_DBC`], parsed once by [`Protocol::bench`]),
//! binds each bench message to a Rust type by the *names* of its signals, and encodes
//! and decodes every frame through [`crate::dbc`]. Change a scale or a bit position in
//! the DBC and this layer follows; rename a signal and loading the DBC fails with the
//! name — there is no second copy of the layout here.
//!
//! The typed API speaks SI (m, m/s, m/s², m/s³, Pa, N, V, s), and so does the DBC, so
//! no value is rescaled between the two. Every frame carries the E2E header of
//! [`e2e`]: a CRC-8 in byte 0 and a 4-bit alive counter; [`Protocol::decode`] checks
//! the id, frame format, length, CRC and the DBC ranges, in that order. The messages
//! are listed at [`BenchMessage`], the bus profiles at [`BusProfile`].
//!
//! Two jobs, kept apart because they change for different reasons: the *codec*
//! ([`Protocol`]: the DBC bound to the typed messages, their profiles) is stateless and
//! shared by a whole process; the *session state* ([`Encoder`]'s alive counters, the
//! [`AliveMonitor`] that turns received counters into loss, repetition and reordering
//! events, the [`ReferenceAssembler`]) belongs to one sender or receiver and sees the
//! codec only through [`EncodeMessage`] and [`DecodedFrame`].

mod codec;
pub mod e2e;
mod error;
mod kind;
mod message;
mod profile;
mod session;
mod types;

pub use codec::{BENCH_DBC, BENCH_DBC_NAME, Protocol};
pub use e2e::{ALIVE_MODULUS, AliveEvent, AliveStats, AliveTracker, CRC8, crc8, data_id};
pub use error::ProtocolError;
pub use kind::MessageKind;
pub use message::{BenchMessage, DecodedFrame, EncodeMessage, EncodedFrame};
pub use profile::{BusProfile, ProfileEntry};
pub use session::{AliveMonitor, Encoder, ReferenceAssembler};
pub use types::{
    CtrlState, Cylinder, EStopMsg, EStopReason, EStopSource, HeartbeatMsg, MotionMsg, PlantFaults,
    PlantMode, PlantStatusMsg, PressureMsg, RefDynMsg, RefPosVelMsg, ReferenceMsg, SyncMsg,
    ValveCmdMsg,
};
