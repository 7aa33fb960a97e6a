//! `hil tune` end to end: the real binary tunes the real `bench-controller` (SMBC) on the
//! paper's step-extend case, shortened; bad input is refused with exit 2.

use std::path::Path;
use std::time::Duration;

use crate::common::{ensure_bench_controller, run_for, workspace};

const T: Duration = Duration::from_secs(600);

fn step_extend() -> String {
    workspace()
        .join("fixtures/paper/step_extend.toml")
        .display()
        .to_string()
}

/// Deliberately sluggish start gains, so the swarm has something to improve on.
fn write_gains(dir: &Path, body: &str) -> String {
    let p = dir.join("start.toml");
    std::fs::write(&p, body).unwrap();
    p.display().to_string()
}

const SLOW_SMBC: &str = "algorithm = \"smbc\"\nc = 1.0\nh = 150.0\neta = 4.0\nk1 = 5.0\nk2 = 5.0\n";

fn tune(gains: &str, out: &Path, extra: &[&str]) -> crate::common::Done {
    let out = out.display().to_string();
    let step = step_extend();
    let mut args = vec![
        "tune",
        &step,
        "--gains",
        gains,
        "--out",
        &out,
        "--duration",
        "1.0",
    ];
    args.extend_from_slice(extra);
    run_for(&args, T)
}

#[test]
fn tune_smbc_improves_itae_and_writes_its_outputs() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let gains = write_gains(dir.path(), SLOW_SMBC);
    let out = dir.path().join("out");
    let d = tune(
        &gains,
        &out,
        &[
            "--particles",
            "3",
            "--iterations",
            "3",
            "--seed",
            "7",
            "-j",
            "2",
        ],
    );
    assert_eq!(d.code, Some(0), "{}\n{}", d.stdout, d.stderr);

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tune.json")).unwrap()).unwrap();
    let start = summary["start"]["fitness"].as_f64().unwrap();
    let best = summary["best_fitness"].as_f64().unwrap();
    assert!(
        best < start,
        "ITAE {best} not below the start gains' {start}"
    );
    assert_eq!(summary["evaluations"], 9);

    // The best gains load as SMBC gains and are the ones reported.
    let text = std::fs::read_to_string(out.join("best_gains.toml")).unwrap();
    let g =
        controllers::Gains::from_toml_str_for(controllers::Algorithm::Smbc, &text, "best").unwrap();
    let best_values = summary["best_values"].as_array().unwrap();
    assert_eq!(g.get("k1").unwrap(), best_values[0].as_f64().unwrap());
    assert_eq!(g.get("k2").unwrap(), best_values[1].as_f64().unwrap());

    // Convergence history: one row per iteration, best fitness non-increasing, last = best.
    let csv = std::fs::read_to_string(out.join("convergence.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 3);
    assert!(rows.windows(2).all(|w| w[1][1] <= w[0][1]), "{csv}");
    assert_eq!(rows[2][1], best);

    // The plot is well-formed SVG.
    let svg = std::fs::read_to_string(out.join("convergence.svg")).unwrap();
    let doc = roxmltree::Document::parse(&svg).expect("convergence.svg is XML");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    assert!(svg.contains("best so far"));
}

#[test]
fn tune_is_reproducible_by_seed() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let gains = write_gains(dir.path(), SLOW_SMBC);
    let best = |name: &str| {
        let out = dir.path().join(name);
        let d = tune(
            &gains,
            &out,
            &["--particles", "2", "--iterations", "2", "--seed", "3"],
        );
        assert_eq!(d.code, Some(0), "{}", d.stderr);
        std::fs::read_to_string(out.join("evaluations.csv")).unwrap()
    };
    assert_eq!(best("a"), best("b"));
}

#[test]
fn bad_input_exits_2_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let check = |gains_body: &str, extra: &[&str], needle: &str| {
        let gains = write_gains(dir.path(), gains_body);
        let d = tune(&gains, &out, extra);
        assert_eq!(d.code, Some(2), "{needle}: {}", d.stderr);
        assert!(
            d.stderr.contains(needle),
            "want `{needle}` in: {}",
            d.stderr
        );
    };
    check(SLOW_SMBC, &["--range", "1000..1"], "inverted range");
    check(SLOW_SMBC, &["--algo", "lqr"], "unknown algorithm `lqr`");
    check(SLOW_SMBC, &["--params", "k1,kp"], "not a gain of `smbc`");
    check(
        &SLOW_SMBC.replace("k2 = 5.0\n", ""),
        &[],
        "missing gain `k2`",
    );
    check(
        &SLOW_SMBC.replace("k2 = 5.0", "k2 = -5.0"),
        &[],
        "`k2` = -5: must not be negative",
    );
    check(
        &SLOW_SMBC.replace("k2 = 5.0", "k2 = nan"),
        &[],
        "`k2` = NaN: must be a finite number",
    );
    check(SLOW_SMBC, &["--range", "kp=1..10"], "not a tuned parameter");
    // A generic controller's table: the parameters must be named and present.
    check("kp = 1.0\n", &[], "--params");
    check("kp = 1.0\n", &["--params", "ki"], "`ki`: missing");
}
