//! The [`Plant`] trait: what the runner sees of a simulated machine.
//!
//! # Why it looks like this
//!
//! * **Declare, don't discover.** A plant states its ports up front ([`PortSpec`]): every
//!   input and output has a name (`bucket.position`), a unit and a description, so that the
//!   runner can check the wiring to the DBC and the scenario *before* the run and refuse a
//!   bad one with a message that names the port.
//! * **Models never own time.** [`Plant::step`] is handed `dt`; a plant never reads a
//!   clock, sleeps, spawns a thread or does I/O. The runner decides lockstep or real time.
//! * **Flat `f64` slices.** Inputs and outputs are `&[f64]` in the order of the declared
//!   ports: no allocation per step, trivially recorded to CSV, and the same for every plant.
//!   Look ports up once by name with [`PortSpec::input_port`] / [`PortSpec::output_port`]:
//!   they give typed handles ([`InputPort`], [`OutputPort`]) that index the slices of their
//!   own direction and no other, so an input's place cannot be read from the outputs.
//! * **Faults are applied by the runner.** [`Plant::set_fault`] / [`Plant::clear_fault`] at
//!   any time between steps; sensor faults are handled generically by
//!   [`SensorFaultLayer`](crate::faults::SensorFaultLayer) for every plant built by the
//!   registry, actuator faults by the plant itself.
//! * **Truth and measurement are separate.** [`Plant::outputs`] is what the sensors report
//!   (with faults); [`Plant::true_outputs`] is the physical value, for metrics.
//!
//! A step is: write inputs, call `step(dt, &inputs)`, read `outputs()`. Outputs describe
//! the state at the *end* of the step.

use std::fmt;
use std::ops::{Index, IndexMut};

use crate::faults::{FaultClass, FaultError, FaultKind, FaultTargetSpec};

/// Physical unit of a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Unit {
    /// Volt.
    Volt,
    /// Ampere.
    Ampere,
    /// Metre.
    Metre,
    /// Metre per second.
    MetrePerSecond,
    /// Pascal (gauge).
    Pascal,
    /// Newton.
    Newton,
    /// Radian.
    Radian,
    /// Radian per second.
    RadianPerSecond,
    /// Dimensionless (e.g. a normalised spool position).
    Dimensionless,
}

impl Unit {
    /// The SI symbol, as in a DBC file (`""` for dimensionless).
    pub fn symbol(self) -> &'static str {
        match self {
            Unit::Volt => "V",
            Unit::Ampere => "A",
            Unit::Metre => "m",
            Unit::MetrePerSecond => "m/s",
            Unit::Pascal => "Pa",
            Unit::Newton => "N",
            Unit::Radian => "rad",
            Unit::RadianPerSecond => "rad/s",
            Unit::Dimensionless => "",
        }
    }
}

impl fmt::Display for Unit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(if *self == Unit::Dimensionless {
            "1"
        } else {
            self.symbol()
        })
    }
}

/// One input or output of a plant.
#[derive(Debug, Clone, PartialEq)]
pub struct Port {
    /// Dotted name, unique within the plant, e.g. `bucket.position`.
    pub name: String,
    /// Unit of the value.
    pub unit: Unit,
    /// What it is, for reports and error messages.
    pub description: String,
    /// The range the value is expected to stay in (inputs: accepted range before
    /// saturation; outputs: physical range), if meaningful.
    pub range: Option<(f64, f64)>,
}

/// An input of a plant, by its place in [`PortSpec::inputs`]: a handle that indexes input
/// slices (`inputs[port]`) and the spec's inputs (`spec[port]`), and nothing else, in the
/// spirit of rapier's typed handles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct InputPort(usize);

/// An output of a plant, by its place in [`PortSpec::outputs`]: indexes output slices
/// (`plant.outputs()[port]`) and the spec's outputs (`spec[port]`). See [`InputPort`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct OutputPort(usize);

/// The handles' constructors and the slices and spec they index.
macro_rules! port_handle {
    ($handle:ident, $list:ident, $($values:ty),*) => {
        impl $handle {
            /// The handle of the port at `index`: for a plant that declares its ports in a
            /// fixed order (its constants); others look theirs up by name.
            pub const fn new(index: usize) -> Self {
                Self(index)
            }

            /// The place in the slice.
            pub const fn index(self) -> usize {
                self.0
            }
        }

        // A slice, and a Vec (whose own `Index` takes slice indices only, so `vec[port]`
        // would not reach the slice's).
        $(
            impl Index<$handle> for $values {
                type Output = f64;
                fn index(&self, port: $handle) -> &f64 {
                    &self[port.0]
                }
            }

            impl IndexMut<$handle> for $values {
                fn index_mut(&mut self, port: $handle) -> &mut f64 {
                    &mut self[port.0]
                }
            }
        )*

        impl Index<$handle> for PortSpec {
            type Output = Port;
            fn index(&self, port: $handle) -> &Port {
                &self.$list[port.0]
            }
        }
    };
}

port_handle!(InputPort, inputs, [f64], Vec<f64>);
port_handle!(OutputPort, outputs, [f64], Vec<f64>);

/// A port name that is declared twice.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("port `{0}` is declared twice")]
pub struct DuplicatePort(pub String);

/// The declared inputs and outputs of a plant, in slice order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PortSpec {
    inputs: Vec<Port>,
    outputs: Vec<Port>,
}

impl PortSpec {
    /// An empty spec.
    pub fn new() -> Self {
        Self::default()
    }

    fn check_unique(&self, name: &str) -> Result<(), DuplicatePort> {
        if self
            .inputs
            .iter()
            .chain(&self.outputs)
            .any(|p| p.name == name)
        {
            Err(DuplicatePort(name.to_owned()))
        } else {
            Ok(())
        }
    }

    /// Declares the next input. Names are unique across inputs *and* outputs.
    pub fn input(
        self,
        name: impl Into<String>,
        unit: Unit,
        description: impl Into<String>,
        range: Option<(f64, f64)>,
    ) -> Result<Self, DuplicatePort> {
        self.declare(
            |s| &mut s.inputs,
            name.into(),
            unit,
            description.into(),
            range,
        )
    }

    /// Declares the next output.
    pub fn output(
        self,
        name: impl Into<String>,
        unit: Unit,
        description: impl Into<String>,
        range: Option<(f64, f64)>,
    ) -> Result<Self, DuplicatePort> {
        self.declare(
            |s| &mut s.outputs,
            name.into(),
            unit,
            description.into(),
            range,
        )
    }

    /// Appends a port to the list `to` picks, once its name is known to be new.
    fn declare(
        mut self,
        to: fn(&mut Self) -> &mut Vec<Port>,
        name: String,
        unit: Unit,
        description: String,
        range: Option<(f64, f64)>,
    ) -> Result<Self, DuplicatePort> {
        self.check_unique(&name)?;
        to(&mut self).push(Port {
            name,
            unit,
            description,
            range,
        });
        Ok(self)
    }

    /// Inputs, in the order `step` expects them.
    pub fn inputs(&self) -> &[Port] {
        &self.inputs
    }

    /// Outputs, in the order `outputs()` returns them.
    pub fn outputs(&self) -> &[Port] {
        &self.outputs
    }

    /// The input called `name`.
    pub fn input_port(&self, name: &str) -> Option<InputPort> {
        self.inputs
            .iter()
            .position(|p| p.name == name)
            .map(InputPort)
    }

    /// The output called `name`.
    pub fn output_port(&self, name: &str) -> Option<OutputPort> {
        self.outputs
            .iter()
            .position(|p| p.name == name)
            .map(OutputPort)
    }

    /// Every output's handle, in slice order.
    pub fn output_ports(&self) -> impl Iterator<Item = (OutputPort, &Port)> {
        self.outputs
            .iter()
            .enumerate()
            .map(|(i, p)| (OutputPort(i), p))
    }

    /// Checks an input slice against the spec: length and finiteness.
    pub fn check_inputs(&self, inputs: &[f64]) -> Result<(), StepError> {
        if inputs.len() != self.inputs.len() {
            return Err(StepError::InputCount {
                expected: self.inputs.len(),
                got: inputs.len(),
                names: self.inputs.iter().map(|p| p.name.clone()).collect(),
            });
        }
        for (p, &v) in self.inputs.iter().zip(inputs) {
            if !v.is_finite() {
                return Err(StepError::NonFiniteInput {
                    port: p.name.clone(),
                    value: v,
                });
            }
        }
        Ok(())
    }
}

impl fmt::Display for PortSpec {
    /// A table of the ports, for reports and `--list-ports`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "| direction | port | unit | description |")?;
        writeln!(f, "|---|---|---|---|")?;
        for (dir, ports) in [("input", &self.inputs), ("output", &self.outputs)] {
            for p in ports {
                writeln!(
                    f,
                    "| {dir} | `{}` | {} | {} |",
                    p.name, p.unit, p.description
                )?;
            }
        }
        Ok(())
    }
}

/// Why a step was refused or failed. The plant's state is unchanged when the inputs are
/// refused; after [`StepError::NonFiniteState`] or [`StepError::Solver`] it must be reset.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// Wrong number of inputs.
    #[error("expected {expected} inputs ({}), got {got}", names.join(", "))]
    InputCount {
        /// Declared number.
        expected: usize,
        /// Given number.
        got: usize,
        /// Declared names, in order.
        names: Vec<String>,
    },
    /// An input is NaN or infinite.
    #[error("input `{port}` is not finite: {value}")]
    NonFiniteInput {
        /// The port.
        port: String,
        /// The value.
        value: f64,
    },
    /// `dt` is not a finite positive number.
    #[error("time step must be finite and > 0, got {0} s")]
    BadTimeStep(f64),
    /// The integration produced NaN or infinity.
    #[error("the plant state became non-finite at t = {time} s")]
    NonFiniteState {
        /// Simulated time of the failed step's start, s.
        time: f64,
    },
    /// The implicit integrator's matrix was singular.
    #[error("the integrator failed at t = {time} s: {source}")]
    Solver {
        /// Simulated time of the failed step's start, s.
        time: f64,
        /// The cause.
        source: crate::solver::SingularMatrix,
    },
}

/// A simulated machine. See the [module docs](self).
///
/// Implementations must be deterministic: the same sequence of calls gives bit-identical
/// outputs. They must not read clocks, sleep, spawn threads or do I/O.
pub trait Plant: Send {
    /// The registry name of the plant type, e.g. `bench_cylinder`.
    fn type_name(&self) -> &str;

    /// The declared ports.
    fn ports(&self) -> &PortSpec;

    /// Back to the initial state (initial rod positions, pressures in equilibrium with the
    /// load, valves centred), simulated time 0, all faults cleared, noise generators
    /// re-seeded with the current seed.
    fn reset(&mut self);

    /// Advances by `dt` seconds with `inputs` (in [`PortSpec::inputs`] order) held over the
    /// step.
    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError>;

    /// Outputs as the sensors report them (faults applied), in [`PortSpec::outputs`] order.
    fn outputs(&self) -> &[f64];

    /// Outputs as they physically are (no sensor faults). Defaults to [`Plant::outputs`].
    fn true_outputs(&self) -> &[f64] {
        self.outputs()
    }

    /// Simulated time since the last reset, s (the sum of the `dt`s).
    fn time(&self) -> f64;

    /// The fault targets this plant accepts and which fault classes apply to each.
    fn fault_targets(&self) -> Vec<FaultTargetSpec> {
        Vec::new()
    }

    /// Switches a fault on (replacing one of the same class on the same target).
    fn set_fault(&mut self, target: &str, kind: FaultKind) -> Result<(), FaultError> {
        Err(FaultError::Unsupported {
            target: target.to_owned(),
            class: kind.class(),
        })
    }

    /// Switches a fault off; returns whether it was on.
    fn clear_fault(&mut self, target: &str, class: FaultClass) -> Result<bool, FaultError> {
        Err(FaultError::Unsupported {
            target: target.to_owned(),
            class,
        })
    }

    /// Switches every fault off.
    fn clear_all_faults(&mut self) {}

    /// Active faults as `(target, kind)`.
    fn active_faults(&self) -> Vec<(String, FaultKind)> {
        Vec::new()
    }

    /// Sets the seed of every random generator (sensor noise) and re-seeds them.
    fn reseed(&mut self, _seed: u64) {}

    /// The seed in force (from the parameters, or the last [`Plant::reseed`]).
    fn seed(&self) -> u64 {
        0
    }

    /// The value of the output called `name` (sensor view), if it exists.
    fn output(&self, name: &str) -> Option<f64> {
        self.ports().output_port(name).map(|i| self.outputs()[i])
    }
}

impl<P: Plant + ?Sized> Plant for Box<P> {
    fn type_name(&self) -> &str {
        (**self).type_name()
    }
    fn ports(&self) -> &PortSpec {
        (**self).ports()
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        (**self).step(dt, inputs)
    }
    fn outputs(&self) -> &[f64] {
        (**self).outputs()
    }
    fn true_outputs(&self) -> &[f64] {
        (**self).true_outputs()
    }
    fn time(&self) -> f64 {
        (**self).time()
    }
    fn fault_targets(&self) -> Vec<FaultTargetSpec> {
        (**self).fault_targets()
    }
    fn set_fault(&mut self, target: &str, kind: FaultKind) -> Result<(), FaultError> {
        (**self).set_fault(target, kind)
    }
    fn clear_fault(&mut self, target: &str, class: FaultClass) -> Result<bool, FaultError> {
        (**self).clear_fault(target, class)
    }
    fn clear_all_faults(&mut self) {
        (**self).clear_all_faults()
    }
    fn active_faults(&self) -> Vec<(String, FaultKind)> {
        (**self).active_faults()
    }
    fn reseed(&mut self, seed: u64) {
        (**self).reseed(seed)
    }
    fn seed(&self) -> u64 {
        (**self).seed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_inputs_checked() {
        let spec = PortSpec::new()
            .input("a.cmd", Unit::Volt, "command", Some((-10.0, 10.0)))
            .unwrap()
            .output("a.pos", Unit::Metre, "position", None)
            .unwrap();
        assert!(spec.clone().output("a.cmd", Unit::Volt, "", None).is_err());
        let pos = spec.output_port("a.pos").unwrap();
        assert_eq!((pos.index(), spec[pos].unit), (0, Unit::Metre));
        assert_eq!(spec.output_port("a.cmd"), None, "an input is no output");
        let cmd = spec.input_port("a.cmd").unwrap();
        assert_eq!(spec[cmd].name, "a.cmd");
        let (mut inputs, outputs) = (vec![0.0], [0.5]);
        inputs[cmd] = 1.5;
        assert_eq!(
            (inputs[cmd], outputs[..][pos], outputs[pos]),
            (1.5, 0.5, 0.5)
        );
        assert!(matches!(
            spec.check_inputs(&[]),
            Err(StepError::InputCount {
                expected: 1,
                got: 0,
                ..
            })
        ));
        let e = spec.check_inputs(&[f64::NAN]).unwrap_err();
        assert_eq!(e.to_string(), "input `a.cmd` is not finite: NaN");
        assert!(
            spec.to_string()
                .contains("| output | `a.pos` | m | position |")
        );
    }
}
