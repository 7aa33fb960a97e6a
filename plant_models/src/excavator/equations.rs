//! The equations of motion of the coupled state `y = (q, q', e)`: `M(q) q'' = tau` from the
//! tree, the cylinders' forces mapped through their levers, the joint stops, and the
//! chambers' volume rates, with the Jacobian ROS2 needs. Why one state for bodies and oil:
//! `plant_models/docs/excavator.md` ("Coupling").

use crate::hydraulics::{Actuator, RodForce, Supply};
use crate::multibody::{TreeDynamics, TreeState};
use crate::solver::{Stage, lu_factor, lu_solve};

use super::Cyl;
use super::geometry::cylinder_kin;

/// `dF/dx` of the rod force when the rod moves with the valve's flows held: the chambers'
/// excess volumes change by `-A1 dx` and `+A2 dx`, so the oil springs `A_i^2 dp_i/de_i` add
/// to [`RodForce::df_dx`] (which holds the volumes fixed).
pub(super) fn oil_stiffness(act: &Actuator, f: &RodForce) -> f64 {
    let cyl = act.cylinder();
    f.df_dx - f.df_de[0] * cyl.cap_area() + f.df_de[1] * cyl.rod_area()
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
pub(super) struct Scratch {
    pub(super) st: TreeState,
    m: Vec<f64>,
    perm: Vec<usize>,
    tau: Vec<f64>,
    col: Vec<f64>,
}

/// What the right-hand side of one sub-step needs besides the state.
pub(super) struct Rhs<'a> {
    pub(super) dynamics: &'a TreeDynamics,
    pub(super) cyls: &'a [Cyl],
    pub(super) rod_distal: &'a [bool],
    pub(super) supply: Supply,
    pub(super) hydraulics: bool,
    /// Normalised spool of each cylinder at the sub-step's start and end.
    pub(super) spool: &'a [[f64; 2]],
    pub(super) f_ext: &'a [f64],
    /// Generalized forces held over the sub-step (the soil's), N*m.
    pub(super) tau_held: &'a [f64],
    pub(super) damping: f64,
    /// The widened joint limits, when enforced.
    pub(super) limits: &'a [Option<[f64; 2]>],
}

impl Rhs<'_> {
    /// `f(y)` of the coupled state `y = (q, q', e)` and, with `jac`, its approximate Jacobian
    /// (see the module docs, "Coupling").
    pub(super) fn eval(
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
