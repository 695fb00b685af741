//! The episode pool: every evaluation of eddy runs its episodes here.
//!
//! A job counter hands out job numbers `0..jobs`; each of `threads` workers (at most one per
//! job) is built on its own thread by the caller's factory and owns what its jobs need: a
//! planner, a booted board, a faulty wire. Results come back in job order, so they do not
//! depend on the thread count as long as a job's result depends on its number alone (the
//! callers' rule: an episode's world and planner come from its scenario and its number). The
//! first error stops the pool: no worker takes a new job after it, and it is the one
//! returned.
//!
//! Callers: the host protocol ([`crate::protocol::evaluate_range`]), and the board
//! evaluations of eddy-hil (the firmware over its UART, over a faulty wire, over MAVLink).

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// One thread's worker.
pub trait Worker {
    /// One job's result.
    type Output: Send;
    /// What the worker hands back when no job is left ([`Worker::finish`]).
    type Report: Send;
    /// An error, which stops the pool.
    type Error: Send;

    /// Runs job `job`.
    fn run(&mut self, job: usize) -> Result<Self::Output, Self::Error>;

    /// Called once, on the worker's thread, when no job is left and no worker has failed:
    /// a board's last counters, its shutdown.
    fn finish(self) -> Result<Self::Report, Self::Error>;
}

/// What a pool run gives back.
#[derive(Debug)]
pub struct Pooled<O, R> {
    /// Every job's result, in job order.
    pub outputs: Vec<O>,
    /// Every worker's [`Worker::finish`] report (in no particular order).
    pub reports: Vec<R>,
}

/// How many workers `threads` means for `jobs` jobs: at least one per thread asked for, at
/// most one per job (none for no job).
pub fn workers(threads: usize, jobs: usize) -> usize {
    threads.max(1).min(jobs)
}

/// Runs jobs `0..jobs` on [`workers`]`(threads, jobs)` workers, each made by `make` on its
/// own thread. `progress` is called after every job with the number of jobs done.
pub fn run<W, F>(
    jobs: usize,
    threads: usize,
    make: F,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Pooled<W::Output, W::Report>, W::Error>
where
    W: Worker,
    F: Fn() -> Result<W, W::Error> + Sync,
{
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let slots: Mutex<Vec<Option<W::Output>>> = Mutex::new((0..jobs).map(|_| None).collect());
    let reports: Mutex<Vec<W::Report>> = Mutex::new(Vec::new());
    let failure: Mutex<Option<W::Error>> = Mutex::new(None);
    let fail = |e: W::Error| {
        stop.store(true, Ordering::SeqCst);
        if let Ok(mut slot) = failure.lock() {
            slot.get_or_insert(e);
        }
    };
    std::thread::scope(|scope| {
        for _ in 0..workers(threads, jobs) {
            scope.spawn(|| {
                let mut worker = match make() {
                    Ok(worker) => worker,
                    Err(e) => return fail(e),
                };
                loop {
                    if stop.load(Ordering::SeqCst) {
                        return;
                    }
                    let job = next.fetch_add(1, Ordering::Relaxed);
                    if job >= jobs {
                        break;
                    }
                    match worker.run(job) {
                        Ok(output) => {
                            if let Ok(mut slots) = slots.lock()
                                && let Some(slot) = slots.get_mut(job)
                            {
                                *slot = Some(output);
                            }
                        }
                        Err(e) => return fail(e),
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                }
                if stop.load(Ordering::SeqCst) {
                    return;
                }
                match worker.finish() {
                    Ok(report) => {
                        if let Ok(mut all) = reports.lock() {
                            all.push(report);
                        }
                    }
                    Err(e) => fail(e),
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    let outputs: Vec<W::Output> = slots.into_inner().unwrap_or_default().into_iter().flatten().collect();
    Ok(Pooled { outputs, reports: reports.into_inner().unwrap_or_default() })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Squares its job numbers; fails on `bad`; counts its jobs.
    struct Squares {
        bad: Option<usize>,
        ran: usize,
    }

    impl Worker for Squares {
        type Output = usize;
        type Report = usize;
        type Error = String;
        fn run(&mut self, job: usize) -> Result<usize, String> {
            if Some(job) == self.bad {
                return Err(format!("job {job}"));
            }
            self.ran += 1;
            Ok(job * job)
        }
        fn finish(self) -> Result<usize, String> {
            Ok(self.ran)
        }
    }

    #[test]
    fn results_in_job_order_whatever_the_threads() {
        for threads in [0, 1, 2, 3, 8, 100] {
            let counted = AtomicUsize::new(0);
            let pooled = run(37, threads, || Ok(Squares { bad: None, ran: 0 }), &|_| {
                counted.fetch_add(1, Ordering::Relaxed);
            })
            .unwrap();
            assert_eq!(pooled.outputs, (0..37).map(|j| j * j).collect::<Vec<_>>(), "threads {threads}");
            assert_eq!(pooled.reports.len(), workers(threads, 37));
            assert_eq!(pooled.reports.iter().sum::<usize>(), 37, "every job ran once");
            assert_eq!(counted.load(Ordering::Relaxed), 37);
        }
    }

    #[test]
    fn no_jobs_no_workers() {
        let pooled = run(0, 4, || Err::<Squares, _>("made".to_owned()), &|_| {}).unwrap();
        assert!(pooled.outputs.is_empty() && pooled.reports.is_empty());
    }

    #[test]
    fn the_first_error_stops_it() {
        for threads in [1, 2, 4] {
            let e = run(50, threads, || Ok(Squares { bad: Some(7), ran: 0 }), &|_| {}).unwrap_err();
            assert_eq!(e, "job 7");
        }
        // One thread: nothing after job 7 runs.
        let taken = AtomicUsize::new(0);
        let e = run(50, 1, || Ok(Squares { bad: Some(7), ran: 0 }), &|done| {
            taken.store(done, Ordering::Relaxed);
        })
        .unwrap_err();
        assert_eq!((e.as_str(), taken.load(Ordering::Relaxed)), ("job 7", 7));
        let e = run(5, 3, || Err::<Squares, _>("no board".to_owned()), &|_| {}).unwrap_err();
        assert_eq!(e, "no board");
    }
}
