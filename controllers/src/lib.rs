//! The controllers of Tao et al. (2025), "Sliding Mode Backstepping Control of Excavator
//! Bucket Trajectory ... PSO and Neural Network Disturbance Observer" (Actuators 14(1), 9),
//! as plain algorithms: no I/O, no clock, no threads.
//!
//! Why a separate, pure library: the same control law must run inside the `bench-controller`
//! process (behind CAN), inside `hil tune` (hundreds of lockstep runs) and inside unit tests
//! on an ideal model. Everything that depends on time takes `dt` as an argument; everything
//! that depends on the machine takes a [`model::PlantModel`] from the gains file. The caller
//! owns time, the bus and the files.
//!
//! | module | what | paper |
//! |---|---|---|
//! | [`pid`] | PID with anti-windup, filtered derivative, +-10 V saturation | section 7 (baseline) |
//! | [`model`] | the controller's plant model: `g3`, `f`, `x3` from measured pressures | section 3 |
//! | [`smbc`] | sliding-mode backstepping law, optional boundary layer | section 4 |
//! | [`rbf`] | radial-basis-function network | section 5 |
//! | [`nndo`] | RBF disturbance observer with projection, NNDO-SMBC controller | section 5 |
//! | [`pso`] | the paper's particle swarm optimiser and the ITAE fitness | section 6 |
//! | [`gains`] | gains files (TOML), algorithm selection by name | - |
//! | [`identify`] | least-squares fits of G1 (valve) and G2 (cylinder) from recorded data | section 5.1 |
//!
//! All three controllers implement [`Controller`]: one `update` per sensor sample, with the
//! measurement in SI units (m, m/s, Pa), the reference with its derivatives up to the jerk,
//! and a [`Command`] in volts at the amplifier input, saturated at +-10 V.
//!
//! Sign conventions (those of `plant_models::bench_cylinder`): position 0 = fully retracted,
//! positive velocity extends; a positive command opens P->A and extends the rod; `p_cap` is
//! the cap-side (piston, A1) pressure, `p_rod` the rod-side (annulus, A2) pressure, gauge.

#![warn(missing_docs)]

pub mod filter;
pub mod gains;
pub mod identify;
pub mod model;
pub mod nndo;
pub mod pid;
pub mod pso;
pub mod rbf;
pub mod smbc;

pub use gains::{Algorithm, Gains, GainsError};
pub use model::PlantModel;
pub use nndo::{NndoSmbc, Observer, ObserverParams};
pub use pid::{Pid, PidParams};
pub use pso::{Pso, PsoConfig, PsoError, PsoResult};
pub use rbf::RbfNetwork;
pub use smbc::{EstimateChannel, Smbc, SmbcParams, Start};

/// Full-scale amplifier input, V. Every controller saturates its command at `+-VOLTS_MAX`.
pub const VOLTS_MAX: f64 = 10.0;

/// One sensor sample of one cylinder, SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Rod position, m (0 = fully retracted).
    pub position: f64,
    /// Rod velocity, m/s (+ extending).
    pub velocity: f64,
    /// Cap-side (piston) chamber pressure, Pa (gauge).
    pub p_cap: f64,
    /// Rod-side (annulus) chamber pressure, Pa (gauge).
    pub p_rod: f64,
    /// Load force from the bench's load cell (`<Cyl>_Motion.force`), N, + opposing
    /// extension. What it includes depends on where the bench's cell sits (the plant's
    /// `load.cell`); only a law configured with `load_feedforward` reads it.
    pub load_force: f64,
}

impl Measurement {
    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        self.position.is_finite()
            && self.velocity.is_finite()
            && self.p_cap.is_finite()
            && self.p_rod.is_finite()
            && self.load_force.is_finite()
    }
}

/// The desired trajectory at the current sample: position and its first three derivatives.
///
/// The backstepping law needs `yd'''` (see [`smbc`]); PID only uses `pos`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Desired position `yd`, m.
    pub pos: f64,
    /// `yd'`, m/s.
    pub vel: f64,
    /// `yd''`, m/s^2.
    pub acc: f64,
    /// `yd'''`, m/s^3.
    pub jerk: f64,
}

impl Reference {
    /// A constant set-point (all derivatives zero).
    pub fn hold(pos: f64) -> Self {
        Self {
            pos,
            ..Self::default()
        }
    }

    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        self.pos.is_finite()
            && self.vel.is_finite()
            && self.acc.is_finite()
            && self.jerk.is_finite()
    }
}

/// Why a controller refused to compute and commanded 0 V (valve centred).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputFault {
    /// `dt` was not finite and positive.
    BadTimeStep,
    /// A measurement field was NaN or infinite.
    NonFiniteMeasurement,
    /// A reference field was NaN or infinite.
    NonFiniteReference,
}

/// Sliding-mode internals of one update (SMBC and NNDO-SMBC).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlidingDiagnostics {
    /// `e1 = y - yd`, m.
    pub e1: f64,
    /// `e2 = x2 - a1`, m/s.
    pub e2: f64,
    /// `e3 = x3 - a2`, m/s^2.
    pub e3: f64,
    /// Sliding variable `s = c e2 + e3`, m/s^2.
    pub s: f64,
    /// Input gain `g3` used for the division (after the floor), m/s^3 per V.
    pub g3: f64,
    /// True when `g3` was raised to the floor (see [`smbc`]).
    pub g3_floored: bool,
    /// Drift term `f`, m/s^3.
    pub f: f64,
    /// Hydraulic acceleration `x3 = (A1 p1 - A2 p2)/m`, m/s^2.
    pub x3: f64,
    /// Equivalent control `u_eq`, V.
    pub u_eq: f64,
    /// Switching control `u_vss`, V.
    pub u_vss: f64,
}

/// Observer internals of one update (NNDO-SMBC).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObserverDiagnostics {
    /// Disturbance estimate `D_hat`, m/s^3.
    pub d_hat: f64,
    /// Observer error `tau = y'' - mu`, m/s^2.
    pub tau: f64,
    /// Euclidean norm of the weights `|theta_hat|`.
    pub theta_norm: f64,
    /// True when the projection acted on this update.
    pub projected: bool,
    /// Compensation term `-D_hat/g3`, V.
    pub u_comp: f64,
}

/// What a controller reports besides the command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Diagnostics {
    /// Tracking error `measured - reference` position, m (the paper's `e1`; PID uses the
    /// opposite sign internally).
    pub tracking_error: f64,
    /// The command before saturation, V (0 on an input fault).
    pub unsaturated_volts: f64,
    /// Set when the update was refused; the command is then 0 V and no state changed.
    pub fault: Option<InputFault>,
    /// Sliding-mode internals, when the algorithm has them.
    pub sliding: Option<SlidingDiagnostics>,
    /// Observer internals, when the algorithm has them.
    pub observer: Option<ObserverDiagnostics>,
}

/// The output of one controller update.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Amplifier input, V, within `+-VOLTS_MAX`.
    pub volts: f64,
    /// True when the law asked for more than `+-VOLTS_MAX` and was clipped.
    pub saturated: bool,
    /// Internals for logging.
    pub diagnostics: Diagnostics,
}

impl Command {
    /// The 0 V (valve centred) command returned on an input fault.
    pub fn refused(fault: InputFault) -> Self {
        Self {
            volts: 0.0,
            saturated: false,
            diagnostics: Diagnostics {
                fault: Some(fault),
                ..Diagnostics::default()
            },
        }
    }
}

/// Checks the inputs common to every controller; `Some(fault)` means "command 0 V".
pub fn check_inputs(dt: f64, m: &Measurement, r: &Reference) -> Option<InputFault> {
    if !(dt.is_finite() && dt > 0.0) {
        Some(InputFault::BadTimeStep)
    } else if !m.is_finite() {
        Some(InputFault::NonFiniteMeasurement)
    } else if !r.is_finite() {
        Some(InputFault::NonFiniteReference)
    } else {
        None
    }
}

/// Clips `u` to `+-limit`; returns the clipped value and whether it was clipped.
pub fn saturate(u: f64, limit: f64) -> (f64, bool) {
    if u > limit {
        (limit, true)
    } else if u < -limit {
        (-limit, true)
    } else {
        (u, false)
    }
}

/// A position controller for one cylinder, called once per sensor sample.
///
/// Implementations never read a clock: `dt` is the time since the previous sample, s (the
/// bench's tick, 2 ms). A non-positive or non-finite `dt`, or a non-finite measurement or
/// reference, yields a 0 V command with [`Diagnostics::fault`] set and leaves the state
/// untouched (NNDO-SMBC keeps its weights but restarts its `tau` filter, see [`nndo`]).
pub trait Controller: Send {
    /// Registry name of the algorithm (`pid`, `smbc`, `nndo-smbc`).
    fn name(&self) -> &'static str;
    /// Computes the valve command for this sample.
    fn update(&mut self, dt: f64, measurement: &Measurement, reference: &Reference) -> Command;
    /// Forgets all internal state (integrators, filters, observer weights).
    fn reset(&mut self);
}
