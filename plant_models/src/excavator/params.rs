//! The parameter file's tables (`fixtures/plants/excavator.toml`): the machine around the
//! URDF, one `[cylinders.NAME]` table per cylinder merged onto the built-in one, so that a
//! variant file names only what it changes.

use std::collections::BTreeMap;

use serde::{Deserialize, Deserializer, Serialize};

use crate::bench_cylinder::SolverParams;
use crate::config::{FieldError, Validator, embeds_sections, merge};
use crate::hydraulics::{ActuatorParams, CylinderParams, FrictionParams, SupplyParams};
use crate::soil::{GroundParams, SoilParams};

/// All parameters. See the [module docs](super) and `fixtures/plants/excavator.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExcavatorParams {
    /// URDF file, relative to the parameter file's directory; absent: the embedded
    /// `excavator_urdf/excavator.urdf`.
    pub urdf: Option<String>,
    /// Seed of the sensor-noise generators.
    pub seed: u64,
    /// Gravity in the world (= base) frame, m/s^2.
    pub gravity: [f64; 3],
    /// Supply (shared by all valves).
    pub supply: SupplyParams,
    /// Mechanics options.
    pub mechanics: MechanicsParams,
    /// Payload in the bucket.
    pub payload: PayloadParams,
    /// The cylinders by name. Each `[cylinders.NAME]` table is merged onto the built-in
    /// cylinder of that name (`boom`, `arm`, `bucket`), if any; `enabled = false` removes one.
    #[serde(deserialize_with = "merge_cylinders")]
    pub cylinders: BTreeMap<String, CylinderSpec>,
    /// Initial state.
    pub initial: InitialParams,
    /// Integration.
    pub solver: SolverParams,
    /// The ground surface and the digging zone.
    pub ground: GroundParams,
    /// Soil resistance on the bucket's cutting edge.
    pub soil: SoilParams,
    /// Collision events.
    pub collisions: CollisionParams,
}

/// `[collisions]`: which collision events the plant reports (no contact forces).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollisionParams {
    /// Query the collision geometry at the end of every step.
    pub enabled: bool,
}

impl Default for CollisionParams {
    fn default() -> Self {
        Self { enabled: true }
    }
}

/// `[mechanics]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MechanicsParams {
    /// The cylinders push (false: the bodies move under gravity and the external forces only).
    pub hydraulics: bool,
    /// Stiff joint stops at the URDF joint limits (widened by `limit_margin`).
    pub joint_limits: bool,
    /// Widening of the joint limits, rad.
    pub limit_margin: f64,
    /// Viscous damping at each movable joint, N*m*s/rad (pin friction; the seals' is in the cylinders).
    pub joint_damping: f64,
    /// Movable URDF joints held fixed (merged into their parent).
    pub fixed_joints: Vec<String>,
}

impl Default for MechanicsParams {
    fn default() -> Self {
        Self {
            hydraulics: true,
            joint_limits: true,
            limit_margin: 0.02,
            joint_damping: 0.0,
            fixed_joints: vec!["swing_joint".to_owned()],
        }
    }
}

/// `[payload]`: a point mass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PayloadParams {
    /// Mass, kg.
    pub mass: f64,
    /// The link it is in.
    pub link: String,
    /// Position in that link's frame, m.
    pub position: [f64; 3],
}

impl Default for PayloadParams {
    fn default() -> Self {
        Self {
            mass: 0.0,
            link: "bucket".to_owned(),
            position: [0.3, 0.0, -0.1],
        }
    }
}

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialParams {
    /// Mean chamber pressure at reset, Pa; absent: `(Ps + Pr)/2`.
    pub pressure_level: Option<f64>,
}

/// One cylinder (`[cylinders.NAME]`): attachment and hydraulics.
///
/// The actuator's sections (`valve`, `cylinder`, ...) are sub-tables of the cylinder's table,
/// so the struct carries them as one [`ActuatorParams`] at its own level
/// ([`EmbedsSections`](crate::config::EmbedsSections)) and derefs to it, as
/// `BenchCylinderParams` does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(remote = "Self", deny_unknown_fields)]
pub struct CylinderSpec {
    /// Set to false to remove a built-in cylinder.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// URDF link of the base (cap-end) pin.
    pub base_pin: String,
    /// URDF link of the rod-eye pin.
    pub rod_pin: String,
    /// Pin-to-pin length minus the stroke at full retraction, m (so the closed length is
    /// `dead_length + stroke`).
    pub dead_length: f64,
    /// Rod position at reset, m (0 = retracted).
    pub initial_position: f64,
    /// Amplifier, valve, cylinder (bore, rod, stroke, volumes, stops), seal friction, port
    /// reliefs and make-up valves; each sub-table optional.
    #[serde(flatten, skip_deserializing)]
    pub actuator: ActuatorParams,
}

fn yes() -> bool {
    true
}

impl CylinderSpec {
    /// A copy of the actuator's parameters ([`Self::actuator`]).
    pub fn actuator(&self) -> ActuatorParams {
        self.actuator.clone()
    }
}

embeds_sections!(CylinderSpec {
    "enabled", "base_pin", "rod_pin", "dead_length", "initial_position";
    actuator: ActuatorParams;
});

/// The built-in cylinders (`fixtures/plants/excavator.toml` writes them out; the sources are
/// in `excavator_urdf/README.md`).
pub fn default_cylinders() -> BTreeMap<String, CylinderSpec> {
    let spec =
        |base: &str, rod: &str, dead: f64, x0: f64, cyl: CylinderParams, fr: FrictionParams| {
            CylinderSpec {
                enabled: true,
                base_pin: base.to_owned(),
                rod_pin: rod.to_owned(),
                dead_length: dead,
                initial_position: x0,
                actuator: ActuatorParams {
                    cylinder: cyl,
                    friction: fr,
                    ..ActuatorParams::default()
                },
            }
        };
    let seals = |coulomb: f64, stat: f64| FrictionParams {
        coulomb,
        static_: stat,
        viscous: 3000.0,
        ..FrictionParams::default()
    };
    let mut m = BTreeMap::new();
    m.insert(
        "boom".to_owned(),
        spec(
            "boom_cyl_base_pin",
            "boom_cyl_rod_pin",
            0.32,
            0.26,
            CylinderParams {
                piston_diameter: 0.080,
                rod_diameter: 0.045,
                stroke: 0.52,
                ..CylinderParams::default()
            },
            seals(650.0, 970.0),
        ),
    );
    m.insert(
        "arm".to_owned(),
        spec(
            "arm_cyl_base_pin",
            "arm_cyl_rod_pin",
            0.31,
            0.29,
            CylinderParams {
                piston_diameter: 0.070,
                rod_diameter: 0.040,
                stroke: 0.58,
                ..CylinderParams::default()
            },
            seals(500.0, 740.0),
        ),
    );
    m.insert(
        "bucket".to_owned(),
        spec(
            "bucket_cyl_base_pin",
            "bucket_cyl_rod_pin",
            0.27,
            0.20,
            CylinderParams::default(),
            seals(400.0, 600.0),
        ),
    );
    m
}

fn merge_cylinders<'de, D: Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, CylinderSpec>, D::Error> {
    use serde::de::Error;
    let given: BTreeMap<String, toml::Table> = BTreeMap::deserialize(d)?;
    let mut out = default_cylinders();
    for (name, table) in given {
        let mut base = match out.get(&name) {
            Some(spec) => toml::Table::try_from(spec).map_err(D::Error::custom)?,
            None => toml::Table::new(),
        };
        merge(&mut base, table);
        let spec = <CylinderSpec as Deserialize>::deserialize(toml::Value::Table(base))
            .map_err(|e| D::Error::custom(format!("cylinders.{name}: {}", e.message())))?;
        out.insert(name, spec);
    }
    Ok(out)
}

impl Default for ExcavatorParams {
    fn default() -> Self {
        Self {
            urdf: None,
            seed: 0,
            gravity: [0.0, 0.0, -9.81],
            supply: SupplyParams::default(),
            mechanics: MechanicsParams::default(),
            payload: PayloadParams::default(),
            cylinders: default_cylinders(),
            initial: InitialParams::default(),
            solver: SolverParams::default(),
            ground: GroundParams::default(),
            soil: SoilParams::default(),
            collisions: CollisionParams::default(),
        }
    }
}

impl ExcavatorParams {
    /// Checks the fields that need no URDF.
    pub fn validate(&self) -> Result<(), FieldError> {
        let mut v = Validator::new();
        for (i, g) in self.gravity.iter().enumerate() {
            v.finite(&format!("gravity[{i}]"), *g);
        }
        v.section("supply", |v| self.supply.validate(v));
        v.section("mechanics", |v| {
            v.in_range("limit_margin", self.mechanics.limit_margin, 0.0, 0.5);
            v.non_negative("joint_damping", self.mechanics.joint_damping);
        });
        v.section("payload", |v| {
            v.non_negative("mass", self.payload.mass);
            for (i, p) in self.payload.position.iter().enumerate() {
                v.finite(&format!("position[{i}]"), *p);
            }
        });
        v.section("cylinders", |v| {
            for (name, c) in self.cylinders.iter().filter(|(_, c)| c.enabled) {
                v.section(name, |v| {
                    v.positive("dead_length", c.dead_length);
                    c.actuator.validate(v);
                    let st = c.cylinder.stroke;
                    if st.is_finite() && st > 0.0 {
                        v.in_range("initial_position", c.initial_position, 0.0, st);
                    } else {
                        v.finite("initial_position", c.initial_position);
                    }
                });
            }
        });
        v.section("initial", |v| {
            if let Some(p) = self.initial.pressure_level {
                v.non_negative("pressure_level", p);
            }
        });
        v.section("solver", |v| {
            v.in_range("max_substep", self.solver.max_substep, 1e-5, 1e-2);
        });
        v.section("ground", |v| self.ground.validate(v));
        v.section("soil", |v| self.soil.validate(v));
        v.finish()
    }
}
