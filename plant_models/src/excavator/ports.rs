//! The declared ports (the cylinders', the joint angles, soil and collisions, in that order)
//! and the output slice written after every step in the same order.

use crate::config::ConfigError;
use crate::hydraulics::ports::{cylinder_inputs, cylinder_outputs};
use crate::multibody::MultibodyModel;
use crate::plant::{DuplicatePort, PortSpec, Unit};

use super::{Cyl, Excavator, ExcavatorParams};

/// The ports of a plant with `cyls` (in joint order) on `model`.
pub(super) fn port_spec(
    cyls: &[Cyl],
    params: &ExcavatorParams,
    model: &MultibodyModel,
) -> Result<PortSpec, ConfigError> {
    let mut spec = PortSpec::new();
    let dup = |e: DuplicatePort| ConfigError::in_parameters("cylinders", e.to_string());
    for c in cyls {
        let n = &c.geo.name;
        let lim = params.cylinders[n].amplifier.input_limit;
        let what = "extra force between the pins, + pushes the rod in";
        spec = cylinder_inputs(spec, n, lim, what).map_err(dup)?;
    }
    for c in cyls {
        let what = "force the rod transmits to its pin, + compressive";
        spec = cylinder_outputs(spec, &c.geo.name, c.geo.stroke, what).map_err(dup)?;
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
    Ok(spec)
}

impl Excavator {
    pub(super) fn update_outputs(&mut self) {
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
