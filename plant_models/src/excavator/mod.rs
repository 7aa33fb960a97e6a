//! `excavator`: a boom/arm/bucket excavator from a URDF, each cylinder the crate's hydraulic
//! [`Actuator`], the whole machine advanced by one implicit step per sub-step.
//!
//! Why a second plant: the bench rig's lumped mass cannot show what a controller meets on
//! the machine: the links' inertia that changes with the pose, the coupling of boom, arm and
//! bucket, soil and the end of the workspace. The machine is data: the URDF
//! (`excavator_urdf/excavator.urdf` by default) gives links, masses, joints and the
//! cylinder pins; `fixtures/plants/excavator.toml` names each cylinder's pins, dead length
//! and hydraulics. A different machine is a different URDF and parameter file.
//!
//! `plant_models/docs/excavator.md` has the ports, the mechanics, how a cylinder's length
//! gives its joint's range, the coupling (joint angles, rates and chamber volumes in one
//! ROS2 step) and why, soil, collision events and faults.
//!
//! | file | job |
//! |---|---|
//! | `params.rs` | the parameter file's tables, their defaults and checks |
//! | `geometry.rs` | a cylinder's pins about its joint: length, lever `dl/dq`, joint range |
//! | `equations.rs` | the right-hand side of the coupled state and its Jacobian |
//! | `contact.rs` | the soil force on the cutting edge, collision events |
//! | `ports.rs` | the declared ports and the outputs after a step |
//! | `build.rs` | URDF + parameters to a plant, every cross-check with file and field |
//! | `step.rs` | the [`Plant`](crate::Plant) impl: reset, the sub-stepped step, faults |

mod build;
mod contact;
mod equations;
mod geometry;
mod params;
mod ports;
mod step;

use parry3d_f64::shape::HalfSpace;
use rapier3d_f64::math::{Pose, Vector};

use crate::faults::HydraulicFaults;
use crate::hydraulics::{Actuator, RodForce, Supply};
use crate::multibody::{
    Frame, MultibodyModel, MultibodyWorld, TreeDynamics, TreeState, WorldOptions,
};
use crate::plant::PortSpec;
use crate::soil::SoilModel;
use crate::solver::Ros2Workspace;

use contact::CollisionPair;
pub use contact::{CollisionEvent, SoilState};
use equations::Scratch;
pub use equations::{JOINT_STOP_DAMPING, JOINT_STOP_RAMP, JOINT_STOP_STIFFNESS};
pub use geometry::{CylinderGeometry, LIMIT_TOLERANCE};
pub use params::{
    CollisionParams, CylinderSpec, ExcavatorParams, InitialParams, MechanicsParams, PayloadParams,
    default_cylinders,
};

/// Registry name of this plant.
pub const NAME: &str = "excavator";

/// One cylinder at run time.
#[derive(Debug, Clone)]
struct Cyl {
    geo: CylinderGeometry,
    act: Actuator,
    force: RodForce,
    x: f64,
    v: f64,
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
    /// Every cylinder's valve and cylinder faults, and the supply's.
    faults: HydraulicFaults,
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

impl Excavator {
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
        self.faults.supply(self.supply)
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
}
