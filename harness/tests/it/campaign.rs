//! `hil campaign` end to end: the real binary, real controller processes (the
//! `p_controller` example), small campaigns of short runs.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use crate::common::{self, Running, p_controller, read, run_for, write_scenario};

const T: Duration = Duration::from_secs(300);

/// How many runs [`small_campaign`] has.
pub(crate) fn small_campaign_runs() -> usize {
    8
}

/// A step scenario and a campaign over it: 2 controllers x 2 faults (none, a sensor bias)
/// x 2 draws (plant mass normal, step height uniform) = 8 runs of `duration` s.
pub(crate) fn small_campaign(dir: &Path, duration: f64) -> PathBuf {
    write_scenario(
        dir,
        "step",
        &format!("duration = {duration}"),
        "response_timeout_s = 0.5",
        "[reference.bucket]\nkind = \"step\"\nfrom = 0.05\nto = 0.15\nat = 0.05\n\n\
         [criteria.bucket]\nmean_abs_error_mm = 80.0\n",
    );
    let p = p_controller();
    let text = format!(
        r#"name = "small"
scenario = "step.toml"
seed = 11
draws = 2

[set]
controller.command = ["{p}", "--bus", "{{bus}}"]

[criteria.can]
deadline_misses = 0

[campaign_criteria]
min_pass_rate = 0.5

[[axis]]
name = "controller"
controllers = [
  {{ label = "kp200", command = "{p} --bus {{bus}} --kp 200" }},
  {{ label = "kp400", command = "{p} --bus {{bus}} --kp 400" }},
]

[[axis]]
name = "fault"
faults = [
  {{ label = "none" }},
  {{ label = "bias", layer = "plant", target = "bucket.position", kind = "bias", bias = 0.003, start_s = 0.1 }},
]

[[axis]]
name = "mass"
path = "plant.params.load.moving_mass"
draw = {{ dist = "normal", mean = 833.0, std_dev = 100.0, min = 600.0, max = 1000.0 }}

[[axis]]
name = "to"
path = "reference.bucket.to"
draw = {{ dist = "uniform", min = 0.1, max = 0.2 }}
"#,
        p = p.display()
    );
    let path = dir.join("small.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn campaign(args: &[&str]) -> common::Done {
    let mut all = vec!["campaign"];
    all.extend_from_slice(args);
    run_for(&all, T)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p).and_then(|m| m.modified()).unwrap()
}

#[test]
fn campaign_whole_equals_three_shards_merged() {
    let tmp = tempfile::tempdir().unwrap();
    let file = small_campaign(tmp.path(), 0.5);
    let whole = tmp.path().join("whole");
    let d = campaign(&[s(&file), "-j", "2", "--out", s(&whole)]);
    d.assert_code(0);
    let csv = read(&whole.join("campaign.csv"));
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 1 + 8, "{csv}");
    assert!(
        rows[0].starts_with(
            "run_id,controller,fault,mass,to,verdict,safe_state,bucket.max_abs_error_mm"
        ),
        "{}",
        rows[0]
    );
    // Every run has its own directory with the runner's evidence.
    for row in &rows[1..] {
        let id = row.split(',').next().unwrap();
        for f in ["report.json", "run.json", "bus.log", "signals.csv"] {
            assert!(whole.join("runs").join(id).join(f).is_file(), "{id}/{f}");
        }
    }
    // The draws differ between draws and are shared across controllers and faults.
    let masses: std::collections::BTreeSet<&str> = rows[1..]
        .iter()
        .map(|r| r.split(',').nth(3).unwrap())
        .collect();
    assert_eq!(masses.len(), 2, "{csv}");
    // The fault axis's bias was injected into its runs only, and changed the tracking.
    let report = |id: &str| common::report(&whole.join("runs").join(id));
    let (biased, clean) = (report("kp200-bias-d000"), report("kp200-none-d000"));
    assert_eq!(
        biased["fault_counts"]["bias"], 1,
        "switched on once: {biased}"
    );
    assert!(clean["fault_counts"].get("bias").is_none());
    assert_ne!(biased["cylinders"], clean["cylinders"]);
    let junit = read(&whole.join("junit.xml"));
    assert_eq!(junit.matches("<testcase ").count(), 8, "{junit}");
    let summary = read(&whole.join("summary.md"));
    assert!(
        summary.contains("## Pass rate: fault x controller"),
        "{summary}"
    );
    assert!(summary.contains("](runs/"), "{summary}");
    let svg = read(&whole.join("plots/max_error_vs_mass.svg"));
    assert!(
        svg.contains("kp200") && svg.contains("kp400"),
        "one series per controller"
    );

    let sharded = tmp.path().join("sharded");
    let mut dirs = Vec::new();
    let mut total = 0;
    for i in 0..3 {
        let out = sharded.join(format!("s{i}"));
        let shard = format!("{i}/3");
        let d = campaign(&[s(&file), "-j", "2", "--out", s(&out), "--shard", &shard]);
        assert_eq!(d.code, Some(0), "shard {i}: {}", d.stderr);
        total += std::fs::read_dir(out.join("runs")).map_or(0, |r| r.count());
        dirs.push(out);
    }
    assert_eq!(total, 8, "every run in exactly one shard");
    let merged = tmp.path().join("merged");
    let mut args = vec!["merge"];
    args.extend(dirs.iter().map(|d| s(d)));
    args.extend(["--out", s(&merged)]);
    let d = campaign(&args);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert_eq!(read(&merged.join("campaign.csv")), csv);
    assert_eq!(
        read(&merged.join("campaign.json")),
        read(&whole.join("campaign.json"))
    );
    assert_eq!(read(&merged.join("summary.md")), summary);
    assert!(merged.join("runs/kp400-bias-d001/report.json").is_file());
}

/// Regression (issue 25, defect 4): two signals a few ms apart made `hil campaign` exit 1
/// at once with no campaign files. Now: exit 130, the results written and marked
/// `incomplete`, the interrupted run's controller group gone.
#[test]
fn two_signals_to_a_campaign_still_write_its_files_and_exit_130() {
    let tmp = tempfile::tempdir().unwrap();
    let file = small_campaign(tmp.path(), 60.0);
    let out = tmp.path().join("out");
    let mut p = Running::spawn(&["campaign", s(&file), "-j", "1", "--out", s(&out)]);
    p.wait_stderr("hil: campaign: [1/8]", Duration::from_secs(120));
    std::thread::sleep(Duration::from_millis(300));
    p.signal(libc::SIGINT);
    std::thread::sleep(Duration::from_millis(5));
    p.signal(libc::SIGTERM);
    let d = p.finish(Duration::from_secs(60));
    assert_eq!(d.code, Some(130), "{}", d.stderr);
    let json: serde_json::Value = serde_json::from_str(&read(&out.join("campaign.json"))).unwrap();
    assert_eq!(json["verdict"], "incomplete");
    for f in ["campaign.csv", "summary.md", "junit.xml"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for d in std::fs::read_dir(out.join("runs")).unwrap() {
        let d = d.unwrap().path();
        if !d.join("report.json").is_file() {
            continue;
        }
        let pid = common::report(&d)["controller_pid"].as_i64().unwrap();
        // SAFETY: kill(2) with signal 0 only probes whether the process group exists.
        assert_ne!(
            unsafe { libc::kill(-(pid as libc::pid_t), 0) },
            0,
            "controller group {pid} still alive"
        );
    }
}

#[test]
fn interrupted_campaign_resumes_without_redoing_finished_runs() {
    let tmp = tempfile::tempdir().unwrap();
    // Long runs (60 s simulated), so that SIGINT lands while one is going.
    let file = small_campaign(tmp.path(), 60.0);
    let out = tmp.path().join("out");
    let mut p = Running::spawn(&["campaign", s(&file), "-j", "1", "--out", s(&out)]);
    let line = p.wait_stderr("hil: campaign: [1/8]", Duration::from_secs(120));
    let first = line.split_whitespace().nth(3).unwrap().to_string();
    // The worker starts the next run right after that line; give it time to be under way
    // (a run of 60 s simulated takes several times longer).
    std::thread::sleep(Duration::from_millis(300));
    p.signal(libc::SIGINT);
    let d = p.finish(Duration::from_secs(60));
    assert_eq!(d.code, Some(130), "{}", d.stderr);
    let json: serde_json::Value = serde_json::from_str(&read(&out.join("campaign.json"))).unwrap();
    assert_eq!(json["verdict"], "incomplete");
    let done_before = json["summary"]["runs_done"].as_u64().unwrap();
    assert!((1..8).contains(&done_before), "{json}");
    let finished = out.join("runs").join(&first).join("report.json");
    let stamp = mtime(&finished);
    // No controller outlives the campaign: the interrupted run's report says it was stopped.
    let aborted: Vec<PathBuf> = std::fs::read_dir(out.join("runs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|d| common::report(d)["verdict"] == "aborted")
        .collect();
    assert_eq!(aborted.len(), 1, "one run was cut short");
    let pid = common::report(&aborted[0])["controller_pid"]
        .as_i64()
        .unwrap();
    // SAFETY: kill(2) with signal 0 only probes whether the process group exists.
    assert_ne!(
        unsafe { libc::kill(-(pid as libc::pid_t), 0) },
        0,
        "controller group {pid} still alive"
    );

    // A partial run left by a crash (no report) is redone too.
    let partial = out.join("runs").join("kp400-none-d001");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::write(partial.join("bus.log"), "junk").unwrap();

    let d = campaign(&[s(&file), "-j", "2", "--out", s(&out)]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    assert!(
        d.stderr.contains(&format!(
            "{done_before} already complete, {} to run",
            8 - done_before
        )),
        "{}",
        d.stderr
    );
    assert_eq!(mtime(&finished), stamp, "{first} was run again");
    assert!(!d.stderr.contains(&format!("] {first} ")), "{}", d.stderr);
    let json: serde_json::Value = serde_json::from_str(&read(&out.join("campaign.json"))).unwrap();
    assert_eq!(json["verdict"], "pass");
    assert_eq!(json["summary"]["runs_done"], 8);
    assert!(partial.join("report.json").is_file());

    // Nothing left to do: a third start runs nothing.
    let d = campaign(&[s(&file), "--out", s(&out)]);
    assert_eq!(d.code, Some(0));
    assert!(
        d.stderr.contains("8 already complete, 0 to run"),
        "{}",
        d.stderr
    );
}

/// Writes `small.toml` with `edit` applied to its text and expects exit 2 with
/// `small.toml:LINE: FIELD`, LINE being the first line of the edited text holding `at`,
/// and every string of `want`.
fn bad(edit: impl Fn(String) -> String, at: &str, field: &str, want: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let file = small_campaign(tmp.path(), 0.2);
    let text = edit(read(&file));
    let line = text
        .lines()
        .position(|l| l.contains(at))
        .expect("marker in the text")
        + 1;
    std::fs::write(&file, text).unwrap();
    let d = campaign(&[s(&file), "--out", s(&tmp.path().join("out"))]);
    assert_eq!(d.code, Some(2), "stderr:\n{}", d.stderr);
    let place = format!("small.toml:{line}: {field}: ");
    assert!(d.stderr.contains(&place), "{place:?} not in:\n{}", d.stderr);
    for w in want {
        assert!(d.stderr.contains(w), "{w:?} not in:\n{}", d.stderr);
    }
    assert!(
        !tmp.path().join("out").exists(),
        "nothing may be run or written"
    );
}

#[test]
fn campaign_bad_input_names_file_line_field() {
    // An axis path the scenario does not have: a plant parameter, a scenario field.
    bad(
        |t| t.replace("load.moving_mass", "load.moving_mas"),
        "moving_mas",
        "axis[2].path",
        &["`plant.params.load.moving_mas` does not exist"],
    );
    bad(
        |t| t.replace("reference.bucket.to\"", "reference.bucket.too\""),
        "bucket.too",
        "axis[3].path",
        &["`reference.bucket.too` does not exist"],
    );
    // Bounds of a distribution.
    bad(
        |t| t.replace("min = 0.1, max = 0.2", "min = 0.3, max = 0.2"),
        "min = 0.3",
        "axis[3].draw.max",
        &["must be > min"],
    );
    bad(
        |t| t.replace("min = 600.0, max = 1000.0", "min = 2000.0, max = 3000.0"),
        "min = 2000.0",
        "axis[2].draw.min",
        &["probability"],
    );
    // An empty axis.
    bad(
        |t| {
            let start = t.find("faults = [").unwrap();
            let end = t[start..].find("\n]\n").unwrap() + start + 3;
            format!("{}faults = []\n{}", &t[..start], &t[end..])
        },
        "faults = []",
        "axis[1].faults",
        &["empty"],
    );
    // A fault value the scenario's checks refuse: blamed on the value's line.
    bad(
        |t| t.replace("bias = 0.003", "bias = \"x\""),
        "bias = \"x\"",
        "axis[1].faults[1]",
        &["the fault { bias = \"x\"", "invalid type"],
    );
}

#[test]
fn shard_out_of_range_and_merging_different_campaigns_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let file = small_campaign(tmp.path(), 0.2);
    for shard in ["4/3", "3/3", "x/3", "1/0"] {
        let d = campaign(&[s(&file), "--shard", shard, "--list"]);
        assert_eq!(d.code, Some(2), "{shard}: {}", d.stderr);
        assert!(d.stderr.contains("--shard"), "{}", d.stderr);
    }
    // The environment of a Kubernetes Indexed Job.
    let out = common::hil()
        .args(["campaign", s(&file), "--shard", "env/3", "--list"])
        .env("JOB_COMPLETION_INDEX", "2")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stderr).contains("in shard 2/3 of 8"));

    // Two different campaigns (another seed: other draws) do not merge.
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    let d = campaign(&[s(&file), "--out", s(&a), "--shard", "0/4"]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    std::fs::write(&file, read(&file).replace("seed = 11", "seed = 12")).unwrap();
    let d = campaign(&[s(&file), "--out", s(&b), "--shard", "0/4"]);
    assert_eq!(d.code, Some(0), "{}", d.stderr);
    let d = campaign(&["merge", s(&a), s(&b), "--out", s(&tmp.path().join("m"))]);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(d.stderr.contains("different campaigns"), "{}", d.stderr);
    // Nor does a resume into the other campaign's directory.
    let d = campaign(&[s(&file), "--out", s(&a), "--shard", "0/4"]);
    assert_eq!(d.code, Some(2), "{}", d.stderr);
    assert!(d.stderr.contains("another campaign"), "{}", d.stderr);
}
