//! `hil identify`: the plant's hydraulic mode recovered from an open-loop excitation, the
//! same fit from the recorded file, and bad signals files named by file, line and column.

use crate::common::{run, workspace};

const PLANT_MODE_RAD_S: f64 = 211.4; // plant_models/README.md, `hydraulic_mode` (impulse, Prony)

fn identify_json(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("identify.json")).expect("identify.json");
    serde_json::from_str(&text).expect("identify.json is JSON")
}

#[test]
fn recovers_the_bench_cylinders_hydraulic_mode_and_the_valve() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("id");
    let scenario = workspace().join("fixtures/scenarios/bucket_identify.toml");
    let done = run(&[
        "identify",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(done.code, Some(0), "{done:?}");
    assert!(
        done.stdout.contains("G1") && done.stdout.contains("G2"),
        "{}",
        done.stdout
    );
    let j = identify_json(&out);
    let g2 = &j["identified"]["g2"];
    let wn = g2["wn_rad_s"].as_f64().unwrap();
    assert!(
        (wn / PLANT_MODE_RAD_S - 1.0).abs() < 0.10,
        "hydraulic mode {wn} rad/s vs the plant's {PLANT_MODE_RAD_S}"
    );
    assert_eq!(g2["integrating"], true);
    // The spool model is G1 itself (plant_models hydraulics::valve): recovered closely.
    let g1 = &j["identified"]["g1"];
    let (wn1, z1, k1) = (
        g1["wn_rad_s"].as_f64().unwrap(),
        g1["zeta"].as_f64().unwrap(),
        g1["gain"].as_f64().unwrap(),
    );
    assert!((wn1 / 18.85 - 1.0).abs() < 0.02, "{g1}");
    assert!((z1 / 0.80 - 1.0).abs() < 0.02, "{g1}");
    assert!((k1 / (22.21 / 355.3) - 1.0).abs() < 0.02, "{g1}");

    // The recorded excitation, fitted as a signals file, gives the same models.
    let again = tmp.path().join("again");
    let done = run(&[
        "identify",
        "--signals",
        out.join("excitation.csv").to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
    ]);
    assert_eq!(done.code, Some(0), "{done:?}");
    let k = identify_json(&again);
    for g in ["g1", "g2"] {
        let (a, b) = (
            j["identified"][g]["wn_rad_s"].as_f64().unwrap(),
            k["identified"][g]["wn_rad_s"].as_f64().unwrap(),
        );
        assert!((a / b - 1.0).abs() < 1e-9, "{g}: {a} vs {b}");
    }
}

#[test]
fn bad_signals_files_name_the_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| {
        let p = tmp.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let header = "t_s,bucket_cmd_v,bucket_spool,bucket_pos_m\n";
    let cases = [
        (
            write("nocol.csv", "t_s,bucket_cmd_v,bucket_pos_m\n0,1,0.1\n"),
            ":1: no column `bucket_spool`",
        ),
        (
            write(
                "nan.csv",
                &format!("{header}0,1,0.1,0.1\n0.002,x,0.1,0.1\n"),
            ),
            ":3: bucket_cmd_v: `x` is not a finite number",
        ),
        (
            write(
                "uneven.csv",
                &format!("{header}0,1,0.1,0.1\n0.002,1,0.1,0.1\n0.005,1,0.1,0.1\n"),
            ),
            ":4: time step",
        ),
        // Found by the signals_csv fuzz target: one row said "sample period 0 s must be
        // positive", naming neither the file nor the cause.
        (
            write("one_row.csv", &format!("{header}0,1,0.1,0.1\n")),
            ": 1 data rows; at least 2 are needed",
        ),
        (write("header_only.csv", header), ": 0 data rows"),
    ];
    for (path, needle) in cases {
        let done = run(&["identify", "--signals", path.to_str().unwrap()]);
        assert_eq!(done.code, Some(2), "{done:?}");
        assert!(
            done.stderr.contains(&format!("{}{needle}", path.display())),
            "{needle}: {}",
            done.stderr
        );
    }
    // No source at all is a usage error.
    assert_eq!(run(&["identify"]).code, Some(2));
}
