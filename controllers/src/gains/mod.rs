//! Gains files (TOML) and the algorithm registry: `pid | smbc | nndo-smbc`.
//!
//! Why strict: a gains file is written by hand or by `hil tune`, and a typo must not
//! silently run the machine on a default. The gains the paper tunes or states are
//! **required** (a missing one is an error); secondary settings have documented defaults.
//! Every value must be finite and, for gains, `>= 0`; unknown keys are errors (a misspelt
//! `k_1` is caught). Errors name the file, the line and the field, as every file the harness
//! reads does (`file.rs`: one serde type per family of laws, read through `hil_config`).
//!
//! # Format
//!
//! ```toml
//! algorithm = "nndo-smbc"    # pid | smbc | nndo-smbc
//!
//! # smbc and nndo-smbc: required
//! c = 1.0
//! h = 150.0
//! eta = 4.0
//! k1 = 456.0
//! k2 = 158.0
//! # optional
//! ki = 0.0                   # 1/s^2, integral action (crate::smbc); absent = 0, the paper's law
//! boundary_layer = 0.5       # m/s^2; absent = the paper's sgn(s)
//! observer_channel = "acceleration"   # nndo-smbc only: or "velocity" (crate::nndo)
//! start = "zero"             # or "bumpless" (crate::smbc, "Bumpless start")
//! pressure_filter_hz = 20.0  # Hz, low-pass on the pressures; absent = unfiltered (crate::smbc)
//! velocity_filter_hz = 20.0  # Hz, low-pass on the velocity; absent = unfiltered
//! load_feedforward = false   # true: x3 from the pressures and the measured load force
//! model_forces = false       # true: x3 also less the model's B x2 + G (crate::smbc)
//! g3_floor_fraction = 0.05
//! output_limit = 10.0
//!
//! [model]                    # optional, every field defaults (crate::model)
//! moving_mass = 833.0
//!
//! [observer]                 # nndo-smbc only, optional (crate::nndo)
//! bandwidth = 80.0
//! ```
//!
//! ```toml
//! algorithm = "pid"
//! kp = 3000.0                # required
//! ki = 50.0                  # required
//! kd = 10.0                  # required
//! derivative_filter = 0.01   # s, optional
//! derivative_on = "error"    # or "measurement"
//! anti_windup = "conditional"   # or "back-calculation", "none"
//! tracking_time = 0.45       # s, optional (back-calculation)
//! output_limit = 10.0
//! ```

mod file;

use std::fmt;
use std::str::FromStr;

use toml::{Table, Value};

use crate::Controller;
use crate::nndo::{NndoSmbc, NndoSmbcParams, ObserverParams};
use crate::pid::{AntiWindup, DerivativeOn, Pid, PidParams};
use crate::smbc::{Smbc, SmbcParams};

/// A bad gains file or parameter value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GainsError {
    /// A gains file's error: file, line, field, message, as for every file the harness
    /// reads.
    #[error("{0}")]
    File(#[from] hil_config::ConfigError),
    /// A field has a bad value.
    #[error("{}`{field}` = {value}: {reason}", prefix(.source_name))]
    Invalid {
        /// File name, empty when not from a file.
        source_name: String,
        /// The field.
        field: String,
        /// Its value.
        value: f64,
        /// What is wrong.
        reason: String,
    },
    /// A field of the wrong type, or an unknown field.
    #[error("{}`{field}`: {reason}", prefix(.source_name))]
    Field {
        /// File name, empty when not from a file.
        source_name: String,
        /// The field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// An algorithm name that is not registered.
    #[error("{}unknown algorithm `{name}` (valid: {})", prefix(.source_name), Algorithm::NAMES.join(", "))]
    UnknownAlgorithm {
        /// File name, empty when not from a file.
        source_name: String,
        /// The name given.
        name: String,
    },
}

fn prefix(source: &str) -> String {
    if source.is_empty() {
        String::new()
    } else {
        format!("{source}: ")
    }
}

impl GainsError {
    /// An [`GainsError::Invalid`] without a source (set later by the file loader).
    pub fn invalid(field: &str, value: f64, reason: impl Into<String>) -> Self {
        Self::Invalid {
            source_name: String::new(),
            field: field.to_owned(),
            value,
            reason: reason.into(),
        }
    }

    /// The same error, attributed to `source`.
    pub fn with_source(mut self, source: &str) -> Self {
        match &mut self {
            Self::Invalid { source_name, .. }
            | Self::Field { source_name, .. }
            | Self::UnknownAlgorithm { source_name, .. } => {
                if source_name.is_empty() {
                    *source_name = source.to_owned();
                }
            }
            Self::File(_) => {}
        }
        self
    }

    /// The field the error is about, when there is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Invalid { field, .. } | Self::Field { field, .. } => Some(field),
            Self::UnknownAlgorithm { .. } => Some("algorithm"),
            Self::File(e) => Some(e.field.as_str()).filter(|f| !f.is_empty()),
        }
    }
}

/// The error for a name [`Algorithm::tunable`] does not list.
fn not_tunable(algo: Algorithm, name: &str) -> GainsError {
    GainsError::Field {
        source_name: String::new(),
        field: name.to_owned(),
        reason: format!(
            "not a tunable setting of `{algo}` (valid: {})",
            algo.tunable().join(", ")
        ),
    }
}

/// PID's gains: required, tunable, and what the paper tunes.
const PID_GAINS: [&str; 3] = ["kp", "ki", "kd"];
/// The tunable settings of the sliding-mode law ([`Algorithm::tunable`]): its required
/// gains first (`c, h, eta, k1, k2`; the paper tunes `k1, k2`), then the optional ones.
const SLIDING_MODE_TUNABLE: [&str; 8] = [
    "c",
    "h",
    "eta",
    "k1",
    "k2",
    "ki",
    "pressure_filter_hz",
    "velocity_filter_hz",
];
/// The observer's filter bandwidth `w` as a tunable setting.
const OBSERVER_BANDWIDTH: &str = "observer.bandwidth";
/// The observer's adaptation rate `lambda` as a tunable setting.
const OBSERVER_ADAPTATION_RATE: &str = "observer.adaptation_rate";
/// The law's settings, then the observer's two rates (named by their table, as in the
/// gains file and its errors); the network's grid stays a design choice (crate::nndo).
const NNDO_SMBC_TUNABLE: [&str; 10] = {
    let mut all = [""; 10];
    let mut i = 0;
    while i < SLIDING_MODE_TUNABLE.len() {
        all[i] = SLIDING_MODE_TUNABLE[i];
        i += 1;
    }
    all[8] = OBSERVER_BANDWIDTH;
    all[9] = OBSERVER_ADAPTATION_RATE;
    all
};

/// The observer's rate called `name` by a tuner, if it is one.
fn observer_rate<'a>(o: &'a mut ObserverParams, name: &str) -> Option<&'a mut f64> {
    match name {
        OBSERVER_BANDWIDTH => Some(&mut o.bandwidth),
        OBSERVER_ADAPTATION_RATE => Some(&mut o.adaptation_rate),
        _ => None,
    }
}

/// A filter corner as a tuner's start value: an off filter has none.
fn filter_corner(name: &str, fc: Option<f64>) -> Result<f64, GainsError> {
    fc.ok_or_else(|| GainsError::Field {
        source_name: String::new(),
        field: name.to_owned(),
        reason: "is off (absent) in these gains: set a start value to tune it".into(),
    })
}

/// Error unless `v` is finite.
pub(crate) fn check_finite(field: &str, v: f64) -> Result<(), GainsError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(GainsError::invalid(field, v, "must be a finite number"))
    }
}

/// Error unless `v` is finite and `>= 0`.
pub(crate) fn check_non_negative(field: &str, v: f64) -> Result<(), GainsError> {
    check_finite(field, v)?;
    if v < 0.0 {
        Err(GainsError::invalid(field, v, "must not be negative"))
    } else {
        Ok(())
    }
}

/// Error unless `v` is finite and `> 0`.
pub(crate) fn check_positive(field: &str, v: f64) -> Result<(), GainsError> {
    check_finite(field, v)?;
    if v <= 0.0 {
        Err(GainsError::invalid(field, v, "must be positive"))
    } else {
        Ok(())
    }
}

/// The registered algorithms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Algorithm {
    /// [`Pid`].
    Pid,
    /// [`Smbc`].
    Smbc,
    /// [`NndoSmbc`].
    NndoSmbc,
}

impl Algorithm {
    /// Every registered name, in order.
    pub const NAMES: [&'static str; 3] = ["pid", "smbc", "nndo-smbc"];

    /// The registry name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pid => "pid",
            Self::Smbc => "smbc",
            Self::NndoSmbc => "nndo-smbc",
        }
    }

    /// The gains a file for this algorithm must contain.
    pub fn required_gains(self) -> &'static [&'static str] {
        match self {
            Self::Pid => &PID_GAINS,
            Self::Smbc | Self::NndoSmbc => &SLIDING_MODE_TUNABLE[..5],
        }
    }

    /// What the paper tunes with its swarm (`hil tune`'s default): `kp, ki, kd` for PID,
    /// `k1, k2` for the sliding-mode laws.
    pub fn paper_tuned(self) -> &'static [&'static str] {
        match self {
            Self::Pid => &PID_GAINS,
            Self::Smbc | Self::NndoSmbc => &SLIDING_MODE_TUNABLE[3..5],
        }
    }

    /// The settings a tuner may vary ([`Gains::get`], [`Gains::set`]): the gains, and for
    /// the sliding-mode laws their measurement filters' corners (Hz), which are as much a
    /// part of the law's design as its gains (docs/paper.md); for NNDO-SMBC also the
    /// observer's bandwidth `w` (rad/s) and adaptation rate `lambda`, two of the open
    /// parameters the paper does not give.
    pub fn tunable(self) -> &'static [&'static str] {
        match self {
            Self::Pid => &PID_GAINS,
            Self::Smbc => &SLIDING_MODE_TUNABLE,
            Self::NndoSmbc => &NNDO_SMBC_TUNABLE,
        }
    }

    /// The paper's gains for this algorithm.
    pub fn paper_gains(self) -> Gains {
        match self {
            Self::Pid => Gains::Pid(PidParams::default()),
            Self::Smbc => Gains::Smbc(SmbcParams::default()),
            Self::NndoSmbc => Gains::NndoSmbc(NndoSmbcParams::default()),
        }
    }
}

impl fmt::Display for Algorithm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Algorithm {
    type Err = GainsError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pid" => Ok(Self::Pid),
            "smbc" => Ok(Self::Smbc),
            "nndo-smbc" => Ok(Self::NndoSmbc),
            _ => Err(GainsError::UnknownAlgorithm {
                source_name: String::new(),
                name: s.to_owned(),
            }),
        }
    }
}

/// The gains of one algorithm.
#[derive(Debug, Clone, PartialEq)]
pub enum Gains {
    /// PID.
    Pid(PidParams),
    /// SMBC.
    Smbc(SmbcParams),
    /// NNDO-SMBC.
    NndoSmbc(NndoSmbcParams),
}

impl Gains {
    /// The algorithm these gains are for.
    pub fn algorithm(&self) -> Algorithm {
        match self {
            Self::Pid(_) => Algorithm::Pid,
            Self::Smbc(_) => Algorithm::Smbc,
            Self::NndoSmbc(_) => Algorithm::NndoSmbc,
        }
    }

    /// Parses a gains file whose `algorithm` key selects the algorithm. `source_name`
    /// (usually the path) prefixes every error message.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, GainsError> {
        file::parse(text, source_name, None)
    }

    /// Parses a gains file for a given algorithm (`--algo`): the `algorithm` key may be
    /// absent, and must match when present.
    pub fn from_toml_str_for(
        algorithm: Algorithm,
        text: &str,
        source_name: &str,
    ) -> Result<Self, GainsError> {
        file::parse(text, source_name, Some(algorithm))
    }

    /// Builds the controller.
    pub fn build(&self) -> Result<Box<dyn Controller>, GainsError> {
        Ok(match self {
            Self::Pid(p) => Box::new(Pid::new(*p)?),
            Self::Smbc(p) => Box::new(Smbc::new(*p)?),
            Self::NndoSmbc(p) => Box::new(NndoSmbc::new(*p)?),
        })
    }

    /// Reads one tunable setting by name ([`Algorithm::tunable`]: the names [`Gains::set`]
    /// accepts). A measurement filter that is off has no value to start a search from, and
    /// is an error saying so.
    pub fn get(&self, name: &str) -> Result<f64, GainsError> {
        if let Self::NndoSmbc(p) = self
            && let Some(v) = observer_rate(&mut p.observer.clone(), name)
        {
            return Ok(*v);
        }
        let value = match self {
            Self::Pid(p) => match name {
                "kp" => Some(p.kp),
                "ki" => Some(p.ki),
                "kd" => Some(p.kd),
                _ => None,
            },
            Self::Smbc(p) | Self::NndoSmbc(NndoSmbcParams { smbc: p, .. }) => match name {
                "c" => Some(p.c),
                "h" => Some(p.h),
                "eta" => Some(p.eta),
                "k1" => Some(p.k1),
                "k2" => Some(p.k2),
                "ki" => Some(p.ki),
                "pressure_filter_hz" => return filter_corner(name, p.pressure_filter_hz),
                "velocity_filter_hz" => return filter_corner(name, p.velocity_filter_hz),
                _ => None,
            },
        };
        value.ok_or_else(|| not_tunable(self.algorithm(), name))
    }

    /// Sets one tunable setting by name (what a tuner varies, e.g. `k1`; a filter corner
    /// turns that filter on); the result is validated, and on an error the gains are left
    /// unchanged.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), GainsError> {
        let mut next = self.clone();
        next.set_unchecked_then_validate(name, value)?;
        *self = next;
        Ok(())
    }

    fn set_unchecked_then_validate(&mut self, name: &str, value: f64) -> Result<(), GainsError> {
        let algo = self.algorithm();
        let unknown = || Err(not_tunable(algo, name));
        if let Self::NndoSmbc(p) = self
            && let Some(v) = observer_rate(&mut p.observer, name)
        {
            *v = value;
            return p.observer.validate();
        }
        match self {
            Self::Pid(p) => {
                match name {
                    "kp" => p.kp = value,
                    "ki" => p.ki = value,
                    "kd" => p.kd = value,
                    _ => return unknown(),
                }
                p.validate()
            }
            Self::Smbc(p) | Self::NndoSmbc(NndoSmbcParams { smbc: p, .. }) => {
                match name {
                    "c" => p.c = value,
                    "h" => p.h = value,
                    "eta" => p.eta = value,
                    "k1" => p.k1 = value,
                    "k2" => p.k2 = value,
                    "ki" => p.ki = value,
                    "pressure_filter_hz" => p.pressure_filter_hz = Some(value),
                    "velocity_filter_hz" => p.velocity_filter_hz = Some(value),
                    _ => return unknown(),
                }
                p.validate()
            }
        }
    }

    /// The gains as a TOML gains file (the required gains and every optional setting;
    /// `[model]` and `[observer]` in full), which [`Gains::from_toml_str`] reads back.
    pub fn to_toml_string(&self) -> String {
        let mut t = Table::new();
        t.insert("algorithm".into(), self.algorithm().name().into());
        let smbc = |t: &mut Table, p: &SmbcParams| {
            for (k, v) in [
                ("c", p.c),
                ("h", p.h),
                ("eta", p.eta),
                ("k1", p.k1),
                ("k2", p.k2),
                ("ki", p.ki),
                ("g3_floor_fraction", p.g3_floor_fraction),
                ("output_limit", p.output_limit),
            ] {
                t.insert(k.into(), v.into());
            }
            if let Some(phi) = p.boundary_layer {
                t.insert("boundary_layer".into(), phi.into());
            }
            t.insert("start".into(), p.start.name().into());
            for (k, on) in [
                ("load_feedforward", p.load_feedforward),
                ("model_forces", p.model_forces),
            ] {
                if on {
                    t.insert(k.into(), true.into());
                }
            }
            for (k, fc) in [
                ("pressure_filter_hz", p.pressure_filter_hz),
                ("velocity_filter_hz", p.velocity_filter_hz),
            ] {
                if let Some(fc) = fc {
                    t.insert(k.into(), fc.into());
                }
            }
            t.insert(
                "model".into(),
                Value::try_from(p.model).expect("model serialises"),
            );
        };
        match self {
            Self::Pid(p) => {
                for (k, v) in [
                    ("kp", p.kp),
                    ("ki", p.ki),
                    ("kd", p.kd),
                    ("derivative_filter", p.derivative_filter),
                    ("output_limit", p.output_limit),
                ] {
                    t.insert(k.into(), v.into());
                }
                let on = match p.derivative_on {
                    DerivativeOn::Error => "error",
                    DerivativeOn::Measurement => "measurement",
                };
                t.insert("derivative_on".into(), on.into());
                let aw = match p.anti_windup {
                    AntiWindup::BackCalculation { tracking_time } => {
                        if let Some(tt) = tracking_time {
                            t.insert("tracking_time".into(), tt.into());
                        }
                        "back-calculation"
                    }
                    AntiWindup::Conditional => "conditional",
                    AntiWindup::None => "none",
                };
                t.insert("anti_windup".into(), aw.into());
            }
            Self::Smbc(p) => smbc(&mut t, p),
            Self::NndoSmbc(p) => {
                smbc(&mut t, &p.smbc);
                t.insert(
                    "observer_channel".into(),
                    p.smbc.estimate_channel.name().into(),
                );
                t.insert(
                    "observer".into(),
                    Value::try_from(p.observer).expect("observer serialises"),
                );
            }
        }
        toml::to_string(&t).expect("a table serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smbc::{EstimateChannel, Start};

    const SMBC: &str = "c = 1.0\nh = 150.0\neta = 4.0\nk1 = 1000.0\nk2 = 12.0\n";

    #[test]
    fn integral_gain_and_observer_channel_are_read_and_written_back() {
        let text = format!(
            "algorithm = \"nndo-smbc\"\n{SMBC}ki = 850.0\nobserver_channel = \"velocity\"\n"
        );
        let g = Gains::from_toml_str(&text, "g.toml").unwrap();
        let Gains::NndoSmbc(p) = &g else {
            panic!("{g:?}")
        };
        assert_eq!(p.smbc.ki, 850.0);
        assert_eq!(p.smbc.estimate_channel, EstimateChannel::Velocity);
        assert_eq!(g.get("ki").unwrap(), 850.0);
        let back = Gains::from_toml_str(&g.to_toml_string(), "back.toml").unwrap();
        assert_eq!(back, g);
        // Absent: the paper's law and observer.
        let paper =
            Gains::from_toml_str(&format!("algorithm = \"nndo-smbc\"\n{SMBC}"), "p").unwrap();
        let Gains::NndoSmbc(p) = &paper else { panic!() };
        assert_eq!(p.smbc.ki, 0.0);
        assert_eq!(p.smbc.estimate_channel, EstimateChannel::Acceleration);
    }

    #[test]
    fn bad_integral_gain_or_channel_is_refused_with_its_field() {
        let neg = format!("algorithm = \"smbc\"\n{SMBC}ki = -1.0\n");
        let e = Gains::from_toml_str(&neg, "g.toml").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("g.toml:7: ki: must not be negative"),
            "{e}"
        );
        let bad = format!("algorithm = \"nndo-smbc\"\n{SMBC}observer_channel = \"pressure\"\n");
        let e = Gains::from_toml_str(&bad, "g.toml").unwrap_err();
        assert_eq!(e.field(), Some("observer_channel"), "{e}");
        assert!(e.to_string().contains("acceleration, velocity"), "{e}");
        // The plain SMBC has no observer: the key is unknown there.
        let smbc = format!("algorithm = \"smbc\"\n{SMBC}observer_channel = \"velocity\"\n");
        let e = Gains::from_toml_str(&smbc, "g.toml").unwrap_err();
        assert_eq!(e.field(), Some("observer_channel"), "{e}");
        let mut g = Gains::from_toml_str(&format!("algorithm = \"smbc\"\n{SMBC}"), "g").unwrap();
        assert!(g.set("ki", f64::NAN).is_err());
        g.set("ki", 5.0).unwrap();
        assert_eq!(g.get("ki").unwrap(), 5.0);
    }

    #[test]
    fn the_observers_rates_are_tunable_for_nndo_smbc_only() {
        let mut g =
            Gains::from_toml_str(&format!("algorithm = \"nndo-smbc\"\n{SMBC}"), "g").unwrap();
        let d = ObserverParams::default();
        assert_eq!(g.get("observer.bandwidth").unwrap(), d.bandwidth);
        assert_eq!(
            g.get("observer.adaptation_rate").unwrap(),
            d.adaptation_rate
        );
        g.set("observer.bandwidth", 40.0).unwrap();
        g.set("observer.adaptation_rate", 76.5).unwrap();
        let Gains::NndoSmbc(p) = &g else { panic!() };
        assert_eq!(
            (p.observer.bandwidth, p.observer.adaptation_rate),
            (40.0, 76.5)
        );
        let back = Gains::from_toml_str(&g.to_toml_string(), "back").unwrap();
        assert_eq!(back, g, "written back as [observer]");
        let bad = g.clone().set("observer.bandwidth", -1.0).unwrap_err();
        assert_eq!(bad.field(), Some("observer.bandwidth"));
        assert!(g.set("observer.bandwidth", f64::NAN).is_err());
        assert_eq!(
            g.get("observer.bandwidth").unwrap(),
            40.0,
            "unchanged on an error"
        );
        assert!(
            Algorithm::NndoSmbc
                .tunable()
                .ends_with(&["observer.bandwidth", "observer.adaptation_rate"])
        );
        let mut smbc = Gains::from_toml_str(&format!("algorithm = \"smbc\"\n{SMBC}"), "s").unwrap();
        let err = smbc.set("observer.bandwidth", 40.0).unwrap_err();
        assert!(
            err.to_string().contains("not a tunable setting of `smbc`"),
            "{err}"
        );
        let valid = err.to_string().split("valid:").nth(1).unwrap().to_owned();
        assert!(!valid.contains("observer."), "smbc's valid list: {err}");
        assert!(smbc.get("observer.adaptation_rate").is_err());
    }

    #[test]
    fn filter_corners_are_tunable_once_they_are_on() {
        let mut g =
            Gains::from_toml_str(&format!("algorithm = \"nndo-smbc\"\n{SMBC}"), "g").unwrap();
        let off = g.get("velocity_filter_hz").unwrap_err();
        assert_eq!(off.field(), Some("velocity_filter_hz"));
        assert!(off.to_string().contains("is off"), "{off}");
        g.set("velocity_filter_hz", 12.0).unwrap();
        assert_eq!(g.get("velocity_filter_hz").unwrap(), 12.0);
        let Gains::NndoSmbc(p) = &g else { panic!() };
        assert_eq!(p.smbc.velocity_filter_hz, Some(12.0));
        assert!(g.set("pressure_filter_hz", 0.0).is_err(), "validated: > 0");
        assert!(
            g.get("pressure_filter_hz").is_err(),
            "a refused set leaves the gains as they were"
        );
        let unknown = g.get("k3").unwrap_err().to_string();
        assert!(
            unknown
                .contains("valid: c, h, eta, k1, k2, ki, pressure_filter_hz, velocity_filter_hz"),
            "{unknown}"
        );
        let mut pid = Algorithm::Pid.paper_gains();
        assert_eq!(
            pid.set("velocity_filter_hz", 10.0).unwrap_err().field(),
            Some("velocity_filter_hz")
        );
    }

    #[test]
    fn start_filters_load_feedforward_and_model_forces_are_read_checked_and_written_back() {
        let text = format!(
            "algorithm = \"smbc\"\n{SMBC}start = \"bumpless\"\npressure_filter_hz = 5.0\nvelocity_filter_hz = 15.0\n"
        );
        let g = Gains::from_toml_str(&text, "g.toml").unwrap();
        let Gains::Smbc(p) = &g else { panic!("{g:?}") };
        assert_eq!(p.start, Start::Bumpless);
        assert_eq!(p.pressure_filter_hz, Some(5.0));
        assert_eq!(p.velocity_filter_hz, Some(15.0));
        assert_eq!(Gains::from_toml_str(&g.to_toml_string(), "b").unwrap(), g);
        let paper = Gains::from_toml_str(&format!("algorithm = \"smbc\"\n{SMBC}"), "p").unwrap();
        let Gains::Smbc(p) = &paper else { panic!() };
        assert_eq!((p.start, p.pressure_filter_hz), (Start::Zero, None));
        assert!(
            !p.load_feedforward,
            "absent: x3 from the pressures alone, as before"
        );
        assert!(
            !p.model_forces,
            "absent: friction and weight in d, as before"
        );
        let lf = format!(
            "algorithm = \"nndo-smbc\"\n{SMBC}load_feedforward = true\nmodel_forces = true\n[model]\nweight = 500.0\n"
        );
        let g = Gains::from_toml_str(&lf, "g.toml").unwrap();
        let Gains::NndoSmbc(p) = &g else {
            panic!("{g:?}")
        };
        assert!(p.smbc.load_feedforward && p.smbc.model_forces);
        assert_eq!(p.smbc.model.weight, 500.0);
        assert_eq!(Gains::from_toml_str(&g.to_toml_string(), "b").unwrap(), g);
        for (bad, field) in [
            ("start = \"warm\"\n", "start"),
            ("pressure_filter_hz = -1.0\n", "pressure_filter_hz"),
            ("pressure_filter_hz = nan\n", "pressure_filter_hz"),
            ("velocity_filter_hz = 0.0\n", "velocity_filter_hz"),
            ("load_feedforward = 1\n", "load_feedforward"),
            ("model_forces = \"yes\"\n", "model_forces"),
            ("[model]\nweight = inf\n", "model.weight"),
        ] {
            let text = format!("algorithm = \"nndo-smbc\"\n{SMBC}{bad}");
            let e = Gains::from_toml_str(&text, "g.toml").unwrap_err();
            assert_eq!(e.field(), Some(field), "{e}");
        }
    }
}
