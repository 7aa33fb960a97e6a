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
    // SAFETY: a zeroed cpu_set_t is an empty set; sched_getaffinity fills ours.
    let set = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return vec![0];
        }
        set
    };
    (0..libc::CPU_SETSIZE as usize)
        // SAFETY: CPU_ISSET reads the set we own, index below CPU_SETSIZE.
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

fn affinity_set(cpus: &[usize]) -> libc::cpu_set_t {
    // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET writes into it in range.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        set
    }
}

/// Pins process or thread `pid` (0: the calling thread) to `cpu`.
pub fn pin(pid: libc::pid_t, cpu: usize) -> std::io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(std::io::Error::from_raw_os_error(libc::EINVAL));
    }
    let set = affinity_set(&[cpu]);
    // SAFETY: sched_setaffinity reads the set we own.
    let rc = unsafe { libc::sched_setaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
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
        // SAFETY: geteuid and getrlimit have no failure modes that matter here.
        let unlimited = unsafe {
            let mut r = libc::rlimit {
                rlim_cur: 0,
                rlim_max: 0,
            };
            libc::geteuid() == 0
                || (libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut r) == 0
                    && r.rlim_cur == libc::RLIM_INFINITY)
        };
        let flags = if unlimited {
            libc::MCL_CURRENT | libc::MCL_FUTURE
        } else {
            libc::MCL_CURRENT
        };
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(flags) } == 0 {
            a.granted.mlock = true;
            a.granted.mlock_future = unlimited;
        } else {
            a.refused
                .push(refusal("mlock", std::io::Error::last_os_error()));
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
        // SAFETY: restoring the normal scheduler, our previous affinity, unlocking memory;
        // failures leave things as they are, which is harmless at the end of a run.
        unsafe {
            if self.granted.sched_fifo {
                let param = libc::sched_param { sched_priority: 0 };
                libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
            }
            if let Some(cpus) = &self.previous_cpus {
                let set = affinity_set(cpus);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
            }
            if self.granted.mlock {
                libc::munlockall();
            }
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
