//! Reading a gains file: one serde type per family of laws, with unknown keys refused by
//! serde and every error placed on its line by the config layer ([`hil_config`]).
//!
//! The `algorithm` key is read first, alone, and picks the type the whole file is then
//! read as. Serde's internally tagged enums would do this in one step, but they buffer
//! the document and lose the positions of its keys, so their errors could not say on
//! which line a field is.

use hil_config::{ConfigError, Locator, ParamDoc};
use serde::Deserialize;

use super::{Algorithm, Gains, GainsError};
use crate::model::PlantModel;
use crate::nndo::{NndoSmbcParams, ObserverParams};
use crate::pid::{AntiWindup, DerivativeOn, PidParams};
use crate::smbc::{EstimateChannel, SmbcParams, Start};

/// The `algorithm` key alone: every other key is for the algorithm's type to judge.
#[derive(Deserialize)]
struct Head {
    algorithm: Option<String>,
}

/// A PID gains file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PidFile {
    #[serde(rename = "algorithm")]
    _algorithm: Option<String>,
    kp: Option<f64>,
    ki: Option<f64>,
    kd: Option<f64>,
    derivative_filter: Option<f64>,
    derivative_on: Option<DerivativeOnName>,
    anti_windup: Option<AntiWindupName>,
    tracking_time: Option<f64>,
    output_limit: Option<f64>,
}

#[derive(Deserialize)]
#[serde(rename_all = "lowercase")]
enum DerivativeOnName {
    Error,
    Measurement,
}

#[derive(Deserialize)]
#[serde(rename_all = "kebab-case")]
enum AntiWindupName {
    BackCalculation,
    Conditional,
    None,
}

/// A sliding-mode law's gains file, its keys declared once for both laws: serde's
/// `flatten` does not work with `deny_unknown_fields`, so each law's type takes the common
/// keys from here (and its extra ones), and serde's unknown-field error lists exactly that
/// law's keys. `params` reads the common keys into the law's parameters.
macro_rules! sliding_mode_file {
    ($(#[$doc:meta])* $name:ident { $($extra:ident: $extra_ty:ty),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct $name {
            #[serde(rename = "algorithm")]
            _algorithm: Option<String>,
            c: Option<f64>,
            h: Option<f64>,
            eta: Option<f64>,
            k1: Option<f64>,
            k2: Option<f64>,
            ki: Option<f64>,
            start: Option<String>,
            boundary_layer: Option<f64>,
            pressure_filter_hz: Option<f64>,
            velocity_filter_hz: Option<f64>,
            load_feedforward: Option<bool>,
            model_forces: Option<bool>,
            g3_floor_fraction: Option<f64>,
            output_limit: Option<f64>,
            model: Option<PlantModel>,
            $($extra: $extra_ty,)*
        }

        impl $name {
            fn params(&self, loc: &Locator, required: Required<'_>) -> Result<SmbcParams, GainsError> {
                let d = SmbcParams::default();
                let start = match &self.start {
                    None => d.start,
                    Some(name) => Start::from_name(name).ok_or_else(|| {
                        loc.error("start", format!("unknown start `{name}` (valid: zero, bumpless)"))
                    })?,
                };
                let p = SmbcParams {
                    c: required(self.c, "c")?,
                    h: required(self.h, "h")?,
                    eta: required(self.eta, "eta")?,
                    k1: required(self.k1, "k1")?,
                    k2: required(self.k2, "k2")?,
                    ki: self.ki.unwrap_or(d.ki),
                    estimate_channel: d.estimate_channel,
                    start,
                    boundary_layer: self.boundary_layer,
                    pressure_filter_hz: self.pressure_filter_hz,
                    velocity_filter_hz: self.velocity_filter_hz,
                    load_feedforward: self.load_feedforward.unwrap_or(d.load_feedforward),
                    model_forces: self.model_forces.unwrap_or(d.model_forces),
                    g3_floor_fraction: self.g3_floor_fraction.unwrap_or(d.g3_floor_fraction),
                    output_limit: self.output_limit.unwrap_or(d.output_limit),
                    model: self.model.unwrap_or_default(),
                };
                p.validate().map_err(|e| place(loc, e))?;
                Ok(p)
            }
        }
    };
}

sliding_mode_file!(
    /// An SMBC gains file.
    SmbcFile {}
);

sliding_mode_file!(
    /// An NNDO-SMBC gains file: the law's keys and the observer's.
    NndoSmbcFile {
        observer_channel: Option<String>,
        observer: Option<ObserverParams>,
    }
);

/// A required gain's value, or the error that it is missing.
type Required<'a> = &'a dyn Fn(Option<f64>, &str) -> Result<f64, ConfigError>;

/// Reads `text` (named `source` in errors) as the gains of `requested`, or of the
/// algorithm its `algorithm` key names.
pub(super) fn parse(
    text: &str,
    source: &str,
    requested: Option<Algorithm>,
) -> Result<Gains, GainsError> {
    let doc = ParamDoc::from_text(source, text)?;
    let loc = doc.locator();
    let head: Head = doc.deserialize()?;
    let in_file = match head.algorithm {
        None => None,
        Some(name) => Some(name.parse::<Algorithm>().map_err(|e| place(&loc, e))?),
    };
    let algorithm = match (requested, in_file) {
        (Some(r), Some(f)) if r != f => {
            return Err(loc
                .error(
                    "algorithm",
                    format!("the file is for `{f}` but `{r}` was requested"),
                )
                .into());
        }
        (Some(a), _) | (None, Some(a)) => a,
        (None, None) => {
            return Err(loc
                .error(
                    "algorithm",
                    format!(
                        "missing: which law these gains are for (valid: {})",
                        Algorithm::NAMES.join(", ")
                    ),
                )
                .into());
        }
    };
    let required = |v: Option<f64>, key: &str| {
        v.ok_or_else(|| loc.error(key, format!("missing gain (required by `{algorithm}`)")))
    };
    let gains = match algorithm {
        Algorithm::Pid => Gains::Pid(pid(doc.deserialize()?, &loc, &required)?),
        Algorithm::Smbc => {
            let f: SmbcFile = doc.deserialize()?;
            Gains::Smbc(f.params(&loc, &required)?)
        }
        Algorithm::NndoSmbc => {
            let f: NndoSmbcFile = doc.deserialize()?;
            let mut smbc = f.params(&loc, &required)?;
            if let Some(name) = &f.observer_channel {
                smbc.estimate_channel = EstimateChannel::from_name(name).ok_or_else(|| {
                    loc.error(
                        "observer_channel",
                        format!("unknown channel `{name}` (valid: acceleration, velocity)"),
                    )
                })?;
            }
            let observer = f.observer.unwrap_or_default();
            observer.validate().map_err(|e| place(&loc, e))?;
            Gains::NndoSmbc(NndoSmbcParams { smbc, observer })
        }
    };
    Ok(gains)
}

/// A programmatic error ([`GainsError::Invalid`], [`GainsError::Field`]) found in a file's
/// values, placed on the line of its field.
fn place(loc: &Locator, e: GainsError) -> GainsError {
    GainsError::File(match e {
        GainsError::Invalid {
            field,
            value,
            reason,
            ..
        } => loc.error(field, format!("{reason}, got {value}")),
        GainsError::Field { field, reason, .. } => loc.error(field, reason),
        GainsError::UnknownAlgorithm { name, .. } => loc.error(
            "algorithm",
            format!(
                "unknown algorithm `{name}` (valid: {})",
                Algorithm::NAMES.join(", ")
            ),
        ),
        GainsError::File(e) => e,
    })
}

fn pid(f: PidFile, loc: &Locator, required: Required<'_>) -> Result<PidParams, GainsError> {
    let d = PidParams::default();
    let anti_windup = match f.anti_windup {
        Some(AntiWindupName::BackCalculation) => AntiWindup::BackCalculation {
            tracking_time: f.tracking_time,
        },
        None | Some(AntiWindupName::Conditional) => AntiWindup::Conditional,
        Some(AntiWindupName::None) => AntiWindup::None,
    };
    let p = PidParams {
        kp: required(f.kp, "kp")?,
        ki: required(f.ki, "ki")?,
        kd: required(f.kd, "kd")?,
        derivative_filter: f.derivative_filter.unwrap_or(d.derivative_filter),
        output_limit: f.output_limit.unwrap_or(d.output_limit),
        derivative_on: match f.derivative_on {
            None | Some(DerivativeOnName::Error) => DerivativeOn::Error,
            Some(DerivativeOnName::Measurement) => DerivativeOn::Measurement,
        },
        anti_windup,
    };
    if f.tracking_time.is_some() && !matches!(anti_windup, AntiWindup::BackCalculation { .. }) {
        return Err(loc
            .error(
                "tracking_time",
                "only used with anti_windup = \"back-calculation\"",
            )
            .into());
    }
    p.validate().map_err(|e| place(loc, e))?;
    Ok(p)
}
