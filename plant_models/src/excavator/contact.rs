//! What the bodies meet: the soil force on the cutting edge (explicit over a sub-step,
//! capped so that it cannot chatter about standstill) and collision events between shapes
//! and with the ground (information only: no contact force acts).

use parry3d_f64::bounding_volume::BoundingVolume;
use parry3d_f64::query::contact;
use rapier3d_f64::math::Vector;

use crate::multibody::MultibodyModel;
use crate::soil::depth_below;
use crate::solver::{lu_factor, lu_solve};

use super::Excavator;
use super::equations::oil_stiffness;
use super::geometry::cylinder_kin;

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
pub(super) struct CollisionPair {
    pub(super) a: usize,
    pub(super) b: Option<usize>,
    pub(super) active: bool,
}

/// The pairs to watch: every shape on a moving body against the ground, and every two
/// shapes on bodies that no joint connects directly (a body and its joint's parent always
/// touch at the pin).
pub(super) fn collision_pairs(model: &MultibodyModel) -> Vec<CollisionPair> {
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

impl Excavator {
    /// The soil force on the cutting edge for the coming sub-step (explicit: from the state
    /// at the sub-step's start), as generalized forces in `tau_soil`, and records it. See
    /// [`crate::soil`].
    pub(super) fn apply_soil(&mut self, h: f64) {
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
    pub(super) fn account_soil(&mut self, h: f64) {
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
    pub(super) fn detect_collisions(&mut self) {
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
}
