//! The bench messages by kind, and the DBC names the typed layer binds them to.
//!
//! These names are the contract between `fixtures/bench.dbc` and the typed layer: the
//! DBC decides ids, positions, scaling and ranges, this table only says which signal
//! is which field. A DBC that lacks a name is refused when it is loaded, not when a
//! frame is first decoded.

use std::fmt;

use super::types::Cylinder;

/// Which bench message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MessageKind {
    /// `Sync`.
    Sync,
    /// `EStop_Req`.
    EStopReq,
    /// `Valve_Cmd`.
    ValveCmd,
    /// `<Cyl>_Motion`.
    Motion(Cylinder),
    /// `<Cyl>_Pressure`.
    Pressure(Cylinder),
    /// `<Cyl>_Ref` (position, velocity; classical CAN).
    Ref(Cylinder),
    /// `<Cyl>_RefDyn` (acceleration, jerk; classical CAN).
    RefDyn(Cylinder),
    /// `Ref_All` (all three references; CAN FD).
    RefAll,
    /// `Plant_Status`.
    PlantStatus,
    /// `Ctrl_Heartbeat`.
    Heartbeat,
}

/// DBC message names, by [`MessageKind::index`].
const NAMES: [&str; MessageKind::COUNT] = [
    "Sync",
    "EStop_Req",
    "Valve_Cmd",
    "Bucket_Motion",
    "Arm_Motion",
    "Boom_Motion",
    "Bucket_Pressure",
    "Arm_Pressure",
    "Boom_Pressure",
    "Bucket_Ref",
    "Arm_Ref",
    "Boom_Ref",
    "Bucket_RefDyn",
    "Arm_RefDyn",
    "Boom_RefDyn",
    "Ref_All",
    "Plant_Status",
    "Ctrl_Heartbeat",
];

/// Data signals (every signal but CRC and alive counter) in the order the typed layer
/// reads and writes them, by [`MessageKind::index`].
const FIELDS: [&[&str]; MessageKind::COUNT] = [
    &["Sync_Tick", "Sync_Period"],
    &["EStop_Source", "EStop_Reason"],
    &[
        "Valve_Bucket_Cmd",
        "Valve_Arm_Cmd",
        "Valve_Boom_Cmd",
        "Valve_Bucket_En",
        "Valve_Arm_En",
        "Valve_Boom_En",
    ],
    &["Bucket_Pos", "Bucket_Vel", "Bucket_Force"],
    &["Arm_Pos", "Arm_Vel", "Arm_Force"],
    &["Boom_Pos", "Boom_Vel", "Boom_Force"],
    &["Bucket_PCap", "Bucket_PRod", "Bucket_Spool"],
    &["Arm_PCap", "Arm_PRod", "Arm_Spool"],
    &["Boom_PCap", "Boom_PRod", "Boom_Spool"],
    &["Bucket_RefPos", "Bucket_RefVel"],
    &["Arm_RefPos", "Arm_RefVel"],
    &["Boom_RefPos", "Boom_RefVel"],
    &["Bucket_RefAcc", "Bucket_RefJerk"],
    &["Arm_RefAcc", "Arm_RefJerk"],
    &["Boom_RefAcc", "Boom_RefJerk"],
    &[
        "RefAll_Bucket_Pos",
        "RefAll_Bucket_Vel",
        "RefAll_Bucket_Acc",
        "RefAll_Bucket_Jerk",
        "RefAll_Arm_Pos",
        "RefAll_Arm_Vel",
        "RefAll_Arm_Acc",
        "RefAll_Arm_Jerk",
        "RefAll_Boom_Pos",
        "RefAll_Boom_Vel",
        "RefAll_Boom_Acc",
        "RefAll_Boom_Jerk",
    ],
    &[
        "Plant_Mode",
        "Plant_Fault_Sensor",
        "Plant_Fault_Valve",
        "Plant_Fault_CtrlTimeout",
        "Plant_Fault_CtrlCrc",
        "Plant_Fault_CtrlAlive",
        "Plant_Fault_CmdRange",
        "Plant_Fault_Overrun",
        "Plant_Fault_EndStop",
        "Plant_SafeState",
        "Plant_EStop",
    ],
    &["Ctrl_State", "Ctrl_Counter"],
];

impl MessageKind {
    /// Number of bench messages.
    pub const COUNT: usize = 18;

    /// Every bench message, in id order of `fixtures/bench.dbc`'s layout.
    pub const ALL: [MessageKind; MessageKind::COUNT] = [
        MessageKind::Sync,
        MessageKind::EStopReq,
        MessageKind::ValveCmd,
        MessageKind::Motion(Cylinder::Bucket),
        MessageKind::Motion(Cylinder::Arm),
        MessageKind::Motion(Cylinder::Boom),
        MessageKind::Pressure(Cylinder::Bucket),
        MessageKind::Pressure(Cylinder::Arm),
        MessageKind::Pressure(Cylinder::Boom),
        MessageKind::Ref(Cylinder::Bucket),
        MessageKind::Ref(Cylinder::Arm),
        MessageKind::Ref(Cylinder::Boom),
        MessageKind::RefDyn(Cylinder::Bucket),
        MessageKind::RefDyn(Cylinder::Arm),
        MessageKind::RefDyn(Cylinder::Boom),
        MessageKind::RefAll,
        MessageKind::PlantStatus,
        MessageKind::Heartbeat,
    ];

    /// A dense index 0..[`COUNT`](Self::COUNT), for per-message arrays.
    pub fn index(self) -> usize {
        match self {
            MessageKind::Sync => 0,
            MessageKind::EStopReq => 1,
            MessageKind::ValveCmd => 2,
            MessageKind::Motion(c) => 3 + c.index(),
            MessageKind::Pressure(c) => 6 + c.index(),
            MessageKind::Ref(c) => 9 + c.index(),
            MessageKind::RefDyn(c) => 12 + c.index(),
            MessageKind::RefAll => 15,
            MessageKind::PlantStatus => 16,
            MessageKind::Heartbeat => 17,
        }
    }

    /// The DBC message name.
    pub fn dbc_name(self) -> &'static str {
        NAMES[self.index()]
    }

    /// The kind of a DBC message name.
    pub fn from_dbc_name(name: &str) -> Option<MessageKind> {
        MessageKind::ALL.into_iter().find(|k| k.dbc_name() == name)
    }

    /// Names of the data signals, in the order of the typed fields.
    pub fn field_names(self) -> &'static [&'static str] {
        FIELDS[self.index()]
    }

    /// Name of the CRC signal: `<Message>_CRC`.
    pub fn crc_signal(self) -> String {
        format!("{}_CRC", self.dbc_name())
    }

    /// Name of the alive-counter signal: `<Message>_Alive`.
    pub fn alive_signal(self) -> String {
        format!("{}_Alive", self.dbc_name())
    }

    /// The cylinder of a per-cylinder message.
    pub fn cylinder(self) -> Option<Cylinder> {
        match self {
            MessageKind::Motion(c)
            | MessageKind::Pressure(c)
            | MessageKind::Ref(c)
            | MessageKind::RefDyn(c) => Some(c),
            _ => None,
        }
    }
}

impl fmt::Display for MessageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.dbc_name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_has_a_distinct_index_and_name() {
        for (i, k) in MessageKind::ALL.into_iter().enumerate() {
            assert_eq!(k.index(), i);
            assert_eq!(MessageKind::from_dbc_name(k.dbc_name()), Some(k));
        }
    }
}
