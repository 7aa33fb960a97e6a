//! The distributed path for real: `deploy/slurm/campaign.sbatch` submitted to a
//! single-node Slurm (Debian's slurmctld, slurmd and munge, configured in a scratch
//! directory) as an array of three, merged by a dependent job and compared byte for byte
//! with the same campaign run on one machine, one task killed and requeued on the way;
//! and `deploy/kubernetes/campaign-job.yaml` validated against the Kubernetes API schema
//! (kubernetes-validate, offline) with its commands parsed by the `hil` they name.
//!
//! Slurm needs root (slurmd starts the job steps) and the Debian packages, which
//! `scripts/test` installs; without them the Slurm test says so and skips, unless
//! `HIL_REQUIRE_SLURM=1` (set by `scripts/test`), where their absence is a failure.

use std::io::Read;
use std::net::TcpListener;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use crate::campaign::{small_campaign, small_campaign_runs};
use crate::common::{self, read, workspace};

/// A single-node Slurm cluster of this machine, its state in a scratch directory; shut
/// down (controller, node daemon, munge) when dropped.
struct Slurm {
    dir: tempfile::TempDir,
    conf: PathBuf,
}

/// Why the Slurm test cannot run here (`None`: it can).
fn slurm_missing() -> Option<String> {
    for prog in [
        "slurmctld",
        "slurmd",
        "sbatch",
        "scontrol",
        "squeue",
        "munged",
    ] {
        let found = std::env::var_os("PATH")
            .map(|p| std::env::split_paths(&p).any(|d| d.join(prog).is_file()))
            .unwrap_or(false)
            || Path::new("/usr/sbin").join(prog).is_file();
        if !found {
            return Some(format!(
                "`{prog}` is not installed (Debian: slurmctld slurmd slurm-client munge)"
            ));
        }
    }
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Some("slurmd must run as root to start job steps".into());
    }
    None
}

fn sbin(prog: &str) -> Command {
    let path = Path::new("/usr/sbin").join(prog);
    Command::new(if path.is_file() { path } else { prog.into() })
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free TCP port")
        .port()
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "localhost".into())
}

#[track_caller]
fn ok(out: Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what}: {}\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

impl Slurm {
    /// Starts munged, slurmctld and slurmd on free ports and waits for the node to be idle.
    fn start() -> Slurm {
        let dir = tempfile::Builder::new()
            .prefix("hil-slurm")
            .tempdir()
            .unwrap();
        let d = dir.path();
        for sub in ["state", "spool", "log"] {
            std::fs::create_dir(d.join(sub)).unwrap();
        }
        // munge: a fresh key, its own socket (the system's munged, if any, is left alone).
        let mut key = vec![0u8; 1024];
        std::fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut key))
            .unwrap();
        let key_file = d.join("munge.key");
        std::fs::write(&key_file, &key).unwrap();
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o400)).unwrap();
        let socket = d.join("munge.socket");
        ok(
            sbin("munged")
                .arg(format!("--key-file={}", key_file.display()))
                .arg(format!("--socket={}", socket.display()))
                .arg(format!("--pid-file={}", d.join("munged.pid").display()))
                .arg(format!("--log-file={}", d.join("log/munged.log").display()))
                .arg(format!("--seed-file={}", d.join("munge.seed").display()))
                .arg("--force")
                .output()
                .unwrap(),
            "munged",
        );
        let host = hostname();
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let conf = d.join("slurm.conf");
        let p = |s: &str| d.join(s).display().to_string();
        std::fs::write(
            &conf,
            format!(
                "ClusterName=hiltest\n\
                 SlurmctldHost={host}(127.0.0.1)\n\
                 SlurmctldPort={ctld}\n\
                 SlurmdPort={slurmd}\n\
                 SlurmUser=root\n\
                 SlurmdUser=root\n\
                 AuthType=auth/munge\n\
                 AuthInfo=socket={socket}\n\
                 CredType=cred/munge\n\
                 StateSaveLocation={state}\n\
                 SlurmdSpoolDir={spool}\n\
                 SlurmctldPidFile={ctld_pid}\n\
                 SlurmdPidFile={slurmd_pid}\n\
                 SlurmctldLogFile={ctld_log}\n\
                 SlurmdLogFile={slurmd_log}\n\
                 ProctrackType=proctrack/linuxproc\n\
                 TaskPlugin=task/none\n\
                 JobAcctGatherType=jobacct_gather/none\n\
                 AccountingStorageType=accounting_storage/none\n\
                 JobCompType=jobcomp/none\n\
                 SelectType=select/cons_tres\n\
                 SelectTypeParameters=CR_Core\n\
                 MpiDefault=none\n\
                 SwitchType=switch/none\n\
                 PlugStackConfig=/dev/null\n\
                 ReturnToService=2\n\
                 MinJobAge=3600\n\
                 KillWait=10\n\
                 SchedulerType=sched/builtin\n\
                 NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=1024 State=UNKNOWN\n\
                 PartitionName=hil Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
                ctld = free_port(),
                slurmd = free_port(),
                socket = socket.display(),
                state = p("state"),
                spool = p("spool"),
                ctld_pid = p("slurmctld.pid"),
                slurmd_pid = p("slurmd.pid"),
                ctld_log = p("log/slurmctld.log"),
                slurmd_log = p("log/slurmd.log"),
            ),
        )
        .unwrap();
        let slurm = Slurm { dir, conf };
        ok(
            slurm.sbin("slurmctld").arg("-c").output().unwrap(),
            "slurmctld",
        );
        ok(slurm.sbin("slurmd").output().unwrap(), "slurmd");
        let until = Instant::now() + Duration::from_secs(60);
        loop {
            let state = slurm
                .cmd("sinfo")
                .args(["-h", "-o", "%t"])
                .output()
                .unwrap();
            if String::from_utf8_lossy(&state.stdout).trim() == "idle" {
                break;
            }
            assert!(
                Instant::now() < until,
                "the node did not come up idle in 60 s: {}\n{}",
                String::from_utf8_lossy(&state.stdout),
                slurm.logs()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
        slurm
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    /// A Slurm client command of this cluster.
    fn cmd(&self, prog: &str) -> Command {
        let mut c = Command::new(prog);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn sbin(&self, prog: &str) -> Command {
        let mut c = sbin(prog);
        c.env("SLURM_CONF", &self.conf).arg("-f").arg(&self.conf);
        c
    }

    fn logs(&self) -> String {
        ["log/slurmctld.log", "log/slurmd.log"]
            .iter()
            .map(|f| {
                let text = std::fs::read_to_string(self.path().join(f)).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(15).collect();
                format!(
                    "--- {f}\n{}",
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// `scontrol show job -o ID`: one line of `Key=Value` fields per (array) job.
    fn job(&self, id: &str) -> String {
        ok(
            self.cmd("scontrol")
                .args(["show", "job", "-o", id])
                .output()
                .unwrap(),
            "scontrol show job",
        )
    }

    /// Waits until no task of job `id` is pending or running.
    fn wait(&self, id: &str, timeout: Duration) {
        let until = Instant::now() + timeout;
        loop {
            let q = ok(
                self.cmd("squeue")
                    .args(["-h", "-j", id, "-o", "%i %T"])
                    .output()
                    .unwrap(),
                "squeue",
            );
            if q.trim().is_empty() {
                return;
            }
            assert!(
                Instant::now() < until,
                "job {id} still queued after {timeout:?}:\n{q}\n{}",
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let _ = self.cmd("scontrol").arg("shutdown").output();
        let pid_of = |f: &str| -> Option<i32> {
            std::fs::read_to_string(self.path().join(f))
                .ok()?
                .trim()
                .parse()
                .ok()
        };
        if let Some(munged) = pid_of("munged.pid") {
            // munged has no shutdown command: SIGTERM.
            // SAFETY: kill(2) on a pid this test started.
            unsafe { libc::kill(munged, libc::SIGTERM) };
        }
        let pids: Vec<i32> = ["slurmctld.pid", "slurmd.pid", "munged.pid"]
            .into_iter()
            .filter_map(pid_of)
            .collect();
        let until = Instant::now() + Duration::from_secs(15);
        for pid in pids {
            // SAFETY: kill(2) with signal 0 probes; SIGKILL ends what outlived shutdown.
            while unsafe { libc::kill(pid, 0) } == 0 && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(100));
            }
            unsafe { libc::kill(pid, libc::SIGKILL) };
        }
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The shard of `n` with the most runs, and its run count.
fn busiest_shard(file: &Path, n: usize) -> (usize, usize) {
    (0..n)
        .map(|i| {
            let d = common::run(&[
                "campaign",
                s(file),
                "--shard",
                &format!("{i}/{n}"),
                "--list",
            ]);
            d.assert_code(0);
            (i, d.stdout.lines().filter(|l| !l.trim().is_empty()).count())
        })
        .max_by_key(|&(i, runs)| (runs, std::cmp::Reverse(i)))
        .unwrap()
}

#[test]
fn slurm_array_of_three_merged_equals_one_machine_and_a_requeued_task_resumes() {
    if let Some(why) = slurm_missing() {
        assert!(
            std::env::var_os("HIL_REQUIRE_SLURM").is_none(),
            "HIL_REQUIRE_SLURM is set but {why}"
        );
        eprintln!("SKIPPED slurm test: {why}");
        return;
    }
    let t0 = Instant::now();
    let phase = |what: &str| {
        eprintln!(
            "slurm test: {what} after {:.1} s",
            t0.elapsed().as_secs_f64()
        )
    };
    let tmp = tempfile::tempdir().unwrap();
    // Runs of 60 s simulated: long enough that a task is caught in the middle of one.
    let file = small_campaign(tmp.path(), 60.0);
    let single = tmp.path().join("single");
    common::run_for(
        &["campaign", s(&file), "-j", "2", "--out", s(&single)],
        Duration::from_secs(600),
    )
    .assert_code(0);
    let (victim, victim_runs) = busiest_shard(&file, 3);
    assert!(victim_runs >= 2, "a shard of two runs or more to interrupt");

    phase("the single-machine run");
    let slurm = Slurm::start();
    phase("Slurm up");
    let out = tmp.path().join("cluster");
    let hil = common::hil_path();
    let hil = hil.to_str().expect("a UTF-8 path");
    let task_log = |i: usize| slurm.path().join(format!("task-{i}.out"));
    let sbatch = ok(
        slurm
            .cmd("sbatch")
            .env("HIL_BIN", hil)
            .args([
                "--parsable",
                "--array=0-2",
                "--cpus-per-task=1",
                "--mem=200M",
            ])
            .arg("--open-mode=append")
            .arg(format!("--output={}/task-%a.out", slurm.path().display()))
            .arg(format!("--chdir={}", workspace().display()))
            .arg("deploy/slurm/campaign.sbatch")
            .args([s(&file), s(&out)])
            .output()
            .unwrap(),
        "sbatch campaign.sbatch",
    );
    let job = sbatch.trim().split(';').next().unwrap().to_string();

    // Kill one task in the middle of its second run: requeue it, as a preempted or lost
    // node would be (Slurm sends SIGTERM, then SIGKILL after KillWait).
    let until = Instant::now() + Duration::from_secs(300);
    while !read_or_empty(&task_log(victim)).contains("hil: campaign: [1/") {
        assert!(
            Instant::now() < until,
            "task {victim} never finished a run:\n{}",
            slurm.logs()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    ok(
        slurm
            .cmd("scontrol")
            .args(["requeue", &format!("{job}_{victim}")])
            .output()
            .unwrap(),
        "scontrol requeue",
    );
    // A requeued job waits two minutes (its begin time) before it may start again: once
    // it is pending again, let it start now.
    let task = format!("{job}_{victim}");
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        let q = ok(
            slurm
                .cmd("squeue")
                .args(["-h", "-j", &task, "-o", "%T %r"])
                .output()
                .unwrap(),
            "squeue",
        );
        if q.trim() == "PENDING BeginTime" {
            ok(
                slurm
                    .cmd("scontrol")
                    .args(["update", &format!("JobId={task}"), "StartTime=now"])
                    .output()
                    .unwrap(),
                "scontrol update StartTime",
            );
        } else if q.starts_with("RUNNING") || q.trim().is_empty() {
            break;
        }
        assert!(
            Instant::now() < until,
            "task {task} did not start again: {q}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    phase("the requeued task started again");
    slurm.wait(&job, Duration::from_secs(600));
    phase("the array done");

    // Every task completed with exit 0; the victim ran twice.
    let jobs = slurm.job(&job);
    let tasks: Vec<&str> = jobs.lines().filter(|l| l.contains("JobState=")).collect();
    assert_eq!(tasks.len(), 3, "{jobs}");
    for t in &tasks {
        // On failure, the task's own log says why.
        let log = t
            .split_whitespace()
            .find_map(|f| f.strip_prefix("ArrayTaskId="))
            .and_then(|i| i.parse().ok())
            .map_or_else(String::new, |i: usize| read_or_empty(&task_log(i)));
        assert!(
            t.contains("JobState=COMPLETED") && t.contains("ExitCode=0:0"),
            "{t}\nits log:\n{log}"
        );
    }
    let victim_line = tasks
        .iter()
        .find(|t| t.contains(&format!("ArrayTaskId={victim} ")))
        .unwrap();
    assert!(victim_line.contains("Restarts=1"), "{victim_line}");
    let log = read(&task_log(victim));
    let (_, after) = log
        .split_once("DUE TO JOB REQUEUE")
        .unwrap_or_else(|| panic!("task {victim} was not requeued:\n{log}"));
    let resumed = after
        .lines()
        .find(|l| l.contains("already complete,"))
        .unwrap_or_else(|| panic!("the requeued task did not resume:\n{log}"));
    let done: usize = resumed
        .split_whitespace()
        .rev()
        .skip_while(|w| *w != "already")
        .nth(1)
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no count in {resumed:?}"));
    assert!(
        (1..victim_runs).contains(&done),
        "resumed after {done} of {victim_runs} runs: {resumed}"
    );

    // The merge, as the sbatch file's header says: a job depending on the array.
    let merge = ok(
        slurm
            .cmd("sbatch")
            .args([
                "--parsable",
                "--mem=200M",
                &format!("--dependency=afterany:{job}"),
            ])
            .arg(format!("--output={}/merge.out", slurm.path().display()))
            .arg(format!("--chdir={}", workspace().display()))
            .arg(format!(
                "--wrap={hil} campaign merge {} --out {}",
                s(&out),
                s(&out)
            ))
            .output()
            .unwrap(),
        "sbatch merge",
    );
    let merge = merge.trim().to_string();
    slurm.wait(&merge, Duration::from_secs(300));
    phase("the merge done");
    let merged = slurm.job(&merge);
    assert!(
        merged.contains("ExitCode=0:0"),
        "{merged}\n{}",
        read_or_empty(&slurm.path().join("merge.out"))
    );
    for f in ["campaign.csv", "campaign.json", "summary.md"] {
        assert_eq!(
            read(&out.join(f)),
            read(&single.join(f)),
            "{f}: cluster and single machine differ"
        );
    }
    assert_eq!(
        std::fs::read_dir(out.join("runs")).unwrap().count(),
        small_campaign_runs(),
        "every run once"
    );
}

fn read_or_empty(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// Validates a manifest with kubernetes-validate (strict: no unknown fields).
fn kubernetes_validate(file: &Path) -> Output {
    let venv_bin = Path::new(
        &std::env::var("HIL_PYTHON")
            .unwrap_or_else(|_| workspace().join(".venv/bin/python").display().to_string()),
    )
    .with_file_name("kubernetes-validate");
    assert!(
        venv_bin.is_file(),
        "{} is missing: scripts/test installs it into .venv (scripts/requirements-test.txt)",
        venv_bin.display()
    );
    Command::new(venv_bin)
        .arg("--strict")
        .arg(file)
        .output()
        .unwrap()
}

#[test]
fn kubernetes_manifest_validates_against_the_job_api_and_its_commands_parse() {
    let manifest = workspace().join("deploy/kubernetes/campaign-job.yaml");
    let out = kubernetes_validate(&manifest);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    for kind in [
        "persistentvolumeclaim/hil-campaign-results",
        "job/hil-campaign ",
        "serviceaccount/hil-campaign-watcher",
        "role/hil-campaign-watcher",
        "rolebinding/hil-campaign-watcher",
        "job/hil-campaign-merge",
    ] {
        assert!(
            text.contains(&format!("passed for resource {kind}")),
            "{kind}: {text}"
        );
    }
    // The check can fail: a misspelt field and a wrong type are refused.
    let tmp = tempfile::tempdir().unwrap();
    let yaml = read(&manifest);
    for (from, to, want) in [
        (
            "completionMode:",
            "completionMod:",
            "'completionMod' was unexpected",
        ),
        (
            "parallelism: 4",
            "parallelism: four",
            "is not of type 'integer'",
        ),
    ] {
        let bad = tmp.path().join("bad.yaml");
        std::fs::write(&bad, yaml.replacen(from, to, 1)).unwrap();
        let out = kubernetes_validate(&bad);
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && text.contains(want),
            "{from} -> {to}: {text}"
        );
    }

    // The shards' command, run as each pod would (its index from JOB_COMPLETION_INDEX,
    // the count from HIL_SHARD_COUNT), parses and partitions the campaign.
    let field = |key: &str| -> String {
        yaml.lines()
            .find_map(|l| l.trim().strip_prefix(key).map(|v| v.trim().to_string()))
            .unwrap_or_else(|| panic!("no `{key}` in the manifest"))
    };
    let completions: usize = field("completions:").parse().unwrap();
    let count = field("value:")
        .split_whitespace()
        .next()
        .unwrap()
        .trim_matches('"')
        .to_string();
    assert_eq!(
        count,
        completions.to_string(),
        "HIL_SHARD_COUNT = completions"
    );
    let campaign = workspace().join(
        yaml.split("\"campaign\", \"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .expect("the shards' campaign file"),
    );
    let mut listed = Vec::new();
    for i in 0..completions {
        let mut cmd = common::hil();
        cmd.current_dir(workspace())
            .args(["campaign", s(&campaign), "--shard", "env", "--list"])
            .env("JOB_COMPLETION_INDEX", i.to_string())
            .env("HIL_SHARD_COUNT", &count);
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        listed.extend(
            String::from_utf8_lossy(&out.stdout)
                .lines()
                .map(str::to_string),
        );
    }
    let all = common::run(&["campaign", s(&campaign), "--list"]);
    all.assert_code(0);
    let mut whole: Vec<String> = all.stdout.lines().map(str::to_string).collect();
    whole.sort();
    listed.sort();
    assert_eq!(listed, whole, "the shards list every run once");
}
