//! Bad parameter input gets a clear error naming the file, the line and the field.

use plant_models::config::EmbedsSections;
use plant_models::excavator::{CylinderSpec, default_cylinders};
use plant_models::{BenchCylinderParams, ParamDoc, Registry, RegistryError};

use crate::common::{bench_file, fixtures};

fn error_for(file: &str, overrides: &[&str]) -> String {
    let path = fixtures().join("bad").join(file);
    let err = Registry::with_builtins()
        .create_from_file("bench_cylinder", Some(&path), overrides)
        .err()
        .unwrap_or_else(|| panic!("{file} was accepted"));
    let msg = err.to_string();
    println!("{msg}");
    msg
}

fn bad(file: &str) -> String {
    fixtures().join("bad").join(file).display().to_string()
}

#[test]
fn negative_area_names_file_line_and_field() {
    assert_eq!(
        error_for("negative_piston_diameter.toml", &[]),
        format!(
            "{}:6: cylinder.piston_diameter: must be > 0, got -0.063",
            bad("negative_piston_diameter.toml")
        )
    );
}

#[test]
fn nan_in_a_parameter_file_is_rejected() {
    assert_eq!(
        error_for("nan_bulk_modulus.toml", &[]),
        format!(
            "{}:5: cylinder.bulk_modulus: must be a finite number, got NaN",
            bad("nan_bulk_modulus.toml")
        )
    );
}

#[test]
fn unknown_field_is_rejected_with_its_name() {
    let msg = error_for("unknown_field.toml", &[]);
    assert!(
        msg.starts_with(&format!(
            "{}:6: valve.natural_frequncy: unknown field `natural_frequncy`",
            bad("unknown_field.toml")
        )),
        "{msg}"
    );
    assert!(
        msg.contains("natural_frequency"),
        "lists the valid fields: {msg}"
    );
}

#[test]
fn zero_stroke_is_rejected() {
    assert_eq!(
        error_for("zero_stroke.toml", &[]),
        format!(
            "{}:4: cylinder.stroke: must be > 0, got 0",
            bad("zero_stroke.toml")
        )
    );
}

#[test]
fn negative_mass_is_rejected() {
    assert_eq!(
        error_for("negative_moving_mass.toml", &[]),
        format!(
            "{}:5: load.moving_mass: must be > 0, got -833",
            bad("negative_moving_mass.toml")
        )
    );
}

#[test]
fn wrong_type_names_line_and_field() {
    let msg = error_for("wrong_type.toml", &[]);
    assert!(
        msg.starts_with(&format!("{}:4: friction.coulomb: ", bad("wrong_type.toml"))),
        "{msg}"
    );
}

#[test]
fn bad_override_is_blamed_on_the_override() {
    let msg = error_for(
        "zero_stroke.toml",
        &["cylinder.stroke = 0.3", "cylinder.rod_diameter = 0.07"],
    );
    assert_eq!(
        msg,
        "override `cylinder.rod_diameter = 0.07`: cylinder.rod_diameter: must be < piston_diameter (0.063), got 0.07"
    );
    let msg = error_for("zero_stroke.toml", &["cylinder.strok = 0.3"]);
    assert!(
        msg.starts_with("override `cylinder.strok = 0.3`: cylinder.strok: unknown field"),
        "{msg}"
    );
    let msg = error_for("zero_stroke.toml", &["name = bucket"]);
    assert!(msg.contains("strings need quotes"), "{msg}");
    let msg = error_for(
        "zero_stroke.toml",
        &["cylinder.stroke = 0.3", "load.cell = \"piston\""],
    );
    assert!(
        msg.starts_with("override `load.cell = \"piston\"`: load.cell: unknown variant `piston`"),
        "{msg}"
    );
    assert!(msg.contains("rod_eye") && msg.contains("load"), "{msg}");
}

#[test]
fn missing_file_and_unknown_plant_are_explained() {
    let r = Registry::with_builtins();
    let missing = fixtures().join("no_such_file.toml");
    let e = r
        .create_from_file("bench_cylinder", Some(&missing), &[] as &[&str])
        .err()
        .unwrap();
    assert!(
        e.to_string().starts_with(&format!(
            "{}: cannot read parameter file",
            missing.display()
        )),
        "{e}"
    );
    let e = r
        .create_from_file("excavatr", None, &[] as &[&str])
        .err()
        .unwrap();
    assert!(
        matches!(&e, RegistryError::UnknownPlant { valid, .. } if valid == &["bench_cylinder", "excavator"])
    );
    assert_eq!(
        e.to_string(),
        "unknown plant `excavatr`; valid plants: bench_cylinder, excavator"
    );
    println!("{e}");
}

#[test]
fn the_fixture_file_is_the_built_in_defaults() {
    let from_file: BenchCylinderParams = ParamDoc::from_file(&bench_file())
        .unwrap()
        .deserialize()
        .unwrap();
    assert_eq!(from_file, BenchCylinderParams::default());
    from_file.validate().unwrap();
}

/// The errors of a table that embeds an actuator's sections beside its own fields (the
/// bench rig's top level, an excavator cylinder): unknown keys list every field in order,
/// wrong types and bad values name their line and field, missing fields are named, from a
/// file and from an override alike.
#[test]
fn tables_with_actuator_sections_keep_their_errors() {
    let bench = |text: &str, overrides: &[&str]| {
        let doc = ParamDoc::from_text("b.toml", text)
            .and_then(|d| d.with_overrides(overrides))
            .unwrap();
        Registry::with_builtins()
            .create("bench_cylinder", &doc)
            .err()
            .unwrap()
            .to_string()
    };
    let excavator = |text: &str, overrides: &[&str]| {
        let doc = ParamDoc::from_text("<e>", text)
            .and_then(|d| d.with_overrides(overrides))
            .unwrap();
        Registry::with_builtins()
            .create("excavator", &doc)
            .err()
            .unwrap()
            .to_string()
    };
    let cases = [
        (
            bench("seed = 1\nbogus = 2\n", &[]),
            "b.toml:2: bogus: unknown field `bogus`, expected one of `name`, `seed`, `supply`, \
             `amplifier`, `valve`, `cylinder`, `friction`, `relief`, `anti_cavitation`, `load`, \
             `initial`, `solver`",
        ),
        (
            bench("[load]\nmoving_mass = \"heavy\"\n", &[]),
            "b.toml:2: load.moving_mass: invalid type: string \"heavy\", expected f64",
        ),
        (
            bench("[relief]\ncracking_pressure = true\n", &[]),
            "b.toml:2: relief.cracking_pressure: invalid type: boolean `true`, expected f64",
        ),
        (
            bench("name = 3\n", &[]),
            "b.toml:1: name: invalid type: integer `3`, expected a string",
        ),
        (
            bench("[cylinder]\nstroke = -1.0\n", &[]),
            "b.toml:2: cylinder.stroke: must be > 0, got -1",
        ),
        (
            bench("", &["bogus.x = 1"]),
            "override `bogus.x = 1`: bogus.x: unknown field `bogus`, expected one of `name`, \
             `seed`, `supply`, `amplifier`, `valve`, `cylinder`, `friction`, `relief`, \
             `anti_cavitation`, `load`, `initial`, `solver`",
        ),
        (
            bench("", &["valve.bogus = 1"]),
            "override `valve.bogus = 1`: valve.bogus: unknown field `bogus`, expected one of \
             `natural_frequency`, `damping`, `spool_gain`, `spool_stroke`, `rated_flow`, \
             `rated_pressure_drop`, `laminar_transition_pressure`, `overlap`, `edge_leakage`, \
             `flow_gain_curve`",
        ),
        (
            excavator("[cylinders.boom]\nbogus = 1\n", &[]),
            "<e>:1: cylinders: cylinders.boom: unknown field `bogus`, expected one of `enabled`, \
             `base_pin`, `rod_pin`, `dead_length`, `initial_position`, `amplifier`, `valve`, \
             `cylinder`, `friction`, `relief`, `anti_cavitation`",
        ),
        (
            excavator("[cylinders.stick]\nbase_pin = \"arm_cyl_base_pin\"\n", &[]),
            "<e>:1: cylinders: cylinders.stick: missing field `rod_pin`",
        ),
        (
            excavator("[cylinders.boom.friction]\ncoulomb = \"a lot\"\n", &[]),
            "<e>:1: cylinders: cylinders.boom: invalid type: string \"a lot\", expected f64",
        ),
        (
            excavator("", &["cylinders.arm.valve.damping = -1.0"]),
            "override `cylinders.arm.valve.damping = -1.0`: cylinders.arm.valve.damping: \
             must be > 0, got -1",
        ),
    ];
    for (got, _) in &cases {
        println!("{got}");
    }
    for (got, want) in cases {
        assert_eq!(got, want);
    }
}

/// The key lists the tables with actuator sections refuse unknown keys with are the keys
/// they write, and what they write reads back the same.
#[test]
fn tables_with_actuator_sections_round_trip_and_list_their_keys() {
    fn keys<T: serde::Serialize + EmbedsSections>(t: &T) {
        let table = toml::Table::try_from(t).unwrap();
        let mut written: Vec<&str> = table.keys().map(String::as_str).collect();
        let mut listed = T::fields().to_vec();
        written.sort_unstable();
        listed.sort_unstable();
        assert_eq!(written, listed, "{}", T::NAME);
    }
    let bench = BenchCylinderParams {
        seed: 5,
        ..BenchCylinderParams::default()
    };
    keys(&bench);
    let text = toml::to_string(&bench).unwrap();
    let back: BenchCylinderParams = ParamDoc::from_text("b.toml", text)
        .unwrap()
        .deserialize()
        .unwrap();
    assert_eq!(back, bench);
    let boom: CylinderSpec = default_cylinders()["boom"].clone();
    keys(&boom);
    let back: CylinderSpec = toml::from_str(&toml::to_string(&boom).unwrap()).unwrap();
    assert_eq!(back, boom);
}
