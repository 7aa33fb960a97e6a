//! The plain data several stages share — what a run observed (events, E-stop
//! requests, bad frames), a tick's row of one cylinder, a reference's steps — at the
//! bottom of the crate, depending on nothing of it.
//!
//! Why a module of its own: the recorder writes these, the metrics read them, the
//! report carries them and the runner makes them; kept in any one of those modules they
//! made the others import it back (record -> report -> runner -> metrics -> record).

use can_matrix::protocol::EStopMsg;
use serde::{Deserialize, Serialize};

/// Bad frames from the controller, by kind.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BadFrames {
    /// Ids the bench protocol does not have.
    pub unknown_id: u64,
    /// Wrong length, classical/FD mix-up, remote frames.
    pub wrong_dlc: u64,
    /// CRC mismatches.
    pub crc_errors: u64,
    /// Values outside their DBC range or enumeration.
    pub out_of_range: u64,
    /// Valid frames the controller has no business sending (e.g. `Sync`).
    pub unexpected: u64,
    /// Alive-counter gaps (lost, repeated, out of order) in `Valve_Cmd`/`Ctrl_Heartbeat`.
    pub alive_gaps: u64,
}

impl BadFrames {
    /// Frames that failed a check (alive gaps are not frames and are not counted).
    pub fn total(&self) -> u64 {
        self.unknown_id + self.wrong_dlc + self.crc_errors + self.out_of_range + self.unexpected
    }
}

/// Something that happened during the run: an injected fault, or what the runner saw.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// Virtual time, s.
    pub t_s: f64,
    /// Injected: a bus fault kind (`drop`, ..., `bus_off`) or a plant fault kind (`bias`,
    /// ..., `leakage_increase`); observed: `deadline_miss`, `safe_state`,
    /// `controller_exit`, `no_heartbeat`, `crc_error`, ...
    pub kind: String,
    /// Details.
    pub detail: String,
    /// `bus` or `plant` for an injected fault (absent for what the runner observed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layer: Option<Layer>,
    /// Index of the injected fault in the scenario's `[[faults]]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<usize>,
    /// Bus fault: the side, `send` (harness -> controller) or `recv`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<String>,
    /// Bus fault: the frame's id, `0x020`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Plant fault: its target (`bucket.position`, `bucket.valve`, `supply`, ...).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
    /// Plant fault: `on` or `off`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state: Option<Switch>,
    /// E-stop (kind `estop`): the request's decoded `source` and `reason`.
    #[serde(flatten)]
    pub estop: Option<EStopInfo>,
}

/// Which layer an injected fault acts in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layer {
    /// On the harness's side of the CAN bus (drop, delay, corrupt, bus-off, ...).
    Bus,
    /// Inside the plant (sensor bias, stuck valve, leakage, ...).
    Plant,
}

impl Layer {
    /// As in the report.
    pub fn as_str(self) -> &'static str {
        match self {
            Layer::Bus => "bus",
            Layer::Plant => "plant",
        }
    }
}

/// A scheduled plant fault's window opening or closing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Switch {
    /// The window opened: the fault acts from this tick's step.
    On,
    /// The window closed.
    Off,
}

/// An `EStop_Req`'s decoded source and reason, in the report's `faults[]` event (kind
/// `estop`): `source` `controller`, `operator`, `harness` or `unknown`; `reason`
/// `button`, `controller_fault`, `tracking_error`, `comm_loss`, `watchdog` or
/// `unspecified` (the DBC's value tables, in snake case).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EStopInfo {
    /// Who asked.
    pub source: String,
    /// Why.
    pub reason: String,
}

impl EStopInfo {
    /// The request's source and reason, as its DBC value tables name them.
    pub fn of(m: &EStopMsg) -> EStopInfo {
        EStopInfo {
            source: snake(m.source.name()),
            reason: snake(m.reason.name()),
        }
    }
}

/// `ControllerFault` -> `controller_fault`.
fn snake(name: &str) -> String {
    let mut out = String::with_capacity(name.len() + 4);
    for (i, c) in name.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}
/// One row of `signals.csv` for one cylinder.
#[derive(Debug, Clone, Copy, Default)]
pub struct CylinderRow {
    /// Reference position, m.
    pub reference: f64,
    /// True position, m.
    pub position: f64,
    /// Velocity, m/s.
    pub velocity: f64,
    /// Cap-side pressure, Pa.
    pub pressure_cap: f64,
    /// Rod-side pressure, Pa.
    pub pressure_rod: f64,
    /// Valve command applied in the step that follows, V.
    pub command: f64,
    /// Load disturbance, N.
    pub disturbance: f64,
    /// Valve spool position, normalised: spool travel over its full stroke, -1 ..= 1,
    /// + opens P->A (the plant's `<cyl>.spool_position`; 0 when the plant has none).
    pub spool: f64,
}

/// One step of a reference: from `from` to `to` at `at`, held until `until` (the next
/// step; `None`: the end of the run). Positions in m, times in s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSpan {
    /// Position before the step, m.
    pub from: f64,
    /// Target, m.
    pub to: f64,
    /// When the step happens, s.
    pub at: f64,
    /// When the next step happens, s (`None`: the end of the run).
    pub until: Option<f64>,
}
