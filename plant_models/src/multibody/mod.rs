//! Rigid-body mechanics from a URDF, on rapier3d's reduced-coordinate multibodies.
//!
//! # Why our own loader
//!
//! The plant needs more than the bodies: the cylinder pins are URDF links (fixed child
//! links, because urdf-rs 0.9 drops unknown tags), errors must name the file, the element
//! and the field (`excavator.urdf:93: joint[arm_joint].child: link ... does not exist`), and
//! fixed links must be merged into their movable parent so that the multibody has exactly
//! one degree of freedom per movable joint. [`model`] turns urdf-rs 0.9's `Robot` (the same
//! type rapier3d-urdf and rerun's importer use) into a validated [`MultibodyModel`];
//! [`world`] builds the rapier world that holds the body states; [`dynamics`] gives the
//! joint-space equations of motion `M(q) q'' + b(q, q') = tau` that the plants integrate
//! together with their hydraulics (rapier's own step is first order and keeps `M` and `b`
//! private; see the module).
//!
//! # Conventions
//!
//! * A body's frame is its URDF link frame; its mass properties are those of its link and
//!   every fixed descendant (URDF `<inertial>`, transformed into the body frame).
//! * A revolute joint's rapier frames are the URDF joint origin rotated so that local X is
//!   the URDF axis (`frame1` in the parent body, `frame2` in the child), so rapier's
//!   coordinate is the URDF joint angle: `child = parent * origin * Rot(axis, q)`.
//! * The root link is fixed to the world. Only revolute, continuous and fixed joints are
//!   supported (an excavator needs no more; prismatic joints would be a small addition).
//! * No colliders are given to rapier: contacts between links are not part of the
//!   dynamics. The URDF's collision geometry becomes parry3d shapes on the bodies
//!   ([`CollisionShape`]); the excavator queries them against each other and the ground for
//!   collision *events* (no contact forces), and its soil force is applied like the
//!   cylinders' forces.

pub mod dynamics;
pub mod model;
pub mod world;

pub use dynamics::{TreeDynamics, TreeState};
pub use model::{BodySpec, CollisionShape, Frame, JointSpec, MultibodyModel, UrdfSource};
pub use world::{MultibodyWorld, WorldOptions};
