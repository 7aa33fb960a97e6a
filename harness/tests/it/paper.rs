//! `hil paper` end to end, on shortened cases: both outputs, all 12 entries; a failed
//! controller's runs are shown as failed, never as numbers. And at full length, the
//! published model-forces comparison, figure by figure.

use std::time::Duration;

use std::path::Path;

use crate::common::{Done, ensure_bench_controller, run_for, workspace};

/// `hil paper` on the cases in `cases`, shortened to `duration` s, with the gains in `gains`.
fn run_paper(out: &Path, cases: &Path, gains: &Path, duration: &str) -> Done {
    run_for(
        &[
            "paper",
            "--out",
            out.to_str().unwrap(),
            "--cases",
            cases.to_str().unwrap(),
            "--gains-dir",
            gains.to_str().unwrap(),
            "--duration",
            duration,
            "-j",
            "2",
        ],
        Duration::from_secs(300),
    )
}

#[test]
fn paper_writes_markdown_and_json_with_all_entries() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let ws = workspace();
    let d = run_paper(
        &out,
        &ws.join("fixtures/paper"),
        &ws.join("fixtures/gains"),
        "0.4",
    );
    assert_eq!(d.code, Some(0), "{}\n{}", d.stdout, d.stderr);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparison.json")).unwrap())
            .unwrap();
    let cases = json["cases"].as_object().unwrap();
    assert_eq!(cases.len(), 4);
    let mut n = 0;
    for (key, case) in cases {
        assert_eq!(case["duration_s"], 0.4);
        let ctrls = case["controllers"].as_object().unwrap();
        assert_eq!(ctrls.len(), 3, "{key}");
        for (label, e) in ctrls {
            n += 1;
            assert_eq!(e["verdict"], "pass", "{key} {label}: {}", e["reason"]);
            for f in [
                "max_abs_error_mm",
                "mean_abs_error_mm",
                "std_error_mm",
                "input_total_variation",
            ] {
                let v = e[f].as_f64().unwrap_or_else(|| panic!("{key} {label} {f}"));
                assert!(v.is_finite() && v >= 0.0, "{key} {label} {f} = {v}");
            }
            assert_eq!(e["step"].is_object(), key.starts_with("step"), "{key}");
            // The run is really the named controller: its report says so.
            let report: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(
                    std::path::Path::new(e["run_dir"].as_str().unwrap()).join("report.json"),
                )
                .unwrap(),
            )
            .unwrap();
            let argv: Vec<&str> = report["controller"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.as_str().unwrap())
                .collect();
            let algo = e["algorithm"].as_str().unwrap();
            assert!(argv.windows(2).any(|w| w == ["--algo", algo]), "{argv:?}");
        }
    }
    assert_eq!(n, 12);
    assert!(json["claims"].as_array().unwrap().len() >= 10);
    // The gains each contender ran with, as read from the gains directory.
    for (label, file) in [
        ("PID", "pid_bench.toml"),
        ("PSO-SMBC", "smbc_bench.toml"),
        ("PSO-NNDO-SMBC", "nndo_smbc_bench.toml"),
    ] {
        let path = ws.join("fixtures/gains").join(file);
        let table: toml::Table = std::fs::read_to_string(&path).unwrap().parse().unwrap();
        let recorded = &json["inputs"]["gains"][label];
        assert_eq!(recorded["file"], path.to_str().unwrap(), "{label}");
        assert_eq!(
            recorded["values"],
            serde_json::to_value(&table).unwrap(),
            "{label}"
        );
    }
    let md = std::fs::read_to_string(out.join("comparison.md")).unwrap();
    for title in [
        "step, extending",
        "step, retracting",
        "sine",
        "ramp",
        "claims",
    ] {
        assert!(md.contains(title), "{title} missing from comparison.md");
    }
    assert!(d.stdout.contains("PSO-NNDO-SMBC"));
}

/// The four cases of `fixtures/paper/` copied into `dir/cases` (their plant file named by
/// its absolute path, so they run from there), each case's text passed through
/// `edit(case, text)` first.
fn write_cases(dir: &Path, edit: impl Fn(&str, String) -> String) -> std::path::PathBuf {
    let ws = workspace();
    let cases = dir.join("cases");
    std::fs::create_dir(&cases).unwrap();
    let plant = ws.join("fixtures/plants/bench_cylinder.toml");
    for case in ["step_extend", "step_retract", "sine", "ramp"] {
        let text = std::fs::read_to_string(ws.join("fixtures/paper").join(format!("{case}.toml")))
            .unwrap()
            .replace(
                "\"../plants/bench_cylinder.toml\"",
                &format!("{:?}", plant.display().to_string()),
            );
        std::fs::write(cases.join(format!("{case}.toml")), edit(case, text)).unwrap();
    }
    cases
}

/// A case directory whose sine is not the paper's (100 mm at 0.5 Hz, where the paper's is
/// 125 mm at 0.325 Hz) is titled by what its file holds, in both outputs; the other cases
/// keep the paper's descriptions, which their files match.
#[test]
fn paper_titles_each_case_from_its_file() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let cases = write_cases(dir.path(), |case, text| {
        if case == "sine" {
            text.replace("amplitude = 0.125", "amplitude = 0.1")
                .replace("freq_hz = 0.325", "freq_hz = 0.5")
        } else {
            text
        }
    });
    let sine = std::fs::read_to_string(cases.join("sine.toml")).unwrap();
    assert!(sine.contains("amplitude = 0.1\n") && sine.contains("freq_hz = 0.5\n"));
    let out = dir.path().join("paper");
    let d = run_paper(&out, &cases, &workspace().join("fixtures/gains"), "0.1");
    assert_eq!(d.code, Some(0), "{}\n{}", d.stdout, d.stderr);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparison.json")).unwrap())
            .unwrap();
    let titles: Vec<(&str, &str)> = ["step_extend", "step_retract", "sine", "ramp"]
        .iter()
        .map(|k| (*k, json["cases"][k]["title"].as_str().unwrap()))
        .collect();
    assert_eq!(
        titles,
        [
            ("step_extend", "step, extending 0 -> 100 mm"),
            ("step_retract", "step, retracting 110 -> 10 mm"),
            ("sine", "sine 100 mm, 0.5 Hz"),
            ("ramp", "ramp 0.01 m/s"),
        ]
    );
    let md = std::fs::read_to_string(out.join("comparison.md")).unwrap();
    assert!(md.contains("\n### sine 100 mm, 0.5 Hz (0.1 s)\n"), "{md}");
    assert!(!md.contains("0.325 Hz"), "{md}");
}

/// A controller that exits at start fails its runs: here the ramp case asks for a cylinder
/// the bus does not carry (`--cylinders arm`), so `bench-controller` says so and exits in
/// all three of its runs. `hil paper` still writes both files, shows those runs as failed
/// and the ramp's claims as n/a, decides the other cases' claims, and exits 1.
#[test]
fn paper_with_a_failing_controller_shows_no_numbers_for_it_and_exits_1() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let ws = workspace();
    let cases = write_cases(dir.path(), |case, text| {
        if case == "ramp" {
            text.replace("\"--cylinders\", \"bucket\"", "\"--cylinders\", \"arm\"")
        } else {
            text
        }
    });
    let out = dir.path().join("paper");
    let d = run_paper(&out, &cases, &ws.join("fixtures/gains"), "0.3");
    d.assert_code(1);
    assert!(
        d.stderr.contains("3 of 12 runs failed") && d.stderr.contains("controller_fault"),
        "{}",
        d.stderr
    );

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparison.json")).unwrap())
            .unwrap();
    for (key, case) in json["cases"].as_object().unwrap() {
        for (label, e) in case["controllers"].as_object().unwrap() {
            if key == "ramp" {
                assert_eq!(e["verdict"], "controller_fault", "{key} {label}");
                assert!(!e["reason"].as_str().unwrap().is_empty(), "{key} {label}");
                for f in [
                    "max_abs_error_mm",
                    "mean_abs_error_mm",
                    "input_total_variation",
                ] {
                    assert!(e[f].is_null(), "{key} {label} {f} = {}", e[f]);
                }
            } else {
                assert_eq!(e["verdict"], "pass", "{key} {label}: {}", e["reason"]);
                let v = &e["max_abs_error_mm"];
                assert!(v.as_f64().is_some(), "{key} {label}: {v}");
            }
        }
    }
    // The ramp's claims cannot be decided; every other claim is.
    let claims = json["claims"].as_array().unwrap();
    assert!(claims.len() >= 10);
    for c in claims {
        let on_ramp = c["claim"].as_str().unwrap().starts_with("ramp:");
        assert_eq!(c["holds"].is_null(), on_ramp, "{c}");
    }
    let decided = claims.iter().filter(|c| !c["holds"].is_null()).count();
    let held = claims.iter().filter(|c| c["holds"] == true).count();
    assert_eq!(json["claims_decided"], decided);
    assert_eq!(json["claims_held"], held);

    let md = std::fs::read_to_string(out.join("comparison.md")).unwrap();
    assert!(
        md.contains(&format!(
            "**{held} of {} claims hold** ({} not decidable: a run failed).",
            claims.len(),
            claims.len() - decided
        )),
        "{md}"
    );
    assert_eq!(
        md,
        d.stdout.split("wrote ").next().unwrap(),
        "stdout shows the file"
    );
    let claim_rows: Vec<&str> = md
        .lines()
        .filter(|l| l.contains("PSO-NNDO-SMBC <") || l.contains("lowest input TV"))
        .collect();
    assert_eq!(claim_rows.len(), claims.len(), "{md}");
    for l in claim_rows {
        let on_ramp = l.starts_with("| ramp:");
        assert_eq!(l.contains("| n/a |"), on_ramp, "{l}");
        assert_eq!(l.contains("PID: controller_fault ("), on_ramp, "{l}");
    }
    // The ramp's table: every controller's column reads "failed" in every row.
    let ramp = md.split("### ramp").nth(1).unwrap();
    let ramp = ramp.split("### ").next().unwrap();
    let rows: Vec<Vec<&str>> = ramp
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| metric"))
        .map(|l| l.split(" | ").collect())
        .collect();
    assert!(rows.len() >= 4, "{ramp}");
    for r in &rows {
        assert_eq!((r[2], r[4], r[6]), ("failed", "failed", "failed"), "{r:?}");
    }
    assert!(
        ramp.contains("Failed, not comparable: PID: controller_fault"),
        "{ramp}"
    );
    assert!(!md.contains("PID 0.000,"), "{md}");
}

/// A gains file the controller would refuse is invalid input for `hil paper` itself:
/// exit 2 before any run, naming the file and the field.
#[test]
fn paper_with_a_bad_gains_file_is_invalid_input_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let ws = workspace();
    let gains = dir.path().join("gains");
    std::fs::create_dir(&gains).unwrap();
    for f in ["pid_bench.toml", "smbc_bench.toml", "nndo_smbc_bench.toml"] {
        let mut text = std::fs::read_to_string(ws.join("fixtures/gains").join(f)).unwrap();
        if f == "smbc_bench.toml" {
            // At the top: below a [table] header it would belong to that table.
            text = format!("not_a_gain = 1.0\n{text}");
        }
        std::fs::write(gains.join(f), text).unwrap();
    }
    let out = dir.path().join("paper");
    let d = run_paper(&out, &ws.join("fixtures/paper"), &gains, "0.2");
    d.assert_code(2);
    let bad = gains.join("smbc_bench.toml").display().to_string();
    assert!(
        d.stderr
            .contains(&format!("{bad}:1: not_a_gain: unknown field `not_a_gain`")),
        "{}",
        d.stderr
    );
    assert!(!out.join("runs").exists(), "no run started");
}

/// Pins the figures README.md and docs/paper.md publish for
/// `hil paper --gains-dir fixtures/gains/four_cases_model_forces` (full-length cases; lockstep
/// runs are bit-reproducible, in a debug build as in release): nine of the ten claims hold,
/// the ramp's TV is the one that does not, and every figure of the published table reads as
/// printed. A change to the plant, the laws or the gains that moves them fails here, not
/// silently in the docs.
#[test]
fn the_model_forces_gains_hold_the_nine_documented_claims() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let ws = workspace();
    let gains = ws.join("fixtures/gains/four_cases_model_forces");
    let d = run_paper(&out, &ws.join("fixtures/paper"), &gains, "10");
    assert_eq!(d.code, Some(0), "{}\n{}", d.stdout, d.stderr);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparison.json")).unwrap())
            .unwrap();
    assert_eq!(json["claims_decided"], 10);
    assert_eq!(json["claims_held"], 9);
    let failing: Vec<&str> = json["claims"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["holds"] == false)
        .map(|c| c["claim"].as_str().unwrap())
        .collect();
    assert_eq!(failing, ["ramp: PSO-NNDO-SMBC has the lowest input TV"]);
    // (case, controller, metric, the figure as the README prints it)
    let published = [
        ("sine", "PID", "max_abs_error_mm", "8.07"),
        ("sine", "PID", "mean_abs_error_mm", "4.503"),
        ("sine", "PID", "std_error_mm", "2.308"),
        ("sine", "PID", "input_total_variation", "53.9"),
        ("sine", "PSO-SMBC", "max_abs_error_mm", "2.43"),
        ("sine", "PSO-SMBC", "mean_abs_error_mm", "0.729"),
        ("sine", "PSO-SMBC", "std_error_mm", "0.387"),
        ("sine", "PSO-SMBC", "input_total_variation", "52.3"),
        ("sine", "PSO-NNDO-SMBC", "max_abs_error_mm", "1.93"),
        ("sine", "PSO-NNDO-SMBC", "mean_abs_error_mm", "0.600"),
        ("sine", "PSO-NNDO-SMBC", "std_error_mm", "0.258"),
        ("sine", "PSO-NNDO-SMBC", "input_total_variation", "52.2"),
        ("ramp", "PID", "max_abs_error_mm", "0.596"),
        ("ramp", "PID", "mean_abs_error_mm", "0.0478"),
        ("ramp", "PID", "std_error_mm", "0.0664"),
        ("ramp", "PID", "input_total_variation", "191"),
        ("ramp", "PSO-SMBC", "max_abs_error_mm", "0.546"),
        ("ramp", "PSO-SMBC", "mean_abs_error_mm", "0.0456"),
        ("ramp", "PSO-SMBC", "std_error_mm", "0.0659"),
        ("ramp", "PSO-SMBC", "input_total_variation", "177"),
        ("ramp", "PSO-NNDO-SMBC", "max_abs_error_mm", "0.511"),
        ("ramp", "PSO-NNDO-SMBC", "mean_abs_error_mm", "0.0386"),
        ("ramp", "PSO-NNDO-SMBC", "std_error_mm", "0.0538"),
        ("ramp", "PSO-NNDO-SMBC", "input_total_variation", "245"),
        ("step_extend", "PID", "input_total_variation", "91"),
        ("step_retract", "PID", "input_total_variation", "81"),
        ("step_extend", "PSO-SMBC", "input_total_variation", "74"),
        ("step_retract", "PSO-SMBC", "input_total_variation", "54"),
        (
            "step_extend",
            "PSO-NNDO-SMBC",
            "input_total_variation",
            "56",
        ),
        (
            "step_retract",
            "PSO-NNDO-SMBC",
            "input_total_variation",
            "47",
        ),
    ];
    for (case, law, metric, printed) in published {
        let v = json["cases"][case]["controllers"][law][metric]
            .as_f64()
            .unwrap_or_else(|| panic!("{case} {law} {metric}: {json}"));
        let decimals = printed.split('.').nth(1).map_or(0, str::len);
        assert_eq!(
            format!("{v:.decimals$}"),
            printed,
            "{case} {law} {metric} = {v}"
        );
    }
}
