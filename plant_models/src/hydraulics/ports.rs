//! The ports every valve-controlled cylinder declares, so that a controller wired to one
//! hydraulic plant finds the same names, units and ranges on another: two inputs
//! (`<c>.valve_command`, `<c>.external_force`) and six outputs in a fixed order (the bench
//! rig's `out` indices).

use crate::plant::{DuplicatePort, PortSpec, Unit};

/// Declares the inputs of cylinder `name`: the valve command within the amplifier's
/// `+-input_limit`, V, and an external force, N, + pushing the rod in; `external_force` says
/// where that force acts.
pub(crate) fn cylinder_inputs(
    spec: PortSpec,
    name: &str,
    input_limit: f64,
    external_force: &str,
) -> Result<PortSpec, DuplicatePort> {
    spec.input(
        format!("{name}.valve_command"),
        Unit::Volt,
        "valve command, + extends (saturated by the amplifier)",
        Some((-input_limit, input_limit)),
    )?
    .input(
        format!("{name}.external_force"),
        Unit::Newton,
        external_force,
        None,
    )
}

/// Declares the outputs of cylinder `name` with `stroke`, m: position, velocity, cap and rod
/// pressure, load force (`load_force` says what the plant measures), spool position.
pub(crate) fn cylinder_outputs(
    mut spec: PortSpec,
    name: &str,
    stroke: f64,
    load_force: &str,
) -> Result<PortSpec, DuplicatePort> {
    for (suffix, unit, what, range) in [
        (
            "position",
            Unit::Metre,
            "rod position, 0 = fully retracted",
            Some((0.0, stroke)),
        ),
        (
            "velocity",
            Unit::MetrePerSecond,
            "rod velocity, + extending",
            None,
        ),
        (
            "pressure_cap",
            Unit::Pascal,
            "cap-side chamber pressure (gauge)",
            Some((0.0, f64::INFINITY)),
        ),
        (
            "pressure_rod",
            Unit::Pascal,
            "rod-side chamber pressure (gauge)",
            Some((0.0, f64::INFINITY)),
        ),
        ("load_force", Unit::Newton, load_force, None),
        (
            "spool_position",
            Unit::Dimensionless,
            "spool position / full stroke, + opens P->A",
            Some((-1.0, 1.0)),
        ),
    ] {
        spec = spec.output(format!("{name}.{suffix}"), unit, what, range)?;
    }
    Ok(spec)
}
