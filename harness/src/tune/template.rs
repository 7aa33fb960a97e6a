//! The start gains as the template of every evaluation's gains file: a registered
//! algorithm's [`Gains`], checked by their own rules, or any TOML table for a controller
//! that is not ours.

use std::path::Path;

use controllers::{Algorithm, Gains, GainsError};

use super::{TuneError, io_err};

/// The start gains, used as the template of every evaluation's gains file.
#[derive(Debug, Clone, PartialEq)]
// One per tuning, cloned per evaluation at most: the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum GainsTemplate {
    /// A gains file of a registered algorithm.
    Typed(Gains),
    /// Any TOML table (a controller that is not ours).
    Generic {
        /// The table.
        table: toml::Table,
        /// The file it came from.
        source_name: String,
    },
}

impl GainsTemplate {
    /// Reads a gains file. `algorithm` (`--algo`) must be a registered name; without it, a
    /// file with an `algorithm` key is read as that algorithm's gains, and one without as
    /// a generic table.
    pub fn load(path: &Path, algorithm: Option<&str>) -> Result<Self, TuneError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let name = path.display().to_string();
        if let Some(a) = algorithm {
            let algo: Algorithm = a.parse().map_err(|e: GainsError| e.with_source(&name))?;
            return Ok(Self::Typed(Gains::from_toml_str_for(algo, &text, &name)?));
        }
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            GainsError::File(hil_config::Locator::new(name.clone(), text.as_str()).toml_error(&e))
        })?;
        if table.contains_key("algorithm") {
            Ok(Self::Typed(Gains::from_toml_str(&text, &name)?))
        } else {
            Ok(Self::Generic {
                table,
                source_name: name,
            })
        }
    }

    /// The algorithm, for a registered one.
    pub fn algorithm(&self) -> Option<Algorithm> {
        match self {
            Self::Typed(g) => Some(g.algorithm()),
            Self::Generic { .. } => None,
        }
    }

    /// What the paper tunes by default: `k1, k2` for the sliding-mode laws, `kp, ki, kd`
    /// for PID; a generic controller has no default.
    pub fn default_params(&self) -> Option<Vec<String>> {
        let names = self.algorithm()?.paper_tuned();
        Some(names.iter().map(|s| s.to_string()).collect())
    }

    /// The value of a parameter; an unknown name, or (generic) a missing, non-numeric,
    /// negative or non-finite value is an error naming the file and the field.
    pub fn get(&self, name: &str) -> Result<f64, TuneError> {
        match self {
            Self::Typed(g) => Ok(g.get(name)?),
            Self::Generic { table, source_name } => {
                let fail = |m: &str| TuneError::Template {
                    file: source_name.clone(),
                    field: name.to_string(),
                    message: m.to_string(),
                };
                let v = match table.get(name) {
                    None => return Err(fail("missing (a tuned parameter needs a start value)")),
                    Some(toml::Value::Float(x)) => *x,
                    Some(toml::Value::Integer(i)) => *i as f64,
                    Some(other) => {
                        return Err(fail(&format!(
                            "must be a number, got a {}",
                            other.type_str()
                        )));
                    }
                };
                if !v.is_finite() {
                    return Err(fail(&format!("{v}: must be a finite number")));
                }
                if v < 0.0 {
                    return Err(fail(&format!("{v}: must not be negative")));
                }
                Ok(v)
            }
        }
    }

    /// A copy with the parameters set.
    pub fn with(&self, names: &[String], values: &[f64]) -> Result<Self, TuneError> {
        let mut out = self.clone();
        for (n, v) in names.iter().zip(values) {
            match &mut out {
                Self::Typed(g) => g.set(n, *v)?,
                Self::Generic { table, .. } => {
                    table.insert(n.clone(), toml::Value::Float(*v));
                }
            }
        }
        Ok(out)
    }

    /// The gains file text.
    pub fn to_toml_string(&self) -> String {
        match self {
            Self::Typed(g) => g.to_toml_string(),
            Self::Generic { table, .. } => toml::to_string(table).expect("a table serialises"),
        }
    }
}
