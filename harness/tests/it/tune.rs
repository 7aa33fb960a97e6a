//! `hil tune` end to end: the real binary tunes the real `bench-controller` (SMBC) on the
//! paper's step-extend and ramp cases, shortened, alone and together, with and without the
//! valve command's total variation in the fitness; bad input is refused with exit 2.

use std::path::Path;
use std::time::Duration;

use crate::common::{ensure_bench_controller, run_for, workspace};

const T: Duration = Duration::from_secs(600);

fn paper_case(file: &str) -> String {
    workspace()
        .join("fixtures/paper")
        .join(file)
        .display()
        .to_string()
}

fn step_extend() -> String {
    paper_case("step_extend.toml")
}

/// Deliberately sluggish start gains, so the swarm has something to improve on.
fn write_gains(dir: &Path, body: &str) -> String {
    let p = dir.join("start.toml");
    std::fs::write(&p, body).unwrap();
    p.display().to_string()
}

const SLOW_SMBC: &str = "algorithm = \"smbc\"\nc = 1.0\nh = 150.0\neta = 4.0\nk1 = 5.0\nk2 = 5.0\n";

/// The documented start of the paper's tunings (k1 100, k2 50): moderate gains, whose
/// runs give every case a tracking error and a moving valve to normalise by.
const MID_SMBC: &str =
    "algorithm = \"smbc\"\nc = 1.0\nh = 150.0\neta = 4.0\nk1 = 100.0\nk2 = 50.0\n";

fn tune(gains: &str, out: &Path, extra: &[&str]) -> crate::common::Done {
    tune_on(&[&step_extend()], gains, out, extra)
}

/// `hil tune SCENARIOS --gains GAINS --out OUT --duration 1.0 EXTRA`.
fn tune_on(scenarios: &[&str], gains: &str, out: &Path, extra: &[&str]) -> crate::common::Done {
    let out = out.display().to_string();
    let mut args = vec!["tune"];
    args.extend_from_slice(scenarios);
    args.extend_from_slice(&["--gains", gains, "--out", &out, "--duration", "1.0"]);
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
    let (_, g) = best_gains(&out, controllers::Algorithm::Smbc);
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

/// Regression: a swarm that found nothing better than the start gains wrote its own,
/// worse, best into `best_gains.toml` (with only a warning). Here the range keeps every
/// particle at gains 50-100x below the start's, so none can beat it: the start gains come
/// back, said so on stderr, in the file's header and in `tune.json`, whose
/// `swarm_best_fitness` keeps what the swarm did find.
#[test]
fn a_swarm_that_finds_nothing_better_hands_back_the_start_gains() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let gains = write_gains(dir.path(), MID_SMBC);
    let out = dir.path().join("out");
    let d = tune(
        &gains,
        &out,
        &[
            "--particles",
            "2",
            "--iterations",
            "1",
            "--range",
            "k1=1..2",
            "--range",
            "k2=1..2",
            "-j",
            "2",
        ],
    );
    d.assert_code(0);
    assert!(
        d.stderr.contains("nothing better than the start gains")
            && d.stderr.contains("best_gains.toml holds the start gains"),
        "{}",
        d.stderr
    );
    let s = summary(&out);
    assert_eq!(s["start_kept"], true);
    let start = s["start"]["fitness"].as_f64().unwrap();
    let swarm = s["swarm_best_fitness"].as_f64().unwrap();
    assert!(swarm > start, "swarm {swarm}, start {start}");
    assert_eq!(s["best_fitness"].as_f64(), Some(start));
    assert_eq!(s["best"], s["start"]);
    assert_eq!(s["improvement_percent"].as_f64(), Some(0.0));
    let (text, g) = best_gains(&out, controllers::Algorithm::Smbc);
    assert!(text.contains("these are the start gains"), "{text}");
    assert_eq!((g.get("k1").unwrap(), g.get("k2").unwrap()), (100.0, 50.0));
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
fn a_log_range_searches_every_decade_and_reports_the_gains_themselves() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let gains = write_gains(dir.path(), SLOW_SMBC);
    let out = dir.path().join("out");
    let d = tune(
        &gains,
        &out,
        &[
            "--particles",
            "4",
            "--iterations",
            "2",
            "--seed",
            "5",
            "--range",
            "k2=1..1000",
            "--range",
            "k1=1..1e6:log",
        ],
    );
    d.assert_code(0);
    let s = summary(&out);
    assert_eq!(s["params"][0]["scale"], "log");
    assert_eq!(s["params"][1]["scale"], "linear");
    // The values run and recorded are gains inside the range, not their logarithms; the
    // first iteration's four particles, uniform in ln k1 over six decades, are not all in
    // the top one (with a linear range each would be with probability 0.9).
    let (header, rows) = evaluations(&out);
    let k1 = header.iter().position(|h| h == "k1").unwrap();
    let first: Vec<f64> = rows
        .iter()
        .filter(|r| r[0] == "0")
        .map(|r| r[k1].parse().unwrap())
        .collect();
    assert_eq!(first.len(), 4);
    assert!(first.iter().all(|v| (1.0..=1e6).contains(v)), "{first:?}");
    assert!(first.iter().any(|v| *v < 1e5), "{first:?}");
    let (text, g) = best_gains(&out, controllers::Algorithm::Smbc);
    assert!(
        text.contains("# k1 searched in 1..1000000 (log scale)"),
        "{text}"
    );
    assert_eq!(g.get("k1").unwrap(), s["best_values"][0].as_f64().unwrap());
}

#[test]
fn the_observers_rates_reach_the_controller_through_its_gains_file() {
    // Only the observer's w and lambda are searched: if the controller did not read them
    // back from `[observer]`, every particle would run the same law and score the same.
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let start = workspace().join("fixtures/gains/four_cases_model_forces/nndo_smbc_bench.toml");
    let out = dir.path().join("out");
    let d = tune(
        &start.display().to_string(),
        &out,
        &[
            "--params",
            "observer.bandwidth,observer.adaptation_rate",
            "--range",
            "observer.bandwidth=1..1000:log",
            "--range",
            "observer.adaptation_rate=1..1e5:log",
            "--particles",
            "4",
            "--iterations",
            "1",
            "--seed",
            "3",
        ],
    );
    d.assert_code(0);
    let (header, rows) = evaluations(&out);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (w, lambda, fitness) = (
        col("observer.bandwidth"),
        col("observer.adaptation_rate"),
        col("fitness"),
    );
    let mut scores: Vec<f64> = rows.iter().map(|r| r[fitness].parse().unwrap()).collect();
    for r in &rows {
        let (w, lambda): (f64, f64) = (r[w].parse().unwrap(), r[lambda].parse().unwrap());
        assert!(
            (1.0..=1000.0).contains(&w) && (1.0..=1e5).contains(&lambda),
            "{r:?}"
        );
    }
    scores.sort_by(f64::total_cmp);
    scores.dedup();
    assert_eq!(scores.len(), rows.len(), "one score per particle: {rows:?}");
    let s = summary(&out);
    let (_, g) = best_gains(&out, controllers::Algorithm::NndoSmbc);
    let controllers::Gains::NndoSmbc(p) = g else {
        panic!("not nndo-smbc gains")
    };
    assert_eq!(p.observer.bandwidth, s["best_values"][0].as_f64().unwrap());
    assert_eq!(
        p.observer.adaptation_rate,
        s["best_values"][1].as_f64().unwrap()
    );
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
    check(
        SLOW_SMBC,
        &["--params", "k1,kp"],
        "not a tunable setting of `smbc`",
    );
    check(
        SLOW_SMBC,
        &["--params", "observer.bandwidth"],
        "`observer.bandwidth`: not a tunable setting of `smbc`",
    );
    check(
        SLOW_SMBC,
        &["--params", "k1,velocity_filter_hz"],
        "`velocity_filter_hz`: is off (absent) in these gains",
    );
    // A gains file's errors name its file, line and field, as every file's do.
    check(
        &SLOW_SMBC.replace("k2 = 5.0\n", ""),
        &[],
        "start.toml: k2: missing gain (required by `smbc`)",
    );
    check(
        &SLOW_SMBC.replace("k2 = 5.0", "k2 = -5.0"),
        &[],
        "start.toml:6: k2: must not be negative, got -5",
    );
    check(
        &SLOW_SMBC.replace("k2 = 5.0", "k2 = nan"),
        &[],
        "start.toml:6: k2: must be a finite number, got NaN",
    );
    check(
        &format!("{SLOW_SMBC}k3 = 1.0\n"),
        &[],
        "start.toml:7: k3: unknown field `k3`",
    );
    check(SLOW_SMBC, &["--range", "kp=1..10"], "not a tuned parameter");
    check(
        SLOW_SMBC,
        &["--range", "k1=0..10:log"],
        "a log range needs a lower bound above 0",
    );
    // A generic controller's table: the parameters must be named and present.
    check("kp = 1.0\n", &[], "--params");
    check("kp = 1.0\n", &["--params", "ki"], "`ki`: missing");
}

/// `OUT/best_gains.toml`: its text, loaded as SMBC gains (which it must be).
fn best_gains(out: &Path, algo: controllers::Algorithm) -> (String, controllers::Gains) {
    let text = std::fs::read_to_string(out.join("best_gains.toml")).unwrap();
    let g = controllers::Gains::from_toml_str_for(algo, &text, "best").unwrap();
    (text, g)
}

/// `OUT/tune.json`.
fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("tune.json")).unwrap()).unwrap()
}

/// `OUT/evaluations.csv`: the header's names and the rows' cells.
fn evaluations(out: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(out.join("evaluations.csv")).unwrap();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<String>>());
    let header = lines.next().unwrap();
    (header, lines.collect())
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

/// `J = sum_s ITAE_s / ITAE_s(start) + W TV_s / TV_s(start)` from `(ITAE, TV)` pairs.
fn j_of(cases: &[(f64, f64)], start: &[(f64, f64)], w: f64) -> f64 {
    cases
        .iter()
        .zip(start)
        .map(|((i, t), (i0, t0))| i / i0 + w * t / t0)
        .sum()
}

/// `(ITAE, TV)` of each scenario of a `tune.json` evaluation.
fn case_figures(e: &serde_json::Value) -> Vec<(f64, f64)> {
    e["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["itae"].as_f64().unwrap(), c["tv"].as_f64().unwrap()))
        .collect()
}

#[test]
fn tune_on_two_scenarios_normalises_each_by_the_start_gains() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let gains = write_gains(dir.path(), MID_SMBC);
    let out = dir.path().join("out");
    let w = 0.5;
    let d = tune_on(
        &[&step_extend(), &paper_case("ramp.toml")],
        &gains,
        &out,
        &[
            "--particles",
            "2",
            "--iterations",
            "2",
            "--seed",
            "3",
            "-j",
            "2",
            "--tv-weight",
            "0.5",
        ],
    );
    d.assert_code(0);
    let names = ["paper_step_extend", "paper_ramp"];

    let s = summary(&out);
    let listed: Vec<&str> = s["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    assert_eq!(listed, names);
    assert_eq!(s["objective"], "normalised");
    assert_eq!(s["tv_weight"].as_f64(), Some(w));
    assert_eq!(s["evaluations"], 4);
    assert_eq!(s["runs"], 8);
    // Each case is normalised by the start gains' own run: J(start) = n (1 + W).
    let start = case_figures(&s["start"]);
    assert_eq!(start.len(), 2);
    assert!(start.iter().all(|(i, t)| *i > 0.0 && *t > 0.0), "{start:?}");
    let j_start = s["start"]["fitness"].as_f64().unwrap();
    assert!(
        close(j_start, 2.0 * (1.0 + w), 1e-9),
        "J(start) = {j_start}"
    );
    // The best's reported J is the formula over its per-scenario figures.
    let best_j = s["best_fitness"].as_f64().unwrap();
    assert_eq!(s["best"]["fitness"].as_f64(), Some(best_j));
    assert_eq!(s["best"]["values"], s["best_values"]);
    let from_cases = j_of(&case_figures(&s["best"]), &start, w);
    assert!(close(best_j, from_cases, 1e-12), "{best_j} vs {from_cases}");

    // evaluations.csv: the single-scenario columns first, then ITAE and TV per scenario;
    // every completed row's fitness is the formula over its own cells.
    let (header, rows) = evaluations(&out);
    let want = "iteration,particle,k1,k2,fitness,status,deadline_misses,\
                paper_step_extend_itae,paper_step_extend_tv,paper_ramp_itae,paper_ramp_tv";
    assert_eq!(header.join(","), want);
    assert_eq!(rows.len(), 5, "start + 4 evaluations");
    assert_eq!(rows[0][0], "start");
    let num = |r: &[String], i: usize| r[i].parse::<f64>().unwrap();
    let figures = |r: &[String]| vec![(num(r, 7), num(r, 8)), (num(r, 9), num(r, 10))];
    assert_eq!(figures(&rows[0]), start);
    for r in rows.iter().filter(|r| r[5] == "completed") {
        let j = j_of(&figures(r), &start, w);
        assert!(close(num(r, 4), j, 1e-12), "{r:?}: J {j}");
    }
    // Each scenario's start run has its own directory; the terminal shows both cases.
    for n in names {
        assert!(out.join("start").join(n).join("run/signals.csv").is_file());
        assert!(d.stdout.contains(n), "{}", d.stdout);
    }
}

#[test]
fn a_positive_tv_weight_picks_a_smoother_best_on_the_same_swarm() {
    ensure_bench_controller();
    let dir = tempfile::tempdir().unwrap();
    let gains = write_gains(dir.path(), MID_SMBC);
    // One iteration: with the same seed both tunings score the same swarm, so the best by
    // ITAE + W TV cannot have more TV than the best by ITAE (if it had, it would lose on
    // both terms). With 8 particles on this seed the ITAE-best is not the smoothest, so
    // the TV term must pick another particle: ignoring the weight would fail here.
    let best = |w: &str| {
        let out = dir.path().join(format!("w{w}"));
        let d = tune_on(
            &[&paper_case("ramp.toml")],
            &gains,
            &out,
            &[
                "--particles",
                "8",
                "--iterations",
                "1",
                "--seed",
                "1",
                "-j",
                "2",
                "--tv-weight",
                w,
            ],
        );
        d.assert_code(0);
        let (_, rows) = evaluations(&out);
        let swarm: Vec<(String, String)> =
            rows.iter().map(|r| (r[2].clone(), r[3].clone())).collect();
        (summary(&out), swarm)
    };
    let (plain, swarm0) = best("0");
    let (weighted, swarm1) = best("1");
    assert_eq!(swarm0, swarm1, "the same seed evaluates the same swarm");
    // W = 0 on one scenario is the paper's plain ITAE.
    assert_eq!(plain["objective"], "itae");
    let (itae0, tv0) = case_figures(&plain["best"])[0];
    assert_eq!(plain["best_fitness"].as_f64(), Some(itae0));
    assert_eq!(weighted["objective"], "normalised");
    let (itae1, tv1) = case_figures(&weighted["best"])[0];
    assert!(tv1 < tv0, "TV with W = 1: {tv1} V, with W = 0: {tv0} V");
    assert!(
        itae1 >= itae0,
        "ITAE with W = 1: {itae1}, with W = 0: {itae0}"
    );
}

#[test]
fn bad_scenarios_and_tv_weights_exit_2_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let gains = write_gains(dir.path(), SLOW_SMBC);
    let out = dir.path().join("out");
    let step = step_extend();
    let check = |scenarios: &[&str], extra: &[&str], needles: &[&str]| {
        let d = tune_on(scenarios, &gains, &out, extra);
        d.assert_code(2);
        for n in needles {
            assert!(d.stderr.contains(n), "want `{n}` in: {}", d.stderr);
        }
    };
    check(&[&step], &["--tv-weight", "-1"], &["--tv-weight", "-1"]);
    check(&[&step], &["--tv-weight", "nan"], &["--tv-weight", "NaN"]);
    let missing = dir.path().join("no_such_case.toml").display().to_string();
    check(&[&step, &missing], &[], &["no_such_case.toml"]);
    check(
        &[&step, &step],
        &[],
        &["`paper_step_extend` is also that of"],
    );
    // A case that runs the controller on other cylinders: the shared gains would not mean
    // the same controller.
    let fixtures = workspace().join("fixtures");
    let other = dir.path().join("other.toml");
    let text = std::fs::read_to_string(fixtures.join("paper/ramp.toml"))
        .unwrap()
        .replace("\"../", &format!("\"{}/", fixtures.display()))
        .replace("\"paper_ramp\"", "\"other\"")
        .replace(
            "\"--cylinders\", \"bucket\"",
            "\"--cylinders\", \"bucket,arm\"",
        );
    std::fs::write(&other, text).unwrap();
    let other = other.display().to_string();
    check(
        &[&step, &other],
        &[],
        &[
            "other.toml",
            "step_extend.toml",
            "must run the same controller",
        ],
    );
}
