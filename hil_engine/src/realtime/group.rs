//! The controller's real-time grants, given to every thread of every process of its
//! group, and what each process really has.
//!
//! Why not just the process `hil` spawned: a controller is often a launcher — a shell
//! script, `hil bus socketcand --exec`, a Python entry point — and the process that
//! controls is its child. A priority set on the launcher's main thread (with
//! `SCHED_RESET_ON_FORK`, as the harness sets its own) never reaches that child, and a
//! report that says "granted" would be wrong. So once the controller has answered (its
//! first heartbeat: its processes exist), the CPU and `SCHED_FIFO` priority go to every
//! thread of every process in its process group, inheritable by what they start later,
//! and the report lists, per process, the policy, priority and CPUs it has then, read
//! back from the kernel.

use serde::{Deserialize, Serialize};

use super::sched::Refusal;

/// The name the controller's death watch gives itself (`supervise`): not a controller
/// process, left out of the grants and the report.
pub const DEATH_WATCH_NAME: &str = "hil-deathwatch";

/// What one process of the controller's group has.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProcessGrant {
    /// Its pid.
    pub pid: i32,
    /// Its command name (`/proc/PID/comm`).
    pub command: String,
    /// Its threads.
    pub threads: usize,
    /// Of them, those under `SCHED_FIFO`.
    pub fifo_threads: usize,
    /// The main thread's `SCHED_FIFO` priority (`null`: not under `SCHED_FIFO`).
    pub priority: Option<i32>,
    /// The CPUs the main thread may run on.
    pub cpus: Vec<usize>,
}

/// The processes of process group `pgid`, by pid (from `/proc`).
pub fn members(pgid: i32) -> Vec<i32> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        if stat_pgrp(pid) == Some(pgid) && command(pid).as_deref() != Some(DEATH_WATCH_NAME) {
            out.push(pid);
        }
    }
    out.sort_unstable();
    out
}

/// The process group of `pid`: field 5 of `/proc/PID/stat`, after the `(comm)` that may
/// hold spaces and parentheses.
fn stat_pgrp(pid: i32) -> Option<i32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 1..];
    // state ppid pgrp ...
    rest.split_whitespace().nth(2)?.parse().ok()
}

fn command(pid: i32) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .ok()
        .map(|s| s.trim_end().to_string())
}

/// The threads of `pid`.
fn threads(pid: i32) -> Vec<i32> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|d| {
            d.flatten()
                .filter_map(|e| e.file_name().to_str().and_then(|s| s.parse().ok()))
                .collect()
        })
        .unwrap_or_default()
}

/// Gives every thread of every process of group `pgid` the CPU `cpu` and the
/// `SCHED_FIFO` priority `priority` (each if asked for), inheritable; returns what each
/// process has afterwards, and each kind of request the kernel refused (once).
pub fn apply(
    pgid: i32,
    cpu: Option<usize>,
    priority: Option<i32>,
) -> (Vec<ProcessGrant>, Vec<Refusal>) {
    let mut refused: Vec<Refusal> = Vec::new();
    let mut refuse = |what: &'static str, e: std::io::Error| {
        if !refused.iter().any(|r| r.what == what) {
            refused.push(Refusal::from_io(what, e));
        }
    };
    let mut out = Vec::new();
    for pid in members(pgid) {
        let tids = threads(pid);
        for &tid in &tids {
            if let Some(c) = cpu
                && let Err(e) = super::sched::pin(tid, c)
            {
                refuse("controller_cpu", e);
            }
            if let Some(p) = priority
                && let Err(e) = set_fifo_inherited(tid, p)
            {
                refuse("controller_sched_fifo", e);
            }
        }
        let fifo_threads = tids.iter().filter(|t| fifo_priority(**t).is_some()).count();
        out.push(ProcessGrant {
            pid,
            command: command(pid).unwrap_or_default(),
            threads: tids.len(),
            fifo_threads,
            priority: fifo_priority(pid),
            cpus: super::sched::cpus_of(pid).unwrap_or_default(),
        });
    }
    (out, refused)
}

/// `SCHED_FIFO` at `priority` for thread `tid`, without `SCHED_RESET_ON_FORK`: what the
/// controller starts later inherits it.
fn set_fifo_inherited(tid: i32, priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads a param we own (nix has no wrapper for it).
    if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The `SCHED_FIFO` priority of thread `tid`, if it is under `SCHED_FIFO`.
fn fifo_priority(tid: i32) -> Option<i32> {
    // SAFETY: plain queries of a thread's scheduling; the param is ours.
    unsafe {
        let policy = libc::sched_getscheduler(tid);
        if policy < 0 || policy & !libc::SCHED_RESET_ON_FORK != libc::SCHED_FIFO {
            return None;
        }
        let mut param = libc::sched_param { sched_priority: 0 };
        (libc::sched_getparam(tid, &mut param) == 0).then_some(param.sched_priority)
    }
}
