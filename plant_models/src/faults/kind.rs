//! The faults a schedule names (`kind = "bias"`, ...) with their parameters, their classes
//! (a fault without its parameters, to clear it or to list what a target takes), and the
//! range checks every plant applies before it takes one.

use std::fmt;

use serde::{Deserialize, Serialize};

use super::FaultError;

/// How a dropped-out sensor reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DropoutMode {
    /// `NaN`: the value is missing (the harness encodes it as invalid).
    #[default]
    Nan,
    /// The last valid reading is repeated (a frozen bus frame).
    HoldLast,
}

/// A fault and its parameters. See the [module docs](super) for targets and units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FaultKind {
    /// Constant offset on a reading.
    Bias {
        /// Offset, port units.
        bias: f64,
    },
    /// Offset growing linearly from activation.
    Drift {
        /// Rate, port units per second.
        rate: f64,
    },
    /// Gaussian noise.
    Noise {
        /// Standard deviation, port units.
        std_dev: f64,
    },
    /// Frozen reading.
    Stuck {
        /// The frozen value; `None`: the last reported value.
        #[serde(default)]
        value: Option<f64>,
    },
    /// Lost reading.
    Dropout {
        /// NaN or hold.
        #[serde(default)]
        mode: DropoutMode,
    },
    /// Spool frozen.
    ValveStuck {
        /// Normalised spool position; `None`: where it is.
        #[serde(default)]
        position: Option<f64>,
    },
    /// Spool null offset.
    ValveOffset {
        /// Offset, fraction of the spool stroke.
        offset: f64,
    },
    /// Reduced (or increased) valve gain.
    ValveGain {
        /// Factor on the spool gain.
        factor: f64,
    },
    /// Supply pressure drop.
    SupplyPressureDrop {
        /// Drop, Pa.
        drop: f64,
    },
    /// Extra cylinder leakage.
    LeakageIncrease {
        /// Extra internal (cross-piston) conductance, m^3/(s*Pa).
        #[serde(default)]
        internal: f64,
        /// Extra external (rod seal) conductance, m^3/(s*Pa).
        #[serde(default)]
        external: f64,
    },
}

/// The kind of a fault without its parameters (to clear it, or to list what a target takes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultClass {
    /// [`FaultKind::Bias`].
    Bias,
    /// [`FaultKind::Drift`].
    Drift,
    /// [`FaultKind::Noise`].
    Noise,
    /// [`FaultKind::Stuck`].
    Stuck,
    /// [`FaultKind::Dropout`].
    Dropout,
    /// [`FaultKind::ValveStuck`].
    ValveStuck,
    /// [`FaultKind::ValveOffset`].
    ValveOffset,
    /// [`FaultKind::ValveGain`].
    ValveGain,
    /// [`FaultKind::SupplyPressureDrop`].
    SupplyPressureDrop,
    /// [`FaultKind::LeakageIncrease`].
    LeakageIncrease,
}

impl FaultClass {
    /// The five sensor fault classes.
    pub const SENSOR: [FaultClass; 5] = [
        FaultClass::Bias,
        FaultClass::Drift,
        FaultClass::Noise,
        FaultClass::Stuck,
        FaultClass::Dropout,
    ];

    /// Whether this is a sensor fault (applies to output ports).
    pub fn is_sensor(self) -> bool {
        Self::SENSOR.contains(&self)
    }

    /// The snake_case name, as in fault schedules.
    pub fn name(self) -> &'static str {
        match self {
            FaultClass::Bias => "bias",
            FaultClass::Drift => "drift",
            FaultClass::Noise => "noise",
            FaultClass::Stuck => "stuck",
            FaultClass::Dropout => "dropout",
            FaultClass::ValveStuck => "valve_stuck",
            FaultClass::ValveOffset => "valve_offset",
            FaultClass::ValveGain => "valve_gain",
            FaultClass::SupplyPressureDrop => "supply_pressure_drop",
            FaultClass::LeakageIncrease => "leakage_increase",
        }
    }
}

impl fmt::Display for FaultClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FaultKind {
    /// The class of this fault.
    pub fn class(&self) -> FaultClass {
        match self {
            FaultKind::Bias { .. } => FaultClass::Bias,
            FaultKind::Drift { .. } => FaultClass::Drift,
            FaultKind::Noise { .. } => FaultClass::Noise,
            FaultKind::Stuck { .. } => FaultClass::Stuck,
            FaultKind::Dropout { .. } => FaultClass::Dropout,
            FaultKind::ValveStuck { .. } => FaultClass::ValveStuck,
            FaultKind::ValveOffset { .. } => FaultClass::ValveOffset,
            FaultKind::ValveGain { .. } => FaultClass::ValveGain,
            FaultKind::SupplyPressureDrop { .. } => FaultClass::SupplyPressureDrop,
            FaultKind::LeakageIncrease { .. } => FaultClass::LeakageIncrease,
        }
    }

    /// Checks the parameters: finite, and within their physical range.
    pub fn validate(&self) -> Result<(), FaultError> {
        let class = self.class();
        let bad = |field: &'static str, message: String| {
            Err(FaultError::InvalidValue {
                class,
                field,
                message,
            })
        };
        let finite = |field: &'static str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                bad(field, format!("must be finite, got {v}"))
            }
        };
        match *self {
            FaultKind::Bias { bias } => finite("bias", bias),
            FaultKind::Drift { rate } => finite("rate", rate),
            FaultKind::Noise { std_dev } => {
                finite("std_dev", std_dev)?;
                if std_dev < 0.0 {
                    return bad("std_dev", format!("must be >= 0, got {std_dev}"));
                }
                Ok(())
            }
            FaultKind::Stuck { value } => value.map_or(Ok(()), |v| finite("value", v)),
            FaultKind::Dropout { .. } => Ok(()),
            FaultKind::ValveStuck { position } => match position {
                Some(p) if !(p.is_finite() && (-1.0..=1.0).contains(&p)) => {
                    bad("position", format!("must be within [-1, 1], got {p}"))
                }
                _ => Ok(()),
            },
            FaultKind::ValveOffset { offset } => {
                if offset.is_finite() && (-1.0..=1.0).contains(&offset) {
                    Ok(())
                } else {
                    bad("offset", format!("must be within [-1, 1], got {offset}"))
                }
            }
            FaultKind::ValveGain { factor } => {
                if factor.is_finite() && factor >= 0.0 {
                    Ok(())
                } else {
                    bad("factor", format!("must be >= 0, got {factor}"))
                }
            }
            FaultKind::SupplyPressureDrop { drop } => {
                if drop.is_finite() && drop >= 0.0 {
                    Ok(())
                } else {
                    bad("drop", format!("must be >= 0 Pa, got {drop}"))
                }
            }
            FaultKind::LeakageIncrease { internal, external } => {
                for (field, v) in [("internal", internal), ("external", external)] {
                    if !(v.is_finite() && v >= 0.0) {
                        return bad(field, format!("must be >= 0 m^3/(s*Pa), got {v}"));
                    }
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_kinds_deserialise_from_toml() {
        #[derive(Deserialize)]
        struct F {
            fault: Vec<FaultKind>,
        }
        let f: F = toml::from_str(
            r#"
            [[fault]]
            kind = "bias"
            bias = 0.01
            [[fault]]
            kind = "dropout"
            [[fault]]
            kind = "leakage_increase"
            internal = 1e-11
            "#,
        )
        .unwrap();
        assert_eq!(f.fault[0], FaultKind::Bias { bias: 0.01 });
        assert_eq!(
            f.fault[1],
            FaultKind::Dropout {
                mode: DropoutMode::Nan
            }
        );
        assert_eq!(f.fault[2].class(), FaultClass::LeakageIncrease);
        let bad: Result<F, _> =
            toml::from_str("[[fault]]\nkind = \"bias\"\nbias = 1.0\nbogus = 2\n");
        assert!(bad.is_err());
    }

    #[test]
    fn invalid_values_are_rejected() {
        assert!(FaultKind::Noise { std_dev: -1.0 }.validate().is_err());
        assert!(FaultKind::Bias { bias: f64::NAN }.validate().is_err());
        assert!(FaultKind::ValveGain { factor: 0.5 }.validate().is_ok());
    }
}
