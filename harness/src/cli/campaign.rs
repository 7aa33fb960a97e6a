//! `hil campaign FILE` and `hil campaign merge DIR...`: plan, run in parallel, resume,
//! shard, merge, and exit by the campaign criteria.
//!
//! Exit codes: 0 the campaign criteria hold (with `--shard`: the shard's runs were all
//! carried out — the verdict is the merge's, so a batch engine does not retry a shard for
//! a failed criterion); 1 a campaign criterion failed, or a merge is missing runs; 2
//! invalid input (campaign or scenario, with file:line:field; `--shard`; an output
//! directory of another campaign; shards of different campaigns); 4 a run could not be
//! carried out (see its `error.txt`) or a bug; 130 interrupted (results written, marked
//! incomplete; start the same command again to resume).

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use harness::campaign::exec::{self, ExecOptions, Status};
use harness::campaign::results::{self, CampaignVerdict, RUNS_DIR, RunResult, Summary};
use harness::campaign::{Campaign, CampaignError, Plan, PlannedRun, Shard};

use super::signals::Stop;
use super::{CliResult, Exit, Failure};

/// `hil campaign` arguments.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Sub>,
    /// The campaign file (TOML; see docs/campaign.md).
    #[arg(required = true)]
    file: Option<PathBuf>,
    /// Runs in parallel (default: the number of CPU cores).
    #[arg(short = 'j', long, value_name = "N")]
    jobs: Option<usize>,
    /// Output directory (default campaigns/<name>); starting again with the same one
    /// resumes: complete runs are skipped.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run only shard I of N (0-based, by a stable hash of the run id). `env` takes I from
    /// HIL_SHARD_INDEX, JOB_COMPLETION_INDEX or SLURM_ARRAY_TASK_ID and N from
    /// HIL_SHARD_COUNT or SLURM_ARRAY_TASK_COUNT; `env/N` takes only I from them.
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// Check the campaign and list its runs (with their shard under --shard); run nothing.
    #[arg(long)]
    list: bool,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// Join the output directories of shards into one campaign's results.
    Merge(MergeArgs),
}

#[derive(Debug, clap::Args)]
struct MergeArgs {
    /// Output directories of `hil campaign` (shards of one campaign).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Where the merged results (and copies of the run directories) go; may be one of DIRS.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

fn classify(e: CampaignError) -> Failure {
    Failure {
        exit: if e.is_input() {
            Exit::Input
        } else {
            Exit::Internal
        },
        error: e.into(),
    }
}

/// Runs `hil campaign`.
pub fn run(a: Args) -> CliResult {
    if let Some(Sub::Merge(m)) = a.command {
        return merge(m);
    }
    let file = a
        .file
        .clone()
        .ok_or_else(|| Failure::input("a campaign file is required"))?;
    let shard = a
        .shard
        .as_deref()
        .map(|s| Shard::parse(s, |v| std::env::var(v).ok()))
        .transpose()
        .map_err(|e| Failure::input(format!("--shard {e}")))?;
    let jobs = match a.jobs {
        Some(0) => return Err(Failure::input("-j 0: at least one run at a time")),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let stop = Stop::install().map_err(|e| Failure {
        exit: Exit::Internal,
        error: e.into(),
    })?;
    let campaign = Campaign::load(&file).map_err(classify)?;
    let plan = Plan::expand(&campaign).map_err(classify)?;
    let mine = plan.runs_of(shard);
    if a.list {
        for r in &mine {
            println!("{}", r.id);
        }
        eprintln!(
            "hil: campaign {}: {} runs{}, fingerprint {}",
            plan.campaign,
            mine.len(),
            shard.map_or(String::new(), |s| format!(
                " in shard {}/{} of {}",
                s.index,
                s.count,
                plan.runs.len()
            )),
            plan.fingerprint
        );
        return Ok(());
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("campaigns").join(&plan.campaign));
    plan.write(&out).map_err(classify)?;

    // Resume: complete runs are kept, the rest is (re)done.
    let mut done = std::collections::BTreeMap::new();
    let mut todo: Vec<&PlannedRun> = Vec::new();
    for r in &mine {
        match exec::status(&out.join(RUNS_DIR).join(&r.id), r) {
            Status::Complete(res) => {
                done.insert(r.id.clone(), res);
            }
            _ => todo.push(r),
        }
    }
    eprintln!(
        "hil: campaign {}: {} runs{}; {} already complete, {} to run on {} threads into {}",
        plan.campaign,
        mine.len(),
        shard.map_or(String::new(), |s| format!(
            " (shard {}/{})",
            s.index, s.count
        )),
        done.len(),
        todo.len(),
        jobs.min(todo.len().max(1)),
        out.display()
    );

    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} runs, ETA {eta} {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let counts = Mutex::new((0usize, 0usize));
    let total = todo.len();
    let on_start = |_: &PlannedRun| {};
    let on_done = |r: &RunResult| {
        let (n, failed) = {
            let mut c = counts.lock().unwrap_or_else(|e| e.into_inner());
            c.0 += 1;
            c.1 += usize::from(!r.passed());
            *c
        };
        bar.suspend(|| {
            eprintln!("hil: campaign: [{n}/{total}] {} {}", r.id, r.verdict);
        });
        bar.set_message(format!("{failed} not passed"));
        bar.inc(1);
    };
    let started = Instant::now();
    let new = exec::run_all(
        &plan,
        &todo,
        &out,
        &ExecOptions {
            jobs,
            stop: Some(stop.flag()),
            on_start: &on_start,
            on_done: &on_done,
        },
    );
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let errors: Vec<RunResult> = new
        .iter()
        .filter(|r| r.verdict == "error")
        .cloned()
        .collect();
    if !new.is_empty() {
        let sim: f64 = new.iter().map(|r| r.loop_time_s).sum();
        let runs: f64 = new.iter().map(|r| r.wall_time_s).sum();
        eprintln!(
            "hil: campaign: {} runs in {wall:.1} s wall = {:.1} runs/min at -j {jobs}; per run: \
             tick loop {:.3} s, rest of the run (controller start and stop, recording, reports) {:.3} s, \
             campaign overhead {:.3} s",
            new.len(),
            new.len() as f64 * 60.0 / wall.max(1e-9),
            sim / new.len() as f64,
            (runs - sim) / new.len() as f64,
            (wall * jobs.min(new.len()) as f64 - runs).max(0.0) / new.len() as f64,
        );
    }
    for r in new {
        if r.verdict != "aborted" {
            done.insert(r.id.clone(), r);
        }
    }
    let (results_dir, prefix) = match shard {
        None => (out.clone(), RUNS_DIR.to_string()),
        Some(s) => (
            out.join("shards")
                .join(format!("{}-of-{}", s.index, s.count)),
            format!("../../{RUNS_DIR}"),
        ),
    };
    let summary = results::write(&results_dir, &prefix, &plan, shard, &done).map_err(classify)?;
    report_summary(&plan, &summary, &results_dir);
    if stop.requested() {
        return Err(Failure {
            exit: Exit::Verdict(130),
            error: anyhow::anyhow!(
                "interrupted: {} of {} runs complete; the same command resumes",
                summary.runs_done,
                summary.runs_planned
            ),
        });
    }
    if !errors.is_empty() {
        return Err(Failure {
            exit: Exit::Internal,
            error: anyhow::anyhow!(
                "{} runs could not be carried out (see error.txt in their directories), e.g. {}: {}",
                errors.len(),
                errors[0].id,
                errors[0].reason
            ),
        });
    }
    if shard.is_some() {
        return Ok(());
    }
    verdict_exit(&summary)
}

fn report_summary(plan: &Plan, s: &Summary, dir: &std::path::Path) {
    println!(
        "campaign {}  verdict {}  {}",
        plan.campaign,
        s.verdict,
        s.counts()
    );
    for c in &s.criteria {
        println!(
            "  {:<22} value {:>8.4}  limit {:>8.4}  {}",
            c.name,
            c.value,
            c.limit,
            if c.passed { "pass" } else { "FAIL" }
        );
    }
    println!("  results: {}", dir.join("summary.md").display());
}

fn verdict_exit(s: &Summary) -> CliResult {
    match s.verdict {
        CampaignVerdict::Pass => Ok(()),
        CampaignVerdict::Fail => Err(Failure {
            exit: Exit::Runtime,
            error: anyhow::anyhow!(
                "campaign criteria failed: {}",
                s.criteria
                    .iter()
                    .filter(|c| !c.passed)
                    .map(|c| format!("{} (value {:.4}, limit {})", c.name, c.value, c.limit))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }),
        CampaignVerdict::Incomplete => Err(Failure {
            exit: Exit::Runtime,
            error: anyhow::anyhow!(
                "incomplete: {} of {} runs have results",
                s.runs_done,
                s.runs_planned
            ),
        }),
    }
}

fn merge(m: MergeArgs) -> CliResult {
    let (plan, summary, missing) = results::merge(&m.dirs, &m.out).map_err(classify)?;
    report_summary(&plan, &summary, &m.out);
    if !missing.is_empty() {
        eprintln!(
            "hil: campaign merge: {} runs missing (not complete in any directory), e.g. {}",
            missing.len(),
            missing[0]
        );
    }
    verdict_exit(&summary)
}
