//! Plants chosen by name, with parameters from TOML plus overrides.
//!
//! # Why a registry
//!
//! Scenarios say `plant = "bench_cylinder"` and a parameter file; the runner must not
//! contain a `match` over plant types, and a third party must be able to add a plant
//! without touching this crate (see `examples/custom_plant.rs`). An unknown name is refused
//! with the list of valid ones.
//!
//! Every plant the registry builds is wrapped in a
//! [`SensorFaultLayer`], so sensor faults work on every
//! plant, built-in or not.
//!
//! ```
//! use plant_models::{Plant, ParamDoc, Registry};
//! let registry = Registry::with_builtins();
//! let doc = ParamDoc::defaults().with_overrides(&["load.moving_mass = 600.0"]).unwrap();
//! let mut plant = registry.create("bench_cylinder", &doc).unwrap();
//! plant.step(0.002, &[1.0, 0.0]).unwrap();
//! assert!(plant.output("bucket.position").is_some());
//! let err = registry.create("excavatr", &doc).err().unwrap();
//! assert!(err.to_string().contains("valid plants: bench_cylinder, excavator"));
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use crate::config::{ConfigError, ParamDoc};
use crate::faults::SensorFaultLayer;
use crate::plant::Plant;

/// Builds a plant from its parameter document.
pub type PlantFactory = dyn Fn(&ParamDoc) -> Result<Box<dyn Plant>, ConfigError> + Send + Sync;

/// Why a plant could not be built or registered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegistryError {
    /// No plant of that name.
    #[error("unknown plant `{name}`; valid plants: {}", valid.join(", "))]
    UnknownPlant {
        /// The name asked for.
        name: String,
        /// The registered names.
        valid: Vec<String>,
    },
    /// A plant of that name is already registered.
    #[error("plant `{0}` is already registered")]
    Duplicate(String),
    /// Plant names are lowercase identifiers.
    #[error("invalid plant name {0:?}: use a lowercase identifier (a-z, 0-9, _)")]
    InvalidName(String),
    /// The parameters are bad.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

struct Entry {
    description: String,
    factory: Box<PlantFactory>,
}

/// Named plant factories.
pub struct Registry {
    entries: BTreeMap<String, Entry>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Registry")
            .field("plants", &self.names())
            .finish()
    }
}

impl Default for Registry {
    fn default() -> Self {
        Self::with_builtins()
    }
}

impl Registry {
    /// A registry with no plants.
    pub fn empty() -> Self {
        Self {
            entries: BTreeMap::new(),
        }
    }

    /// A registry with this crate's plants: `bench_cylinder` and `excavator`.
    pub fn with_builtins() -> Self {
        let mut r = Self::empty();
        r.register(
            crate::bench_cylinder::NAME,
            "the paper's single-cylinder bench rig (63/30/400 mm, 3 Hz valve, lumped load)",
            |doc| {
                Ok(Box::new(crate::bench_cylinder::BenchCylinder::from_doc(
                    doc,
                )?))
            },
        )
        .expect("built-in names are valid and distinct");
        r.register(
            crate::excavator::NAME,
            "a 2 t mini-excavator from a URDF (rapier multibody): boom, arm, bucket cylinders",
            |doc| Ok(Box::new(crate::excavator::Excavator::from_doc(doc)?)),
        )
        .expect("built-in names are valid and distinct");
        r
    }

    /// Registers a plant type under `name`.
    pub fn register<F>(
        &mut self,
        name: &str,
        description: &str,
        factory: F,
    ) -> Result<(), RegistryError>
    where
        F: Fn(&ParamDoc) -> Result<Box<dyn Plant>, ConfigError> + Send + Sync + 'static,
    {
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        {
            return Err(RegistryError::InvalidName(name.to_owned()));
        }
        if self.entries.contains_key(name) {
            return Err(RegistryError::Duplicate(name.to_owned()));
        }
        self.entries.insert(
            name.to_owned(),
            Entry {
                description: description.to_owned(),
                factory: Box::new(factory),
            },
        );
        Ok(())
    }

    /// Registered names, sorted.
    pub fn names(&self) -> Vec<&str> {
        self.entries.keys().map(String::as_str).collect()
    }

    /// `(name, description)` of every registered plant, sorted by name.
    pub fn describe(&self) -> Vec<(&str, &str)> {
        self.entries
            .iter()
            .map(|(k, e)| (k.as_str(), e.description.as_str()))
            .collect()
    }

    /// Builds the plant `name` from `doc`, wrapped in a sensor-fault layer.
    pub fn create(&self, name: &str, doc: &ParamDoc) -> Result<Box<dyn Plant>, RegistryError> {
        let entry = self
            .entries
            .get(name)
            .ok_or_else(|| RegistryError::UnknownPlant {
                name: name.to_owned(),
                valid: self.entries.keys().cloned().collect(),
            })?;
        let plant = (entry.factory)(doc)?;
        Ok(Box::new(SensorFaultLayer::new(plant)))
    }

    /// Builds the plant `name` from a parameter file (or the built-in defaults when `file`
    /// is `None`) and `path.to.param = value` overrides.
    pub fn create_from_file<S: AsRef<str>>(
        &self,
        name: &str,
        file: Option<&Path>,
        overrides: &[S],
    ) -> Result<Box<dyn Plant>, RegistryError> {
        if !self.entries.contains_key(name) {
            return Err(RegistryError::UnknownPlant {
                name: name.to_owned(),
                valid: self.entries.keys().cloned().collect(),
            });
        }
        let doc = match file {
            Some(path) => ParamDoc::from_file(path)?,
            None => ParamDoc::defaults(),
        }
        .with_overrides(overrides)?;
        self.create(name, &doc)
    }
}
