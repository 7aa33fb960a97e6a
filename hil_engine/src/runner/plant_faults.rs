//! The scenario's plant faults switched on and off on the virtual clock.
//!
//! Why here and not in the plant: the plant knows how a fault acts (a sensor bias, a
//! stuck spool); the schedule (when each window opens and closes, in ticks) and the
//! report events that say so are the run's. A fault switches at the top of the tick its
//! window opens or closes, before the sensor frames are read, so it shows in the outputs
//! after that tick's step.

use plant_models::FaultClass;

use super::RunError;
use super::inbound::Counters;
use crate::scenario::PlantFault;
use crate::types::{FaultEvent, Layer, Switch};

/// Switches plant faults on at the first tick at or after `start_s` and off at the first
/// tick at or after `end_s`, recording each switch; `on[i]` is whether `faults[i]` is on.
pub(super) fn switch(
    plant: &mut dyn plant_models::Plant,
    faults: &[PlantFault],
    on: &mut [bool],
    t: f64,
    period: f64,
    counters: &mut Counters,
) -> Result<(), RunError> {
    // Half a period of tolerance: `start_s = 0.3` is tick 150 at 2 ms, however 0.3 rounds.
    let eps = 0.5 * period;
    for (i, f) in faults.iter().enumerate() {
        let want = t + eps >= f.start_s && f.end_s.is_none_or(|e| t + eps < e);
        if want == on[i] {
            continue;
        }
        let class: FaultClass = f.kind.class();
        let params = params(f);
        if want {
            plant.set_fault(&f.target, f.kind)?;
        } else {
            plant.clear_fault(&f.target, class)?;
        }
        on[i] = want;
        let (state, word) = if want {
            (Switch::On, "on")
        } else {
            (Switch::Off, "off")
        };
        counters.push(FaultEvent {
            t_s: t,
            kind: class.name().to_string(),
            detail: format!("{class} {word} on {} ({params})", f.target),
            layer: Some(Layer::Plant),
            fault: Some(f.index),
            target: Some(f.target.clone()),
            state: Some(state),
            ..FaultEvent::default()
        });
    }
    Ok(())
}

/// Whether a fault of the sensor class (`sensor`) or of the valve class (`!sensor`) is
/// on: the `Plant_Status` fault flags.
pub(super) fn any_on(faults: &[PlantFault], on: &[bool], sensor: bool) -> bool {
    faults
        .iter()
        .zip(on)
        .any(|(f, on)| *on && f.kind.class().is_sensor() == sensor)
}

/// The fault's parameters in words: `bias = 0.005`.
fn params(f: &PlantFault) -> String {
    let v = serde_json::to_value(f.kind).unwrap_or_default();
    v.as_object()
        .map(|o| {
            o.iter()
                .filter(|(k, _)| *k != "kind")
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default()
}
