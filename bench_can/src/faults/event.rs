//! Fault events: what was injected, when, to which frame.

use std::fmt;

use super::spec::{Direction, FaultKind};
use crate::bus::Timestamp;

/// One injected fault.
///
/// Events compare with `==`, so a test can check that two runs with the same seed
/// injected exactly the same faults.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct FaultEvent {
    /// Bus time when it happened (`bus.now()`, not relative to the origin).
    pub at: Timestamp,
    /// Index of the fault in the plan.
    pub fault: usize,
    /// Its kind.
    pub kind: FaultKind,
    /// The side concerned (`None` for node-wide events such as bus-off transitions).
    pub direction: Option<Direction>,
    /// Raw id of the frame concerned, when there is one.
    pub id: Option<u32>,
    /// What happened, for people (e.g. `bits 3, 17 flipped`).
    pub detail: String,
}

impl fmt::Display for FaultEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} fault {} {}", self.at, self.fault, self.kind)?;
        if let Some(d) = self.direction {
            write!(f, " {d}")?;
        }
        if let Some(id) = self.id {
            write!(f, " id 0x{id:03X}")?;
        }
        if !self.detail.is_empty() {
            write!(f, ": {}", self.detail)?;
        }
        Ok(())
    }
}
