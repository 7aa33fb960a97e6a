//! `hil check` and the scenario errors of `hil run`: exit 2 and FILE:LINE: FIELD.

use crate::common::{run, workspace};

/// Each bad fixture and the `file:line: field` its error must start with.
const BAD: &[(&str, &str)] = &[
    (
        "unknown_field.toml",
        "unknown_field.toml:4: perod: unknown field `perod`",
    ),
    (
        "negative_period.toml",
        "negative_period.toml:3: period: must be > 0, got -0.002",
    ),
    (
        "zero_duration.toml",
        "zero_duration.toml:3: duration: must be > 0, got 0",
    ),
    (
        "missing_duration.toml",
        "missing_duration.toml:1: duration: missing field `duration`",
    ),
    (
        "reference_outside_stroke.toml",
        "reference_outside_stroke.toml:11: reference.bucket: reaches 0.4",
    ),
    (
        "unknown_reference_field.toml",
        "unknown_reference_field.toml:10: reference.bucket: unknown field `amplitude`",
    ),
    (
        "socketcan_without_interface.toml",
        "socketcan_without_interface.toml:2: bus: bus 'socketcan:': missing interface name",
    ),
    (
        "controller_not_found.toml",
        "controller_not_found.toml:8: controller.command: program `no-such-controller-binary` not found",
    ),
];

#[test]
fn bad_scenarios_name_file_line_and_field() {
    let dir = workspace().join("fixtures/bad/scenarios");
    let listed: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    for file in &listed {
        assert!(
            BAD.iter().any(|(f, _)| f == file),
            "{file} has no expectation here"
        );
    }
    for (file, expected) in BAD {
        let path = dir.join(file);
        for cmd in ["check", "run"] {
            let d = run(&[cmd, path.to_str().unwrap()]);
            assert_eq!(d.code, Some(2), "hil {cmd} {file}: {}", d.stderr);
            assert!(
                d.stderr.contains(expected),
                "hil {cmd} {file}: expected {expected:?} in\n{}",
                d.stderr
            );
        }
    }
}

#[test]
fn check_accepts_the_bench_dbc_and_refuses_unknown_kinds() {
    let dbc = workspace().join("fixtures/bench.dbc");
    let d = run(&["check", dbc.to_str().unwrap()]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(d.stdout.contains("DBC is valid"), "{}", d.stdout);
    let d = run(&["check", "Cargo.lock"]);
    assert_eq!(d.code, Some(2));
    assert!(
        d.stderr.contains("cannot check files of this kind"),
        "{}",
        d.stderr
    );
}
