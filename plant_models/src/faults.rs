//! Plant faults: sensor faults for any plant, valve/supply/leakage faults inside plants.
//!
//! # Why two places
//!
//! A sensor fault changes what a sensor *reports*, not the physics, so it can be applied to
//! any plant's declared outputs without knowing the plant: [`SensorFaultLayer`] is a
//! decorator that the [registry](crate::registry) puts around every plant it builds, so a
//! third-party plant gets bias, drift, noise, stuck and dropout for free. Valve, supply and
//! leakage faults change the physics and live inside the plant
//! ([`ActuatorFaults`]); the layer forwards them. A plant with several valve-controlled
//! cylinders names their targets with one [`ActuatorFaultTargets`] each (`<cyl>.valve`,
//! `<cyl>.cylinder`) plus the shared [`supply_target`], and checks requests with
//! [`check_target`] (the excavator does).
//!
//! The runner switches faults on and off between steps, at any time, with
//! [`Plant::set_fault`] and [`Plant::clear_fault`]; a fault set between steps shows in the
//! outputs after the next step. [`FaultKind`] deserialises from TOML/JSON (`kind =
//! "bias"`, ...) for fault schedules.
//!
//! # Semantics
//!
//! | kind | target | effect | parameters |
//! |---|---|---|---|
//! | `bias` | output port | reading + `bias` | port units |
//! | `drift` | output port | reading + `rate * (t - t_on)` | port units per s |
//! | `noise` | output port | reading + N(0, `std_dev`^2), seeded | port units |
//! | `stuck` | output port | reading frozen at `value`, or at the last reported value | port units |
//! | `dropout` | output port | reading lost: `NaN` (mode `nan`, default) or the last valid reading held (mode `hold_last`) | - |
//! | `valve_stuck` | `<cyl>.valve` | spool frozen at `position` (normalised) or where it is | - |
//! | `valve_offset` | `<cyl>.valve` | spool null shifted by `offset` (fraction of stroke) | - |
//! | `valve_gain` | `<cyl>.valve` | spool gain times `factor` (e.g. 0.5: weak solenoid) | - |
//! | `supply_pressure_drop` | `supply` | supply pressure lowered by `drop` (floored at return) | Pa |
//! | `leakage_increase` | `<cyl>.cylinder` | `internal` added to the cross-piston and `external` to the rod-seal leakage conductance | m^3/(s*Pa) |
//!
//! Sensor faults on one port combine in this order: stuck replaces the reading, then bias,
//! drift and noise are added, then dropout replaces the result. Dropout with `nan` is how
//! the harness learns "sensor value missing/invalid": the DBC encoder sends the signal's
//! invalid/error code for a NaN.
//!
//! # Determinism
//!
//! Noise uses one ChaCha8 stream per output port, seeded from the plant's seed and the
//! port's index, created at reset: the same seed and the same calls give bit-identical
//! noise, and switching noise on for one port does not change another port's sequence.
//! Gaussian samples come from the Box-Muller transform (one sample per draw).

use std::fmt;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::hydraulics::{ActuatorFaults, Supply};
use crate::plant::{Plant, PortSpec, StepError};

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

/// A fault and its parameters. See the [module docs](self) for targets and units.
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

/// A target a plant accepts faults on, and which classes.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultTargetSpec {
    /// Target name: an output port (`bucket.position`), `bucket.valve`, `bucket.cylinder`,
    /// `supply`, ...
    pub name: String,
    /// The fault classes it accepts.
    pub classes: Vec<FaultClass>,
}

/// A fault the plant cannot apply.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// No such target.
    #[error("unknown fault target `{target}`; valid targets: {}", valid.join(", "))]
    UnknownTarget {
        /// The target asked for.
        target: String,
        /// The plant's targets.
        valid: Vec<String>,
    },
    /// The target exists but does not take this class of fault.
    #[error("fault `{class}` does not apply to `{target}`; it takes: {}", accepted.iter().map(|c| c.name()).collect::<Vec<_>>().join(", "))]
    WrongClass {
        /// The target.
        target: String,
        /// The class asked for.
        class: FaultClass,
        /// What the target takes.
        accepted: Vec<FaultClass>,
    },
    /// A fault parameter is out of range.
    #[error("fault `{class}`: {field}: {message}")]
    InvalidValue {
        /// The class.
        class: FaultClass,
        /// The parameter.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The plant implements no faults of this class.
    #[error("this plant does not support fault `{class}` on `{target}`")]
    Unsupported {
        /// The target.
        target: String,
        /// The class.
        class: FaultClass,
    },
}

/// The physical fault targets of one valve-controlled cylinder: `<name>.valve` (stuck,
/// offset, gain) and `<name>.cylinder` (leakage), applied to its
/// [`ActuatorFaults`]. A multi-cylinder plant keeps one per cylinder and offers the shared
/// [`supply_target`] once.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActuatorFaultTargets {
    /// `<name>.valve`.
    pub valve: String,
    /// `<name>.cylinder`.
    pub cylinder: String,
}

impl ActuatorFaultTargets {
    /// The classes a `<name>.valve` target takes.
    pub const VALVE_CLASSES: [FaultClass; 3] = [
        FaultClass::ValveStuck,
        FaultClass::ValveOffset,
        FaultClass::ValveGain,
    ];

    /// The targets of cylinder `name`.
    pub fn new(name: &str) -> Self {
        Self {
            valve: format!("{name}.valve"),
            cylinder: format!("{name}.cylinder"),
        }
    }

    /// Both target specs (valve, then cylinder).
    pub fn specs(&self) -> [FaultTargetSpec; 2] {
        [
            FaultTargetSpec {
                name: self.valve.clone(),
                classes: Self::VALVE_CLASSES.to_vec(),
            },
            FaultTargetSpec {
                name: self.cylinder.clone(),
                classes: vec![FaultClass::LeakageIncrease],
            },
        ]
    }

    /// Whether `target` is one of these two.
    pub fn owns(&self, target: &str) -> bool {
        target == self.valve || target == self.cylinder
    }

    /// Applies an actuator fault (already checked against [`check_target`]); `spool_now`
    /// is the normalised spool position a `valve_stuck` without a position freezes.
    ///
    /// # Panics
    ///
    /// On a sensor or supply class (the caller's target check admits neither here).
    pub fn set(faults: &mut ActuatorFaults, spool_now: f64, kind: FaultKind) {
        match kind {
            FaultKind::ValveStuck { position } => {
                faults.valve_stuck = Some(position.unwrap_or(spool_now))
            }
            FaultKind::ValveOffset { offset } => faults.valve_offset = offset,
            FaultKind::ValveGain { factor } => faults.valve_gain = factor,
            FaultKind::LeakageIncrease { internal, external } => {
                faults.extra_internal_leakage = internal;
                faults.extra_external_leakage = external;
            }
            other => unreachable!("not an actuator fault: {other:?}"),
        }
    }

    /// Clears one actuator fault class; returns whether it was active.
    ///
    /// # Panics
    ///
    /// On a sensor or supply class.
    pub fn clear(faults: &mut ActuatorFaults, class: FaultClass) -> bool {
        let healthy = ActuatorFaults::default();
        match class {
            FaultClass::ValveStuck => faults.valve_stuck.take().is_some(),
            FaultClass::ValveOffset => {
                std::mem::replace(&mut faults.valve_offset, healthy.valve_offset)
                    != healthy.valve_offset
            }
            FaultClass::ValveGain => {
                std::mem::replace(&mut faults.valve_gain, healthy.valve_gain) != healthy.valve_gain
            }
            FaultClass::LeakageIncrease => {
                let was = faults.extra_internal_leakage != healthy.extra_internal_leakage
                    || faults.extra_external_leakage != healthy.extra_external_leakage;
                faults.extra_internal_leakage = healthy.extra_internal_leakage;
                faults.extra_external_leakage = healthy.extra_external_leakage;
                was
            }
            other => unreachable!("not an actuator fault class: {other}"),
        }
    }

    /// Appends the active faults of `faults` as `(target, kind)` pairs.
    pub fn active(&self, faults: &ActuatorFaults, out: &mut Vec<(String, FaultKind)>) {
        let healthy = ActuatorFaults::default();
        if let Some(p) = faults.valve_stuck {
            out.push((
                self.valve.clone(),
                FaultKind::ValveStuck { position: Some(p) },
            ));
        }
        if faults.valve_offset != healthy.valve_offset {
            out.push((
                self.valve.clone(),
                FaultKind::ValveOffset {
                    offset: faults.valve_offset,
                },
            ));
        }
        if faults.valve_gain != healthy.valve_gain {
            out.push((
                self.valve.clone(),
                FaultKind::ValveGain {
                    factor: faults.valve_gain,
                },
            ));
        }
        if faults.extra_internal_leakage != healthy.extra_internal_leakage
            || faults.extra_external_leakage != healthy.extra_external_leakage
        {
            out.push((
                self.cylinder.clone(),
                FaultKind::LeakageIncrease {
                    internal: faults.extra_internal_leakage,
                    external: faults.extra_external_leakage,
                },
            ));
        }
    }
}

/// The state of the `supply` target ([`supply_target`]): a supply-pressure drop, Pa (0 =
/// none). One per pump, so one per plant; every plant with a pump keeps one.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SupplyFault {
    drop: f64,
}

impl SupplyFault {
    /// Takes `kind` if it is a supply drop (`true`); any other kind is the caller's.
    pub fn set(&mut self, kind: FaultKind) -> bool {
        match kind {
            FaultKind::SupplyPressureDrop { drop } => {
                self.drop = drop;
                true
            }
            _ => false,
        }
    }

    /// Clears the drop if `class` is [`FaultClass::SupplyPressureDrop`]: `Some(it was
    /// active)`; `None` for any other class (the caller's).
    pub fn clear(&mut self, class: FaultClass) -> Option<bool> {
        (class == FaultClass::SupplyPressureDrop)
            .then(|| std::mem::replace(&mut self.drop, 0.0) != 0.0)
    }

    /// No drop.
    pub fn reset(&mut self) {
        self.drop = 0.0;
    }

    /// The supply in force: the nominal pressure less the drop, never below return.
    pub fn apply(&self, nominal: Supply) -> Supply {
        Supply {
            pressure: (nominal.pressure - self.drop).max(nominal.return_pressure),
            return_pressure: nominal.return_pressure,
        }
    }

    /// Appends `("supply", the drop)` to `out` when one is active.
    pub fn active(&self, out: &mut Vec<(String, FaultKind)>) {
        if self.drop != 0.0 {
            out.push((
                "supply".to_owned(),
                FaultKind::SupplyPressureDrop { drop: self.drop },
            ));
        }
    }
}

/// The `supply` target (supply pressure drop), shared by every valve on the pump.
pub fn supply_target() -> FaultTargetSpec {
    FaultTargetSpec {
        name: "supply".to_owned(),
        classes: vec![FaultClass::SupplyPressureDrop],
    }
}

/// Checks that `target` is among `targets` and takes `class`: [`FaultError::UnknownTarget`]
/// (listing the valid ones) or [`FaultError::WrongClass`] otherwise.
pub fn check_target(
    targets: &[FaultTargetSpec],
    target: &str,
    class: FaultClass,
) -> Result<(), FaultError> {
    match targets.iter().find(|t| t.name == target) {
        None => Err(FaultError::UnknownTarget {
            target: target.to_owned(),
            valid: targets.iter().map(|t| t.name.clone()).collect(),
        }),
        Some(t) if !t.classes.contains(&class) => Err(FaultError::WrongClass {
            target: target.to_owned(),
            class,
            accepted: t.classes.clone(),
        }),
        Some(_) => Ok(()),
    }
}

#[derive(Debug, Clone, Default)]
struct PortFaults {
    bias: Option<f64>,
    drift: Option<(f64, f64)>,
    noise: Option<f64>,
    stuck: Option<f64>,
    dropout: Option<DropoutMode>,
}

impl PortFaults {
    fn any(&self) -> bool {
        self.bias.is_some()
            || self.drift.is_some()
            || self.noise.is_some()
            || self.stuck.is_some()
            || self.dropout.is_some()
    }
}

/// Sensor-fault decorator around any plant. See the [module docs](self).
#[derive(Debug)]
pub struct SensorFaultLayer<P> {
    inner: P,
    seed: u64,
    faults: Vec<PortFaults>,
    rngs: Vec<ChaCha8Rng>,
    measured: Vec<f64>,
    last_valid: Vec<f64>,
}

impl<P: Plant> SensorFaultLayer<P> {
    /// Wraps `inner`, seeding the noise with `inner.seed()`.
    pub fn new(inner: P) -> Self {
        let n = inner.ports().outputs().len();
        let measured = inner.outputs().to_vec();
        let seed = inner.seed();
        let mut s = Self {
            inner,
            seed,
            faults: vec![PortFaults::default(); n],
            rngs: Vec::new(),
            last_valid: measured.clone(),
            measured,
        };
        s.make_rngs();
        s
    }

    /// The wrapped plant.
    pub fn inner(&self) -> &P {
        &self.inner
    }

    /// The wrapped plant, mutably (bypassing the layer: outputs refresh at the next step).
    pub fn inner_mut(&mut self) -> &mut P {
        &mut self.inner
    }

    fn make_rngs(&mut self) {
        self.rngs = (0..self.faults.len())
            .map(|i| {
                let mut r = ChaCha8Rng::seed_from_u64(self.seed);
                r.set_stream(i as u64);
                r
            })
            .collect();
    }

    fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
        let u1 = 1.0 - rng.random::<f64>(); // (0, 1]
        let u2 = rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn apply(&mut self) {
        let t = self.inner.time();
        let truth = self.inner.outputs();
        for (i, &raw) in truth.iter().enumerate() {
            let f = &self.faults[i];
            let mut v = raw;
            if f.any() {
                if let Some(s) = f.stuck {
                    v = s;
                }
                if let Some(b) = f.bias {
                    v += b;
                }
                if let Some((rate, t_on)) = f.drift {
                    v += rate * (t - t_on);
                }
                if let Some(sd) = f.noise {
                    v += sd * Self::gaussian(&mut self.rngs[i]);
                }
                match f.dropout {
                    Some(DropoutMode::Nan) => v = f64::NAN,
                    Some(DropoutMode::HoldLast) => v = self.last_valid[i],
                    None => {}
                }
            }
            if f.dropout.is_none() && v.is_finite() {
                self.last_valid[i] = v;
            }
            self.measured[i] = v;
        }
    }

    fn port(&self, target: &str) -> Option<usize> {
        self.inner.ports().output_index(target)
    }

    fn unknown_target(&self, target: &str) -> FaultError {
        FaultError::UnknownTarget {
            target: target.to_owned(),
            valid: self.fault_targets().into_iter().map(|t| t.name).collect(),
        }
    }
}

impl<P: Plant> Plant for SensorFaultLayer<P> {
    fn type_name(&self) -> &str {
        self.inner.type_name()
    }

    fn ports(&self) -> &PortSpec {
        self.inner.ports()
    }

    fn reset(&mut self) {
        self.inner.reset();
        for f in &mut self.faults {
            *f = PortFaults::default();
        }
        self.make_rngs();
        self.measured.copy_from_slice(self.inner.outputs());
        self.last_valid.copy_from_slice(self.inner.outputs());
    }

    fn step(&mut self, dt: f64, inputs: &[f64]) -> Result<(), StepError> {
        self.inner.step(dt, inputs)?;
        self.apply();
        Ok(())
    }

    fn outputs(&self) -> &[f64] {
        &self.measured
    }

    fn true_outputs(&self) -> &[f64] {
        self.inner.true_outputs()
    }

    fn time(&self) -> f64 {
        self.inner.time()
    }

    fn fault_targets(&self) -> Vec<FaultTargetSpec> {
        let mut t: Vec<FaultTargetSpec> = self
            .inner
            .ports()
            .outputs()
            .iter()
            .map(|p| FaultTargetSpec {
                name: p.name.clone(),
                classes: FaultClass::SENSOR.to_vec(),
            })
            .collect();
        t.extend(self.inner.fault_targets());
        t
    }

    fn set_fault(&mut self, target: &str, kind: FaultKind) -> Result<(), FaultError> {
        kind.validate()?;
        let class = kind.class();
        if !class.is_sensor() {
            return match self.inner.set_fault(target, kind) {
                Err(FaultError::UnknownTarget { .. }) | Err(FaultError::Unsupported { .. })
                    if self.port(target).is_none() =>
                {
                    Err(self.unknown_target(target))
                }
                Err(FaultError::Unsupported { .. }) | Err(FaultError::UnknownTarget { .. }) => {
                    Err(FaultError::WrongClass {
                        target: target.to_owned(),
                        class,
                        accepted: FaultClass::SENSOR.to_vec(),
                    })
                }
                other => other,
            };
        }
        let Some(i) = self.port(target) else {
            let targets = self.inner.fault_targets();
            return Err(match targets.into_iter().find(|t| t.name == target) {
                Some(t) => FaultError::WrongClass {
                    target: target.to_owned(),
                    class,
                    accepted: t.classes,
                },
                None => self.unknown_target(target),
            });
        };
        let t = self.inner.time();
        let last = self.measured[i];
        let f = &mut self.faults[i];
        match kind {
            FaultKind::Bias { bias } => f.bias = Some(bias),
            FaultKind::Drift { rate } => f.drift = Some((rate, t)),
            FaultKind::Noise { std_dev } => f.noise = Some(std_dev),
            FaultKind::Stuck { value } => {
                f.stuck = Some(value.unwrap_or(if last.is_finite() {
                    last
                } else {
                    self.last_valid[i]
                }))
            }
            FaultKind::Dropout { mode } => f.dropout = Some(mode),
            _ => unreachable!("sensor classes only"),
        }
        Ok(())
    }

    fn clear_fault(&mut self, target: &str, class: FaultClass) -> Result<bool, FaultError> {
        if !class.is_sensor() {
            return self.inner.clear_fault(target, class);
        }
        let Some(i) = self.port(target) else {
            return Err(self.unknown_target(target));
        };
        let f = &mut self.faults[i];
        let was = match class {
            FaultClass::Bias => f.bias.take().is_some(),
            FaultClass::Drift => f.drift.take().is_some(),
            FaultClass::Noise => f.noise.take().is_some(),
            FaultClass::Stuck => f.stuck.take().is_some(),
            FaultClass::Dropout => f.dropout.take().is_some(),
            _ => unreachable!("sensor classes only"),
        };
        Ok(was)
    }

    fn clear_all_faults(&mut self) {
        for f in &mut self.faults {
            *f = PortFaults::default();
        }
        self.inner.clear_all_faults();
    }

    fn active_faults(&self) -> Vec<(String, FaultKind)> {
        let mut out = Vec::new();
        for (p, f) in self.inner.ports().outputs().iter().zip(&self.faults) {
            let name = || p.name.clone();
            if let Some(bias) = f.bias {
                out.push((name(), FaultKind::Bias { bias }));
            }
            if let Some((rate, _)) = f.drift {
                out.push((name(), FaultKind::Drift { rate }));
            }
            if let Some(std_dev) = f.noise {
                out.push((name(), FaultKind::Noise { std_dev }));
            }
            if let Some(v) = f.stuck {
                out.push((name(), FaultKind::Stuck { value: Some(v) }));
            }
            if let Some(mode) = f.dropout {
                out.push((name(), FaultKind::Dropout { mode }));
            }
        }
        out.extend(self.inner.active_faults());
        out
    }

    fn reseed(&mut self, seed: u64) {
        self.seed = seed;
        self.make_rngs();
        self.inner.reseed(seed);
    }

    fn seed(&self) -> u64 {
        self.seed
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

    #[test]
    fn a_supply_drop_lowers_the_supply_down_to_return_and_clears() {
        let nominal = Supply {
            pressure: 15e6,
            return_pressure: 1e5,
        };
        let mut f = SupplyFault::default();
        assert!(
            !f.set(FaultKind::ValveGain { factor: 0.5 }),
            "not the supply's"
        );
        assert!(f.set(FaultKind::SupplyPressureDrop { drop: 5e6 }));
        assert_eq!(f.apply(nominal).pressure, 10e6);
        let mut out = Vec::new();
        f.active(&mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, "supply");
        f.set(FaultKind::SupplyPressureDrop { drop: 20e6 });
        assert_eq!(f.apply(nominal).pressure, 1e5, "never below return");
        assert_eq!(f.clear(FaultClass::ValveStuck), None);
        assert_eq!(f.clear(FaultClass::SupplyPressureDrop), Some(true));
        assert_eq!(f.clear(FaultClass::SupplyPressureDrop), Some(false));
        assert_eq!(f.apply(nominal), nominal);
    }
}
