//! Unit conversion between a plant port's SI unit and a DBC signal's unit.
//!
//! A DBC's signal units are free text (`"mm"`, `"bar"`, `"deg"`); a plant's ports are SI
//! (m, Pa, rad, ...). When the signal's unit is one this table knows and is the port's
//! quantity, the binding converts by itself (`signal = port * factor`), so a position in
//! metres goes out as the millimetres the DBC says; otherwise the binding must say
//! `scale` (and `offset`), and `hil check` says so. Factors are exact powers of ten where
//! the units are decimal, so a conversion adds no rounding a test could see.

/// The SI units of plant ports, by the symbol `plant_models::Unit::symbol` gives them.
/// (Kept as strings here: this crate does not depend on the plants.)
const UNITS: &[(&str, &[(&str, f64)])] = &[
    (
        "m",
        &[
            ("m", 1.0),
            ("mm", 1e3),
            ("cm", 1e2),
            ("um", 1e6),
            ("µm", 1e6),
            ("km", 1e-3),
        ],
    ),
    (
        "m/s",
        &[("m/s", 1.0), ("mm/s", 1e3), ("cm/s", 1e2), ("km/h", 3.6)],
    ),
    (
        "Pa",
        &[
            ("Pa", 1.0),
            ("hPa", 1e-2),
            ("kPa", 1e-3),
            ("MPa", 1e-6),
            ("bar", 1e-5),
            ("mbar", 1e-2),
            ("psi", 1.0 / 6894.757293168361),
        ],
    ),
    ("N", &[("N", 1.0), ("kN", 1e-3), ("daN", 1e-1)]),
    ("V", &[("V", 1.0), ("mV", 1e3)]),
    ("A", &[("A", 1.0), ("mA", 1e3)]),
    (
        "rad",
        &[
            ("rad", 1.0),
            ("mrad", 1e3),
            ("deg", 180.0 / std::f64::consts::PI),
            ("°", 180.0 / std::f64::consts::PI),
        ],
    ),
    (
        "rad/s",
        &[
            ("rad/s", 1.0),
            ("deg/s", 180.0 / std::f64::consts::PI),
            ("°/s", 180.0 / std::f64::consts::PI),
            ("rpm", 60.0 / (2.0 * std::f64::consts::PI)),
        ],
    ),
    (
        "m/s^2",
        &[
            ("m/s^2", 1.0),
            ("m/s2", 1.0),
            ("mm/s^2", 1e3),
            ("mm/s2", 1e3),
        ],
    ),
    (
        "m/s^3",
        &[
            ("m/s^3", 1.0),
            ("m/s3", 1.0),
            ("mm/s^3", 1e3),
            ("mm/s3", 1e3),
        ],
    ),
    ("s", &[("s", 1.0), ("ms", 1e3), ("us", 1e6), ("µs", 1e6)]),
];

/// The factor from a port in `port_unit` (an SI symbol, `""` dimensionless) to a signal
/// in `signal_unit`: `Some(1.0)` when both are the same (or the signal has no unit),
/// `Some(f)` when the table knows both, `None` when it cannot tell (the binding must
/// give `scale`).
pub fn factor(port_unit: &str, signal_unit: &str) -> Option<f64> {
    let signal_unit = signal_unit.trim();
    if signal_unit.is_empty() || signal_unit == port_unit {
        return Some(1.0);
    }
    let (_, table) = UNITS.iter().find(|(si, _)| *si == port_unit)?;
    // Exact symbols: case carries meaning (`mPa` is not `MPa`).
    table
        .iter()
        .find(|(u, _)| *u == signal_unit)
        .map(|(_, f)| *f)
}

#[cfg(test)]
mod tests {
    use super::factor;

    #[test]
    fn known_units_convert_and_unknown_ones_do_not() {
        assert_eq!(factor("m", "mm"), Some(1e3));
        assert_eq!(factor("m", "m"), Some(1.0));
        assert_eq!(factor("m", ""), Some(1.0));
        assert_eq!(factor("Pa", "bar"), Some(1e-5));
        assert_eq!(factor("Pa", "MPa"), Some(1e-6));
        assert_eq!(factor("Pa", "mPa"), None);
        assert_eq!(factor("V", "%"), None);
        assert_eq!(factor("m", "bar"), None);
        assert!((factor("rad", "deg").unwrap() - 57.29577951308232).abs() < 1e-12);
    }
}
