//! URDF (urdf-rs 0.9 types) -> a validated tree of rigid bodies and movable joints.
//!
//! Fixed joints (and the movable joints a parameter file lists as fixed) are merged: the
//! child link becomes a frame of its parent's body and its inertia is added to that body.
//! This is how the cylinder pins (massless fixed child links) become points on the boom,
//! the arm and the bucket, and how a locked swing joint makes the upper structure part of
//! the (fixed) base. What remains is one body per movable joint plus the root.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::FRAC_PI_2;

use rapier3d_f64::math::{Matrix, Pose, Rotation, Vector};
use rapier3d_f64::prelude::{MassProperties, SharedShape};

use crate::config::ConfigError;

/// Where an element of a URDF is, for error messages.
#[derive(Debug, Clone)]
pub struct UrdfSource {
    /// The file as given (or `<embedded excavator.urdf>`).
    pub file: String,
    /// The text, to find the line of an element.
    pub text: String,
}

impl UrdfSource {
    /// 1-based line of `<tag ... name="name"`, if found.
    pub fn line_of(&self, tag: &str, name: &str) -> Option<usize> {
        let open = format!("<{tag}");
        let mut start = 0;
        while let Some(i) = self.text[start..].find(&open) {
            let at = start + i;
            let end = self.text[at..]
                .find('>')
                .map_or(self.text.len(), |e| at + e);
            let head = &self.text[at..end];
            if head.contains(&format!("name=\"{name}\""))
                || head.contains(&format!("name='{name}'"))
            {
                return Some(self.text[..at].bytes().filter(|&b| b == b'\n').count() + 1);
            }
            start = at + open.len();
        }
        None
    }

    /// An error in element `<tag name="name">`, at `field` (e.g. `inertial.mass`).
    pub fn error(
        &self,
        tag: &str,
        name: &str,
        field: &str,
        message: impl Into<String>,
    ) -> ConfigError {
        let mut f = format!("{tag}[{name}]");
        if !field.is_empty() {
            f.push('.');
            f.push_str(field);
        }
        ConfigError {
            file: self.file.clone(),
            line: self.line_of(tag, name),
            field: f,
            message: message.into(),
        }
    }

    /// A document-level error (XML syntax, no root).
    pub fn doc_error(&self, message: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.file.clone(),
            line: None,
            field: String::new(),
            message: message.into(),
        }
    }
}

/// One rigid body: a movable link with the fixed links merged into it.
#[derive(Debug, Clone)]
pub struct BodySpec {
    /// The URDF link that defines the body frame.
    pub name: String,
    /// Mass properties in the body frame (merged links included).
    pub mass: MassProperties,
    /// The links merged into this body (the first is `name`).
    pub links: Vec<String>,
}

/// One movable (revolute) joint between two bodies.
#[derive(Debug, Clone)]
pub struct JointSpec {
    /// URDF joint name.
    pub name: String,
    /// Parent body index.
    pub parent: usize,
    /// Child body index (the child link is the body frame).
    pub child: usize,
    /// Joint frame in the parent body: URDF origin, rotated so that local X is the axis.
    pub frame1: Pose,
    /// Joint frame in the child body (rotation only: X is the axis).
    pub frame2: Pose,
    /// Unit axis in the child link frame (URDF `<axis>`).
    pub axis: Vector,
    /// `[lower, upper]`, rad; `None` for `continuous`.
    pub limits: Option<[f64; 2]>,
}

/// A link frame: on which body, where.
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    /// Body index.
    pub body: usize,
    /// Link frame in the body frame.
    pub pose: Pose,
}

/// One URDF `<collision>` element as a parry3d shape on a body.
#[derive(Clone)]
pub struct CollisionShape {
    /// The URDF link it belongs to.
    pub link: String,
    /// The body the link is merged into.
    pub body: usize,
    /// Shape frame in the body frame (the URDF collision origin; a cylinder is turned so
    /// that its URDF z axis becomes parry's y axis).
    pub pose: Pose,
    /// The shape (box, cylinder, sphere or capsule).
    pub shape: SharedShape,
}

impl std::fmt::Debug for CollisionShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CollisionShape")
            .field("link", &self.link)
            .field("body", &self.body)
            .field("shape", &self.shape.shape_type())
            .finish_non_exhaustive()
    }
}

/// The validated tree. Bodies are in depth-first order from the root (index 0); every
/// joint's parent comes before its child.
#[derive(Debug, Clone)]
pub struct MultibodyModel {
    /// The URDF robot name.
    pub name: String,
    /// Bodies, root first.
    pub bodies: Vec<BodySpec>,
    /// Movable joints; joint `j` moves body `joints[j].child`.
    pub joints: Vec<JointSpec>,
    /// Every URDF link's frame.
    pub frames: BTreeMap<String, Frame>,
    /// The joint that moves each body (`None` for the root).
    pub body_joint: Vec<Option<usize>>,
    /// Every link's collision geometry, in URDF order per link.
    pub collisions: Vec<CollisionShape>,
    /// The source, for error messages.
    pub source: UrdfSource,
}

fn pose_of(o: &urdf_rs::Pose) -> Pose {
    let [x, y, z] = o.xyz.0;
    let [r, p, yaw] = o.rpy.0;
    // URDF: fixed-axis roll about x, then pitch about y, then yaw about z = Rz * Ry * Rx.
    let rot = Rotation::from_rotation_z(yaw)
        * Rotation::from_rotation_y(p)
        * Rotation::from_rotation_x(r);
    Pose::from_parts(Vector::new(x, y, z), rot)
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl MultibodyModel {
    /// Parses and validates URDF text. `fixed_joints` are movable joints to treat as fixed.
    pub fn from_urdf_text(
        file: &str,
        text: &str,
        fixed_joints: &[String],
    ) -> Result<Self, ConfigError> {
        let source = UrdfSource {
            file: file.to_owned(),
            text: text.to_owned(),
        };
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| source.doc_error(format!("not a valid URDF: {e}")))?;
        Self::from_robot(&robot, source, fixed_joints)
    }

    /// Validates a parsed robot. See the [module docs](self).
    pub fn from_robot(
        robot: &urdf_rs::Robot,
        source: UrdfSource,
        fixed_joints: &[String],
    ) -> Result<Self, ConfigError> {
        let mut links = BTreeMap::new();
        for l in &robot.links {
            if links.insert(l.name.as_str(), l).is_some() {
                return Err(source.error("link", &l.name, "", "duplicate link name"));
            }
            let i = &l.inertial;
            if !i.mass.value.is_finite() || i.mass.value < 0.0 {
                return Err(source.error(
                    "link",
                    &l.name,
                    "inertial.mass",
                    format!("must be a finite number >= 0, got {}", i.mass.value),
                ));
            }
            let t = &i.inertia;
            let diag = [t.ixx, t.iyy, t.izz];
            let all = [t.ixx, t.iyy, t.izz, t.ixy, t.ixz, t.iyz];
            if all.iter().any(|x| !x.is_finite()) || diag.iter().any(|&d| d < 0.0) {
                return Err(source.error(
                    "link",
                    &l.name,
                    "inertial.inertia",
                    format!(
                        "diagonal must be finite and >= 0, got ixx {} iyy {} izz {}",
                        t.ixx, t.iyy, t.izz
                    ),
                ));
            }
            let tol = 1e-9 * (t.ixx + t.iyy + t.izz);
            if t.ixx + t.iyy < t.izz - tol
                || t.iyy + t.izz < t.ixx - tol
                || t.izz + t.ixx < t.iyy - tol
            {
                return Err(source.error(
                    "link",
                    &l.name,
                    "inertial.inertia",
                    "violates the triangle inequality (ixx + iyy >= izz, ...): not a physical inertia",
                ));
            }
            if !finite3(&i.origin.xyz.0) || !finite3(&i.origin.rpy.0) {
                return Err(source.error("link", &l.name, "inertial.origin", "must be finite"));
            }
        }
        let link_names = || links.keys().copied().collect::<Vec<_>>().join(", ");
        let mut joint_names = BTreeSet::new();
        let mut parent_of: BTreeMap<&str, &urdf_rs::Joint> = BTreeMap::new();
        let mut children: BTreeMap<&str, Vec<&urdf_rs::Joint>> = BTreeMap::new();
        for j in &robot.joints {
            if !joint_names.insert(j.name.as_str()) {
                return Err(source.error("joint", &j.name, "", "duplicate joint name"));
            }
            for (field, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !links.contains_key(link.as_str()) {
                    return Err(source.error(
                        "joint",
                        &j.name,
                        field,
                        format!("link `{link}` does not exist; links: {}", link_names()),
                    ));
                }
            }
            if parent_of.insert(j.child.link.as_str(), j).is_some() {
                return Err(source.error(
                    "joint",
                    &j.name,
                    "child",
                    format!("link `{}` is the child of two joints", j.child.link),
                ));
            }
            children.entry(j.parent.link.as_str()).or_default().push(j);
            if !finite3(&j.origin.xyz.0) || !finite3(&j.origin.rpy.0) {
                return Err(source.error("joint", &j.name, "origin", "must be finite"));
            }
        }
        for f in fixed_joints {
            if !joint_names.contains(f.as_str()) {
                return Err(ConfigError::in_parameters(
                    "mechanics.fixed_joints",
                    format!("joint `{f}` does not exist in {}", source.file),
                ));
            }
        }
        let roots: Vec<&str> = links
            .keys()
            .copied()
            .filter(|l| !parent_of.contains_key(l))
            .collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => return Err(source.doc_error("no root link: the joints form a loop")),
            many => {
                return Err(source.doc_error(format!(
                    "{} root links ({}): every link but one must be the child of a joint",
                    many.len(),
                    many.join(", ")
                )));
            }
        };

        let mut model = MultibodyModel {
            name: robot.name.clone(),
            bodies: Vec::new(),
            joints: Vec::new(),
            frames: BTreeMap::new(),
            body_joint: Vec::new(),
            collisions: Vec::new(),
            source: source.clone(),
        };
        model.add_body(root, None);
        // depth-first walk
        let mut stack = vec![root];
        let mut seen = BTreeSet::new();
        while let Some(link) = stack.pop() {
            if !seen.insert(link) {
                return Err(source.error(
                    "link",
                    link,
                    "",
                    "reached twice: the joints form a loop",
                ));
            }
            let Some(kids) = children.get(link) else {
                continue;
            };
            let here = model.frames[link];
            for j in kids.iter().rev() {
                let child = j.child.link.as_str();
                let origin = pose_of(&j.origin);
                let movable = !matches!(j.joint_type, urdf_rs::JointType::Fixed)
                    && !fixed_joints.iter().any(|f| f == &j.name);
                if !movable {
                    let pose = here.pose * origin;
                    model.frames.insert(
                        child.to_owned(),
                        Frame {
                            body: here.body,
                            pose,
                        },
                    );
                    model.bodies[here.body].links.push(child.to_owned());
                } else {
                    let limits = match j.joint_type {
                        urdf_rs::JointType::Revolute => {
                            let (lo, hi) = (j.limit.lower, j.limit.upper);
                            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                                return Err(source.error(
                                    "joint",
                                    &j.name,
                                    "limit",
                                    format!("need finite lower < upper, got {lo} .. {hi}"),
                                ));
                            }
                            Some([lo, hi])
                        }
                        urdf_rs::JointType::Continuous => None,
                        ref t => {
                            return Err(source.error(
                                "joint",
                                &j.name,
                                "type",
                                format!(
                                    "{t:?} joints are not supported (revolute, continuous and fixed are)"
                                ),
                            ));
                        }
                    };
                    let a = j.axis.xyz.0;
                    let axis = Vector::new(a[0], a[1], a[2]);
                    if !finite3(&a) || axis.length() < 1e-9 {
                        return Err(source.error(
                            "joint",
                            &j.name,
                            "axis",
                            format!("must be a finite non-zero vector, got {a:?}"),
                        ));
                    }
                    let axis = axis.normalize();
                    let align = Pose::from_rotation(Rotation::from_rotation_arc(Vector::X, axis));
                    let body = model.add_body(child, Some(model.joints.len()));
                    model.joints.push(JointSpec {
                        name: j.name.clone(),
                        parent: here.body,
                        child: body,
                        frame1: here.pose * origin * align,
                        frame2: align,
                        axis,
                        limits,
                    });
                }
                stack.push(child);
            }
        }
        // mass properties, now that every link has its frame
        for (name, frame) in &model.frames {
            let l = links[name.as_str()];
            let m = l.inertial.mass.value;
            if m == 0.0 {
                continue;
            }
            let t = &l.inertial.inertia;
            let inertia = Matrix::from_cols(
                Vector::new(t.ixx, t.ixy, t.ixz),
                Vector::new(t.ixy, t.iyy, t.iyz),
                Vector::new(t.ixz, t.iyz, t.izz),
            );
            let io = pose_of(&l.inertial.origin);
            let local = MassProperties::with_inertia_matrix(Vector::ZERO, m, inertia)
                .transform_by(&(frame.pose * io));
            let b = &mut model.bodies[frame.body];
            b.mass += local;
        }
        // collision geometry
        for l in &robot.links {
            let frame = model.frames[l.name.as_str()];
            for c in &l.collision {
                let bad = |m: String| source.error("link", &l.name, "collision.geometry", m);
                let positive = |what: &str, v: f64| {
                    if v.is_finite() && v > 0.0 {
                        Ok(v)
                    } else {
                        Err(bad(format!("{what} must be > 0, got {v}")))
                    }
                };
                if !finite3(&c.origin.xyz.0) || !finite3(&c.origin.rpy.0) {
                    return Err(source.error(
                        "link",
                        &l.name,
                        "collision.origin",
                        "must be finite",
                    ));
                }
                let mut pose = frame.pose * pose_of(&c.origin);
                let shape = match &c.geometry {
                    urdf_rs::Geometry::Box { size } => {
                        let [a, b, h] = size.0;
                        SharedShape::cuboid(
                            positive("box size x", a)? / 2.0,
                            positive("box size y", b)? / 2.0,
                            positive("box size z", h)? / 2.0,
                        )
                    }
                    urdf_rs::Geometry::Sphere { radius } => {
                        SharedShape::ball(positive("sphere radius", *radius)?)
                    }
                    urdf_rs::Geometry::Cylinder { radius, length } => {
                        // URDF cylinders lie along z, parry's along y
                        pose *= Pose::from_rotation(Rotation::from_rotation_x(FRAC_PI_2));
                        SharedShape::cylinder(
                            positive("cylinder length", *length)? / 2.0,
                            positive("cylinder radius", *radius)?,
                        )
                    }
                    urdf_rs::Geometry::Capsule { radius, length } => SharedShape::capsule_z(
                        positive("capsule length", *length)? / 2.0,
                        positive("capsule radius", *radius)?,
                    ),
                    urdf_rs::Geometry::Mesh { filename, .. } => {
                        return Err(bad(format!(
                            "mesh `{filename}` is not supported as collision geometry \
                             (box, cylinder, sphere, capsule are)"
                        )));
                    }
                };
                model.collisions.push(CollisionShape {
                    link: l.name.clone(),
                    body: frame.body,
                    pose,
                    shape,
                });
            }
        }
        for (i, b) in model.bodies.iter().enumerate() {
            if let Some(j) = model.body_joint[i]
                && b.mass.mass() <= 0.0
            {
                return Err(source.error(
                    "link",
                    &b.name,
                    "inertial.mass",
                    format!(
                        "the link moved by joint `{}` needs a mass > 0 (with its fixed children)",
                        model.joints[j].name
                    ),
                ));
            }
        }
        Ok(model)
    }

    fn add_body(&mut self, link: &str, joint: Option<usize>) -> usize {
        let i = self.bodies.len();
        self.bodies.push(BodySpec {
            name: link.to_owned(),
            mass: MassProperties::default(),
            links: vec![link.to_owned()],
        });
        self.body_joint.push(joint);
        self.frames.insert(
            link.to_owned(),
            Frame {
                body: i,
                pose: Pose::IDENTITY,
            },
        );
        i
    }

    /// Index of the movable joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Whether body `body` moves with joint `joint` (is the joint's child or below it).
    pub fn is_distal(&self, body: usize, joint: usize) -> bool {
        let mut b = body;
        while let Some(j) = self.body_joint[b] {
            if j == joint {
                return true;
            }
            b = self.joints[j].parent;
        }
        false
    }

    /// The single movable joint between bodies `a` and `b` when one is the other's parent.
    pub fn joint_between(&self, a: usize, b: usize) -> Option<usize> {
        self.joints
            .iter()
            .position(|j| (j.parent == a && j.child == b) || (j.parent == b && j.child == a))
    }
}
