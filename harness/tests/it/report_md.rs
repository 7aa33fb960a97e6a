//! The human report end to end: `hil run` writes `report.md` and its SVG charts from the
//! run's own data; the new references (`csv`), the `random` disturbance, the step, CAN
//! and safe-state criteria, and what each of them puts in report.json and junit.xml.

use std::path::{Path, PathBuf};

use crate::common::{
    field_strs, hil_run, hil_run_p, num, p_controller_cmd, read, report, write_scenario,
};

/// Parses an SVG (fails if it is not well-formed XML) and returns its `<text>` contents
/// and the number of points of each `<polyline>`.
fn svg(path: &Path) -> (Vec<String>, Vec<usize>) {
    let text = read(path);
    let doc =
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let texts = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| n.text().unwrap_or("").trim().to_string())
        .collect();
    let lines = doc
        .descendants()
        .filter(|n| n.has_tag_name("polyline"))
        .map(|n| {
            n.attribute("points")
                .unwrap_or("")
                .split_whitespace()
                .count()
        })
        .collect();
    (texts, lines)
}

/// The image links of a Markdown text, `![alt](target)`.
fn images(md: &str) -> Vec<PathBuf> {
    md.split("](")
        .skip(1)
        .filter_map(|rest| rest.split(')').next())
        .filter(|t| t.ends_with(".svg"))
        .map(PathBuf::from)
        .collect()
}

#[test]
fn a_run_writes_report_md_with_charts_of_its_own_data() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "md_step",
        "duration = 2.0",
        "",
        "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.15\nat = 0.2\n\n\
         [criteria.bucket]\nmax_abs_error_mm = 101.0\nrise_time_s = 1.5\novershoot_mm = 50.0\n\
         settling_time_s = 1.7\ncommand_total_variation_v = 1000.0\n\n\
         [criteria.can]\nlatency_p99_us = 10000000.0\nframes_lost = 0\ncrc_errors = 0\n\
         no_safe_state_trip = true\n",
    );
    let out = tmp.path().join("run");
    let d = hil_run_p(&sc, &out, &[]);
    d.assert_code(0);
    let r = report(&out);
    assert_eq!(r["schema_version"], "1.5");

    // report.json: the new figures.
    let b = &r["cylinders"]["bucket"];
    let steps = b["steps"].as_array().expect("steps[]");
    assert_eq!(steps.len(), 1);
    assert_eq!(steps[0], b["step"]);
    let rise = num(&steps[0]["rise_time_s"]);
    assert!(rise > 0.0 && rise < 1.5, "rise {rise}");
    assert!((num(&steps[0]["size_mm"]) - 100.0).abs() < 1e-9);
    assert!(num(&b["command_total_variation_v"]) > 0.0);
    let can = &r["can"];
    assert_eq!(num(&can["safe_state_trips"]), 0.0);
    let periods = can["periods"].as_array().expect("can.periods");
    let find = |source: &str, name: &str| {
        periods
            .iter()
            .find(|p| p["source"] == source && p["name"] == name)
            .unwrap_or_else(|| panic!("no {source} {name} in {periods:?}"))
    };
    // One Sync and one Valve_Cmd per 2 ms tick, on virtual time.
    for (source, name, id) in [
        ("plant", "Sync", "0x010"),
        ("controller", "Valve_Cmd", "0x020"),
    ] {
        let p = find(source, name);
        assert_eq!(p["id"], id);
        assert_eq!(num(&p["frames"]), 1000.0, "{p}");
        assert!((num(&p["period_mean_us"]) - 2000.0).abs() < 20.0, "{p}");
        assert!(
            num(&p["jitter_us"]) >= 0.0 && num(&p["jitter_us"]) < 2000.0,
            "{p}"
        );
    }

    // Every criterion is a junit test case, and passed.
    let names = field_strs(&r["criteria"], "name");
    let junit = read(&out.join("junit.xml"));
    for name in [
        "bucket.rise_time_s",
        "bucket.overshoot_mm",
        "bucket.settling_time_s",
        "bucket.command_total_variation_v",
        "can.latency_p99_us",
        "can.frames_lost",
        "can.crc_errors",
        "can.no_safe_state_trip",
    ] {
        assert!(names.contains(&name), "{name} not in {names:?}");
        assert!(
            junit.contains(&format!("name=\"{name}\"")),
            "{name} not in junit"
        );
    }
    assert!(!junit.contains("<failure"), "{junit}");

    // report.md: verdict, tables, and one image per chart, each a file of the run.
    let md = read(&out.join("report.md"));
    for needle in [
        "# Run report: md_step",
        "**Verdict: PASS**",
        "| `bucket.rise_time_s` |",
        "| `can.no_safe_state_trip` |",
        "## Tracking",
        "### Steps",
        "## CAN",
        "| controller | `0x020` | Valve_Cmd | 1000 |",
        "## Events",
    ] {
        assert!(md.contains(needle), "{needle:?} not in report.md:\n{md}");
    }
    let imgs = images(&md);
    let want: Vec<PathBuf> = ["position", "error", "command", "pressure"]
        .iter()
        .map(|k| PathBuf::from(format!("plots/bucket_{k}.svg")))
        .chain([PathBuf::from("plots/latency.svg")])
        .collect();
    assert_eq!(imgs, want, "{md}");

    // The charts are drawn from the run's data: 1000 ticks -> 1000-point curves, with
    // the right legends.
    for (file, labels, curves) in [
        (
            "plots/bucket_position.svg",
            &["reference", "position"][..],
            2,
        ),
        ("plots/bucket_error.svg", &["error"][..], 1),
        ("plots/bucket_command.svg", &["command"][..], 1),
        (
            "plots/bucket_pressure.svg",
            &["cap side", "rod side"][..],
            2,
        ),
    ] {
        let (texts, lines) = svg(&out.join(file));
        for l in labels {
            assert!(texts.iter().any(|t| t == l), "{l} not in {file}: {texts:?}");
        }
        assert!(texts.iter().any(|t| t == "t [s]"), "{file}");
        assert_eq!(
            lines.iter().filter(|&&n| n == 1000).count(),
            curves,
            "{file}: {lines:?}"
        );
    }
    let samples = num(&can["latency_us"]["samples"]) as u64;
    assert_eq!(samples, 1000);
    let (texts, _) = svg(&out.join("plots/latency.svg"));
    assert!(texts.iter().any(|t| t == "1000 samples"), "{texts:?}");
    assert!(texts.iter().any(|t| t == "latency [us]"));
}

#[test]
fn csv_reference_and_random_load_run_reproducibly_and_a_tight_rise_time_fails() {
    let tmp = tempfile::tempdir().unwrap();
    // 50 mm -> 120 mm over a second and back, as a planned trajectory would come.
    std::fs::write(
        tmp.path().join("traj.csv"),
        "t_s,position_m\n0,0.05\n0.5,0.05\n1.5,0.12\n2.5,0.05\n",
    )
    .unwrap();
    let body = "[reference.bucket]\nkind = \"csv\"\nfile = \"traj.csv\"\n\n\
                [disturbance.bucket]\nkind = \"random\"\nstd = 200.0\nhigh_hz = 10.0\n\n\
                [criteria.bucket]\nmax_abs_error_mm = 200.0\nsteady_state_error_mm = 0.001\n";
    let sc = write_scenario(tmp.path(), "md_csv", "duration = 2.0", "", body);
    let runs: Vec<PathBuf> = ["a", "b", "c"].iter().map(|n| tmp.path().join(n)).collect();
    for (out, seed) in runs.iter().zip(["7", "7", "8"]) {
        let d = hil_run_p(&sc, out, &["--seed", seed]);
        // A csv reference makes no step: a step criterion is not measurable and fails.
        d.assert_code(1);
    }
    let r = report(&runs[0]);
    let c = r["criteria"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "bucket.steady_state_error_mm")
        .expect("criterion");
    assert_eq!(
        (c["passed"].as_bool(), c["value"].is_null()),
        (Some(false), true),
        "{c}"
    );
    let md = read(&runs[0].join("report.md"));
    assert!(md.contains("**Verdict: FAIL**"), "{md}");
    assert!(
        md.contains("| `bucket.steady_state_error_mm` | — | 0.001 | **FAIL** |"),
        "{md}"
    );
    let junit = read(&runs[0].join("junit.xml"));
    assert_eq!(junit.matches("<failure").count(), 1, "{junit}");

    // The reference follows the file (spline through its rows), the load is noise of
    // the seed: identical for seed 7 twice, different for seed 8.
    let column = |dir: &Path, name: &str| -> Vec<f64> {
        let csv = read(&dir.join("signals.csv"));
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let i = header.iter().position(|h| *h == name).unwrap();
        lines
            .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
            .collect()
    };
    let reference = column(&runs[0], "bucket_ref_m");
    assert_eq!(reference[0], 0.05);
    assert!(
        (reference[750] - 0.12).abs() < 1e-12,
        "t = 1.5 s is a knot: {}",
        reference[750]
    );
    let (la, lb, lc) = (
        column(&runs[0], "bucket_load_n"),
        column(&runs[1], "bucket_load_n"),
        column(&runs[2], "bucket_load_n"),
    );
    assert_eq!(la, lb);
    assert_ne!(la, lc);
    let mean = la.iter().sum::<f64>() / la.len() as f64;
    let std = (la.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / la.len() as f64).sqrt();
    assert!(std > 100.0 && std < 300.0, "load std {std} N (set: 200)");
}

#[test]
fn a_bad_csv_row_is_invalid_input_naming_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("traj.csv"), "0,0.05\n1,0.06\n2,oops\n").unwrap();
    let sc = write_scenario(
        tmp.path(),
        "md_badcsv",
        "duration = 1.0",
        "",
        "[reference.bucket]\nkind = \"csv\"\nfile = \"traj.csv\"\n",
    );
    let d = hil_run_p(&sc, &tmp.path().join("run"), &[]);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    let want = format!(
        "{}:3: column 2 (position): `oops` is not a number",
        tmp.path().join("traj.csv").display()
    );
    assert!(d.stderr.contains(&want), "{}", d.stderr);
    assert!(d.stderr.contains("reference.bucket.file"), "{}", d.stderr);
}

#[test]
fn a_safe_state_trip_fails_its_criterion_and_shows_in_report_md() {
    let tmp = tempfile::tempdir().unwrap();
    let sc = write_scenario(
        tmp.path(),
        "md_hang",
        "duration = 2.0",
        "response_timeout_s = 0.02",
        "[reference.bucket]\nkind = \"triangle\"\nfrom = 0.05\nto = 0.1\nperiod_s = 1.0\n\n\
         [criteria.can]\nno_safe_state_trip = true\n",
    );
    let out = tmp.path().join("run");
    let d = hil_run(&sc, &out, &p_controller_cmd("--hang-after-ticks 100"), &[]);
    assert_eq!(d.code, Some(3), "{}", d.stderr);
    let r = report(&out);
    assert_eq!(num(&r["can"]["safe_state_trips"]), 1.0);
    let c = &r["criteria"][0];
    assert_eq!(
        (
            c["name"].as_str(),
            c["value"].as_f64(),
            c["passed"].as_bool()
        ),
        (Some("can.no_safe_state_trip"), Some(1.0), Some(false))
    );
    let junit = read(&out.join("junit.xml"));
    let doc = roxmltree::Document::parse(&junit).unwrap();
    let case = doc
        .descendants()
        .find(|n| {
            n.has_tag_name("testcase") && n.attribute("name") == Some("can.no_safe_state_trip")
        })
        .unwrap_or_else(|| panic!("no test case for the criterion: {junit}"));
    assert!(
        case.children().any(|n| n.has_tag_name("failure")),
        "{junit}"
    );
    let md = read(&out.join("report.md"));
    assert!(md.contains("**Verdict: CONTROLLER_FAULT**"), "{md}");
    assert!(md.contains("| safe_state | 1 |"), "{md}");
    assert!(md.contains("| deadline_miss | 10 |"), "{md}");
    // Charts up to the trip: the run ended 0.1 s after it.
    let (_, lines) = svg(&out.join("plots/bucket_position.svg"));
    let ticks = num(&r["cylinders"]["bucket"]["samples"]) as usize;
    assert!(
        ticks < 1000 && lines.iter().filter(|&&n| n == ticks).count() == 2,
        "{ticks} {lines:?}"
    );
}

#[test]
fn bad_limits_and_a_disturbance_above_nyquist_are_invalid_input() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, body, needle) in [
        (
            "md_neg_limit",
            "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.1\n\n[criteria.bucket]\nrise_time_s = -1.0\n",
            "criteria.bucket.rise_time_s: must be a finite limit >= 0, got -1",
        ),
        (
            "md_nyquist",
            "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.1\n\n[disturbance.bucket]\nkind = \"random\"\nstd = 10.0\nhigh_hz = 300.0\n",
            "disturbance.bucket.high_hz: 300 Hz: must be below the Nyquist frequency of the control period, 250 Hz",
        ),
        (
            "md_trapezoid",
            "[reference.bucket]\nkind = \"trapezoid\"\nfrom = 0.05\nto = 0.1\nrise_s = 1.0\nhold_s = 1.0\nfall_s = 1.0\nperiod_s = 2.0\n",
            "reference.bucket.period_s: must be at least rise_s + hold_s + fall_s = 3, got 2",
        ),
    ] {
        let sc = write_scenario(tmp.path(), name, "duration = 1.0", "", body);
        let d = crate::common::run(&["check", sc.to_str().unwrap()]);
        assert_eq!(d.code, Some(2), "{name}: {}", d.stderr);
        assert!(
            d.stderr.contains(&format!("{}:", sc.display())),
            "{name}: {}",
            d.stderr
        );
        assert!(d.stderr.contains(needle), "{name}: {}", d.stderr);
    }
}
