//! `bench_cylinder`: the paper's single-cylinder test rig.
//!
//! One 63/30/400 mm bucket cylinder, driven by the 3 Hz proportional valve through the
//! 30 mA/V amplifier from a 15 MPa supply, pushing a lumped effective mass against its
//! weight and a load force given by the scenario each step (Tao et al. 2025, Table 1 and
//! section 5.1; `docs/paper.md`, "The paper, digested" 2, 3 and 8).
//!
//! # Ports
//!
//! `<name>` is the `name` parameter, `bucket` by default.
//!
//! | direction | port | unit | meaning |
//! |---|---|---|---|
//! | input | `<name>.valve_command` | V | valve command, saturated at +-10 V by the amplifier; + extends |
//! | input | `<name>.external_force` | N | load force `F_L` on the rod, + pushes the rod in (opposes extension) |
//! | output | `<name>.position` | m | rod position, 0 = fully retracted, 0.4 = fully extended |
//! | output | `<name>.velocity` | m/s | rod velocity, + extending |
//! | output | `<name>.pressure_cap` | Pa | cap-side (piston, A) chamber pressure, gauge, >= 0 |
//! | output | `<name>.pressure_rod` | Pa | rod-side (annulus, B) chamber pressure, gauge, >= 0 |
//! | output | `<name>.load_force` | N | load cell, + compressive: at the rod eye (default) `(m - m_rod)*a + F_L + G`, at the load `F_L` ([`LoadCell`]) |
//! | output | `<name>.spool_position` | 1 | spool position / full stroke (1 = fully open P->A) |
//!
//! The input load is called `external_force` and not `load_force` because port names are
//! unique across inputs and outputs, and the output `load_force` is the *measured* force,
//! which includes the inertia of the load.
//!
//! # Equations
//!
//! State `(x, v, e1, e2)` plus the spool (see [`hydraulics::circuit`](crate::hydraulics::circuit)):
//!
//! ```text
//! x' = v
//! v' = (A1 p1 - A2 p2 - F_f(v) + F_stop(x, v) - F_L - G) / m
//! e1' = Q_1(s, p1, p2) - A1 v,       e2' = Q_2(s, p1, p2) + A2 v
//! p_i = floor(e_i / C_i(x))
//! ```
//!
//! This is the paper's eq. (1)-(4) with the valve's 2nd-order spool, both chambers'
//! leakage, relief and make-up valves, Stribeck friction and end stops added. Each `step(dt)`
//! is divided into `ceil(dt/max_substep)` equal sub-steps; each sub-step advances the spool
//! exactly and `(x, v, e1, e2)` by one ROS2 step ([`crate::solver`]).
//!
//! # Choosing the effective mass (the paper's corrected G2)
//!
//! The paper identified spool -> rod `G2(s) = 64238.96 / (s^3 + 31.0 s^2 + 44383.68 s)`
//! (reading the printed `3.1e7` as 31.0): a hydraulic mode `wn = sqrt(44383.68) = 210.7
//! rad/s` (33.5 Hz) with `zeta = 31.0/(2*210.7) = 0.074`. The undamped mode of a mass on the
//! two oil springs is
//!
//! ```text
//! wh^2 = beta/m * (A1^2/V1 + A2^2/V2)
//! ```
//!
//! At mid-stroke (`x = 0.2 m`) with `A1 = 3.1172e-3 m^2`, `A2 = 2.4104e-3 m^2` and 150 cm^3
//! of dead volume per side: `V1 = 1.5e-4 + A1*0.2 = 7.7345e-4 m^3`, `V2 = 1.5e-4 + A2*0.2 =
//! 6.3208e-4 m^3`, `A1^2/V1 + A2^2/V2 = 0.012564 + 0.009192 = 0.021755 m`. With Table 1's
//! `beta = 1.7e9 Pa` the oil stiffness is `3.698e7 N/m`, and `wh = 210.7 rad/s` needs
//! `m = 3.698e7 / 44383.68 = 833 kg`.
//!
//! We keep `beta` at Table 1's 1.7 GPa (rigid lines, no air) and put the whole effect in
//! the mass: 833 kg = the 40 kg piston and rod (Table 1) + 793 kg of bucket and linkage
//! inertia reflected to the rod, the paper's own explanation (section 8: "about a tonne").
//! An effective bulk modulus of 1.2 GPa (hose compliance, `cylinder.hose_bulk_modulus`)
//! would instead need 588 kg; both are defensible, the identified G2 cannot tell them apart.
//!
//! The damping of the mode comes from the valve's flow-pressure coefficients (which grow
//! with the opening), leakage and friction. The paper's G2 was identified while extending;
//! we take as design point a slow extension through mid-stroke at 1 V (spool 10 %, about
//! 45 mm/s), where the metering edges contribute `zeta ~ 0.045`, and choose the lumped
//! viscous friction `B = 9 kN*s/m` (seals plus linkage losses reflected to the rod) for the
//! remaining ~0.03. `tests/it/hydraulic_mode.rs` measures the mode on the simulated plant
//! (force impulse, Prony fit) and checks it against G2; `cargo run -p plant_models
//! --example bench_modes` prints the linearised modes along the stroke.
//!
//! G2's velocity gain (1.45 rod units/s per spool unit) is *not* reproduced: with the
//! paper's units unstated and Table 1's 85 L/min valve, no consistent reading matches it
//! (the SI reading gives 27 mm/s at full command, where 85 L/min gives 0.45 m/s). We keep
//! Table 1's flow.
//!
//! # Parameters (`fixtures/plants/bench_cylinder.toml`)
//!
//! | field | default | unit | source |
//! |---|---|---|---|
//! | `name` | `bucket` | - | port prefix |
//! | `seed` | 0 | - | sensor-noise seed |
//! | `supply.pressure` | 15e6 | Pa | Table 1 |
//! | `supply.return_pressure` | 0 | Pa | Table 1 |
//! | `load.moving_mass` | 833 | kg | chosen for G2's 33.5 Hz (above) |
//! | `load.rod_mass` | 40 | kg | Table 1 (piston-rod mass), part of `moving_mass` |
//! | `load.cell` | `rod_eye` | — | where the load cell sits: `rod_eye` or `load` ([`LoadCell`]) |
//! | `load.weight` | 981 | N | estimate: `G`, 100 kg (bucket + rod) acting along the rod; + pushes the rod in |
//! | `initial.position` | 0.2 | m | mid-stroke |
//! | `initial.external_force` | 0 | N | load assumed at reset, for the pressure balance |
//! | `initial.pressure_level` | (Ps + Pr)/2 | Pa | centred-valve leakage null |
//! | `solver.max_substep` | 1e-3 | s | convergence test: halving it moves a 5 s run < 0.01 mm |
//!
//! and the sections of [`ActuatorParams`] (`amplifier`, `valve`, `cylinder`, `friction`,
//! `relief`, `anti_cavitation`), documented in their modules.

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, ParamDoc, Validator, embeds_sections};
use crate::faults::{FaultClass, FaultError, FaultKind, FaultTargetSpec, HydraulicFaults};
use crate::hydraulics::circuit::substeps;
use crate::hydraulics::ports::{cylinder_inputs, cylinder_outputs};
use crate::hydraulics::{Actuator, ActuatorParams, Supply, SupplyParams};
use crate::plant::{Plant, PortSpec, StepError};
use crate::solver::{Stage, ros2_step};

/// Registry name of this plant.
pub const NAME: &str = "bench_cylinder";

/// Standard gravity, m/s^2.
pub const G0: f64 = 9.81;

/// All parameters of the bench rig. See the [module docs](self).
///
/// The actuator's sections (`amplifier`, `valve`, `cylinder`, ...) stand in the file beside
/// the rig's own (`load`, `initial`, ...), so the struct carries them as one
/// [`ActuatorParams`] at its own level ([`EmbedsSections`](crate::config::EmbedsSections))
/// and derefs to it: `params.cylinder` reads as the file does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(remote = "Self", default, deny_unknown_fields)]
pub struct BenchCylinderParams {
    /// Cylinder name, the prefix of every port (`bucket.position`).
    pub name: String,
    /// Seed of the sensor-noise generators.
    pub seed: u64,
    /// Supply.
    pub supply: SupplyParams,
    /// Amplifier, valve, cylinder, friction, port reliefs and make-up valves.
    #[serde(flatten, skip_deserializing)]
    pub actuator: ActuatorParams,
    /// The lumped load.
    pub load: LoadParams,
    /// Initial state.
    pub initial: InitialParams,
    /// Integration.
    pub solver: SolverParams,
}

impl Default for BenchCylinderParams {
    fn default() -> Self {
        Self {
            name: "bucket".to_owned(),
            seed: 0,
            supply: SupplyParams::default(),
            actuator: ActuatorParams::default(),
            load: LoadParams::default(),
            initial: InitialParams::default(),
            solver: SolverParams::default(),
        }
    }
}

embeds_sections!(BenchCylinderParams {
    "name", "seed", "supply"; actuator: ActuatorParams; "load", "initial", "solver"
});

/// The lumped load (`[load]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoadParams {
    /// Effective moving mass reflected to the rod, including piston and rod, kg.
    pub moving_mass: f64,
    /// Piston and rod mass (between the chambers and the load cell), kg.
    pub rod_mass: f64,
    /// Weight `G` along the rod axis, N (+ pushes the rod in).
    pub weight: f64,
    /// Where the load cell sits, i.e. what `<name>.load_force` reads ([`LoadCell`]).
    pub cell: LoadCell,
}

impl Default for LoadParams {
    fn default() -> Self {
        Self {
            moving_mass: 833.0,
            rod_mass: 40.0,
            weight: 981.0,
            cell: LoadCell::RodEye,
        }
    }
}

/// Where the bench's load cell sits (`load.cell`).
///
/// Why a choice: the paper lists a load-force sensor but not where it is, and its model
/// `x2' = (A1 P1 - A2 P2 - B x2 - F_L - G)/m` uses the *external* load `F_L`, which only a
/// cell between the loading device and the bucket measures. A cell at the rod eye (the
/// usual place on a cylinder test rig) also carries the inertia of everything beyond it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadCell {
    /// Between the rod and the load: reads `(m - m_rod) a + F_L + G`.
    RodEye,
    /// Between the loading device and the load: reads the external force `F_L` alone.
    Load,
}

/// Initial state (`[initial]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitialParams {
    /// Rod position at reset, m.
    pub position: f64,
    /// External load assumed at reset (balanced by the chamber pressures), N.
    pub external_force: f64,
    /// Mean chamber pressure at reset, Pa; absent: `(Ps + Pr)/2`.
    pub pressure_level: Option<f64>,
}

impl Default for InitialParams {
    fn default() -> Self {
        Self {
            position: 0.2,
            external_force: 0.0,
            pressure_level: None,
        }
    }
}

/// Integration (`[solver]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverParams {
    /// Largest sub-step, s: each `step(dt)` takes `ceil(dt/max_substep)` equal sub-steps.
    pub max_substep: f64,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self { max_substep: 1e-3 }
    }
}

impl BenchCylinderParams {
    /// Checks every field; the first failure is returned with its dotted path.
    pub fn validate(&self) -> Result<(), crate::config::FieldError> {
        let mut v = Validator::new();
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        {
            v.fail(
                "name",
                format!(
                    "must be a non-empty lowercase identifier (a-z, 0-9, _), got {:?}",
                    self.name
                ),
            );
        }
        v.section("supply", |v| self.supply.validate(v));
        self.actuator.validate(&mut v);
        v.section("load", |v| {
            v.positive("moving_mass", self.load.moving_mass);
            v.non_negative("rod_mass", self.load.rod_mass);
            if self.load.rod_mass.is_finite()
                && self.load.moving_mass.is_finite()
                && self.load.rod_mass > self.load.moving_mass
            {
                v.fail(
                    "rod_mass",
                    format!(
                        "must be <= moving_mass ({}), got {}",
                        self.load.moving_mass, self.load.rod_mass
                    ),
                );
            }
            v.finite("weight", self.load.weight);
        });
        v.section("initial", |v| {
            if self.cylinder.stroke.is_finite() && self.cylinder.stroke > 0.0 {
                v.in_range("position", self.initial.position, 0.0, self.cylinder.stroke);
            } else {
                v.finite("position", self.initial.position);
            }
            v.finite("external_force", self.initial.external_force);
            if let Some(p) = self.initial.pressure_level {
                v.non_negative("pressure_level", p);
            }
        });
        v.section("solver", |v| {
            v.in_range("max_substep", self.solver.max_substep, 1e-6, 1e-2);
        });
        v.finish()
    }

    /// A copy of the actuator's parameters ([`Self::actuator`]).
    pub fn actuator(&self) -> ActuatorParams {
        self.actuator.clone()
    }
}

/// The physical state of the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchState {
    /// Rod position, m.
    pub position: f64,
    /// Rod velocity, m/s.
    pub velocity: f64,
    /// `[cap, rod]` chamber pressure, Pa.
    pub pressures: [f64; 2],
    /// `[cap, rod]` chamber excess volume, m^3 (negative: void).
    pub chamber_volumes: [f64; 2],
    /// Normalised spool position.
    pub spool: f64,
}

/// The outputs, in [`PortSpec::outputs`] order.
pub mod out {
    use crate::OutputPort;

    /// `<name>.position`.
    pub const POSITION: OutputPort = OutputPort::new(0);
    /// `<name>.velocity`.
    pub const VELOCITY: OutputPort = OutputPort::new(1);
    /// `<name>.pressure_cap`.
    pub const PRESSURE_CAP: OutputPort = OutputPort::new(2);
    /// `<name>.pressure_rod`.
    pub const PRESSURE_ROD: OutputPort = OutputPort::new(3);
    /// `<name>.load_force`.
    pub const LOAD_FORCE: OutputPort = OutputPort::new(4);
    /// `<name>.spool_position`.
    pub const SPOOL: OutputPort = OutputPort::new(5);
}

/// The inputs, in [`PortSpec::inputs`] order.
pub mod input {
    use crate::InputPort;

    /// `<name>.valve_command`.
    pub const VALVE_COMMAND: InputPort = InputPort::new(0);
    /// `<name>.external_force`.
    pub const EXTERNAL_FORCE: InputPort = InputPort::new(1);
}

/// The bench rig plant. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct BenchCylinder {
    params: BenchCylinderParams,
    act: Actuator,
    supply: Supply,
    /// `<name>.valve`, `<name>.cylinder` and `supply`.
    faults: HydraulicFaults,
    x: f64,
    v: f64,
    f_ext: f64,
    inv_mass: f64,
    time: f64,
    ports: PortSpec,
    outputs: [f64; 6],
}

impl BenchCylinder {
    /// Builds the rig from parameters (validated; errors name the field, file `<parameters>`).
    pub fn new(params: BenchCylinderParams) -> Result<Self, ConfigError> {
        params
            .validate()
            .map_err(|e| ConfigError::in_parameters(e.field, e.message))?;
        Ok(Self::new_validated(params))
    }

    /// Builds the rig from a parameter document (file + overrides).
    pub fn from_doc(doc: &ParamDoc) -> Result<Self, ConfigError> {
        let params: BenchCylinderParams = doc.deserialize()?;
        params.validate().map_err(|e| doc.field_error(e))?;
        Ok(Self::new_validated(params))
    }

    fn new_validated(params: BenchCylinderParams) -> Self {
        let n = &params.name;
        let ports = cylinder_inputs(
            PortSpec::new(),
            n,
            params.amplifier.input_limit,
            "external load on the rod, + pushes the rod in",
        )
        .and_then(|p| {
            cylinder_outputs(
                p,
                n,
                params.cylinder.stroke,
                "load cell at the rod eye, + compressive",
            )
        })
        .expect("bench ports are distinct");
        let act = Actuator::new(&params.actuator);
        let mut s = Self {
            supply: Supply::from(&params.supply),
            faults: HydraulicFaults::new([n.as_str()]),
            act,
            x: 0.0,
            v: 0.0,
            f_ext: 0.0,
            inv_mass: 1.0 / params.load.moving_mass,
            time: 0.0,
            ports,
            outputs: [0.0; 6],
            params,
        };
        s.reset();
        s
    }

    /// The parameters.
    pub fn params(&self) -> &BenchCylinderParams {
        &self.params
    }

    /// The hydraulic actuator (valve, cylinder, ...).
    pub fn actuator(&self) -> &Actuator {
        &self.act
    }

    /// The current physical state.
    pub fn state(&self) -> BenchState {
        BenchState {
            position: self.x,
            velocity: self.v,
            pressures: self.act.pressures(self.x),
            chamber_volumes: self.act.chamber_volumes(),
            spool: self.act.spool_opening(),
        }
    }

    /// Sets the mechanical and chamber state (for tests and initial conditions).
    pub fn set_state(&mut self, position: f64, velocity: f64, pressures: [f64; 2]) {
        self.x = position;
        self.v = velocity;
        self.act.set_pressures(pressures, position);
        self.update_outputs();
    }

    /// The supply pressures in force (after a supply-drop fault).
    pub fn supply(&self) -> Supply {
        self.faults.supply(self.supply)
    }

    /// Jacobian of `(x, v, e1, e2)' ` at the current state, spool and load: for modal
    /// analysis (`examples/bench_modes.rs`). The plant itself only uses it inside a step.
    pub fn linearisation(&self) -> [[f64; 4]; 4] {
        let mut j = [[0.0; 4]; 4];
        let y = [
            self.x,
            self.v,
            self.act.chamber_volumes()[0],
            self.act.chamber_volumes()[1],
        ];
        self.rhs(
            &y,
            self.act.spool_opening(),
            self.f_ext,
            &self.supply(),
            Some(&mut j),
        );
        j
    }

    #[inline]
    fn rhs(
        &self,
        y: &[f64; 4],
        s: f64,
        f_ext: f64,
        supply: &Supply,
        jac: Option<&mut [[f64; 4]; 4]>,
    ) -> [f64; 4] {
        let (x, v) = (y[0], y[1]);
        let h = self.act.hydraulics(x, v, [y[2], y[3]], s, supply);
        let f = self.act.rod_force(x, v, &h.chambers);
        let inv_m = self.inv_mass;
        let a = (f.total - f_ext - self.params.load.weight) * inv_m;
        if let Some(j) = jac {
            j[0][1] = 1.0;
            j[1] = [
                f.df_dx * inv_m,
                f.df_dv * inv_m,
                f.df_de[0] * inv_m,
                f.df_de[1] * inv_m,
            ];
            j[2] = [h.dde_dx[0], h.dde_dv[0], h.dde_de[0][0], h.dde_de[0][1]];
            j[3] = [h.dde_dx[1], h.dde_dv[1], h.dde_de[1][0], h.dde_de[1][1]];
        }
        [v, a, h.de[0], h.de[1]]
    }

    fn update_outputs(&mut self) {
        let ch = self.act.chambers(self.x, self.act.chamber_volumes());
        let f = self.act.rod_force(self.x, self.v, &ch);
        let load = &self.params.load;
        let a = (f.total - self.f_ext - load.weight) / load.moving_mass;
        self.outputs = [
            self.x,
            self.v,
            ch[0].p,
            ch[1].p,
            match load.cell {
                LoadCell::RodEye => f.total - load.rod_mass * a,
                LoadCell::Load => self.f_ext,
            },
            self.act.spool_opening(),
        ];
    }
}

impl Plant for BenchCylinder {
    fn type_name(&self) -> &str {
        NAME
    }

    fn ports(&self) -> &PortSpec {
        &self.ports
    }

    fn reset(&mut self) {
        let p = &self.params;
        self.x = p.initial.position;
        self.v = 0.0;
        self.f_ext = p.initial.external_force;
        self.time = 0.0;
        self.faults.clear_all([&mut self.act]);
        let level = p
            .initial
            .pressure_level
            .unwrap_or(0.5 * (p.supply.pressure + p.supply.return_pressure));
        let force = p.load.weight + p.initial.external_force;
        self.act.reset(self.x, force, level);
        self.update_outputs();
    }

    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(StepError::BadTimeStep(dt));
        }
        self.ports.check_inputs(inputs)?;
        let u = inputs[input::VALVE_COMMAND];
        let f_ext = inputs[input::EXTERNAL_FORCE];
        let supply = self.supply();
        let n = substeps(dt, self.params.solver.max_substep);
        let h = dt / n as f64;
        let target = self.act.command(u);
        let e = self.act.chamber_volumes();
        let mut y = [self.x, self.v, e[0], e[1]];
        for _ in 0..n {
            let s0 = self.act.spool_opening();
            self.act.advance_spool(h, target);
            let s1 = self.act.spool_opening();
            let this = &*self;
            ros2_step(&mut y, h, |stage, y, jac| {
                let s = match stage {
                    Stage::Start => s0,
                    Stage::End => s1,
                };
                this.rhs(y, s, f_ext, &supply, jac)
            })
            .map_err(|source| StepError::Solver {
                time: self.time,
                source,
            })?;
        }
        if !y.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFiniteState { time: self.time });
        }
        self.x = y[0];
        self.v = y[1];
        self.act.set_chamber_volumes([y[2], y[3]]);
        self.f_ext = f_ext;
        self.time += dt;
        self.update_outputs();
        Ok(())
    }

    fn outputs(&self) -> &[f64] {
        &self.outputs
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn fault_targets(&self) -> Vec<FaultTargetSpec> {
        self.faults.targets()
    }

    fn set_fault(&mut self, target: &str, kind: FaultKind) -> Result<(), FaultError> {
        self.faults.set([&mut self.act], target, kind)
    }

    fn clear_fault(&mut self, target: &str, class: FaultClass) -> Result<bool, FaultError> {
        self.faults.clear([&mut self.act], target, class)
    }

    fn clear_all_faults(&mut self) {
        self.faults.clear_all([&mut self.act]);
    }

    fn active_faults(&self) -> Vec<(String, FaultKind)> {
        self.faults.active([&self.act])
    }

    fn reseed(&mut self, seed: u64) {
        self.params.seed = seed;
    }

    fn seed(&self) -> u64 {
        self.params.seed
    }
}
