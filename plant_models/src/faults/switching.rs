//! Switching a fault on or off: a request is checked against the plant's declared targets
//! first, so that an unknown target or a class the target does not take is refused with the
//! valid ones listed, and nothing changes.

use super::{FaultClass, FaultError, FaultTargetSpec};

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
