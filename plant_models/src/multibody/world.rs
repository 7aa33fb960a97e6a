//! The rapier world of a [`MultibodyModel`]: reduced coordinates (`MultibodyJointSet`),
//! a fixed root, no colliders (collision and soil queries use parry on the URDF's
//! collision geometry, outside the dynamics).
//!
//! The plants integrate the joint state themselves ([`super::dynamics`]) and put it here
//! with [`MultibodyWorld::set_state`]: rapier's forward kinematics then gives the body
//! poses, velocities, world mass properties and energies. [`MultibodyWorld::step`] (rapier's
//! own symplectic-Euler step) remains as the reference the dynamics are tested against.

use rapier3d_f64::math::{Pose, Vector};
use rapier3d_f64::prelude::*;

use super::dynamics::TreeState;
use super::model::{Frame, MultibodyModel};

/// How the world treats its joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldOptions {
    /// Enforce the URDF joint limits (widened by `limit_margin`).
    pub joint_limits: bool,
    /// Extra range on each side of the URDF limits, rad.
    pub limit_margin: f64,
    /// Viscous damping at every movable joint, N*m*s/rad (rapier's default 0.1 is replaced).
    pub joint_damping: f64,
}

/// Rapier's sets and pipeline for one multibody. See the [module docs](self).
pub struct MultibodyWorld {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    gravity: Vector,
    handles: Vec<RigidBodyHandle>,
    joint_handles: Vec<MultibodyJointHandle>,
    /// Generalized-coordinate index of each joint's DOF.
    dof: Vec<usize>,
    last_h: f64,
}

impl std::fmt::Debug for MultibodyWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MultibodyWorld")
            .field("bodies", &self.handles.len())
            .field("gravity", &self.gravity)
            .finish_non_exhaustive()
    }
}

/// Rapier's free angular axis of a revolute joint whose frames put the axis on local X.
const ANG_X: usize = 3;

impl MultibodyWorld {
    /// Builds the bodies and joints of `model` with the joints at `q` (rad, one per
    /// movable joint), at rest.
    pub fn new(model: &MultibodyModel, gravity: Vector, opts: WorldOptions, q: &[f64]) -> Self {
        assert_eq!(q.len(), model.joints.len(), "one coordinate per joint");
        let mut bodies = RigidBodySet::new();
        let mut handles = Vec::with_capacity(model.bodies.len());
        for (i, b) in model.bodies.iter().enumerate() {
            let builder = if i == 0 {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic()
            };
            let rb = builder
                .can_sleep(false)
                .additional_mass_properties(b.mass)
                .build();
            handles.push(bodies.insert(rb));
        }
        let mut multibody_joints = MultibodyJointSet::new();
        let mut joint_handles = Vec::with_capacity(model.joints.len());
        for j in &model.joints {
            let mut g = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(j.frame1)
                .local_frame2(j.frame2);
            if let (true, Some([lo, hi])) = (opts.joint_limits, j.limits) {
                g = g.limits(
                    JointAxis::AngX,
                    [lo - opts.limit_margin, hi + opts.limit_margin],
                );
            }
            let h = multibody_joints
                .insert(handles[j.parent], handles[j.child], g.build(), true)
                .expect("a tree: every joint adds a new link");
            joint_handles.push(h);
        }
        // One solver pass per step: rapier's "solver iterations" are sub-steps, each of which
        // re-assembles the multibody dynamics; the plant sub-steps itself (so that the
        // hydraulics see every sub-step), and the only constraints are the joint limits.
        let params = IntegrationParameters {
            dt: 1e-3,
            num_solver_iterations: 1,
            max_ccd_substeps: 0,
            ..IntegrationParameters::default()
        };
        let mut w = Self {
            bodies,
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints,
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            pipeline: PhysicsPipeline::new(),
            params,
            gravity,
            handles,
            joint_handles,
            dof: Vec::new(),
            last_h: 0.0,
        };
        if let Some(&h) = w.joint_handles.first() {
            // The first forward kinematics settles the root type (fixed root: its six free
            // DOFs are dropped), which renumbers the generalized coordinates.
            let (mb, _) = w.multibody_joints.get_mut(h).expect("inserted");
            mb.forward_kinematics(&w.bodies, false);
        }
        w.dof = w
            .joint_handles
            .iter()
            .map(|&h| {
                let (mb, link) = w.multibody_joints.get(h).expect("inserted");
                mb.link(link).expect("link").assembly_id()
            })
            .collect();
        if let Some(&h) = w.joint_handles.first() {
            let dof = w.dof.clone();
            let (mb, _) = w.multibody_joints.get_mut(h).expect("inserted");
            assert_eq!(mb.ndofs(), dof.len(), "one DOF per movable joint");
            mb.damping_mut().fill(opts.joint_damping);
            let mut disp = vec![0.0; mb.ndofs()];
            for (k, &d) in dof.iter().enumerate() {
                disp[d] = q[k];
            }
            mb.apply_displacements(&disp);
            // rapier folds `additional_mass_properties` in at the first step; do it now so
            // that masses, COMs and energies are right before any step
            for &hb in &w.handles {
                w.bodies[hb].recompute_mass_properties_from_colliders(&w.colliders);
            }
            mb.forward_kinematics(&w.bodies, false);
            mb.update_rigid_bodies(&mut w.bodies, true);
        }
        w
    }

    /// Advances by `h` seconds with rapier's own multibody step (symplectic Euler) and the
    /// forces applied since the last [`Self::clear_forces`]: the reference for
    /// [`super::TreeDynamics`] in the tests; the plants use [`Self::set_state`].
    pub fn step(&mut self, h: f64) {
        self.params.dt = h;
        self.last_h = h;
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
    }

    /// Removes every applied force.
    pub fn clear_forces(&mut self) {
        for &h in &self.handles {
            // (`reset_forces` leaves the torques of `add_force_at_point` in place)
            let rb = &mut self.bodies[h];
            rb.reset_forces(false);
            rb.reset_torques(false);
        }
    }

    /// Applies `force` (N, world) at `point` (m, world) on body `body`.
    pub fn add_force_at_point(&mut self, body: usize, force: Vector, point: Vector) {
        self.bodies[self.handles[body]].add_force_at_point(force, point, false);
    }

    /// The rapier body of `body`.
    pub fn body(&self, body: usize) -> &RigidBody {
        &self.bodies[self.handles[body]]
    }

    /// World position and velocity of a link frame's origin.
    pub fn point(&self, frame: &Frame) -> (Vector, Vector) {
        let rb = self.body(frame.body);
        let p = rb.position().transform_point(frame.pose.translation);
        (p, rb.velocity_at_point(p))
    }

    /// The pose of `body` in the world.
    pub fn pose(&self, body: usize) -> Pose {
        *self.body(body).position()
    }

    /// Joint angle of movable joint `j`, rad.
    pub fn joint_position(&self, j: usize) -> f64 {
        let (mb, link) = self
            .multibody_joints
            .get(self.joint_handles[j])
            .expect("inserted");
        mb.link(link).expect("link").joint().coords()[ANG_X]
    }

    /// Joint rate of movable joint `j`, rad/s.
    pub fn joint_velocity(&self, j: usize) -> f64 {
        let (mb, _) = self
            .multibody_joints
            .get(self.joint_handles[j])
            .expect("inserted");
        mb.generalized_velocity()[self.dof[j]]
    }

    /// Puts the joint state `(q, q')` into rapier: joint coordinates and generalized
    /// velocities of the multibody, then rapier's forward kinematics for the body poses and
    /// world mass properties, and the body velocities from `st` (the same state's
    /// [`TreeDynamics::kinematics`](super::TreeDynamics::kinematics)). The potential
    /// energy is then that of the poses (no leap-frog shift).
    pub fn set_state(&mut self, q: &[f64], st: &TreeState) {
        let Some(&h) = self.joint_handles.first() else {
            return;
        };
        let mut disp = vec![0.0; self.dof.len()];
        for (k, &lh) in self.joint_handles.iter().enumerate() {
            disp[self.dof[k]] = q[k] - self.joint_position(k);
            debug_assert!(self.multibody_joints.get(lh).is_some());
        }
        let (mb, _) = self.multibody_joints.get_mut(h).expect("inserted");
        mb.apply_displacements(&disp);
        {
            let mut v = mb.generalized_velocity_mut();
            for (k, &d) in self.dof.iter().enumerate() {
                v[d] = st.qd[k];
            }
        }
        mb.forward_kinematics(&self.bodies, false);
        mb.update_rigid_bodies(&mut self.bodies, true);
        for (b, &hb) in self.handles.iter().enumerate().skip(1) {
            let rb = &mut self.bodies[hb];
            rb.set_linvel(st.linvel[b], false);
            rb.set_angvel(st.angvel[b], false);
        }
        self.last_h = 0.0;
    }

    /// Kinetic energy of every body, J (rapier's `RigidBody::kinetic_energy`).
    pub fn kinetic_energy(&self) -> f64 {
        self.handles
            .iter()
            .map(|&h| self.bodies[h].kinetic_energy())
            .sum()
    }

    /// Gravitational potential energy of every moving body, J, referred to the world
    /// origin (rapier's; after [`Self::step`] with the half-step shift that syncs it with the
    /// kinetic energy of rapier's symplectic integrator, after [`Self::set_state`] without).
    pub fn potential_energy(&self) -> f64 {
        self.handles[1..]
            .iter()
            .map(|&h| self.bodies[h].gravitational_potential_energy(self.last_h, self.gravity))
            .sum()
    }

    /// The gravity vector, m/s^2.
    pub fn gravity(&self) -> Vector {
        self.gravity
    }
}
