//! Plant faults: sensor faults for any plant, valve/supply/leakage faults inside plants.
//!
//! # Why two places
//!
//! A sensor fault changes what a sensor *reports*, not the physics, so it can be applied to
//! any plant's declared outputs without knowing the plant: [`SensorFaultLayer`] is a
//! decorator that the [registry](crate::registry) puts around every plant it builds, so a
//! third-party plant gets bias, drift, noise, stuck and dropout for free. Valve, supply and
//! leakage faults change the physics and live inside the plant
//! ([`ActuatorFaults`](crate::hydraulics::ActuatorFaults)); the layer forwards them. A
//! hydraulic plant switches them with one [`HydraulicFaults`]: per cylinder `<cyl>.valve`
//! and `<cyl>.cylinder`, and the shared `supply` (both built-in plants do).
//!
//! The runner switches faults on and off between steps, at any time, with
//! [`Plant::set_fault`](crate::Plant::set_fault) and
//! [`Plant::clear_fault`](crate::Plant::clear_fault); a fault set between steps shows in
//! the outputs after the next step. [`FaultKind`] deserialises from TOML/JSON (`kind =
//! "bias"`, ...) for fault schedules.
//!
//! # Semantics
//!
//! | kind | target | effect | parameters |
//! |---|---|---|---|
//! | `bias` | output port | reading + `bias` | port units |
//! | `drift` | output port | reading + `rate * (t - t_on)` | port units per s |
//! | `noise` | output port | reading + N(0, `std_dev`^2), seeded | port units |
//! | `stuck` | output port | reading frozen at `value`, or at the last reported value | port units |
//! | `dropout` | output port | reading lost: `NaN` (mode `nan`, default) or the last valid reading held (mode `hold_last`) | - |
//! | `valve_stuck` | `<cyl>.valve` | spool frozen at `position` (normalised) or where it is | - |
//! | `valve_offset` | `<cyl>.valve` | spool null shifted by `offset` (fraction of stroke) | - |
//! | `valve_gain` | `<cyl>.valve` | spool gain times `factor` (e.g. 0.5: weak solenoid) | - |
//! | `supply_pressure_drop` | `supply` | supply pressure lowered by `drop` (floored at return) | Pa |
//! | `leakage_increase` | `<cyl>.cylinder` | `internal` added to the cross-piston and `external` to the rod-seal leakage conductance | m^3/(s*Pa) |
//!
//! Sensor faults on one port combine in this order: stuck replaces the reading, then bias,
//! drift and noise are added, then dropout replaces the result. Dropout with `nan` is how
//! the harness learns "sensor value missing/invalid": the DBC encoder sends the signal's
//! invalid/error code for a NaN.
//!
//! # Determinism
//!
//! Noise uses one ChaCha8 stream per output port, seeded from the plant's seed and the
//! port's index, created at reset: the same seed and the same calls give bit-identical
//! noise, and switching noise on for one port does not change another port's sequence.
//! Gaussian samples are `rand_distr`'s `StandardNormal` (the ziggurat method) scaled by the
//! fault's `std_dev`, drawn from the port's stream.
//!
//! | file | job |
//! |---|---|
//! | `kind.rs` | the faults and their classes, as fault schedules write them; parameter checks |
//! | `sensor.rs` | [`SensorFaultLayer`]: what a sensor reports, for any plant |
//! | `physical.rs` | the targets inside a hydraulic plant: per cylinder, and the supply |
//! | `switching.rs` | a set/clear request checked against a plant's targets; [`HydraulicFaults`] |

mod kind;
mod physical;
mod sensor;
mod switching;

pub use kind::{DropoutMode, FaultClass, FaultKind};
pub use physical::{ActuatorFaultTargets, SupplyFault, supply_target};
pub use sensor::SensorFaultLayer;
pub use switching::{HydraulicFaults, check_target};

/// A target a plant accepts faults on, and which classes.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultTargetSpec {
    /// Target name: an output port (`bucket.position`), `bucket.valve`, `bucket.cylinder`,
    /// `supply`, ...
    pub name: String,
    /// The fault classes it accepts.
    pub classes: Vec<FaultClass>,
}

/// A fault the plant cannot apply.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// No such target.
    #[error("unknown fault target `{target}`; valid targets: {}", valid.join(", "))]
    UnknownTarget {
        /// The target asked for.
        target: String,
        /// The plant's targets.
        valid: Vec<String>,
    },
    /// The target exists but does not take this class of fault.
    #[error("fault `{class}` does not apply to `{target}`; it takes: {}", accepted.iter().map(|c| c.name()).collect::<Vec<_>>().join(", "))]
    WrongClass {
        /// The target.
        target: String,
        /// The class asked for.
        class: FaultClass,
        /// What the target takes.
        accepted: Vec<FaultClass>,
    },
    /// A fault parameter is out of range.
    #[error("fault `{class}`: {field}: {message}")]
    InvalidValue {
        /// The class.
        class: FaultClass,
        /// The parameter.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The plant implements no faults of this class.
    #[error("this plant does not support fault `{class}` on `{target}`")]
    Unsupported {
        /// The target.
        target: String,
        /// The class.
        class: FaultClass,
    },
}
