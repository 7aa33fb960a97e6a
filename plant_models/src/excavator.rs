//! `excavator`: a boom/arm/bucket excavator from a URDF, rigid bodies in rapier3d
//! (reduced coordinates), each cylinder the crate's hydraulic [`Actuator`].
//!
//! The machine is data: the URDF (`excavator_urdf/excavator.urdf` by default) gives the
//! links, masses, inertias, joints and the cylinder pins (fixed child links); the parameter
//! file (`fixtures/plants/excavator.toml`) names, per cylinder, its two pin links, its dead
//! length and its hydraulics. A different machine is a different URDF and parameter file.
//! `excavator_urdf/README.md` gives every number with its source.
//!
//! # Ports
//!
//! For each cylinder `<c>` (`boom`, `arm`, `bucket`, in the order of their joints in the
//! URDF) and each movable joint `<j>` (`boom_joint`, `arm_joint`, `bucket_joint`; the swing
//! is fixed by default):
//!
//! | direction | port | unit | meaning |
//! |---|---|---|---|
//! | input | `<c>.valve_command` | V | valve command, saturated at +-10 V; + extends the rod |
//! | input | `<c>.external_force` | N | extra force between the pins along the cylinder axis, + pushes the rod in |
//! | output | `<c>.position` | m | rod position, 0 = fully retracted (pin distance = `dead_length + stroke`) |
//! | output | `<c>.velocity` | m/s | rod velocity, + extending |
//! | output | `<c>.pressure_cap` | Pa | cap-side (piston, A) pressure, gauge, >= 0 |
//! | output | `<c>.pressure_rod` | Pa | rod-side (annulus, B) pressure, gauge, >= 0 |
//! | output | `<c>.load_force` | N | force the rod transmits to its pin (pressure - friction + end stop), + compressive |
//! | output | `<c>.spool_position` | 1 | spool / full stroke, + opens P->A |
//! | output | `<j>.angle` | rad | joint angle, URDF zero and axis: for boom, arm and bucket (axis -y) + is counter-clockwise in the side view: boom up, arm out, bucket open |
//! | output | `soil.depth` | m | depth of the cutting edge (`soil.edge_link`) below the ground, 0 above it |
//! | output | `soil.rake_angle` | rad | rake angle the soil force was computed at (clamped); 0 when not cutting |
//! | output | `soil.force` | N | magnitude of the soil force on the edge (0 with `soil.enabled = false`) |
//! | output | `soil.force_x`, `_y`, `_z` | N | the soil force on the edge, world frame |
//! | output | `collision.count` | 1 | collisions begun since reset |
//! | output | `collision.active` | 1 | collision pairs in contact now |
//!
//! The soil and collision outputs are there whatever the parameters, so that a scenario's
//! wiring does not depend on them. Power and dissipated energy of the soil are in
//! [`Excavator::soil_state`]; the events themselves in [`Excavator::collision_events`].
//!
//! # Soil
//!
//! With `soil.enabled = true`, the bucket's cutting edge below the ground (`[ground]`, a
//! parry3d half-space) meets Reece's fundamental earthmoving equation with McKyes'
//! factors, applied against the edge's velocity ([`crate::soil`] has the equations and why
//! that direction). It is computed at the start of every sub-step (see *Coupling* below)
//! from the state there and held over the sub-step as a generalized force (explicit, so
//! first order in `h` while cutting), capped at the impulse that stops the edge in one
//! sub-step (from the joint-space mass matrix augmented by the cylinders' damping and oil
//! springs) so that it cannot chatter about `v = 0`.
//!
//! # Collision events
//!
//! The URDF's `<collision>` boxes (cylinders, spheres, capsules) are parry3d shapes on the
//! bodies. At the end of every step the plant tests every shape on a moving body against
//! the ground (its support point against the normal: its deepest point) and every two shapes
//! on bodies no joint joins directly (bucket against the cab, the undercarriage and the
//! boom; arm against the cab and the undercarriage) with `parry3d::query::contact`. A shape
//! below the ground with its deepest point inside `ground.dig_zone` (world `x`) is digging,
//! not a collision. Each pair that starts or stops touching gives a [`CollisionEvent`] (link
//! names, time, depth, point); `collision.count` counts the starts. Events are information:
//! no contact force acts (the cylinders' end stops and joint limits keep the links apart
//! where the machine does; a runner can fail a run on `collision.count > 0`).
//!
//! # Faults
//!
//! The same physical faults as `bench_cylinder`, per cylinder: `<c>.valve` (valve_stuck,
//! valve_offset, valve_gain), `<c>.cylinder` (leakage_increase), and `supply`
//! (supply_pressure_drop, one pump for all valves); sensor faults on every output come from
//! the registry's [`crate::faults::SensorFaultLayer`].
//!
//! # Mechanics
//!
//! [`crate::multibody`] loads the URDF, merges the fixed links (pins, bucket tip, the
//! upper structure when the swing is fixed) into their bodies, and builds a rapier
//! multibody with one revolute DOF per movable joint, root fixed, no colliders, and the
//! joint-space dynamics [`TreeDynamics`] of the same tree (see *Coupling*).
//! The payload is a point mass at `payload.position` in the `payload.link` frame.
//!
//! # Cylinders
//!
//! Each cylinder pushes between its two pins: its length `l = |P_rod - P_base|` comes from
//! the bodies (`u` the unit axis), the rod position is `x = l - (dead_length + stroke)`, and
//! the rod force `F` acts as `+F u` at the rod pin and `-F u` at the base pin. Each
//! cylinder must span exactly one movable joint (its pins on a parent and a child body), so
//! `l` is a function of that joint's angle `q` alone, with `J = dl/dq = u . (a x (P - o))`
//! for the pin on the child side (`a`, `o` the joint's world axis and a point on it): the
//! rod rate is `l' = J q'` and the pin forces' generalized force is `J F` on that joint.
//!
//! **The bucket linkage is an equivalent lever**: the bucket cylinder is pinned directly
//! between the arm and an ear on the bucket (`bucket_cyl_rod_pin`). The real machine's
//! four-bar (guide link + bucket link) gives a larger bucket range (~170 deg) and a
//! mechanical advantage that varies along the stroke; the lever gives 110 deg with the
//! paper's 400 mm stroke and a lever arm of 0.14-0.24 m. We chose it because the paper's
//! rig is itself one cylinder on a lumped load, the kinematics stay exact (`l(q)` is the
//! true distance of two body points), and the code is the same for all three cylinders.
//! The four-bar fits the same structure later: `l(q)` and the pin forces from the linkage's
//! statics (two massless two-force links) instead of the direct line.
//!
//! # Joint limits from the strokes
//!
//! In the joint frame (X = axis) the two pins are at radii `r_p`, `r_c` from the axis, at
//! polar angles `a_p`, `a_c` (the child's turns with `q`), axial offset `dx`:
//!
//! ```text
//! l(q)^2 = dx^2 + r_p^2 + r_c^2 - 2 r_p r_c cos(q + a_c - a_p)
//! q(l)   = s acos((dx^2 + r_p^2 + r_c^2 - l^2) / (2 r_p r_c)) - (a_c - a_p)
//! ```
//!
//! with `s` the sign of the angle between the pins at the middle of the URDF limits (the
//! branch the machine works on). The joint range is `q(dead_length + stroke)` ..
//! `q(dead_length + 2 stroke)`; the URDF's limits must agree within 1 mrad, and a stroke the
//! pins cannot reach (`|cos| > 1`) is refused with the field named. The joint-limit stops
//! sit at the URDF's limits widened by `mechanics.limit_margin`, so the cylinders' end stops
//! act first; they matter when the hydraulics are off.
//!
//! # Coupling: one implicit, second-order step of the whole state
//!
//! The oil springs are stiff (~4e7 N/m per cylinder, end stops 5e8 N/m, chamber pressure
//! eigenvalues to 3e4 1/s), the bodies are not, and the two are tightly coupled: the rod
//! motion compresses the oil, the pressure moves the bodies. An Amesim or Simscape model
//! integrates such a system as one ODE with a stiff (implicit, variable-order) solver; this
//! plant does the same with a fixed step, so that runs are deterministic and cheap. The
//! state of the whole machine is
//!
//! ```text
//! y = (q, q', e)     q, q': angles and rates of the movable joints (rad, rad/s)
//!                    e: the cylinders' chamber excess volumes (m^3), two per cylinder
//! ```
//!
//! and its right-hand side, for each cylinder `c` on joint `j` (`l_c(q_j)` the pin distance,
//! `J_c = dl_c/dq_j`, `x_c = l_c - closed_length`, `v_c = J_c q'_j`):
//!
//! ```text
//! M(q) q'' = -b(q, q') + sum_c J_c (F_c(x_c, v_c, e_c) - F_ext,c) - d q' + tau_limits + tau_soil
//! e_c'     = Q_c(s_c, x_c, e_c) + (-A1, +A2) v_c                    (see hydraulics::circuit)
//! ```
//!
//! `M` and the bias `b` (gravity, centrifugal, Coriolis, gyroscopic) come from
//! [`TreeDynamics`] (recursive Newton-Euler on the URDF's tree; checked against rapier's
//! multibody in `tests/it/excavator.rs`), `F_c` and `Q_c` from the crate's [`Actuator`]
//! (pressures, orifices, leakage, reliefs, make-up valves, friction, end stops), `d` is
//! `mechanics.joint_damping`, `tau_limits` the joint-limit stops below. Each `step(dt)`
//! takes `n = ceil(dt / solver.max_substep)` sub-steps of `h = dt/n`; in each, the spool
//! advances exactly over `h` (it is linear, [`crate::hydraulics::Spool`]) and `y` advances
//! by one step of the ROS2 Rosenbrock-W method of [`crate::solver`] (2 stages, one LU of
//! the 12 x 12 iteration matrix `I - gamma h J`, no Newton iteration), the spool taken at
//! the sub-step's start in the first stage and at its end in the second, as in
//! `bench_cylinder`.
//!
//! **Order and stability.** ROS2 is second order for *any* Jacobian (a W-method), so `J`
//! may be approximate: it holds the exact hydraulic partials (`dQ/de`, `dQ/dx`, `dF/de`,
//! `dF/dx`, `dF/dv`, mapped to joint space by `J_c`), the damping and the joint stops, and
//! leaves out the derivatives of `M`, `b` and `J_c` with respect to `q` (slow, non-stiff
//! terms); `M^-1` is applied exactly. The stiff parts are in `J`, so the step is stable
//! (L-stable, `gamma = 1 - 1/sqrt(2)`) at any `h` the parameters allow, and it damps the
//! 30-70 Hz hydraulic modes by a fraction of a percent at 1 ms instead of backward Euler's
//! `w h / 2`. Oil volume is integrated in the same step as the motion that displaces it,
//! so there is no lag between force and motion. `tests/it/excavator.rs` measures it: over
//! a 5 s open-loop run with sines on all three valves, halving the default 1 ms sub-step
//! changes the rods by 5.3e-3 mm, halving again by 5.2e-4 mm (observed order 3.3, at least
//! the method's 2), where the staggered rapier coupling this replaced gave 1.3 mm (first
//! order). With the hydraulics off, a free 2 s swing of the links keeps the mechanical
//! energy within 0.013 % of the peak kinetic energy at 1 ms (0.003 % at 0.5 ms: second
//! order).
//!
//! **What stays first order.** The soil force is computed at the sub-step's start and held
//! (see *Soil*); the joint-limit and end-stop laws have kinks (a contact starts); the valve
//! command is held over each `dt` (zero-order hold, as the bus delivers it). Away from
//! contacts and soil, the trajectory converges at second order.
//!
//! **rapier's part.** rapier3d 0.36 keeps its mass matrix and Coriolis terms crate-private
//! and integrates by symplectic Euler, so it cannot take a part in a second-order step; it
//! stays the store of the body states: after every step the plant puts `(q, q')` into the
//! rapier multibody ([`MultibodyWorld::set_state`]), whose forward kinematics gives the body
//! poses, world mass properties and energies that the collision queries, the tests and
//! [`Excavator::world`] read.
//!
//! **Joint limits.** With `mechanics.joint_limits`, each joint meets a stiff, damped stop
//! (the cylinders' end-stop law on the angle, [`JOINT_STOP_STIFFNESS`],
//! [`JOINT_STOP_DAMPING`]) `mechanics.limit_margin` beyond its URDF limits, so the
//! cylinders' end stops act first; the stops matter when the hydraulics are off.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use parry3d_f64::bounding_volume::BoundingVolume;
use parry3d_f64::query::contact;
use parry3d_f64::shape::HalfSpace;
use rapier3d_f64::math::{Pose, Vector};
use rapier3d_f64::prelude::MassProperties;
use serde::{Deserialize, Deserializer, Serialize};

use crate::bench_cylinder::SolverParams;
use crate::config::{ConfigError, FieldError, ParamDoc, Validator};
use crate::faults::{
    ActuatorFaultTargets, FaultClass, FaultError, FaultKind, FaultTargetSpec, SupplyFault,
    check_target, supply_target,
};
use crate::hydraulics::circuit::substeps;
use crate::hydraulics::{
    Actuator, ActuatorParams, AmplifierParams, AntiCavitationParams, CylinderParams,
    FrictionParams, ReliefParams, RodForce, Supply, SupplyParams, ValveParams,
};
use crate::multibody::{
    Frame, MultibodyModel, MultibodyWorld, TreeDynamics, TreeState, WorldOptions,
};
use crate::plant::{Plant, PortSpec, StepError, Unit};
use crate::soil::{GroundParams, SoilModel, SoilParams, depth_below};
use crate::solver::{Ros2Workspace, Stage, lu_factor, lu_solve};

/// Registry name of this plant.
pub const NAME: &str = "excavator";

/// How far (rad) the URDF limits may differ from those the strokes give.
pub const LIMIT_TOLERANCE: f64 = 1e-3;

/// All parameters. See the [module docs](self) and `fixtures/plants/excavator.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExcavatorParams {
    /// URDF file, relative to the parameter file's directory; absent: the embedded
    /// `excavator_urdf/excavator.urdf`.
    pub urdf: Option<String>,
    /// Seed of the sensor-noise generators.
    pub seed: u64,
    /// Gravity in the world (= base) frame, m/s^2.
    pub gravity: [f64; 3],
    /// Supply (shared by all valves).
    pub supply: SupplyParams,
    /// Mechanics options.
    pub mechanics: MechanicsParams,
    /// Payload in the bucket.
    pub payload: PayloadParams,
    /// The cylinders by name. Each `[cylinders.NAME]` table is merged onto the built-in
    /// cylinder of that name (`boom`, `arm`, `bucket`), if any; `enabled = false` removes one.
    #[serde(deserialize_with = "merge_cylinders")]
    pub cylinders: BTreeMap<String, CylinderSpec>,
    /// Initial state.
    pub initial: InitialParams,
    /// Integration.
    pub solver: SolverParams,
    /// The ground surface and the digging zone.
    pub ground: GroundParams,
    /// Soil resistance on the bucket's cutting edge.
    pub soil: SoilParams,
    /// Collision events.
    pub collisions: CollisionParams,
}

/// `[collisions]`: which collision events the plant reports (no contact forces).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollisionParams {
    /// Query the collision geometry at the end of every step.
    pub enabled: bool,
}

impl Default for CollisionParams {
    fn default() -> Self {
        Self { enabled: true }
    }
}

/// `[mechanics]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MechanicsParams {
    /// The cylinders push (false: the bodies move under gravity and the external forces only).
    pub hydraulics: bool,
    /// Stiff joint stops at the URDF joint limits (widened by `limit_margin`).
    pub joint_limits: bool,
    /// Widening of the joint limits, rad.
    pub limit_margin: f64,
    /// Viscous damping at each movable joint, N*m*s/rad (pin friction; the seals' is in the cylinders).
    pub joint_damping: f64,
    /// Movable URDF joints held fixed (merged into their parent).
    pub fixed_joints: Vec<String>,
}

impl Default for MechanicsParams {
    fn default() -> Self {
        Self {
            hydraulics: true,
            joint_limits: true,
            limit_margin: 0.02,
            joint_damping: 0.0,
            fixed_joints: vec!["swing_joint".to_owned()],
        }
    }
}

/// `[payload]`: a point mass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PayloadParams {
    /// Mass, kg.
    pub mass: f64,
    /// The link it is in.
    pub link: String,
    /// Position in that link's frame, m.
    pub position: [f64; 3],
}

impl Default for PayloadParams {
    fn default() -> Self {
        Self {
            mass: 0.0,
            link: "bucket".to_owned(),
            position: [0.3, 0.0, -0.1],
        }
    }
}

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialParams {
    /// Mean chamber pressure at reset, Pa; absent: `(Ps + Pr)/2`.
    pub pressure_level: Option<f64>,
}

/// One cylinder (`[cylinders.NAME]`): attachment and hydraulics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderSpec {
    /// Set to false to remove a built-in cylinder.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// URDF link of the base (cap-end) pin.
    pub base_pin: String,
    /// URDF link of the rod-eye pin.
    pub rod_pin: String,
    /// Pin-to-pin length minus the stroke at full retraction, m (so the closed length is
    /// `dead_length + stroke`).
    pub dead_length: f64,
    /// Rod position at reset, m (0 = retracted).
    pub initial_position: f64,
    /// Amplifier.
    #[serde(default)]
    pub amplifier: AmplifierParams,
    /// Valve.
    #[serde(default)]
    pub valve: ValveParams,
    /// Cylinder (bore, rod, stroke, volumes, stops).
    #[serde(default)]
    pub cylinder: CylinderParams,
    /// Seal friction.
    #[serde(default)]
    pub friction: FrictionParams,
    /// Port reliefs.
    #[serde(default)]
    pub relief: ReliefParams,
    /// Make-up valves.
    #[serde(default)]
    pub anti_cavitation: AntiCavitationParams,
}

fn yes() -> bool {
    true
}

impl CylinderSpec {
    /// The actuator's parameters.
    pub fn actuator(&self) -> ActuatorParams {
        ActuatorParams {
            amplifier: self.amplifier.clone(),
            valve: self.valve.clone(),
            cylinder: self.cylinder.clone(),
            friction: self.friction.clone(),
            relief: self.relief.clone(),
            anti_cavitation: self.anti_cavitation.clone(),
        }
    }
}

/// The built-in cylinders (`fixtures/plants/excavator.toml` writes them out; the sources are
/// in `excavator_urdf/README.md`).
pub fn default_cylinders() -> BTreeMap<String, CylinderSpec> {
    let spec =
        |base: &str, rod: &str, dead: f64, x0: f64, cyl: CylinderParams, fr: FrictionParams| {
            CylinderSpec {
                enabled: true,
                base_pin: base.to_owned(),
                rod_pin: rod.to_owned(),
                dead_length: dead,
                initial_position: x0,
                amplifier: AmplifierParams::default(),
                valve: ValveParams::default(),
                cylinder: cyl,
                friction: fr,
                relief: ReliefParams::default(),
                anti_cavitation: AntiCavitationParams::default(),
            }
        };
    let seals = |coulomb: f64, stat: f64| FrictionParams {
        coulomb,
        static_: stat,
        viscous: 3000.0,
        ..FrictionParams::default()
    };
    let mut m = BTreeMap::new();
    m.insert(
        "boom".to_owned(),
        spec(
            "boom_cyl_base_pin",
            "boom_cyl_rod_pin",
            0.32,
            0.26,
            CylinderParams {
                piston_diameter: 0.080,
                rod_diameter: 0.045,
                stroke: 0.52,
                ..CylinderParams::default()
            },
            seals(650.0, 970.0),
        ),
    );
    m.insert(
        "arm".to_owned(),
        spec(
            "arm_cyl_base_pin",
            "arm_cyl_rod_pin",
            0.31,
            0.29,
            CylinderParams {
                piston_diameter: 0.070,
                rod_diameter: 0.040,
                stroke: 0.58,
                ..CylinderParams::default()
            },
            seals(500.0, 740.0),
        ),
    );
    m.insert(
        "bucket".to_owned(),
        spec(
            "bucket_cyl_base_pin",
            "bucket_cyl_rod_pin",
            0.27,
            0.20,
            CylinderParams::default(),
            seals(400.0, 600.0),
        ),
    );
    m
}

fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn merge_cylinders<'de, D: Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, CylinderSpec>, D::Error> {
    use serde::de::Error;
    let given: BTreeMap<String, toml::Table> = BTreeMap::deserialize(d)?;
    let mut out = default_cylinders();
    for (name, table) in given {
        let mut base = match out.get(&name) {
            Some(spec) => toml::Table::try_from(spec).map_err(D::Error::custom)?,
            None => toml::Table::new(),
        };
        merge_tables(&mut base, table);
        let spec = CylinderSpec::deserialize(toml::Value::Table(base))
            .map_err(|e| D::Error::custom(format!("cylinders.{name}: {}", e.message())))?;
        out.insert(name, spec);
    }
    Ok(out)
}

impl Default for ExcavatorParams {
    fn default() -> Self {
        Self {
            urdf: None,
            seed: 0,
            gravity: [0.0, 0.0, -9.81],
            supply: SupplyParams::default(),
            mechanics: MechanicsParams::default(),
            payload: PayloadParams::default(),
            cylinders: default_cylinders(),
            initial: InitialParams::default(),
            solver: SolverParams::default(),
            ground: GroundParams::default(),
            soil: SoilParams::default(),
            collisions: CollisionParams::default(),
        }
    }
}

impl ExcavatorParams {
    /// Checks the fields that need no URDF.
    pub fn validate(&self) -> Result<(), FieldError> {
        let mut v = Validator::new();
        for (i, g) in self.gravity.iter().enumerate() {
            v.finite(&format!("gravity[{i}]"), *g);
        }
        v.section("supply", |v| self.supply.validate(v));
        v.section("mechanics", |v| {
            v.in_range("limit_margin", self.mechanics.limit_margin, 0.0, 0.5);
            v.non_negative("joint_damping", self.mechanics.joint_damping);
        });
        v.section("payload", |v| {
            v.non_negative("mass", self.payload.mass);
            for (i, p) in self.payload.position.iter().enumerate() {
                v.finite(&format!("position[{i}]"), *p);
            }
        });
        v.section("cylinders", |v| {
            for (name, c) in self.cylinders.iter().filter(|(_, c)| c.enabled) {
                v.section(name, |v| {
                    v.positive("dead_length", c.dead_length);
                    c.actuator().validate(v);
                    let st = c.cylinder.stroke;
                    if st.is_finite() && st > 0.0 {
                        v.in_range("initial_position", c.initial_position, 0.0, st);
                    } else {
                        v.finite("initial_position", c.initial_position);
                    }
                });
            }
        });
        v.section("initial", |v| {
            if let Some(p) = self.initial.pressure_level {
                v.non_negative("pressure_level", p);
            }
        });
        v.section("solver", |v| {
            v.in_range("max_substep", self.solver.max_substep, 1e-5, 1e-2);
        });
        v.section("ground", |v| self.ground.validate(v));
        v.section("soil", |v| self.soil.validate(v));
        v.finish()
    }
}

/// A cylinder's kinematics: which joint it drives and how its length maps to the angle.
#[derive(Debug, Clone)]
pub struct CylinderGeometry {
    /// Cylinder name.
    pub name: String,
    /// Movable joint index in the model.
    pub joint: usize,
    /// Base pin frame.
    pub base: Frame,
    /// Rod pin frame.
    pub rod: Frame,
    /// Pin distance at full retraction, m.
    pub closed_length: f64,
    /// Stroke, m.
    pub stroke: f64,
    /// Joint angle at full retraction and at full extension, rad.
    pub angle_at: [f64; 2],
    /// Smallest and largest pin distance the geometry allows about the joint, m.
    pub geometric_range: [f64; 2],
    rp: f64,
    rc: f64,
    dx: f64,
    phase: f64,
    sign: f64,
    qref: f64,
}

impl CylinderGeometry {
    /// Pin distance at joint angle `q`, m.
    pub fn length_at(&self, q: f64) -> f64 {
        (self.dx * self.dx + self.rp * self.rp + self.rc * self.rc
            - 2.0 * self.rp * self.rc * (q + self.phase).cos())
        .max(0.0)
        .sqrt()
    }

    /// Joint angle at pin distance `l` on the working branch, if the pins can be that far apart.
    pub fn angle_at_length(&self, l: f64) -> Option<f64> {
        let c = (self.dx * self.dx + self.rp * self.rp + self.rc * self.rc - l * l)
            / (2.0 * self.rp * self.rc);
        if !(-1.0..=1.0).contains(&c) {
            return None;
        }
        let q = self.sign * c.acos() - self.phase;
        let tau = std::f64::consts::TAU;
        Some(q - ((q - self.qref + std::f64::consts::PI).div_euclid(tau)) * tau)
    }

    /// Joint range `[lower, upper]` the stroke gives, rad.
    pub fn joint_range(&self) -> [f64; 2] {
        let [a, b] = self.angle_at;
        [a.min(b), a.max(b)]
    }
}

fn geometry(
    name: &str,
    spec: &CylinderSpec,
    model: &MultibodyModel,
    doc_err: &dyn Fn(&str, String) -> ConfigError,
) -> Result<CylinderGeometry, ConfigError> {
    let pin = |field: &str, link: &str| {
        model.frames.get(link).copied().ok_or_else(|| {
            let pins: Vec<&str> = model
                .frames
                .keys()
                .map(String::as_str)
                .filter(|l| l.ends_with("_pin"))
                .collect();
            doc_err(
                field,
                format!(
                    "link `{link}` does not exist in {}; pin links there: {}",
                    model.source.file,
                    pins.join(", ")
                ),
            )
        })
    };
    let base = pin("base_pin", &spec.base_pin)?;
    let rod = pin("rod_pin", &spec.rod_pin)?;
    let Some(j) = model.joint_between(base.body, rod.body) else {
        return Err(doc_err(
            "rod_pin",
            format!(
                "the pins `{}` (on body `{}`) and `{}` (on body `{}`) must be on two bodies joined by one movable joint",
                spec.base_pin,
                model.bodies[base.body].name,
                spec.rod_pin,
                model.bodies[rod.body].name
            ),
        ));
    };
    let joint = &model.joints[j];
    let (parent_pin, child_pin) = if base.body == joint.parent {
        (base, rod)
    } else {
        (rod, base)
    };
    let p = joint
        .frame1
        .inverse()
        .transform_point(parent_pin.pose.translation);
    let c = joint
        .frame2
        .inverse()
        .transform_point(child_pin.pose.translation);
    let (rp, rc) = (p.y.hypot(p.z), c.y.hypot(c.z));
    if rp < 1e-6 || rc < 1e-6 {
        return Err(doc_err(
            "base_pin",
            format!(
                "a pin lies on the axis of joint `{}`: no lever arm",
                joint.name
            ),
        ));
    }
    let phase = c.z.atan2(c.y) - p.z.atan2(p.y);
    let dx = p.x - c.x;
    let qref = joint.limits.map_or(0.0, |[lo, hi]| 0.5 * (lo + hi));
    let rel = (qref + phase).sin();
    let mut g = CylinderGeometry {
        name: name.to_owned(),
        joint: j,
        base,
        rod,
        closed_length: spec.dead_length + spec.cylinder.stroke,
        stroke: spec.cylinder.stroke,
        angle_at: [0.0; 2],
        geometric_range: [
            (dx * dx + (rp - rc) * (rp - rc)).sqrt(),
            (dx * dx + (rp + rc) * (rp + rc)).sqrt(),
        ],
        rp,
        rc,
        dx,
        phase,
        sign: if rel >= 0.0 { 1.0 } else { -1.0 },
        qref,
    };
    let [gmin, gmax] = g.geometric_range;
    let closed = g.closed_length;
    let open = closed + g.stroke;
    let Some(q0) = g.angle_at_length(closed) else {
        return Err(doc_err(
            "dead_length",
            format!(
                "closed length dead_length + stroke = {closed:.4} m is outside the pin distances \
                 joint `{}` allows ({gmin:.4} .. {gmax:.4} m)",
                joint.name
            ),
        ));
    };
    let Some(q1) = g.angle_at_length(open) else {
        return Err(doc_err(
            "cylinder.stroke",
            format!(
                "stroke {} m is longer than the geometry allows: closed {closed:.4} m + stroke = \
                 {open:.4} m, but pins `{}` and `{}` are at most {gmax:.4} m apart about joint `{}`",
                g.stroke, spec.base_pin, spec.rod_pin, joint.name
            ),
        ));
    };
    g.angle_at = [q0, q1];
    Ok(g)
}

/// One cylinder at run time.
#[derive(Debug, Clone)]
struct Cyl {
    geo: CylinderGeometry,
    act: Actuator,
    targets: ActuatorFaultTargets,
    force: RodForce,
    x: f64,
    v: f64,
}

/// `dF/dx` of the rod force when the rod moves with the valve's flows held: the chambers'
/// excess volumes change by `-A1 dx` and `+A2 dx`, so the oil springs `A_i^2 dp_i/de_i` add
/// to [`RodForce::df_dx`] (which holds the volumes fixed).
fn oil_stiffness(act: &Actuator, f: &RodForce) -> f64 {
    let cyl = act.cylinder();
    f.df_dx - f.df_de[0] * cyl.cap_area() + f.df_de[1] * cyl.rod_area()
}

/// Pin distance `l` (m), axis `u`, pins and `J = dl/dq` of a cylinder's joint at `st`.
#[derive(Debug, Clone, Copy)]
struct Kin {
    l: f64,
    jac: f64,
}

fn cylinder_kin(geo: &CylinderGeometry, st: &TreeState, rod_distal: bool) -> Kin {
    let pb = st.pose[geo.base.body].transform_point(geo.base.pose.translation);
    let pr = st.pose[geo.rod.body].transform_point(geo.rod.pose.translation);
    let d = pr - pb;
    let l = d.length();
    let u = d / l;
    let (a, o) = (st.axis[geo.joint], st.origin[geo.joint]);
    let jac = if rod_distal {
        u.dot(a.cross(pr - o))
    } else {
        -u.dot(a.cross(pb - o))
    };
    Kin { l, jac }
}

/// A joint-space stop beyond `[lo, hi]` (the widened URDF limits): the end-stop law of the
/// cylinders ([`crate::hydraulics::Cylinder::stop_force`]) on the angle, with
/// [`JOINT_STOP_STIFFNESS`] and [`JOINT_STOP_DAMPING`]. Returns the torque and its slopes
/// `d/dq`, `d/dq'`.
fn joint_stop(q: f64, qd: f64, [lo, hi]: [f64; 2]) -> (f64, f64, f64) {
    let contact = |d: f64, dd: f64| {
        let ramp = (d / JOINT_STOP_RAMP).min(1.0);
        let dramp = if d < JOINT_STOP_RAMP {
            1.0 / JOINT_STOP_RAMP
        } else {
            0.0
        };
        let f = JOINT_STOP_STIFFNESS * d + JOINT_STOP_DAMPING * ramp * dd;
        if f <= 0.0 {
            (0.0, 0.0, 0.0)
        } else {
            (
                f,
                JOINT_STOP_STIFFNESS + JOINT_STOP_DAMPING * dramp * dd,
                JOINT_STOP_DAMPING * ramp,
            )
        }
    };
    if q < lo {
        let (f, kd, cd) = contact(lo - q, -qd);
        (f, -kd, -cd)
    } else if q > hi {
        let (f, kd, cd) = contact(q - hi, qd);
        (-f, -kd, -cd)
    } else {
        (0.0, 0.0, 0.0)
    }
}

/// Stiffness of the joint-limit stops, N*m/rad (a backstop: with the hydraulics on, the
/// cylinders' end stops act `mechanics.limit_margin` earlier).
pub const JOINT_STOP_STIFFNESS: f64 = 1e7;
/// Damping of the joint-limit stops, N*m*s/rad (ramped in over [`JOINT_STOP_RAMP`]).
pub const JOINT_STOP_DAMPING: f64 = 1e5;
/// Penetration over which the joint-stop damping ramps in, rad.
pub const JOINT_STOP_RAMP: f64 = 1e-3;

/// Reused buffers of the right-hand side (no allocation per call).
#[derive(Debug, Clone, Default)]
struct Scratch {
    st: TreeState,
    m: Vec<f64>,
    perm: Vec<usize>,
    tau: Vec<f64>,
    col: Vec<f64>,
}

/// What the right-hand side of one sub-step needs besides the state.
struct Rhs<'a> {
    dynamics: &'a TreeDynamics,
    cyls: &'a [Cyl],
    rod_distal: &'a [bool],
    supply: Supply,
    hydraulics: bool,
    /// Normalised spool of each cylinder at the sub-step's start and end.
    spool: &'a [[f64; 2]],
    f_ext: &'a [f64],
    /// Generalized forces held over the sub-step (the soil's), N*m.
    tau_held: &'a [f64],
    damping: f64,
    /// The widened joint limits, when enforced.
    limits: &'a [Option<[f64; 2]>],
}

impl Rhs<'_> {
    /// `f(y)` of the coupled state `y = (q, q', e)` and, with `jac`, its approximate Jacobian
    /// (see the module docs, "Coupling").
    fn eval(
        &self,
        stage: Stage,
        y: &[f64],
        mut jac: Option<&mut [f64]>,
        f: &mut [f64],
        sc: &mut Scratch,
    ) {
        let d = self.dynamics;
        let n = d.dofs();
        let ny = y.len();
        let (q, rest) = y.split_at(n);
        let (qd, e) = rest.split_at(n);
        d.kinematics(q, qd, &mut sc.st);
        sc.m.resize(n * n, 0.0);
        sc.perm.resize(n, 0);
        sc.tau.resize(n, 0.0);
        d.mass_matrix(&sc.st, &mut sc.m);
        d.bias(&sc.st, &mut sc.tau);
        for k in 0..n {
            sc.tau[k] = self.tau_held[k] - sc.tau[k] - self.damping * qd[k];
            if let Some(jac) = jac.as_deref_mut() {
                jac[k * ny + n + k] = 1.0;
                jac[(n + k) * ny + n + k] -= self.damping;
            }
            if let Some(lim) = self.limits[k] {
                let (t, kq, kv) = joint_stop(q[k], qd[k], lim);
                sc.tau[k] += t;
                if let Some(jac) = jac.as_deref_mut() {
                    jac[(n + k) * ny + k] += kq;
                    jac[(n + k) * ny + n + k] += kv;
                }
            }
        }
        for (c, cyl) in self.cyls.iter().enumerate() {
            let j = cyl.geo.joint;
            let k = cylinder_kin(&cyl.geo, &sc.st, self.rod_distal[c]);
            let x = k.l - cyl.geo.closed_length;
            let v = k.jac * qd[j];
            let ie = 2 * n + 2 * c;
            if !self.hydraulics {
                sc.tau[j] -= k.jac * self.f_ext[c];
                f[ie] = 0.0;
                f[ie + 1] = 0.0;
                continue;
            }
            let s = match stage {
                Stage::Start => self.spool[c][0],
                Stage::End => self.spool[c][1],
            };
            let ev = cyl
                .act
                .hydraulics(x, v, [e[2 * c], e[2 * c + 1]], s, &self.supply);
            let rf = cyl.act.rod_force(x, v, &ev.chambers);
            sc.tau[j] += k.jac * (rf.total - self.f_ext[c]);
            f[ie] = ev.de[0];
            f[ie + 1] = ev.de[1];
            if let Some(jac) = jac.as_deref_mut() {
                let j2 = k.jac * k.jac;
                let row = (n + j) * ny;
                jac[row + j] += j2 * rf.df_dx;
                jac[row + n + j] += j2 * rf.df_dv;
                for i in 0..2 {
                    jac[row + ie + i] += k.jac * rf.df_de[i];
                    let r = (ie + i) * ny;
                    jac[r + j] = ev.dde_dx[i] * k.jac;
                    jac[r + n + j] = ev.dde_dv[i] * k.jac;
                    jac[r + ie] = ev.dde_de[i][0];
                    jac[r + ie + 1] = ev.dde_de[i][1];
                }
            }
        }
        if lu_factor(&mut sc.m, n, &mut sc.perm).is_err() {
            // a massless chain is refused at build; never silently wrong
            f.fill(f64::NAN);
            return;
        }
        lu_solve(&sc.m, n, &sc.perm, &mut sc.tau);
        f[..n].copy_from_slice(qd);
        f[n..2 * n].copy_from_slice(&sc.tau);
        if let Some(jac) = jac {
            // d(q'')/dy = M^-1 d(tau)/dy, column by column
            sc.col.resize(n, 0.0);
            for col in 0..ny {
                let mut any = false;
                for k in 0..n {
                    sc.col[k] = jac[(n + k) * ny + col];
                    any |= sc.col[k] != 0.0;
                }
                if any {
                    lu_solve(&sc.m, n, &sc.perm, &mut sc.col);
                    for k in 0..n {
                        jac[(n + k) * ny + col] = sc.col[k];
                    }
                }
            }
        }
    }
}

/// The soil force at the cutting edge in the last sub-step (the `soil.*` outputs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SoilState {
    /// Depth of the edge below the ground, m.
    pub depth: f64,
    /// Rake angle the force was computed at (clamped), rad; 0 when not cutting.
    pub rake: f64,
    /// Force on the bucket at the edge, world frame, N.
    pub force: Vector,
    /// Power of the force over the sub-step, `force . v1` with the edge velocity at its
    /// end, W (<= 0: the soil takes energy out).
    pub power: f64,
    /// Energy the soil has taken out since reset, J (>= 0).
    pub energy: f64,
}

/// A change in contact between two collision shapes, or a shape and the ground.
#[derive(Debug, Clone, PartialEq)]
pub struct CollisionEvent {
    /// Plant time at the end of the step that saw the change, s.
    pub time: f64,
    /// First link (URDF name).
    pub a: String,
    /// Second link, or `ground`.
    pub b: String,
    /// `true`: contact began; `false`: it ended.
    pub started: bool,
    /// Penetration depth when it began, m (0 for an end).
    pub depth: f64,
    /// Deepest point of `a` in the world frame, m (when it began; zeros for an end).
    pub point: [f64; 3],
}

/// One pair of shapes the plant watches: shape index `a` against shape `b` or the ground.
#[derive(Debug, Clone)]
struct CollisionPair {
    a: usize,
    b: Option<usize>,
    active: bool,
}

/// The pairs to watch: every shape on a moving body against the ground, and every two
/// shapes on bodies that no joint connects directly (a body and its joint's parent always
/// touch at the pin).
fn collision_pairs(model: &MultibodyModel) -> Vec<CollisionPair> {
    let shapes = &model.collisions;
    let mut pairs = Vec::new();
    for (a, sa) in shapes.iter().enumerate() {
        if sa.body != 0 {
            pairs.push(CollisionPair {
                a,
                b: None,
                active: false,
            });
        }
        for (b, sb) in shapes.iter().enumerate().skip(a + 1) {
            if sa.body != sb.body && model.joint_between(sa.body, sb.body).is_none() {
                // the moving body first, so that `a` is the one that hits
                let (a, b) = if sa.body >= sb.body { (a, b) } else { (b, a) };
                pairs.push(CollisionPair {
                    a,
                    b: Some(b),
                    active: false,
                });
            }
        }
    }
    pairs
}

/// The excavator plant. See the [module docs](self).
pub struct Excavator {
    params: ExcavatorParams,
    model: MultibodyModel,
    world: MultibodyWorld,
    cyls: Vec<Cyl>,
    supply: Supply,
    gravity: Vector,
    opts: WorldOptions,
    initial_q: Vec<f64>,
    ports: PortSpec,
    outputs: Vec<f64>,
    f_ext: Vec<f64>,
    time: f64,
    supply_fault: SupplyFault,
    soil: SoilModel,
    ground: (HalfSpace, Pose),
    edge: Frame,
    pivot: Frame,
    soil_state: SoilState,
    pairs: Vec<CollisionPair>,
    events: Vec<CollisionEvent>,
    event_count: u64,
    /// Joint-space dynamics of the model.
    dynamics: TreeDynamics,
    /// Coupled state `(q, q', e)`: joint angles, joint rates, chamber excess volumes.
    y: Vec<f64>,
    ros2: Ros2Workspace,
    sc: Scratch,
    /// Per cylinder: its rod pin moves with its joint (else the base pin does).
    rod_distal: Vec<bool>,
    /// Widened joint limits when enforced.
    limits: Vec<Option<[f64; 2]>>,
    /// Soil generalized force of the current sub-step, N*m.
    tau_soil: Vec<f64>,
    /// Spool at each sub-step's start and end, per cylinder.
    spool: Vec<[f64; 2]>,
}

impl std::fmt::Debug for Excavator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Excavator")
            .field("robot", &self.model.name)
            .field("time", &self.time)
            .finish_non_exhaustive()
    }
}

fn zero_force() -> RodForce {
    RodForce {
        pressure_force: 0.0,
        friction: 0.0,
        end_stop: 0.0,
        total: 0.0,
        df_dx: 0.0,
        df_dv: 0.0,
        df_de: [0.0; 2],
    }
}

impl Excavator {
    /// Builds the plant from a parameter document: reads the URDF it names (relative to the
    /// document's directory) or the embedded one.
    pub fn from_doc(doc: &ParamDoc) -> Result<Self, ConfigError> {
        let params: ExcavatorParams = doc.deserialize()?;
        params.validate().map_err(|e| doc.field_error(e))?;
        let (file, text) = match &params.urdf {
            None => (
                excavator_urdf::urdf_path().display().to_string(),
                excavator_urdf::URDF.to_owned(),
            ),
            Some(p) => {
                let dir = if doc.source().starts_with('<') {
                    PathBuf::new()
                } else {
                    Path::new(doc.source())
                        .parent()
                        .map(Path::to_path_buf)
                        .unwrap_or_default()
                };
                let path = dir.join(p);
                let file = path.display().to_string();
                let text = std::fs::read_to_string(&path).map_err(|e| {
                    doc.field_error(FieldError {
                        field: "urdf".into(),
                        message: format!("cannot read URDF {file}: {e}"),
                    })
                })?;
                (file, text)
            }
        };
        Self::build(params, &file, &text, &|field: &str, message: String| {
            doc.field_error(FieldError {
                field: field.to_owned(),
                message,
            })
        })
    }

    /// Builds the plant from parameters and URDF text (`urdf_file` names it in errors).
    pub fn new(
        params: ExcavatorParams,
        urdf_file: &str,
        urdf_text: &str,
    ) -> Result<Self, ConfigError> {
        params.validate().map_err(|e| ConfigError {
            file: "<parameters>".into(),
            line: None,
            field: e.field,
            message: e.message,
        })?;
        Self::build(
            params,
            urdf_file,
            urdf_text,
            &|field: &str, message: String| ConfigError {
                file: "<parameters>".into(),
                line: None,
                field: field.to_owned(),
                message,
            },
        )
    }

    fn build(
        params: ExcavatorParams,
        urdf_file: &str,
        urdf_text: &str,
        err: &dyn Fn(&str, String) -> ConfigError,
    ) -> Result<Self, ConfigError> {
        let mut model =
            MultibodyModel::from_urdf_text(urdf_file, urdf_text, &params.mechanics.fixed_joints)
                .map_err(|e| {
                    if e.field == "mechanics.fixed_joints" {
                        err(&e.field, e.message)
                    } else {
                        e
                    }
                })?;
        // payload
        let pl = &params.payload;
        let Some(frame) = model.frames.get(&pl.link).copied() else {
            return Err(err(
                "payload.link",
                format!("link `{}` does not exist in {urdf_file}", pl.link),
            ));
        };
        if pl.mass > 0.0 {
            let [x, y, z] = pl.position;
            let at = frame.pose.transform_point(Vector::new(x, y, z));
            let b = &mut model.bodies[frame.body];
            b.mass += MassProperties::new(at, pl.mass, Vector::ZERO);
        }
        // cylinders, in joint order
        let mut geos = Vec::new();
        for (name, spec) in params.cylinders.iter().filter(|(_, c)| c.enabled) {
            let e = |field: &str, m: String| err(&format!("cylinders.{name}.{field}"), m);
            let g = geometry(name, spec, &model, &e)?;
            if let Some(other) = geos.iter().find(|o: &&CylinderGeometry| o.joint == g.joint) {
                return Err(e(
                    "rod_pin",
                    format!(
                        "joint `{}` is already driven by cylinder `{}`",
                        model.joints[g.joint].name, other.name
                    ),
                ));
            }
            let joint = &model.joints[g.joint];
            let [lo, hi] = g.joint_range();
            match joint.limits {
                Some([ulo, uhi])
                    if (ulo - lo).abs() <= LIMIT_TOLERANCE
                        && (uhi - hi).abs() <= LIMIT_TOLERANCE => {}
                other => {
                    return Err(model.source.error(
                        "joint",
                        &joint.name,
                        "limit",
                        format!(
                            "{}, but cylinder `{name}` (closed {:.4} m, extended {:.4} m) gives \
                             lower=\"{lo:.4}\" upper=\"{hi:.4}\": make them agree (within {LIMIT_TOLERANCE} rad)",
                            match other {
                                Some([a, b]) => format!("lower {a} upper {b}"),
                                None => "no limits".to_owned(),
                            },
                            g.closed_length,
                            g.closed_length + g.stroke
                        ),
                    ));
                }
            }
            geos.push(g);
        }
        geos.sort_by_key(|g| g.joint);
        let mut initial_q: Vec<f64> = model
            .joints
            .iter()
            .map(|j| j.limits.map_or(0.0, |[lo, hi]| 0.0_f64.clamp(lo, hi)))
            .collect();
        for g in &geos {
            let x0 = params.cylinders[&g.name].initial_position;
            initial_q[g.joint] = g
                .angle_at_length(g.closed_length + x0)
                .expect("within the validated stroke");
        }
        let cyls: Vec<Cyl> = geos
            .into_iter()
            .map(|geo| Cyl {
                act: Actuator::new(&params.cylinders[&geo.name].actuator()),
                targets: ActuatorFaultTargets::new(&geo.name),
                geo,
                force: zero_force(),
                x: 0.0,
                v: 0.0,
            })
            .collect();

        let mut spec = PortSpec::new();
        let dup = |e| ConfigError {
            file: "<parameters>".into(),
            line: None,
            field: "cylinders".into(),
            message: format!("{e}"),
        };
        for c in &cyls {
            let n = &c.geo.name;
            let lim = params.cylinders[n].amplifier.input_limit;
            spec = spec
                .input(
                    format!("{n}.valve_command"),
                    Unit::Volt,
                    "valve command, + extends (saturated by the amplifier)",
                    Some((-lim, lim)),
                )
                .map_err(dup)?
                .input(
                    format!("{n}.external_force"),
                    Unit::Newton,
                    "extra force between the pins, + pushes the rod in",
                    None,
                )
                .map_err(dup)?;
        }
        for c in &cyls {
            let n = &c.geo.name;
            let st = c.geo.stroke;
            for (suffix, unit, what, range) in [
                (
                    "position",
                    Unit::Metre,
                    "rod position, 0 = fully retracted",
                    Some((0.0, st)),
                ),
                (
                    "velocity",
                    Unit::MetrePerSecond,
                    "rod velocity, + extending",
                    None,
                ),
                (
                    "pressure_cap",
                    Unit::Pascal,
                    "cap-side chamber pressure (gauge)",
                    Some((0.0, f64::INFINITY)),
                ),
                (
                    "pressure_rod",
                    Unit::Pascal,
                    "rod-side chamber pressure (gauge)",
                    Some((0.0, f64::INFINITY)),
                ),
                (
                    "load_force",
                    Unit::Newton,
                    "force the rod transmits to its pin, + compressive",
                    None,
                ),
                (
                    "spool_position",
                    Unit::Dimensionless,
                    "spool position / full stroke, + opens P->A",
                    Some((-1.0, 1.0)),
                ),
            ] {
                spec = spec
                    .output(format!("{n}.{suffix}"), unit, what, range)
                    .map_err(dup)?;
            }
        }
        for j in &model.joints {
            spec = spec
                .output(
                    format!("{}.angle", j.name),
                    Unit::Radian,
                    "joint angle (URDF axis and zero)",
                    j.limits.map(|[a, b]| (a, b)),
                )
                .map_err(dup)?;
        }
        for (name, unit, what) in [
            (
                "soil.depth",
                Unit::Metre,
                "depth of the bucket's cutting edge below the ground",
            ),
            (
                "soil.rake_angle",
                Unit::Radian,
                "rake angle of the blade to the direction of travel (0: not cutting)",
            ),
            (
                "soil.force",
                Unit::Newton,
                "magnitude of the soil force on the cutting edge",
            ),
            (
                "soil.force_x",
                Unit::Newton,
                "soil force on the cutting edge, world x",
            ),
            (
                "soil.force_y",
                Unit::Newton,
                "soil force on the cutting edge, world y",
            ),
            (
                "soil.force_z",
                Unit::Newton,
                "soil force on the cutting edge, world z",
            ),
            (
                "collision.count",
                Unit::Dimensionless,
                "collisions begun since reset",
            ),
            (
                "collision.active",
                Unit::Dimensionless,
                "pairs in contact now",
            ),
        ] {
            spec = spec.output(name, unit, what, None).map_err(dup)?;
        }
        let frame_of = |field: &str, link: &str| {
            model.frames.get(link).copied().ok_or_else(|| {
                err(
                    field,
                    format!("link `{link}` does not exist in {urdf_file}"),
                )
            })
        };
        let edge = frame_of("soil.edge_link", &params.soil.edge_link)?;
        let pivot = frame_of("soil.pivot_link", &params.soil.pivot_link)?;
        if edge.body != pivot.body || model.body_joint[edge.body].is_none() {
            return Err(err(
                "soil.pivot_link",
                format!(
                    "`{}` and `{}` must be on the same moving body",
                    params.soil.edge_link, params.soil.pivot_link
                ),
            ));
        }
        let pairs = collision_pairs(&model);
        let opts = WorldOptions {
            joint_limits: params.mechanics.joint_limits,
            limit_margin: params.mechanics.limit_margin,
            joint_damping: params.mechanics.joint_damping,
        };
        let [gx, gy, gz] = params.gravity;
        let gravity = Vector::new(gx, gy, gz);
        let world = MultibodyWorld::new(&model, gravity, opts, &initial_q);
        let dynamics = TreeDynamics::new(&model, gravity);
        let rod_distal = cyls
            .iter()
            .map(|c| model.is_distal(c.geo.rod.body, c.geo.joint))
            .collect();
        let limits = model
            .joints
            .iter()
            .map(|j| {
                j.limits
                    .filter(|_| opts.joint_limits)
                    .map(|[lo, hi]| [lo - opts.limit_margin, hi + opts.limit_margin])
            })
            .collect();
        let n_dof = model.joints.len();
        let ny = 2 * n_dof + 2 * cyls.len();
        let n_out = spec.outputs().len();
        let n_cyl = cyls.len();
        let soil = SoilModel::new(&params.soil);
        let ground = params.ground.shape();
        let mut s = Self {
            supply: Supply::from(&params.supply),
            params,
            model,
            world,
            cyls,
            gravity,
            opts,
            initial_q,
            ports: spec,
            outputs: vec![0.0; n_out],
            f_ext: vec![0.0; n_cyl],
            time: 0.0,
            supply_fault: SupplyFault::default(),
            soil,
            ground,
            edge,
            pivot,
            soil_state: SoilState::default(),
            pairs,
            events: Vec::new(),
            event_count: 0,
            dynamics,
            y: vec![0.0; ny],
            ros2: Ros2Workspace::new(ny),
            sc: Scratch::default(),
            rod_distal,
            limits,
            tau_soil: vec![0.0; n_dof],
            spool: vec![[0.0; 2]; n_cyl],
        };
        s.reset();
        Ok(s)
    }

    /// The parameters.
    pub fn params(&self) -> &ExcavatorParams {
        &self.params
    }

    /// The mechanical model (bodies, joints, frames) built from the URDF.
    pub fn model(&self) -> &MultibodyModel {
        &self.model
    }

    /// The rapier world (body states).
    pub fn world(&self) -> &MultibodyWorld {
        &self.world
    }

    /// The cylinders' geometry, in port order.
    pub fn cylinders(&self) -> impl Iterator<Item = &CylinderGeometry> {
        self.cyls.iter().map(|c| &c.geo)
    }

    /// The hydraulic actuator of cylinder `i` (port order).
    pub fn actuator(&self, i: usize) -> &Actuator {
        &self.cyls[i].act
    }

    /// The soil force in the last sub-step, and the energy the soil has taken out.
    pub fn soil_state(&self) -> &SoilState {
        &self.soil_state
    }

    /// The soil model (Reece's equation with the `[soil]` parameters).
    pub fn soil_model(&self) -> &SoilModel {
        &self.soil
    }

    /// The collision events of the last step (contacts begun or ended), in pair order.
    pub fn collision_events(&self) -> &[CollisionEvent] {
        &self.events
    }

    /// The pairs in contact now, as `(link, link or "ground")`.
    pub fn active_contacts(&self) -> Vec<(&str, &str)> {
        self.pairs
            .iter()
            .filter(|p| p.active)
            .map(|p| self.pair_names(p))
            .collect()
    }

    fn pair_names(&self, p: &CollisionPair) -> (&str, &str) {
        let shapes = &self.model.collisions;
        (
            shapes[p.a].link.as_str(),
            p.b.map_or("ground", |b| shapes[b].link.as_str()),
        )
    }

    /// The supply pressures in force (after a supply-drop fault).
    pub fn supply(&self) -> Supply {
        self.supply_fault.apply(self.supply)
    }

    fn targets(&self) -> Vec<FaultTargetSpec> {
        let mut t: Vec<FaultTargetSpec> =
            self.cyls.iter().flat_map(|c| c.targets.specs()).collect();
        t.push(supply_target());
        t
    }

    /// The joint angles, rates and chamber volumes of the coupled state.
    fn split_state(&self) -> (&[f64], &[f64], &[f64]) {
        let n = self.dynamics.dofs();
        let (q, rest) = self.y.split_at(n);
        let (qd, e) = rest.split_at(n);
        (q, qd, e)
    }

    /// Kinematics of the current state into the scratch space.
    fn current_kinematics(&mut self) {
        let mut st = std::mem::take(&mut self.sc.st);
        let (q, qd, _) = self.split_state();
        self.dynamics.kinematics(q, qd, &mut st);
        self.sc.st = st;
    }

    /// The soil force on the cutting edge for the coming sub-step (explicit: from the state
    /// at the sub-step's start), as generalized forces in `tau_soil`, and records it. See
    /// [`crate::soil`].
    fn apply_soil(&mut self, h: f64) {
        self.tau_soil.fill(0.0);
        self.current_kinematics();
        let st = &self.sc.st;
        let (p, v) = st.point(&self.edge);
        let (ground, pose) = &self.ground;
        let depth = depth_below(ground, pose, p);
        let mut s = SoilState {
            depth,
            energy: self.soil_state.energy,
            ..SoilState::default()
        };
        if depth > 0.0 {
            // in the plane of the bucket joint's motion
            let j = self.model.body_joint[self.edge.body].expect("checked at build");
            let n = st.axis[j];
            let vp = v - n * n.dot(v);
            let speed = vp.length();
            let (pivot, _) = st.point(&self.pivot);
            let blade = pivot - p;
            let blade = blade - n * n.dot(blade);
            if speed > 1e-9 && blade.length() > 1e-9 {
                let t = vp / speed;
                let alpha = blade.normalize().dot(-t).clamp(-1.0, 1.0).acos();
                let g = self.gravity.length();
                let r = self.soil.resistance(depth, alpha, g);
                let mut mag = r.force * (speed / self.soil.params().regularisation_velocity).tanh();
                // explicit Coulomb-like force: never more than stops the edge in one
                // sub-step, or it would chatter about v = 0 (and pump energy in)
                let inv_m = self.point_inverse_mass(h, p, t);
                if inv_m > 0.0 {
                    mag = mag.min(speed / (inv_m * h));
                }
                let f = -t * mag;
                let st = &self.sc.st;
                self.dynamics
                    .add_point_force(st, self.edge.body, p, f, &mut self.tau_soil);
                s.rake = self.soil.clamp_rake(alpha);
                s.force = f;
            }
        }
        self.soil_state = s;
    }

    /// `t . (J_p A^-1 J_p^T) t`, 1/kg, at the kinematics in the scratch space: the velocity
    /// change of the world point `p` of the soil edge's body along the unit `t` per unit
    /// impulse along `t` over a sub-step `h`, with `A = M + h C + h^2 K` the mass matrix
    /// augmented by the cylinders' damping `C = -J^2 dF/dv` and oil springs (flows held)
    /// `K = -J^2 dF/dx|flows`, both kept where they resist.
    fn point_inverse_mass(&mut self, h: f64, p: Vector, t: Vector) -> f64 {
        let n = self.dynamics.dofs();
        let mut a = vec![0.0; n * n];
        self.dynamics.mass_matrix(&self.sc.st, &mut a);
        if self.params.mechanics.hydraulics {
            let (_, qd, e) = self.split_state();
            for (c, cyl) in self.cyls.iter().enumerate() {
                let k = cylinder_kin(&cyl.geo, &self.sc.st, self.rod_distal[c]);
                let x = k.l - cyl.geo.closed_length;
                let v = k.jac * qd[cyl.geo.joint];
                let ch = cyl.act.chambers(x, [e[2 * c], e[2 * c + 1]]);
                let rf = cyl.act.rod_force(x, v, &ch);
                let j = cyl.geo.joint;
                a[j * n + j] -= k.jac
                    * k.jac
                    * (h * rf.df_dv.min(0.0) + h * h * oil_stiffness(&cyl.act, &rf).min(0.0));
            }
        }
        let mut w = vec![0.0; n];
        self.dynamics
            .add_point_force(&self.sc.st, self.edge.body, p, t, &mut w);
        let mut x = w.clone();
        let mut perm = vec![0; n];
        if lu_factor(&mut a, n, &mut perm).is_err() {
            return 0.0;
        }
        lu_solve(&a, n, &perm, &mut x);
        w.iter().zip(&x).map(|(a, b)| a * b).sum()
    }

    /// After the sub-step: the work of the soil force over the sub-step, `F . v1 h` with the
    /// edge velocity at its end.
    fn account_soil(&mut self, h: f64) {
        if self.soil_state.force != Vector::ZERO {
            self.current_kinematics();
            let (_, v1) = self.sc.st.point(&self.edge);
            let st = &mut self.soil_state;
            let work = st.force.dot(v1) * h;
            st.power = work / h;
            st.energy -= work;
        }
    }

    /// Queries every collision pair and records the contacts that began or ended.
    fn detect_collisions(&mut self) {
        self.events.clear();
        let shapes = &self.model.collisions;
        let world_pose = |i: usize| self.world.pose(shapes[i].body) * shapes[i].pose;
        let zone = self.params.ground.dig_zone;
        let (ground, gpose) = &self.ground;
        for k in 0..self.pairs.len() {
            let pair = &self.pairs[k];
            let pa = world_pose(pair.a);
            let shape = &*shapes[pair.a].shape;
            // (depth, deepest point of `a`) when the two overlap
            let hit: Option<(f64, Vector)> = match pair.b {
                Some(b) => {
                    let (pb, other) = (world_pose(b), &*shapes[b].shape);
                    // bounding boxes first: most pairs are far apart
                    if shape.compute_aabb(&pa).intersects(&other.compute_aabb(&pb)) {
                        contact(&pa, shape, &pb, other, 0.0)
                            .ok()
                            .flatten()
                            .filter(|c| c.dist < 0.0)
                            .map(|c| (-c.dist, c.point1))
                    } else {
                        None
                    }
                }
                // a convex shape's deepest point is its support point against the normal
                None => shape.as_support_map().and_then(|sm| {
                    let deepest = sm.support_point(&pa, -(gpose.rotation * ground.normal));
                    let d = depth_below(ground, gpose, deepest);
                    // below the ground inside the digging zone is digging (a trench)
                    let digging = (zone[0]..=zone[1]).contains(&deepest.x);
                    (d > 0.0 && !digging).then_some((d, deepest))
                }),
            };
            let now = hit.is_some();
            if now != pair.active {
                let (a, b) = self.pair_names(pair);
                let (depth, point) = hit.map_or((0.0, [0.0; 3]), |(d, p)| (d, [p.x, p.y, p.z]));
                let ev = CollisionEvent {
                    time: self.time,
                    a: a.to_owned(),
                    b: b.to_owned(),
                    started: now,
                    depth,
                    point,
                };
                self.event_count += u64::from(now);
                self.events.push(ev);
                self.pairs[k].active = now;
            }
        }
    }

    /// Kinetic + gravitational potential energy of the bodies, J (from rapier's body states).
    pub fn mechanical_energy(&self) -> f64 {
        self.world.kinetic_energy() + self.world.potential_energy()
    }

    /// Generalized gravity torque at each movable joint, N*m, at the current pose (minus
    /// the bias of [`TreeDynamics`] at rest).
    pub fn gravity_torques(&self) -> Vec<f64> {
        let n = self.dynamics.dofs();
        let (q, _, _) = self.split_state();
        let mut st = TreeState::default();
        self.dynamics.kinematics(q, &vec![0.0; n], &mut st);
        let mut b = vec![0.0; n];
        self.dynamics.bias(&st, &mut b);
        b.iter().map(|x| -x).collect()
    }

    /// The coupled state after a step: the cylinders' outputs, the actuators' chamber
    /// volumes, and rapier's bodies.
    fn finish_state(&mut self) {
        self.current_kinematics();
        let hyd = self.params.mechanics.hydraulics;
        let n = self.dynamics.dofs();
        for (c, cyl) in self.cyls.iter_mut().enumerate() {
            let k = cylinder_kin(&cyl.geo, &self.sc.st, self.rod_distal[c]);
            let e = [self.y[2 * n + 2 * c], self.y[2 * n + 2 * c + 1]];
            cyl.x = k.l - cyl.geo.closed_length;
            cyl.v = k.jac * self.y[n + cyl.geo.joint];
            cyl.act.set_chamber_volumes(e);
            cyl.force = if hyd {
                let ch = cyl.act.chambers(cyl.x, e);
                cyl.act.rod_force(cyl.x, cyl.v, &ch)
            } else {
                zero_force()
            };
        }
        self.world.set_state(&self.y[..n], &self.sc.st);
    }

    fn update_outputs(&mut self) {
        let mut k = 0;
        for c in &self.cyls {
            let p = c.act.pressures(c.x);
            for v in [c.x, c.v, p[0], p[1], c.force.total, c.act.spool_opening()] {
                self.outputs[k] = v;
                k += 1;
            }
        }
        for j in 0..self.model.joints.len() {
            self.outputs[k] = self.y[j];
            k += 1;
        }
        let st = &self.soil_state;
        let active = self.pairs.iter().filter(|p| p.active).count();
        for v in [
            st.depth,
            st.rake,
            st.force.length(),
            st.force.x,
            st.force.y,
            st.force.z,
            self.event_count as f64,
            active as f64,
        ] {
            self.outputs[k] = v;
            k += 1;
        }
    }
}

impl Plant for Excavator {
    fn type_name(&self) -> &str {
        NAME
    }

    fn ports(&self) -> &PortSpec {
        &self.ports
    }

    fn reset(&mut self) {
        self.world = MultibodyWorld::new(&self.model, self.gravity, self.opts, &self.initial_q);
        self.time = 0.0;
        self.f_ext.fill(0.0);
        self.supply_fault.reset();
        self.soil_state = SoilState::default();
        self.events.clear();
        self.event_count = 0;
        for p in &mut self.pairs {
            p.active = false;
        }
        let n = self.dynamics.dofs();
        self.y.fill(0.0);
        self.y[..n].copy_from_slice(&self.initial_q);
        let tau = self.gravity_torques();
        let level = self
            .params
            .initial
            .pressure_level
            .unwrap_or(0.5 * (self.supply.pressure + self.supply.return_pressure));
        self.current_kinematics();
        for (i, c) in self.cyls.iter_mut().enumerate() {
            let k = cylinder_kin(&c.geo, &self.sc.st, self.rod_distal[i]);
            let x = k.l - c.geo.closed_length;
            // static balance: J F + tau_g = 0 at the cylinder's joint
            let hold = -tau[c.geo.joint] / k.jac;
            *c.act.faults_mut() = Default::default();
            c.act.reset(x, hold, level);
            let e = c.act.chamber_volumes();
            self.y[2 * n + 2 * i] = e[0];
            self.y[2 * n + 2 * i + 1] = e[1];
        }
        self.finish_state();
        self.update_outputs();
    }

    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        self.ports.check_inputs(inputs)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(StepError::BadTimeStep(dt));
        }
        let hyd = self.params.mechanics.hydraulics;
        let soil = self.params.soil.enabled;
        let supply = self.supply();
        let n = substeps(dt, self.params.solver.max_substep);
        let h = dt / n as f64;
        for (i, f) in self.f_ext.iter_mut().enumerate() {
            *f = inputs[2 * i + 1];
        }
        let targets: Vec<f64> = self
            .cyls
            .iter_mut()
            .enumerate()
            .map(|(i, c)| c.act.command(inputs[2 * i]))
            .collect();
        let mut y = std::mem::take(&mut self.y);
        let mut sc = std::mem::take(&mut self.sc);
        for _ in 0..n {
            for (c, cyl) in self.cyls.iter_mut().enumerate() {
                let s0 = cyl.act.spool_opening();
                cyl.act.advance_spool(h, targets[c]);
                self.spool[c] = [s0, cyl.act.spool_opening()];
            }
            if soil {
                self.y = y;
                self.sc = sc;
                self.apply_soil(h);
                y = std::mem::take(&mut self.y);
                sc = std::mem::take(&mut self.sc);
            }
            let rhs = Rhs {
                dynamics: &self.dynamics,
                cyls: &self.cyls,
                rod_distal: &self.rod_distal,
                supply,
                hydraulics: hyd,
                spool: &self.spool,
                f_ext: &self.f_ext,
                tau_held: &self.tau_soil,
                damping: self.params.mechanics.joint_damping,
                limits: &self.limits,
            };
            let res = self.ros2.step(&mut y, h, |stage, y, jac, f| {
                rhs.eval(stage, y, jac, f, &mut sc)
            });
            if let Err(source) = res {
                self.y = y;
                self.sc = sc;
                return Err(StepError::Solver {
                    time: self.time,
                    source,
                });
            }
            if soil {
                self.y = y;
                self.sc = sc;
                self.account_soil(h);
                y = std::mem::take(&mut self.y);
                sc = std::mem::take(&mut self.sc);
            }
        }
        self.y = y;
        self.sc = sc;
        if !self.y.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteState { time: self.time });
        }
        self.time += dt;
        self.finish_state();
        if self.params.collisions.enabled {
            self.detect_collisions();
        }
        self.update_outputs();
        if !self.outputs.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteState {
                time: self.time - dt,
            });
        }
        Ok(())
    }

    fn outputs(&self) -> &[f64] {
        &self.outputs
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn fault_targets(&self) -> Vec<FaultTargetSpec> {
        self.targets()
    }

    fn set_fault(&mut self, target: &str, kind: FaultKind) -> Result<(), FaultError> {
        kind.validate()?;
        check_target(&self.targets(), target, kind.class())?;
        if self.supply_fault.set(kind) {
            return Ok(());
        }
        let c = self
            .cyls
            .iter_mut()
            .find(|c| c.targets.owns(target))
            .expect("check_target found it");
        let spool = c.act.spool_opening();
        ActuatorFaultTargets::set(c.act.faults_mut(), spool, kind);
        Ok(())
    }

    fn clear_fault(&mut self, target: &str, class: FaultClass) -> Result<bool, FaultError> {
        check_target(&self.targets(), target, class)?;
        if let Some(was) = self.supply_fault.clear(class) {
            return Ok(was);
        }
        let c = self
            .cyls
            .iter_mut()
            .find(|c| c.targets.owns(target))
            .expect("check_target found it");
        Ok(ActuatorFaultTargets::clear(c.act.faults_mut(), class))
    }

    fn clear_all_faults(&mut self) {
        for c in &mut self.cyls {
            *c.act.faults_mut() = Default::default();
        }
        self.supply_fault.reset();
    }

    fn active_faults(&self) -> Vec<(String, FaultKind)> {
        let mut out = Vec::new();
        for c in &self.cyls {
            c.targets.active(c.act.faults(), &mut out);
        }
        self.supply_fault.active(&mut out);
        out
    }

    fn reseed(&mut self, seed: u64) {
        self.params.seed = seed;
    }

    fn seed(&self) -> u64 {
        self.params.seed
    }
}
