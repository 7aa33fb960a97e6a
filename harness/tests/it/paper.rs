//! `hil paper` end to end, on shortened cases: both outputs, all 12 entries.

use std::time::Duration;

use crate::common::{ensure_bench_controller, run_for, workspace};

#[test]
fn paper_writes_markdown_and_json_with_all_entries() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    let ws = workspace();
    let cases = ws.join("fixtures/paper").display().to_string();
    let gains = ws.join("fixtures/gains").display().to_string();
    let d = run_for(
        &[
            "paper",
            "--out",
            out.to_str().unwrap(),
            "--cases",
            &cases,
            "--gains-dir",
            &gains,
            "--duration",
            "0.4",
            "-j",
            "2",
        ],
        Duration::from_secs(300),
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
