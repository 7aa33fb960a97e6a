//! The work pool that `tune`, `paper` and `campaign` share: a list of jobs (mostly
//! lockstep runs, each with its own private virtual bus and controller process) done on
//! a bounded number of threads.
//!
//! Why one pool, and why this shape:
//!
//! * **Bounded threads.** `-j N` means N runs at once, whatever the number of jobs: each
//!   run is a controller process plus a tick loop, and the machine has few cores. At most
//!   `min(threads, jobs)` threads are started; idle ones are not.
//! * **Results in job order, whatever the scheduling.** Result `i` is job `i`'s, however
//!   the threads interleave, so what the callers write from them (`evaluations.csv`,
//!   `comparison.json`, the first error reported) does not depend on which run happened
//!   to end first. Jobs are also *started* in order.
//! * **A stop flag checked before each job.** Once it is set (SIGINT/SIGTERM, or a job
//!   that decides the rest is pointless) no further job starts; those slots come back
//!   `None`, so the caller can tell "not started" from any result. Jobs already running
//!   are not interrupted here: the runs watch the same flag through
//!   [`hil_engine::runner::RunOptions::stop`] and end `aborted`.
//! * **Each job is moved into exactly one call**, so a job may own what cannot be
//!   shared or cloned (a prepared run owns its plant).
//!
//! Threads, not processes: a run mostly waits on its controller; in-process runs cost no
//! process start-up and share the stop flag directly (see [`crate::campaign`]).

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// Runs `f(i, job_i)` for every job on up to `threads` threads (at least one), jobs
/// started in order; returns the results in job order. A slot is `None` when the job was
/// not started because `stop` was set before it was due.
///
/// A panic in `f` is raised again here once every thread has ended.
pub(crate) fn in_parallel<J: Send, T: Send>(
    threads: usize,
    jobs: Vec<J>,
    stop: Option<&AtomicBool>,
    f: impl Fn(usize, J) -> T + Sync,
) -> Vec<Option<T>> {
    let count = jobs.len();
    let queue = Mutex::new(jobs.into_iter().enumerate());
    let stopped = || stop.is_some_and(|s| s.load(Ordering::Relaxed));
    let mut slots: Vec<Option<T>> = (0..count).map(|_| None).collect();
    let panic = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads.max(1).min(count))
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        if stopped() {
                            break;
                        }
                        // The lock is held only to take the next job, never while it runs.
                        let next = queue.lock().unwrap_or_else(|e| e.into_inner()).next();
                        let Some((i, job)) = next else { break };
                        done.push((i, f(i, job)));
                    }
                    done
                })
            })
            .collect();
        let mut panic = None;
        for w in workers {
            match w.join() {
                Ok(done) => {
                    for (i, r) in done {
                        slots[i] = Some(r);
                    }
                }
                Err(p) => panic = panic.or(Some(p)),
            }
        }
        panic
    });
    if let Some(p) = panic {
        std::panic::resume_unwind(p);
    }
    slots
}

/// [`in_parallel`] without a stop flag: every job runs, so every result is there.
pub(crate) fn in_parallel_all<J: Send, T: Send>(
    threads: usize,
    jobs: Vec<J>,
    f: impl Fn(usize, J) -> T + Sync,
) -> Vec<T> {
    in_parallel(threads, jobs, None, f)
        .into_iter()
        .map(|r| r.expect("without a stop flag every job runs"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;
    use std::time::Duration;

    /// Work that ends out of order: job `i` of `n` sleeps `(n - i)` ms, so with several
    /// threads the later jobs finish first.
    fn inverted(n: usize) -> impl Fn(usize, usize) -> (usize, usize) + Sync {
        move |i, job| {
            std::thread::sleep(Duration::from_millis((n - i) as u64));
            (i, job * 10)
        }
    }

    #[test]
    fn results_in_job_order_for_any_thread_and_job_count() {
        for threads in [1, 2, 8] {
            for n in [0, 1, 5] {
                let jobs: Vec<usize> = (100..100 + n).collect();
                let out = in_parallel_all(threads, jobs.clone(), inverted(n));
                let want: Vec<(usize, usize)> =
                    jobs.iter().enumerate().map(|(i, j)| (i, j * 10)).collect();
                assert_eq!(out, want, "threads {threads}, jobs {n}");
            }
        }
    }

    #[test]
    fn more_threads_than_jobs_and_more_jobs_than_threads() {
        let running = AtomicUsize::new(0);
        let peak = AtomicUsize::new(0);
        let out = in_parallel_all(3, (0..20).collect(), |_, j: usize| {
            let now = running.fetch_add(1, Ordering::SeqCst) + 1;
            peak.fetch_max(now, Ordering::SeqCst);
            std::thread::sleep(Duration::from_millis(2));
            running.fetch_sub(1, Ordering::SeqCst);
            j
        });
        assert_eq!(out, (0..20).collect::<Vec<_>>());
        // Never more at once than the threads asked for.
        assert!(peak.load(Ordering::SeqCst) <= 3, "{peak:?}");
        // 0 threads means 1.
        assert_eq!(in_parallel_all(0, vec![1, 2, 3], |_, j| j), vec![1, 2, 3]);
        let out = in_parallel_all(8, vec!["a", "b"], |i, j| format!("{i}{j}"));
        assert_eq!(out, vec!["0a", "1b"]);
    }

    #[test]
    fn a_stop_set_by_a_job_starts_no_later_job() {
        for threads in [1, 2, 4] {
            // Jobs 0..k wait for the stop, so each of the `threads` threads holds one of
            // jobs 0..=k when job k (the last of them) sets it: no thread is free to take
            // a later job before the flag is set, whatever the scheduling.
            let k = threads - 1;
            let stop = AtomicBool::new(false);
            let started = Mutex::new(Vec::new());
            let out = in_parallel(threads, (0..20).collect(), Some(&stop), |i, j: usize| {
                started.lock().unwrap().push(i);
                if i == k {
                    stop.store(true, Ordering::SeqCst);
                }
                let waiting = std::time::Instant::now();
                while !stop.load(Ordering::SeqCst) {
                    assert!(
                        waiting.elapsed() < Duration::from_secs(30),
                        "job {i}: no stop"
                    );
                    std::thread::sleep(Duration::from_micros(100));
                }
                j
            });
            let mut started = started.into_inner().unwrap();
            started.sort_unstable();
            assert_eq!(started, (0..=k).collect::<Vec<_>>(), "threads {threads}");
            // Started ones have their result, the others none.
            let want: Vec<Option<usize>> = (0..20).map(|i| (i <= k).then_some(i)).collect();
            assert_eq!(out, want, "threads {threads}");
        }
    }

    #[test]
    fn a_stop_set_before_starts_nothing() {
        let stop = AtomicBool::new(true);
        let out = in_parallel(2, vec![1, 2, 3], Some(&stop), |_, j| j);
        assert_eq!(out, vec![None, None, None]);
    }

    #[test]
    #[should_panic(expected = "job 2 failed")]
    fn a_panicking_job_panics_the_caller() {
        in_parallel_all(2, (0..4).collect(), |i, _: usize| {
            if i == 2 {
                panic!("job 2 failed");
            }
            i
        });
    }
}
