//! The binding file as written: TOML, every table `deny_unknown_fields`, so a typo is an
//! error that names the field rather than a binding that silently does nothing.
//!
//! ```toml
//! dbc = "machine.dbc"                       # relative to this file
//!
//! [defaults]
//! e2e = { profile = "none" }                # per message unless it says otherwise
//! timeout_cycles = 3                        # a received message is stale after 3 cycles
//! on_timeout = "safe_state"                 # what its inputs do then
//!
//! [[tx]]                                    # a message the plant's side sends
//! message = "BoomSensor"                    # by DBC name, or by id: message = 0x18FF0120
//! e2e = { profile = "crc", crc = "BoomSensor_CRC", algorithm = "CRC-8/AUTOSAR", counter = "BoomSensor_Cnt" }
//! [tx.signals]
//! BoomPos = "boom.position"                 # units from the DBC ("mm") and the port (m)
//! BoomVel = { port = "boom.velocity", scale = 1000.0 }
//!
//! [[rx]]                                    # a message the controller sends
//! message = "ValveCmd"
//! timeout_ms = 30
//! [rx.signals]
//! BoomValve = { port = "boom.valve_command", scale = 0.1, offset = 0.0 }
//! ```
//!
//! Timing (`send`, `cycle_ms`, `start_delay_ms`, `min_gap_ms`) defaults to the DBC's own
//! attributes (`GenMsgSendType`, `GenMsgCycleTime`, `GenMsgStartDelayTime`,
//! `GenMsgDelayTime`). The full schema is in `docs/binding.md`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

use crate::e2e::ProfileSpec;

/// A binding file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BindingFile {
    /// The DBC, relative to the binding file.
    pub dbc: PathBuf,
    /// What every message has unless it says otherwise.
    #[serde(default)]
    pub defaults: Defaults,
    /// How a paced controller is paced; absent: the controller runs on its own timer.
    #[serde(default)]
    pub pacing: Option<PacingSpec>,
    /// Message sets chosen by which cylinders a run controls.
    #[serde(default)]
    pub profiles: Option<ProfilesSpec>,
    /// Messages the plant's side sends, in the order they go out within a tick.
    #[serde(default)]
    pub tx: Vec<TxSpec>,
    /// Messages the plant's side receives.
    #[serde(default)]
    pub rx: Vec<RxSpec>,
}

/// `[defaults]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Defaults {
    /// The end-to-end profile of a message that names none.
    #[serde(default)]
    pub e2e: ProfileSpec,
    /// A received message is stale this many cycle times after the last one.
    #[serde(default = "three")]
    pub timeout_cycles: f64,
    /// What a stale message's inputs do.
    #[serde(default)]
    pub on_timeout: OnTimeout,
}

fn three() -> f64 {
    3.0
}

impl Default for Defaults {
    fn default() -> Self {
        Defaults {
            e2e: ProfileSpec::None,
            timeout_cycles: three(),
            on_timeout: OnTimeout::default(),
        }
    }
}

/// `[pacing]`: the per-tick handshake of a controller that the bus paces.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PacingSpec {
    /// The `[[tx]]` message that starts each tick (sent first).
    pub tick: MessageRef,
    /// The `[[rx]]` message that is the controller's last of each tick.
    pub answer: MessageRef,
}

/// `[profiles]`: a run sends only the messages of its profile.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfilesSpec {
    /// A DBC message attribute (a string) listing the profiles a message belongs to,
    /// space-separated; a message without it belongs to every profile.
    #[serde(default)]
    pub attribute: Option<String>,
    /// The profiles, in order: a run takes the first whose references include every
    /// cylinder it controls.
    pub select: Vec<ProfileSelect>,
}

/// One profile.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileSelect {
    /// Its name, as the attribute lists it.
    pub name: String,
    /// The cylinders whose references it carries.
    pub references: Vec<String>,
}

/// A message, by DBC name or by id (`0x18FF0120`: a 29-bit id when over 11 bits or
/// when the DBC says so).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum MessageRef {
    /// By name.
    Name(String),
    /// By id.
    Id(u32),
}

impl std::fmt::Display for MessageRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MessageRef::Name(n) => f.write_str(n),
            MessageRef::Id(id) => write!(f, "{id:#X}"),
        }
    }
}

/// How a message is sent (the DBC's `GenMsgSendType`, as CANoe's interaction layer
/// reads it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SendType {
    /// Every cycle time.
    Cyclic,
    /// When a bound value changes (at most once per `min_gap`).
    OnChange,
    /// Every cycle time while one of its values is active (non-zero), e.g. a request.
    IfActive,
    /// Every cycle time, and at once when a value changes.
    CyclicAndOnChange,
}

/// `[[tx]]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TxSpec {
    /// The message.
    pub message: MessageRef,
    /// Its end-to-end profile (default: `[defaults] e2e`).
    #[serde(default)]
    pub e2e: Option<ProfileSpec>,
    /// How it is sent (default: the DBC's `GenMsgSendType`, else cyclic).
    #[serde(default)]
    pub send: Option<SendType>,
    /// Its cycle time, ms (default: the DBC's `GenMsgCycleTime`).
    #[serde(default)]
    pub cycle_ms: Option<f64>,
    /// Delay of its first transmission after the start, ms (default:
    /// `GenMsgStartDelayTime`, else 0).
    #[serde(default)]
    pub start_delay_ms: Option<f64>,
    /// Shortest gap between two transmissions on change, ms (default: `GenMsgDelayTime`,
    /// else 0).
    #[serde(default)]
    pub min_gap_ms: Option<f64>,
    /// Messages of one group share one counter value per tick (pairs of frames a
    /// receiver matches by counter).
    #[serde(default)]
    pub counter_group: Option<String>,
    /// Signal name -> where its value comes from.
    #[serde(default)]
    pub signals: BTreeMap<String, SignalPort>,
}

/// What a stale received message's inputs do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnTimeout {
    /// The plant goes to its safe state (valves centred) and the run ends as a
    /// controller fault.
    #[default]
    SafeState,
    /// The last value is kept.
    Hold,
    /// The inputs go to zero.
    Zero,
}

/// What the harness makes of a received message beyond its signals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RxRole {
    /// The controller's liveness.
    Heartbeat,
    /// An E-stop request: its arrival latches the plant's E-stop.
    Estop,
}

/// `[[rx]]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RxSpec {
    /// The message.
    pub message: MessageRef,
    /// Its end-to-end profile (default: `[defaults] e2e`).
    #[serde(default)]
    pub e2e: Option<ProfileSpec>,
    /// What it means beyond its signals.
    #[serde(default)]
    pub role: Option<RxRole>,
    /// Stale after this long without one, ms (default: `timeout_cycles` cycle times;
    /// none for a message without a cycle time).
    #[serde(default)]
    pub timeout_ms: Option<f64>,
    /// What its inputs do when it is stale (default: `[defaults] on_timeout`).
    #[serde(default)]
    pub on_timeout: Option<OnTimeout>,
    /// Signal name -> the port it drives.
    #[serde(default)]
    pub signals: BTreeMap<String, SignalPort>,
}

/// A signal's port: its name, or a table with the conversion.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum SignalPort {
    /// `Signal = "bucket.position"`.
    Port(String),
    /// `Signal = { port = "...", scale = 1000.0, ... }`.
    Full(PortSpec),
}

/// A signal's port with its conversion.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PortSpec {
    /// The port: a plant port (`bucket.position`) or one of the harness's
    /// (`reference.bucket.position`, `tick.count`, `status.mode`, `estop.source`, ...).
    pub port: String,
    /// `signal = port * scale + offset` (on top of the DBC's own factor and offset);
    /// default: from the units of the port and the signal.
    #[serde(default)]
    pub scale: Option<f64>,
    /// See `scale`; default 0.
    #[serde(default)]
    pub offset: Option<f64>,
    /// A port the plant may lack: then the signal is sent as 0 (default: required).
    #[serde(default)]
    pub optional: bool,
    /// Received: another signal of the message that must be non-zero for this one to
    /// count (an enable bit); while it is zero the port gets 0.
    #[serde(default)]
    pub enabled_by: Option<String>,
    /// For a port of named states (`status.mode`, `estop.source`): state name -> raw
    /// value (default: the signal's DBC value table, names compared in snake case).
    #[serde(default)]
    pub values: Option<BTreeMap<String, i64>>,
}

impl SignalPort {
    /// The full form of either way of writing it.
    pub fn spec(&self) -> PortSpec {
        match self {
            SignalPort::Port(port) => PortSpec {
                port: port.clone(),
                scale: None,
                offset: None,
                optional: false,
                enabled_by: None,
                values: None,
            },
            SignalPort::Full(p) => p.clone(),
        }
    }
}
