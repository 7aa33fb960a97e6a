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

/// Each bad binding (used by the scenario of the same name in
/// `fixtures/bad/bindings/scenarios/`) and the start of its error.
const BAD_BINDINGS: &[(&str, &str)] = &[
    ("unknown_message", "unknown_message.toml:4: tx[0].message: "),
    (
        "unknown_signal",
        "unknown_signal.toml:6: tx[0].signals.BucketPosition: message BucketSensor has no signal BucketPosition",
    ),
    (
        "port_bound_twice",
        "port_bound_twice.toml:6: rx[0].signals.BucketValve: port bucket.valve_command is bound twice",
    ),
    (
        "message_bound_twice",
        "message_bound_twice.toml:7: rx[1].message: message ValveCommand (id 18FF0121) is bound twice",
    ),
    (
        "missing_dbc",
        "missing_dbc.toml:1: dbc: cannot read DBC file",
    ),
    ("dbc_does_not_parse", "broken.dbc:6:15: DBC syntax error"),
    (
        "valve_left_unbound",
        "valve_left_unbound.toml:8: rx: no received signal drives bucket.valve_command",
    ),
    (
        "resolution_too_coarse",
        "resolution_too_coarse.toml:6: tx[0].signals.BucketPosCoarse: signal BucketPosCoarse has a resolution of 0.01 m",
    ),
    (
        "cycle_not_a_multiple",
        "cycle_not_a_multiple.toml:5: tx[0].cycle_ms: message BucketSensor: 5 ms is not a multiple of the plant's period 2 ms",
    ),
    (
        "port_not_on_the_plant",
        "port_not_on_the_plant.toml:7: tx[0].signals.BucketVel: plant `bench_cylinder` has no output bucket.speed",
    ),
    (
        "free_running_in_lockstep",
        "good.toml:1: pacing: the binding has no [pacing]",
    ),
];

#[test]
fn bad_bindings_name_file_line_and_field() {
    let dir = workspace().join("fixtures/bad/bindings/scenarios");
    for (case, expected) in BAD_BINDINGS {
        let path = dir.join(format!("{case}.toml"));
        for cmd in ["check", "run"] {
            let d = run(&[cmd, path.to_str().unwrap()]);
            assert_eq!(d.code, Some(2), "hil {cmd} {case}: {}", d.stderr);
            assert!(
                d.stderr.contains(expected),
                "hil {cmd} {case}: expected {expected:?} in\n{}",
                d.stderr
            );
        }
    }
    // The base they differ from is valid, and a binding is checked on its own too.
    let good = run(&["check", dir.join("good.toml").to_str().unwrap()]);
    assert_eq!(good.code, Some(0), "{}", good.stderr);
    let binding = workspace().join("fixtures/bad/bindings/good.toml");
    let d = run(&["check", binding.to_str().unwrap()]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(
        d.stdout
            .contains("binding is valid: 1 sent and 1 received messages"),
        "{}",
        d.stdout
    );
    let d = run(&[
        "check",
        workspace()
            .join("fixtures/bad/bindings/unknown_signal.toml")
            .to_str()
            .unwrap(),
    ]);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(
        d.stderr
            .contains("unknown_signal.toml:6: tx[0].signals.BucketPosition"),
        "{}",
        d.stderr
    );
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
