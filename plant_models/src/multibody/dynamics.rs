//! Joint-space dynamics of a [`MultibodyModel`]: `M(q) q'' + b(q, q') = tau`.
//!
//! # Why our own and not rapier's step
//!
//! rapier3d 0.36 integrates a multibody with symplectic Euler (first order) and keeps its
//! joint-space mass matrix and Coriolis terms crate-private (`update_mass_matrix`,
//! `update_acceleration`); only the body Jacobians after a forward-kinematics pass are
//! public. A second-order coupling with the stiff cylinder pressures needs `q''` as a
//! function of the state `(q, q')` that any integrator can call, so this module computes it
//! from the same model rapier is built from, for the tree of revolute joints the model
//! allows (a fixed root, one DOF per movable joint):
//!
//! ```text
//! child pose   T_c = T_p * frame1 * Rx(q) * frame2^-1       (rapier's convention)
//! joint axis   a = R_p frame1 X,  origin o = T_p frame1 (0)  (world)
//! body rates   w_c = w_p + a q',  v(x) = v_p(o) + w_c x (x - o)
//! M_ij         = sum_b  m_b Jv_bi . Jv_bj + Jw_bi . I_b Jw_bj,
//!                Jw_bk = a_k, Jv_bk = a_k x (c_b - o_k)    (b moved by joint k)
//! b(q, q')     = recursive Newton-Euler with q'' = 0: per body the wrench
//!                F_b = m_b (a_b - g), N_b = I_b alpha_b + w_b x I_b w_b at the COM,
//!                b_k = a_k . sum_(b moved by k) ((c_b - o_k) x F_b + N_b)
//! ```
//!
//! (`I_b` the world inertia about the COM.) `tests/it/excavator.rs` and the unit tests
//! check the poses against rapier's forward kinematics, the kinetic energy against rapier's
//! bodies, and `q''` against rapier's own multibody step. rapier stays the store of the
//! body states (poses, velocities, world mass properties) that the collision and soil
//! queries and the energies read: [`super::MultibodyWorld::set_state`] puts `(q, q')` there.

use rapier3d_f64::math::{Matrix, Pose, Rotation, Vector};

use super::model::{Frame, MultibodyModel};

/// One body's mass in its body frame.
#[derive(Debug, Clone, Copy)]
struct BodyMass {
    mass: f64,
    com: Vector,
    inertia: Matrix,
}

/// The model's mass data and joint frames, ready for [`TreeDynamics::kinematics`].
#[derive(Debug, Clone)]
pub struct TreeDynamics {
    bodies: Vec<BodyMass>,
    /// Per joint: parent body, child body, frame1, frame2^-1.
    joints: Vec<(usize, usize, Pose, Pose)>,
    /// `distal[b * n + k]`: body `b` moves with joint `k`.
    distal: Vec<bool>,
    gravity: Vector,
}

/// Body poses, rates and joint axes at one state `(q, q')`, from
/// [`TreeDynamics::kinematics`]. Index by body (0 = the fixed root) or joint.
#[derive(Debug, Clone, Default)]
pub struct TreeState {
    /// Body poses in the world.
    pub pose: Vec<Pose>,
    /// Body centres of mass, world.
    pub com: Vec<Vector>,
    /// Body angular velocities, world.
    pub angvel: Vec<Vector>,
    /// Velocities of the body centres of mass, world.
    pub linvel: Vec<Vector>,
    /// Joint axes, world (unit).
    pub axis: Vec<Vector>,
    /// A point on each joint axis (the joint origin), world.
    pub origin: Vec<Vector>,
    /// Joint rates, rad/s.
    pub qd: Vec<f64>,
    /// Body inertias about their centres of mass, world, kg*m^2.
    pub inertia: Vec<Matrix>,
}

impl TreeState {
    /// World position and velocity of a link frame's origin.
    pub fn point(&self, frame: &Frame) -> (Vector, Vector) {
        let b = frame.body;
        let p = self.pose[b].transform_point(frame.pose.translation);
        (p, self.linvel[b] + self.angvel[b].cross(p - self.com[b]))
    }
}

impl TreeDynamics {
    /// From a validated model and the gravity vector (m/s^2, world).
    pub fn new(model: &MultibodyModel, gravity: Vector) -> Self {
        let bodies = model
            .bodies
            .iter()
            .map(|b| BodyMass {
                mass: b.mass.mass(),
                com: b.mass.local_com,
                inertia: b.mass.reconstruct_inertia_matrix(),
            })
            .collect();
        let joints = model
            .joints
            .iter()
            .map(|j| (j.parent, j.child, j.frame1, j.frame2.inverse()))
            .collect();
        let n = model.joints.len();
        let mut distal = vec![false; model.bodies.len() * n];
        for b in 0..model.bodies.len() {
            for k in 0..n {
                distal[b * n + k] = model.is_distal(b, k);
            }
        }
        Self {
            bodies,
            joints,
            distal,
            gravity,
        }
    }

    /// Number of joints (generalized coordinates).
    pub fn dofs(&self) -> usize {
        self.joints.len()
    }

    /// Whether body `b` moves with joint `k`.
    pub fn is_distal(&self, b: usize, k: usize) -> bool {
        self.distal[b * self.joints.len() + k]
    }

    /// Forward kinematics at `(q, qd)` into `st` (its vectors are reused).
    pub fn kinematics(&self, q: &[f64], qd: &[f64], st: &mut TreeState) {
        let nb = self.bodies.len();
        let n = self.joints.len();
        refill(&mut st.pose, nb, Pose::IDENTITY);
        refill(&mut st.com, nb, Vector::ZERO);
        refill(&mut st.angvel, nb, Vector::ZERO);
        refill(&mut st.linvel, nb, Vector::ZERO);
        refill(&mut st.axis, n, Vector::ZERO);
        refill(&mut st.origin, n, Vector::ZERO);
        st.qd.clear();
        st.qd.extend_from_slice(qd);
        refill(&mut st.inertia, nb, Matrix::ZERO);
        st.com[0] = self.bodies[0].com;
        // joints are in depth-first order: a parent's state is ready before its children's
        for (k, &(p, c, f1, f2inv)) in self.joints.iter().enumerate() {
            let jf = st.pose[p] * f1;
            let pose = jf * Pose::from_rotation(Rotation::from_rotation_x(q[k])) * f2inv;
            let (a, o) = (jf.rotation * Vector::X, jf.translation);
            let com = pose.transform_point(self.bodies[c].com);
            let w = st.angvel[p] + a * qd[k];
            let v_o = st.linvel[p] + st.angvel[p].cross(o - st.com[p]);
            st.pose[c] = pose;
            st.com[c] = com;
            st.angvel[c] = w;
            st.linvel[c] = v_o + w.cross(com - o);
            st.axis[k] = a;
            st.origin[k] = o;
            let r = Matrix::from_quat(pose.rotation);
            st.inertia[c] = r * self.bodies[c].inertia * r.transpose();
        }
    }

    /// The joint-space mass matrix at `st`, row-major `n x n`, into `m`.
    pub fn mass_matrix(&self, st: &TreeState, m: &mut [f64]) {
        let n = self.joints.len();
        m[..n * n].fill(0.0);
        for b in 1..self.bodies.len() {
            let i_w = st.inertia[b];
            let mb = self.bodies[b].mass;
            for i in 0..n {
                if !self.is_distal(b, i) {
                    continue;
                }
                let (wi, vi) = (st.axis[i], st.axis[i].cross(st.com[b] - st.origin[i]));
                let iwi = i_w * wi;
                for j in 0..=i {
                    if !self.is_distal(b, j) {
                        continue;
                    }
                    let (wj, vj) = (st.axis[j], st.axis[j].cross(st.com[b] - st.origin[j]));
                    let x = mb * vi.dot(vj) + iwi.dot(wj);
                    m[i * n + j] += x;
                    if i != j {
                        m[j * n + i] += x;
                    }
                }
            }
        }
    }

    /// The bias `b(q, q')` (gravity, centrifugal, Coriolis, gyroscopic) at `st`, so that
    /// `M q'' + b = tau`, into `out` (N*m per joint).
    pub fn bias(&self, st: &TreeState, out: &mut [f64]) {
        let nb = self.bodies.len();
        let n = self.joints.len();
        // accelerations with q'' = 0: of each body's COM and its angular acceleration
        let mut acc = [Vector::ZERO; 16];
        let mut alpha = [Vector::ZERO; 16];
        let mut wrench: [(Vector, Vector); 16] = [(Vector::ZERO, Vector::ZERO); 16];
        assert!(nb <= 16, "at most 16 bodies");
        for (k, &(p, c, _, _)) in self.joints.iter().enumerate() {
            let (a, o) = (st.axis[k], st.origin[k]);
            let (wp, w) = (st.angvel[p], st.angvel[c]);
            let rp = o - st.com[p];
            let al = alpha[p] + wp.cross(a * st.qd[k]);
            let a_o = acc[p] + alpha[p].cross(rp) + wp.cross(wp.cross(rp));
            let r = st.com[c] - o;
            alpha[c] = al;
            acc[c] = a_o + al.cross(r) + w.cross(w.cross(r));
        }
        for b in 1..nb {
            let i_w = st.inertia[b];
            let w = st.angvel[b];
            wrench[b] = (
                self.bodies[b].mass * (acc[b] - self.gravity),
                i_w * alpha[b] + w.cross(i_w * w),
            );
        }
        for (k, out) in out.iter_mut().enumerate().take(n) {
            let o = st.origin[k];
            let mut moment = Vector::ZERO;
            for (b, &(f, t)) in wrench.iter().enumerate().take(nb).skip(1) {
                if self.is_distal(b, k) {
                    moment += (st.com[b] - o).cross(f) + t;
                }
            }
            *out = st.axis[k].dot(moment);
        }
    }

    /// Generalized force (N*m per joint) of a force `f` (N, world) at the world point `p`
    /// of body `body`, added to `tau`.
    pub fn add_point_force(
        &self,
        st: &TreeState,
        body: usize,
        p: Vector,
        f: Vector,
        tau: &mut [f64],
    ) {
        for (k, t) in tau.iter_mut().enumerate().take(self.joints.len()) {
            if self.is_distal(body, k) {
                *t += st.axis[k].dot((p - st.origin[k]).cross(f));
            }
        }
    }

    /// Kinetic energy `q'^T M q' / 2` from the body states, J.
    pub fn kinetic_energy(&self, st: &TreeState) -> f64 {
        (1..self.bodies.len())
            .map(|b| {
                let (v, w) = (st.linvel[b], st.angvel[b]);
                0.5 * self.bodies[b].mass * v.dot(v) + 0.5 * w.dot(st.inertia[b] * w)
            })
            .sum()
    }

    /// Gravitational potential energy of the moving bodies, J, referred to the world origin.
    pub fn potential_energy(&self, st: &TreeState) -> f64 {
        (1..self.bodies.len())
            .map(|b| -self.bodies[b].mass * self.gravity.dot(st.com[b]))
            .sum()
    }
}

/// `v` as `n` copies of `value`, reusing its allocation (the state is refilled every call).
fn refill<T: Clone>(v: &mut Vec<T>, n: usize, value: T) {
    v.clear();
    v.resize(n, value);
}
