//! The robot's kinematic tree from its URDF (world pose of every link for given joint
//! positions), and each cylinder's joint angle for a rod position (to draw the reference
//! path of the bucket tip, which exists only as cylinder positions).
//!
//! A cylinder spans one revolute joint: its base pin is a fixed child link of the joint's
//! parent link, its rod pin one of the joint's child link (how the excavator's URDF and the
//! plant model them). With the pins at radii `r_p`, `r_c` from the joint axis, the angle
//! `phi0` between them at `q = 0` and the axial offset `dx` (the plant's own formula,
//! `plant_models/src/excavator/geometry.rs`):
//!
//! ```text
//! l(q)^2 = dx^2 + r_p^2 + r_c^2 - 2 r_p r_c cos(q + phi0)
//! q(l)   = s acos((dx^2 + r_p^2 + r_c^2 - l^2) / (2 r_p r_c)) - phi0
//! ```
//!
//! with `l = closed_length + x` and `s` the branch of the middle of the joint's limits.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use urdf_rs::{JointType, Robot};

use crate::Error;

/// One cylinder of the plant, as its parameter file names it.
#[derive(Debug, Clone, PartialEq)]
pub struct CylinderMount {
    /// Cylinder name (`boom`, `arm`, `bucket`): its `signals.csv` columns are `<name>_*`.
    pub name: String,
    /// URDF link of the base (cap-end) pin.
    pub base_pin: String,
    /// URDF link of the rod-eye pin.
    pub rod_pin: String,
    /// Pin-to-pin length fully retracted, m.
    pub closed_length: f64,
    /// Stroke, m.
    pub stroke: f64,
    /// Bore (piston diameter), m: the barrel's drawn size.
    pub bore: f64,
    /// Rod diameter, m.
    pub rod_diameter: f64,
}

/// How a link moves relative to its parent.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Fixed,
    Revolute(Unit<Vector3<f64>>),
    Prismatic(Unit<Vector3<f64>>),
}

/// A link of the tree.
#[derive(Debug, Clone)]
pub(crate) struct Link {
    pub(crate) name: String,
    parent: Option<usize>,
    /// The joint that attaches it to its parent (None for the root).
    pub(crate) joint: Option<String>,
    origin: Isometry3<f64>,
    motion: Motion,
    limits: [f64; 2],
}

/// The URDF's links in an order where parents come first.
#[derive(Debug, Clone)]
pub struct Tree {
    pub(crate) links: Vec<Link>,
    index: BTreeMap<String, usize>,
}

/// A URDF origin as an isometry (`rpy`: fixed-axis roll, pitch, yaw).
pub(crate) fn isometry(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [r, p, w] = pose.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, w),
    )
}

impl Tree {
    /// The tree of `robot`. Fails on a robot with no root or a cycle.
    pub fn new(robot: &Robot) -> Result<Tree, Error> {
        let parent_of: BTreeMap<&str, &urdf_rs::Joint> = robot
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|l| !parent_of.contains_key(l))
            .collect();
        let [root] = roots.as_slice() else {
            return Err(Error::Scene(format!(
                "URDF {:?}: {} root links, expected one",
                robot.name,
                roots.len()
            )));
        };
        let mut tree = Tree {
            links: Vec::new(),
            index: BTreeMap::new(),
        };
        let mut stack = vec![(root.to_string(), None::<&urdf_rs::Joint>)];
        while let Some((name, joint)) = stack.pop() {
            if tree.index.contains_key(&name) || tree.links.len() > robot.links.len() {
                return Err(Error::Scene(format!(
                    "URDF {:?}: link {name:?} is reached twice",
                    robot.name
                )));
            }
            let link = match joint {
                None => Link {
                    name: name.clone(),
                    parent: None,
                    joint: None,
                    origin: Isometry3::identity(),
                    motion: Motion::Fixed,
                    limits: [0.0; 2],
                },
                Some(j) => {
                    let axis = Unit::try_new(Vector3::from(j.axis.xyz.0), 1e-12)
                        .unwrap_or(Vector3::x_axis());
                    Link {
                        name: name.clone(),
                        parent: tree.index.get(&j.parent.link).copied(),
                        joint: Some(j.name.clone()),
                        origin: isometry(&j.origin),
                        motion: match j.joint_type {
                            JointType::Revolute | JointType::Continuous => Motion::Revolute(axis),
                            JointType::Prismatic => Motion::Prismatic(axis),
                            _ => Motion::Fixed,
                        },
                        limits: [j.limit.lower, j.limit.upper],
                    }
                }
            };
            tree.index.insert(name.clone(), tree.links.len());
            tree.links.push(link);
            for j in robot.joints.iter().filter(|j| j.parent.link == name) {
                stack.push((j.child.link.clone(), Some(j)));
            }
        }
        Ok(tree)
    }

    /// Index of a link.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// Per link (in [`Tree`] order): whether a joint `recorded` says moves it or one of its
    /// ancestors.
    pub fn moving(&self, recorded: impl Fn(&str) -> bool) -> Vec<bool> {
        let mut out: Vec<bool> = Vec::with_capacity(self.links.len());
        for link in &self.links {
            let own = link.motion != Motion::Fixed && link.joint.as_deref().is_some_and(&recorded);
            out.push(own || link.parent.is_some_and(|p| out[p]));
        }
        out
    }

    /// World pose of every link (in [`Tree`] order) with joint positions from `q` (by joint
    /// name; 0 for joints it does not know), into `out`.
    pub fn poses(&self, q: impl Fn(&str) -> Option<f64>, out: &mut Vec<Isometry3<f64>>) {
        out.clear();
        for link in &self.links {
            let value = link.joint.as_deref().and_then(&q).unwrap_or(0.0);
            let local = link.origin
                * match link.motion {
                    Motion::Fixed => Isometry3::identity(),
                    Motion::Revolute(axis) => Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(&axis, value),
                    ),
                    Motion::Prismatic(axis) => Isometry3::from_parts(
                        Translation3::from(axis.into_inner() * value),
                        UnitQuaternion::identity(),
                    ),
                };
            let pose = match link.parent {
                Some(p) => out[p] * local,
                None => local,
            };
            out.push(pose);
        }
    }
}

/// A cylinder resolved against the tree: its joint and both pins in the joint's frames.
#[derive(Debug, Clone)]
pub struct CylinderKinematics {
    /// The cylinder.
    pub mount: CylinderMount,
    /// The joint it drives.
    pub joint: String,
    /// Base and rod pin links (tree indices).
    pub pins: [usize; 2],
    r_p: f64,
    r_c: f64,
    dx: f64,
    phi0: f64,
    branch: f64,
}

impl CylinderKinematics {
    /// Resolves `mount` in `tree`: both pins must be fixed children, of a revolute joint's
    /// parent and child link.
    pub fn new(tree: &Tree, mount: &CylinderMount) -> Result<Self, Error> {
        let pin = |name: &str| -> Result<(usize, usize), Error> {
            let i = tree.link(name).ok_or_else(|| {
                Error::Scene(format!("cylinder {}: no URDF link {name:?}", mount.name))
            })?;
            let l = &tree.links[i];
            match (l.motion, l.parent) {
                (Motion::Fixed, Some(p)) => Ok((i, p)),
                _ => Err(Error::Scene(format!(
                    "cylinder {}: pin {name:?} is not a fixed child link",
                    mount.name
                ))),
            }
        };
        let (base, base_link) = pin(&mount.base_pin)?;
        let (rod, rod_link) = pin(&mount.rod_pin)?;
        let joint_link = &tree.links[rod_link];
        let (Motion::Revolute(axis), Some(parent)) = (joint_link.motion, joint_link.parent) else {
            return Err(Error::Scene(format!(
                "cylinder {}: the rod pin's link {:?} is not on a revolute joint",
                mount.name, joint_link.name
            )));
        };
        if parent != base_link {
            return Err(Error::Scene(format!(
                "cylinder {}: the pins are not on the two sides of one joint",
                mount.name
            )));
        }
        // In the joint frame at q = 0: the base pin (parent side) and the rod pin (child).
        let base_in_parent = Point3::from(tree.links[base].origin.translation.vector);
        let d: Point3<f64> = joint_link.origin.inverse() * base_in_parent;
        let r = Point3::from(tree.links[rod].origin.translation.vector);
        let a = axis.into_inner();
        let perp = |v: Vector3<f64>| v - a * a.dot(&v);
        let (dp, rp) = (perp(d.coords), perp(r.coords));
        let phi0 = a.dot(&dp.cross(&rp)).atan2(dp.dot(&rp));
        let mid = 0.5 * (joint_link.limits[0] + joint_link.limits[1]);
        let wrapped = (mid + phi0 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        Ok(Self {
            mount: mount.clone(),
            joint: joint_link.joint.clone().unwrap_or_default(),
            pins: [base, rod],
            r_p: dp.norm(),
            r_c: rp.norm(),
            dx: a.dot(&(r.coords - d.coords)),
            phi0,
            branch: if wrapped < 0.0 { -1.0 } else { 1.0 },
        })
    }

    /// Joint angle at rod position `x` (0 = retracted), rad, clamped to the reachable range.
    pub fn joint_angle(&self, x: f64) -> f64 {
        let l = self.mount.closed_length + x;
        let cos = (self.dx * self.dx + self.r_p * self.r_p + self.r_c * self.r_c - l * l)
            / (2.0 * self.r_p * self.r_c);
        self.branch * cos.clamp(-1.0, 1.0).acos() - self.phi0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> Robot {
        urdf_rs::read_from_string(excavator_urdf::URDF).unwrap()
    }

    fn mount(name: &str) -> CylinderMount {
        CylinderMount {
            name: name.into(),
            base_pin: format!("{name}_cyl_base_pin"),
            rod_pin: format!("{name}_cyl_rod_pin"),
            closed_length: 1.0,
            stroke: 0.4,
            bore: 0.063,
            rod_diameter: 0.03,
        }
    }

    #[test]
    fn the_tree_puts_parents_first_and_composes_the_urdf_origins() {
        let r = robot();
        let tree = Tree::new(&r).unwrap();
        assert_eq!(tree.links.len(), r.links.len());
        for (i, l) in tree.links.iter().enumerate() {
            assert!(
                l.parent.is_none_or(|p| p < i),
                "{} before its parent",
                l.name
            );
        }
        // At q = 0 a link's world position is the sum of the joint origins down to it when
        // no origin rotates (true of this URDF's chain to the bucket tip).
        let mut poses = Vec::new();
        tree.poses(|_| None, &mut poses);
        let origin = |joint: &str| {
            Vector3::from(
                r.joints
                    .iter()
                    .find(|j| j.name == joint)
                    .unwrap()
                    .origin
                    .xyz
                    .0,
            )
        };
        let chain = [
            "swing_joint",
            "boom_joint",
            "arm_joint",
            "bucket_joint",
            "bucket_tip_joint",
        ];
        if r.joints
            .iter()
            .filter(|j| chain.contains(&j.name.as_str()))
            .all(|j| j.origin.rpy.0 == [0.0; 3])
        {
            let hand: Vector3<f64> = chain.iter().map(|j| origin(j)).sum();
            let tip = poses[tree.link("bucket_tip").unwrap()].translation.vector;
            assert!((tip - hand).norm() < 1e-12, "{tip} vs {hand}");
        }
        // Turning the boom moves the tip, not the base.
        let mut turned = Vec::new();
        tree.poses(|j| (j == "boom_joint").then_some(0.3), &mut turned);
        let [base, tip] = ["base_link", "bucket_tip"].map(|l| tree.link(l).unwrap());
        assert_eq!(turned[base], poses[base]);
        assert!((turned[tip].translation.vector - poses[tip].translation.vector).norm() > 0.1);
        assert!(tree.moving(|j| j == "arm_joint")[tip]);
        assert!(!tree.moving(|j| j == "arm_joint")[tree.link("boom").unwrap()]);
    }

    #[test]
    fn joint_angle_inverts_the_pin_distance_over_the_joint_range() {
        let r = robot();
        let tree = Tree::new(&r).unwrap();
        for name in ["boom", "arm", "bucket"] {
            let m = mount(name);
            let c = CylinderKinematics::new(&tree, &m).unwrap();
            let joint = r.joints.iter().find(|j| j.name == c.joint).unwrap();
            let (lo, hi) = (joint.limit.lower, joint.limit.upper);
            let mut poses = Vec::new();
            for i in 0..=20 {
                let q = lo + (hi - lo) * f64::from(i) / 20.0;
                tree.poses(|j| (j == c.joint).then_some(q), &mut poses);
                let l = (poses[c.pins[1]].translation.vector - poses[c.pins[0]].translation.vector)
                    .norm();
                let back = c.joint_angle(l - m.closed_length);
                assert!((back - q).abs() < 1e-9, "{name}: q {q} -> l {l} -> {back}");
            }
        }
    }

    #[test]
    fn a_pin_that_is_not_there_or_not_across_one_joint_is_an_error() {
        let tree = Tree::new(&robot()).unwrap();
        let e = CylinderKinematics::new(
            &tree,
            &CylinderMount {
                rod_pin: "nope".into(),
                ..mount("arm")
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("\"nope\""), "{e}");
        let e = CylinderKinematics::new(
            &tree,
            &CylinderMount {
                base_pin: "boom_cyl_base_pin".into(),
                ..mount("bucket")
            },
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("not on the two sides of one joint"),
            "{e}"
        );
    }
}
