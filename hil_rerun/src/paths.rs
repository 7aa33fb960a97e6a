//! Entity paths: stable, documented, SI units unless the leaf says otherwise.
//!
//! | path | archetype | unit / content |
//! |---|---|---|
//! | `/cylinders/<c>/position/reference` | Scalars | m |
//! | `/cylinders/<c>/position/actual` | Scalars | m (true rod position, 0 = retracted) |
//! | `/cylinders/<c>/velocity` | Scalars | m/s |
//! | `/cylinders/<c>/error` | Scalars | mm (reference - actual) |
//! | `/cylinders/<c>/valve_command` | Scalars | V (the command applied in the step) |
//! | `/cylinders/<c>/spool` | Scalars | spool / full stroke, + opens P->A |
//! | `/cylinders/<c>/pressure/cap`, `/cylinders/<c>/pressure/rod` | Scalars | Pa |
//! | `/cylinders/<c>/load_force` | Scalars | N (the scenario's load disturbance) |
//! | `/plant/<port>` | Scalars | every other plant output, its port name with `.` as `/` (`/plant/boom_joint/angle` rad, `/plant/soil/force` N, ...) |
//! | `/safety/safe_state` | Scalars | 0 running, 1 safe state or E-stop |
//! | `/can/latency` | Scalars | µs, wall clock: tick's sensor frames out to the controller's `Valve_Cmd` in |
//! | `/can/deadline_misses` | Scalars | count since the start |
//! | `/can/bus_load` | Scalars | %, per 100 ms window of the bus clock, exact frame bits |
//! | `/events/faults` | TextLog | every event of `report.json` (bus and plant faults, misses, watchdog) |
//! | `/events/safe_state` | TextLog | safe state entered / left |
//! | `/events/verdict` | TextLog | the verdict and each criterion, at the end |
//! | `/scene/...` | 3D | see [`SCENE`] |
//!
//! `<c>` is the cylinder's name (`bucket`, `arm`, `boom`).

/// Root of the 3D scene (right-handed, z up). A URDF robot is under
/// `/scene/<robot>/links/<link>` (one entity per URDF link, its world pose per tick;
/// geometry under `.../visual/<i>`), its cylinders under `/scene/<robot>/cylinders/<c>/{barrel,rod}`
/// (coloured by the cap pressure), the bucket tip at `/scene/<robot>/tip/{actual,reference}`
/// (points per tick) and `/scene/<robot>/tip/{actual,reference}_path` (line strips, at the
/// end), the soil force at `/scene/<robot>/soil_force` (arrow, 1 m per 10 kN), the ground at
/// `/scene/ground` and `/scene/ground/dig_zone`. The bench rig is `/scene/bench_cylinder/{base,barrel,rod,rod/piston,rod/load}`.
pub const SCENE: &str = "/scene";
/// Root of the bench-cylinder rig.
pub const BENCH_RIG: &str = "/scene/bench_cylinder";
/// The ground surface.
pub const GROUND: &str = "/scene/ground";
/// Safe state (0 / 1).
pub const SAFE_STATE: &str = "/safety/safe_state";
/// Controller latency, µs.
pub const CAN_LATENCY: &str = "/can/latency";
/// Deadline misses so far.
pub const CAN_DEADLINE_MISSES: &str = "/can/deadline_misses";
/// Bus load per window, %.
pub const CAN_BUS_LOAD: &str = "/can/bus_load";
/// The run's events.
pub const EVENTS_FAULTS: &str = "/events/faults";
/// Safe-state transitions.
pub const EVENTS_SAFE_STATE: &str = "/events/safe_state";
/// The verdict.
pub const EVENTS_VERDICT: &str = "/events/verdict";

/// The suffixes of a cylinder's `signals.csv` columns (`<c>_<suffix>`), in the harness's
/// order, and the leaf each is logged at under `/cylinders/<c>/`.
pub const CYLINDER_COLUMNS: [(&str, &str); 9] = [
    ("ref_m", "position/reference"),
    ("pos_m", "position/actual"),
    ("vel_m_s", "velocity"),
    ("p_cap_pa", "pressure/cap"),
    ("p_rod_pa", "pressure/rod"),
    ("cmd_v", "valve_command"),
    ("error_mm", "error"),
    ("load_n", "load_force"),
    ("spool", "spool"),
];

/// `/cylinders/<cylinder>/<leaf>`.
pub fn cylinder(cylinder: &str, leaf: &str) -> String {
    format!("/cylinders/{cylinder}/{leaf}")
}

/// `/plant/<port>` with the port's dots as path separators.
pub fn plant_output(port: &str) -> String {
    format!("/plant/{}", port.replace('.', "/"))
}

/// The entity a `signals.csv` column (after `t_s,safe_state`) is logged at: a cylinder's
/// column (`<c>_<suffix>`), or a plant output (a name with a `.`). `None` for anything else.
pub fn of_column(column: &str) -> Option<String> {
    if column.contains('.') {
        return Some(plant_output(column));
    }
    CYLINDER_COLUMNS.iter().find_map(|(suffix, leaf)| {
        column
            .strip_suffix(suffix)
            .and_then(|c| c.strip_suffix('_'))
            .filter(|c| !c.is_empty())
            .map(|c| cylinder(c, leaf))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_map_to_their_entities() {
        assert_eq!(
            of_column("bucket_pos_m").as_deref(),
            Some("/cylinders/bucket/position/actual")
        );
        assert_eq!(
            of_column("boom_p_cap_pa").as_deref(),
            Some("/cylinders/boom/pressure/cap")
        );
        assert_eq!(
            of_column("arm_error_mm").as_deref(),
            Some("/cylinders/arm/error")
        );
        assert_eq!(
            of_column("boom_joint.angle").as_deref(),
            Some("/plant/boom_joint/angle")
        );
        assert_eq!(
            of_column("soil.force_x").as_deref(),
            Some("/plant/soil/force_x")
        );
        assert_eq!(of_column("_pos_m"), None);
        assert_eq!(of_column("mystery"), None);
    }
}
