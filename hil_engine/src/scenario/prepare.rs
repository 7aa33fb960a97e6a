//! Stage 2 of a scenario: the plant built, the bus and binding wired to it, each
//! controlled cylinder's ports found and its reference checked against the stroke.

use std::path::{Path, PathBuf};

use can_matrix::binding;
use plant_models::{InputPort, OutputPort, Plant, Registry, RegistryError};

use super::{
    Disturbance, Reference, Scenario, ScenarioError, check_out_dir, default_binding, faults,
    resolve_program, wiring,
};

/// One cylinder of the run: its plant ports, reference and load.
#[derive(Debug, Clone)]
pub struct CylinderWiring {
    /// Name in the scenario and the plant (`bucket`).
    pub name: String,
    /// Its place in the run's order (the bench's bucket, arm, boom first, then the
    /// plant's other cylinders in its order), which also seeds its random load.
    pub order: u64,
    /// The reference.
    pub reference: Reference,
    /// The load disturbance, if any.
    pub disturbance: Option<Disturbance>,
    /// `<cyl>.valve_command`.
    pub valve_command: InputPort,
    /// `<cyl>.external_force`, if the plant has it.
    pub external_force: Option<InputPort>,
    /// `<cyl>.position`.
    pub position: OutputPort,
    /// Velocity, cap and rod pressure, load force, spool (if the plant has them).
    pub velocity: Option<OutputPort>,
    /// `<cyl>.pressure_cap`.
    pub pressure_cap: Option<OutputPort>,
    /// `<cyl>.pressure_rod`.
    pub pressure_rod: Option<OutputPort>,
    /// `<cyl>.load_force`.
    pub load_force: Option<OutputPort>,
    /// `<cyl>.spool_position`.
    pub spool: Option<OutputPort>,
}

/// A scenario ready to run: plant built, wiring checked, controller resolved.
pub struct Prepared {
    /// The scenario.
    pub scenario: Scenario,
    /// The plant, reset and seeded.
    pub plant: Box<dyn Plant>,
    /// The cylinders, in the run's order (bucket, arm, boom, then any other).
    pub cylinders: Vec<CylinderWiring>,
    /// The bus: the binding and its signals wired to this run.
    pub bus: wiring::BusWiring,
    /// The controller's argv with `{bus}` still in it; `argv[0]` resolved to a path.
    pub controller_argv: Vec<String>,
    /// The controller's working directory.
    pub controller_cwd: Option<PathBuf>,
    /// The output directory (created, writable).
    pub out_dir: PathBuf,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared")
            .field("scenario", &self.scenario.file.name)
            .field("cylinders", &self.cylinders)
            .field("controller_argv", &self.controller_argv)
            .field("out_dir", &self.out_dir)
            .finish()
    }
}

impl Scenario {
    /// Builds the scenario's plant from the registry (name, parameter file, overrides),
    /// reset and seeded with the scenario's seed. Part of [`Scenario::prepare`]; also what
    /// `hil identify` excites.
    pub fn build_plant(&self, registry: &Registry) -> Result<Box<dyn Plant>, ScenarioError> {
        let params = self.file.plant.params.as_ref().map(|p| self.dir().join(p));
        if let Some(p) = params.as_ref().filter(|p| !p.is_file()) {
            return Err(self.field(
                "plant.params",
                format!("no such parameter file {}", p.display()),
            ));
        }
        let mut plant = registry
            .create_from_file(
                &self.file.plant.name,
                params.as_deref(),
                &self.file.plant.overrides,
            )
            .map_err(|source| self.plant_error(source))?;
        plant.reseed(self.file.seed);
        Ok(plant)
    }

    /// A registry's refusal of `[plant]` on the scenario file's line where it can be
    /// placed: an unknown name on `plant.name`, a bad override on its entry of
    /// `plant.overrides`; an error in the parameter file keeps that file's own line.
    fn plant_error(&self, source: RegistryError) -> ScenarioError {
        match source {
            RegistryError::UnknownPlant { .. } => self.field("plant.name", source.to_string()),
            RegistryError::Config(e) => {
                let overrides = &self.file.plant.overrides;
                match overrides.iter().position(|o| {
                    e.file == format!("override `{}`", o.trim())
                        || e.file == format!("override `{o}`")
                }) {
                    Some(i) => {
                        let what = match e.field.as_str() {
                            "" => e.message.clone(),
                            f => format!("{f}: {}", e.message),
                        };
                        self.field(
                            &format!("plant.overrides[{i}]"),
                            format!("`{}`: {what}", overrides[i]),
                        )
                    }
                    None => ScenarioError::Plant {
                        file: self.path.display().to_string(),
                        source: RegistryError::Config(e),
                    },
                }
            }
            source => ScenarioError::Plant {
                file: self.path.display().to_string(),
                source,
            },
        }
    }

    /// Stage 2: builds the plant, checks wiring, stroke, controller and output directory.
    /// `controller_from_flag` says the command came from `--controller` (errors then name
    /// the flag, not the file).
    pub fn prepare(
        self,
        registry: &Registry,
        out_dir: &Path,
        controller_from_flag: bool,
    ) -> Result<Prepared, ScenarioError> {
        let plant = self.build_plant(registry)?;
        let cylinders = self.wire(plant.as_ref())?;
        faults::check_targets(&self.path, &self.faults, plant.as_ref())?;
        self.check_bus()?;
        let bus = self.wire_bus(plant.as_ref(), &cylinders)?;

        let cwd = self
            .file
            .controller
            .cwd
            .as_ref()
            .map(|c| self.dir().join(c));
        if let Some(c) = cwd.as_ref().filter(|c| !c.is_dir()) {
            return Err(self.field(
                "controller.cwd",
                format!("no such directory {}", c.display()),
            ));
        }
        // A controller problem is the `--controller` flag's when it gave the command line.
        let blame = |field: &str, message: String| {
            if controller_from_flag {
                ScenarioError::Flag {
                    flag: "--controller",
                    message,
                }
            } else {
                self.field(field, message)
            }
        };
        let mut argv = self.file.controller.command.clone();
        match resolve_program(&argv[0], cwd.as_deref()) {
            Some(p) => argv[0] = p.display().to_string(),
            None => {
                return Err(blame(
                    "controller.command",
                    format!(
                        "program `{}` not found (not a file, not beside hil, not on PATH) or not executable",
                        argv[0]
                    ),
                ));
            }
        }
        if self.file.controller.preload.is_some() {
            // What the library cannot reach is refused here, so that `hil check` says so too.
            crate::supervise::preload::check_program(&argv[0], cwd.as_deref())
                .and_then(|()| crate::supervise::preload::library().map(drop))
                .map_err(|e| blame("controller.preload", e.to_string()))?;
        }
        check_out_dir(out_dir)?;
        Ok(Prepared {
            cylinders,
            bus,
            plant,
            controller_argv: argv,
            controller_cwd: cwd,
            out_dir: out_dir.to_path_buf(),
            scenario: self,
        })
    }

    fn check_bus(&self) -> Result<(), ScenarioError> {
        let bus = &self.file.bus;
        if bus == "virtual:" {
            return Ok(());
        }
        bench_can::BusSpec::parse(bus).map(|_| ()).map_err(|e| {
            self.field(
                "bus",
                format!(
                    "{e}; use `virtual:` (a fresh private bus), `virtual:NAME` or \
                     `socketcan:IFACE`"
                ),
            )
        })
    }

    /// The binding file: the scenario's `binding`, or the shipped bench protocol.
    pub fn binding_path(&self) -> PathBuf {
        match &self.file.binding {
            Some(b) => self.dir().join(b),
            None => default_binding(),
        }
    }

    /// Loads the binding and wires it to this run.
    fn wire_bus(
        &self,
        plant: &dyn Plant,
        cylinders: &[CylinderWiring],
    ) -> Result<wiring::BusWiring, ScenarioError> {
        let path = self.binding_path();
        if self.file.binding.is_some() && !path.is_file() {
            return Err(self.field(
                "binding",
                format!("no such binding file {}", path.display()),
            ));
        }
        let loaded = std::sync::Arc::new(binding::load(&path)?);
        let names: Vec<String> = cylinders.iter().map(|c| c.name.clone()).collect();
        let facts = wiring::RunFacts {
            plant,
            plant_name: &self.file.plant.name,
            cylinders: &names,
            period: self.file.period,
            mode: self.file.mode,
        };
        wiring::wire(std::sync::Arc::clone(&loaded), &facts).map_err(|errors| {
            ScenarioError::Wiring {
                errors: errors
                    .iter()
                    .map(|e| {
                        format!(
                            "{}:{}: {}: {}",
                            path.display(),
                            loaded.line_of(&e.field),
                            e.field,
                            e.message
                        )
                    })
                    .collect(),
            }
        })
    }

    fn wire(&self, plant: &dyn Plant) -> Result<Vec<CylinderWiring>, ScenarioError> {
        let ports = plant.ports();
        let mut out = Vec::new();
        for (name, reference) in &self.file.reference {
            let field = format!("reference.{name}");
            let order = cylinder_order(name, ports);
            let input = |p: &str| ports.input_port(&format!("{name}.{p}"));
            let output = |p: &str| ports.output_port(&format!("{name}.{p}"));
            let (Some(valve_command), Some(position)) =
                (input("valve_command"), output("position"))
            else {
                return Err(self.field(
                    &field,
                    format!(
                        "plant `{}` has no ports {name}.valve_command and {name}.position; its ports: {}",
                        self.file.plant.name,
                        ports
                            .inputs()
                            .iter()
                            .chain(ports.outputs())
                            .map(|p| p.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            };
            // Random parts drawn from the seed, one stream per cylinder.
            let disturbance = self
                .file
                .disturbance
                .get(name)
                .cloned()
                .map(|d| d.seeded(self.file.seed, order));
            let external_force = input("external_force");
            if disturbance.is_some() && external_force.is_none() {
                return Err(self.field(
                    &format!("disturbance.{name}"),
                    format!(
                        "plant `{}` has no input {name}.external_force",
                        self.file.plant.name
                    ),
                ));
            }
            // The reference must stay inside the declared stroke for the whole run.
            if let Some((lo, hi)) = ports[position].range {
                let period = self.file.period;
                for k in 0..=self.ticks() {
                    let t = k as f64 * period;
                    let p = reference.sample(t).position;
                    if !(lo..=hi).contains(&p) {
                        return Err(self.field(
                            &field,
                            format!(
                                "reaches {p:.4} m at t = {t:.3} s, outside {name}.position's range \
                                 [{lo}, {hi}] m (the plant's stroke)"
                            ),
                        ));
                    }
                }
            }
            out.push(CylinderWiring {
                name: name.clone(),
                order,
                reference: reference.clone(),
                disturbance,
                valve_command,
                external_force,
                position,
                velocity: output("velocity"),
                pressure_cap: output("pressure_cap"),
                pressure_rod: output("pressure_rod"),
                load_force: output("load_force"),
                spool: output("spool_position"),
            });
        }
        out.sort_by_key(|c| c.order);
        Ok(out)
    }
}

/// The bench's cylinders, in the order its protocol, `signals.csv` and the random loads'
/// streams have always had them.
const BENCH_CYLINDERS: [&str; 3] = ["bucket", "arm", "boom"];

/// A cylinder's place in a run: the bench's three first, in their order, then the
/// plant's others in the order it declares their valve commands.
fn cylinder_order(name: &str, ports: &plant_models::PortSpec) -> u64 {
    if let Some(i) = BENCH_CYLINDERS.iter().position(|c| *c == name) {
        return i as u64;
    }
    let declared = ports
        .input_port(&format!("{name}.valve_command"))
        .map_or(usize::MAX / 2, InputPort::index);
    (BENCH_CYLINDERS.len() + declared) as u64
}
