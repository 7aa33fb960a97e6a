#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod bench_cylinder;
pub mod config;
pub mod excavator;
pub mod faults;
pub mod hydraulics;
pub mod multibody;
pub mod plant;
pub mod registry;
pub mod soil;
pub mod solver;

pub use bench_cylinder::{BenchCylinder, BenchCylinderParams};
pub use config::{ConfigError, ParamDoc};
pub use excavator::{Excavator, ExcavatorParams};
pub use faults::{
    DropoutMode, FaultClass, FaultError, FaultKind, FaultTargetSpec, SensorFaultLayer,
};
pub use plant::{InputPort, OutputPort, Plant, Port, PortSpec, StepError, Unit};
pub use registry::{PlantFactory, Registry, RegistryError};
