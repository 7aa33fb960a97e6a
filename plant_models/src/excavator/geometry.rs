//! A cylinder's two pins about the one joint it spans: its length as a function of the
//! angle, the lever `J = dl/dq`, and the joint range its stroke gives (checked against the
//! URDF's limits at build). `plant_models/docs/excavator.md` ("Joint limits from the
//! strokes") derives the formulas.

use crate::config::ConfigError;
use crate::multibody::{Frame, MultibodyModel, TreeState};

use super::CylinderSpec;

/// How far (rad) the URDF limits may differ from those the strokes give.
pub const LIMIT_TOLERANCE: f64 = 1e-3;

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

pub(super) fn geometry(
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

/// Pin distance `l` (m), axis `u`, pins and `J = dl/dq` of a cylinder's joint at `st`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Kin {
    pub(super) l: f64,
    pub(super) jac: f64,
}

pub(super) fn cylinder_kin(geo: &CylinderGeometry, st: &TreeState, rod_distal: bool) -> Kin {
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
