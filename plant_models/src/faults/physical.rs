//! Faults that change the physics, kept inside the plant: a valve-controlled cylinder's
//! `<name>.valve` and `<name>.cylinder` targets (on its [`ActuatorFaults`]) and the pump's
//! `supply` target, so that every hydraulic plant names and applies them the same way.

use crate::hydraulics::{ActuatorFaults, Supply};

use super::{FaultClass, FaultKind, FaultTargetSpec};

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

    /// Applies an actuator fault (already checked against
    /// [`check_target`](super::check_target)); `spool_now` is the normalised spool position
    /// a `valve_stuck` without a position freezes.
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

#[cfg(test)]
mod tests {
    use super::*;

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
