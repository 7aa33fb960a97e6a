//! What the operating system is asked for in real-time mode, and what it granted.
//!
//! Each request is attempted on its own and its outcome recorded, because a HIL result
//! is only as good as the timing it ran with and because the answer depends on the
//! machine: root or `CAP_SYS_NICE` for `SCHED_FIFO`, `RLIMIT_RTPRIO` for a user,
//! `CAP_IPC_LOCK` or `RLIMIT_MEMLOCK` for locked memory, a cgroup or container that
//! forbids some CPUs. A refusal is not an error — the run goes on, slower to trust — but
//! it is reported with its errno in `report.json` (`realtime.granted`,
//! `realtime.refused[]`) and on the terminal.
//!
//! * `SCHED_FIFO` at a priority (`sched_setscheduler` on the calling thread, with
//!   `SCHED_RESET_ON_FORK` so that nothing the harness starts later inherits it);
//! * CPU pinning of the harness thread (`sched_setaffinity`), and of the controller
//!   process to another CPU, so that the two do not compete for one core;
//! * `mlockall`: every page resident, no page fault inside a tick. `MCL_FUTURE` is only
//!   asked for when nothing limits locked memory (root, or an unlimited
//!   `RLIMIT_MEMLOCK`): under a limit, a later allocation could fail instead of page
//!   faulting.
//!
//! [`Applied`] undoes all of it when dropped (the library may be used by a longer-lived
//! program than `hil`).
//!
//! The calls go through `nix`'s safe wrappers (affinity, `mlockall`, `getrlimit`,
//! `geteuid`), whose `Errno` is the same errno as a `std::io::Error`'s; `nix` has no
//! wrapper for `sched_setscheduler`, so that one stays a `libc` call.

use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::sys::mman::{MlockAllFlags, mlockall, munlockall};
use nix::sys::resource::{RLIM_INFINITY, Resource, getrlimit};
use nix::unistd::{Pid, geteuid};
use serde::{Deserialize, Serialize};

/// What to ask for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// `SCHED_FIFO` priority (1..=99); `None`: stay on the normal scheduler.
    pub priority: Option<i32>,
    /// CPU for the harness thread; `None`: not pinned.
    pub cpu: Option<usize>,
    /// CPU for the controller process; `None`: not pinned.
    pub controller_cpu: Option<usize>,
    /// `SCHED_FIFO` priority for the controller process, below the harness's so that the
    /// bench's clock always wins (as a controller manager runs under ros2_control);
    /// `None`: the controller keeps the scheduler it was started with.
    pub controller_priority: Option<i32>,
    /// Lock memory (`mlockall`).
    pub mlock: bool,
}

impl Default for Request {
    /// Priority 80, the harness on the last CPU it may use, the controller on the one
    /// before (none on a one-CPU machine), memory locked.
    fn default() -> Self {
        let cpus = allowed_cpus();
        let last = cpus.last().copied();
        let before = (cpus.len() >= 2).then(|| cpus[cpus.len() - 2]);
        Request {
            priority: Some(80),
            cpu: last,
            controller_cpu: before,
            controller_priority: Some(70),
            mlock: true,
        }
    }
}

/// What was granted, as `report.json` says it (`realtime.granted`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Granted {
    /// The harness thread runs under `SCHED_FIFO`.
    pub sched_fifo: bool,
    /// Its priority (`null` when not `SCHED_FIFO`).
    pub priority: Option<i32>,
    /// The CPU the harness thread is pinned to (`null`: not pinned).
    pub cpu: Option<usize>,
    /// The CPU the controller process is pinned to (`null`: not pinned).
    pub controller_cpu: Option<usize>,
    /// The controller's `SCHED_FIFO` priority (`null`: its own scheduler).
    pub controller_priority: Option<i32>,
    /// Memory is locked (`mlockall`).
    pub mlock: bool,
    /// Future mappings are locked too (`MCL_FUTURE`).
    pub mlock_future: bool,
}

/// One request the system refused (`realtime.refused[]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Refusal {
    /// `sched_fifo`, `cpu`, `controller_cpu` or `mlock`.
    pub what: std::borrow::Cow<'static, str>,
    /// The errno (0 when refused before asking, e.g. a CPU that does not exist).
    pub errno: i32,
    /// In words: `EPERM: Operation not permitted`.
    pub error: String,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} refused: {}", self.what, self.error)
    }
}

fn errno_name(e: i32) -> &'static str {
    match e {
        libc::EPERM => "EPERM",
        libc::EINVAL => "EINVAL",
        libc::ENOMEM => "ENOMEM",
        libc::EAGAIN => "EAGAIN",
        libc::ESRCH => "ESRCH",
        _ => "errno",
    }
}

impl Refusal {
    /// A refusal from the error of the call that asked.
    pub fn from_io(what: &'static str, err: std::io::Error) -> Refusal {
        refusal(what, err)
    }
}

fn refusal(what: &'static str, err: std::io::Error) -> Refusal {
    let errno = err.raw_os_error().unwrap_or(0);
    let mut text = err.to_string();
    if let Some(i) = text.find(" (os error") {
        text.truncate(i);
    }
    Refusal {
        what: what.into(),
        errno,
        error: format!("{}: {text}", errno_name(errno)),
    }
}

/// The CPUs this process may run on (`sched_getaffinity`), ascending.
pub fn allowed_cpus() -> Vec<usize> {
    cpus_of(0).unwrap_or_else(|_| vec![0])
}

/// The CPUs process or thread `pid` (0: the calling thread) may run on, ascending.
pub fn cpus_of(pid: libc::pid_t) -> std::io::Result<Vec<usize>> {
    let set = sched_getaffinity(Pid::from_raw(pid))?;
    Ok((0..CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect())
}

/// The set of `cpus`; `EINVAL` for one beyond the set's size.
fn affinity_set(cpus: &[usize]) -> nix::Result<CpuSet> {
    let mut set = CpuSet::new();
    for &c in cpus {
        set.set(c)?;
    }
    Ok(set)
}

/// Pins process or thread `pid` (0: the calling thread) to `cpu`.
pub fn pin(pid: libc::pid_t, cpu: usize) -> std::io::Result<()> {
    let set = affinity_set(&[cpu])?;
    Ok(sched_setaffinity(Pid::from_raw(pid), &set)?)
}

/// Puts process `pid` (its main thread; 0: the calling thread) under `SCHED_FIFO` at
/// `priority`, with `SCHED_RESET_ON_FORK` so that its children do not inherit it.
pub fn set_fifo(pid: libc::pid_t, priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads a param we own.
    let rc = unsafe {
        libc::sched_setscheduler(pid, libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK, &param)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Real-time settings in force on the calling thread; dropping restores the normal
/// scheduler, the previous affinity and unlocks memory.
#[derive(Debug)]
pub struct Applied {
    /// What was granted.
    pub granted: Granted,
    /// What was refused.
    pub refused: Vec<Refusal>,
    previous_cpus: Option<Vec<usize>>,
}

/// Asks for the harness thread's part of `req` (the controller's CPU is the
/// supervisor's: see [`pin`]): CPU, then memory, then the scheduler last, so that the
/// thread is never `SCHED_FIFO` on a CPU it shares with whatever it displaced.
pub fn apply(req: &Request) -> Applied {
    let mut a = Applied {
        granted: Granted::default(),
        refused: Vec::new(),
        previous_cpus: None,
    };
    if let Some(cpu) = req.cpu {
        let before = allowed_cpus();
        if !before.contains(&cpu) {
            a.refused.push(Refusal {
                what: "cpu".into(),
                errno: libc::EINVAL,
                error: format!("EINVAL: CPU {cpu} is not one this process may use ({before:?})"),
            });
        } else {
            match pin(0, cpu) {
                Ok(()) => {
                    a.granted.cpu = Some(cpu);
                    a.previous_cpus = Some(before);
                }
                Err(e) => a.refused.push(refusal("cpu", e)),
            }
        }
    }
    if req.mlock {
        let unlimited = geteuid().is_root()
            || getrlimit(Resource::RLIMIT_MEMLOCK).is_ok_and(|(soft, _)| soft == RLIM_INFINITY);
        let flags = if unlimited {
            MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE
        } else {
            MlockAllFlags::MCL_CURRENT
        };
        match mlockall(flags) {
            Ok(()) => {
                a.granted.mlock = true;
                a.granted.mlock_future = unlimited;
            }
            Err(e) => a.refused.push(refusal("mlock", e.into())),
        }
    }
    if let Some(prio) = req.priority {
        match set_fifo(0, prio) {
            Ok(()) => {
                a.granted.sched_fifo = true;
                a.granted.priority = Some(prio);
            }
            Err(e) => a.refused.push(refusal("sched_fifo", e)),
        }
    }
    a
}

impl Drop for Applied {
    fn drop(&mut self) {
        // Restoring the normal scheduler, our previous affinity, unlocking memory; failures
        // leave things as they are, which is harmless at the end of a run.
        if self.granted.sched_fifo {
            let param = libc::sched_param { sched_priority: 0 };
            // SAFETY: sched_setscheduler reads a param we own.
            unsafe {
                libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
            }
        }
        if let Some(Ok(set)) = self.previous_cpus.as_deref().map(affinity_set) {
            let _ = sched_setaffinity(Pid::from_raw(0), &set);
        }
        if self.granted.mlock {
            let _ = munlockall();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cpu_that_does_not_exist_is_refused_by_name() {
        let a = apply(&Request {
            priority: None,
            cpu: Some(100_000),
            controller_cpu: None,
            controller_priority: None,
            mlock: false,
        });
        assert_eq!(a.granted, Granted::default());
        assert_eq!(a.refused.len(), 1);
        assert_eq!(a.refused[0].what, "cpu");
        assert!(a.refused[0].error.contains("CPU 100000"), "{:?}", a.refused);
    }

    #[test]
    fn an_invalid_priority_is_refused_with_its_errno() {
        // Priority 0 is invalid for SCHED_FIFO whoever asks: EINVAL.
        let a = apply(&Request {
            priority: Some(0),
            cpu: None,
            controller_cpu: None,
            controller_priority: None,
            mlock: false,
        });
        assert!(!a.granted.sched_fifo);
        assert_eq!(a.refused[0].what, "sched_fifo");
        assert_eq!(a.refused[0].errno, libc::EINVAL);
        assert!(
            a.refused[0].error.starts_with("EINVAL: "),
            "{:?}",
            a.refused
        );
    }

    /// The errno of a refusal survives the wrapper: a CPU beyond the kernel's set size is
    /// `EINVAL` from `nix`'s `CpuSet`, as it was from the `libc` call.
    #[test]
    fn pinning_beyond_the_cpu_set_is_einval() {
        let e = pin(0, 1 << 20).unwrap_err();
        assert_eq!(e.raw_os_error(), Some(libc::EINVAL), "{e}");
        let r = Refusal::from_io("cpu", e);
        assert!(r.error.starts_with("EINVAL: Invalid argument"), "{r:?}");
        assert_eq!(r.to_string(), format!("cpu refused: {}", r.error));
    }

    #[test]
    fn pinning_is_undone_on_drop() {
        let before = std::thread::spawn(|| {
            let before = allowed_cpus();
            let cpu = before[0];
            {
                let a = apply(&Request {
                    priority: None,
                    cpu: Some(cpu),
                    controller_cpu: None,
                    controller_priority: None,
                    mlock: false,
                });
                assert_eq!(a.granted.cpu, Some(cpu), "{:?}", a.refused);
                assert_eq!(allowed_cpus(), vec![cpu]);
            }
            (before, allowed_cpus())
        })
        .join()
        .unwrap();
        assert_eq!(before.0, before.1);
    }

    #[test]
    fn default_request_uses_cpus_this_process_may_use() {
        let r = Request::default();
        let cpus = allowed_cpus();
        assert_eq!(r.cpu, cpus.last().copied());
        assert!(
            r.controller_cpu
                .is_none_or(|c| cpus.contains(&c) && Some(c) != r.cpu)
        );
    }
}
