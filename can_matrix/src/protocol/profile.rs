//! Bus profiles: which bench messages a run puts on the bus, and how often.
//!
//! The set is the DBC's to declare (message attribute `HilProfiles`, period
//! `GenMsgCycleTime`), not this code's, so that a bench variant changes its traffic
//! in one file; this module only reads the declaration back, in id order, for the
//! runner's schedule and the wire model's load figures.

use std::time::Duration;

use socketcan::Id;

use super::error::ProtocolError;
use super::kind::MessageKind;
use super::types::Cylinder;
use crate::dbc::{Dbc, MessageDef, id_word};

/// The two bus configurations of the bench.
///
/// Which frames a run puts on the bus is declared in the DBC (message attribute
/// `HilProfiles`) and read by [`Protocol::profile`](super::Protocol::profile):
///
/// * [`BusProfile::BucketOnly`] (the paper's bench, classical CAN): `Sync`,
///   `Valve_Cmd`, `Bucket_Motion`, `Bucket_Pressure`, `Bucket_Ref`, `Bucket_RefDyn`,
///   `Plant_Status` every 2 ms and `Ctrl_Heartbeat` every 20 ms. At 1 Mbit/s: 752.9 µs
///   of every 2 ms without stuff bits (37.6 %), 914.5 µs with worst-case stuffing
///   (45.7 %).
/// * [`BusProfile::ThreeCylinders`]: `Sync`, `Valve_Cmd`, the three `Motion` and three
///   `Pressure` frames, `Ref_All` (CAN FD, 48 bytes, bit-rate switching to 4 Mbit/s),
///   `Plant_Status` every 2 ms and `Ctrl_Heartbeat` every 20 ms: 55.5 % without stuff
///   bits, 67.4 % worst case. With the six classical reference frames instead of
///   `Ref_All` this set would need 82 % (99.7 % worst case) of a 1 Mbit/s bus — that is
///   what `Ref_All` is for.
///
/// (Classical frame: 47 + 8n bits, worst-case stuffing ⌊(34 + 8n − 1)/4⌋ more. FD frame:
/// 29 bits at the nominal rate, 38 + 8n at the data rate with a 21-bit CRC and its
/// fixed stuff bits, plus dynamic stuffing. The exact, content-dependent figure is the
/// wire model's, [`bench_can::wire_model`].)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusProfile {
    /// Bucket cylinder only, classical CAN (the paper's bench).
    BucketOnly,
    /// All three cylinders; the references travel in one CAN FD frame.
    ThreeCylinders,
}

impl BusProfile {
    /// Both profiles.
    pub const ALL: [BusProfile; 2] = [BusProfile::BucketOnly, BusProfile::ThreeCylinders];

    /// The token in the DBC's `HilProfiles` attribute.
    pub fn dbc_name(self) -> &'static str {
        match self {
            BusProfile::BucketOnly => "BucketOnly",
            BusProfile::ThreeCylinders => "ThreeCylinders",
        }
    }

    /// The cylinders whose sensors and references the profile carries.
    pub fn cylinders(self) -> &'static [Cylinder] {
        match self {
            BusProfile::BucketOnly => &[Cylinder::Bucket],
            BusProfile::ThreeCylinders => &Cylinder::ALL,
        }
    }
}

/// One message of a bus profile: what a wire model needs to compute its load.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileEntry {
    /// Which message.
    pub kind: MessageKind,
    /// DBC name.
    pub name: &'static str,
    /// CAN id.
    pub id: Id,
    /// Payload bytes.
    pub size: usize,
    /// CAN FD frame.
    pub is_fd: bool,
    /// CAN FD with bit-rate switching.
    pub brs: bool,
    /// Transmission period (`GenMsgCycleTime`).
    pub period: Duration,
}

/// The entries of `profile` among the bound `messages`, sorted by id: the messages
/// whose `HilProfiles` lists the profile's [`dbc_name`](BusProfile::dbc_name). A
/// listed message without a cycle time is a [`ProtocolError::Binding`].
pub(super) fn entries<'d>(
    dbc: &Dbc,
    messages: impl IntoIterator<Item = (MessageKind, &'d MessageDef)>,
    profile: BusProfile,
) -> Result<Vec<ProfileEntry>, ProtocolError> {
    let mut out = Vec::new();
    for (kind, def) in messages {
        let listed = dbc
            .message_attribute(def, "HilProfiles")
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        if !listed
            .split(|c: char| c == ',' || c.is_whitespace())
            .any(|t| t == profile.dbc_name())
        {
            continue;
        }
        let period = def.cycle_time().ok_or_else(|| ProtocolError::Binding {
            source_name: dbc.source_name().to_string(),
            message: def.name().to_string(),
            why: format!(
                "in bus profile {} but has no GenMsgCycleTime",
                profile.dbc_name()
            ),
        })?;
        out.push(ProfileEntry {
            kind,
            name: kind.dbc_name(),
            id: def.id(),
            size: def.size(),
            is_fd: def.is_fd(),
            brs: def.brs(),
            period,
        });
    }
    out.sort_by_key(|e| id_word(e.id));
    Ok(out)
}
