//! From parameters and URDF text to a plant: the model with the payload, each cylinder's
//! geometry checked against its joint's URDF limits, the ports, the soil edge, the
//! collision pairs. Every error names the file and the field.

use std::path::{Path, PathBuf};

use rapier3d_f64::math::Vector;
use rapier3d_f64::prelude::MassProperties;

use crate::config::{ConfigError, FieldError, ParamDoc};
use crate::faults::HydraulicFaults;
use crate::hydraulics::{Actuator, RodForce, Supply};
use crate::multibody::{MultibodyModel, MultibodyWorld, TreeDynamics, WorldOptions};
use crate::plant::Plant;
use crate::soil::SoilModel;
use crate::solver::Ros2Workspace;

use super::contact::{SoilState, collision_pairs};
use super::equations::Scratch;
use super::geometry::{CylinderGeometry, LIMIT_TOLERANCE, geometry};
use super::ports::port_spec;
use super::{Cyl, Excavator, ExcavatorParams};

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
        params
            .validate()
            .map_err(|e| ConfigError::in_parameters(e.field, e.message))?;
        Self::build(
            params,
            urdf_file,
            urdf_text,
            &|field: &str, message: String| ConfigError::in_parameters(field, message),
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
                act: Actuator::new(&params.cylinders[&geo.name].actuator),
                geo,
                force: RodForce::default(),
                x: 0.0,
                v: 0.0,
            })
            .collect();

        let spec = port_spec(&cyls, &params, &model)?;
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
        let faults = HydraulicFaults::new(cyls.iter().map(|c| c.geo.name.as_str()));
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
            faults,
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
}
