//! Switching a fault on or off: a request is checked against the plant's declared targets
//! first, so that an unknown target or a class the target does not take is refused with the
//! valid ones listed, and nothing changes; [`HydraulicFaults`] does it for every hydraulic
//! plant.

use crate::hydraulics::{Actuator, ActuatorFaults, Supply};

use super::{
    ActuatorFaultTargets, FaultClass, FaultError, FaultKind, FaultTargetSpec, SupplyFault,
    supply_target,
};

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

/// The physical faults of a hydraulic plant: its valve-controlled cylinders' `<name>.valve`
/// and `<name>.cylinder` targets (in the plant's cylinder order) and the pump's `supply`.
///
/// Why one type: the bench rig and the excavator take the same faults with the same
/// semantics, so both switch them here; a plant keeps one and hands its actuators, in the
/// order of the names it was built with, to each call.
#[derive(Debug, Clone, PartialEq)]
pub struct HydraulicFaults {
    cylinders: Vec<ActuatorFaultTargets>,
    supply: SupplyFault,
}

impl HydraulicFaults {
    /// The targets of the cylinders called `names`, and the supply; no fault active.
    pub fn new<'a>(names: impl IntoIterator<Item = &'a str>) -> Self {
        Self {
            cylinders: names.into_iter().map(ActuatorFaultTargets::new).collect(),
            supply: SupplyFault::default(),
        }
    }

    /// Every cylinder's valve and cylinder target, then `supply`.
    pub fn targets(&self) -> Vec<FaultTargetSpec> {
        let mut t: Vec<FaultTargetSpec> = self.cylinders.iter().flat_map(|c| c.specs()).collect();
        t.push(supply_target());
        t
    }

    /// The supply in force: `nominal` less an active supply drop.
    pub fn supply(&self, nominal: Supply) -> Supply {
        self.supply.apply(nominal)
    }

    /// Switches `kind` on at `target` (checked first: nothing changes on an error).
    /// `actuators` are the plant's, in the order of the names.
    pub fn set<'a>(
        &mut self,
        actuators: impl IntoIterator<Item = &'a mut Actuator>,
        target: &str,
        kind: FaultKind,
    ) -> Result<(), FaultError> {
        kind.validate()?;
        check_target(&self.targets(), target, kind.class())?;
        if self.supply.set(kind) {
            return Ok(());
        }
        let act = self.owner(actuators, target);
        let spool_now = act.spool_opening();
        ActuatorFaultTargets::set(act.faults_mut(), spool_now, kind);
        Ok(())
    }

    /// Switches the fault of `class` at `target` off; whether it was on.
    pub fn clear<'a>(
        &mut self,
        actuators: impl IntoIterator<Item = &'a mut Actuator>,
        target: &str,
        class: FaultClass,
    ) -> Result<bool, FaultError> {
        check_target(&self.targets(), target, class)?;
        if let Some(was) = self.supply.clear(class) {
            return Ok(was);
        }
        let act = self.owner(actuators, target);
        Ok(ActuatorFaultTargets::clear(act.faults_mut(), class))
    }

    /// Switches every fault off.
    pub fn clear_all<'a>(&mut self, actuators: impl IntoIterator<Item = &'a mut Actuator>) {
        for act in actuators {
            *act.faults_mut() = ActuatorFaults::default();
        }
        self.supply.reset();
    }

    /// The active faults as `(target, kind)`: the cylinders' in order, then the supply's.
    pub fn active<'a>(
        &self,
        actuators: impl IntoIterator<Item = &'a Actuator>,
    ) -> Vec<(String, FaultKind)> {
        let mut out = Vec::new();
        for (targets, act) in self.cylinders.iter().zip(actuators) {
            targets.active(act.faults(), &mut out);
        }
        self.supply.active(&mut out);
        out
    }

    /// The actuator whose targets include `target` (a cylinder target that passed
    /// [`check_target`]).
    fn owner<'a>(
        &self,
        actuators: impl IntoIterator<Item = &'a mut Actuator>,
        target: &str,
    ) -> &'a mut Actuator {
        let i = self
            .cylinders
            .iter()
            .position(|c| c.owns(target))
            .expect("check_target found it");
        actuators
            .into_iter()
            .nth(i)
            .expect("one actuator per cylinder name")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hydraulics::ActuatorParams;

    #[test]
    fn faults_reach_the_named_actuator_only_and_clear() {
        let mut acts = [0, 1].map(|_| Actuator::new(&ActuatorParams::default()));
        let mut f = HydraulicFaults::new(["boom", "arm"]);
        let names: Vec<String> = f.targets().into_iter().map(|t| t.name).collect();
        assert_eq!(
            names,
            [
                "boom.valve",
                "boom.cylinder",
                "arm.valve",
                "arm.cylinder",
                "supply"
            ]
        );
        let offset = FaultKind::ValveOffset { offset: 0.1 };
        f.set(acts.iter_mut(), "arm.valve", offset).unwrap();
        f.set(
            acts.iter_mut(),
            "supply",
            FaultKind::SupplyPressureDrop { drop: 1e6 },
        )
        .unwrap();
        assert_eq!(acts[0].faults(), &ActuatorFaults::default());
        assert_eq!(acts[1].faults().valve_offset, 0.1);
        let active = f.active(acts.iter());
        assert_eq!(active[0], ("arm.valve".to_owned(), offset));
        assert_eq!(active[1].0, "supply");
        assert!(matches!(
            f.set(acts.iter_mut(), "arm.cylinder", offset),
            Err(FaultError::WrongClass { .. })
        ));
        assert!(matches!(
            f.clear(acts.iter_mut(), "stick.valve", FaultClass::ValveOffset),
            Err(FaultError::UnknownTarget { .. })
        ));
        assert!(
            f.clear(acts.iter_mut(), "arm.valve", FaultClass::ValveOffset)
                .unwrap()
        );
        assert!(
            !f.clear(acts.iter_mut(), "arm.valve", FaultClass::ValveOffset)
                .unwrap()
        );
        f.clear_all(acts.iter_mut());
        assert!(f.active(acts.iter()).is_empty());
    }
}
