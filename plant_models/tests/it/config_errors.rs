//! Bad parameter input gets a clear error naming the file, the line and the field.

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
