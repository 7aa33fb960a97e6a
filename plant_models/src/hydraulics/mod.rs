//! Valve-controlled hydraulic cylinders, as a hydraulics engineer used to Amesim or
//! Simscape Fluids would model them, with no rigid-body library underneath.
//!
//! # Why the split into modules
//!
//! Each physical component is one module with its own parameter struct (a TOML section),
//! its equations and their sources in the rustdoc, and unit tests of its law in isolation:
//!
//! | module | component | state |
//! |---|---|---|
//! | [`amplifier`] | proportional amplifier, 30 mA/V, +-10 V saturation | none |
//! | [`valve`] | spool (2nd order, 3 Hz, 0.8, = the paper's G1) and the four metering edges | spool position, velocity |
//! | [`orifice`] | laminar-regularised orifice law and smooth switching functions | none |
//! | [`cylinder`] | asymmetric chambers, bulk modulus, hoses, cavitation floor, leakage, end stops | chamber volumes |
//! | [`friction`] | Coulomb + Stribeck + viscous, smooth | none |
//! | [`relief`] | port reliefs and make-up (anti-cavitation) check valves | none |
//! | [`circuit`] | one actuator (all of the above) and its supply; the interface to mechanics | - |
//! | `ports` | the ports every valve-controlled cylinder declares (crate internal) | - |
//!
//! Every constitutive law returns its value *and* its slope
//! ([`orifice::WithSlope`]): the stiff pressure dynamics are integrated with the implicit
//! [`ROS2`](crate::solver) method, which needs a Jacobian, and analytic slopes keep a
//! 2 ms plant step under a microsecond.
//!
//! # Sign conventions and units
//!
//! SI throughout (m, m/s, Pa gauge, m^3/s, N, A, V). Rod position `x` is 0 fully retracted
//! and `L` (the stroke) fully extended. Chamber 1 / port A / "cap" is the piston side
//! (area `A1`); chamber 2 / port B / "rod" is the annulus (area `A2`). A positive valve
//! command opens P->A and B->T and extends the rod. Forces on the rod are positive when
//! they extend it; an external *load* is positive when it pushes the rod in (the paper's
//! `F_L` and `G`).

pub mod amplifier;
pub mod circuit;
pub mod cylinder;
pub mod friction;
pub mod orifice;
pub(crate) mod ports;
pub mod relief;
pub mod valve;

pub use amplifier::{Amplifier, AmplifierParams};
pub use circuit::{
    Actuator, ActuatorFaults, ActuatorParams, HydraulicEval, RodForce, RodMotion, Supply,
    SupplyParams,
};
pub use cylinder::{Cylinder, CylinderParams, EndStopParams};
pub use friction::FrictionParams;
pub use relief::{AntiCavitationParams, ReliefParams};
pub use valve::{Metering, Spool, ValveParams};
